"""Sparse transition storage shared by every role.

One convention everywhere: the transitions of an MDP with S states and A actions are a
single CSR matrix ``T`` of shape ``(A*S, S)`` whose row ``a*S + s`` is τ(·|s, a), i.e. the
pymdptoolbox list ``P[a]`` (each S×S) stacked vertically. A gridworld (s, a) has at most
five successors, so ``T`` holds about ``5·A·S`` numbers; nothing per (s, a) is ever dense
in S.

Rows may sum to 1 (a live state) or to 0: a terminal state's rows are empty, because the
game ends there and no future reward follows (V(s) = R(s) for a terminal s).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
Transitions = sp.csr_array

ROW_SUM_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class RowBlock:
    """Some rows of a CSR matrix as its raw arrays (row ``i`` holds ``data[indptr[i]:
    indptr[i+1]]`` in columns ``indices[...]``), canonical by construction.

    What a sampler hands a solver when only a policy's rows of a model are needed: a
    scipy matrix would cost its checked constructor (~60 µs at 144 states) per model,
    and Eq. 3 draws K of them every game (:meth:`mdp.dirichlet.SparseDirichlet.sample_rows`,
    :func:`mdp.solve.evaluate_rows`).
    """

    data: FloatArray
    indices: IntArray
    indptr: IntArray


def stack(P: Sequence[Any] | npt.ArrayLike) -> Transitions:
    """Stack pymdptoolbox-style ``P`` (A matrices S×S, dense or sparse) into ``T``."""
    if sp.issparse(P):
        raise ValueError("P must be a sequence of A matrices (S×S), not one sparse matrix")
    mats: list[Any]
    if isinstance(P, np.ndarray):
        if P.ndim != 3 or P.shape[1] != P.shape[2]:
            raise ValueError(f"P must have shape (A, S, S), got {P.shape}")
        mats = [P[a] for a in range(P.shape[0])]
    else:
        mats = list(P)  # type: ignore[arg-type]
    if not mats:
        raise ValueError("P must hold at least one action")
    blocks = [sp.csr_array(m, dtype=np.float64) for m in mats]
    n = blocks[0].shape[0]
    for a, b in enumerate(blocks):
        if b.shape != (n, n):
            raise ValueError(f"P[{a}] must be {n}×{n}, got {b.shape}")
    T = sp.csr_array(sp.vstack(blocks, format="csr"))
    T.sum_duplicates()
    T.eliminate_zeros()
    return T


def unstack(T: Transitions, n_actions: int) -> list[Transitions]:
    """Inverse of :func:`stack`: the A matrices S×S."""
    S = T.shape[1]
    return [sp.csr_array(T[a * S : (a + 1) * S, :]) for a in range(n_actions)]


def n_actions_of(T: Transitions) -> int:
    """A, from the shape (A*S, S)."""
    rows, S = T.shape
    if S == 0 or rows % S:
        raise ValueError(f"T must have shape (A*S, S), got {T.shape}")
    return int(rows // S)


def rows_of(policy: npt.ArrayLike, S: int) -> IntArray:
    """Row indices ``policy[s]*S + s`` of T selected by a deterministic policy."""
    pi = np.asarray(policy, dtype=np.int64)
    if pi.shape != (S,):
        raise ValueError(f"policy must have shape ({S},), got {pi.shape}")
    return pi * S + np.arange(S, dtype=np.int64)


def policy_matrix(T: Transitions, policy: npt.ArrayLike) -> Transitions:
    """The S×S Markov chain P_π of a deterministic policy."""
    S = T.shape[1]
    return sp.csr_array(T[rows_of(policy, S)])


def reachable(T: Transitions, starts: npt.ArrayLike) -> BoolArray:
    """The states some policy can reach from ``starts`` through the nonzeros of the
    stacked ``T`` (rows ``a*S + s``; a support, or τ itself): a breadth-first search."""
    S = int(T.shape[1])
    coo = sp.coo_array(T)
    adj = sp.csr_array((np.ones(coo.nnz, dtype=np.int8), (coo.row % S, coo.col)), shape=(S, S))
    seen = np.zeros(S, dtype=bool)
    frontier = np.unique(np.asarray(starts, dtype=np.int64))
    while frontier.size:
        seen[frontier] = True
        nxt = adj[frontier].indices
        frontier = np.unique(nxt[~seen[nxt]])
    return seen


def check_rows(T: Transitions, terminal: BoolArray | None = None) -> None:
    """Raise unless every row sums to 1 (or to 0 for rows of terminal states)."""
    S = T.shape[1]
    A = n_actions_of(T)
    sums = np.asarray(T.sum(axis=1)).ravel()
    if (T.data < 0).any():
        raise ValueError("transition probabilities must be non-negative")
    expected = np.ones(A * S)
    if terminal is not None:
        expected[np.tile(np.asarray(terminal, dtype=bool), A)] = 0.0
    bad = np.flatnonzero(np.abs(sums - expected) > ROW_SUM_TOL)
    if bad.size:
        r = int(bad[0])
        raise ValueError(
            f"row for state {r % S}, action {r // S} sums to {sums[r]:.12g}, "
            f"expected {expected[r]:g}"
        )


@dataclass(frozen=True, slots=True)
class SparseMDP:
    """An MDP ⟨S, A, R, τ⟩ with rewards on states (the paper's R(s))."""

    T: Transitions
    R: FloatArray
    terminal: BoolArray

    @property
    def n_states(self) -> int:
        return int(self.T.shape[1])

    @property
    def n_actions(self) -> int:
        return n_actions_of(self.T)

    def successors(self, s: int, a: int) -> tuple[IntArray, FloatArray]:
        """Support and probabilities of τ(·|s, a)."""
        r = a * self.n_states + s
        lo, hi = self.T.indptr[r], self.T.indptr[r + 1]
        return (
            np.asarray(self.T.indices[lo:hi], dtype=np.int64),
            np.asarray(self.T.data[lo:hi], dtype=np.float64),
        )
