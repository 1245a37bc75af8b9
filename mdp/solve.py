"""Policy evaluation, policy iteration and value iteration on the sparse ``T``.

Conventions are pymdptoolbox's (and the paper's Eq. 2 without the mentor action):

    V(s) = R(s) + γ Σ_s' τ(s'|s, π(s)) V(s'),    Q[a, s] = R[s] + γ Σ_s' P[a][s, s'] V(s'),

with ``R`` of shape (S,) or (S, A) (then ``R[s, a]`` replaces ``R[s]``). A row of ``T`` may
sum to 0 (a terminal state: V(s) = R(s)) or, more generally, to less than 1; with γ < 1 the
linear systems below are then always non-singular.

Everything works on the stacked CSR ``T`` of :mod:`mdp.model`; the pymdptoolbox-style entry
points (:func:`policy_iteration`, :func:`value_iteration`) take pymdptoolbox's ``P`` (then
:func:`mdp.model.stack` it), a ``T`` itself, or a :class:`mdp.model.SparseMDP`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse import _sparsetools  # the CSR kernels behind ``A @ x``

from mdp.model import (
    ROW_SUM_TOL,
    FloatArray,
    IntArray,
    RowBlock,
    SparseMDP,
    Transitions,
    n_actions_of,
    stack,
)

__all__ = [
    "PolicyIterationResult",
    "ValueIterationResult",
    "evaluate_many",
    "evaluate_rows",
    "greedy",
    "policy_evaluation",
    "policy_iteration",
    "q_values",
    "run_policy_iteration",
    "run_value_iteration",
    "solve_policy_iteration",
    "solve_value_iteration",
    "value_iteration",
]

# Modified policy iteration (the warm start): partial-evaluation sweeps per improvement,
# the relative Bellman residual at which we hand over to exact policy iteration, and a cap
# on the sweeps so that γ close to 1 falls back on exact steps instead of crawling.
_SWEEPS = 25
_SWEEPS_LARGE = 12  # from _HUGE states on: see the large-MDP path below
_HANDOVER = 1e-12
_MAX_SWEEPS = 5000
# The large-MDP path of policy iteration, from _LARGE states on. Below it the classic
# path, which keeps earlier releases' results bit for bit (the paper's experiments, at
# most a few hundred states, break near-ties by its last bits); there both cost the same.
# - Sweeps rounded the fused way (_Backups): a fifth faster.
# - The policy found is evaluated by sweeps to their floating-point fixed point (_polish:
#   measured 1.9x faster than the sparse LU at 1,024 states, 4x at 4,096); the LU stays
#   the fallback past _MAX_POLISH sweeps.
# - A tighter handover: the far side of a large grid is a sea of near-ties (the goal's
#   pull γ^d there is about the tie tolerance), which a V at the classic handover gets
#   wrong by more than the tolerance, and each exact step that fixes some moves others
#   over it (20 steps on a 316×316 grid); the extra sweeps cost what the polish saves.
# - Fewer sweeps per improvement (_SWEEPS_LARGE). What a large grid's warm start waits
#   for is the goal's pull reaching the far side, about one cell per sweep and at most
#   some 18 cells per improvement (beyond its front all actions tie, and the pull leaks
#   ahead only through the 5% slips); at 25 sweeps 850 sweeps and 35 improvements solve
#   a 100,000-state grid, at 12 600 and 51, and an improvement now costs ~4 sweeps.
#   Below _HUGE states the per-call overheads of an improvement make 12 slower than 25
#   (14% at 1,024 states, even at 10,000).
# - P_π gathered from a padded T (_Padded), in place where few actions changed.
# - A policy that held through an improvement is swept as far as the handover needs (at
#   the worst-case rate γ a sweep) before the next: at 1,024 states the warm start's last
#   ten improvements changed nothing and each cost some eight sweeps (12 instead of 22).
_LARGE = 1_000
_HANDOVER_LARGE = 1e-14
_HUGE = 20_000
_MAX_POLISH = 1000
_MAX_PADDING = 0.25  # padded rows (_Padded) only while they add at most this share of zeros
_ULP = float(np.finfo(np.float64).eps)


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
        # row sums by the CSR kernel against ones (scipy's sum(axis=1) costs ~0.1 ms in
        # overhead, a fortieth of a 1,024-state solve)
        sums = _CSR.of(out).matvec(np.ones(out.shape[1]))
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


_Index = npt.NDArray[np.int32] | npt.NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class _CSR:
    """A CSR matrix as the raw arrays of scipy's ``csr_matvec`` kernel.

    ``P @ V`` on a scipy sparse array spends a few µs in dispatch and checks before the
    kernel runs, as long as the kernel itself takes on a 1,000-state policy matrix, and a
    solve makes hundreds of such products. :meth:`matvec` calls the same kernel into
    zeros, so its result is bit for bit ``P @ V``.
    """

    indptr: _Index
    indices: _Index
    data: FloatArray
    n_cols: int

    @classmethod
    def of(cls, M: Transitions) -> _CSR:
        """M's arrays, with int32 indices where they fit (scipy may build int64 ones): the
        kernel then reads 12 bytes a nonzero instead of 16, 15% faster on large grids."""
        fits = max(M.nnz, *M.shape) < np.iinfo(np.int32).max
        idx = np.int32 if fits else np.result_type(M.indptr, M.indices)
        return cls(
            M.indptr.astype(idx, copy=False),
            M.indices.astype(idx, copy=False),
            np.ascontiguousarray(M.data, dtype=np.float64),
            int(M.shape[1]),
        )

    @property
    def n_rows(self) -> int:
        return int(self.indptr.size - 1)

    def rows(self, rows: IntArray) -> _CSR:
        """``M[rows]`` by scipy's own row-gather kernel (its fancy indexing costs ~0.1 ms
        per call in overhead alone, which dominates small policy-evaluation loops)."""
        idx = self.indices.dtype
        r = cast(_Index, rows.astype(idx))
        indptr = cast(_Index, np.zeros(rows.size + 1, dtype=idx))
        np.cumsum(self.indptr[r + 1] - self.indptr[r], out=indptr[1:])
        nnz = int(indptr[-1])
        indices = cast(_Index, np.empty(nnz, dtype=idx))
        data = np.empty(nnz)
        _sparsetools.csr_row_index(
            rows.size, r, self.indptr, self.indices, self.data, indices, data
        )
        return _CSR(indptr, indices, data, self.n_cols)

    def matvec(self, x: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """``M @ x`` (into ``out`` when given, which must not be ``x``)."""
        if out is None:
            out = np.zeros(self.n_rows)
        else:
            out.fill(0.0)
        return self.accumulate(x, out)

    def accumulate(self, x: FloatArray, out: FloatArray) -> FloatArray:
        """``out += M @ x``, in place (``out`` must not be ``x``)."""
        _sparsetools.csr_matvec(*self.kernel_args(), x, out)
        return out

    def kernel_args(self) -> tuple[int, int, _Index, _Index, FloatArray]:
        """The arguments of ``csr_matvec`` before x and out."""
        return self.n_rows, self.n_cols, self.indptr, self.indices, self.data

    def to_scipy(self) -> Transitions:
        shape = (self.n_rows, self.n_cols)
        return sp.csr_array((self.data, self.indices, self.indptr), shape=shape)


def _policy_rows(T: _CSR, Rsa: FloatArray, pi: IntArray) -> tuple[_CSR, FloatArray]:
    """P_π (S×S) and R_π (S,) of a deterministic policy."""
    S = Rsa.shape[1]
    s = np.arange(S, dtype=np.int64)
    return T.rows(pi * S + s), np.ascontiguousarray(Rsa[pi, s])


@dataclass(frozen=True, slots=True)
class _Padded:
    """A CSR matrix with its rows padded to one width L (ELLPACK), for fast row gathers.

    Policy iteration gathers a new P_π after every improvement; on a 100,000-state grid
    scipy's row gather takes 6.5 ms, two ``np.take`` of whole padded rows 1.4 ms. The
    padding (index 0, value 0.0) sits at the end of a row, where its 0.0·x terms leave
    each row's sum bit for bit what the unpadded row gives (up to the sign of a zero).
    """

    indices: npt.NDArray[np.int32]  # (rows, L)
    data: FloatArray  # (rows, L)
    n_cols: int

    @classmethod
    def of(cls, M: _CSR) -> _Padded | None:
        """M padded, or None when padding would add more than _MAX_PADDING of its nonzeros
        or its indices do not fit int32."""
        counts = np.diff(M.indptr)
        n, L = counts.size, int(counts.max(initial=0))
        big = max(n * L, M.n_cols) >= np.iinfo(np.int32).max
        if big or n * L > (1.0 + _MAX_PADDING) * M.data.size:
            return None
        used = np.arange(L) < counts[:, None]  # row-major: the nonzeros' own order
        indices = np.zeros((n, L), dtype=np.int32)
        data = np.zeros((n, L))
        indices[used] = M.indices
        data[used] = M.data
        return cls(indices, data, M.n_cols)

    def rows(self, rows: IntArray) -> _CSR:
        """The rows ``rows`` as a (padded) CSR: the same products as ``M.rows(rows)``."""
        n, L = rows.size, self.indices.shape[1]
        indptr = np.arange(0, n * L + 1, L, dtype=np.int32) if L else np.zeros(n + 1, np.int32)
        return _CSR(
            indptr,
            np.take(self.indices, rows, axis=0).reshape(n * L),
            np.take(self.data, rows, axis=0).reshape(n * L),
            self.n_cols,
        )

    def update(self, P: _CSR, at: IntArray, rows: IntArray) -> None:
        """Rows ``at`` of ``P`` (from :meth:`rows`) replaced, in place, by rows ``rows``:
        after an improvement that changed a few actions, far cheaper than a new gather."""
        L = self.indices.shape[1]
        P.indices.reshape(-1, L)[at] = self.indices[rows]
        P.data.reshape(-1, L)[at] = self.data[rows]


class _Backups:
    """Q = R + γ T V and the sweep V ← R_π + γ P_π V of one MDP, rounded one of two ways.

    Unfused: R + γ·(T V), scipy's product times γ, as every earlier release computed it;
    the paper's experiments (a few hundred states) depend on its last bit, through the
    near-ties that the warm start breaks. Fused: γ folded into the matrix once and the
    kernel accumulating onto a copy of R, two passes over the values fewer a sweep (a
    fifth of a 100,000-state solve). Fused (the large-MDP path), P_π is gathered from a
    padded copy of T (:class:`_Padded`) where the padding is small.
    """

    __slots__ = ("Rflat", "Rsa", "T", "fused", "gamma", "padded")

    def __init__(self, T: _CSR, Rsa: FloatArray, gamma: float, *, fused: bool) -> None:
        self.T = _CSR(T.indptr, T.indices, gamma * T.data, T.n_cols) if fused else T
        self.Rsa, self.gamma, self.fused = Rsa, gamma, fused
        self.padded = _Padded.of(self.T) if fused else None
        self.Rflat = np.ascontiguousarray(Rsa).reshape(-1)  # R of the rows of T

    def q(self, V: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Q, shape (A, S), into ``out`` (C-ordered, that shape) when given."""
        A, S = self.Rsa.shape
        Q = np.empty((A, S)) if out is None else out  # C order: its flat view is itself
        if self.fused:
            np.copyto(Q, self.Rsa)
            self.T.accumulate(V, Q.reshape(A * S))
        else:
            np.add(self.Rsa, self.gamma * self.T.matvec(V).reshape(A, S), out=Q)
        return Q

    def policy(self, pi: IntArray) -> tuple[_CSR, FloatArray]:
        """P_π (γP_π when fused) and R_π, for :meth:`sweeps` and :meth:`solve`."""
        if self.padded is None:
            return _policy_rows(self.T, self.Rsa, pi)
        S = self.Rsa.shape[1]
        flat = pi * S + np.arange(S, dtype=np.int64)  # rows of T, and of Rsa's flat view
        return self.padded.rows(flat), self.Rflat[flat]

    def repolicy(
        self, P: _CSR, Rpi: FloatArray, old: IntArray, pi: IntArray
    ) -> tuple[_CSR, FloatArray]:
        """:meth:`policy` of ``pi`` from ``(P, Rpi)`` of policy ``old``: rows replaced in
        place where a quarter of the actions or fewer changed (padded T only)."""
        at = np.flatnonzero(pi != old)
        if not at.size:
            return P, Rpi
        if self.padded is None or 4 * at.size > pi.size:
            return self.policy(pi)
        rows = pi[at] * self.Rsa.shape[1] + at
        self.padded.update(P, at, rows)
        Rpi[at] = self.Rflat[rows]
        return P, Rpi

    def sweeps(self, P: _CSR, Rpi: FloatArray, V: FloatArray, n: int) -> FloatArray:
        """``n`` partial-evaluation sweeps from V (two buffers, no allocation; the
        kernel called directly, a sweep costs little more than its nonzeros). Fused, two
        sweeps a loop pass with the kernel's arguments unpacked once: at 1,024 states a
        sweep's own Python and numpy calls were a third of its kernel's time."""
        a, b = np.array(V), np.empty_like(V)
        kernel, gamma = _sparsetools.csr_matvec, self.gamma
        rows, cols, indptr, indices, data = P.kernel_args()
        if self.fused:
            for _ in range(n >> 1):
                b[...] = Rpi
                kernel(rows, cols, indptr, indices, data, a, b)
                a[...] = Rpi
                kernel(rows, cols, indptr, indices, data, b, a)
            if n & 1:
                b[...] = Rpi
                kernel(rows, cols, indptr, indices, data, a, b)
                return b
            return a
        for _ in range(n):
            b.fill(0.0)
            kernel(rows, cols, indptr, indices, data, a, b)
            b *= gamma
            b += Rpi
            a, b = b, a
        return a

    def solve(self, P: _CSR, Rpi: FloatArray) -> FloatArray:
        """V_π by sparse LU (the same matrix I − γP_π either way: γ·p is one product)."""
        return _solve_discounted(P.to_scipy(), Rpi, 1.0 if self.fused else self.gamma)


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


def _evaluate(B: _Backups, pi: IntArray, V0: FloatArray | None = None) -> FloatArray:
    """Exact V_π: on the large-MDP path (fused ``B``) polished from ``V0`` (:func:`_polish`),
    else, or if that would take too long, by sparse LU."""
    P, Rpi = B.policy(pi)
    if V0 is not None and B.fused and B.gamma > 0.0:
        V = _polish(B, P, Rpi, V0)
        if V is not None:
            return V
    return B.solve(P, Rpi)


def _polish(B: _Backups, P: _CSR, Rpi: FloatArray, V0: FloatArray) -> FloatArray | None:
    """V_π by sweeps from a close ``V0`` until they stop moving, or None if too slow.

    In floating point the sweeps V ← R_π + γ P_π V end at a fixed point or in a cycle a
    few ulps wide (each sweep rounds once per term of a row); we stop once a sweep moves
    V by less than that rounding, L+2 ulps of ‖V‖ for rows of at most L terms. V is then
    within γ/(1−γ) times that of V_π, about as exact as an LU's answer (both some ulps
    over 1−γ, far below the tie tolerance), at a fraction of its cost on a large grid,
    whose factors fill in as n^1.5. The sweeps needed are predicted from the first step
    (the error shrinks by γ a sweep); past ``_MAX_POLISH`` of them (γ near 1, a poor
    ``V0``, a wider cycle) we return None and the caller factors instead.
    """
    a = B.sweeps(P, Rpi, V0, 1)
    L = int(np.diff(P.indptr).max(initial=0))
    floor = (L + 2) * _ULP * max(1.0, float(np.abs(a).max(initial=0.0)))
    step = float(np.abs(a - V0).max(initial=0.0))
    if step > floor and np.log(floor / step) / np.log(B.gamma) > _MAX_POLISH:
        return None
    done = 1
    while step > floor:
        if done >= _MAX_POLISH:
            return None
        a = B.sweeps(P, Rpi, a, 7)
        b = B.sweeps(P, Rpi, a, 1)
        step = float(np.abs(b - a).max(initial=0.0))
        a, done = b, done + 8
    return a


def _tie_tol(gamma: float, scale: float) -> float:
    """How much better an action must look before PI switches to it.

    A few hundred ulps of the values, amplified by the condition number ~1/(1−γ) of the
    solve; a policy that no action beats by more than this is within tol/(1−γ) of optimal.
    """
    eps = float(np.finfo(np.float64).eps)
    return max(1.0, scale) * max(1e-12, 100.0 * eps / (1.0 - gamma))


def _argmax0(Q: FloatArray) -> IntArray:
    """``np.argmax(Q, axis=0)`` (the first best action) for (A, S) arrays, as the number
    of leading actions short of the column's max: numpy's argmax along the short axis 0
    takes 10× as long, A − 1 ``>`` comparisons 2.5× (a 100,000-state improvement step)."""
    A, S = Q.shape
    best = Q.max(axis=0)
    count: npt.NDArray[np.signedinteger[Any]] = np.zeros(S, np.int8 if A <= 127 else np.int64)
    behind = np.ones(S, dtype=bool)  # no best action among those seen so far
    short = np.empty(S, dtype=bool)
    for a in range(A - 1):
        np.not_equal(Q[a], best, out=short)
        behind &= short
        np.add(count, behind, out=count)
    return count.astype(np.int64)


def _first_within(Q: FloatArray, qmax: FloatArray, tol: float) -> IntArray:
    """Per state, the lowest action whose Q is within ``tol`` of the best."""
    return np.asarray(np.argmax(qmax - tol <= Q, axis=0), dtype=np.int64)


# ---------------------------------------------------------------------------- public API


def q_values(T: Transitions, R: npt.ArrayLike, gamma: float, V: npt.ArrayLike) -> FloatArray:
    """Q[a, s] = R[s] (or R[s, a]) + γ Σ_s' τ(s'|s, a) V(s'), shape (A, S)."""
    T = _check_T(T)
    S, A = T.shape[1], n_actions_of(T)
    B = _Backups(_CSR.of(T), _rewards(R, S, A), _check_gamma(gamma), fused=False)
    return B.q(_check_V(V, S))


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
    B = _Backups(_CSR.of(T), _rewards(R, S, A), g, fused=False)
    return _evaluate(B, _check_policy(policy, S, A))


def evaluate_many(
    models: Sequence[Transitions],
    R: npt.ArrayLike,
    gamma: float,
    policy: npt.ArrayLike,
) -> FloatArray:
    """V_π under each of K transition models, shape (K, S), in one sparse solve.

    This is E_Dir[V̂_o] of Eq. 3 before averaging: the K models are drawn from the
    observer's Dirichlet counts (:func:`evaluate_rows` takes just their policy rows).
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
    blocks = [_policy_rows(_CSR.of(m), Rsa, pi)[0] for m in Ts]
    return _solve_blocks(blocks, np.ascontiguousarray(Rsa[pi, np.arange(S)]), g)


def evaluate_rows(
    blocks: Sequence[RowBlock],
    R: npt.ArrayLike,
    gamma: float,
    policy: npt.ArrayLike,
    n_actions: int,
) -> FloatArray:
    """:func:`evaluate_many` given only each model's policy rows P_π^k (S×S), as
    :meth:`mdp.dirichlet.SparseDirichlet.sample_rows` draws them: the same system and
    the same numbers, without a scipy matrix per model (Eq. 3 takes K models a game).

    The blocks' rows are trusted to be substochastic (their sampler builds them so);
    their layout is checked.
    """
    pi0 = np.asarray(policy)
    if pi0.ndim != 1:
        raise ValueError(f"policy must have shape (S,), got {pi0.shape}")
    S = int(pi0.shape[0])
    if isinstance(n_actions, bool) or not isinstance(n_actions, (int, np.integer)) or n_actions < 1:
        raise ValueError(f"n_actions must be an integer >= 1, got {n_actions!r}")
    Rsa = _rewards(R, S, int(n_actions))
    pi = _check_policy(policy, S, int(n_actions))
    if not blocks:
        raise ValueError("blocks must hold at least one policy matrix, got 0")
    for k, b in enumerate(blocks):
        if not (
            isinstance(b, RowBlock)
            and b.indptr.shape == (S + 1,)
            and b.indices.shape == b.data.shape == (int(b.indptr[-1]),)
            and (b.indices.size == 0 or 0 <= int(b.indices.min()) <= int(b.indices.max()) < S)
        ):
            raise ValueError(f"blocks[{k}] must be the {S} policy rows of a model of {S} states")
    rows = [_CSR(b.indptr, b.indices, b.data, S) for b in blocks]
    return _solve_blocks(rows, np.ascontiguousarray(Rsa[pi, np.arange(S)]), _check_gamma(gamma))


def _solve_blocks(blocks: Sequence[_CSR], Rpi: FloatArray, g: float) -> FloatArray:
    """V_π under each of K policy matrices: the K systems (I − γ P_π^k) V_k = R_π stacked
    as one block-diagonal system, so that one factorisation serves them all."""
    S = Rpi.size
    K = len(blocks)
    nnz = np.array([b.data.size for b in blocks], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(nnz)])
    indptr = np.concatenate(
        [[0]] + [b.indptr[1:].astype(np.int64) + offsets[k] for k, b in enumerate(blocks)]
    )
    indices = np.concatenate([b.indices.astype(np.int64) + k * S for k, b in enumerate(blocks)])
    data = np.concatenate([b.data for b in blocks])
    big = sp.csr_array((data, indices, indptr), shape=(K * S, K * S))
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
    B: _Backups, pi0: IntArray | None, handover: float
) -> tuple[IntArray, FloatArray, int, int]:
    """Modified policy iteration (Puterman §6.5) down to a relative Bellman residual.

    Cheap sparse mat-vecs bring the greedy policy close to optimal, so that the exact
    phase needs only one or a few exact evaluations. A given ``pi0`` seeds V and is kept
    where it stays optimal, so that ties resolve toward it. Returns the policy, the last
    V (the polish's start), and the work counts.
    """
    Rsa, gamma = B.Rsa, B.gamma
    A, S = Rsa.shape
    s = np.arange(S)
    scale = max(1.0, float(np.abs(Rsa).max(initial=0.0))) / (1.0 - gamma)
    sweeps = _SWEEPS_LARGE if B.fused and S >= _HUGE else _SWEEPS
    V = Rsa.max(axis=0) if pi0 is None else Rsa[pi0, s].copy()
    n_imp = n_sweeps = 0
    prev: IntArray | None = None  # the policy of (P, Rpi)
    if pi0 is not None:
        P, Rpi = B.policy(pi0)
        prev = pi0
        V = B.sweeps(P, Rpi, V, sweeps)
        n_sweeps += sweeps
    Q = np.empty((A, S))
    while True:
        B.q(V, Q)
        pi = _argmax0(Q)
        n_imp += 1
        Vn = Q.reshape(A * S)[pi * S + s]  # Q[pi, s], a third of the time
        resid = float(np.abs(Vn - V).max(initial=0.0))
        if resid <= handover * scale or n_sweeps >= _MAX_SWEEPS or gamma == 0.0:
            if pi0 is not None:
                # keep policy0 wherever it is optimal up to the error of this V
                # (‖V − V*‖ ≤ resid/(1−γ), so Q errs by γ times that); the exact phase
                # corrects any mistake
                err = 2.0 * gamma * resid / (1.0 - gamma) + _tie_tol(gamma, scale)
                pi = np.where(Q[pi0, s] >= Vn - err, pi0, pi)
            return pi, Vn, n_imp, n_sweeps
        n = sweeps
        if B.fused and prev is not None and np.array_equal(pi, prev):
            # the policy held through an improvement: sweep it as far as the handover
            # needs at the worst-case contraction, γ a sweep (the large-MDP path)
            need = np.ceil(np.log(handover * scale / resid) / np.log(gamma))
            n = int(min(max(sweeps, need), _MAX_SWEEPS - n_sweeps))  # >= 1: not yet spent
        P, Rpi = B.policy(pi) if prev is None else B.repolicy(P, Rpi, prev, pi)
        prev = pi
        V = B.sweeps(P, Rpi, Vn, n)
        n_sweeps += n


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
    policy iteration with exact evaluation (sparse LU, or on large MDPs sweeps to their
    floating-point fixed point: :func:`_polish`) and greedy improvement runs until no
    action beats the current one by more than a few ulps (:func:`_tie_tol`). Among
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
    large = S >= _LARGE
    K = _CSR.of(T)
    handover = _HANDOVER
    if large:  # not below the rounding of a sweep over rows of up to L terms
        L = int(np.diff(K.indptr).max(initial=0))
        handover = max(_HANDOVER_LARGE, 4.0 * (L + 2) * _ULP)
    B = _Backups(K, Rsa, g, fused=large)
    pi, V, n_mpi, n_sweeps = _warm_start(B, start, handover)
    s = np.arange(S)
    for it in range(1, n + 1):
        V = _evaluate(B, pi, V)
        Q = B.q(V)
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


def _as_T(P: SparseMDP | Transitions | Sequence[Any] | npt.ArrayLike) -> Transitions:
    """The stacked T of a pymdptoolbox-style ``P``, a T (A*S, S) itself, or a SparseMDP."""
    if isinstance(P, SparseMDP):
        return P.T
    if sp.issparse(P):
        return P  # any scipy.sparse format: _check_T converts it to CSR
    return stack(P)


def policy_iteration(
    P: SparseMDP | Transitions | Sequence[Any] | npt.ArrayLike,
    R: npt.ArrayLike,
    gamma: float,
    *,
    policy0: npt.ArrayLike | None = None,
    max_iter: int = 1000,
) -> tuple[IntArray, FloatArray]:
    """pymdptoolbox-style entry: ``P`` is A matrices S×S (dense or sparse), an (A, S, S)
    array, the stacked sparse T (A*S, S), or a :class:`~mdp.model.SparseMDP` (its T; R is
    still the argument, in pymdptoolbox's order)."""
    return solve_policy_iteration(_as_T(P), R, gamma, policy0=policy0, max_iter=max_iter)


@dataclass(frozen=True, slots=True)
class ValueIterationResult:
    """What :func:`run_value_iteration` found, with its work count (for benchmarks)."""

    policy: IntArray
    V: FloatArray
    n_iterations: int  # Bellman backups V ← max_a Q(V)


def run_value_iteration(
    T: Transitions,
    R: npt.ArrayLike,
    gamma: float,
    *,
    epsilon: float = 1e-10,
    max_iter: int = 100000,
) -> ValueIterationResult:
    """Value iteration V ← max_a Q(V) to an ε-optimal policy (Puterman Thm 6.3.1).

    Stops once ‖V_{n+1} − V_n‖∞ < ε(1−γ)/(2γ); then the returned V (= V_{n+1}) is within
    ε/2 of V* and its greedy policy within ε of optimal. The threshold is floored at a few
    ulps of ‖V‖∞, below which the iterates cannot move. RuntimeError past ``max_iter``.
    A backup is one kernel call on γT onto a copy of R (one pass over the nonzeros, two
    over the A·S values: fused :class:`_Backups`), near the mat-vec's bandwidth limit.
    """
    T = _check_T(T)
    S, A = T.shape[1], n_actions_of(T)
    g = _check_gamma(gamma)
    B = _Backups(_CSR.of(T), _rewards(R, S, A), g, fused=True)
    if not (np.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"epsilon must be a positive float, got {epsilon!r}")
    n = _check_max_iter(max_iter)
    thresh = np.inf if g == 0.0 else epsilon * (1.0 - g) / (2.0 * g)
    # the ulp floor of the step is 16 ulps of ‖V‖ ≤ max|R|/(1−γ): ‖V‖ is needed only near it
    near = 16.0 * _ULP * float(np.abs(B.Rsa).max(initial=0.0)) / (1.0 - g)
    Q, diff, V = np.empty((A, S)), np.empty(S), np.zeros(S)
    for it in range(1, n + 1):
        Vn = B.q(V, Q).max(axis=0)
        step = float(np.abs(np.subtract(Vn, V, out=diff), out=diff).max(initial=0.0))
        V = Vn
        if step < thresh or (
            step <= near and step < 16.0 * _ULP * float(np.abs(V).max(initial=0.0))
        ):
            return ValueIterationResult(_argmax0(B.q(V, Q)), V, it)
    raise RuntimeError(f"value iteration did not reach epsilon={epsilon!r} in {n} iterations")


def solve_value_iteration(
    T: Transitions,
    R: npt.ArrayLike,
    gamma: float,
    *,
    epsilon: float = 1e-10,
    max_iter: int = 100000,
) -> tuple[IntArray, FloatArray]:
    """``(policy, V)`` of :func:`run_value_iteration`: an ε-optimal policy, V within ε/2."""
    res = run_value_iteration(T, R, gamma, epsilon=epsilon, max_iter=max_iter)
    return res.policy, res.V


def value_iteration(
    P: SparseMDP | Transitions | Sequence[Any] | npt.ArrayLike,
    R: npt.ArrayLike,
    gamma: float,
    *,
    epsilon: float = 1e-10,
    max_iter: int = 100000,
) -> tuple[IntArray, FloatArray]:
    """pymdptoolbox-style entry of :func:`solve_value_iteration`; ``P`` as in
    :func:`policy_iteration`."""
    return solve_value_iteration(_as_T(P), R, gamma, epsilon=epsilon, max_iter=max_iter)
