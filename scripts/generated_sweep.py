"""Side payments against the control on generated maze12-like domains (issue 12, point 7).

For each of N generated domains (``mdp.generate``, seeds FIRST..FIRST+N-1) this runs, in
process, an experiment with fig2b's two conditions — ``side_payments`` and ``control``
(the mentor's ``responds = false``) — over K seeds, with the observer and the mentor at
the agents' defaults (the paper's: δ = 0.9, not fig2b's 0.7), and prints per domain the
paid and control observers' final cumulative net reward (mean ± s.d. over seeds), whether
paid beats control, and for the domains where it does not, why: whether the observer
offered, whether the mentor accepted, whether the control found the high terminal on its
own. The last line is the fraction of domains where paid beats control.

    python scripts/generated_sweep.py --domains 20 --seeds 5 --games 300 [--first S]
        [--out DIR [--reuse]] [--jobs N] [--record docs/results/generated.json]

Exit status 0 when paid beats control on more than half of the domains, else 1.

The maps are written to a temporary folder (or DIR/maps) and passed by path: generated
domains are not registered, and no experiment file is written.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from ail.claims import GENERATED_RULE, generated_verdict
from ail.config import AgentConfig, ExperimentConfig, parse_experiment, to_table
from ail.plot import Results, end_state_shares, load_results, per_seed_series
from ail.session import run_experiment
from mdp.domain import parse_map
from mdp.generate import generate, measure
from protocol.messages import Kind

# fig2b's two conditions, with the agents left at their defaults (the paper's delta = 0.9)
EXPERIMENT = """\
name = {name}
description = "fig2b's conditions on a generated domain (scripts/generated_sweep.py)"
domain = {domain}
games = {games}
seeds = {seeds}
max_steps = 150

[[agents]]
name = "observer"
kind = "observer"

[[agents]]
name = "mentor"
kind = "mentor"

[[conditions]]
name = "side_payments"
description = "Algorithms 1 and 2: Bayesian VOD pricing, a selfish mentor."

[[conditions]]
name = "control"
description = "The same learner; the mentor ignores every offer."
[conditions.agents.mentor]
mentor.responds = false
"""


@dataclass(frozen=True, slots=True)
class ControlSeed:
    """How one control run went: whether and when it reached T, and whether the unpaid
    mentor happened to pass O before (the control observer's ``demos_at_start``)."""

    seed: int
    first_high: int | None  # the first game it ended at T
    shown: int | None  # the first game in which the unpaid mentor passed O

    def story(self) -> str:
        if self.first_high is None:
            return ""
        if self.shown is not None and self.shown < self.first_high:
            return (
                f"seed {self.seed}: the unpaid mentor passed O by accident in game "
                f"{self.shown}, the control took T from game {self.first_high}"
            )
        return f"seed {self.seed}: the control found T on its own (first in game {self.first_high})"


@dataclass(frozen=True, slots=True)
class DomainResult:
    name: str
    size: int
    paid: tuple[float, float]  # final cumulative net reward, mean and s.d. over seeds
    control: tuple[float, float]
    seed_wins: int  # seeds where paid > control
    seeds: int
    offers: int
    accepted: int
    paid_total: float  # mean over seeds of what the paid observer paid
    paid_high: float  # share of the paid observer's last 50 games ending at high
    control_high: float
    control_runs: tuple[ControlSeed, ...]
    min_price: float | None  # least payment the mentor's Alg. 2 accepts at game 0

    @property
    def beats(self) -> bool:
        return self.paid[0] > self.control[0]

    @property
    def control_found(self) -> list[ControlSeed]:
        return [r for r in self.control_runs if r.first_high is not None]

    def causes(self) -> list[str]:
        """Why paid does not beat control, from what the run recorded."""
        out = []
        if self.offers == 0:
            out.append("the observer never offered")
        elif self.accepted == 0:
            out.append(f"the mentor never accepted ({self.offers} offers)")
        out += [r.story() for r in self.control_found]
        if self.accepted and self.paid_high < 0.5:
            out.append(
                f"{self.accepted} demonstrations bought, yet the paid observer ends at high "
                f"in only {self.paid_high:.0%} of its last 50 games"
            )
        gain = self.paid[0] + self.paid_total - self.control[0]
        if self.accepted and self.paid_total > gain:
            out.append(f"payments ({self.paid_total:.1f}) exceed the reward gained ({gain:.1f})")
        return out or ["no single cause recorded"]


def experiment(name: str, path: Path, seeds: int, games: int) -> ExperimentConfig:
    text = EXPERIMENT.format(
        name=json.dumps(name),
        domain=json.dumps(str(path)),
        games=games,
        seeds=json.dumps(list(range(1, seeds + 1))),
    )
    return parse_experiment(text, source=f"generated_sweep {name}")


def control_runs(res: Results, high: set[int]) -> tuple[ControlSeed, ...]:
    rows = [r for r in res.games if r.condition == "control" and r.agent == "observer"]
    shown = [
        m
        for m in res.metrics
        if m.condition == "control" and m.agent == "observer"
        and m.metric == "demos_at_start" and m.value > 0
    ]  # fmt: skip
    out = []
    for seed in sorted({r.seed for r in rows}):
        hits = [r.game for r in rows if r.seed == seed and r.terminal and r.end_state in high]
        # demos_at_start is read at a game's start: the pass was in the game before
        seen = [m.game - 1 for m in shown if m.seed == seed]
        out.append(ControlSeed(seed, min(hits, default=None), min(seen, default=None)))
    return tuple(out)


def run_domain(
    seed: int, size: int | None, root: Path, seeds: int, games: int, reuse: bool, jobs: int = 1
) -> DomainResult:
    """Generate, run (unless ``reuse`` finds this very map's results) and read back."""
    text = generate(seed, size=size)
    domain = parse_map(text)
    path = root / "maps" / f"{domain.name}.map"
    out = root / "results" / domain.name
    cfg = experiment(domain.name, path, seeds, games)
    summary = out / "summary.json"
    same_map = path.is_file() and path.read_text(encoding="utf-8") == text
    done = reuse and same_map and summary.is_file()
    if done:
        meta = json.loads(summary.read_text(encoding="utf-8"))
        done = meta.get("games") == games and meta.get("seeds") == list(cfg.seeds)
    if not done:
        path.write_text(text, encoding="utf-8")
        run_experiment(cfg, out, show_progress=False, mode="force", jobs=jobs)
    conds = json.loads(summary.read_text(encoding="utf-8"))["conditions"]
    res = load_results(out)
    m = measure(domain)
    high = {domain.cell_index(c) for c in m.high}
    shares = end_state_shares(res.games, "observer")
    finals = {
        c: [float(s[-1]) for s in per_seed_series(res.games, c, "observer").values()]
        for c in ("side_payments", "control")
    }
    paid, ctrl = conds["side_payments"]["observer"], conds["control"]["observer"]
    return DomainResult(
        name=domain.name,
        size=domain.shape[0],
        paid=(paid["cum_net_mean"], paid["cum_net_sd"]),
        control=(ctrl["cum_net_mean"], ctrl["cum_net_sd"]),
        seed_wins=sum(
            p > c for p, c in zip(finals["side_payments"], finals["control"], strict=True)
        ),
        seeds=seeds,
        offers=paid["offers"],
        accepted=paid["accepted"],
        paid_total=paid["paid_mean"],
        paid_high=sum(v for k, v in shares["side_payments"].items() if k in high),
        control_high=sum(v for k, v in shares["control"].items() if k in high),
        control_runs=control_runs(res, high),
        min_price=m.min_price,
    )


def print_settings() -> None:
    """The settings every domain's agents run with (the defaults, as resolved)."""
    obs = AgentConfig(name="observer", kind=Kind.OBSERVER)
    for table in ("learner", "observer", "mentor"):
        part = to_table(getattr(obs, table))
        print(f"{table + ':':<10}" + ", ".join(f"{k}={v!r}" for k, v in part.items()))
    cfg = ExperimentConfig(name="x", domain="maze12", games=1, agents=(obs,))
    print(f"world:    gamma={cfg.gamma}, max_steps=the map's (maze-like maps: 150), "
          f"failure=the map's (0.15)")  # fmt: skip
    print("conditions: side_payments; control (mentor responds=false), as in fig2b")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--domains", type=int, default=20, help="generated domains N")
    p.add_argument("--first", type=int, default=0, help="generator seed of the first domain")
    p.add_argument("--seeds", type=int, default=5, help="experiment seeds K per domain")
    p.add_argument("--games", type=int, default=300, help="games per (condition, seed)")
    p.add_argument("--size", type=int, default=None, help="side of every map (default random)")
    p.add_argument("--out", type=Path, default=None, help="keep maps and results here")
    p.add_argument(
        "--reuse",
        action="store_true",
        help="read the results already in --out for the same map, seeds and games",
    )
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        help="write the per-domain results and the claim as JSON here (docs/results/"
        "generated.json: the table of docs/RESULTS.md is rendered from it)",
    )
    args = p.parse_args(argv)

    print(
        f"{args.domains} generated domains (seeds {args.first}..{args.first + args.domains - 1})"
        f" x {args.seeds} seeds x {args.games} games, 2 conditions"
    )
    print_settings()
    with tempfile.TemporaryDirectory(prefix="generated_sweep_") as tmp:
        root = Path(tmp) if args.out is None else args.out
        (root / "maps").mkdir(parents=True, exist_ok=True)
        print(f"maps and results in {root}" + (" (removed at exit)" if args.out is None else ""))
        print(
            f"{'domain':<8} {'n':>3} {'paid':>17} {'control':>17}  beats  seeds  "
            f"offers accepted paid_sum paid@T ctrl@T ctrl_seeds@T min_price   s"
        )
        results: list[DomainResult] = []
        for seed in range(args.first, args.first + args.domains):
            t0 = time.perf_counter()
            r = run_domain(seed, args.size, root, args.seeds, args.games, args.reuse, args.jobs)
            results.append(r)
            price = "none" if r.min_price is None else f"{r.min_price:.2f}"
            print(
                f"{r.name:<8} {r.size:>3} {r.paid[0]:>8.1f} ± {r.paid[1]:>6.1f} "
                f"{r.control[0]:>8.1f} ± {r.control[1]:>6.1f}  {'yes' if r.beats else 'NO':>5}  "
                f"{r.seed_wins}/{r.seeds}  {r.offers:>6} {r.accepted:>8} {r.paid_total:>8.1f} "
                f"{r.paid_high:>6.0%} {r.control_high:>6.0%} "
                f"{len(r.control_found)}/{r.seeds:<10} {price:>9} "
                f"{time.perf_counter() - t0:>4.0f}",
                flush=True,
            )
    losers = [r for r in results if not r.beats]
    for r in losers:
        print(f"{r.name}: paid does not beat control: " + "; ".join(r.causes()))
    for r in results:
        if r.beats and r.control_found:
            stories = "; ".join(c.story() for c in r.control_found)
            print(f"{r.name}: paid wins, but the control reached T too: {stories}")
    wins = len(results) - len(losers)
    gaps = [r.paid[0] - r.control[0] for r in results]
    print(
        f"paid beats control on {wins}/{len(results)} domains ({wins / len(results):.0%}); "
        f"median gap {statistics.median(gaps):.1f}"
    )
    holds, p = generated_verdict(wins, len(results))  # the code's verdict, not the record's
    verdict = "holds" if holds else "does not hold"
    print(f"sign test over the domains: p = {p:.2g}; {GENERATED_RULE}: {verdict}")
    if args.record is not None:
        record = {
            "claim": "side payments beat the control on most generated domains",
            "domains": len(results),
            "wins": wins,
            "seeds": args.seeds,
            "games": args.games,
            "first": args.first,
            "date": time.strftime("%Y-%m-%d"),
            "results": [
                {"name": r.name, "size": r.size, "paid": r.paid, "control": r.control,
                 "seed_wins": r.seed_wins, "offers": r.offers, "accepted": r.accepted,
                 "paid_total": r.paid_total, "beats": r.beats,
                 "causes": [] if r.beats else r.causes()}
                for r in results
            ],
        }  # fmt: skip
        args.record.parent.mkdir(parents=True, exist_ok=True)
        args.record.write_text(json.dumps(record, indent=1, ensure_ascii=False) + "\n")
    return 0 if holds else 1


if __name__ == "__main__":
    sys.exit(main())
