"""Fixtures for the integration tests of the distributed service (real processes, loopback).

A :class:`ProcessGroup` starts every child (``ail world`` / ``observer`` / ``mentor``
as ``sys.executable -m ail.cli ...``) and, at teardown, stops whatever is still running
by PID (SIGTERM, wait, SIGKILL) and FAILS the test if anything was still alive or if a
process carrying one of the group's markers (its run ids, its output folders) is left
anywhere in /proc. Readiness is always a signal: the world's ``READY`` line, a join,
a liveliness token, a file reaching a size — each with a deadline, never a fixed sleep.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import pytest

READY_TIMEOUT_S = 90.0  # a cold start imports numpy, scipy and zenoh; 2 busy cores
EXIT_TIMEOUT_S = 60.0  # a short run to its end
STOP_TIMEOUT_S = 5.0
POLL_S = 0.05
COMPARED_FILES = ("games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv")
CLI = (sys.executable, "-m", "ail.cli")
_ids = itertools.count()


def pytest_configure(config: pytest.Config) -> None:
    """Once per session (not in each xdist worker): the project's bytecode, written. Where
    ``PYTHONDONTWRITEBYTECODE`` is set (this machine, some CI images) every process the
    suite starts would compile the project's sources again: ~0.25 s of CPU each."""
    if hasattr(config, "workerinput"):
        return
    import compileall

    root = Path(__file__).resolve().parent.parent
    for package in sorted(p.parent for p in root.glob("*/__init__.py")):
        compileall.compile_dir(package, quiet=1)


def unique_run(label: str) -> str:
    """A run id no other test (or test session) on this machine uses."""
    return f"t{os.getpid()}-{next(_ids)}-{label}"


# ----------------------------------------------------------------------- /proc scans


def cmdline(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return ""
    return raw.replace(b"\0", b" ").decode(errors="replace")


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, ppid) of a process, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()
    return fields[0], int(fields[1])


def live_pids() -> list[int]:
    """Every process of the machine that is not a zombie."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None and st[0] != "Z":
                out.append(int(entry.name))
    return out


def children_of(pid: int) -> list[int]:
    """Live (non-zombie) children of ``pid``."""
    out = []
    for p in live_pids():
        st = _stat(p)
        if st is not None and st[1] == pid:
            out.append(p)
    return out


def processes_matching(marker: str) -> list[tuple[int, str]]:
    """Live processes (not this one) whose command line contains ``marker``."""
    me = os.getpid()
    return [(p, cmd) for p in live_pids() if p != me and marker in (cmd := cmdline(p))]


def alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"


# ------------------------------------------------------------------------- waiting


def wait_until(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``predicate`` until it holds; AssertionError naming ``what`` at the deadline."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(POLL_S)


def complete_lines(path: Path) -> list[str]:
    """The lines of a file being appended to, without a trailing partial line."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return []
    return text.split("\n")[:-1]


def games_done(out: Path) -> int:
    """Finished games in a (possibly growing) results folder: distinct game keys."""
    lines = complete_lines(out / "games.csv")
    if len(lines) < 2:
        return 0
    rows = csv.DictReader(io.StringIO("\n".join(lines)))
    return len({(r["condition"], r["seed"], r["game"]) for r in rows})


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def assert_same_results(a: Path, b: Path, files: Sequence[str] = COMPARED_FILES) -> None:
    """Byte-identical result files, with the first differing line on failure."""
    for name in files:
        x, y = (a / name).read_bytes(), (b / name).read_bytes()
        if x == y:
            continue
        xl, yl = x.decode().splitlines(), y.decode().splitlines()
        i = next((i for i, (p, q) in enumerate(zip(xl, yl, strict=False)) if p != q), None)
        where = f"line {i + 1}:\n  {xl[i]}\n  {yl[i]}" if i is not None else "length"
        raise AssertionError(f"{name} differs ({len(xl)} vs {len(yl)} lines) at {where}")


def snapshot_map(directory: Path, domain: str) -> Path:
    """A copy of a shipped map in ``directory``: both transports of a comparison read the
    same bytes even if someone edits the shipped file meanwhile (a shared work tree)."""
    import mdp.domains

    src = Path(mdp.domains.__file__).parent / f"{domain}.map"
    dst = directory / f"{domain}.map"
    dst.write_bytes(src.read_bytes())
    return dst


def write_experiment(directory: Path, name: str, text: str, *, domain: str = "") -> Path:
    """A small experiment file in ``directory``: ``name = ...`` and, given ``domain``,
    ``domain = <a snapshot of that shipped map>`` are prepended to ``text``."""
    head = f'name = "{name}"\n'
    if domain:
        head += f'domain = "{snapshot_map(directory, domain)}"\n'
    path = directory / f"{name}.toml"
    path.write_text(head + text, encoding="utf-8")
    return path


def run_sim(experiment: str | Path, out: Path, *args: str) -> None:
    """``ail sim`` in this process (fast: no network)."""
    from ail.cli import main

    jobs = [] if "--jobs" in args else ["--jobs", "1"]  # no worker pool for a short run
    code = main(["sim", str(experiment), "--out", str(out), "--quiet", *jobs, *args])
    assert code == 0, f"ail sim {experiment} exited {code}"


# --------------------------------------------------------------------- process group


@dataclass
class Child:
    """One started process, its label and where its stderr went."""

    label: str
    proc: subprocess.Popen[str]
    log: Path

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stderr(self, tail: int = 2000) -> str:
        try:
            return self.log.read_text(errors="replace")[-tail:]
        except OSError:
            return ""

    def wait(self, timeout: float = EXIT_TIMEOUT_S) -> int:
        """Its exit code; AssertionError (with its stderr) if it has not exited in time."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"{self.label} (pid {self.pid}) still running after {timeout:g} s; "
                f"stderr:\n{self.stderr()}"
            ) from None


@dataclass
class World(Child):
    run: str = ""
    endpoint: str = ""
    out: Path = field(default_factory=Path)


class ProcessGroup:
    """Every process a test (or a module fixture) starts, and what identifies them."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.children: list[Child] = []
        self.markers: list[str] = []
        self._files: list[IO[str]] = []

    def run_id(self, label: str) -> str:
        run = unique_run(label)
        self.markers.append(run)
        return run

    def start(
        self,
        label: str,
        args: Sequence[str],
        *,
        stdout: int | None = subprocess.DEVNULL,
        env: Mapping[str, str] | None = None,
    ) -> Child:
        """``args`` as a child (its stderr logged); ``env`` is added to this environment."""
        log = self.logs / f"{label}-{len(self.children)}.stderr"
        f = log.open("w", encoding="utf-8")
        self._files.append(f)
        full = None if env is None else {**os.environ, **env}
        proc = subprocess.Popen(list(args), stdout=stdout, stderr=f, text=True, env=full)
        child = Child(label, proc, log)
        self.children.append(child)
        return child

    def world(
        self,
        experiment: str | Path,
        out: Path,
        *args: str,
        run: str | None = None,
        endpoint: str | None = None,
    ) -> World:
        """``ail world`` listening on a fresh loopback endpoint, once it printed READY."""
        from protocol.zconfig import free_tcp_endpoint

        run = run or self.run_id("world")
        endpoint = endpoint or free_tcp_endpoint()
        self.markers.append(str(out))
        cmd = [*CLI, "world", str(experiment), "--run", run, "--listen", endpoint,
               "--out", str(out), "--quiet", *args]  # fmt: skip
        c = self.start("world", cmd, stdout=subprocess.PIPE)
        w = World(c.label, c.proc, c.log, run, endpoint, out)
        self.children[-1] = w
        line = _readline(w.proc.stdout, READY_TIMEOUT_S)
        said = line.removeprefix(f"READY {run} ")
        # the endpoint asked for, or for port 0 the port the world took
        ephemeral = endpoint.endswith(":0") and said.startswith(endpoint[:-1])
        assert said == endpoint or (ephemeral and said[len(endpoint) - 1 :].isdigit()), (
            f"world said {line!r} (exit code {w.proc.poll()}); stderr:\n{w.stderr()}"
        )
        w.endpoint = said
        return w

    def agent(self, kind: str, run: str, name: str, endpoint: str, *args: str) -> Child:
        """``ail observer`` / ``ail mentor`` for agent ``name`` of ``run``."""
        cmd = [*CLI, kind, "--run", run, "--name", name, "--connect", endpoint, *args]
        return self.start(f"{kind}-{name}", cmd)

    def stop_all(self) -> list[str]:
        """Stop every child still running (by PID); describe what was found alive."""
        problems = []
        live = [c for c in self.children if c.proc.poll() is None]
        for c in live:
            problems.append(f"{c.label} (pid {c.pid}) was still running at teardown")
            c.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for c in live:
            try:
                c.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                problems.append(f"{c.label} (pid {c.pid}) ignored SIGTERM: SIGKILLed")
                c.proc.kill()
                c.proc.wait(STOP_TIMEOUT_S)
        for c in self.children:
            if c.proc.stdout is not None:
                c.proc.stdout.close()
        for f in self._files:
            f.close()
        for marker in self.markers:
            for pid, cmd in processes_matching(marker):
                problems.append(f"left behind: pid {pid}: {cmd[:200]}")
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        return problems


def _readline(stream: IO[str] | None, timeout: float) -> str:
    """One line from a child's pipe, on a thread so a silent child cannot block us."""
    assert stream is not None
    got: list[str] = []
    t = threading.Thread(target=lambda: got.append(stream.readline()), daemon=True)
    t.start()
    t.join(timeout)
    return got[0].strip() if got else f"<nothing within {timeout:g} s>"


@contextlib.contextmanager
def process_group(logs: Path) -> Iterator[ProcessGroup]:
    group = ProcessGroup(logs)
    before = set(children_of(os.getpid()))
    try:
        yield group
    finally:
        problems = group.stop_all()
        stray = [p for p in children_of(os.getpid()) if p not in before]
        problems += [f"stray child of the test process: pid {p}: {cmdline(p)}" for p in stray]
    assert not problems, "processes left behind:\n" + "\n".join(problems)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[ProcessGroup]:
    """The processes of one test; teardown asserts none was left running."""
    logs = tmp_path / "logs"
    logs.mkdir()
    with process_group(logs) as group:
        yield group


@pytest.fixture
def no_stray_children() -> Iterator[None]:
    """Asserts that a test started no child process that outlives it."""
    before = set(children_of(os.getpid()))
    yield
    stray = [p for p in children_of(os.getpid()) if p not in before]
    for p in stray:
        with contextlib.suppress(ProcessLookupError):
            os.kill(p, signal.SIGKILL)
    assert not stray, f"child processes left behind: {[(p, cmdline(p)) for p in stray]}"


# --------------------------------------------------------------------- results files


def read_events(out: Path) -> list[dict[str, object]]:
    """``events.jsonl`` as flat records: ``game``, the event's ``type`` (its message type:
    Offer, Answer, Contract, Attestation, Transfer, TransferReceipt, Settled, BadMessage)
    and its fields; a Settled's contract id is lifted to ``contract_id``."""
    out_events: list[dict[str, object]] = []
    for line in (out / "events.jsonl").read_text(encoding="utf-8").splitlines():
        rec = json.loads(line)
        event = dict(rec["event"])
        if event["type"] == "Settled":
            event["contract_id"] = event["contract"]["contract_id"]
        out_events.append({"game": rec["game"], "condition": rec["condition"],
                           "seed": rec["seed"], **event})  # fmt: skip
    return out_events
