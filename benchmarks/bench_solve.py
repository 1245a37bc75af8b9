"""Timings of the shared MDP math on open gridworlds (run: python benchmarks/bench_solve.py).

Policy iteration at 144 … 100,000 states against a dense-numpy Howard policy iteration
measured in the same run (144 and 1,024 states only: it is O(S³) per step), sampling one
Dirichlet model at 10,000 states, and evaluate_many with K = 20 models against K separate
solves. Targets on the 2-core machine: 10,000 states under 0.5 s, 100,000 under 5 s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TypeVar

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from gridgen import open_grid

from mdp.dirichlet import SparseDirichlet
from mdp.model import FloatArray, IntArray, Transitions, n_actions_of
from mdp.solve import evaluate_many, policy_evaluation, run_policy_iteration

GAMMA = 0.95
X = TypeVar("X")


def timed(fn: Callable[[], X], repeats: int) -> tuple[float, X]:
    """Median wall time of ``repeats`` calls, and the last result."""
    times: list[float] = []
    out = fn()  # warm-up (imports, caches); not timed when repeats > 1
    if repeats == 1:
        t = time.perf_counter()
        out = fn()
        return time.perf_counter() - t, out
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def dense_policy_iteration(
    T: Transitions, R: FloatArray, gamma: float
) -> tuple[IntArray, FloatArray, int]:
    """Textbook Howard PI on dense arrays: np.linalg.solve per step, argmax improvement."""
    S = T.shape[1]
    A = n_actions_of(T)
    P = T.toarray().reshape(A, S, S)
    s = np.arange(S)
    pi = np.zeros(S, dtype=np.int64)
    for it in range(1, 1000):
        V = np.asarray(np.linalg.solve(np.eye(S) - gamma * P[pi, s, :], R), dtype=np.float64)
        Q = R[None, :] + gamma * (P @ V)
        best = Q.max(axis=0)
        keep = Q[pi, s] >= best - 1e-12 * max(1.0, float(np.abs(V).max()))
        if keep.all():
            return pi, V, it
        pi = np.where(keep, pi, np.argmax(Q, axis=0))
    raise RuntimeError("dense policy iteration did not converge")


def evaluate_separately(models: list[Transitions], R: FloatArray, pi: IntArray) -> FloatArray:
    """The baseline of evaluate_many: one sparse solve per model."""
    return np.array([policy_evaluation(m, R, GAMMA, pi) for m in models])


def main(sides: list[int]) -> None:
    print(f"open gridworlds, 4 actions, fail 0.15, goal +1, step -0.04, gamma {GAMMA}\n")
    head = (
        f"{'states':>8} {'PI s':>9} {'exact':>5} {'mpi':>4} {'sweeps':>6}"
        f" {'dense s':>9} {'dense/PI':>8} {'|dV|':>8}"
    )
    print(head)
    print("-" * len(head))
    for n in sides:
        T, R, _ = open_grid(n)
        S = n * n
        repeats = 5 if S <= 2000 else (3 if S <= 20000 else 1)
        t_pi, res = timed(partial(run_policy_iteration, T, R, GAMMA), repeats)
        row = (
            f"{S:>8} {t_pi:>9.4f} {res.n_improvements:>5} {res.n_mpi_improvements:>4}"
            f" {res.n_sweeps:>6}"
        )
        if S <= 2000:
            t_d, (_, Vd, _) = timed(partial(dense_policy_iteration, T, R, GAMMA), 3)
            row += f" {t_d:>9.4f} {t_d / t_pi:>8.1f} {np.abs(Vd - res.V).max():>8.1e}"
        print(row, flush=True)

    print("\nSparseDirichlet.sample (support = the gridworld's τ pattern, prior 0.1)")
    T, R, _ = open_grid(100)
    d = SparseDirichlet(T, prior=0.1)
    rng = np.random.default_rng(0)
    t1, _ = timed(lambda: d.sample(rng, 1), 20)
    t20, _ = timed(lambda: d.sample(rng, 20), 3)
    print(
        f"  10,000 states, nnz {d.nnz}: one model {t1 * 1e3:.2f} ms, 20 models {t20 * 1e3:.1f} ms"
    )

    print("\nevaluate_many, K = 20 models sampled from Dirichlet counts, one policy")
    for n in (12, 32):
        T, R, _ = open_grid(n)
        S = n * n
        d = SparseDirichlet(T, prior=0.1)
        models = d.sample(np.random.default_rng(1), 20)
        pi = run_policy_iteration(T, R, GAMMA).policy
        t_b, Vb = timed(partial(evaluate_many, models, R, GAMMA, pi), 5)
        t_s, Vs = timed(partial(evaluate_separately, models, R, pi), 5)
        diff = float(np.abs(Vb - Vs).max())
        print(
            f"  {S:>5} states: batched {t_b * 1e3:.2f} ms, 20 separate solves "
            f"{t_s * 1e3:.2f} ms (x{t_s / t_b:.1f}), max |dV| {diff:.1e}"
        )


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--sides", type=int, nargs="+", default=[12, 32, 100, 316], help="grid side lengths"
    )
    main(ap.parse_args().sides)
