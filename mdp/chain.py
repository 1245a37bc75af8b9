"""Markov-chain quantities: hitting probabilities and expected visits.

The mentor's acceptance test (Alg. 2, the deterministic alternative to rollouts) and the
relevance of Eq. 15 need P(the chain ever visits s), for the chain of a fixed policy or
the mentor's estimated P_m. A row of ``P`` may sum to less than 1: the chain stops there
with the missing probability (a terminal state has an empty row).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse import csgraph

from mdp.model import ROW_SUM_TOL, BoolArray, FloatArray, Transitions

__all__ = ["expected_visits", "hitting_probability"]


def _check_chain(P: Any) -> Transitions:
    """P as a canonical float CSR, square, non-negative, rows summing to at most 1."""
    out: Transitions
    if sp.issparse(P):
        raw: Any = P  # any scipy.sparse format
        out = sp.csr_array(raw, dtype=np.float64)
    else:
        arr = np.asarray(P, dtype=np.float64)
        if arr.ndim != 2:
            raise ValueError(f"P must be a 2-D S×S matrix, got shape {arr.shape}")
        out = sp.csr_array(arr)
    if out.shape[0] != out.shape[1] or out.shape[0] == 0:
        raise ValueError(f"P must be a non-empty square S×S matrix, got shape {out.shape}")
    out = out.copy()
    out.sum_duplicates()
    out.eliminate_zeros()
    if out.nnz:
        if not np.isfinite(out.data).all() or (out.data < 0).any():
            raise ValueError("P must hold finite, non-negative probabilities")
        sums = np.asarray(out.sum(axis=1)).ravel()
        r = int(np.argmax(sums))
        if sums[r] > 1.0 + ROW_SUM_TOL:
            raise ValueError(f"P: row {r} sums to {sums[r]:.12g}, expected at most 1")
    return out


def _target_mask(targets: npt.ArrayLike, S: int) -> BoolArray:
    idx = np.atleast_1d(np.asarray(targets))
    if idx.ndim != 1 or (idx.size and not np.issubdtype(idx.dtype, np.integer)):
        raise ValueError(f"targets must be a state index or a 1-D array of them, got {targets!r}")
    bad = idx[(idx < 0) | (idx >= S)]
    if bad.size:
        raise ValueError(f"targets must be states in [0, {S}), got {int(bad[0])}")
    mask = np.zeros(S, dtype=bool)
    mask[idx.astype(np.int64)] = True
    return mask


def _check_horizon(horizon: int | None) -> int | None:
    if horizon is None:
        return None
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 0:
        raise ValueError(f"horizon must be None or an integer >= 0, got {horizon!r}")
    return int(horizon)


def _can_reach(P: Transitions, goal: BoolArray, through: BoolArray) -> BoolArray:
    """States from which some path of nonzero edges, staying in ``through`` until its last
    step, reaches ``goal`` (goal states included): one BFS on the reversed graph from a
    virtual source linked to every goal state."""
    S = P.shape[0]
    coo = sp.coo_array(P)
    keep = through[coo.row]  # only edges that leave a state the path may pass through
    src = np.concatenate([coo.col[keep], np.full(int(goal.sum()), S)])
    dst = np.concatenate([coo.row[keep], np.flatnonzero(goal)])
    rev = sp.csr_array((np.ones(src.size), (src, dst)), shape=(S + 1, S + 1))
    order = csgraph.breadth_first_order(rev, S, directed=True, return_predecessors=False)
    seen = np.zeros(S + 1, dtype=bool)
    seen[order] = True
    return seen[:S]


def hitting_probability(
    P: Any, targets: npt.ArrayLike, *, horizon: int | None = None
) -> FloatArray:
    """h(s) = P(the chain from s visits a target within ``horizon`` steps); 1 on targets.

    ``horizon=None``: ever. h solves h = 1 on targets, h = P h elsewhere; restricted to the
    states C that can reach a target, (I − P_CC) h_C = P_CT 1 is non-singular (from every
    state of C probability leaks out of C), and h = 0 on states that cannot reach one.
    ``horizon=H``: h_0 = 1_targets, h_{k+1} = 1 on targets, P h_k elsewhere (H mat-vecs).
    """
    Pc = _check_chain(P)
    S = Pc.shape[0]
    tgt = _target_mask(targets, S)
    H = _check_horizon(horizon)
    h = tgt.astype(np.float64)
    if H is not None:
        for _ in range(H):
            h = np.where(tgt, 1.0, Pc @ h)
        return h
    C = _can_reach(Pc, tgt, ~tgt) & ~tgt
    if not C.any():
        return h
    idx = np.flatnonzero(C)
    sub = Pc[idx]
    M = sp.csc_array(sp.eye_array(idx.size, format="csr") - sub[:, idx])
    b = np.asarray(sub[:, np.flatnonzero(tgt)].sum(axis=1)).ravel()
    h[idx] = np.clip(spla.spsolve(M, b), 0.0, 1.0)
    return h


def expected_visits(
    P: Any, start: npt.ArrayLike, *, gamma: float = 1.0, horizon: int | None = None
) -> FloatArray:
    """x(s) = E[Σ_t γ^t 1{X_t = s}] for X_0 ~ ``start`` (a state index or a distribution).

    The (discounted) occupancy of the chain: x = Σ_t γ^t (Pᵀ)^t start, i.e. the solve
    (I − γPᵀ) x = start when ``horizon`` is None (t ≤ ``horizon`` otherwise, by mat-vecs).
    With γ = 1 and no horizon the chain must leave every state reachable from the start
    with positive probability (no closed class), else the expectation is infinite and a
    ValueError says so.
    """
    Pc = _check_chain(P)
    S = Pc.shape[0]
    H = _check_horizon(horizon)
    if isinstance(gamma, bool) or not 0.0 <= float(gamma) <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
    g = float(gamma)
    st = np.asarray(start)
    if st.ndim == 0:
        if not np.issubdtype(st.dtype, np.integer) or not 0 <= int(st) < S:
            raise ValueError(f"start must be a state in [0, {S}) or a distribution, got {start!r}")
        mu = np.zeros(S)
        mu[int(st)] = 1.0
    else:
        mu = st.astype(np.float64)
        if mu.shape != (S,) or not np.isfinite(mu).all() or (mu < 0).any():
            raise ValueError(f"start distribution must be non-negative of shape ({S},)")
    Pt = sp.csr_array(Pc.T)
    if H is not None:
        x, term = mu.copy(), mu.copy()
        for _ in range(H):
            term = g * (Pt @ term)
            x += term
        return x
    if g < 1.0:
        M = sp.csc_array(sp.eye_array(S, format="csr") - g * Pt)
        return np.asarray(spla.splu(M).solve(mu), dtype=np.float64)
    # γ = 1: finite iff every state reachable from the start can reach a leak (a row
    # summing to less than 1), i.e. no closed class; then solve on the reachable states.
    reach = _can_reach(Pt, mu > 0, np.ones(S, dtype=bool))
    leak = np.asarray(Pc.sum(axis=1)).ravel() < 1.0 - ROW_SUM_TOL
    closed = reach & ~_can_reach(Pc, leak, np.ones(S, dtype=bool))
    if closed.any():
        raise ValueError(
            "expected_visits with gamma=1 and no horizon: from start the chain reaches state "
            f"{int(np.flatnonzero(closed)[0])}, from which no path stops (no row summing "
            "below 1 is reachable), so expected visits are infinite"
        )
    idx = np.flatnonzero(reach)
    M = sp.csc_array(sp.eye_array(idx.size, format="csr") - sp.csr_array(Pt[idx][:, idx]))
    x = np.zeros(S)
    x[idx] = spla.splu(M).solve(mu[idx])
    return x
