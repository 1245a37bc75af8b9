"""``ail tournament``: every trust strategy against every honesty strategy (Axelrod style).

An experiment's agents play one condition per (trust, honesty) pair: every agent that
mentors uses the trust strategy, every agent that observes the honesty strategy (on top
of the base condition's overrides), over the same seeds and games. The pairs are the
conditions of one generated experiment, run by the one runner (``ail.session``, ``--jobs``
workers), so each pair's results folder rows are exactly ``ail sim``'s. The table gives
each pair's final cumulative net reward (mean over seeds) of the observers and of the
mentors; ``tournament.csv`` holds it, ``tournament.png`` draws both as heatmaps.

Strategies are any registered names (``ail list trust``), ``axelrod:<Strategy>`` (the
``axelrod`` extra) or plugins (``module:Class``).
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ail.config import (
    ConditionConfig,
    ConfigError,
    ExperimentConfig,
    load_experiment,
)
from ail.results import out_folder
from mdp.registry import REGISTRY

DEFAULT_AXELROD = ("axelrod:TitForTat", "axelrod:Grudger", "axelrod:GoByMajority")


@dataclass(frozen=True, slots=True)
class Match:
    """One (trust, honesty) pair's outcome: means over seeds, each summed over the agents
    that observe (its contracts) or mentor (its net)."""

    trust: str
    honesty: str
    observers: float  # final cumulative net reward, summed over the observing agents
    mentors: float  # the same over the mentoring agents
    accepted: float  # the observing agents' contracts a seed, accepted ...
    honored: float  # ... honored ...
    cheated: float  # ... and cheated (once the first observer's, totals over seeds)


def condition_name(trust: str, honesty: str) -> str:
    """A condition name safe in run ids and keys (``axelrod:X`` -> ``axelrod-X``)."""
    clean = re.compile(r"[^A-Za-z0-9_.-]")
    return f"{clean.sub('-', trust)}__vs__{clean.sub('-', honesty)}"


def tournament_experiment(
    base: ExperimentConfig, condition: str | None, trusts: Sequence[str], honesties: Sequence[str]
) -> ExperimentConfig:
    """The experiment whose conditions are every (trust, honesty) pair."""
    import msgspec

    names = [c.name for c in base.conditions]
    if condition is not None and condition not in names:
        raise ConfigError("--condition", f"expected one of {names}, got {condition!r}")
    start = base.conditions[names.index(condition) if condition else 0]
    mentors = [a.name for a in base.agents_for(start) if a.kind.mentors]
    observers = [a.name for a in base.agents_for(start) if a.kind.observes]
    if not mentors or not observers:
        raise ConfigError(
            "experiment", "a tournament needs an agent that mentors and one that observes"
        )
    conditions = []
    for t in trusts:
        for h in honesties:
            over: dict[str, dict[str, Any]] = {a: dict(v) for a, v in start.agents.items()}
            for m in mentors:
                table = over.setdefault(m, {})
                table["mentor"] = {**table.get("mentor", {}), "trust": t}
            for o in observers:
                table = over.setdefault(o, {})
                table["observer"] = {**table.get("observer", {}), "honesty": h}
            conditions.append(ConditionConfig(
                name=condition_name(t, h), description=f"trust {t} against honesty {h}",
                agents=over,
            ))  # fmt: skip
    cfg = msgspec.structs.replace(
        base, name=f"tournament_{base.name}", conditions=tuple(conditions), record_games=()
    )
    for c in cfg.conditions:
        cfg.agents_for(c)  # every pair validated (unknown names, bad plugins) before a game
    return cfg


def matches(
    summary: dict[str, Any], cfg: ExperimentConfig, trusts: Sequence[str], honesties: Sequence[str]
) -> list[Match]:
    out = []
    for t in trusts:
        for h in honesties:
            cond = next(c for c in cfg.conditions if c.name == condition_name(t, h))
            block = summary["conditions"][cond.name]
            agents = cfg.agents_for(cond)
            obs = sum(block[a.name]["cum_net_mean"] for a in agents if a.kind.observes)
            men = sum(block[a.name]["cum_net_mean"] for a in agents if a.kind.mentors)
            observing = [block[a.name] for a in agents if a.kind.observes]

            def per_seed(key: str, observing: list[dict[str, Any]] = observing) -> float:
                return sum(b[key] / b["seeds"] for b in observing)

            out.append(Match(t, h, obs, men, per_seed("accepted"), per_seed("honored"),
                             per_seed("cheated")))  # fmt: skip
    return out


def table(results: Sequence[Match], trusts: Sequence[str], honesties: Sequence[str]) -> Any:
    """A rich Table: a row per trust strategy, a column per honesty strategy, each cell
    "observers / mentors" net reward."""
    from rich.table import Table

    t = Table(title="cumulative net reward: observers / mentors (mean over seeds)")
    t.add_column("trust \\ honesty", style="bold")
    for h in honesties:
        t.add_column(h, justify="right")
    by = {(m.trust, m.honesty): m for m in results}
    for tr in trusts:
        t.add_row(tr, *(f"{by[tr, h].observers:.1f} / {by[tr, h].mentors:.1f}" for h in honesties))
    return t


def write_csv(path: Path, results: Sequence[Match]) -> None:
    with path.open("w", encoding="utf-8", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(("trust", "honesty", "observers_net", "mentors_net", "accepted_per_seed",
                    "honored_per_seed", "cheated_per_seed"))  # fmt: skip
        for m in results:
            counts = (f"{x:.12g}" for x in (m.accepted, m.honored, m.cheated))
            w.writerow((m.trust, m.honesty, f"{m.observers:.12g}", f"{m.mentors:.12g}", *counts))


def heatmap(path: Path, results: Sequence[Match], trusts: Sequence[str],
            honesties: Sequence[str]) -> None:  # fmt: skip
    """Observers' and mentors' net reward as two heatmaps, values written in the cells."""
    import numpy as np
    from matplotlib.figure import Figure

    by = {(m.trust, m.honesty): m for m in results}
    fig = Figure(figsize=(3.2 + 1.1 * len(honesties) * 2, 1.6 + 0.45 * len(trusts)),
                 layout="constrained")  # fmt: skip
    for ax, who in zip(fig.subplots(1, 2, sharey=True), ("observers", "mentors"), strict=True):
        grid = np.array([[getattr(by[t, h], who) for h in honesties] for t in trusts])
        im = ax.imshow(grid, cmap="RdBu", vmin=-abs(grid).max(), vmax=abs(grid).max())
        ax.set_xticks(range(len(honesties)), honesties, rotation=40, ha="right", fontsize=8)
        ax.set_yticks(range(len(trusts)), trusts, fontsize=8)
        for (i, j), v in np.ndenumerate(grid):
            ax.text(j, i, f"{v:.0f}", ha="center", va="center", fontsize=7)
        ax.set_title(f"{who}' net reward", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.savefig(path, dpi=120)


def add_parser(sub: Any) -> None:
    """The ``ail tournament`` flags, checked by the very types ``ail sim`` uses."""
    from ail.cli import games_arg, positive_int, seeds_arg  # (ail.cli calls this)

    p = sub.add_parser(
        "tournament",
        help="every trust strategy against every honesty strategy: a table and a heatmap",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--experiment", default="fig2b", help="the base experiment (default fig2b)")
    p.add_argument("--condition", default=None, help="its base condition (default: its first)")
    p.add_argument("--trust", default=None,
                   help="comma-separated trust strategies (default: every registered one and "
                   f"{', '.join(DEFAULT_AXELROD)} if axelrod is installed)")  # fmt: skip
    p.add_argument("--honesty", default=None, help="comma-separated honesty strategies "
                   "(default: every registered one)")  # fmt: skip
    p.add_argument("--seeds", type=seeds_arg, default=(1,), help="N, a,b,c or a-b (default 1)")
    p.add_argument("--games", type=games_arg, default=50,
                   help="games per pair and seed (default 50)")  # fmt: skip
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1,
                   help="worker processes")  # fmt: skip
    p.add_argument(
        "--out", type=out_folder, default=Path("results/tournament"), help="results folder"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true", help="replace results there that an "
                   "earlier ail tournament did not write (its own it replaces anyway)")  # fmt: skip


def _names(text: str | None, kind: str) -> list[str]:
    if text is not None:
        names = [x.strip() for x in text.split(",")]
        if not all(names) or len(set(names)) != len(names):
            raise ConfigError(f"--{kind}", f"expected distinct comma-separated {kind} "
                              f"strategies (`ail list {kind}`), got {text!r}")  # fmt: skip
        return names
    names = REGISTRY.names(kind)
    if kind == "trust":
        try:
            import axelrod  # noqa: F401
        except ImportError:
            return names
        names += list(DEFAULT_AXELROD)
    return names


def cmd_tournament(args: argparse.Namespace) -> int:
    from rich.console import Console

    from ail.results import check_own, mark_own
    from ail.session import in_process_hub, run_experiment

    trusts, honesties = _names(args.trust, "trust"), _names(args.honesty, "honesty")
    base = load_experiment(args.experiment).with_overrides(seeds=args.seeds, games=args.games)
    cfg = tournament_experiment(base, args.condition, trusts, honesties)
    check_own(args.out, "ail-tournament", force=args.force)
    info = run_experiment(cfg, args.out, hub_factory=in_process_hub, show_progress=not args.quiet,
                          mode="force", jobs=args.jobs)  # fmt: skip
    mark_own(args.out, "ail-tournament")
    results = matches(info.summary, cfg, trusts, honesties)
    Console(width=max(100, 24 + 18 * len(honesties))).print(table(results, trusts, honesties))
    write_csv(args.out / "tournament.csv", results)
    print(f"{len(trusts)} trust x {len(honesties)} honesty strategies, {len(base.seeds)} seed(s) "
          f"x {args.games} games, {info.seconds:.1f} s; {args.out / 'tournament.csv'}")  # fmt: skip
    try:
        heatmap(args.out / "tournament.png", results, trusts, honesties)
        print(f"figure: {args.out / 'tournament.png'}")
    except ImportError:
        print("(no heatmap: install the extra 'plot')", file=sys.stderr)
    return 0
