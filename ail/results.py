"""The results folder (docs/DESIGN.md §4): games.csv, events.jsonl, ledger.jsonl, summary.json.

Rows are appended and flushed at the end of every game, so a crashed run keeps every
finished game and its ledger. Nothing time-dependent goes into ``games.csv`` or
``events.jsonl``: the same config and seed give byte-identical files, whichever
transport ran them.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import fcntl
import hashlib
import json
import math
import os
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Literal

import msgspec

from ail.config import ConfigError
from protocol.acl import COMBINED
from protocol.errors import split_validation
from protocol.messages import Answer, Event, Kind, Offer, Settled
from protocol.negotiation import State
from world_server.game import AgentGame
from world_server.ledger import Entry, entry_json
from world_server.ports import Departure


class GameRow(msgspec.Struct, frozen=True, kw_only=True):
    """One row of ``games.csv``: one agent in one game (the columns, defined once)."""

    condition: str
    seed: int
    game: int
    agent: str
    kind: Kind  # observer, mentor or both
    role: str  # the domain role it plays
    steps: int
    env_return: float  # Σ_t γ^t R(s_t), start included
    paid: float  # side payments made
    received: float  # side payments received
    net: float  # env_return - paid + received
    offers: int  # offers made (an observer) or received (a mentor) that the world forwarded
    accepted: int
    honored: int
    cheated: int
    demonstrated: int  # contracts whose cell this mentor passed
    start_state: int
    end_state: int
    terminal: bool  # the game ended at a terminal state (not at max_steps)
    noops: int  # steps whose action was missing or invalid (the agent stayed)
    cum_net: float  # running sum of net over this (condition, seed)
    balance: float  # ledger balance after the game


GAME_COLUMNS: tuple[str, ...] = GameRow.__struct_fields__


class _EventLine(msgspec.Struct, frozen=True):
    """One line of ``events.jsonl``."""

    condition: str
    seed: int
    game: int
    event: Event


_JSON = msgspec.json.Encoder()
_EVENT_LINE = msgspec.json.Decoder(_EventLine)
RESULT_FILES = (
    "games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv", "states.csv", "summary.json",
    "config.toml",
)  # fmt: skip
METRIC_COLUMNS = ("condition", "seed", "game", "agent", "metric", "value")
STATE_COLUMNS = (
    "condition", "seed", "game", "agent", "state", "row", "col", "aux", "map", "value",
)  # fmt: skip
"""``states.csv``, long: one row per (state, map), so every agent's maps are kept whatever
their names (one agent's names decide no other's columns)."""


def _cells(row: GameRow) -> list[str | int]:
    """A row as CSV cells: floats by :func:`fmt_float`, bools as 0 / 1."""
    out: list[str | int] = []
    for name in GAME_COLUMNS:
        v = getattr(row, name)
        out.append(fmt_float(v) if isinstance(v, float) else int(v) if isinstance(v, bool) else v)
    return out


def read_games(path: Path) -> list[GameRow]:
    """The rows of a ``games.csv`` (validated by the same definition that wrote them)."""
    with path.open(encoding="utf-8", newline="") as f:
        rows = list(csv.reader(f))
    header = tuple(rows[0]) if rows else ()
    if header != GAME_COLUMNS:
        missing = [c for c in GAME_COLUMNS if c not in header]
        extra = [c for c in header if c not in GAME_COLUMNS]
        wrong = [f"missing column(s) {', '.join(missing)}"] if missing else []
        wrong += [f"unknown column(s) {', '.join(extra)}"] if extra else []
        wrong = wrong or ["its columns in another order"]
        raise ValueError(f"{path}: {'; '.join(wrong)} (expected {', '.join(GAME_COLUMNS)})")
    out = []
    for line, r in enumerate(rows[1:], start=2):
        if len(r) != len(GAME_COLUMNS):
            raise ValueError(f"{path}:{line}: expected {len(GAME_COLUMNS)} cells, got {len(r)}")
        cells = dict(zip(GAME_COLUMNS, r, strict=True))
        try:
            out.append(msgspec.convert(cells, GameRow, strict=False))
        except msgspec.ValidationError as err:
            text, where = split_validation(err)
            column = where.lstrip(".")
            got = cells.get(column, "")
            expected = text.replace("`", "").split(", got ")[0]
            raise ValueError(f"{path}:{line}: column {column!r}: {expected}, got {got!r}") from None
    return out


def fmt_float(x: float) -> str:
    """Floats as text: 12 significant digits, stable across runs and transports."""
    if math.isnan(x) or math.isinf(x):
        return repr(x)
    text = f"{x:.12g}"
    return "0" if text == "-0" else text


def _jsonable(v: Any) -> Any:
    if isinstance(v, float):
        return float(fmt_float(v)) if math.isfinite(v) else repr(v)
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if hasattr(v, "item"):  # numpy scalar
        return _jsonable(v.item())
    return v


@dataclass
class _PairTotals:
    """Per (condition, seed, mentor, observer): what one observer asked of one mentor,
    how it answered and what it was paid (the summary's ``market`` block)."""

    offers: int = 0
    accepted: int = 0
    reasons: dict[str, int] = field(default_factory=dict)  # every answer, by reason
    last: str = ""  # the mentor's last answer to this observer: its trust state at the end
    earned: float = 0.0
    honored: int = 0
    cheated: int = 0


@dataclass
class _RunTotals:
    """Per (condition, seed, agent) running totals for the summary."""

    cum_net: float = 0.0
    env_return: float = 0.0
    paid: float = 0.0
    received: float = 0.0
    offers: int = 0
    accepted: int = 0
    honored: int = 0
    cheated: int = 0
    games: int = 0
    terminal_states: dict[int, int] = field(default_factory=dict)


Mode = Literal["new", "force", "resume"]
JOURNAL = "progress.jsonl"


class DepartureRow(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """An agent lost (or seated again) during a (condition, seed) run, as results say it
    (``world_server.ports.Departure`` with the run's condition and seed)."""

    condition: str
    seed: int
    agent: str
    run_id: str
    game: int
    what: Literal["lost", "rejoined", "silent"]


def _lines(path: Path) -> list[str]:
    """A file's lines, each with its newline (none if the file does not exist)."""
    if not path.exists():
        return []
    return path.read_text(encoding="utf-8").splitlines(keepends=True)


def describe_departures(rows: Sequence[Mapping[str, Any]]) -> str:
    """``mentor lost in fig2b/paid/1 at game 7; mentor rejoined ... at game 8`` (the
    ``departures`` of a summary, for a terminal)."""
    parts = []
    for d in rows:
        where = "before its first game" if d["game"] < 0 else f"at game {d['game']}"
        parts.append(f"{d['agent']} {d['what']} in {d['condition']} seed {d['seed']} {where}")
    return "; ".join(parts)


class JournalEntry(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One line of ``progress.jsonl``: a (condition, seed) run is complete and durable."""

    condition: str
    seed: int
    run_id: str
    world: dict[str, Any]
    sizes: dict[str, int]  # every data file's size in bytes once the run was written
    departures: list[DepartureRow] = []
    #: SHA-256 (hex) of each data file's first ``sizes[name]`` bytes: ``--resume`` keeps
    #: only bytes that are what was journaled (absent in a folder of an older version)
    digests: dict[str, str] = {}
    #: the entry's place in the journal (0, 1, ...): a deleted line is told from a run
    #: never finished (-1 in a folder of an older version)
    index: int = -1


_JOURNAL = msgspec.json.Decoder(JournalEntry)


def _hash_into(h: Any, f: IO[bytes], n: int, chunk: int = 1 << 20) -> None:
    """Feed the next ``n`` bytes of ``f`` to the hash ``h`` (fewer if the file ends)."""
    while n > 0 and (data := f.read(min(chunk, n))):
        h.update(data)
        n -= len(data)


DATA_FILES = ("games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv", "states.csv")


_RESERVED: dict[Path, int] = {}  # folders this process locked ahead of its writer


def reserve(out: Path) -> None:
    """Lock ``out`` now (made if missing) for the writer this process starts later: a
    world holds its folder from before READY, through the wait for its agents, so no other
    run writes there meanwhile (to be replaced by this one's)."""
    out.mkdir(parents=True, exist_ok=True)
    key = out.resolve()
    if key not in _RESERVED:
        _RESERVED[key] = _lock(out)


def _lock(out: Path) -> int:
    """An exclusive lock on the results folder (``flock`` on the folder itself, released
    when the descriptor is closed or the process ends): two processes never write one
    folder, e.g. a ``--resume`` started while the run it resumes is still playing. A
    folder this process :func:`reserve`-d is handed over as it is."""
    held = _RESERVED.pop(out.resolve(), None)
    if held is not None:
        return held
    fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise ConfigError(
            "--out", f"{out} is being written by another process: wait until it ends, or "
            "choose another folder",
        ) from None  # fmt: skip
    return fd


def _write_summary(out: Path, summary: Mapping[str, Any]) -> None:
    """``out/summary.json``, replaced whole or not at all (a full disk leaves the old one
    and no temporary file)."""
    tmp = out / "summary.json.tmp"
    try:
        tmp.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        tmp.replace(out / "summary.json")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def mark_interrupted(out: Path) -> bool:
    """A folder whose writer died without a word (SIGKILL) says ``running`` for ever: set
    its ``summary.json`` status to ``interrupted``, under the folder's lock (nothing if
    another process holds it, or the summary says anything else). Whether it did."""
    summary = out / "summary.json"
    try:
        fd = _lock(out)
    except (ConfigError, OSError):
        return False
    try:
        data = json.loads(summary.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or data.get("status") != "running":
            return False
        data["status"] = "interrupted"
        _write_summary(out, data)
        return True
    except (OSError, ValueError):
        return False
    finally:
        os.close(fd)


def check_out(out: Path, config_toml: str, mode: Mode) -> bool:
    """Whether ``out`` already holds results; ConfigError if ``mode`` does not allow
    writing there, or another process is writing it (checked before any process starts
    or game is played)."""
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", f"{out} is a file, not a results folder")
    if out.is_dir() and out.resolve() not in _RESERVED:
        os.close(_lock(out))  # free now: its writer takes it again (ResultsWriter)
    present = out.is_dir() and any((out / n).exists() for n in RESULT_FILES)
    if present and mode == "new":
        try:
            status = json.loads((out / "summary.json").read_text()).get("status", "?")
        except FileNotFoundError:
            status = "missing"
        except (OSError, ValueError, AttributeError):
            status = "unreadable"
        raise ConfigError(
            "--out", f"{out} holds the results of an earlier run (summary.json status: "
            f"{status}): pass --resume to finish it or --force to replace it",
        )  # fmt: skip
    cfg = out / "config.toml"
    if (
        present
        and mode == "resume"
        and (not cfg.is_file() or cfg.read_text(encoding="utf-8") != config_toml)
    ):
        raise ConfigError(
            "--resume", f"{cfg} is not this experiment's configuration: resume with the "
            "same experiment, seeds and games, or use --force",
        )  # fmt: skip
    return present


def _add_counts(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """Two invocations' ``wire`` counters added key by key (nested maps too)."""
    out: dict[str, Any] = dict(a)
    for k, v in b.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _add_counts(out[k], v)
        elif isinstance(v, int) and isinstance(out.get(k), int):
            out[k] = out[k] + v
        else:
            out[k] = v
    return out


def _figures_of(out: Path) -> list[Path]:
    """The figures ``ail plot`` drew of the results in ``out`` (``<name>_<panel>.png``,
    the name its ``config.toml`` gives): replaced with them, not left beside new ones."""
    import tomllib

    try:
        name = tomllib.loads((out / "config.toml").read_text(encoding="utf-8")).get("name")
    except (OSError, ValueError):
        return []
    return sorted(out.glob(f"{name}_*.png")) if isinstance(name, str) and name else []


def out_folder(text: str) -> Path:
    """``--out`` (an argparse type): a folder; an empty path (which meant the current
    folder) is refused."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder, got an empty path")
    return Path(text)


OWN_MARK = "made_by.txt"
"""Beside the results of a command that replaces its own earlier results by default
(``ail demo``, ``ail tournament``): the command and the digest of the ``summary.json`` it
left, so that a folder any other run has written since (or that it never finished) is
not taken for its own."""


def _summary_digest(out: Path) -> str:
    import hashlib

    try:
        return hashlib.sha256((out / "summary.json").read_bytes()).hexdigest()
    except OSError:
        return ""


def check_own(out: Path, command: str, *, force: bool) -> None:
    """Refuse (ConfigError) a folder holding results ``command`` did not leave there
    itself, unless ``force``: a user's finished ``ail sim`` folder is never replaced by
    the command's default of replacing its own."""
    if force or not out.is_dir() or not any((out / n).exists() for n in RESULT_FILES):
        return
    try:
        said = (out / OWN_MARK).read_text(encoding="utf-8").split()
    except (OSError, UnicodeDecodeError):
        said = []
    if said != [command, _summary_digest(out)]:
        who = command.replace("-", " ")
        raise ConfigError(
            "--out", f"{out} holds results that {who} did not write (or did not finish): "
            "choose another folder, or pass --force to replace them",
        )  # fmt: skip


def mark_own(out: Path, command: str) -> None:
    """Note that the results now in ``out`` are ``command``'s own (:func:`check_own`)."""
    (out / OWN_MARK).write_text(f"{command} {_summary_digest(out)}\n", encoding="utf-8")


class ResultsWriter:
    """Owns the results folder of one experiment invocation.

    ``mode``: ``new`` refuses a folder that already holds results (they are never
    deleted silently), ``force`` replaces them, ``resume`` continues them. After every
    finished (condition, seed) run a line is appended to ``progress.jsonl`` with the size
    of every data file then: resuming truncates the files to the last such line (what an
    interrupted run wrote after it, a torn last line included, goes) and plays the runs
    not yet in the journal again from their first game, so the folder ends byte-identical
    to an uninterrupted run's. ``summary.json`` says ``running`` until the end.

    ``durable = False`` flushes the files to the OS after every game without the
    ``fsync`` (5 % of a game): only for a folder that is thrown away once read, as a
    ``--jobs`` worker's part is (what the parent absorbs from it is made durable there).
    """

    def __init__(
        self,
        out: Path,
        config_toml: str,
        meta: Mapping[str, Any],
        *,
        mode: Mode = "new",
        durable: bool = True,
    ) -> None:
        self.out = out
        self.durable = durable
        self.meta = dict(meta)
        self.cells: tuple[tuple[int, int], ...] = ()
        self.record_agent = ""  # whose maps states.csv keeps ("": every agent's)
        self._totals: dict[tuple[str, int, str], _RunTotals] = {}
        self._pairs: dict[tuple[str, int, str, str], _PairTotals] = {}
        self._offered: dict[tuple[str, int, str], tuple[str, str]] = {}  # contract -> pair
        self._cum: dict[tuple[str, int, str], float] = {}  # games.csv's cum_net, exact
        self._kinds: dict[tuple[str, str], str] = {}  # (condition, agent) -> kind
        self.extra: dict[str, Any] = {}
        self.status: Literal["running", "complete", "stopped", "interrupted"] = "running"
        self.departures: list[DepartureRow] = []  # every agent lost (and back), in order
        self.done: set[tuple[str, int]] = set()  # (condition, seed) runs already complete
        self.notes: list[str] = []  # what resuming found and did, for the user
        self._earlier: dict[str, Any] = {}  # a resumed folder's transport and wire counts
        # each data file's SHA-256 so far and how many of its bytes it has read (journal)
        self._digests: dict[str, Any] = {}
        self._hashed: dict[str, int] = {}
        self._entries = 0  # journal entries written (or kept by --resume)
        present = check_out(out, config_toml, mode)
        out.mkdir(parents=True, exist_ok=True)
        self._lock = _lock(out)  # held until close(): nobody else writes the folder
        try:
            if mode == "resume" and present:
                self._resume()
            else:
                for figure in _figures_of(out) if present else ():  # they drew what goes
                    figure.unlink(missing_ok=True)
                for name in (*RESULT_FILES, JOURNAL):
                    (out / name).unlink(missing_ok=True)
                (out / "config.toml").write_text(config_toml, encoding="utf-8")
            self._open()
            self.flush()
        except BaseException:
            for name in ("_games", "_metrics", "_states", "_events", "_ledger"):  # opened so far
                if (f := getattr(self, name, None)) is not None:
                    f.close()
            os.close(self._lock)
            self._lock = -1
            raise

    def _resume(self) -> None:
        """Truncate the folder to its last complete run; remember what is done. Every check
        comes before the first byte is cut: a folder edited since it was written (a data
        file deleted or changed, a journal line deleted) is refused, naming what, and
        left as it was."""
        entries: list[JournalEntry] = []
        journal = self.out / JOURNAL
        lines = journal.read_text(encoding="utf-8").split("\n") if journal.is_file() else []
        for i, line in enumerate(lines):
            if not line:
                continue
            try:
                entries.append(_JOURNAL.decode(line))
            except msgspec.DecodeError as err:
                if i < len(lines) - 1 and any(lines[i + 1 :]):
                    raise ConfigError("--resume", f"{journal}: line {i + 1}: {err}") from None
                self.notes.append(f"{journal}: a torn last line was dropped (its run is replayed)")
        sizes = entries[-1].sizes if entries else {}
        self._check_journal(journal, entries)
        for name in DATA_FILES:
            path = self.out / name
            if path.exists():
                cut = sizes.get(name, 0)
                if path.stat().st_size > cut:
                    self.notes.append(f"{name}: {path.stat().st_size - cut} bytes of an "
                                      "unfinished run removed")  # fmt: skip
                with path.open("r+b") as f:
                    f.truncate(cut)
        try:  # who played the runs kept, and what their wire lost: kept beside ours
            before = json.loads((self.out / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            before = {}
        if isinstance(before, dict):
            self._earlier = {k: before[k] for k in ("transport", "wire") if k in before}
        with journal.open("w", encoding="utf-8") as f:  # without a torn line
            f.writelines(msgspec.json.encode(e).decode() + "\n" for e in entries)
        self._entries = len(entries)
        for e in entries:
            self.done.add((e.condition, e.seed))
            self.extra.setdefault("world", {})[e.run_id] = e.world
            self.departures.extend(e.departures)
        games = self.out / "games.csv"
        if games.exists() and games.stat().st_size > 0:
            try:
                rows = read_games(games)
            except ValueError as err:  # a folder of an older version, journaled without digests
                raise ConfigError("--resume", str(err)) from None
            played = {(r.condition, r.seed) for r in rows}
            if played - self.done:  # rows of a run the journal does not list as finished
                extra = ", ".join(f"{c} seed {s}" for c, s in sorted(played - self.done))
                raise ConfigError("--resume", f"{games}: rows of {extra}, which {journal} "
                                  "does not list as finished (a line deleted?)")  # fmt: skip
            for row in rows:
                self._count(row)
        self._count_events(self.out / "events.jsonl")
        if self.done:
            kept = ", ".join(f"{c} seed {s}" for c, s in sorted(self.done))
            self.notes.append(f"{len(self.done)} finished run(s) kept: {kept}")

    def _check_journal(self, journal: Path, entries: Sequence[JournalEntry]) -> None:
        """Each journal entry against the data files, changing nothing: the entries in
        order (``index``), sizes that never shrink, every file the journal has bytes of
        present and at least that long, and its bytes up to each entry's size hashing to
        that entry's digest. Leaves each file's running digest at the last entry's size,
        for the entries this writer appends."""
        for k, e in enumerate(entries):
            if e.index not in (-1, k):
                raise ConfigError("--resume", f"{journal}: line {k + 1} is entry {e.index}, "
                                  f"expected {k} (a line deleted or moved?)")  # fmt: skip
        for name in DATA_FILES:
            path, done = self.out / name, 0
            marks = [(k, e.sizes.get(name, 0), e.digests.get(name)) for k, e in enumerate(entries)]
            if marks and marks[-1][1] > 0 and not path.is_file():
                raise ConfigError("--resume", f"{path} is missing: {journal} says its first "
                                  f"{marks[-1][1]} bytes hold finished runs")  # fmt: skip
            if marks and path.is_file() and path.stat().st_size < marks[-1][1]:
                raise ConfigError("--resume", f"{path} is shorter ({path.stat().st_size} bytes) "
                                  f"than {journal} says ({marks[-1][1]})")  # fmt: skip
            h = hashlib.sha256()
            with path.open("rb") if path.is_file() else contextlib.nullcontext() as f:
                for k, size, digest in marks:
                    if size < done:
                        raise ConfigError("--resume", f"{journal}: line {k + 1}: {name} "
                                          f"shrinks to {size} bytes from {done}")  # fmt: skip
                    if f is not None:
                        _hash_into(h, f, size - done)
                    done = size
                    if digest is not None and h.hexdigest() != digest:
                        raise ConfigError("--resume", f"{path}: its first {size} bytes are not "
                                          f"what {journal} line {k + 1} recorded (the file "
                                          "was changed since it was written)")  # fmt: skip
            self._digests[name], self._hashed[name] = h, done

    def _open(self) -> None:
        """The data files, appended to (their headers written if they are new)."""

        def open_csv(name: str, header: Sequence[str]) -> tuple[IO[str], Any]:
            path = self.out / name
            fresh = not path.exists() or path.stat().st_size == 0
            if not fresh:  # resumed: the columns must be these (a folder of another version)
                with path.open(encoding="utf-8", newline="") as f:
                    have = next(csv.reader(f), [])
                if tuple(have) != tuple(header):
                    raise ConfigError("--resume", f"{path}: columns {have}, expected "
                                      f"{list(header)} (written by another version?)")  # fmt: skip
            f = path.open("a", encoding="utf-8", newline="")
            w = csv.writer(f, lineterminator="\n")
            if fresh:
                w.writerow(header)
            return f, w

        self._games, self._csv = open_csv("games.csv", GAME_COLUMNS)
        self._metrics, self._metrics_csv = open_csv("metrics.csv", METRIC_COLUMNS)
        self._states, self._states_csv = open_csv("states.csv", STATE_COLUMNS)
        self._events: IO[str] = (self.out / "events.jsonl").open("a", encoding="utf-8")
        self._ledger: IO[str] = (self.out / "ledger.jsonl").open("a", encoding="utf-8")

    def end_run(
        self, condition: str, seed: int, run_id: str, world: Mapping[str, Any],
        departures: Sequence[Departure] = (),
    ) -> None:  # fmt: skip
        """A (condition, seed) run is complete: make it durable and journal it."""
        self.extra.setdefault("world", {})[run_id] = dict(world)
        lost = [DepartureRow(condition, seed, d.agent, d.run_id, d.game, d.what)
                for d in departures]  # fmt: skip
        self.departures.extend(lost)
        self.flush()
        sizes = {n: (self.out / n).stat().st_size for n in DATA_FILES if (self.out / n).exists()}
        for name, size in sizes.items():  # each digest grows by the bytes since the last entry
            h = self._digests.setdefault(name, hashlib.sha256())
            with (self.out / name).open("rb") as f:
                f.seek(self._hashed.get(name, 0))
                _hash_into(h, f, size - self._hashed.get(name, 0))
            self._hashed[name] = size
        digests = {name: self._digests[name].hexdigest() for name in sizes}
        entry = JournalEntry(condition, seed, run_id, _jsonable(dict(world)), sizes, lost,
                             digests, self._entries)  # fmt: skip
        self._entries += 1
        with (self.out / JOURNAL).open("a", encoding="utf-8") as f:
            f.write(msgspec.json.encode(entry).decode() + "\n")
            f.flush()
            if self.durable:
                os.fsync(f.fileno())

    def absorb(self, part: Path) -> None:
        """Append a finished run written in ``part`` (its own folder, by a worker of
        ``--jobs``) as if it had been written here: the same bytes, the same totals and
        the same journal line, so the order of absorbing, not of finishing, decides."""
        [entry] = [_JOURNAL.decode(line) for line in _lines(part / JOURNAL)]
        games = part / "games.csv"
        for row in read_games(games) if games.stat().st_size else []:
            self._count(row)
        self._count_events(part / "events.jsonl")
        for name, handle in (
            ("games.csv", self._games),
            ("metrics.csv", self._metrics),
            ("states.csv", self._states),
            ("events.jsonl", self._events),
            ("ledger.jsonl", self._ledger),
        ):
            lines = _lines(part / name)
            handle.writelines(lines[1:] if name.endswith(".csv") else lines)  # fmt: skip
        departures = [Departure(d.agent, d.run_id, d.game, d.what) for d in entry.departures]
        self.end_run(entry.condition, entry.seed, entry.run_id, entry.world, departures)

    # -- sinks for one (condition, seed) run ---------------------------------------

    def event(self, condition: str, seed: int, game: int, event: Event) -> None:
        self._events.write(_JSON.encode(_EventLine(condition, seed, game, event)).decode() + "\n")
        self._count_event(condition, seed, event)

    def _count_event(self, condition: str, seed: int, event: Event) -> None:
        """Offers, answers and settlements, per (mentor, observer) pair of a run."""
        if isinstance(event, Offer):
            pair = (event.mentor, event.observer)
            self._offered[(condition, seed, event.contract_id)] = pair
            self._pair(condition, seed, pair).offers += 1
        elif isinstance(event, Answer):
            known = self._offered.get((condition, seed, event.contract_id))
            if known is not None:
                tot = self._pair(condition, seed, known)
                tot.accepted += event.accepted
                tot.reasons[str(event.reason)] = tot.reasons.get(str(event.reason), 0) + 1
                tot.last = str(event.reason)
        elif isinstance(event, Settled):
            c = event.contract
            tot = self._pair(condition, seed, (c.mentor, c.observer))
            tot.earned += float(fmt_float(event.paid))
            tot.honored += event.outcome == State.HONORED
            tot.cheated += event.outcome == State.CHEATED

    def _pair(self, condition: str, seed: int, pair: tuple[str, str]) -> _PairTotals:
        return self._pairs.setdefault((condition, seed, *pair), _PairTotals())

    def _count_events(self, path: Path) -> None:
        """The pairs' totals of events already written (a resumed or absorbed run)."""
        if not path.exists():
            return
        for line in _lines(path):
            e = _EVENT_LINE.decode(line)
            self._count_event(e.condition, e.seed, e.event)

    def ledger_entry(self, condition: str, seed: int, entry: Entry) -> None:
        self._ledger.write(entry_json(entry, condition=condition, seed=seed) + "\n")

    def games(self, condition: str, seed: int, game: int, records: Iterable[AgentGame]) -> None:
        """Append one game's rows and make them durable."""
        for r in records:
            run_key = (condition, seed, r.agent)
            cum = self._cum[run_key] = self._cum.get(run_key, 0.0) + r.net  # exact, in the run
            row = GameRow(
                condition=condition, seed=seed, game=game, agent=r.agent, kind=r.kind,
                role=r.role, steps=r.steps, env_return=r.env_return, paid=r.paid,
                received=r.received, net=r.net, offers=r.offers, accepted=r.accepted,
                honored=r.honored, cheated=r.cheated, demonstrated=r.demonstrated,
                start_state=r.start_state, end_state=r.end_state, terminal=r.terminal,
                noops=r.noops, cum_net=cum, balance=r.balance,
            )  # fmt: skip
            self._count(row)
            self._csv.writerow(_cells(row))
            for key in sorted(r.metrics):
                self._metrics_csv.writerow(
                    (condition, seed, game, r.agent, key, fmt_float(r.metrics[key]))
                )
            if r.maps and self.record_agent in ("", r.agent):
                self._write_maps(condition, seed, game, r.agent, r.maps)
        self.flush()

    def _count(self, row: GameRow) -> None:
        """Add one row to its run's totals for the summary, as the row reads in the file
        (12 significant digits): a resumed folder, which reads its finished runs back,
        sums exactly what an uninterrupted one does."""
        tot = self._totals.setdefault((row.condition, row.seed, row.agent), _RunTotals())
        self._kinds[row.condition, row.agent] = str(row.kind)  # a condition may change it
        tot.cum_net += float(fmt_float(row.net))
        tot.env_return += float(fmt_float(row.env_return))
        tot.paid += float(fmt_float(row.paid))
        tot.received += float(fmt_float(row.received))
        tot.offers += row.offers
        tot.accepted += row.accepted
        tot.honored += row.honored
        tot.cheated += row.cheated
        tot.games += 1
        if row.terminal:
            tot.terminal_states[row.end_state] = tot.terminal_states.get(row.end_state, 0) + 1

    def _write_maps(
        self, condition: str, seed: int, game: int, agent: str, maps: Mapping[str, Sequence[float]]
    ) -> None:
        """Per-state values (fig3): a row per state and map, states in order, maps by name
        (the world checked that each map holds one value per state of the agent)."""
        w = self._states_csv
        n_cells = len(self.cells) or 1
        names = sorted(maps)
        for s in range(len(maps[names[0]])):
            cell = self.cells[s % n_cells] if self.cells else (-1, -1)
            key = (condition, seed, game, agent, s, cell[0], cell[1], s // n_cells)
            for k in names:
                w.writerow((*key, k, fmt_float(float(maps[k][s]))))

    def _files(self) -> list[IO[str]]:
        return [self._games, self._events, self._ledger, self._metrics, self._states]

    def flush(self) -> None:
        for f in self._files():
            f.flush()
            if self.durable:
                os.fsync(f.fileno())

    # -- summary -------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        """Per condition and agent: final cumulative net reward, mean ± s.d. over seeds."""
        out: dict[str, Any] = {**self.meta, "status": self.run_status, "conditions": {}}
        out["departures"] = [msgspec.structs.asdict(d) for d in self.departures]
        conds: dict[str, dict[str, list[_RunTotals]]] = {}
        for (cond, _seed, agent), tot in sorted(self._totals.items()):
            conds.setdefault(cond, {}).setdefault(agent, []).append(tot)
        for cond, agents in conds.items():
            block: dict[str, Any] = {}
            combined: list[float] = []
            for agent, runs in agents.items():
                finals = [t.cum_net for t in runs]
                block[agent] = {
                    "kind": self._kinds.get((cond, agent), ""),
                    "seeds": len(runs),
                    "games": runs[0].games,
                    "cum_net_mean": _mean(finals),
                    "cum_net_sd": _sd(finals),
                    "env_return_mean": _mean([t.env_return for t in runs]),
                    "paid_mean": _mean([t.paid for t in runs]),
                    "received_mean": _mean([t.received for t in runs]),
                    "offers": sum(t.offers for t in runs),
                    "accepted": sum(t.accepted for t in runs),
                    "honored": sum(t.honored for t in runs),
                    "cheated": sum(t.cheated for t in runs),
                    "terminal_states": _merge_counts([t.terminal_states for t in runs]),
                }
                combined = (
                    [a + b for a, b in zip(combined, finals, strict=True)] if combined else finals
                )
            block[COMBINED] = {"cum_net_mean": _mean(combined), "cum_net_sd": _sd(combined)}
            out["conditions"][cond] = block
        out["market"] = self._market()
        out.update(self.extra)
        if isinstance(t := self._earlier.get("transport"), str) and "transport" in out:
            seen = [x for x in t.split(", ") if x]  # e.g. "zenoh", then "in-process": both
            out["transport"] = ", ".join([*seen, *[x for x in [out["transport"]] if x not in seen]])
        if isinstance(w := self._earlier.get("wire"), dict):
            out["wire"] = _add_counts(w, out["wire"]) if isinstance(out.get("wire"), dict) else w
        return out

    def _market(self) -> dict[str, list[dict[str, Any]]]:
        """Per condition, per (mentor, observer) pair that met: offers received, answers by
        reason, accepted, earned (mean over seeds), honored, cheated, and in how many
        seeds the mentor's last answer to that observer was ``distrust``."""
        grouped: dict[str, dict[tuple[str, str], list[_PairTotals]]] = {}
        for (cond, _seed, mentor, observer), tot in sorted(self._pairs.items()):
            grouped.setdefault(cond, {}).setdefault((mentor, observer), []).append(tot)
        return {
            cond: [
                {
                    "mentor": mentor,
                    "observer": observer,
                    "seeds": len(runs),
                    "offers": sum(t.offers for t in runs),
                    "accepted": sum(t.accepted for t in runs),
                    "answers": _merge_reasons([t.reasons for t in runs]),
                    "earned_mean": _mean([t.earned for t in runs]),
                    "honored": sum(t.honored for t in runs),
                    "cheated": sum(t.cheated for t in runs),
                    "distrusting_seeds": sum(t.last == "distrust" for t in runs),
                }
                for (mentor, observer), runs in pairs.items()
            ]
            for cond, pairs in grouped.items()
        }

    def stopped(self, condition: str, seed: int, departures: Sequence[Departure]) -> None:
        """The run stops in (condition, seed), unfinished (not journaled: ``--resume``
        plays it again), because of ``departures``."""
        self.status = "stopped"
        self.departures.extend(DepartureRow(condition, seed, d.agent, d.run_id, d.game, d.what)
                               for d in departures)  # fmt: skip

    @property
    def run_status(self) -> str:
        """``running``; ``complete``; ``degraded`` (complete, but an agent was lost on the
        way or fell silent: see ``departures``); ``stopped`` (ended early by the lost-agent
        policy); ``interrupted`` (a crash or a signal: ``--resume`` finishes it)."""
        lost = any(d.what in ("lost", "silent") for d in self.departures)
        return "degraded" if self.status == "complete" and lost else self.status

    def write_summary(self) -> dict[str, Any]:
        summary = _jsonable(self.summary())
        _write_summary(self.out, summary)
        return dict(summary)

    def close(self) -> None:
        try:
            self.flush()
            for f in self._files():
                f.close()
        finally:
            if self._lock >= 0:  # once: the number may name another file after
                os.close(self._lock)
                self._lock = -1


def _mean(xs: Sequence[float]) -> float:
    return statistics.fmean(xs) if xs else float("nan")


def _sd(xs: Sequence[float]) -> float:
    return statistics.stdev(xs) if len(xs) > 1 else 0.0


def _merge_reasons(counts: Iterable[Mapping[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[k] = out.get(k, 0) + v
    return dict(sorted(out.items()))


def _merge_counts(counts: Iterable[Mapping[int, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[str(k)] = out.get(str(k), 0) + v
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))
