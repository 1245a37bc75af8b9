"""Run the full versions of every shipped experiment and print every number of its claims.

Run: ``.venv/bin/python scripts/reproduce.py [fig2b fig2c ...] [--out results/reproduce]``.
For each experiment: ``ail sim`` with the paper's counts (the TOML's), the claims of
``ail.claims`` with their numbers, and the figures of ``ail plot``. This is what
``docs/RESULTS.md`` reports; on this 2-core machine the whole set takes tens of minutes
(fig2b alone about one).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from ail.claims import check, report
from ail.config import load_experiment
from ail.session import run_experiment
from mdp.registry import REGISTRY

ALL = tuple(REGISTRY.names("experiment"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiments", nargs="*", default=list(ALL))
    ap.add_argument("--out", type=Path, default=Path("results/reproduce"))
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    args = ap.parse_args()
    failed = 0
    for name in args.experiments:
        cfg = load_experiment(name)
        out = args.out / name
        t0 = time.perf_counter()
        run_experiment(cfg, out, show_progress=False, mode="force", jobs=args.jobs)
        dt = time.perf_counter() - t0
        claims = check(out)
        failed += sum(not c.holds for c in claims)
        print(f"== {name}: {len(cfg.seeds)} seeds x {cfg.games} games x "
              f"{len(cfg.conditions)} conditions, {dt:.0f} s, results in {out}")  # fmt: skip
        print(report(claims))
        if not args.no_plots:
            from ail.plot import PlotDependencyError, plot_results

            try:
                for p in plot_results(out):
                    print(f"   figure {p}")
            except PlotDependencyError as err:
                print(f"   (no figures: {err})")
    print(f"\n{failed} claim(s) do not hold")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
