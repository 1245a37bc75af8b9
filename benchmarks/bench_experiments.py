"""Wall time of whole shipped experiments in process (``ail sim``), with per-game cost.

Run: ``.venv/bin/python benchmarks/bench_experiments.py [fig2b ...] [--games N] [--seeds S]``.
Prints the time of each experiment (every condition × seed × game, results written to a
temporary folder) and the mean cost of one game; the issue's target for the full fig2b
(5 seeds × 300 games × 2 conditions) is under 3 minutes on this 2-core machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ail.config import load_experiment, parse_seeds
from ail.session import run_experiment


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiments", nargs="*", default=["fig2b"])
    ap.add_argument("--games", type=int, default=None)
    ap.add_argument("--seeds", type=parse_seeds, default=None)
    args = ap.parse_args()
    print(f"{'experiment':<10}{'runs':>6}{'games':>8}{'seconds':>10}{'ms/game':>10}")
    for name in args.experiments:
        cfg = load_experiment(name).with_overrides(seeds=args.seeds, games=args.games)
        runs = len(cfg.conditions) * len(cfg.seeds)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run_experiment(cfg, Path(tmp), show_progress=False)
            dt = time.perf_counter() - t0
        games = runs * cfg.games
        print(f"{name:<10}{runs:>6}{games:>8}{dt:>10.1f}{1e3 * dt / games:>10.1f}")


if __name__ == "__main__":
    main()
