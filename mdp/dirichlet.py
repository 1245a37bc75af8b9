"""Sparse Dirichlet counts for the observer's model τ̂(s'|s, a).

The observer (docs/DESIGN.md §2) keeps one Dirichlet per (s, a) over successors. A full
S-dimensional Dirichlet per row would cost A·S² numbers; here only the *candidate*
successors of each row carry a pseudo-count (about 5 per row in a gridworld), stored in one
CSR-like structure whose rows are ``a*S + s`` (the ``T`` convention of :mod:`mdp.model`).
Sampling models for E_Dir[V̂_o] in Eq. 3 (Dearden, Friedman & Andre 1999) draws one gamma
variate per stored entry and normalises per row, so its cost is O(nnz), never O(A·S²).

An observed successor outside the candidates is still counted: it waits in a small
overflow dict and is merged into the structure (as a new candidate with the same prior)
the next time the counts are read.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from mdp.model import FloatArray, IntArray, RowBlock, Transitions, n_actions_of

__all__ = ["SparseDirichlet", "fill_underflowed"]


def _positive(x: float, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a positive float, got {x!r}")
    v = float(x)
    if not (np.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a positive finite float, got {x!r}")
    return v


class SparseDirichlet:
    """Dirichlet(α_{s,a}) per state-action row, α stored only on candidate successors.

    ``α = base + observed``: ``base`` is the prior (``prior`` on every candidate of
    ``support``) or, on rows given by :meth:`set_known`, ``strength·τ``; ``observed`` is
    the (weighted) count of observed transitions.
    """

    def __init__(self, support: Transitions, prior: float = 0.1) -> None:
        if not sp.issparse(support):
            raise ValueError(
                "support must be a scipy.sparse pattern of shape (A*S, S), "
                f"got {type(support).__name__}"
            )
        raw: Any = support  # any scipy.sparse format
        pat: Transitions = sp.csr_array(raw, dtype=np.float64).copy()
        self._A = n_actions_of(pat)
        self._S = int(pat.shape[1])
        self._prior = _positive(prior, "prior")
        pat.sum_duplicates()
        if (pat.data < 0).any() or not np.isfinite(pat.data).all():
            raise ValueError("support must hold non-negative finite entries (a pattern)")
        pat.eliminate_zeros()
        self._indptr: IntArray = pat.indptr.astype(np.int64)
        self._indices: IntArray = pat.indices.astype(np.int64)
        self._base: FloatArray = np.full(pat.nnz, self._prior)
        self._obs: FloatArray = np.zeros(pat.nnz)
        self._n_obs: FloatArray = np.zeros(self._A * self._S)
        self._overflow: dict[tuple[int, int], float] = {}
        self._keys: IntArray = self._make_keys()

    # ------------------------------------------------------------------ structure

    @property
    def n_states(self) -> int:
        return self._S

    @property
    def n_actions(self) -> int:
        return self._A

    @property
    def prior(self) -> float:
        return self._prior

    @property
    def nnz(self) -> int:
        """Stored entries (after merging any pending out-of-support observations)."""
        self._flush()
        return int(self._indices.size)

    def _row_ids(self) -> IntArray:
        rows = np.arange(self._A * self._S, dtype=np.int64)
        ids: IntArray = np.repeat(rows, np.diff(self._indptr))
        return ids

    def _make_keys(self) -> IntArray:
        """row·S + column of every entry: sorted, so one searchsorted finds entries."""
        return self._row_ids() * self._S + self._indices

    def _flush(self) -> None:
        """Merge pending out-of-support observations: each becomes a new candidate."""
        if not self._overflow:
            return
        n = len(self._overflow)
        keys = np.fromiter((r * self._S + c for r, c in self._overflow), np.int64, count=n)
        w = np.fromiter(self._overflow.values(), np.float64, count=n)
        self._overflow.clear()
        self._rebuild(
            np.concatenate([self._keys, keys]),
            np.concatenate([self._base, np.full(n, self._prior)]),
            np.concatenate([self._obs, w]),
        )

    def _rebuild(self, keys: IntArray, base: FloatArray, obs: FloatArray) -> None:
        """Set the structure from (row·S + column, base, observed) triples; duplicate
        keys add up."""
        uniq, inv = np.unique(keys, return_inverse=True)
        self._keys = uniq.astype(np.int64)
        self._base = np.asarray(np.bincount(inv, weights=base), dtype=np.float64)
        self._obs = np.asarray(np.bincount(inv, weights=obs), dtype=np.float64)
        rows, self._indices = np.divmod(self._keys, self._S)
        counts = np.bincount(rows, minlength=self._A * self._S)
        self._indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    def _row_totals(self, x: FloatArray) -> FloatArray:
        """Per-entry total of its row (entries along the last axis of ``x``)."""
        return _segment_totals(x, self._indptr)

    def _csr(self, data: FloatArray) -> Transitions:
        out = sp.csr_array(
            (data, self._indices.copy(), self._indptr.copy()),
            shape=(self._A * self._S, self._S),
        )
        out.has_sorted_indices = True
        return out

    # ------------------------------------------------------------------ observing

    def _check_sas(self, s: Any, a: Any, s2: Any) -> tuple[IntArray, IntArray, IntArray]:
        out: list[IntArray] = []
        for name, x, hi in (("s", s, self._S), ("a", a, self._A), ("s2", s2, self._S)):
            arr = np.atleast_1d(np.asarray(x))
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                raise ValueError(f"{name} must hold integer indices, got dtype {arr.dtype}")
            arr = arr.astype(np.int64)
            bad = arr[(arr < 0) | (arr >= hi)]
            if bad.size:
                raise ValueError(f"{name} must be in [0, {hi}), got {int(bad[0])}")
            out.append(arr)
        if not out[0].shape == out[1].shape == out[2].shape or out[0].ndim != 1:
            raise ValueError(
                f"s, a, s2 must be 1-D of one length, got shapes "
                f"{out[0].shape}, {out[1].shape}, {out[2].shape}"
            )
        return out[0], out[1], out[2]

    def observe(self, s: int, a: int, s2: int, weight: float = 1.0) -> None:
        """Count one transition s --a--> s2 (``weight`` times)."""
        self.observe_many([s], [a], [s2], weight)

    def observe_many(
        self, s: npt.ArrayLike, a: npt.ArrayLike, s2: npt.ArrayLike, weight: Any = 1.0
    ) -> None:
        """Count transitions ``s[i] --a[i]--> s2[i]``, vectorised (weights may be per item)."""
        ss, aa, tt = self._check_sas(s, a, s2)
        w = np.broadcast_to(np.asarray(weight, dtype=np.float64), ss.shape)
        if not np.isfinite(w).all() or (w < 0).any():
            raise ValueError(f"weight must be finite and >= 0, got {weight!r}")
        if ss.size == 0:
            return
        rows = aa * self._S + ss
        keys = rows * self._S + tt
        if self._keys.size:
            pos = np.minimum(np.searchsorted(self._keys, keys), self._keys.size - 1)
            hit = self._keys[pos] == keys
        else:
            pos, hit = np.zeros(keys.size, dtype=np.int64), np.zeros(keys.size, dtype=bool)
        np.add.at(self._obs, pos[hit], w[hit])
        np.add.at(self._n_obs, rows, w)
        for r, c, wi in zip(rows[~hit], tt[~hit], w[~hit], strict=True):
            k = (int(r), int(c))
            self._overflow[k] = self._overflow.get(k, 0.0) + float(wi)

    def n_observed(self, s: int, a: int) -> float:
        """Total weight of transitions observed from (s, a)."""
        ss, aa, _ = self._check_sas(s, a, 0)
        return float(self._n_obs[int(aa[0]) * self._S + int(ss[0])])

    def set_known(self, tau: Transitions, rows: npt.ArrayLike, strength: float) -> None:
        """Give prior knowledge of τ on some rows: there ``base = strength·τ(·|s, a)``.

        An expert of a region "knows τ there" (docs/DESIGN.md, machine shop and flags): with a
        large ``strength`` its sampled models are τ on those rows. ``rows`` is a boolean
        mask over states (S,) — all actions of those states — or over rows (A*S,).
        ``tau`` is a full (A*S, S) model; only its masked rows are read. Candidates
        of those rows outside τ's support are dropped; observations there are kept.
        """
        st = _positive(strength, "strength")
        A, S = self._A, self._S
        mask = np.asarray(rows)
        if mask.dtype != np.bool_ or mask.shape not in {(S,), (A * S,)}:
            raise ValueError(
                f"rows must be a boolean mask of shape ({S},) or ({A * S},), "
                f"got {mask.dtype} {mask.shape}"
            )
        row_mask = np.tile(mask, A) if mask.shape == (S,) else mask
        if not sp.issparse(tau) or tau.shape != (A * S, S):
            raise ValueError(
                f"tau must be a sparse matrix of shape ({A * S}, {S}), "
                f"got {getattr(tau, 'shape', type(tau).__name__)}"
            )
        t = sp.coo_array(tau, dtype=np.float64)
        if t.nnz and (not np.isfinite(t.data).all() or (t.data < 0).any()):
            raise ValueError("tau must hold finite, non-negative probabilities")
        self._flush()
        known = row_mask[self._keys // S]
        t_rows = t.row.astype(np.int64)
        on = row_mask[t_rows] & (t.data > 0)
        # unknown rows as they were; on known rows the observations stay and base = st·τ
        keep = ~known | (self._obs > 0)
        self._rebuild(
            np.concatenate([self._keys[keep], t_rows[on] * S + t.col[on]]),
            np.concatenate([np.where(known, 0.0, self._base)[keep], st * t.data[on]]),
            np.concatenate([self._obs[keep], np.zeros(int(on.sum()))]),
        )

    # ------------------------------------------------------------------ reading

    def counts(self) -> Transitions:
        """The Dirichlet parameters α = prior (or known) + observed, shape (A*S, S)."""
        self._flush()
        return self._csr(self._base + self._obs)

    def observed(self) -> Transitions:
        """The observed counts alone, shape (A*S, S)."""
        self._flush()
        out = self._csr(self._obs.copy())
        out.eliminate_zeros()
        return out

    def mean(self) -> Transitions:
        """τ̂ = E[τ] = α / Σα per row (rows with no candidate stay empty)."""
        self._flush()
        alpha = self._base + self._obs
        return self._csr(alpha / self._row_totals(alpha))

    def sample(self, rng: np.random.Generator, k: int = 1) -> list[Transitions]:
        """``k`` transition models, each row an independent draw of its Dirichlet.

        Gamma(α_i, 1) variates for all entries at once, normalised per row (a Dirichlet
        draw). If every variate of a row underflows to 0 (only for α ≪ 1), the row is the
        α → 0 limit of the Dirichlet: one successor, chosen with probability α_i/Σα.
        """
        n = _check_k(rng, k)
        self._flush()
        alpha = self._base + self._obs
        indices, indptr = self._indices.copy(), self._indptr.copy()
        out: list[Transitions] = []
        for _ in range(n):
            g = self._variates(rng, alpha)
            m = sp.csr_array(
                (g / self._row_totals(g), indices, indptr), shape=(self._A * self._S, self._S)
            )
            m.has_sorted_indices = True
            out.append(m)
        return out

    def sample_rows(self, rng: np.random.Generator, k: int, rows: npt.ArrayLike) -> list[RowBlock]:
        """Rows ``rows`` of ``k`` models drawn as :meth:`sample` draws them.

        The same variates from ``rng`` (every row's, so the stream and every number are
        :meth:`sample`'s), but only the asked rows normalised and built: Eq. 3 needs just
        the policy's rows π(s)·S + s of each model, a quarter of them, and no scipy
        matrix (:func:`mdp.solve.evaluate_rows` takes the blocks as they are).
        """
        n = _check_k(rng, k)
        r = np.asarray(rows)
        if r.ndim != 1 or (r.size and not np.issubdtype(r.dtype, np.integer)):
            raise ValueError(f"rows must be a 1-D array of row indices, got {r.dtype} {r.shape}")
        r = r.astype(np.int64)
        bad = r[(r < 0) | (r >= self._A * self._S)]
        if bad.size:
            raise ValueError(f"rows must be in [0, {self._A * self._S}), got {int(bad[0])}")
        self._flush()
        alpha = self._base + self._obs
        lo = self._indptr[r]
        lengths = self._indptr[r + 1] - lo
        indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        pick = np.repeat(lo - indptr[:-1], lengths) + np.arange(int(indptr[-1]))
        indices = self._indices[pick]
        out: list[RowBlock] = []
        for _ in range(n):
            g = self._variates(rng, alpha)[pick]
            out.append(RowBlock(g / _segment_totals(g, indptr), indices, indptr))
        return out

    def _variates(self, rng: np.random.Generator, alpha: FloatArray) -> FloatArray:
        """One model's Gamma(α, 1) variates (:func:`fill_underflowed`)."""
        return fill_underflowed(rng.standard_gamma(alpha), alpha, self._indptr, rng)


def fill_underflowed(
    g: FloatArray, alpha: FloatArray, indptr: npt.NDArray[np.integer[Any]], rng: np.random.Generator
) -> FloatArray:
    """Gamma(α, 1) variates ``g`` of Dirichlet rows (CSR layout ``indptr``) ready to be
    normalised: in a row whose variates all underflowed to 0 (a tiny α), one successor,
    drawn with probability α_i/Σα, set to 1: the α → 0 limit of Dir(α), where 0/0 would
    be NaN. Rows in order, one draw each; ``g`` untouched (no draw) in the usual case."""
    if g.all():  # no zero variate, so no row sums to 0
        return g
    tot = _segment_totals(g, indptr)
    for r in np.flatnonzero(np.diff(indptr)):
        lo, hi = int(indptr[r]), int(indptr[r + 1])
        if tot[lo] == 0.0:
            g[lo + int(rng.choice(hi - lo, p=alpha[lo:hi] / alpha[lo:hi].sum()))] = 1.0
    return g


def _check_k(rng: Any, k: Any) -> int:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise ValueError(f"k must be an integer >= 0, got {k!r}")
    return int(k)


def _segment_totals(x: FloatArray, indptr: npt.NDArray[np.integer[Any]]) -> FloatArray:
    """Per-entry total of its row of the CSR layout ``indptr`` (along the last axis of
    ``x``); a row's entries are summed in place, in their order, so the totals of some
    rows gathered into a layout of their own are bit for bit those in the whole."""
    lengths = np.diff(indptr)
    starts = indptr[:-1][lengths > 0]
    if starts.size == 0:
        return np.zeros_like(x)
    tot = np.add.reduceat(x, starts, axis=-1)
    out: FloatArray = np.repeat(tot, lengths[lengths > 0], axis=-1)
    return out
