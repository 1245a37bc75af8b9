"""``ail plot DIR``: PNG figures from a results folder (docs/DESIGN.md §2 "Results", §4).

Three layers, each testable alone:

1. **Loading** — :func:`load_results` reads ``config.toml``, ``games.csv``,
   ``metrics.csv`` and (if present) ``states.csv`` into typed rows; a bad file raises
   :class:`PlotError` naming the file, the line and the column.
2. **Aggregation** — small pure functions from rows to numbers (mean ± s.d. over seeds,
   end-state shares, totals per run, ...). The s.d. is the sample s.d. (n − 1), 0 for a
   single seed, as in ``summary.json``.
3. **Figures** — one ``plot_<figure>(results) -> {panel: Figure}`` per shape of results,
   chosen by what the results contain (:func:`figure_kind`), not by the experiment's
   name (any other shape gets :func:`plot_generic`: conditions overlaid); every
   experiment also gets its domain's map (:func:`map_figure`). :func:`plot_results`
   saves them as ``<experiment>_<panel>.png`` and removes that experiment's figures an
   earlier run left and this one did not write; :func:`plot_map` draws any domain.

matplotlib is the optional extra ``plot``: it is imported only when a figure is drawn,
and Figures are built with the object API on the Agg canvas (no pyplot, no global
state), so the rest of ``ail`` works without it.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import sys
import textwrap
import tomllib
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Literal

import numpy as np

from ail.config import AgentConfig, ConfigError, ExperimentConfig, parse_experiment
from ail.results import METRIC_COLUMNS, STATE_COLUMNS, GameRow
from ail.results import read_games as read_game_rows
from mdp.domain import ACTIONS, DELTAS, Domain, MapError, load_domain
from mdp.model import FloatArray
from mdp.registry import UnknownNameError

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.colors import Colormap
    from matplotlib.figure import Figure

__all__ = [
    "PANELS",
    "GameRow",
    "MetricRow",
    "PlotDependencyError",
    "PlotError",
    "PlotWarning",
    "Results",
    "StateRow",
    "add_plot_parser",
    "by_demos",
    "cmd_plot",
    "combined_cumulative",
    "combined_final",
    "cumulative_by_agent",
    "cumulative_by_condition",
    "draw_domain",
    "end_state_label",
    "end_state_shares",
    "figure_kind",
    "final_cumulative",
    "load_results",
    "map_figure",
    "mean_net_per_game",
    "mean_sd",
    "metric_by_demos",
    "one_shot_payoffs",
    "payoff_agents",
    "payoff_matrix_figure",
    "plot_fig2b",
    "plot_fig2c",
    "plot_fig2d",
    "plot_fig3",
    "plot_fig4",
    "plot_flags",
    "plot_generic",
    "plot_map",
    "plot_results",
    "run_totals",
    "settings_of",
    "sign_color",
    "state_grid",
    "warp_targets",
]

DPI = 120
LAST_GAMES = 50  # fig2b: where the observer ends up once it has settled
EXTRA_HINT = "pip install 'active-imitation[plot]'"

Stats = tuple[FloatArray, FloatArray]
"""Mean and s.d. over seeds, one entry per game index (or per x value)."""
Summary = tuple[float, float]
"""Mean and s.d. over seeds of one number per run."""


class PlotError(ValueError):
    """A results folder that cannot be plotted: which file, where, and what was wrong."""


class PlotWarning(UserWarning):
    """Something a figure cannot show (e.g. a game the run never reached); drawn as a
    gap, and said."""


class PlotDependencyError(RuntimeError):
    """matplotlib (the optional extra ``plot``) is not installed."""


# ---------------------------------------------------------------------------------------
# 1. Loading
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MetricRow:
    """One ``metrics.csv`` row: a per-game number of one observer."""

    condition: str
    seed: int
    game: int
    agent: str
    metric: str
    value: float


@dataclass(frozen=True, slots=True)
class StateRow:
    """One ``states.csv`` row: the per-state maps of one observer after one game."""

    condition: str
    seed: int
    game: int
    agent: str
    row: int
    col: int
    aux: int
    values: Mapping[str, float]


@dataclass(frozen=True)
class Results:
    """A results folder, loaded. ``domain`` is None when the map cannot be loaded."""

    path: Path
    name: str
    config: Mapping[str, Any]
    games: tuple[GameRow, ...]
    experiment: ExperimentConfig | None = field(default=None, compare=False)
    metrics: tuple[MetricRow, ...] = ()
    states: tuple[StateRow, ...] = ()
    domain: Domain | None = field(default=None, compare=False)


_STATE_KEYS = STATE_COLUMNS


class _Reader:
    """Rows of one CSV file with typed field access whose errors say file, line, column."""

    def __init__(self, path: Path, required: Sequence[str]) -> None:
        self.path = path
        self._file = path.open(encoding="utf-8", newline="")
        self._rows = csv.DictReader(self._file)
        have = self._rows.fieldnames or []
        missing = [c for c in required if c not in have]
        if missing:
            self._file.close()
            raise PlotError(
                f"{path}: missing column(s) {', '.join(missing)} in the header; "
                f"expected at least {', '.join(required)}, got {', '.join(have) or 'nothing'}"
            )
        self.columns: tuple[str, ...] = tuple(have)
        self.line = 1

    def __iter__(self) -> Iterator[dict[str, str]]:
        try:
            for row in self._rows:
                self.line = self._rows.line_num
                yield row
        finally:
            self._file.close()

    def _bad(self, key: str, what: str, text: object) -> PlotError:
        return PlotError(f"{self.path}:{self.line}: column {key!r}: expected {what}, got {text!r}")

    def text(self, row: Mapping[str, str | None], key: str) -> str:
        v = row.get(key)
        if v is None:
            raise self._bad(key, "a value", "a short row")
        return v

    def integer(self, row: Mapping[str, str | None], key: str) -> int:
        v = self.text(row, key)
        try:
            return int(v)
        except ValueError:
            raise self._bad(key, "an integer", v) from None

    def index(self, row: Mapping[str, str | None], key: str) -> int:
        """A seed, game or state number: an integer >= 0."""
        v = self.integer(row, key)
        if v < 0:
            raise self._bad(key, "an integer >= 0", v)
        return v

    def number(self, row: Mapping[str, str | None], key: str) -> float:
        v = self.text(row, key)
        try:
            return float(v)
        except ValueError:
            raise self._bad(key, "a number", v) from None


def read_games(path: Path) -> tuple[GameRow, ...]:
    """``games.csv``, read by the one definition of its columns (``ail.results.GameRow``)."""
    try:
        return tuple(read_game_rows(path))
    except ValueError as err:
        raise PlotError(str(err)) from None


def read_metrics(path: Path) -> tuple[MetricRow, ...]:
    r = _Reader(path, METRIC_COLUMNS)
    return tuple(
        MetricRow(
            r.text(row, "condition"),
            r.index(row, "seed"),
            r.index(row, "game"),
            r.text(row, "agent"),
            r.text(row, "metric"),
            r.number(row, "value"),
        )
        for row in r
    )


def read_states(path: Path) -> tuple[StateRow, ...]:
    """Per-state maps: the long rows of one (condition, seed, game, agent, state) as one
    row of values by map name, in the file's order."""
    r = _Reader(path, _STATE_KEYS)
    out: dict[tuple[str, int, int, str, int], tuple[tuple[int, int, int], dict[str, float]]] = {}
    for row in r:
        key = (r.text(row, "condition"), r.index(row, "seed"), r.index(row, "game"),
               r.text(row, "agent"), r.index(row, "state"))  # fmt: skip
        if key not in out:
            out[key] = ((r.integer(row, "row"), r.integer(row, "col"), r.index(row, "aux")), {})
        out[key][1][r.text(row, "map")] = r.number(row, "value")
    return tuple(
        StateRow(cond, seed, game, agent, *where, values)
        for (cond, seed, game, agent, _), (where, values) in out.items()
    )


def _load_domain(config: Mapping[str, Any]) -> Domain | None:
    """The experiment's map, for walls, terminals and labels; None when it is not found
    (e.g. a relative ``.map`` path from another working directory): figures then go
    without map decorations rather than fail."""
    name = config.get("domain")
    if not isinstance(name, str):
        return None
    try:
        return load_domain(name)
    except (MapError, UnknownNameError, FileNotFoundError, OSError):
        return None


def load_results(results_dir: Path) -> Results:
    """Read a results folder; only ``games.csv`` is required."""
    if not results_dir.is_dir():
        why = "a file, not a folder" if results_dir.exists() else "no such folder"
        raise PlotError(f"{results_dir}: not a results folder ({why})")
    games_csv = results_dir / "games.csv"
    if not games_csv.is_file():
        raise PlotError(f"{results_dir}: no games.csv; run `ail sim EXPERIMENT --out DIR` first")
    config: dict[str, Any] = {}
    cfg_path = results_dir / "config.toml"
    if cfg_path.is_file():
        try:
            config = tomllib.loads(cfg_path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as err:
            raise PlotError(f"{cfg_path}: not valid TOML: {err}") from err
    name = config.get("name")
    if not isinstance(name, str) or not name:
        name = results_dir.resolve().name
    experiment = None
    if cfg_path.is_file():
        with contextlib.suppress(ConfigError):  # an older layout: figures without settings
            experiment = parse_experiment(cfg_path.read_text(encoding="utf-8"))
    metrics_csv, states_csv = results_dir / "metrics.csv", results_dir / "states.csv"
    return Results(
        path=results_dir,
        name=name,
        config=config,
        games=read_games(games_csv),
        experiment=experiment,
        metrics=read_metrics(metrics_csv) if metrics_csv.is_file() else (),
        states=read_states(states_csv) if states_csv.is_file() else (),
        domain=_load_domain(config),
    )


# ---------------------------------------------------------------------------------------
# 2. Aggregation (pure)
# ---------------------------------------------------------------------------------------


def _unique(xs: Iterator[str] | Sequence[str]) -> list[str]:
    """Distinct values in order of first appearance (conditions, agents as in the file)."""
    return list(dict.fromkeys(xs))


def conditions_of(rows: Sequence[GameRow]) -> list[str]:
    return _unique(r.condition for r in rows)


def agents_of(rows: Sequence[GameRow]) -> list[str]:
    return _unique(r.agent for r in rows)


def seeds_of(rows: Sequence[GameRow], condition: str | None = None) -> list[int]:
    return sorted({r.seed for r in rows if condition is None or r.condition == condition})


def observer_of(rows: Sequence[GameRow]) -> str:
    """The agent whose learning a single-observer figure shows: the first of kind
    ``observer``, else the first that observes (``both``), else the first agent."""
    for kind in ("observer", "both"):
        for r in rows:
            if r.kind == kind:
                return r.agent
    if not rows:
        raise PlotError("games.csv has no rows")
    return rows[0].agent


def mean_sd(runs: Sequence[Sequence[float] | FloatArray]) -> Stats:
    """Per index, mean and sample s.d. (n − 1) over runs; ragged runs and NaN entries
    count only where present, and the s.d. is 0 where fewer than two runs have a value."""
    width = max((len(r) for r in runs), default=0)
    table = np.full((len(runs), width), np.nan)
    for i, r in enumerate(runs):
        table[i, : len(r)] = np.asarray(r, dtype=np.float64)
    present = ~np.isnan(table)
    n = present.sum(axis=0)
    total = np.where(present, table, 0.0).sum(axis=0)
    mean = np.divide(total, n, out=np.full(width, np.nan), where=n > 0)
    dev = np.where(present, table - mean, 0.0)
    var = np.divide((dev**2).sum(axis=0), n - 1, out=np.zeros(width), where=n > 1)
    return mean, np.sqrt(var)


def _summary(values: Sequence[float]) -> Summary:
    """Mean and sample s.d. of one number per run (the runs are the seeds)."""
    mean, sd = mean_sd([[v] for v in values])
    return (float(mean[0]), float(sd[0])) if values else (math.nan, 0.0)


GameColumn = Literal["paid", "received", "net", "cum_net", "accepted"]


def per_seed_series(
    rows: Sequence[GameRow], condition: str, agent: str, column: GameColumn = "cum_net"
) -> dict[int, FloatArray]:
    """Per seed, ``column`` indexed by game (NaN for games missing from the file)."""
    out: dict[int, FloatArray] = {}
    sel = [r for r in rows if r.condition == condition and r.agent == agent]
    for seed in sorted({r.seed for r in sel}):
        mine = [r for r in sel if r.seed == seed]
        series = np.full(max(r.game for r in mine) + 1, np.nan)
        for r in mine:
            series[r.game] = float(getattr(r, column))
        out[seed] = series
    return out


def cumulative_by_condition(rows: Sequence[GameRow], agent: str) -> dict[str, Stats]:
    """Per condition, the agent's cumulative net reward after each game, mean ± s.d. over
    seeds (Fig. 2(b): env. return − payments made + payments received)."""
    return {
        c: mean_sd(list(per_seed_series(rows, c, agent).values()))
        for c in conditions_of(rows)
        if any(r.agent == agent and r.condition == c for r in rows)
    }


def cumulative_by_agent(rows: Sequence[GameRow], condition: str) -> dict[str, Stats]:
    """Per agent, cumulative net reward in one condition, mean ± s.d. over seeds (Fig. 4)."""
    sel = [r for r in rows if r.condition == condition]
    return {a: mean_sd(list(per_seed_series(sel, condition, a).values())) for a in agents_of(sel)}


def _combined_runs(rows: Sequence[GameRow], condition: str) -> list[FloatArray]:
    sel = [r for r in rows if r.condition == condition]
    runs: dict[int, FloatArray] = {}
    for a in agents_of(sel):
        for seed, series in per_seed_series(sel, condition, a).items():
            prev = runs.get(seed)
            if prev is None:
                runs[seed] = series
            else:
                n = min(prev.size, series.size)  # a crashed run: the games all agents have
                runs[seed] = prev[:n] + series[:n]
    return [runs[s] for s in sorted(runs)]


def combined_cumulative(rows: Sequence[GameRow], condition: str) -> Stats:
    """The summed cumulative net reward of all agents per seed, mean ± s.d. over seeds
    (Fig. 4's dashed line)."""
    return mean_sd(_combined_runs(rows, condition))


def _last(series: FloatArray) -> float:
    ok = series[~np.isnan(series)]
    return float(ok[-1]) if ok.size else math.nan


def combined_finals(rows: Sequence[GameRow], condition: str) -> list[float]:
    """Final combined cumulative net reward (all agents), one value per seed."""
    return [_last(s) for s in _combined_runs(rows, condition)]


def combined_final(rows: Sequence[GameRow], condition: str) -> Summary:
    """Final combined cumulative net reward (all agents), mean ± s.d. over seeds."""
    return _summary(combined_finals(rows, condition))


def final_cumulative(rows: Sequence[GameRow], agent: str) -> dict[str, Summary]:
    """Per condition, the agent's cumulative net reward after its last game, mean ± s.d."""
    return {
        c: _summary([_last(s) for s in per_seed_series(rows, c, agent).values()])
        for c in conditions_of(rows)
        if any(r.agent == agent and r.condition == c for r in rows)
    }


def run_totals(rows: Sequence[GameRow], agent: str, column: GameColumn) -> dict[str, Summary]:
    """Per condition, the per-run sum of ``column`` (e.g. total payments made),
    mean ± s.d. over seeds (Fig. 2(c))."""
    out: dict[str, Summary] = {}
    for c in conditions_of(rows):
        series = per_seed_series(rows, c, agent, column)
        if series:
            out[c] = _summary([float(np.nansum(s)) for s in series.values()])
    return out


def end_state_shares(
    rows: Sequence[GameRow], agent: str, last: int = LAST_GAMES
) -> dict[str, dict[int | None, float]]:
    """Per condition, where the agent's last ``last`` games of each run ended: the share
    of those games (pooled over seeds) ending in each terminal ``end_state``; key None =
    no terminal reached (step limit). Shares sum to 1 per condition."""
    out: dict[str, dict[int | None, float]] = {}
    for c in conditions_of(rows):
        counts: dict[int | None, int] = {}
        sel = [r for r in rows if r.condition == c and r.agent == agent]
        for seed in sorted({r.seed for r in sel}):
            mine = sorted((r for r in sel if r.seed == seed), key=lambda r: r.game)
            for r in mine[-last:]:
                key = r.end_state if r.terminal else None
                counts[key] = counts.get(key, 0) + 1
        total = sum(counts.values())
        if total:
            out[c] = {k: v / total for k, v in counts.items()}
    return out


def end_state_label(domain: Domain | None, end_state: int | None) -> str:
    """A terminal state as its map symbol and reward (``T (+3)``), or a fallback."""
    if end_state is None:
        return "no terminal\n(step limit)"
    if domain is None or domain.n_cells == 0:
        return f"state {end_state}"
    r, c = (int(x) for x in domain.cells[end_state % domain.n_cells])
    sym = domain.grid[r][c]
    spec = next((s for s in domain.legend if s.symbol == sym), None)
    if spec is not None and spec.kind == "terminal" and spec.reward is not None:
        return f"{sym} ({spec.reward:+g})\ncell ({r}, {c})"
    return f"{sym}, cell ({r}, {c})"


def by_demos(
    metrics: Sequence[MetricRow], agent: str, metric: str, condition: str
) -> tuple[dict[int, dict[int, float]], int]:
    """Per seed, demonstrations seen n -> ``metric`` at the first game with n of them
    (``demos_at_start``; the game index without it), and how many games were left out
    because their count is not a finite number (an agent's report, not a count)."""
    sel = [m for m in metrics if m.condition == condition and m.agent == agent]
    demos = {(m.seed, m.game): m.value for m in sel if m.metric == "demos_at_start"}
    per_seed: dict[int, dict[int, float]] = {}
    skipped = 0
    for m in sorted((m for m in sel if m.metric == metric), key=lambda m: (m.seed, m.game)):
        n = demos.get((m.seed, m.game), m.game)
        if not math.isfinite(n):
            skipped += 1
            continue
        per_seed.setdefault(m.seed, {}).setdefault(int(n), m.value)
    return per_seed, skipped


def metric_by_demos(
    metrics: Sequence[MetricRow], agent: str, metric: str, condition: str
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``metric`` against the number of demonstrations seen from the start state (Fig. 2(d)).

    Per seed, the value at the first game whose ``demos_at_start`` is n (the estimate
    after exactly n demonstrations); then mean ± s.d. over the seeds that reached n.
    Without a ``demos_at_start`` metric the game index is the x axis. Returns (x, mean, sd).
    """
    per_seed, skipped = by_demos(metrics, agent, metric, condition)
    if skipped:
        warnings.warn(PlotWarning(f"{agent} ({condition}): {skipped} game(s) left out of the "
                                  "figure: their demos_at_start is not a finite number"),
                      stacklevel=2)  # fmt: skip
    xs = sorted({x for d in per_seed.values() for x in d})
    runs = [[d.get(x, math.nan) for x in xs] for d in per_seed.values()]
    mean, sd = mean_sd(runs)
    return np.asarray(xs, dtype=np.float64), mean, sd


def mean_net_per_game(rows: Sequence[GameRow]) -> dict[str, dict[str, Summary]]:
    """Per condition and agent, the mean net reward per game of a run, mean ± s.d. over
    seeds: the measured payoff of each agent under each pairing of strategies."""
    out: dict[str, dict[str, Summary]] = {}
    for c in conditions_of(rows):
        sel = [r for r in rows if r.condition == c]
        out[c] = {
            a: _summary([float(np.nanmean(s)) for s in per_seed_series(sel, c, a, "net").values()])
            for a in agents_of(sel)
        }
    return out


def settings_of(res: Results, condition: str, agent: str) -> AgentConfig | None:
    """An agent's resolved settings under a condition (the experiment's table with the
    condition's overrides), None when the folder's config.toml cannot say."""
    cfg = res.experiment
    if cfg is None:
        return None
    try:
        cond = cfg.condition(condition)
    except KeyError:
        return None
    return next((a for a in cfg.agents_for(cond) if a.name == agent), None)


def state_grid(
    states: Sequence[StateRow],
    shape: tuple[int, int],
    key: str,
    *,
    condition: str,
    seed: int,
    agent: str,
    game: int,
    aux: int = 0,
) -> FloatArray:
    """One per-state map on the grid (row, col); NaN where no state has a value (walls,
    warps, cells of other ``aux`` layers)."""
    grid = np.full(shape, np.nan)
    for s in states:
        if (s.condition, s.seed, s.agent, s.game, s.aux) == (condition, seed, agent, game, aux):
            v = s.values.get(key)
            if v is not None and 0 <= s.row < shape[0] and 0 <= s.col < shape[1]:
                grid[s.row, s.col] = v
    return grid


@dataclass(frozen=True, slots=True)
class Route:
    """An observer's learned route: its greedy actions after one recorded game (the
    ``action`` map of ``states.csv``) followed from one of its starts, each step to the
    action's most likely successor under the map's dynamics, until a terminal (``ends =
    "terminal"``), a state visited before (``"loop"``), a state without an action
    (``"no action"``) or the map's ``max_steps``."""

    condition: str
    seed: int
    game: int
    agent: str
    states: tuple[int, ...]
    cells: tuple[tuple[int, int], ...]
    ends: str


def trace_route(
    T: Any, terminal: Any, actions: Sequence[int], start: int, max_steps: int
) -> tuple[list[int], str]:
    """The states from ``start`` taking ``actions[s]`` and its most likely successor in
    ``T`` (rows ``a * S + s``; ties: the lowest state), and why the route ends."""
    n = int(T.shape[1])
    path, seen, s = [start], {start}, start
    for _ in range(max_steps):
        if terminal[s]:
            return path, "terminal"
        a = int(actions[s])
        if a < 0:
            return path, "no action"
        lo, hi = T.indptr[a * n + s], T.indptr[a * n + s + 1]
        if lo == hi:
            return path, "terminal"
        s = int(T.indices[lo + int(np.argmax(T.data[lo:hi]))])
        path.append(s)
        if s in seen:
            return path, "loop"
        seen.add(s)
    return path, "max_steps"


def learned_routes(res: Results) -> list[Route]:
    """Every observer's learned route after the last recorded game of the first seed
    that recorded one, per condition (in the results' order) and start state; empty
    when no ``action`` map was recorded (``record_games``) or the map is unknown."""
    domain = res.domain
    rows = [s for s in res.states if "action" in s.values]
    if domain is None or not rows:
        return []
    seed = min(s.seed for s in rows)
    role_of = {(g.condition, g.agent): g.role for g in res.games}
    by_run: dict[tuple[str, str], list[StateRow]] = {}
    for s in rows:
        if s.seed == seed:
            by_run.setdefault((s.condition, s.agent), []).append(s)
    out: list[Route] = []
    for cond in conditions_of(res.games):
        for agent in sorted(a for c, a in by_run if c == cond):
            role = role_of.get((cond, agent))
            if role is None or role not in domain.roles:
                continue
            run = by_run[(cond, agent)]
            game = max(s.game for s in run)
            actions = np.full(domain.n_states(role), -1, dtype=np.int64)
            for s in run:
                if s.game == game and math.isfinite(s.values["action"]):
                    with contextlib.suppress(ValueError):
                        actions[domain.state_of(role, (s.row, s.col), s.aux)] = int(
                            s.values["action"]
                        )
            mdp = domain.mdp(role)
            for start in domain.starts(role)[0]:
                path, ends = trace_route(
                    mdp.T, mdp.terminal, actions.tolist(), int(start), domain.max_steps
                )
                cells = tuple(domain.cell_of(role, x) for x in path)
                out.append(Route(cond, seed, game, agent, tuple(path), cells, ends))
    return out


# ---------------------------------------------------------------------------------------
# 3. Figures
# ---------------------------------------------------------------------------------------


def _figure_class() -> type[Figure]:
    """matplotlib's Figure, imported on first use with a precise error if it is missing."""
    try:
        from matplotlib.figure import Figure
    except ImportError as err:
        raise PlotDependencyError(
            f"`ail plot` needs matplotlib, the optional extra 'plot' ({EXTRA_HINT}); "
            f"importing it failed: {err}"
        ) from err
    return Figure


def _new_figure(width: float, height: float) -> Figure:
    return _figure_class()(figsize=(width, height), dpi=DPI, layout="constrained")


FIG2B_STYLE: dict[str, tuple[str, str]] = {
    "side_payments": ("black", "side payments (Algs. 1, 2)"),
    "control": ("0.55", "control (mentor ignores offers)"),
}
AGENT_COLORS = ("black", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def _cond_label(c: str) -> str:
    return c.replace("_", " ")


def _fig2b_label(c: str) -> str:
    return FIG2B_STYLE[c][1] if c in FIG2B_STYLE else _cond_label(c)


def _fig2b_color(c: str, i: int) -> str:
    return FIG2B_STYLE[c][0] if c in FIG2B_STYLE else f"C{i % 10}"


def _seeds_text(rows: Sequence[GameRow]) -> str:
    counts = sorted({len(seeds_of(rows, c)) for c in conditions_of(rows)})
    n = str(counts[0]) if len(counts) == 1 else f"{counts[0]}–{counts[-1]}"
    return f"{n} seed{'s' if counts[-1] != 1 else ''}"


def _games_played(mean: FloatArray) -> FloatArray:
    return np.arange(1, mean.size + 1, dtype=np.float64)


def _curve(
    ax: Axes,
    stats: Stats,
    color: str,
    label: str,
    *,
    band: Literal["dashed", "shaded"],
    linestyle: str = "-",
) -> bool:
    """Mean line with ±1 s.d.; returns whether a band was drawn (some s.d. > 0)."""
    mean, sd = stats
    x = _games_played(mean)
    ax.plot(x, mean, color=color, lw=1.8, ls=linestyle, label=label)
    if not np.any(sd > 0):
        return False
    if band == "dashed":
        for sign in (1.0, -1.0):
            ax.plot(x, mean + sign * sd, color=color, lw=0.8, ls="--", alpha=0.8)
    else:
        ax.fill_between(x, mean - sd, mean + sd, color=color, alpha=0.15, lw=0)
    return True


def _sd_legend(ax: Axes, drew_band: bool, band: Literal["dashed", "shaded"]) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if drew_band:
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        proxy = (
            Line2D([], [], color="0.4", lw=0.8, ls="--")
            if band == "dashed"
            else Patch(color="0.4", alpha=0.15)
        )
        handles.append(proxy)
        labels.append("±1 s.d. over seeds")
    ax.legend(handles, labels, loc="best", fontsize=8, frameon=False)


def _domain_name(res: Results) -> str:
    return res.domain.name if res.domain is not None else str(res.config.get("domain", "?"))


def _heading(res: Results) -> str:
    """The experiment and its domain, once if they share a name."""
    d = _domain_name(res)
    return res.name if d == res.name else f"{res.name}, {d}"


def _grid_shape(n: int, max_cols: int = 4) -> tuple[int, int]:
    """Rows and columns of a near-square grid of ``n`` panels, at most ``max_cols`` wide."""
    if n < 1:
        raise ValueError(f"a grid needs at least one panel, got {n}")
    cols = min(n, max_cols, math.ceil(math.sqrt(n)))
    return math.ceil(n / cols), cols


def _panel_grid(fig: Figure, n: int, ncols: int, *, sharey: bool = True) -> list[Axes]:
    """``n`` axes in rows of ``ncols`` (the unused cells of the last row removed)."""
    nrows = math.ceil(n / ncols)
    grid = fig.subplots(nrows, ncols, sharey=sharey, squeeze=False)
    axes = [ax for row in grid for ax in row]
    for ax in axes[n:]:
        ax.remove()
    return axes[:n]


def _cumulative_panels(
    fig: Figure,
    rows: Sequence[GameRow],
    conditions: Sequence[str],
    *,
    combined: bool,
    ncols: int | None = None,
) -> list[Axes]:
    """One panel per condition (``ncols`` per row, default all in one row): each agent's
    cumulative net reward (and the agents' sum, dashed), mean over seeds with shaded
    ±1 s.d., shared y axis."""
    agents = agents_of(rows)
    axes = _panel_grid(fig, len(conditions), ncols or len(conditions))
    for k, (ax, c) in enumerate(zip(axes, conditions, strict=True)):
        drew = False
        per_agent = cumulative_by_agent(rows, c)
        for a, stats in per_agent.items():
            color = AGENT_COLORS[agents.index(a) % len(AGENT_COLORS)]
            drew |= _curve(ax, stats, color, a, band="shaded")
        if combined and len(per_agent) > 1:
            drew |= _curve(
                ax,
                combined_cumulative(rows, c),
                "tab:green",
                "combined",
                band="shaded",
                linestyle="--",
            )
        ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
        ax.set_title(_cond_label(c), fontsize=10)
        ax.set_xlabel("games played")
        if k % (ncols or len(conditions)) == 0:
            ax.set_ylabel("cumulative net reward\n(env. return − paid + received)")
        _sd_legend(ax, drew, "shaded")
    return axes


def plot_fig2b(res: Results) -> dict[str, Figure]:
    """Fig. 2(b): the observer's cumulative payment-adjusted reward per condition, and
    where its last games ended (the control settles on the low terminal)."""
    rows, obs = res.games, observer_of(res.games)
    conds = conditions_of(rows)
    fig = _new_figure(8.0, 5.0)
    ax = fig.subplots()
    drew = False
    for i, (c, stats) in enumerate(cumulative_by_condition(rows, obs).items()):
        drew |= _curve(ax, stats, _fig2b_color(c, i), _fig2b_label(c), band="dashed")
    ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
    ax.set_xlabel("games played")
    ax.set_ylabel("cumulative discounted reward − side payments")
    ax.set_title(
        f"Fig. 2(b), {_domain_name(res)}: {obs}'s cumulative reward, payments subtracted\n"
        f"mean over {_seeds_text(rows)}",
        fontsize=11,
    )
    _sd_legend(ax, drew, "dashed")
    figs = {"cumulative": fig}

    shares = end_state_shares(rows, obs)
    if shares:
        keys = sorted({k for s in shares.values() for k in s}, key=lambda k: (k is None, k or 0))
        fig2 = _new_figure(6.0, 4.0)
        ax2 = fig2.subplots()
        width = 0.8 / max(len(shares), 1)
        x = np.arange(len(keys), dtype=np.float64)
        for i, c in enumerate(conds):
            if c not in shares:
                continue
            h = [shares[c].get(k, 0.0) for k in keys]
            bars = ax2.bar(
                x + (i - (len(shares) - 1) / 2) * width,
                h,
                width,
                label=_fig2b_label(c),
                color=_fig2b_color(c, i),
                edgecolor="black",
                lw=0.5,
            )
            ax2.bar_label(bars, [f"{v:.0%}" for v in h], fontsize=7, padding=2)
        ax2.set_xticks(x, [end_state_label(res.domain, k) for k in keys], fontsize=8)
        ax2.set_ylim(0, 1.05)
        ax2.set_ylabel("share of games")
        ax2.set_xlabel("where the game ended")
        n_last = min(LAST_GAMES, max(r.game for r in rows) + 1)
        ax2.set_title(f"Fig. 2(b): where {obs} ended, last {n_last} games of each run", fontsize=10)
        ax2.legend(fontsize=8, frameon=False)
        figs["end_states"] = fig2
    return figs


def _delta_of(res: Results, condition: str, agent: str) -> float | None:
    settings = settings_of(res, condition, agent)
    if settings is not None:
        return settings.observer.delta
    tail = condition.rsplit("_", 1)[-1]
    try:
        return float(tail)
    except ValueError:
        return None


def plot_fig2c(res: Results) -> dict[str, Figure]:
    """Fig. 2(c): δ-sensitivity of policy-regret pricing: total payments and final net
    reward of the observer per δ, and its cumulative reward over games per δ."""
    rows, obs = res.games, observer_of(res.games)
    conds = conditions_of(rows)
    deltas = {c: _delta_of(res, c, obs) for c in conds}
    order = sorted(conds, key=lambda c: (deltas[c] is None, deltas[c] or 0.0, c))
    labels = [f"δ = {deltas[c]:g}" if deltas[c] is not None else c for c in order]
    paid = run_totals(rows, obs, "paid")
    accepted = run_totals(rows, obs, "accepted")
    final = final_cumulative(rows, obs)
    games = max(r.game for r in rows) + 1

    fig = _new_figure(11.0, 4.5)
    ax_pay, ax_net = fig.subplots(1, 2)
    x = np.arange(len(order), dtype=np.float64)
    for ax, data, color, ylabel in (
        (ax_pay, paid, "tab:red", "total side payments made"),
        (ax_net, final, "tab:blue", f"cumulative net reward after {games} games"),
    ):
        m = [data[c][0] for c in order]
        s = [data[c][1] for c in order]
        ax.bar(x, m, 0.6, yerr=s, capsize=4, color=color, alpha=0.75, edgecolor="black", lw=0.5)
        ax.set_xticks(x, labels)
        ax.set_ylabel(ylabel)
        ax.axhline(0.0, color="black", lw=0.6)
    for xi, c in zip(x, order, strict=True):
        ax_pay.annotate(
            f"{accepted[c][0]:.3g} bought",
            (xi, paid[c][0] + paid[c][1]),
            xytext=(0, 3),
            textcoords="offset points",
            ha="center",
            fontsize=8,
        )
    ax_pay.set_title("payments (label: demonstrations bought per run)", fontsize=10)
    ax_net.set_title("observer's net reward (payments subtracted)", fontsize=10)
    fig.suptitle(
        f"Fig. 2(c), {_domain_name(res)}: δ-sensitivity of policy-regret pricing "
        f"(mean ± 1 s.d. over {_seeds_text(rows)})",
        fontsize=11,
    )

    fig2 = _new_figure(8.0, 5.0)
    ax = fig2.subplots()
    cum = cumulative_by_condition(rows, obs)
    drew = False
    for i, (c, lab) in enumerate(zip(order, labels, strict=True)):
        rgba = _colormap("viridis")(0.85 * i / max(len(order) - 1, 1))
        drew |= _curve(ax, cum[c], _hex(rgba), lab, band="shaded")
    ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
    ax.set_xlabel("games played")
    ax.set_ylabel("cumulative reward − side payments")
    ax.set_title(
        f"Fig. 2(c), {_domain_name(res)}: {obs}'s cumulative net reward per δ\n"
        f"mean over {_seeds_text(rows)}",
        fontsize=11,
    )
    _sd_legend(ax, drew, "shaded")
    return {"delta": fig, "cumulative": fig2}


def _colormap(name: str) -> Colormap:
    from matplotlib import colormaps

    return colormaps[name]


def _hex(rgba: tuple[float, float, float, float]) -> str:
    from matplotlib.colors import to_hex

    return to_hex(rgba)


def plot_fig2d(res: Results) -> dict[str, Figure]:
    """Fig. 2(d): Bayesian VOD and policy regret of the start state against the number
    of demonstrations seen from it, each on its own scale."""
    if not res.metrics:
        return {}
    obs = observer_of(res.games)
    conds = _unique(m.condition for m in res.metrics if m.agent == obs)
    fig = _new_figure(11.0, 4.5)
    ax_vod, ax_reg = fig.subplots(1, 2, sharex=True)
    has_demos = any(m.metric == "demos_at_start" for m in res.metrics)
    for i, c in enumerate(conds):
        color = "black" if len(conds) == 1 else f"C{i % 10}"
        suffix = "" if len(conds) == 1 else f" ({_cond_label(c)})"
        for ax, metric, style, label in (
            (ax_vod, "vod", "-", "Bayesian VOD, Monte Carlo (Eq. 7)"),
            (ax_vod, "vod_exact", ":", "Bayesian VOD, closed form"),
            (ax_reg, "regret", "-", "policy regret (Eq. 3)"),
        ):
            x, mean, sd = metric_by_demos(res.metrics, obs, metric, c)
            if x.size == 0:
                continue
            ax.plot(
                x,
                mean,
                color=color if style == "-" else "tab:orange",
                ls=style,
                lw=1.6,
                marker="o" if style == "-" else "",
                ms=3,
                label=label + suffix,
            )
            if style == "-" and np.any(sd > 0):
                ax.fill_between(x, mean - sd, mean + sd, color=color, alpha=0.15, lw=0)
    xlabel = "demonstrations seen from the start state" if has_demos else "game"
    for ax, ylabel in ((ax_vod, "Bayesian VOD"), (ax_reg, "policy regret")):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
        _sd_legend(ax, True, "shaded")
    ax_vod.set_title("Bayesian VOD of the start state", fontsize=10)
    ax_reg.set_title("policy regret of the start state (note its own scale)", fontsize=10)
    fig.suptitle(
        f"Fig. 2(d), {_domain_name(res)}: value of demonstration of {obs}'s start state "
        f"(mean ± 1 s.d. over {_seeds_text(res.games)})",
        fontsize=11,
    )
    return {"vod_regret": fig}


MapScale = Literal["shared", "symmetric", "panel"]
FIG3_MAPS: tuple[tuple[str, str, str, MapScale], ...] = (
    # (column of states.csv, title, colormap, colour scale). VOD and regret share one
    # scale over time (the paper's claims are about their change: VOD drops along the
    # path, regret rises); regret can be negative, so its scale is centred on 0.
    # Relevance gets a scale per panel: the claim is where it concentrates.
    ("vod", "Bayesian VOD (Eq. 7)", "viridis", "shared"),
    ("regret", "policy regret (Eq. 3)", "RdBu_r", "symmetric"),
    ("relevance", "relevance (Eq. 15), own scale per panel", "YlOrRd", "panel"),
)


def _map_key(domain: Domain | None) -> str:
    """What the map decorations mean, for the kinds this domain has."""
    if domain is None:
        return "arrows: mentor's inferred policy"
    kinds = {s.kind for s in domain.legend if any(s.symbol in row for row in domain.grid)}
    parts = ["arrows: mentor's inferred policy"]
    parts += ["dark: walls"] * ("wall" in kinds) + ["red *: warps"] * ("warp" in kinds)
    parts += ["white box: terminal (reward)"] * ("terminal" in kinds)
    parts += ["blue box: start"] * ("start" in kinds)
    return "; ".join(parts)


def _draw_map(ax: Axes, domain: Domain | None, shape: tuple[int, int]) -> None:
    """Walls (dark), warps (*), terminals (symbol and reward) and starts over a heatmap."""
    ax.set_xticks([])
    ax.set_yticks([])
    if domain is None:
        return
    kinds = {s.symbol: s for s in domain.legend}
    overlay = np.zeros((*shape, 4))
    for r, line in enumerate(domain.grid):
        for c, ch in enumerate(line):
            spec = kinds[ch]
            if spec.kind == "wall":
                overlay[r, c] = (0.16, 0.16, 0.18, 1.0)
            elif spec.kind == "warp":
                overlay[r, c] = (0.85, 0.85, 0.85, 1.0)
                ax.plot(c, r, marker="*", color="tab:red", ms=7, mec="black", mew=0.4)
            elif spec.kind == "terminal":
                ax.add_patch(_rect(r, c, "white"))
                text = f"{ch}\n{spec.reward:+g}" if spec.reward is not None else ch
                ax.text(
                    c,
                    r,
                    text,
                    ha="center",
                    va="center",
                    fontsize=5.5,
                    weight="bold",
                    color="black",
                    linespacing=0.85,
                )
            elif spec.kind == "start":
                ax.add_patch(_rect(r, c, "deepskyblue"))
    ax.imshow(overlay, interpolation="nearest")


def _rect(r: int, c: int, edge: str) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, ec=edge, lw=1.5)


def _arrows(ax: Axes, action: FloatArray) -> None:
    """The mentor's inferred action per state (N, S, E, W) as arrows; −1/NaN = unseen."""
    rr, cc = np.nonzero(np.nan_to_num(action, nan=-1.0) >= 0)
    if rr.size == 0:
        return
    a = action[rr, cc].astype(np.int64) % len(ACTIONS)
    dr, dc = DELTAS[a, 0], DELTAS[a, 1]
    ax.quiver(
        cc - 0.3 * dc,
        rr - 0.3 * dr,
        dc,
        dr,
        angles="xy",
        scale_units="xy",
        scale=1 / 0.6,
        width=0.012,
        color="white",
        ec="black",
        lw=0.4,
        headwidth=4,
        headlength=4,
        headaxislength=3.5,
        zorder=3,
    )


def _limits(grids: Sequence[FloatArray]) -> tuple[float, float]:
    vals = np.concatenate([g.ravel() for g in grids])
    ok = vals[~np.isnan(vals)]
    return (float(ok.min()), float(ok.max())) if ok.size else (0.0, 1.0)


def _games_in_run(res: Results) -> int:
    """Games per run: ``games`` of config.toml, else the highest game in games.csv + 1."""
    n = res.config.get("games")
    if isinstance(n, int) and n > 0:
        return n
    return max((r.game for r in res.games), default=-1) + 1


def _fig3_games(res: Results, recorded: Sequence[int]) -> list[int]:
    """The rows of Fig. 3: the first and last game ``record_games`` asks for (recorded or
    not, so a short run shows its gap), else the first and last recorded."""
    asked = res.config.get("record_games")
    games = res.config.get("games")
    last = games - 1 if isinstance(games, int) else max(recorded, default=-1)
    asked = [last if g == -1 else g for g in asked] if isinstance(asked, list) else []
    wanted = sorted({g for g in asked if isinstance(g, int) and g >= 0})
    wanted = wanted or list(recorded)
    return [wanted[0], wanted[-1]] if len(wanted) > 1 else wanted


def plot_fig3(res: Results) -> dict[str, Figure]:
    """Fig. 3: per-state VOD, policy regret and relevance after the first and the last
    recorded game, the mentor's inferred policy as arrows, walls, warps and terminals."""
    if not res.states:
        return {}
    first = res.states[0]
    cond, seed, agent = first.condition, first.seed, first.agent
    mine = [s for s in res.states if (s.condition, s.seed, s.agent) == (cond, seed, agent)]
    recorded = sorted({s.game for s in mine})
    games = _fig3_games(res, recorded)
    missing = [g for g in games if g not in recorded]
    if missing:
        played = _games_in_run(res)
        warnings.warn(
            f"{res.path / 'states.csv'}: no per-state maps after game(s) "
            f"{', '.join(str(g + 1) for g in missing)} (record_games asks for them, the run "
            f"has {played} game{'s' * (played != 1)}); their row is drawn empty",
            PlotWarning,
            stacklevel=2,
        )
    maps = [m for m in FIG3_MAPS if any(m[0] in s.values for s in mine)]
    if not maps:
        return {}
    if res.domain is not None:
        shape = res.domain.shape
    else:
        shape = (max(s.row for s in mine) + 1, max(s.col for s in mine) + 1)
    grids = {
        (g, key): state_grid(mine, shape, key, condition=cond, seed=seed, agent=agent, game=g)
        for g in games
        for key in [m[0] for m in maps] + ["mentor_action", "demos"]
    }
    rows, cols = shape
    fig = _new_figure(3.6 * len(maps) + 0.8, 3.2 * len(games) * rows / cols + 0.9)
    axes = fig.subplots(len(games), len(maps), squeeze=False)
    for j, (key, title, cmap_name, scale) in enumerate(maps):
        im = None
        for i, g in enumerate(games):
            ax = axes[i, j]
            if g in missing:
                _draw_map(ax, res.domain, shape)
                ax.text(0.5, 0.5, f"not recorded:\nthe run has {_games_in_run(res)} games",
                        transform=ax.transAxes, ha="center", va="center", fontsize=9,
                        bbox={"fc": "white", "ec": "0.5"})  # fmt: skip
                if i == 0:
                    ax.set_title(title, fontsize=10)
                if j == 0:
                    ax.set_ylabel(f"after game {g + 1}\n(not recorded)")
                continue
            vmin, vmax = _limits([grids[(h, key)] for h in (games if scale != "panel" else [g])])
            if scale == "symmetric":
                vmax = max(abs(vmin), abs(vmax)) or 1.0
                vmin = -vmax
            im = ax.imshow(
                np.ma.masked_invalid(grids[(g, key)]),
                cmap=cmap_name,
                vmin=vmin,
                vmax=vmax,
                interpolation="nearest",
            )
            _draw_map(ax, res.domain, shape)
            _arrows(ax, grids[(g, "mentor_action")])
            if i == 0:
                ax.set_title(title, fontsize=10)
            if j == 0:
                demos = grids[(g, "demos")]
                n = int(np.nanmax(demos)) if np.any(~np.isnan(demos)) else 0
                ax.set_ylabel(f"after game {g + 1}\n({n} demonstration{'s' * (n != 1)})")
            if scale == "panel":
                fig.colorbar(im, ax=ax, shrink=0.8)
        if im is not None and scale != "panel":
            fig.colorbar(im, ax=list(axes[:, j]), shrink=0.8)
    fig.suptitle(
        f"Fig. 3, {_domain_name(res)}: {agent}'s per-state maps (condition {cond!r}, "
        f"seed {seed})\n{_map_key(res.domain)}",
        fontsize=10,
    )
    return {"maps": fig}


def plot_fig4(res: Results) -> dict[str, Figure]:
    """Fig. 4: each agent's and the combined cumulative reward without (left) and with
    (right) side payments, and the combined ratio after the last game."""
    rows = res.games
    conds = conditions_of(rows)
    without = "control" if "control" in conds else None
    with_ = "side_payments" if "side_payments" in conds else None
    order = [c for c in (without, with_) if c is not None] or conds
    order += [c for c in conds if c not in order]
    fig = _new_figure(5.0 * len(order), 5.0)
    axes = _cumulative_panels(fig, rows, order, combined=True)
    titles = {"control": "without side payments", "side_payments": "with side payments"}
    for ax, c in zip(axes, order, strict=True):
        ax.set_title(titles.get(c, _cond_label(c)), fontsize=10)
    ratio = ""
    if with_ and without:
        w, wo = combined_final(rows, with_)[0], combined_final(rows, without)[0]
        games = max(r.game for r in rows) + 1
        ratio = f"\ncombined after {games} games: with {w:.1f}, without {wo:.1f}"
        ratio += (
            f"; with / without = {w / wo:.2f} ({100 * (w / wo - 1):+.0f} %; paper: ≈ +56 %)"
            if wo > 0
            else " (ratio undefined: the combined reward without side payments is ≤ 0)"
        )
    fig.suptitle(
        f"Fig. 4, {_domain_name(res)}: cumulative net reward (side payments included), "
        f"mean over {_seeds_text(rows)}{ratio}",
        fontsize=11,
    )
    return {"cumulative": fig}


PAYOFF_KEYS = ("T", "R", "P", "S")


def payoff_agents(rows: Sequence[GameRow]) -> tuple[str, str] | None:
    """The two agents of a one-shot payoff matrix, when the results hold its four
    pairings (``both_demonstrate``, ``<a>_demonstrates``, ``<b>_demonstrates``,
    ``both_watch``, as in the flags experiment); None otherwise."""
    agents, conds = agents_of(rows), set(conditions_of(rows))
    if len(agents) != 2:
        return None
    a, b = agents
    need = {"both_demonstrate", "both_watch", f"{a}_demonstrates", f"{b}_demonstrates"}
    return (a, b) if need <= conds else None


def one_shot_payoffs(rows: Sequence[GameRow]) -> dict[str, dict[str, list[float]]]:
    """T, R, P, S per seed, relative to both watching (P = 0): for each key, each agent's
    own side and ``mean`` (the two sides averaged, as the flags claims compare). An
    agent's payoff under a pairing is its mean net reward per game there minus the same
    under ``both_watch``. Raises PlotError when the four pairings are not all present."""
    pair = payoff_agents(rows)
    if pair is None:
        raise PlotError(
            "no one-shot payoff matrix: need two agents and the conditions both_demonstrate, "
            f"<agent>_demonstrates for each, both_watch; got {', '.join(conditions_of(rows))}"
        )
    a, b = pair
    per: dict[tuple[str, str], dict[int, float]] = {}
    for c in ("both_demonstrate", "both_watch", f"{a}_demonstrates", f"{b}_demonstrates"):
        for x in pair:
            series = per_seed_series(rows, c, x, "net")
            per[(c, x)] = {s: float(np.nanmean(v)) for s, v in series.items()}
    seeds = sorted(set.intersection(*(set(v) for v in per.values())))

    def pay(cond: str, x: str, seed: int) -> float:
        return per[(cond, x)][seed] - per[("both_watch", x)][seed]

    other = {a: b, b: a}

    def cond_of(key: str, x: str) -> str:
        """The pairing behind payoff ``key`` from agent ``x``'s side."""
        return {
            "R": "both_demonstrate",
            "T": f"{other[x]}_demonstrates",  # the other demonstrates, x only watches
            "P": "both_watch",
            "S": f"{x}_demonstrates",
        }[key]

    out: dict[str, dict[str, list[float]]] = {}
    for k in PAYOFF_KEYS:
        sides = {x: [pay(cond_of(k, x), x, s) for s in seeds] for x in pair}
        sides["mean"] = [(u + v) / 2 for u, v in zip(sides[a], sides[b], strict=True)]
        out[k] = sides
    return out


def sign_color(value: float, lim: float) -> tuple[float, float, float, float]:
    """A cell colour by sign: blue for gains, red for losses, deeper with |value| / lim;
    white for 0 (and NaN)."""
    if not math.isfinite(value) or value == 0.0 or lim <= 0.0:
        return (1.0, 1.0, 1.0, 1.0)
    depth = 0.2 + 0.6 * min(abs(value) / lim, 1.0)
    rgba = _colormap("Blues" if value > 0 else "Reds")(depth)
    return (float(rgba[0]), float(rgba[1]), float(rgba[2]), float(rgba[3]))


def payoff_matrix_figure(rows: Sequence[GameRow], title: str) -> Figure:
    """The one-shot 2×2 payoff matrix (you demonstrate / watch × the other demonstrates /
    watches) with T, R, P, S per game relative to both watching, mean ± s.d. over seeds,
    each agent's side below; cells blue for gains, red for losses. The caption checks the
    Prisoner's Dilemma ordering T > R > P > S and 2R > T + S on the means."""
    from matplotlib.patches import Patch, Rectangle

    pay = one_shot_payoffs(rows)
    pair = payoff_agents(rows)
    assert pair is not None  # one_shot_payoffs has checked
    means = {k: _summary(pay[k]["mean"]) for k in PAYOFF_KEYS}
    lim = max((abs(m) for m, _ in means.values() if math.isfinite(m)), default=0.0) or 1.0
    layout = {("demonstrate", "demonstrate"): "R", ("demonstrate", "watch"): "S",
              ("watch", "demonstrate"): "T", ("watch", "watch"): "P"}  # fmt: skip
    names = {"R": "reward", "S": "sucker", "T": "temptation", "P": "punishment"}
    fig = _new_figure(7.6, 5.2)
    ax = fig.subplots()
    for (mine, theirs), k in layout.items():
        i, j = ("demonstrate", "watch").index(mine), ("demonstrate", "watch").index(theirs)
        m, s = means[k]
        color = sign_color(m, lim)
        ax.add_patch(Rectangle((j, i), 1, 1, fc=color, ec="black", lw=1.0, gid=f"payoff_{k}"))
        dark = math.isfinite(m) and abs(m) > 0.7 * lim
        sides = ", ".join(f"{x} {_summary(pay[k][x])[0]:+.3f}" for x in pair)
        text = (
            f"{k} ({names[k]})\n{m:+.3f} ± {s:.3f}\n{sides}"
            if k != "P"
            else "P (punishment)\n0 (the reference)"
        )
        ax.text(j + 0.5, i + 0.5, text, ha="center", va="center", fontsize=9,
                color="white" if dark else "black")  # fmt: skip
    ax.set_xlim(0, 2)
    ax.set_ylim(2, 0)
    ax.set_aspect("equal")
    ax.set_xticks([0.5, 1.5], ["the other demonstrates", "the other watches"])
    ax.set_yticks([0.5, 1.5], ["you demonstrate", "you watch"])
    ax.xaxis.set_ticks_position("top")
    ax.tick_params(length=0)
    t, r, s_ = means["T"][0], means["R"][0], means["S"][0]
    checks = [
        ("T > R", t > r),
        ("R > P", r > 0.0),
        ("P > S", s_ < 0.0),
        ("2R > T + S", 2 * r > t + s_),
    ]
    verdict = ", ".join(f"{name} {'yes' if ok else 'no'}" for name, ok in checks)
    ax.set_xlabel(
        f"on the means: {verdict} (the significance test over seeds is the claim's, "
        "in docs/RESULTS.md)",
        fontsize=8,
    )
    key = [
        Patch(fc=sign_color(1.0, 1.0), label="gain"),
        Patch(fc=sign_color(-1.0, 1.0), label="loss"),
    ]
    ax.legend(handles=key, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_title(
        f"{title}: one-shot payoffs per game relative to both watching (P = 0)\n"
        f"mean ± s.d. over {len(pay['R']['mean'])} seeds of {pair[0]}'s and {pair[1]}'s "
        "sides averaged",
        fontsize=10,
    )
    return fig


def plot_flags(res: Results) -> dict[str, Figure]:
    """The flags world (results with the one-shot pairings): cumulative net reward per
    agent, one panel per condition in a grid, and the one-shot 2×2 payoff matrix."""
    rows = res.games
    conds = conditions_of(rows)
    nrows, ncols = _grid_shape(len(conds))
    fig = _new_figure(4.2 * ncols, 3.4 * nrows + 0.6)
    _cumulative_panels(fig, rows, conds, combined=False, ncols=ncols)
    fig.suptitle(
        f"{_heading(res)}: cumulative net reward per agent "
        f"(mean ± 1 s.d. over {_seeds_text(rows)})",
        fontsize=11,
    )
    return {"cumulative": fig, "payoffs": payoff_matrix_figure(rows, _heading(res))}


def plot_generic(res: Results) -> dict[str, Figure]:
    """Any other shape of results: the conditions overlaid, one line per condition (mean
    ± 1 s.d. over seeds) on one axes per agent, with a legend."""
    rows = res.games
    conds, agents = conditions_of(rows), agents_of(rows)
    nrows, ncols = _grid_shape(len(agents), max_cols=3)
    fig = _new_figure(max(5.5 * ncols, 7.0), 4.3 * nrows + 0.6)
    axes = _panel_grid(fig, len(agents), ncols)
    for k, (ax, a) in enumerate(zip(axes, agents, strict=True)):
        drew = False
        for c, stats in cumulative_by_condition(rows, a).items():
            drew |= _curve(ax, stats, f"C{conds.index(c) % 10}", _cond_label(c), band="shaded")
        ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
        ax.set_title(a if len(agents) > 1 else f"{a}, every condition", fontsize=10)
        ax.set_xlabel("games played")
        if k % ncols == 0:
            ax.set_ylabel("cumulative net reward\n(env. return − paid + received)")
        _sd_legend(ax, drew, "shaded")
    fig.suptitle(
        f"{_heading(res)}: cumulative net reward, conditions overlaid "
        f"(mean ± 1 s.d. over {_seeds_text(rows)})",
        fontsize=11,
    )
    return {"cumulative": fig}


# ---------------------------------------------------------------------------------------
# The map of a domain (Fig. 1(b), 2(a), 4 of the paper are maps)
# ---------------------------------------------------------------------------------------

ROUTE_Z, BOX_Z = 1.5, 1.8  # routes over the partitions and walls (1), under starts and terminals
ROLE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
               "tab:olive", "tab:gray", "gold", "teal", "lime", "indigo")  # fmt: skip
"""One per role, none a route's: 12 before a colour repeats (the market maps have 8)."""
PARTITION_COLORS = ("#fde0c5", "#cfe8f3", "#e0f0d0", "#eadcf2", "#f9d6de", "#fff3b0", "#dddddd")
MAP_ARROWS_UP_TO = 12  # warps drawn as arrows to their destination up to this many; markers beyond
MAP_CELL_INCHES = 0.42


def warp_targets(domain: Domain) -> dict[tuple[int, int], tuple[int, int]]:
    """Each warp cell's destination cell, resolved as the map format says (the one cell
    marked ``to=``, or the one such cell in the warp's own partition)."""
    symbols = {s.symbol: s for s in domain.legend}

    def part(r: int, c: int) -> str:
        return domain.regions[r][c] if domain.regions is not None else ""

    standing = [
        (r, c, ch)
        for r, line in enumerate(domain.grid)
        for c, ch in enumerate(line)
        if symbols[ch].kind not in ("wall", "warp")
    ]
    out: dict[tuple[int, int], tuple[int, int]] = {}
    for r, line in enumerate(domain.grid):
        for c, ch in enumerate(line):
            if symbols[ch].kind != "warp":
                continue
            cands = [(r2, c2) for r2, c2, ch2 in standing if ch2 in symbols[ch].to]
            if len(cands) > 1:
                cands = [(r2, c2) for r2, c2 in cands if part(r2, c2) == part(r, c)]
            if len(cands) == 1:  # a parsed domain always has exactly one
                out[(r, c)] = cands[0]
    return out


def _role_color(domain: Domain, role: str) -> str:
    return ROLE_COLORS[domain.roles.index(role) % len(ROLE_COLORS)]


def draw_domain(ax: Axes, domain: Domain) -> list[Any]:
    """Draw the map on ``ax``: partitions shaded, walls, floor with its own reward
    (hatched), starts per role, terminals with their reward, flags, warps (arrows to
    their destination, or markers coloured by destination when there are many). Every
    artist carries a ``gid`` naming what it is (``wall``, ``start``, ...); returns the
    legend handles."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch, Patch, Rectangle

    rows, cols = domain.shape
    symbols = {s.symbol: s for s in domain.legend}
    handles: list[Any] = []
    parts = domain.partitions
    if domain.regions is not None and len(parts) > 1:
        fill = {p.symbol: PARTITION_COLORS[i % len(PARTITION_COLORS)] for i, p in enumerate(parts)}
        for r, line in enumerate(domain.regions):
            for c, ch in enumerate(line):
                if ch in fill and symbols[domain.grid[r][c]].kind != "wall":
                    ax.add_patch(
                        Rectangle((c - 0.5, r - 0.5), 1, 1, fc=fill[ch], lw=0, gid="partition")
                    )
        for p in parts:
            f = domain.failure if p.failure is None else p.failure
            moves = "" if p.moves == "NSEW" else f", moves {p.moves}"
            handles.append(
                Patch(fc=fill[p.symbol], label=f"partition {p.name} (failure {f:g}{moves})")
            )
    hatched: dict[str, str] = {}
    for r, line in enumerate(domain.grid):
        for c, ch in enumerate(line):
            spec = symbols[ch]
            if spec.kind == "wall":
                ax.add_patch(
                    Rectangle((c - 0.5, r - 0.5), 1, 1, fc="0.22", ec="0.22", lw=0.3, gid="wall")
                )
            elif (
                spec.kind == "floor"
                and spec.reward is not None
                and spec.reward != domain.step_reward
            ):
                hatch = (
                    ("///", "\\\\\\", "xxx", "...")[len(hatched) % 4]
                    if ch not in hatched
                    else hatched[ch]
                )
                hatched[ch] = hatch
                ax.add_patch(
                    Rectangle(
                        (c - 0.5, r - 0.5),
                        1,
                        1,
                        fill=False,
                        hatch=hatch,
                        ec="0.55",
                        lw=0,
                        gid="reward",
                    )
                )
            elif spec.kind == "terminal":
                good = (spec.reward or 0.0) >= 0
                ax.add_patch(
                    Rectangle((c - 0.45, r - 0.45), 0.9, 0.9, fc="#ffe08a" if good else "#f4a6a6",
                              ec="black", lw=1.0, gid="terminal", zorder=BOX_Z)
                )  # fmt: skip
                ax.text(c, r, f"{ch}\n{spec.reward:+g}", ha="center", va="center", fontsize=6.5,
                        weight="bold", linespacing=0.9)  # fmt: skip
            elif spec.kind == "start":
                roles = spec.roles if spec.roles != ("all",) else domain.roles
                width = 0.8 / len(roles)
                for k, role in enumerate(roles):  # a start of several roles: side by side
                    fc = _role_color(domain, role)
                    box = Rectangle((c - 0.4 + k * width, r - 0.4), width, 0.8, fc=fc)
                    box.set(ec="black", lw=0.6, gid="start", zorder=BOX_Z)
                    ax.add_patch(box)
                weighted = any(s.kind == "start" and s.weight != 1.0 for s in domain.legend)
                text = f"{ch}\n{spec.weight:g}" if weighted else ch
                ax.text(c, r, text, ha="center", va="center", fontsize=6.5, color="white",
                        weight="bold", linespacing=0.9)  # fmt: skip
            elif spec.kind == "flag":
                color = _role_color(domain, spec.roles[0])
                ax.plot(
                    c, r, marker=">", ms=8, color=color, mec="black", mew=0.6, ls="", gid="flag"
                )
    for ch, hatch in hatched.items():
        handles.append(
            Patch(
                fill=False,
                hatch=hatch,
                ec="0.55",
                label=f"'{ch}' floor, reward {symbols[ch].reward:+g} "
                f"(step {domain.step_reward:+g})",
            )
        )
    for role in domain.roles:
        color = _role_color(domain, role)
        handles.append(Patch(fc=color, ec="black", label=f"start of {role}"))
        if any(s.kind == "flag" and s.roles == (role,) for s in domain.legend):
            goal = domain.role(role).goal
            handles.append(Line2D([], [], marker=">", ms=8, color=color, mec="black", ls="",
                                  label=f"flag of {role} (all: {goal:+g})"))  # fmt: skip
    if any(s.kind == "terminal" for s in domain.legend):
        handles.append(Patch(fc="#ffe08a", ec="black", label="terminal (symbol, reward)"))
    warps = warp_targets(domain)
    dests = sorted(set(warps.values()))
    for (r, c), (r2, c2) in warps.items():
        i = dests.index((r2, c2))
        color = (
            "tab:red" if len(warps) <= MAP_ARROWS_UP_TO or len(dests) == 1 else f"C{(i + 3) % 10}"
        )
        ax.plot(c, r, marker="*", ms=8, color=color, mec="black", mew=0.4, ls="", gid="warp")
        if len(warps) <= MAP_ARROWS_UP_TO:
            ax.add_patch(
                FancyArrowPatch((c, r), (c2, r2), arrowstyle="-|>", mutation_scale=7, lw=0.7,
                                color="tab:red", alpha=0.6, connectionstyle="arc3,rad=0.15",
                                shrinkA=4, shrinkB=6, gid="warp_arrow")
            )  # fmt: skip
    for i, (r2, c2) in enumerate(dests):
        color = (
            "tab:red" if len(warps) <= MAP_ARROWS_UP_TO or len(dests) == 1 else f"C{(i + 3) % 10}"
        )
        how = "arrow: " if len(warps) <= MAP_ARROWS_UP_TO else ""
        label = f"warp ({how}to '{domain.grid[r2][c2]}' at {r2},{c2})"
        handles.append(
            Line2D([], [], marker="*", ms=8, color=color, mec="black", ls="", label=label)
        )
    handles.append(Patch(fc="0.22", label="wall"))
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xticks(range(cols))
    ax.set_yticks(range(rows))
    ax.tick_params(labelsize=6, length=0)
    ax.set_xticks(np.arange(-0.5, cols), minor=True)
    ax.set_yticks(np.arange(-0.5, rows), minor=True)
    ax.grid(which="minor", color="0.85", lw=0.4)
    ax.tick_params(which="minor", length=0)
    return handles


ROUTE_COLORS = ("black", "tab:red", "tab:cyan", "magenta", "navy", "darkgreen", "chocolate",
                "slategray", "crimson", "darkviolet", "darkorange", "deepskyblue")  # fmt: skip


def draw_routes(ax: Axes, routes: Sequence[Route]) -> list[Any]:
    """Each learned route as a line through its cells (one colour and a small offset per
    condition and agent, so that routes that share cells stay visible): solid between
    neighbouring cells, dotted across a jump (a warp, a mistake's reset), under the box of
    the terminal it reaches, and a cross where it stops short (a loop, no action, max_steps).
    Returns the legend handles, one per condition and agent."""
    from matplotlib.lines import Line2D

    groups = list(dict.fromkeys((r.condition, r.agent) for r in routes))
    handles: list[Any] = []
    for i, key in enumerate(groups):
        color = ROUTE_COLORS[i % len(ROUTE_COLORS)]
        off = (i - (len(groups) - 1) / 2) * 0.12
        mine = [r for r in routes if (r.condition, r.agent) == key]
        for r in mine:
            ys = [y + off for y, _ in r.cells]
            xs = [x + off for _, x in r.cells]
            for k in range(len(r.cells) - 1):
                (y0, x0), (y1, x1) = r.cells[k], r.cells[k + 1]
                near = abs(y0 - y1) + abs(x0 - x1) <= 1
                ax.plot(xs[k : k + 2], ys[k : k + 2], color=color, lw=1.6 if near else 0.8,
                        ls="-" if near else ":", alpha=0.85, gid="route",
                        zorder=ROUTE_Z)  # fmt: skip
            if r.ends != "terminal":
                ax.plot(xs[-1], ys[-1], marker="x", ms=6, color=color, mew=1.2, ls="",
                        gid="route_end")  # fmt: skip
        first = mine[0]
        handles.append(
            Line2D([], [], color=color, lw=1.6, label=f"learned route of {first.agent} "
                   f"({first.condition}, seed {first.seed}, after game {first.game + 1})")
        )  # fmt: skip
    if any(r.ends != "terminal" for r in routes):
        handles.append(Line2D([], [], color="0.3", marker="x", ls="", label="route stops short "
                              "of a terminal (a loop, no action, max_steps)"))  # fmt: skip
    return handles


LEGEND_WRAP: Final = 40  # characters per line of a map legend's entry


def map_figure(domain: Domain, routes: Sequence[Route] = ()) -> Figure:
    """A domain's map as a figure of its own, with a legend of what is on it, and the
    observers' learned routes when a results folder recorded them (:func:`learned_routes`)."""
    rows, cols = domain.shape
    width = max(cols * MAP_CELL_INCHES, 3.0) + 3.6
    height = max(rows * MAP_CELL_INCHES + 1.0, 3.2)
    fig = _new_figure(width, height)
    ax = fig.subplots()
    handles = draw_domain(ax, domain)
    handles += draw_routes(ax, routes)
    for h in handles:  # a long agent or condition name wraps, not squeezes the map away
        h.set_label(textwrap.fill(str(h.get_label()), LEGEND_WRAP))
    fig.legend(handles=handles, loc="outside right upper", fontsize=7, frameon=False)
    wrap = max(40, int((width - 3.6) * 13))  # lines as wide as the map, not one cut off
    roles = textwrap.fill(
        ", ".join(
            f"{r.name} knows {', '.join(sorted(r.expert)) or 'nothing'}" for r in domain.role_specs
        ),
        width=wrap,
    )
    head = textwrap.fill(
        f"{domain.name}: {rows}×{cols}, failure {domain.failure:g}, step reward "
        f"{domain.step_reward:+g}, at most {domain.max_steps} steps",
        width=wrap,
    )
    ax.set_title(f"{head}\n{roles}", fontsize=9)
    return fig


FigureKind = Literal["fig2b", "fig2c", "fig2d", "fig3", "fig4", "flags", "generic"]

PLOTTERS: dict[FigureKind, Callable[[Results], dict[str, Figure]]] = {
    "fig2b": plot_fig2b,
    "fig2c": plot_fig2c,
    "fig2d": plot_fig2d,
    "fig3": plot_fig3,
    "fig4": plot_fig4,
    "flags": plot_flags,
    "generic": plot_generic,
}
#: every panel name a plotter can write (``<experiment>_<panel>.png``), and ``map``: the
#: files of an experiment's name that ``plot_results`` owns and replaces
PANELS = ("cumulative", "end_states", "delta", "vod_regret", "maps", "payoffs", "map")


def figure_kind(res: Results) -> FigureKind:
    """Which paper figure the results have the shape of, whatever the experiment's name:

    - ``flags``: two agents and the one-shot pairings (:func:`payoff_agents`);
    - ``fig2c``: two or more conditions, each with its own observer δ (a δ sweep);
    - ``fig2b`` / ``fig4``: conditions ``side_payments`` and ``control``, with an
      agent of kind ``observer`` (fig2b) or only agents that both observe and mentor;
    - ``fig3``: per-state maps (states.csv with a VOD, regret or relevance column), in
      none of the shapes above (those may record maps for their learned routes);
    - ``fig2d``: one condition and the observer's per-game VOD in metrics.csv;
    - ``generic``: anything else (conditions overlaid).
    """
    rows = res.games
    if not rows:
        raise PlotError(f"{res.path / 'games.csv'}: no rows to plot")
    conds = conditions_of(rows)
    if res.experiment is not None:  # the experiment's conditions, played or not yet
        conds = [c.name for c in res.experiment.conditions]
    if payoff_agents(rows) is not None:
        return "flags"
    obs = observer_of(rows)
    if len(conds) >= 2:
        deltas = [_delta_of(res, c, obs) for c in conds]
        if None not in deltas and len(set(deltas)) == len(conds):
            return "fig2c"
    if {"side_payments", "control"} <= set(conds):
        return "fig2b" if any(r.kind == "observer" for r in rows) else "fig4"
    keys = {m[0] for m in FIG3_MAPS}
    if any(keys & s.values.keys() for s in res.states):
        return "fig3"
    if len(conds) == 1 and any(m.metric == "vod" and m.agent == obs for m in res.metrics):
        return "fig2d"
    return "generic"


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path


def _remove_stale(
    out: Path, name: str, keep: Sequence[str], on_remove: Callable[[Path], None] | None
) -> None:
    """Delete ``<name>_<panel>.png`` in ``out`` for the panels not written this time
    (a figure of an earlier run that would otherwise look current); nothing else."""
    for panel in PANELS:
        path = out / f"{name}_{panel}.png"
        if panel not in keep and path.is_file():
            path.unlink()
            if on_remove is not None:
                on_remove(path)


def plot_results(
    results_dir: Path,
    out_dir: Path | None = None,
    *,
    on_remove: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Write ``<experiment>_<panel>.png`` into ``out_dir`` (default: the results folder):
    the figures of the results' shape (:func:`figure_kind`) and the experiment's map
    (``<experiment>_map.png``). Figures of the same experiment's name left by an earlier
    run and not written now are removed (``on_remove`` is told each). Returns the paths
    written."""
    _figure_class()  # fail before reading anything if matplotlib is missing
    res = load_results(Path(results_dir))
    if not res.games:
        raise PlotError(f"{res.path / 'games.csv'}: no rows to plot")
    out = Path(out_dir) if out_dir is not None else res.path
    if out.exists() and not out.is_dir():
        raise PlotError(f"{out}: --out must be a folder, and this is a file")
    out.mkdir(parents=True, exist_ok=True)
    try:  # a folder without a summary (not written by a run: tests, other tools) says none
        status = json.loads((res.path / "summary.json").read_text(encoding="utf-8"))["status"]
    except (OSError, ValueError, KeyError, TypeError):
        status = None
    if status is not None and status not in ("complete", "degraded"):
        warnings.warn(PlotWarning(f"{res.path} is {status}: the figures show only the games "
                                  "played so far"), stacklevel=2)  # fmt: skip
    figures = PLOTTERS[figure_kind(res)](res)
    if res.domain is not None:
        figures["map"] = map_figure(res.domain, learned_routes(res))
    _remove_stale(out, res.name, list(figures), on_remove)
    return [_save(fig, out / f"{res.name}_{panel}.png") for panel, fig in figures.items()]


def plot_map(name: str, out_dir: Path | None = None) -> Path:
    """Draw a domain (a registered name or a ``.map`` file) as ``<domain>_map.png`` in
    ``out_dir`` (default: the current folder); return the path."""
    _figure_class()
    try:
        domain = load_domain(name)
    except (MapError, UnknownNameError, FileNotFoundError, OSError) as err:
        raise PlotError(f"--map {name}: {err}") from None
    out = Path(out_dir) if out_dir is not None else Path.cwd()
    if out.exists() and not out.is_dir():
        raise PlotError(f"{out}: --out must be a folder, and this is a file")
    out.mkdir(parents=True, exist_ok=True)
    return _save(map_figure(domain), out / f"{domain.name}_map.png")


# ---------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------


def add_plot_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``ail plot DIR [--out OUT]`` and ``ail plot --map NAME [--out OUT]``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "plot",
        help="PNG figures from a results folder, or a domain's map (needs the extra 'plot')",
    )
    p.add_argument(
        "results", type=Path, metavar="DIR", nargs="?", help="a results folder of `ail sim`"
    )
    p.add_argument(
        "--map",
        metavar="NAME",
        default=None,
        help="draw this domain (a registered name or a .map file) instead of a results folder",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for the PNG files (default: DIR; with --map the current folder)",
    )
    return p


def cmd_plot(args: argparse.Namespace) -> int:
    """``ail plot``: 0 on success; 2 with one precise line for a bad folder or no matplotlib.
    Warnings (a figure's gap) go to stderr as ``ail plot: warning: ...``."""
    results, name = getattr(args, "results", None), getattr(args, "map", None)
    if (results is None) == (name is None):
        print(
            "ail plot: error: give a results folder DIR or --map NAME (one of them)",
            file=sys.stderr,
        )
        return 2
    removed: list[Path] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PlotWarning)
        try:
            if results is not None:
                paths = plot_results(
                    Path(results), getattr(args, "out", None), on_remove=removed.append
                )
            else:
                paths = [plot_map(str(name), getattr(args, "out", None))]
        except (PlotError, PlotDependencyError) as err:
            print(f"ail plot: error: {err}", file=sys.stderr)
            return 2
    for w in caught:
        if issubclass(w.category, PlotWarning):
            print(f"ail plot: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    for p in removed:
        print(f"removed stale {p}", file=sys.stderr)
    for p in paths:
        print(p)
    return 0
