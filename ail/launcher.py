"""``ail run``: one world and every agent as separate OS processes on loopback.

The launcher starts the world (peer mode, listening on a loopback endpoint, no router),
waits for its ``READY`` line, starts one process per agent connecting to it, and waits
for the world to finish; the world itself waits until every agent has joined (a ready
signal, not a sleep). Whatever happens — the run ends, a child crashes, Ctrl-C — every
process it started is stopped by PID with a timeout (SIGTERM, then SIGKILL).

With ``secure``, the world is instead the run's router and enforces who may say what
(``protocol.acl``): every process logs in with its own password from a private
temporary folder, removed when the run ends. With ``tls`` as well, the links are TLS
with a certificate per process (``ail run --secure --tls``: the cross-host setup, tried
on loopback).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ail.config import ExperimentConfig
from ail.lifetime import die_with_parent
from protocol.acl import WATCHER, tls_endpoint, write_deployment
from protocol.zconfig import free_tcp_endpoint
from world_server.main import READY

STOP_TIMEOUT_S = 5.0
READY_TIMEOUT_S = 60.0
MAX_RESTARTS = 3  # per agent and run, with --on-agent-lost continue


def _spawn(cmd: Sequence[str], *, stdout: int) -> subprocess.Popen[str]:
    """A child process of the run, stopped with the launcher."""
    # the launcher runs no threads of its own when it spawns (no Zenoh session either)
    return subprocess.Popen(cmd, stdout=stdout, text=True, preexec_fn=die_with_parent)  # noqa: PLW1509


class LaunchError(RuntimeError):
    """A child process failed; the message says which and how."""


class Interrupted(Exception):  # noqa: N818 (a signal, not an error)
    """SIGTERM, SIGINT or SIGHUP to the launcher: every child is stopped, then it exits."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _interrupt(signum: int, frame: object) -> None:
    raise Interrupted(signum)


@contextlib.contextmanager
def _stopped_by_signals() -> Iterator[None]:
    """Turn SIGTERM, SIGINT and SIGHUP into :class:`Interrupted` while children run."""
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread may set handlers (a test calling launch() on a thread)
        return
    sigs = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
    before = {sig: signal.signal(sig, _interrupt) for sig in sigs}
    try:
        yield
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


@dataclass
class Launch:
    """The processes of one ``ail run`` (exposed for tests: they check the PIDs)."""

    world: subprocess.Popen[str] | None = None
    agents: dict[str, subprocess.Popen[str]] = field(default_factory=dict)

    def all(self) -> list[subprocess.Popen[str]]:
        return ([self.world] if self.world else []) + list(self.agents.values())

    def stop(self) -> None:
        """Stop every child that is still running: SIGTERM, wait, then SIGKILL."""
        live = [p for p in self.all() if p.poll() is None]
        for p in live:
            p.terminate()
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for p in live:
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(STOP_TIMEOUT_S)


def run_id_for(cfg: ExperimentConfig) -> str:
    """A run id unique on this machine: the experiment's name and this process's PID."""
    base = re.sub(r"[^A-Za-z0-9_.-]", "_", cfg.name)
    return f"{base}-{os.getpid()}-{time.monotonic_ns() % 10**6}"


def _read_ready(proc: subprocess.Popen[str], timeout: float) -> str:
    """The world's READY line (read on a thread so a silent child cannot block us)."""
    line: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        line.append(proc.stdout.readline())

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(timeout)
    if not line or not line[0].startswith(READY):
        code = proc.poll()
        raise LaunchError(f"the world did not become ready (exit code {code}, said {line!r})")
    return line[0].strip()


def launch(
    experiment: str,
    cfg: ExperimentConfig,
    out: Path,
    *,
    listen: str | None = None,
    seeds: Sequence[int] | None = None,
    games: int | None = None,
    quiet: bool = False,
    extra_world_args: Sequence[str] = (),
    handle: Launch | None = None,
    secure: bool = False,
    tls: bool = False,
    mode: str = "new",
    on_agent_lost: str = "continue",
) -> int:
    """Run ``cfg`` distributed; returns the world's exit code (0: complete; 3: complete
    but degraded, an agent was lost; 4: stopped by ``on_agent_lost="stop"``).

    An agent process that dies is the world's to judge (it sees the liveliness token
    go): with ``continue`` the launcher starts it again (at most ``MAX_RESTARTS`` times
    per agent), and the world seats it at its next game.
    """
    if tls and not secure:
        raise ValueError("tls needs secure: the certificates are part of the run's logins")
    run = run_id_for(cfg)
    endpoint = listen or free_tcp_endpoint()
    endpoint = tls_endpoint(endpoint) if tls else endpoint  # the flags override the files
    secrets = tempfile.TemporaryDirectory(prefix="ail-acl-") if secure else None
    procs = handle if handle is not None else Launch()
    files: dict[str, Path] = {}
    py = [sys.executable, "-m", "ail.cli"]
    with _stopped_by_signals():
        try:
            if secrets is not None:
                seats = {a.name: a.kind for a in cfg.agents}
                files = write_deployment(run, seats, endpoint, Path(secrets.name), tls=tls)
            world_cmd = [*py, "world", experiment, "--run", run, "--listen", endpoint,
                         "--out", str(out), "--on-agent-lost", on_agent_lost,
                         *extra_world_args]  # fmt: skip
            world_cmd += ["--config", str(files["world"])] if files else []
            if seeds is not None:
                world_cmd += ["--seeds", ",".join(str(s) for s in seeds)]
            world_cmd += ["--games", str(games)] if games is not None else []
            world_cmd += ["--quiet"] if quiet else []
            world_cmd += [f"--{mode}"] if mode != "new" else []
            procs.world = _spawn(world_cmd, stdout=subprocess.PIPE)
            _read_ready(procs.world, READY_TIMEOUT_S)
            # for `ail watch --run RUN --connect ENDPOINT`: the run id is the launcher's
            print(f"run {run} world {endpoint}", file=sys.stderr, flush=True)
            if files:  # `ail watch ... --config FILE` (the file lives as long as the run)
                print(f"watcher config {files[WATCHER]}", file=sys.stderr, flush=True)
            commands = {
                a.name: [*py, "mentor" if a.kind == "mentor" else "observer", "--run", run,
                         "--name", a.name, "--connect", endpoint,
                         *(["--config", str(files[a.name])] if files else [])]
                for a in cfg.agents
            }  # fmt: skip
            for name, cmd in commands.items():
                procs.agents[name] = _spawn(cmd, stdout=subprocess.DEVNULL)
            code = _supervise(procs, commands, restart=on_agent_lost == "continue")
            # the world sent Shutdown: give the agents a moment to close their sessions
            for p in procs.agents.values():
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(STOP_TIMEOUT_S)
            return code
        except Interrupted as sig:
            print(f"ail run: stopped by {sig}: every process of the run is stopped",
                  file=sys.stderr)  # fmt: skip
            return 128 + sig.signum
        finally:
            procs.stop()
            if secrets is not None:
                secrets.cleanup()  # after the processes that read it have stopped


def _supervise(procs: Launch, commands: Mapping[str, list[str]], *, restart: bool) -> int:
    """Wait for the world to end; its exit code. An agent that dies is said on stderr
    and, with ``restart``, started again (the world seats it at its next game)."""
    assert procs.world is not None
    restarts = dict.fromkeys(commands, 0)
    told: set[str] = set()
    while (code := procs.world.poll()) is None:
        for name, p in list(procs.agents.items()):
            c = p.poll()
            if c in (None, 0):
                continue
            if restart and restarts[name] < MAX_RESTARTS:
                restarts[name] += 1
                say = f"ail run: agent {name!r} exited with code {c}; started again"
                print(f"{say} ({restarts[name]}/{MAX_RESTARTS})", file=sys.stderr, flush=True)
                procs.agents[name] = _spawn(commands[name], stdout=subprocess.DEVNULL)
            elif name not in told:
                told.add(name)  # the world plays on without it, or stops: its call
                print(f"ail run: agent {name!r} exited with code {c}", file=sys.stderr,
                      flush=True)  # fmt: skip
        with contextlib.suppress(subprocess.TimeoutExpired):
            procs.world.wait(0.2)
    return int(code)
