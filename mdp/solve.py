"""Policy evaluation, policy iteration and value iteration on the sparse ``T``.

Conventions are pymdptoolbox's (and the paper's Eq. 2 without the mentor action):

    V(s) = R(s) + γ Σ_s' τ(s'|s, π(s)) V(s'),    Q[a, s] = R[s] + γ Σ_s' P[a][s, s'] V(s'),

with ``R`` of shape (S,) or (S, A) (then ``R[s, a]`` replaces ``R[s]``). A row of ``T`` may
sum to 0 (a terminal state: V(s) = R(s)) or, more generally, to less than 1; with γ < 1 the
linear systems below are then always non-singular.

Everything works on the stacked CSR ``T`` of :mod:`mdp.model`; the pymdptoolbox-style entry
points (:func:`policy_iteration`, :func:`value_iteration`) only call :func:`mdp.model.stack`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mdp.model import ROW_SUM_TOL, FloatArray, IntArray, Transitions, n_actions_of, stack

__all__ = [
    "PolicyIterationResult",
    "evaluate_many",
    "greedy",
    "policy_evaluation",
    "policy_iteration",
    "q_values",
    "run_policy_iteration",
    "solve_policy_iteration",
    "solve_value_iteration",
    "value_iteration",
]

# Modified policy iteration (the warm start): partial-evaluation sweeps per improvement,
# the relative Bellman residual at which we hand over to exact policy iteration, and a cap
# on the sweeps so that γ close to 1 falls back on exact steps instead of crawling.
_SWEEPS = 25
_HANDOVER = 1e-12
_MAX_SWEEPS = 5000


# ---------------------------------------------------------------------------- validation


def _check_gamma(gamma: float) -> float:
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.floating)):
        raise ValueError(f"gamma must be a float in [0, 1), got {gamma!r}")
    g = float(gamma)
    if not 0.0 <= g < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
    return g


def _check_T(T: Any, name: str = "T") -> Transitions:
    """A canonical float CSR of shape (A*S, S) with non-negative, substochastic rows."""
    if not sp.issparse(T):
        raise ValueError(
            f"{name} must be a scipy.sparse matrix of shape (A*S, S), got {type(T).__name__}"
        )
    raw: Any = T  # any scipy.sparse format
    out: Transitions = sp.csr_array(raw, dtype=np.float64)
    n_actions_of(out)  # raises on a shape that is not (A*S, S)
    if not out.has_canonical_format:
        out = out.copy()
        out.sum_duplicates()
    if out.nnz:
        if not np.isfinite(out.data).all():
            raise ValueError(f"{name} must hold finite probabilities")
        if (out.data < 0).any():
            raise ValueError(f"{name} must hold non-negative probabilities")
        sums = np.asarray(out.sum(axis=1)).ravel()
        r = int(np.argmax(sums))
        if sums[r] > 1.0 + ROW_SUM_TOL:
            S = out.shape[1]
            raise ValueError(
                f"{name}: row for state {r % S}, action {r // S} sums to {sums[r]:.12g}, "
                f"expected at most 1"
            )
    return out


def _rewards(R: npt.ArrayLike, S: int, A: int) -> FloatArray:
    """R as an (A, S) array: pymdptoolbox's (S,) reward on states or (S, A) on pairs."""
    arr = np.asarray(R, dtype=np.float64)
    if arr.shape == (S,):
        out = np.broadcast_to(arr, (A, S))
    elif arr.shape == (S, A):
        out = arr.T
    else:
        raise ValueError(f"R must have shape ({S},) or ({S}, {A}), got {arr.shape}")
    if not np.isfinite(out).all():
        raise ValueError("R must be finite")
    return out


def _check_V(V: npt.ArrayLike, S: int) -> FloatArray:
    arr = np.asarray(V, dtype=np.float64)
    if arr.shape != (S,):
        raise ValueError(f"V must have shape ({S},), got {arr.shape}")
    return arr


def _check_policy(policy: npt.ArrayLike, S: int, A: int, name: str = "policy") -> IntArray:
    arr = np.asarray(policy)
    if arr.shape != (S,):
        raise ValueError(f"{name} must have shape ({S},), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer actions, got dtype {arr.dtype}")
    pi = arr.astype(np.int64)
    bad = np.flatnonzero((pi < 0) | (pi >= A))
    if bad.size:
        s = int(bad[0])
        raise ValueError(f"{name}[{s}] must be an action in [0, {A}), got {pi[s]}")
    return pi


def _check_max_iter(max_iter: int) -> int:
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    return int(max_iter)


# ---------------------------------------------------------------------------- kernels


def _q(T: Transitions, Rsa: FloatArray, gamma: float, V: FloatArray) -> FloatArray:
    A, S = Rsa.shape
    return Rsa + gamma * np.asarray(T @ V).reshape(A, S)


def _policy_rows(T: Transitions, Rsa: FloatArray, pi: IntArray) -> tuple[Transitions, FloatArray]:
    """P_π (S×S) and R_π (S,) of a deterministic policy."""
    S = Rsa.shape[1]
    s = np.arange(S, dtype=np.int64)
    return _gather_rows(T, pi * S + s), np.ascontiguousarray(Rsa[pi, s])


def _gather_rows(T: Transitions, rows: IntArray) -> Transitions:
    """``T[rows]`` as a CSR, by index arithmetic (scipy's fancy indexing costs ~0.1 ms
    per call in overhead alone, which dominates small policy-evaluation loops)."""
    start = T.indptr[rows].astype(np.int64)
    length = T.indptr[rows + 1].astype(np.int64) - start
    indptr = np.zeros(rows.size + 1, dtype=np.int64)
    np.cumsum(length, out=indptr[1:])
    src = np.repeat(start - indptr[:-1], length) + np.arange(indptr[-1], dtype=np.int64)
    return sp.csr_array((T.data[src], T.indices[src], indptr), shape=(rows.size, T.shape[1]))


def _solve_discounted(P: Transitions, b: FloatArray, gamma: float) -> FloatArray:
    """x with (I − γP) x = b, by a sparse LU without pivoting.

    (I − γP) is strictly row diagonally dominant (rows of P sum to at most 1, γ < 1), so
    Gaussian elimination needs no pivoting to be stable, and skipping it keeps the
    fill-reducing ordering intact (minimum degree on AᵀA+A: far less fill than COLAMD on
    grid graphs; partial pivoting would undo it).
    """
    n = P.shape[0]
    if gamma == 0.0:
        return np.array(b, dtype=np.float64)
    M = sp.csc_array(sp.eye_array(n, format="csr") - gamma * P)
    lu = spla.splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0)
    return np.asarray(lu.solve(b), dtype=np.float64)


def _evaluate(T: Transitions, Rsa: FloatArray, gamma: float, pi: IntArray) -> FloatArray:
    P, Rpi = _policy_rows(T, Rsa, pi)
    return _solve_discounted(P, Rpi, gamma)


def _tie_tol(gamma: float, scale: float) -> float:
    """How much better an action must look before PI switches to it.

    A few hundred ulps of the values, amplified by the condition number ~1/(1−γ) of the
    solve; a policy that no action beats by more than this is within tol/(1−γ) of optimal.
    """
    eps = float(np.finfo(np.float64).eps)
    return max(1.0, scale) * max(1e-12, 100.0 * eps / (1.0 - gamma))


def _first_within(Q: FloatArray, qmax: FloatArray, tol: float) -> IntArray:
    """Per state, the lowest action whose Q is within ``tol`` of the best."""
    return np.asarray(np.argmax(qmax - tol <= Q, axis=0), dtype=np.int64)


# ---------------------------------------------------------------------------- public API


def q_values(T: Transitions, R: npt.ArrayLike, gamma: float, V: npt.ArrayLike) -> FloatArray:
    """Q[a, s] = R[s] (or R[s, a]) + γ Σ_s' τ(s'|s, a) V(s'), shape (A, S)."""
    T = _check_T(T)
    S, A = T.shape[1], n_actions_of(T)
    return _q(T, _rewards(R, S, A), _check_gamma(gamma), _check_V(V, S))


def greedy(
    T: Transitions, R: npt.ArrayLike, gamma: float, V: npt.ArrayLike, *, tol: float = 0.0
) -> IntArray:
    """The greedy policy for V: per state the lowest action within ``tol`` of max Q."""
    if not tol >= 0.0:
        raise ValueError(f"tol must be >= 0, got {tol!r}")
    Q = q_values(T, R, gamma, V)
    return _first_within(Q, Q.max(axis=0), tol)


def policy_evaluation(
    T: Transitions, R: npt.ArrayLike, gamma: float, policy: npt.ArrayLike
) -> FloatArray:
    """Exact V_π: a sparse direct solve of (I − γ P_π) V = R_π."""
    T = _check_T(T)
    S, A = T.shape[1], n_actions_of(T)
    g = _check_gamma(gamma)
    return _evaluate(T, _rewards(R, S, A), g, _check_policy(policy, S, A))


def evaluate_many(
    models: Sequence[Transitions], R: npt.ArrayLike, gamma: float, policy: npt.ArrayLike
) -> FloatArray:
    """V_π under each of K transition models, shape (K, S), in one sparse solve.

    This is E_Dir[V̂_o] of Eq. 3 before averaging: the K models are drawn from the
    observer's Dirichlet counts. The K systems (I − γ P_π^k) V_k = R_π are stacked as one
    block-diagonal system so that one factorisation serves them all.
    """
    if isinstance(models, (np.ndarray, str)) or sp.issparse(models):
        raise ValueError("models must be a sequence of transition matrices T (A*S, S)")
    Ts = [_check_T(m, name=f"models[{k}]") for k, m in enumerate(models)]
    if not Ts:
        raise ValueError("models must hold at least one transition model, got 0")
    shape = Ts[0].shape
    for k, m in enumerate(Ts):
        if m.shape != shape:
            raise ValueError(f"models[{k}] must have shape {shape}, got {m.shape}")
    S, A = shape[1], n_actions_of(Ts[0])
    g = _check_gamma(gamma)
    Rsa = _rewards(R, S, A)
    pi = _check_policy(policy, S, A)
    blocks = [_policy_rows(m, Rsa, pi)[0] for m in Ts]
    K = len(blocks)
    nnz = np.array([b.nnz for b in blocks], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(nnz)])
    indptr = np.concatenate(
        [[0]] + [b.indptr[1:].astype(np.int64) + offsets[k] for k, b in enumerate(blocks)]
    )
    indices = np.concatenate([b.indices.astype(np.int64) + k * S for k, b in enumerate(blocks)])
    data = np.concatenate([b.data for b in blocks])
    big = sp.csr_array((data, indices, indptr), shape=(K * S, K * S))
    Rpi = np.ascontiguousarray(Rsa[pi, np.arange(S)])
    return _solve_discounted(big, np.tile(Rpi, K), g).reshape(K, S)


@dataclass(frozen=True, slots=True)
class PolicyIterationResult:
    """What :func:`run_policy_iteration` found, with its work counts (for benchmarks)."""

    policy: IntArray
    V: FloatArray
    n_improvements: int  # exact evaluate-then-improve steps
    n_mpi_improvements: int  # greedy steps of the modified-PI warm start
    n_sweeps: int  # partial-evaluation sweeps of the warm start


def _warm_start(
    T: Transitions, Rsa: FloatArray, gamma: float, pi0: IntArray | None
) -> tuple[IntArray, int, int]:
    """Modified policy iteration (Puterman §6.5) up to a loose Bellman residual.

    Cheap sparse mat-vecs bring the greedy policy close to optimal, so that the exact
    phase needs only a few LU factorisations. A given ``pi0`` seeds V and is kept where
    it stays optimal, so that ties resolve toward it.
    """
    S = Rsa.shape[1]
    s = np.arange(S)
    scale = max(1.0, float(np.abs(Rsa).max(initial=0.0))) / (1.0 - gamma)
    V = Rsa.max(axis=0) if pi0 is None else Rsa[pi0, s].copy()
    n_imp = n_sweeps = 0
    if pi0 is not None:
        P, Rpi = _policy_rows(T, Rsa, pi0)
        for _ in range(_SWEEPS):
            V = Rpi + gamma * (P @ V)
        n_sweeps += _SWEEPS
    while True:
        Q = _q(T, Rsa, gamma, V)
        pi = np.asarray(np.argmax(Q, axis=0), dtype=np.int64)
        n_imp += 1
        Vn = Q[pi, s]
        resid = float(np.abs(Vn - V).max(initial=0.0))
        if resid <= _HANDOVER * scale or n_sweeps >= _MAX_SWEEPS or gamma == 0.0:
            if pi0 is not None:
                # keep policy0 wherever it is optimal up to the error of this V
                # (‖V − V*‖ ≤ resid/(1−γ), so Q errs by γ times that); the exact phase
                # corrects any mistake
                err = 2.0 * gamma * resid / (1.0 - gamma) + _tie_tol(gamma, scale)
                pi = np.where(Q[pi0, s] >= Vn - err, pi0, pi)
            return pi, n_imp, n_sweeps
        P, Rpi = _policy_rows(T, Rsa, pi)
        V = Vn
        for _ in range(_SWEEPS):
            V = Rpi + gamma * (P @ V)
        n_sweeps += _SWEEPS


def run_policy_iteration(
    T: Transitions,
    R: npt.ArrayLike,
    gamma: float,
    *,
    policy0: npt.ArrayLike | None = None,
    max_iter: int = 1000,
) -> PolicyIterationResult:
    """Policy iteration that is exact for the policy it returns.

    A modified-PI warm start gets near the optimum with sparse mat-vecs; then Howard's
    policy iteration with exact evaluation (sparse LU) and greedy improvement runs until
    no action beats the current one by more than a few ulps (:func:`_tie_tol`). Among
    tied actions a switch goes to the lowest index, and the current action is kept
    unless beaten, so the loop terminates. ``policy0`` warm-starts the search and wins
    ties (an agent that replans keeps its actions where they are still optimal);
    ``max_iter`` bounds the exact steps (RuntimeError past it).
    """
    T = _check_T(T)
    S, A = T.shape[1], n_actions_of(T)
    g = _check_gamma(gamma)
    Rsa = _rewards(R, S, A)
    start = None if policy0 is None else _check_policy(policy0, S, A, name="policy0")
    n = _check_max_iter(max_iter)
    pi, n_mpi, n_sweeps = _warm_start(T, Rsa, g, start)
    s = np.arange(S)
    for it in range(1, n + 1):
        V = _evaluate(T, Rsa, g, pi)
        Q = _q(T, Rsa, g, V)
        qmax = Q.max(axis=0)
        tol = _tie_tol(g, float(np.abs(V).max(initial=0.0)))
        keep = Q[pi, s] >= qmax - tol
        if keep.all():
            return PolicyIterationResult(pi, V, it, n_mpi, n_sweeps)
        pi = np.where(keep, pi, _first_within(Q, qmax, tol))
    raise RuntimeError(f"policy iteration did not converge in max_iter={n} exact steps")


def solve_policy_iteration(
    T: Transitions,
    R: npt.ArrayLike,
    gamma: float,
    *,
    policy0: npt.ArrayLike | None = None,
    max_iter: int = 1000,
) -> tuple[IntArray, FloatArray]:
    """``(policy, V)`` of an optimal policy of the MDP ``(T, R, γ)``; V is exact for it."""
    res = run_policy_iteration(T, R, gamma, policy0=policy0, max_iter=max_iter)
    return res.policy, res.V


def policy_iteration(
    P: Sequence[Any] | npt.ArrayLike,
    R: npt.ArrayLike,
    gamma: float,
    *,
    policy0: npt.ArrayLike | None = None,
    max_iter: int = 1000,
) -> tuple[IntArray, FloatArray]:
    """pymdptoolbox-style entry: ``P`` is A matrices S×S (dense or sparse) or (A, S, S)."""
    return solve_policy_iteration(stack(P), R, gamma, policy0=policy0, max_iter=max_iter)


def solve_value_iteration(
    T: Transitions,
    R: npt.ArrayLike,
    gamma: float,
    *,
    epsilon: float = 1e-10,
    max_iter: int = 100000,
) -> tuple[IntArray, FloatArray]:
    """Value iteration V ← max_a Q(V) to an ε-optimal policy (Puterman Thm 6.3.1).

    Stops once ‖V_{n+1} − V_n‖∞ < ε(1−γ)/(2γ); then the returned V (= V_{n+1}) is within
    ε/2 of V* and its greedy policy within ε of optimal. The threshold is floored at a few
    ulps of ‖V‖∞, below which the iterates cannot move. RuntimeError past ``max_iter``.
    """
    T = _check_T(T)
    S, A = T.shape[1], n_actions_of(T)
    g = _check_gamma(gamma)
    Rsa = _rewards(R, S, A)
    if not (np.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"epsilon must be a positive float, got {epsilon!r}")
    n = _check_max_iter(max_iter)
    thresh = np.inf if g == 0.0 else epsilon * (1.0 - g) / (2.0 * g)
    eps = float(np.finfo(np.float64).eps)
    V = np.zeros(S)
    for _ in range(n):
        Vn = _q(T, Rsa, g, V).max(axis=0)
        step = float(np.abs(Vn - V).max(initial=0.0))
        V = Vn
        if step < max(thresh, 16.0 * eps * float(np.abs(V).max(initial=0.0))):
            Q = _q(T, Rsa, g, V)
            return np.asarray(np.argmax(Q, axis=0), dtype=np.int64), V
    raise RuntimeError(f"value iteration did not reach epsilon={epsilon!r} in {n} iterations")


def value_iteration(
    P: Sequence[Any] | npt.ArrayLike,
    R: npt.ArrayLike,
    gamma: float,
    *,
    epsilon: float = 1e-10,
    max_iter: int = 100000,
) -> tuple[IntArray, FloatArray]:
    """pymdptoolbox-style entry of :func:`solve_value_iteration`."""
    return solve_value_iteration(stack(P), R, gamma, epsilon=epsilon, max_iter=max_iter)
