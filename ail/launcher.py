"""``ail run``: one world and every agent as separate OS processes on loopback.

The launcher starts the world (peer mode, listening on a loopback endpoint, no router),
waits for its ``READY`` line, starts one process per agent connecting to it, and waits
for the world to finish; the world itself waits until every agent has joined (a ready
signal, not a sleep). Whatever happens — the run ends, a child crashes, Ctrl-C — every
process it started is stopped by PID with a timeout (SIGTERM, then SIGKILL).

With ``secure``, the world is instead the run's router and enforces who may say what
(``protocol.acl``): every process logs in with its own password from a private
temporary folder, removed when the run ends.
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ail.config import ExperimentConfig
from protocol.acl import WATCHER, write_deployment
from protocol.zconfig import free_tcp_endpoint
from world_server.main import READY

STOP_TIMEOUT_S = 5.0
READY_TIMEOUT_S = 60.0


class LaunchError(RuntimeError):
    """A child process failed; the message says which and how."""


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
) -> int:
    """Run ``cfg`` distributed; returns the world's exit code (0 on success)."""
    run = run_id_for(cfg)
    endpoint = listen or free_tcp_endpoint()
    secrets = tempfile.TemporaryDirectory(prefix="ail-acl-") if secure else None
    procs = handle if handle is not None else Launch()
    try:
        files: dict[str, Path] = {}
        if secrets is not None:
            seats = {a.name: a.kind for a in cfg.agents}
            files = write_deployment(run, seats, endpoint, Path(secrets.name))
        py = [sys.executable, "-m", "ail.cli"]
        world_cmd = [*py, "world", experiment, "--run", run, "--listen", endpoint,
                     "--out", str(out), *extra_world_args]  # fmt: skip
        if files:
            world_cmd += ["--config", str(files["world"])]
        if seeds is not None:
            world_cmd += ["--seeds", ",".join(str(s) for s in seeds)]
        if games is not None:
            world_cmd += ["--games", str(games)]
        if quiet:
            world_cmd.append("--quiet")
        procs.world = subprocess.Popen(world_cmd, stdout=subprocess.PIPE, text=True)
        _read_ready(procs.world, READY_TIMEOUT_S)
        # for `ail watch --run RUN --connect ENDPOINT`: the run id is the launcher's
        print(f"run {run} world {endpoint}", file=sys.stderr, flush=True)
        if files:  # `ail watch ... --config FILE` (the file lives as long as the run)
            print(f"watcher config {files[WATCHER]}", file=sys.stderr, flush=True)
        for a in cfg.agents:
            cmd = [*py, "mentor" if a.kind == "mentor" else "observer", "--run", run,
                   "--name", a.name, "--connect", endpoint]  # fmt: skip
            if files:
                cmd += ["--config", str(files[a.name])]
            procs.agents[a.name] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, text=True)
        while True:
            code = procs.world.poll()
            if code is not None:
                break
            for name, p in procs.agents.items():
                c = p.poll()
                if c not in (None, 0):
                    raise LaunchError(f"agent {name!r} exited with code {c} during the run")
            try:
                procs.world.wait(0.2)
            except subprocess.TimeoutExpired:
                continue
        # the world sent Shutdown: give the agents a moment to close their sessions
        for p in procs.agents.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(STOP_TIMEOUT_S)
        return int(code)
    finally:
        procs.stop()
        if secrets is not None:
            secrets.cleanup()  # after the processes that read it have stopped
