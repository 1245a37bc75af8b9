"""MDP solving against pymdptoolbox and the memory-bandwidth limit (issue 14).

    python benchmarks/bench_solve.py                 # the table (a few minutes with the peer)
    python benchmarks/bench_solve.py --short         # 144 and 1,024 states only (CI: seconds)
    python benchmarks/bench_solve.py --json out.json # the table, and the figures as JSON
    python benchmarks/bench_solve.py --json          # the JSON alone, on stdout

The MDPs are gridworlds with warps (``gridgen.warp_grid``: the paper's dynamics, 5% of the
cells warps back to the start, a goal that starts the next game) of 144, 1,024, 4,096 and
10,000 states. ``mdp.policy_iteration`` and ``mdp.value_iteration`` get the very P list
(A scipy CSR matrices), R, discount and, for value iteration, epsilon that pymdptoolbox's
``PolicyIteration`` and ``ValueIteration`` get, timed call for call (the peer's constructor
and ``run()``); the policies found are compared. pymdptoolbox runs where it is predicted
to finish within a minute (its policy iteration solves dense S×S systems: O(S³)), and
always where a target needs its time (policy iteration at 1,024 and 4,096 states: about
1.5 minutes at 4,096 here; a prediction from 144 states alone is unreliable).

Where the peer is quick (three of its runs within 10 s: up to 1,024 states here), ours and
the peer's are timed in three interleaved rounds and the ratio is the median of the
rounds' ratios (this shared machine has slow spells of seconds: measured, ours at 1,024
states took 5.0 ms in one run and 9–10 ms in another minutes later). Every target is a
ratio measured in the same run, except the issue's 100,000-state one,
which is absolute by definition (a time per nonzero is printed beside it). Also printed:
the time per nonzero of one Bellman backup of value iteration against the ~1 ns/nonzero a
sparse mat-vec costs here (the bandwidth limit, measured on the bare CSR kernel), and the
largest gridworld each solver solves within 10 s. ``--short`` exits 1 if a ratio falls
below half its target (only where the peer is installed: ``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

import numpy as np
import scipy
import scipy.sparse as sp
from scipy.sparse import _sparsetools

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # runnable as a script

from benchmarks.gridgen import open_grid, warp_grid
from mdp.model import FloatArray, IntArray, Transitions, unstack
from mdp.solve import (
    policy_iteration,
    q_values,
    run_policy_iteration,
    run_value_iteration,
    value_iteration,
)

GAMMA = 0.95
EPSILON = 1e-8  # value iteration, both solvers
SIZES = (144, 1_024, 4_096, 10_000)
SHORT_SIZES = (144, 1_024)
PI_TARGETS = {1_024: 100.0, 4_096: 1_000.0}  # ours faster than pymdptoolbox's PI by
LARGE_TARGET_S = 1.0  # a 100,000-state gridworld by policy iteration
PEER_LIMIT_S = 60.0  # skip a peer run predicted to take longer
ROUNDS = 3  # interleaved rounds of ours and the peer's, where the peer is quick
INTERLEAVE_BUDGET_S = 10.0  # ... that is, where ROUNDS of its runs take at most this
WITHIN_S = 10.0  # the largest gridworld solved within this
TIE = 1e-9  # relative: policies that differ only among actions this close are the same
X = TypeVar("X")


# ---------------------------------------------------------------------------- helpers


def timed(fn: Callable[[], X], budget: float = 0.5, max_runs: int = 21) -> tuple[float, X]:
    """Median wall time of ``fn``: at least one run, more while within ``budget`` seconds."""
    times: list[float] = []
    while True:
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
        if sum(times) >= budget or len(times) >= max_runs:
            return statistics.median(times), out


def fmt_s(t: float | None) -> str:
    if t is None:
        return "—"
    return f"{t * 1e3:.3g} ms" if t < 1.0 else f"{t:.3g} s"


def fmt_x(r: float | None) -> str:
    return "—" if r is None else f"{r:,.0f}×" if r >= 10 else f"{r:.2g}×"


def kernel_ns_per_nz(T: Transitions) -> float:
    """The bandwidth limit as measured here: scipy's bare CSR mat-vec kernel on T."""
    M, N = T.shape
    x, y = np.ones(N), np.zeros(M)

    def batch() -> None:
        for _ in range(20):
            _sparsetools.csr_matvec(M, N, T.indptr, T.indices, T.data, x, y)

    t, _ = timed(batch, budget=0.2)
    return t / 20 / T.nnz * 1e9


def disagreement(a: IntArray, b: IntArray, Q: FloatArray, tol: FloatArray) -> dict[str, int]:
    """States where policies ``a`` and ``b`` differ, and of those the ones where either
    action falls short of the best Q (from the exact V*) by more than ``tol``."""
    s = np.arange(a.size)
    best = Q.max(axis=0)
    diff = a != b
    short = diff & ((Q[a, s] < best - tol) | (Q[b, s] < best - tol))
    return {"differ": int(diff.sum()), "not_tied": int(short.sum())}


# ---------------------------------------------------------------------------- the peer


def load_peer() -> tuple[ModuleType | None, str]:
    """pymdptoolbox's ``mdp`` module and its version, or None and why not."""
    try:
        import mdptoolbox.mdp as peer  # type: ignore[import-untyped,import-not-found,unused-ignore]
    except Exception as err:  # not installed, or broken on this numpy
        return None, f"{type(err).__name__}: {err}"
    return peer, importlib.metadata.version("pymdptoolbox")


def run_peer(
    peer: ModuleType, kind: str, P: list[Any], R: FloatArray
) -> tuple[float, float, IntArray, FloatArray, int]:
    """One pymdptoolbox solve: (total s, run() s, policy, V, iterations)."""
    with warnings.catch_warnings():  # its checks compare sparse matrices with 0
        warnings.simplefilter("ignore", sp.SparseEfficiencyWarning)
        t0 = time.perf_counter()
        if kind == "pi":
            m = peer.PolicyIteration(P, R, GAMMA)
        else:
            m = peer.ValueIteration(P, R, GAMMA, epsilon=EPSILON)
        t1 = time.perf_counter()
        m.run()
        t2 = time.perf_counter()
    return t2 - t0, t2 - t1, np.array(m.policy, dtype=np.int64), np.array(m.V), int(m.iter)


def predict(history: Sequence[tuple[int, float]], S: int, exponent: float) -> float | None:
    """Time at ``S`` states by a power law from the largest measured size: its exponent
    through the last two sizes (within [1, ``exponent``]), else ``exponent``."""
    if not history:
        return None
    points = sorted(history)
    S1, t1 = points[-1]
    if len(points) >= 2:
        S0, t0 = points[-2]
        exponent = min(exponent, max(1.0, np.log(t1 / t0) / np.log(S1 / S0)))
    return float(t1 * (S / S1) ** exponent)


# ---------------------------------------------------------------------------- measurements


def measure_size(
    S: int, peer: ModuleType | None, peer_history: dict[str, list[tuple[int, float]]]
) -> dict[str, Any]:
    """Every figure at one size; ``peer_history`` (per solver kind) predicts peer times."""
    T, R = warp_grid(S)
    A = T.shape[0] // S
    P = [sp.csr_matrix(m) for m in unstack(T, A)]  # pymdptoolbox's documented input
    row: dict[str, Any] = {"states": S, "actions": A, "nonzeros": int(T.nnz)}
    solvers: dict[str, Callable[[], object]] = {
        "pi": lambda: policy_iteration(P, R, GAMMA),
        "vi": lambda: value_iteration(P, R, GAMMA, epsilon=EPSILON),
    }
    t_pi, (pi, V) = timed(lambda: policy_iteration(P, R, GAMMA))
    t_vi, (pi_vi, V_vi) = timed(lambda: value_iteration(P, R, GAMMA, epsilon=EPSILON))
    t_vi_T, vi = timed(lambda: run_value_iteration(T, R, GAMMA, epsilon=EPSILON))
    pi_res = run_policy_iteration(T, R, GAMMA)
    Q = q_values(T, R, GAMMA, V)
    tie = TIE * np.maximum(1.0, np.abs(V))
    row["pi"] = {
        "ours_s": t_pi,
        "exact_steps": pi_res.n_improvements,
        "mpi_steps": pi_res.n_mpi_improvements,
        "sweeps": pi_res.n_sweeps,
    }
    row["vi"] = {
        "ours_s": t_vi,
        "iterations": vi.n_iterations,
        "vs_pi": disagreement(pi_vi, pi, Q, np.full(S, EPSILON)),
        "max_dV": float(np.abs(V_vi - V).max()),
    }
    row["sweep"] = {
        "limit_ns_per_nz": kernel_ns_per_nz(T),
        "ours_vi_ns_per_nz": t_vi_T / vi.n_iterations / T.nnz * 1e9,
    }
    for kind, exponent, ours_pi in (("pi", 3.0, pi), ("vi", 2.0, pi_vi)):
        fig = row[kind]
        guess = predict(peer_history[kind], S, exponent)
        fig["target"] = PI_TARGETS.get(S) if kind == "pi" else None
        if peer is None:
            fig["peer_skipped"] = "not installed"
            continue
        if guess is not None and guess > PEER_LIMIT_S and fig["target"] is None:
            fig["peer_skipped"] = f"predicted {guess:.0f} s > {PEER_LIMIT_S:.0f} s"
            continue
        total, run_s, pi_p, V_p, iters = run_peer(peer, kind, P, R)
        peer_history[kind].append((S, total))
        # where the peer is quick, interleave: ours then the peer's again, each round's
        # ratio under the same conditions, the median of ROUNDS ratios (a shared
        # machine's slow spells hit one round, not the figure)
        solve = solvers[kind]
        ratios, peers, ours = [total / fig["ours_s"]], [total], [fig["ours_s"]]
        rounds = ROUNDS if total * ROUNDS <= INTERLEAVE_BUDGET_S else 1
        for _ in range(rounds - 1):
            t_ours, _ = timed(solve)
            t_peer = run_peer(peer, kind, P, R)[0]
            ratios.append(t_peer / t_ours)
            peers.append(t_peer)
            ours.append(t_ours)
        fig["ours_s"] = statistics.median(ours)
        fig.update(
            rounds=rounds,
            round_ratios=ratios,
            peer_s=statistics.median(peers),
            peer_run_s=run_s,
            peer_iterations=iters,
            ratio=statistics.median(ratios),
            ratio_run=run_s / fig["ours_s"],
            vs_ours=disagreement(pi_p, ours_pi, Q, tie if kind == "pi" else np.full(S, EPSILON)),
            max_dV=float(np.abs(V_p - (V if kind == "pi" else V_vi)).max()),
        )
        if kind == "vi":
            fig["peer_vs_pi"] = disagreement(pi_p, pi, Q, np.full(S, EPSILON))
            row["sweep"]["peer_vi_ns_per_nz"] = run_s / iters / T.nnz * 1e9
        if fig["target"] is not None:
            fig["met"] = bool(fig["ratio"] >= fig["target"])
    return row


def measure_large() -> list[dict[str, Any]]:
    """Policy iteration at ~100,000 states: the open grid of the issue's 'today 1.0-1.5 s',
    and the gridworld with warps of the table."""
    out = []
    for name, (T, R) in (
        ("open grid 316×316", open_grid(316)[:2]),
        ("gridworld with warps", warp_grid(100_000)),
    ):
        t, res = timed(partial(run_policy_iteration, T, R, GAMMA), budget=2.0)
        out.append(
            {
                "name": name,
                "states": int(T.shape[1]),
                "nonzeros": int(T.nnz),
                "ours_s": t,
                "target_s": LARGE_TARGET_S,
                "met": bool(t < LARGE_TARGET_S),
                "exact_steps": res.n_improvements,
                "sweeps": res.n_sweeps,
            }
        )
    return out


def ladder(start: int, stop: int) -> list[int]:
    """Sizes from ``start`` growing by √2 up to ``stop``."""
    k = 0
    out = []
    while (S := round(start * 2 ** (k / 2))) <= stop:
        out.append(S)
        k += 1
    return out


def largest_within(
    solve: Callable[[int], float], sizes: Sequence[int], exponent: float
) -> dict[str, Any]:
    """The largest of ``sizes`` solved within WITHIN_S seconds: stops at the first size
    over it, or before one predicted (power law from the last size) at twice over it."""
    tried: list[tuple[int, float]] = []
    best: tuple[int, float] | None = None
    beyond: dict[str, Any] | None = None
    for S in sizes:
        guess = predict(tried, S, exponent)
        if guess is not None and guess > 2 * WITHIN_S:
            beyond = {"states": S, "predicted_s": guess}
            break
        t = solve(S)
        tried.append((S, t))
        if t > WITHIN_S:
            beyond = {"states": S, "seconds": t}
            break
        best = (S, t)
    return {
        "states": None if best is None else best[0],
        "seconds": None if best is None else best[1],
        "next": beyond,
        "tried": [{"states": S, "seconds": t} for S, t in tried],
    }


def measure_largest(peer: ModuleType | None) -> dict[str, Any]:
    """Largest gridworld with warps within WITHIN_S s, for each solver."""

    def ours(kind: str) -> Callable[[int], float]:
        def solve(S: int) -> float:
            T, R = warp_grid(S)
            t = time.perf_counter()
            if kind == "pi":
                run_policy_iteration(T, R, GAMMA)
            else:
                run_value_iteration(T, R, GAMMA, epsilon=EPSILON)
            return time.perf_counter() - t

        return solve

    def theirs(kind: str) -> Callable[[int], float]:
        def solve(S: int) -> float:
            assert peer is not None
            T, R = warp_grid(S)
            P = [sp.csr_matrix(m) for m in unstack(T, T.shape[0] // S)]
            return run_peer(peer, kind, P, R)[0]

        return solve

    out = {
        "ours_pi": largest_within(ours("pi"), ladder(16_384, 2**23), 1.2),
        "ours_vi": largest_within(ours("vi"), ladder(16_384, 2**23), 1.1),
    }
    if peer is not None:
        out["peer_pi"] = largest_within(theirs("pi"), ladder(1_024, 2**16), 3.0)
        out["peer_vi"] = largest_within(theirs("vi"), ladder(1_024, 2**20), 2.0)
    return out


def machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }


def run(short: bool) -> dict[str, Any]:
    """Every figure as JSON-able data; ``short``: 144 and 1,024 states only."""
    peer, peer_info = load_peer()
    history: dict[str, list[tuple[int, float]]] = {"pi": [], "vi": []}
    out: dict[str, Any] = {
        "machine": machine(),
        "problem": {
            "generator": "benchmarks/gridgen.py warp_grid (5% warps, seed 0)",
            "gamma": GAMMA,
            "epsilon": EPSILON,
        },
        "peer": {
            "name": "pymdptoolbox",
            "available": peer is not None,
            ("version" if peer is not None else "missing"): peer_info,
        },
        "sizes": [measure_size(S, peer, history) for S in (SHORT_SIZES if short else SIZES)],
    }
    if not short:
        out["large"] = measure_large()
        out["largest_within_10s"] = measure_largest(peer)
    return out


# ---------------------------------------------------------------------------- output


def far_below(data: dict[str, Any]) -> list[str]:
    """Ratios below half their target (what fails CI)."""
    return [
        f"PI at {row['states']:,} states: {row['pi']['ratio']:.0f}× < half of "
        f"{row['pi']['target']:.0f}×"
        for row in data["sizes"]
        if row["pi"].get("ratio") is not None
        and row["pi"]["target"] is not None
        and row["pi"]["ratio"] < row["pi"]["target"] / 2
    ]


def table(data: dict[str, Any]) -> str:
    """The one table, and the same-problem check under it."""
    head = ("figure", "ours", "pymdptoolbox", "ratio", "(run() only)", "target", "met")
    rows: list[tuple[str, ...]] = []
    for kind, label in (("pi", "policy iteration"), ("vi", "value iteration")):
        for r in data["sizes"]:
            f = r[kind]
            peer = fmt_s(f.get("peer_s")) if "peer_s" in f else f"skipped ({f['peer_skipped']})"
            target = f.get("target")
            met = "" if "met" not in f else ("yes" if f["met"] else "NO")
            rows.append(
                (
                    f"{label}, {r['states']:,} states",
                    fmt_s(f["ours_s"]),
                    peer,
                    fmt_x(f.get("ratio")),
                    fmt_x(f.get("ratio_run")),
                    "—" if target is None else f"≥ {target:,.0f}×",
                    met,
                )
            )
    for r in data["sizes"]:
        w = r["sweep"]
        peer_ns = w.get("peer_vi_ns_per_nz")
        rows.append(
            (
                f"VI backup, ns/nonzero, {r['states']:,} states",
                f"{w['ours_vi_ns_per_nz']:.2f}",
                "—" if peer_ns is None else f"{peer_ns:.2f}",
                f"{w['ours_vi_ns_per_nz'] / w['limit_ns_per_nz']:.2f}× limit",
                "",
                f"~1 (bare mat-vec here: {w['limit_ns_per_nz']:.2f})",
                "",
            )
        )
    for big in data.get("large", []):
        rows.append(
            (
                f"policy iteration, {big['name']} ({big['states']:,} states)",
                fmt_s(big["ours_s"]),
                "—",
                "",
                "",
                f"< {big['target_s']:g} s",
                "yes" if big["met"] else "NO",
            )
        )
    largest = data.get("largest_within_10s", {})
    for kind, label in (("pi", "policy iteration"), ("vi", "value iteration")):
        if f"ours_{kind}" not in largest:
            continue
        ours = largest[f"ours_{kind}"]
        peer = largest.get(f"peer_{kind}")
        ratio = None if peer is None or not peer["states"] else ours["states"] / peer["states"]
        rows.append(
            (
                f"largest gridworld within 10 s, {label}",
                f"{ours['states']:,}" if ours["states"] else "—",
                "—" if peer is None or not peer["states"] else f"{peer['states']:,}",
                fmt_x(ratio),
                "",
                "—",
                "",
            )
        )
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in [head, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def checks(data: dict[str, Any]) -> str:
    """That both solvers solved the same problem, and what they found."""
    prob = data["problem"]
    out = [
        f"Same problem for both: one P list of A scipy CSR matrices per size, the same R, "
        f"discount {prob['gamma']}, value iteration to epsilon {prob['epsilon']:g}.",
        "pymdptoolbox's VI stops on the span of a step (< ε(1−γ)/γ) or its iteration bound, "
        "ours on its sup norm (< ε(1−γ)/(2γ)); both promise an ε-optimal policy.",
    ]
    for r in data["sizes"]:
        pi, vi = r["pi"], r["vi"]
        line = (
            f"{r['states']:>6,} states, {r['nonzeros']:,} nonzeros: ours PI "
            f"{pi['exact_steps']} exact step(s) after {pi['mpi_steps']} MPI steps, "
            f"{pi['sweeps']} sweeps; ours VI {vi['iterations']} iterations, policy differs "
            f"from PI at {vi['vs_pi']['differ']} states ({vi['vs_pi']['not_tied']} not "
            f"ε-optimal)"
        )
        if "vs_ours" in pi:
            line += (
                f"; pymdptoolbox PI ({pi['peer_iterations']} iterations) differs from ours at "
                f"{pi['vs_ours']['differ']} states ({pi['vs_ours']['not_tied']} not tied), "
                f"max |ΔV| {pi['max_dV']:.1e}"
            )
        if "vs_ours" in vi:
            line += (
                f"; pymdptoolbox VI ({vi['peer_iterations']} iterations) differs from our PI "
                f"at {vi['peer_vs_pi']['differ']} states "
                f"({vi['peer_vs_pi']['not_tied']} not ε-optimal)"
            )
        out.append(line)
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--short", action="store_true", help="144 and 1,024 states only (CI)")
    ap.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        metavar="PATH",
        help="write the figures as JSON to PATH; without PATH, print the JSON only",
    )
    args = ap.parse_args(argv)
    data = run(args.short)
    text = json.dumps(data, indent=2, ensure_ascii=False)
    if args.json == "-":
        print(text)
    else:
        if args.json:
            Path(args.json).write_text(text + "\n", encoding="utf-8")
        m = data["machine"]
        print(
            f"{m['processor']}, {m['cpus']} cpus, load {m['load_average'][0]:.2f}; numpy "
            f"{m['numpy']}, scipy {m['scipy']}, pymdptoolbox "
            f"{data['peer'].get('version', 'missing')}\n"
        )
        if not data["peer"]["available"]:
            print(
                f"The peer is missing: pymdptoolbox does not import "
                f"({data['peer']['missing']}); our own figures only "
                f"(pip install -e '.[bench]').\n"
            )
        print(table(data))
        print()
        print(checks(data))
    bad = far_below(data)
    for b in bad:
        print(f"far below target: {b}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
