"""The results folder (DESIGN.md §4): games.csv, events.jsonl, ledger.jsonl, summary.json.

Rows are appended and flushed at the end of every game, so a crashed run keeps every
finished game and its ledger. Nothing time-dependent goes into ``games.csv`` or
``events.jsonl``: the same config and seed give byte-identical files, whichever
transport ran them.
"""

from __future__ import annotations

import csv
import json
import math
import os
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgspec

from protocol.errors import split_validation
from protocol.messages import Event, Kind
from world_server.game import AgentGame
from world_server.ledger import Entry, entry_json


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
RESULT_FILES = (
    "games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv", "states.csv", "summary.json",
    "config.toml",
)  # fmt: skip
METRIC_COLUMNS = ("condition", "seed", "game", "agent", "metric", "value")
STATE_COLUMNS = ("condition", "seed", "game", "agent", "state", "row", "col", "aux")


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
        raise ValueError(
            f"{path}: missing column(s) {', '.join(missing) or '-'}; "
            f"unknown column(s) {', '.join(extra) or '-'} (expected {', '.join(GAME_COLUMNS)})"
        )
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


class ResultsWriter:
    """Owns the results folder of one experiment invocation."""

    def __init__(self, out: Path, config_toml: str, meta: Mapping[str, Any]) -> None:
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        for name in RESULT_FILES:
            (out / name).unlink(missing_ok=True)
        (out / "config.toml").write_text(config_toml, encoding="utf-8")
        self.meta = dict(meta)
        self._games: IO[str] = (out / "games.csv").open("w", encoding="utf-8", newline="")
        self._csv = csv.writer(self._games, lineterminator="\n")
        self._csv.writerow(GAME_COLUMNS)
        self._events: IO[str] = (out / "events.jsonl").open("w", encoding="utf-8")
        self._ledger: IO[str] = (out / "ledger.jsonl").open("w", encoding="utf-8")
        self._metrics: IO[str] = (out / "metrics.csv").open("w", encoding="utf-8", newline="")
        self._metrics_csv = csv.writer(self._metrics, lineterminator="\n")
        self._metrics_csv.writerow(METRIC_COLUMNS)
        self._states: IO[str] | None = None
        self._state_keys: tuple[str, ...] = ()
        self.cells: tuple[tuple[int, int], ...] = ()
        self._totals: dict[tuple[str, int, str], _RunTotals] = {}
        self._kinds: dict[str, str] = {}
        self.extra: dict[str, Any] = {}
        self.flush()

    # -- sinks for one (condition, seed) run ---------------------------------------

    def event(self, condition: str, seed: int, game: int, event: Event) -> None:
        self._events.write(_JSON.encode(_EventLine(condition, seed, game, event)).decode() + "\n")

    def ledger_entry(self, condition: str, seed: int, entry: Entry) -> None:
        self._ledger.write(entry_json(entry, condition=condition, seed=seed) + "\n")

    def games(self, condition: str, seed: int, game: int, records: Iterable[AgentGame]) -> None:
        """Append one game's rows and make them durable."""
        for r in records:
            tot = self._totals.setdefault((condition, seed, r.agent), _RunTotals())
            self._kinds[r.agent] = str(r.kind)
            tot.cum_net += r.net
            tot.env_return += r.env_return
            tot.paid += r.paid
            tot.received += r.received
            tot.offers += r.offers
            tot.accepted += r.accepted
            tot.honored += r.honored
            tot.cheated += r.cheated
            tot.games += 1
            if r.terminal:
                tot.terminal_states[r.end_state] = tot.terminal_states.get(r.end_state, 0) + 1
            row = GameRow(
                condition=condition, seed=seed, game=game, agent=r.agent, kind=r.kind,
                role=r.role, steps=r.steps, env_return=r.env_return, paid=r.paid,
                received=r.received, net=r.net, offers=r.offers, accepted=r.accepted,
                honored=r.honored, cheated=r.cheated, demonstrated=r.demonstrated,
                start_state=r.start_state, end_state=r.end_state, terminal=r.terminal,
                noops=r.noops, cum_net=tot.cum_net, balance=r.balance,
            )  # fmt: skip
            self._csv.writerow(_cells(row))
            for key in sorted(r.metrics):
                self._metrics_csv.writerow(
                    (condition, seed, game, r.agent, key, fmt_float(r.metrics[key]))
                )
            if r.maps:
                self._write_maps(condition, seed, game, r.agent, r.maps)
        self.flush()

    def _write_maps(
        self, condition: str, seed: int, game: int, agent: str, maps: Mapping[str, Sequence[float]]
    ) -> None:
        """Per-state values (fig3) as long rows: one per state, one column per map."""
        if self._states is None:
            self._state_keys = tuple(sorted(maps))
            self._states = (self.out / "states.csv").open("w", encoding="utf-8", newline="")
            csv.writer(self._states, lineterminator="\n").writerow(STATE_COLUMNS + self._state_keys)
        w = csv.writer(self._states, lineterminator="\n")
        n_cells = len(self.cells) or 1
        n = len(next(iter(maps.values())))
        for s in range(n):
            cell = self.cells[s % n_cells] if self.cells else (-1, -1)
            vals = [fmt_float(float(maps[k][s])) if k in maps else "" for k in self._state_keys]
            w.writerow((condition, seed, game, agent, s, cell[0], cell[1], s // n_cells, *vals))

    def _files(self) -> list[IO[str]]:
        files = [self._games, self._events, self._ledger, self._metrics]
        return files + ([self._states] if self._states is not None else [])

    def flush(self) -> None:
        for f in self._files():
            f.flush()
            os.fsync(f.fileno())

    # -- summary -------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        """Per condition and agent: final cumulative net reward, mean ± s.d. over seeds."""
        out: dict[str, Any] = {**self.meta, "conditions": {}}
        conds: dict[str, dict[str, list[_RunTotals]]] = {}
        for (cond, _seed, agent), tot in sorted(self._totals.items()):
            conds.setdefault(cond, {}).setdefault(agent, []).append(tot)
        for cond, agents in conds.items():
            block: dict[str, Any] = {}
            combined: list[float] = []
            for agent, runs in agents.items():
                finals = [t.cum_net for t in runs]
                block[agent] = {
                    "kind": self._kinds.get(agent, ""),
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
            block["_combined"] = {"cum_net_mean": _mean(combined), "cum_net_sd": _sd(combined)}
            out["conditions"][cond] = block
        out.update(self.extra)
        return out

    def write_summary(self) -> dict[str, Any]:
        summary = _jsonable(self.summary())
        tmp = self.out / "summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        tmp.replace(self.out / "summary.json")
        return dict(summary)

    def close(self) -> None:
        self.flush()
        for f in self._files():
            f.close()


def _mean(xs: Sequence[float]) -> float:
    return statistics.fmean(xs) if xs else float("nan")


def _sd(xs: Sequence[float]) -> float:
    return statistics.stdev(xs) if len(xs) > 1 else 0.0


def _merge_counts(counts: Iterable[Mapping[int, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[str(k)] = out.get(str(k), 0) + v
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))
