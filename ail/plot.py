"""``ail plot DIR``: PNG figures from a results folder (DESIGN.md §2 "Results", §4).

Three layers, each testable alone:

1. **Loading** — :func:`load_results` reads ``config.toml``, ``games.csv``,
   ``metrics.csv`` and (if present) ``states.csv`` into typed rows; a bad file raises
   :class:`PlotError` naming the file, the line and the column.
2. **Aggregation** — small pure functions from rows to numbers (mean ± s.d. over seeds,
   end-state shares, totals per run, ...). The s.d. is the sample s.d. (n − 1), 0 for a
   single seed, as in ``summary.json``.
3. **Figures** — one ``plot_<experiment>(results) -> {panel: Figure}`` per experiment
   type, chosen by the experiment name in ``config.toml`` (an unknown name gets
   :func:`plot_generic`); :func:`plot_results` saves them as ``<experiment>_<panel>.png``.

matplotlib is the optional extra ``plot``: it is imported only when a figure is drawn,
and Figures are built with the object API on the Agg canvas (no pyplot, no global
state), so the rest of ``ail`` works without it.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
import sys
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ail.config import AgentConfig, ConfigError, ExperimentConfig, parse_experiment
from ail.results import GameRow
from ail.results import read_games as read_game_rows
from mdp.domain import ACTIONS, DELTAS, Domain, MapError, load_domain
from mdp.model import FloatArray
from mdp.registry import UnknownNameError

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.colors import Colormap
    from matplotlib.figure import Figure

__all__ = [
    "GameRow",
    "MetricRow",
    "PlotDependencyError",
    "PlotError",
    "Results",
    "StateRow",
    "add_plot_parser",
    "cmd_plot",
    "combined_cumulative",
    "combined_final",
    "cumulative_by_agent",
    "cumulative_by_condition",
    "end_state_label",
    "end_state_shares",
    "final_cumulative",
    "load_results",
    "mean_net_per_game",
    "mean_sd",
    "metric_by_demos",
    "plot_fig2b",
    "plot_fig2c",
    "plot_fig2d",
    "plot_fig3",
    "plot_fig4",
    "plot_flags",
    "plot_generic",
    "plot_results",
    "run_totals",
    "settings_of",
    "state_grid",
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


_METRIC_COLUMNS = ("condition", "seed", "game", "agent", "metric", "value")
_STATE_KEYS = ("condition", "seed", "game", "agent", "state", "row", "col", "aux")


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
    r = _Reader(path, _METRIC_COLUMNS)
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
    """Per-state maps; every column beyond the keys is a map (empty = not recorded)."""
    r = _Reader(path, _STATE_KEYS)
    maps = [c for c in r.columns if c not in _STATE_KEYS]
    out = []
    for row in r:
        values = {k: r.number(row, k) for k in maps if row.get(k) not in (None, "")}
        out.append(
            StateRow(
                r.text(row, "condition"),
                r.index(row, "seed"),
                r.index(row, "game"),
                r.text(row, "agent"),
                r.integer(row, "row"),
                r.integer(row, "col"),
                r.index(row, "aux"),
                values,
            )
        )
    return tuple(out)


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
        raise PlotError(f"{results_dir}: not a results folder (no such directory)")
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


def metric_by_demos(
    metrics: Sequence[MetricRow], agent: str, metric: str, condition: str
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``metric`` against the number of demonstrations seen from the start state (Fig. 2(d)).

    Per seed, the value at the first game whose ``demos_at_start`` is n (the estimate
    after exactly n demonstrations); then mean ± s.d. over the seeds that reached n.
    Without a ``demos_at_start`` metric the game index is the x axis. Returns (x, mean, sd).
    """
    sel = [m for m in metrics if m.condition == condition and m.agent == agent]
    demos = {(m.seed, m.game): m.value for m in sel if m.metric == "demos_at_start"}
    per_seed: dict[int, dict[int, float]] = {}
    for m in sorted((m for m in sel if m.metric == metric), key=lambda m: (m.seed, m.game)):
        x = int(demos.get((m.seed, m.game), m.game))
        per_seed.setdefault(m.seed, {}).setdefault(x, m.value)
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


def _cumulative_panels(
    fig: Figure, rows: Sequence[GameRow], conditions: Sequence[str], *, combined: bool
) -> list[Axes]:
    """One panel per condition: each agent's cumulative net reward (and the agents'
    sum, dashed), mean over seeds with shaded ±1 s.d., shared y axis."""
    agents = agents_of(rows)
    axes = fig.subplots(1, len(conditions), sharey=True, squeeze=False)[0]
    for ax, c in zip(axes, conditions, strict=True):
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
        _sd_legend(ax, drew, "shaded")
    axes[0].set_ylabel("cumulative net reward\n(env. return − paid + received)")
    return list(axes)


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


def plot_fig3(res: Results) -> dict[str, Figure]:
    """Fig. 3: per-state VOD, policy regret and relevance after the first and the last
    recorded game, the mentor's inferred policy as arrows, walls, warps and terminals."""
    if not res.states:
        return {}
    first = res.states[0]
    cond, seed, agent = first.condition, first.seed, first.agent
    mine = [s for s in res.states if (s.condition, s.seed, s.agent) == (cond, seed, agent)]
    games = sorted({s.game for s in mine})
    games = [games[0], games[-1]] if len(games) > 1 else games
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


def plot_flags(res: Results) -> dict[str, Figure]:
    """The flags world: cumulative net reward per agent per condition, and the measured
    payoffs (mean net reward per game) of each agent under each condition."""
    rows = res.games
    conds = conditions_of(rows)
    fig = _new_figure(4.5 * len(conds), 4.5)
    _cumulative_panels(fig, rows, conds, combined=False)
    fig.suptitle(
        f"{_heading(res)}: cumulative net reward per agent "
        f"(mean ± 1 s.d. over {_seeds_text(rows)})",
        fontsize=11,
    )
    return {"cumulative": fig, "payoffs": payoff_figure(mean_net_per_game(rows), res.name)}


def payoff_figure(table: Mapping[str, Mapping[str, Summary]], name: str) -> Figure:
    """A payoff table as a figure: rows = conditions, columns = agents, cells = mean ± s.d.
    net reward per game, coloured by sign (blue gains, red losses)."""
    conds = list(table)
    agents = _unique([a for c in conds for a in table[c]])
    vals = np.array([[table[c].get(a, (math.nan, 0.0))[0] for a in agents] for c in conds])
    fig = _new_figure(2.2 * len(agents) + 2.5, 0.7 * len(conds) + 1.6)
    ax = fig.subplots()
    lim = float(np.nanmax(np.abs(vals))) if np.any(~np.isnan(vals)) else 0.0
    lim = lim or 1.0
    ax.imshow(
        np.ma.masked_invalid(vals),
        cmap="RdBu",
        vmin=-lim,
        vmax=lim,
        aspect="auto",
    )
    for i, c in enumerate(conds):
        for j, a in enumerate(agents):
            if a in table[c]:
                m, s = table[c][a]
                dark = abs(m) > 0.6 * lim  # the colormap's ends are dark: white text there
                ax.text(
                    j,
                    i,
                    f"{m:+.3f} ± {s:.3f}",
                    ha="center",
                    va="center",
                    fontsize=9,
                    color="white" if dark else "black",
                )
    ax.set_xticks(range(len(agents)), agents)
    ax.set_yticks(range(len(conds)), [_cond_label(c) for c in conds])
    ax.set_xlabel("agent")
    ax.set_title(
        f"{name}: mean net reward per game (env. return − paid + received)\n"
        "mean ± s.d. over seeds; blue: gain, red: loss",
        fontsize=10,
    )
    return fig


def plot_generic(res: Results) -> dict[str, Figure]:
    """Any other experiment: cumulative net reward per agent, one panel per condition."""
    rows = res.games
    conds = conditions_of(rows)
    fig = _new_figure(min(4.5 * len(conds), 18.0), 4.5)
    _cumulative_panels(fig, rows, conds, combined=False)
    fig.suptitle(
        f"{_heading(res)}: cumulative net reward per agent "
        f"(mean ± 1 s.d. over {_seeds_text(rows)})",
        fontsize=11,
    )
    return {"cumulative": fig}


PLOTTERS: dict[str, Callable[[Results], dict[str, Figure]]] = {
    "fig2b": plot_fig2b,
    "fig2c": plot_fig2c,
    "fig2d": plot_fig2d,
    "fig3": plot_fig3,
    "fig4": plot_fig4,
    "flags": plot_flags,
}


def plot_results(results_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Write ``<experiment>_<panel>.png`` for the folder's experiment into ``out_dir``
    (default: the results folder); return the paths written."""
    _figure_class()  # fail before reading anything if matplotlib is missing
    res = load_results(Path(results_dir))
    if not res.games:
        raise PlotError(f"{res.path / 'games.csv'}: no rows to plot")
    out = Path(out_dir) if out_dir is not None else res.path
    out.mkdir(parents=True, exist_ok=True)
    figures = PLOTTERS.get(res.name, plot_generic)(res)
    written = []
    for panel, fig in figures.items():
        path = out / f"{res.name}_{panel}.png"
        fig.savefig(path, dpi=DPI)
        written.append(path)
    return written


# ---------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------


def add_plot_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``ail plot DIR [--out OUT]`` to the ``ail`` subcommands."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "plot", help="PNG figures from a results folder (needs the extra 'plot')"
    )
    p.add_argument("results", type=Path, metavar="DIR", help="a results folder of `ail sim`")
    p.add_argument("--out", type=Path, default=None, help="folder for the PNG files (default: DIR)")
    return p


def cmd_plot(args: argparse.Namespace) -> int:
    """``ail plot``: 0 on success; 2 with one precise line for a bad folder or no matplotlib."""
    try:
        paths = plot_results(args.results, getattr(args, "out", None))
    except (PlotError, PlotDependencyError) as err:
        print(f"ail plot: error: {err}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0
