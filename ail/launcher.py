"""``ail run``: one world and every agent as separate OS processes on loopback.

The launcher starts the world (peer mode, listening on a loopback endpoint, no router),
waits for its ``READY`` line, starts one process per agent connecting to it (or, for a
large experiment, agent hosts: :func:`processes`), and waits for the world to finish;
the world itself waits until every agent has joined (a ready signal, not a sleep).
Whatever happens — the run ends, a child crashes, Ctrl-C — every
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
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from ail.config import ExperimentConfig, format_seeds
from ail.entry import EXIT_USAGE
from ail.lifetime import (
    die_with_parent,
    owned_tempdir,
    raising_on_signals,
    ready_to_die_with_parent,
)
from ail.results import mark_interrupted
from protocol.acl import RESERVED, WATCHER, tls_endpoint, write_deployment
from protocol.keys import MAX_NAME_LENGTH
from protocol.messages import Kind
from protocol.zconfig import READY, free_tcp_endpoint

STOP_TIMEOUT_S = 5.0
READY_TIMEOUT_S = 60.0
MAX_RESTARTS = 3  # per agent process and run, with --on-agent-lost continue
PACK_ABOVE = 8  # an experiment with more agents than this packs them into hosts by default
AUTO_PER_PROCESS = 16  # agents per host when packing by default


def _spawn(cmd: Sequence[str], *, stdout: int) -> subprocess.Popen[str]:
    """A child process of the run, stopped with the launcher. Each in a process group of
    its own: a terminal's Ctrl-C reaches the launcher alone, which stops each child once
    (a second signal from the group hit the world while it wrote its summary, which then
    said ``running``); and a child stopped (SIGSTOP) when the launcher dies is in an
    orphaned group, which the kernel sends SIGHUP and SIGCONT (in the launcher's group it
    stayed stopped, its folder locked, forever)."""
    # the launcher has one thread of its own (the world's output reader, no Zenoh): the
    # child's preexec_fn only calls prctl, libc loaded here, before the fork
    ready_to_die_with_parent()
    return subprocess.Popen(cmd, stdout=stdout, text=True, process_group=0,
                            preexec_fn=die_with_parent)  # fmt: skip  # noqa: PLW1509


class LaunchError(RuntimeError):
    """A child process failed; the message says which and how."""


SIGNALS: Final = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)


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


@dataclass(frozen=True)
class AgentProcess:
    """One agent process of a run: ``ail <command> --name A [--name B ...]``."""

    command: str  # "observer" or "mentor"
    agents: tuple[str, ...]

    def describe(self, label: str) -> str:
        if self.agents == (label,):
            return f"agent {label!r}"
        return f"host {label!r} (agents {', '.join(self.agents)})"


def per_process_for(cfg: ExperimentConfig, per_process: int | None) -> int:
    """Agents per process: ``per_process`` if given, else 1 for an experiment of at most
    :data:`PACK_ABOVE` agents and :data:`AUTO_PER_PROCESS` above (a 64-mentor run is 4
    processes, not 64 interpreters)."""
    if per_process is not None:
        if isinstance(per_process, bool) or not isinstance(per_process, int) or per_process < 1:
            raise ValueError(
                f"agents per process: expected a positive integer, got {per_process!r}"
            )
        return per_process
    return 1 if len(cfg.agents) <= PACK_ABOVE else AUTO_PER_PROCESS


def processes(cfg: ExperimentConfig, per_process: int | None = None) -> dict[str, AgentProcess]:
    """The run's agent processes by label: each agent alone (labelled by its name), or,
    with more than one agent per process, the agents of each process kind (``mentor``
    for mentors, ``observer`` for observers and agents of kind both) in the experiment's
    order, in hosts of ``per_process`` (a host of one is that agent alone). A host is
    labelled ``host-<command>-<i>`` (from 1; an ``_`` is appended while that is taken
    by an agent or reserved): its login in a secure run."""
    k = per_process_for(cfg, per_process)
    by_kind: dict[str, list[str]] = {}
    for name, kind in cfg.seats.items():  # the process kind that hosts it in every condition
        by_kind.setdefault("mentor" if kind is Kind.MENTOR else "observer", []).append(name)
    taken = {a.name for a in cfg.agents} | set(RESERVED)
    out: dict[str, AgentProcess] = {}
    for command, names in by_kind.items():
        for i in range(0, len(names), k):
            chunk = tuple(names[i : i + k])
            if len(chunk) == 1:
                out[chunk[0]] = AgentProcess(command, chunk)
                continue
            label = f"host-{command}-{i // k + 1}"
            while label in taken:
                label += "_"
            taken.add(label)
            out[label] = AgentProcess(command, chunk)
    return out


def run_id_for(cfg: ExperimentConfig) -> str:
    """A run id unique on this machine: the experiment's name and this process's PID."""
    base = re.sub(r"[^A-Za-z0-9_.-]", "_", cfg.name)
    tail = f"-{os.getpid()}-{time.monotonic_ns() % 10**6}"
    return base[: MAX_NAME_LENGTH - len(tail)] + tail  # one key chunk: at most 64 characters


def _read_ready(proc: subprocess.Popen[str], timeout: float) -> str:
    """The world's READY line (read on a thread so a silent child cannot block us). The
    thread then reads the rest of its output to its end, passed on to our stderr (where
    the world's own stderr goes): a pipe nobody reads would stop the world once full."""
    line: list[str] = []
    first = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        line.append(proc.stdout.readline())
        first.set()
        with contextlib.suppress(ValueError, OSError):  # the pipe closed under us: its end
            for rest in proc.stdout:
                sys.stderr.write(rest)

    threading.Thread(target=read, daemon=True, name="ail-world-stdout").start()
    first.wait(timeout)
    if line and line[0].startswith(READY):
        return line[0].strip()
    if line and line[0]:
        raise LaunchError(f"the world printed {line[0].strip()!r} instead of {READY!r}")
    try:  # its output ended: it exited (or is exiting), its own error on stderr above
        code = proc.wait(timeout=1.0) if line else proc.poll()
    except subprocess.TimeoutExpired:
        code = None
    if code is None:
        raise LaunchError(f"the world did not print {READY!r} within {timeout:g} s")
    raise LaunchError(f"the world exited with code {code} before it was ready (its error is above)")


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
    agents_per_process: int | None = None,
) -> int:
    """Run ``cfg`` distributed; returns the world's exit code (0: complete; 3: complete
    but degraded, an agent was lost; 4: stopped by ``on_agent_lost="stop"``).

    An agent process that dies is the world's to judge (it sees the liveliness token
    go): with ``continue`` the launcher starts it again (at most ``MAX_RESTARTS`` times
    per process: a host is restarted with all its agents), and the world seats it at its
    next game. ``agents_per_process`` packs agents into hosts (:func:`processes`).
    """
    if tls and not secure:
        raise ValueError("tls needs secure: the certificates are part of the run's logins")
    run = run_id_for(cfg)
    endpoint = listen or free_tcp_endpoint()
    endpoint = tls_endpoint(endpoint) if tls else endpoint  # the flags override the files
    secrets = owned_tempdir("acl") if secure else None
    procs = handle if handle is not None else Launch()
    plan = processes(cfg, agents_per_process)
    files: dict[str, Path] = {}
    py = [sys.executable, "-m", "ail.entry"]  # Ctrl-C while importing: one line
    with raising_on_signals(*SIGNALS, once=True):  # every child is stopped after one
        try:
            if secrets is not None:
                seats = cfg.seats
                hosts = {label: p.agents for label, p in plan.items() if p.agents != (label,)}
                files = write_deployment(run, seats, endpoint, Path(secrets.name), tls=tls,
                                         hosts=hosts)  # fmt: skip
            world_cmd = [*py, "world", experiment, "--run", run, "--listen", endpoint,
                         "--out", str(out), "--on-agent-lost", on_agent_lost,
                         *extra_world_args]  # fmt: skip
            world_cmd += ["--config", str(files["world"])] if files else []
            if seeds is not None:
                world_cmd += ["--seeds", format_seeds(tuple(seeds))]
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
                label: [*py, *agent_args(p, run, endpoint, files.get(label), cfg.plugins())]
                for label, p in plan.items()
            }
            for label, cmd in commands.items():
                procs.agents[label] = _spawn(cmd, stdout=subprocess.DEVNULL)
            said = {label: p.describe(label) for label, p in plan.items()}
            code = _supervise(procs, commands, said, restart=on_agent_lost == "continue")
            # the world sent Shutdown: give the agents a moment to close their sessions; a
            # world killed by a signal sent none, and its agents are stopped at once (below)
            # rather than left to wait out the world's absence
            for p in procs.agents.values() if code >= 0 else ():
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(STOP_TIMEOUT_S)
            # the world was killed by a signal: its summary still says running (its lock
            # went with it)
            if code < 0 and mark_interrupted(out):
                print(f"ail run: the world was killed (signal {-code}); {out}/summary.json "
                      "now says interrupted", file=sys.stderr, flush=True)  # fmt: skip
            return code
        finally:  # a signal (Terminated) goes on to the caller once every child is stopped
            procs.stop()
            # a world stopped (SIGSTOP, hung) when this process was signalled is killed by
            # stop(): its summary still says running (failure review)
            if procs.world is not None and mark_interrupted(out):
                print(f"ail run: the world was stopped before its summary said so; "
                      f"{out}/summary.json now says interrupted", file=sys.stderr,
                      flush=True)  # fmt: skip
            if secrets is not None:
                secrets.cleanup()  # after the processes that read it have stopped


def agent_args(
    p: AgentProcess, run: str, endpoint: str, config: Path | None, plugins: Sequence[str]
) -> list[str]:
    """The ``ail`` arguments of one agent process: ``--name=NAME`` in one word, since a name
    may begin with ``-`` (``[A-Za-z0-9_.-]``), which argparse would take for an option."""
    return [p.command, "--run", run, *(f"--name={a}" for a in p.agents), "--connect", endpoint,
            *(["--config", str(config)] if config is not None else []),
            *(w for plugin in plugins for w in ("--plugin", plugin))]  # fmt: skip


def _supervise(
    procs: Launch, commands: Mapping[str, list[str]], said: Mapping[str, str], *, restart: bool
) -> int:
    """Wait for the world to end; its exit code. An agent process that dies is said on
    stderr (as ``said``) and, with ``restart``, started again (the world seats its agents
    at its next game)."""
    assert procs.world is not None
    restarts = dict.fromkeys(commands, 0)
    told: set[str] = set()
    while (code := procs.world.poll()) is None:
        for name, p in list(procs.agents.items()):
            c = p.poll()
            if c in (None, 0):
                continue
            if c == EXIT_USAGE:  # its command line is wrong: started again, it fails again
                print(f"ail run: {said[name]} exited with code {c}, a usage error (its "
                      "message is above): the run stops", file=sys.stderr, flush=True)  # fmt: skip
                return EXIT_USAGE
            if restart and restarts[name] < MAX_RESTARTS:
                restarts[name] += 1
                say = f"ail run: {said[name]} exited with code {c}; started again"
                print(f"{say} ({restarts[name]}/{MAX_RESTARTS})", file=sys.stderr, flush=True)
                procs.agents[name] = _spawn(commands[name], stdout=subprocess.DEVNULL)
            elif name not in told:
                told.add(name)  # the world plays on without it, or stops: its call
                print(f"ail run: {said[name]} exited with code {c}", file=sys.stderr,
                      flush=True)  # fmt: skip
        with contextlib.suppress(subprocess.TimeoutExpired):
            procs.world.wait(0.2)
    return int(code)
