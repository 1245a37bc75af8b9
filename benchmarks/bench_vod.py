"""Timing of the VOD maps at the largest planned size (10,000 states).

Run: ``.venv/bin/python benchmarks/bench_vod.py [--states S] [--samples N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from observer_agent.vod import NormalGamma, StateValuePosteriors


def main(n_states: int, n_samples: int, n_histories: int, seed: int) -> dict[str, float]:
    """Seconds for: absorbing histories, the exact VOD map, the Monte Carlo VOD map."""
    rng = np.random.default_rng(seed)
    R = rng.normal(-0.05, 0.1, size=n_states)
    post = StateValuePosteriors(n_states, NormalGamma(0.0, 1.0, 2.0, 1.0))
    histories = [rng.integers(0, n_states, size=150) for _ in range(n_histories)]
    t0 = time.perf_counter()
    for h in histories:
        post.update_from_history(h, R, 0.95)
    t1 = time.perf_counter()
    exact = post.vod_exact_all(0.9)
    t2 = time.perf_counter()
    mc = post.vod_all(0.9, n_samples, rng)
    t3 = time.perf_counter()
    return {
        "update_per_history_s": (t1 - t0) / n_histories,
        "vod_exact_all_s": t2 - t1,
        "vod_all_s": t3 - t2,
        "max_rel_err_mc": float(np.max(np.abs(mc - exact) / exact)),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--states", type=int, default=10_000)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--histories", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for k, v in main(args.states, args.samples, args.histories, args.seed).items():
        print(f"{k}: {v:.4g}")
