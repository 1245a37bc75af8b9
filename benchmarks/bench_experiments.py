"""Wall time of whole shipped experiments in process (``ail sim``), with per-game cost.

Run: ``.venv/bin/python benchmarks/bench_experiments.py [fig2b ...] [--games N] [--seeds S]``.
Prints the time of each experiment (every condition × seed × game, results written to a
temporary folder) and the mean cost of one game. ``python -m benchmarks`` reports the same
figures (:func:`measure`) beside one plain policy evaluation of the experiment's domain.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # runnable as a script

from ail.config import load_experiment, parse_seeds
from ail.session import run_experiment


def measure(
    name: str, games: int | None = None, seeds: tuple[int, ...] | None = None, jobs: int = 1
) -> dict[str, Any]:
    """Play experiment ``name`` in process (optionally fewer games or seeds; ``jobs`` worker
    processes, as ``ail sim --jobs``): its runs (condition × seed), games, wall seconds,
    seconds per game and games per second."""
    cfg = load_experiment(name).with_overrides(seeds=seeds, games=games)
    runs = len(cfg.conditions) * len(cfg.seeds)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_experiment(cfg, Path(tmp), show_progress=False, jobs=jobs)
        dt = time.perf_counter() - t0
    n = runs * cfg.games
    return {
        "experiment": name,
        "domain": cfg.domain,
        "runs": runs,
        "jobs": jobs,
        "games": n,
        "seconds": dt,
        "s_per_game": dt / n,
        "games_per_s": n / dt,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("experiments", nargs="*", default=["fig2b"])
    ap.add_argument("--games", type=int, default=None)
    ap.add_argument("--seeds", type=parse_seeds, default=None)
    args = ap.parse_args()
    print(f"{'experiment':<10}{'runs':>6}{'games':>8}{'seconds':>10}{'ms/game':>10}")
    for name in args.experiments:
        r = measure(name, args.games, args.seeds)
        print(
            f"{name:<10}{r['runs']:>6}{r['games']:>8}{r['seconds']:>10.1f}"
            f"{1e3 * r['s_per_game']:>10.1f}"
        )


if __name__ == "__main__":
    main()
