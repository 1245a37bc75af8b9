"""Where to ask for a demonstration: state relevance (Eqs. 15-16) from a sampled mentor chain.

Rel(s) = P(s | π_m from s_o) · VOD(s) (Eq. 15): the value of a demonstration at s,
weighted by the probability that the mentor's policy would carry the observer from its
start s_o to s. The paper assesses P "by sampling from the Dirichlet distribution induced
by the mentor history, or simply by the ML estimate" (footnote 2). The ML estimate is 0
wherever the mentor has not been seen, so it can only point at states already shown;
here each row of the chain is drawn from Dir(counts(s, ·) + c·Q(·|s)), Q the observer's
own model under a uniformly random action (what it expects of a mentor it has not seen),
so an unseen state is reachable with the probability its neighbourhood suggests and
every seen one as often as it was seen.

P(s | ·) is the discounted first-passage probability E[γ^T_s] (γ the game's discount):
with M = (I − γP)^{-1}, E_{s_o}[γ^T_s] = M[s_o, s] / M[s, s] (the strong Markov
property: every visit of s after the first adds M[s, s] − 1 expected visits). The
discount keeps I − γP invertible whatever the sampled chain and values a state reached
late below one reached early, as the game's return does. One LU factorisation per
decision; the diagonal entries are solved only for the states that can still win
(M[s_o, s]·VOD(s) bounds Rel(s) from above, since M[s, s] ≥ 1), so the argmax is exact.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mdp.dirichlet import fill_underflowed
from mdp.model import FloatArray, Transitions

__all__ = ["most_relevant", "own_voi", "sample_chain"]


def sample_chain(
    counts: Transitions, base: Transitions, mass: float, rng: np.random.Generator
) -> Transitions:
    """One chain drawn row by row from Dir(counts(s, ·) + mass·base(·|s)) (footnote 2).

    Rows with no counts and no base (terminal states) stay empty: the chain stops there."""
    if not mass > 0:
        raise ValueError(f"mass must be > 0, got {mass}")
    if counts.shape != base.shape:
        raise ValueError(f"counts {counts.shape} and base {base.shape} differ in shape")
    A = sp.csr_array(counts + mass * base)
    A.eliminate_zeros()
    # Dir(α) row by row: independent Gamma(α_j, 1), normalised (a row all underflowed: its
    # α -> 0 limit, one successor)
    draws = fill_underflowed(rng.gamma(A.data), A.data, A.indptr, rng)
    rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
    tot = np.bincount(rows, weights=draws, minlength=A.shape[0])
    data = draws / tot[rows]
    return sp.csr_array((data, A.indices, A.indptr), shape=A.shape)


def most_relevant(
    P: Transitions,
    start: int,
    vod: npt.ArrayLike,
    gamma: float,
    eligible: npt.ArrayLike,
) -> tuple[int, float, float]:
    """(s*, Rel(s*), P(s* | from start)) over the ``eligible`` states: Eq. 15 with the
    discounted first-passage probability of the chain ``P``; (-1, 0, 0) if none is."""
    S = P.shape[0]
    v = np.asarray(vod, dtype=np.float64)
    ok = np.asarray(eligible, dtype=bool)
    if v.shape != (S,) or ok.shape != (S,):
        raise ValueError(f"vod and eligible must have shape ({S},)")
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma}")
    lu = spla.splu(sp.csc_matrix(sp.eye(S) - gamma * sp.csr_matrix(P)))
    e = np.zeros(S)
    e[start] = 1.0
    # M[start, :], the expected discounted visits (SuperLU.solve has trans; its stub not)
    occupancy = lu.solve(e, trans="T")  # type: ignore[call-overload]
    bound = np.where(ok, occupancy * v, -np.inf)
    best, best_rel, best_p = -1, 0.0, 0.0
    for s in np.argsort(-bound, kind="stable"):
        if not bound[s] > best_rel:  # no later state can beat the best found
            break
        e[:] = 0.0
        e[s] = 1.0
        p = float(occupancy[s] / lu.solve(e)[s])  # M[start, s] / M[s, s]
        if p * v[s] > best_rel:
            best, best_rel, best_p = int(s), float(p * v[s]), p
    return best, best_rel, best_p


def own_voi(values: npt.ArrayLike, delta: float) -> FloatArray:
    """What the observer expects to learn alone, per state: Eq. 7's statistic on its own
    uncertainty, E|V̂_o(s) − E[V̂_o(s)]| / (1 − δ) over K models sampled from its Dirichlet
    counts (its current policy's value under each, the same samples as Eq. 3's regret)."""
    V = np.asarray(values, dtype=np.float64)
    if V.ndim != 2 or V.shape[0] == 0:
        raise ValueError(f"values must have shape (K, S) with K >= 1, got {V.shape}")
    return np.asarray(np.abs(V - V.mean(axis=0)).mean(axis=0) / (1.0 - delta))
