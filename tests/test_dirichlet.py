"""mdp.dirichlet.SparseDirichlet against hand-computed means and Dirichlet moments."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mdp.dirichlet import SparseDirichlet
from mdp.model import n_actions_of


def small_support() -> sp.csr_array:
    """S = 3, A = 2 (rows a*3 + s). State 2 is terminal (empty rows)."""
    pat = np.zeros((6, 3))
    pat[0, [0, 1]] = 1  # (s=0, a=0): candidates 0, 1
    pat[1, [0, 1, 2]] = 1  # (s=1, a=0)
    pat[3, [1]] = 1  # (s=0, a=1): only 1
    pat[4, [2]] = 1  # (s=1, a=1)
    return sp.csr_array(pat)


def grid_support(n: int) -> tuple[sp.csr_array, int]:
    """4-neighbour gridworld support (stay at the border), goal cell 0 terminal."""
    S = n * n
    r, c = np.divmod(np.arange(S), n)
    cols = [np.arange(S)]
    for dr, dc in ((-1, 0), (1, 0), (0, 1), (0, -1)):
        r2, c2 = r + dr, c + dc
        inside = (r2 >= 0) & (r2 < n) & (c2 >= 0) & (c2 < n)
        cols.append(np.where(inside, r2 * n + c2, np.arange(S)))
    rows = np.repeat(np.arange(S), 5)
    live = rows != 0
    base = sp.csr_array(
        (np.ones(int(live.sum())), (rows[live], np.stack(cols, 1).ravel()[live])), shape=(S, S)
    )
    base.sum_duplicates()
    base.data[:] = 1.0
    return sp.csr_array(sp.vstack([base] * 4, format="csr")), S


def test_mean_is_prior_plus_counts_over_row_total() -> None:
    d = SparseDirichlet(small_support(), prior=0.1)
    d.observe(0, 0, 1)
    d.observe(0, 0, 1)
    d.observe_many([1, 1], [0, 0], [2, 0], weight=[1.0, 3.0])
    m = d.mean().toarray()
    np.testing.assert_allclose(m[0], [0.1 / 2.2, 2.1 / 2.2, 0.0])
    np.testing.assert_allclose(m[1], [3.1 / 4.3, 0.1 / 4.3, 1.1 / 4.3])
    np.testing.assert_allclose(m[3], [0.0, 1.0, 0.0])  # one candidate, unobserved
    np.testing.assert_array_equal(m[[2, 5]], 0.0)  # terminal rows stay empty
    np.testing.assert_allclose(d.counts().toarray()[1], [3.1, 0.1, 1.1])
    assert d.n_observed(0, 0) == 2.0 and d.n_observed(1, 0) == 4.0 and d.n_observed(0, 1) == 0


def test_observe_many_counts_like_a_dense_tally() -> None:
    support, S = grid_support(6)
    A = n_actions_of(support)
    d = SparseDirichlet(support, prior=0.5)
    rng = np.random.default_rng(0)
    # successors drawn from the support of each (s, a) row
    s = rng.integers(1, S, size=500)
    a = rng.integers(A, size=500)
    s2 = np.array([rng.choice(support[[ai * S + si]].indices) for si, ai in zip(s, a, strict=True)])
    d.observe_many(s, a, s2)
    tally = np.zeros((A * S, S))
    np.add.at(tally, (a * S + s, s2), 1.0)
    np.testing.assert_allclose(d.counts().toarray(), 0.5 * support.toarray() + tally)
    np.testing.assert_allclose(d.observed().toarray(), tally)
    assert d.nnz == support.nnz  # nothing outside the support was seen


def test_out_of_support_observation_is_counted_and_stays_sparse() -> None:
    d = SparseDirichlet(small_support(), prior=0.1)
    d.observe(0, 0, 2)  # 2 is not a candidate of (0, 0): becomes one, with the prior
    d.observe(0, 0, 2, weight=2.0)
    d.observe(0, 0, 1)
    np.testing.assert_allclose(d.mean().toarray()[0], np.array([0.1, 1.1, 3.1]) / 4.3)
    # a terminal row that is observed anyway (a wrong support) also counts
    d.observe_many([2], [1], [0])
    np.testing.assert_allclose(d.mean().toarray()[5], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(d.counts().toarray()[5], [1.1, 0.0, 0.0])
    assert d.nnz == small_support().nnz + 2
    # a second observation of a merged entry lands on the stored entry, not a new one
    d.observe(0, 0, 2)
    assert d.nnz == small_support().nnz + 2
    np.testing.assert_allclose(d.counts().toarray()[0], [0.1, 1.1, 4.1])


def test_samples_are_stochastic_rows_on_the_support() -> None:
    support, _ = grid_support(10)
    d = SparseDirichlet(support, prior=0.1)
    d.observe_many(np.full(20, 5), np.zeros(20, dtype=int), np.full(20, 6))
    models = d.sample(np.random.default_rng(1), 5)
    assert len(models) == 5
    live = np.diff(support.indptr) > 0
    for m in models:
        assert m.shape == support.shape
        sums = np.asarray(m.sum(axis=1)).ravel()
        np.testing.assert_allclose(sums[live], 1.0, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(sums[~live], 0.0)
        # same pattern as the support (gamma draws are a.s. positive at prior 0.1)
        np.testing.assert_array_equal(m.indptr, support.indptr)
        np.testing.assert_array_equal(m.indices, support.indices)
        assert (m.data >= 0).all()
    assert not np.allclose(models[0].data, models[1].data)  # independent draws


def beta_moments(a: float, b: float) -> tuple[float, float, float]:
    """Mean, variance and 4th central moment of Beta(a, b), from E[X^k] = Π (a+j)/(a+b+j)."""
    raw = [1.0]
    for k in range(4):
        raw.append(raw[-1] * (a + k) / (a + b + k))
    mu = raw[1]
    var = raw[2] - mu**2
    mu4 = raw[4] - 4 * mu * raw[3] + 6 * mu**2 * raw[2] - 3 * mu**4
    return mu, var, mu4


def test_sample_moments_match_the_dirichlet() -> None:
    # α = (0.1 + 0, 0.1 + 3, 0.1 + 1); each marginal of a Dirichlet is Beta(α_i, α0 − α_i)
    d = SparseDirichlet(small_support(), prior=0.1)
    d.observe_many([1, 1, 1, 1], [0, 0, 0, 0], [1, 1, 1, 2])
    alpha = np.array([0.1, 3.1, 1.1])
    N = 4000
    draws = np.array([m.toarray()[1] for m in d.sample(np.random.default_rng(2), N)])
    for i, ai in enumerate(alpha):
        mu, var, mu4 = beta_moments(ai, alpha.sum() - ai)
        # within 5 standard errors: sqrt(var/N) for the mean, sqrt((μ4 − σ⁴)/N) for the
        # sample variance (large for the skewed α = 0.1 marginal)
        assert abs(draws[:, i].mean() - mu) < 5 * np.sqrt(var / N)
        assert abs(draws[:, i].var() - var) < 5 * np.sqrt((mu4 - var**2) / N)


def test_tiny_prior_never_produces_nan_rows() -> None:
    # at α = 1e-4 nearly every gamma variate underflows to 0; the row then takes the
    # α → 0 limit: a single successor, each equally likely here (equal α)
    d = SparseDirichlet(small_support(), prior=1e-4)
    models = d.sample(np.random.default_rng(3), 400)
    rows = np.array([m.toarray()[1] for m in models])
    assert np.isfinite(rows).all()
    np.testing.assert_allclose(rows.sum(axis=1), 1.0)
    winners = np.argmax(rows, axis=1)
    assert (rows.max(axis=1) > 0.999).mean() > 0.95  # essentially one-hot
    counts = np.bincount(winners, minlength=3)
    assert (np.abs(counts - 400 / 3) < 5 * np.sqrt(400 * (1 / 3) * (2 / 3))).all()


def test_memory_stays_sparse_on_a_gridworld() -> None:
    support, S = grid_support(30)  # 900 states, 4 actions
    A = 4
    d = SparseDirichlet(support, prior=0.1)
    assert d.nnz <= 5 * A * S
    rng = np.random.default_rng(4)
    s = rng.integers(1, S, size=5000)
    a = rng.integers(A, size=5000)
    d.observe_many(s, a, s)  # staying put is always a candidate
    assert d.nnz == support.nnz
    assert d.counts().nnz == support.nnz and d.mean().nnz == support.nnz
    assert all(m.nnz == support.nnz for m in d.sample(rng, 3))


def test_set_known_gives_strong_counts_on_known_rows() -> None:
    d = SparseDirichlet(small_support(), prior=0.1)
    tau = np.zeros((6, 3))
    tau[0, [0, 1]] = [0.25, 0.75]
    tau[3, [1, 2]] = [0.5, 0.5]  # 2 is outside the support of (0, 1): added
    tau[1, [1]] = 1.0  # state 1 is not known: ignored
    d.observe(0, 0, 1)
    known = np.array([True, False, False])  # all actions of state 0
    d.set_known(sp.csr_array(tau), known, 1000.0)
    c = d.counts().toarray()
    np.testing.assert_allclose(c[0], [250.0, 751.0, 0.0])  # observation kept
    np.testing.assert_allclose(c[3], [0.0, 500.0, 500.0])  # prior replaced
    np.testing.assert_allclose(c[1], [0.1, 0.1, 0.1])  # untouched
    models = d.sample(np.random.default_rng(5), 50)
    rows3 = np.array([m.toarray()[3] for m in models])
    np.testing.assert_allclose(rows3.mean(axis=0), [0.0, 0.5, 0.5], atol=0.01)
    # a mask over rows (A*S,) works too
    d2 = SparseDirichlet(small_support(), prior=0.1)
    d2.set_known(sp.csr_array(tau), np.array([False, False, False, True, False, False]), 10.0)
    np.testing.assert_allclose(
        d2.counts().toarray()[[0, 3]], np.array([[0.1, 0.1, 0.0], [0.0, 5.0, 5.0]])
    )


def wide_support(S: int, width: int, rng: np.random.Generator) -> sp.csr_array:
    """A random (2*S, S) pattern whose rows hold 0 to ``width`` candidates (rows longer
    than numpy's 8-wide pairwise blocks included), some rows empty."""
    A = 2
    M = np.zeros((A * S, S))
    for r in range(A * S):
        n = int(rng.integers(0, width + 1))
        M[r, rng.choice(S, size=n, replace=False)] = 1.0
    return sp.csr_array(M)


@pytest.mark.parametrize("prior", [0.1, 1e-4])
def test_sample_rows_are_the_rows_of_sample(prior: float) -> None:
    # the reference is the whole model drawn by sample() from the same seed: the asked
    # rows must be its rows bit for bit, and the generator left in the same state (at
    # prior 1e-4 most variates underflow and rows take the α → 0 draw of rng.choice)
    rng = np.random.default_rng(11)
    S = 25
    d = SparseDirichlet(wide_support(S, 12, rng), prior=prior)
    d.observe_many(rng.integers(S, size=200), rng.integers(2, size=200), rng.integers(S, size=200))
    rows = rng.integers(2, size=S) * S + np.arange(S)
    full = d.sample(r1 := np.random.default_rng(5), 7)
    part = d.sample_rows(r2 := np.random.default_rng(5), 7, rows)
    assert r1.random() == r2.random()
    for m, b in zip(full, part, strict=True):
        dense = m.toarray()[rows]
        got = np.zeros((S, S))
        for i in range(S):
            lo, hi = b.indptr[i], b.indptr[i + 1]
            got[i, b.indices[lo:hi]] = b.data[lo:hi]
            # in the sampled row's own order, as sample() stores it
            np.testing.assert_array_equal(b.indices[lo:hi], m[[rows[i]]].indices)
        np.testing.assert_array_equal(got, dense)
    with pytest.raises(ValueError, match=r"rows must be in \[0, 50\), got 50"):
        d.sample_rows(np.random.default_rng(0), 1, [50])
    with pytest.raises(ValueError, match="rows must be a 1-D array of row indices"):
        d.sample_rows(np.random.default_rng(0), 1, [0.5])


def test_validation_errors() -> None:
    with pytest.raises(ValueError, match=r"support must be a scipy\.sparse pattern"):
        SparseDirichlet(np.ones((6, 3)))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"T must have shape \(A\*S, S\)"):
        SparseDirichlet(sp.csr_array(np.ones((5, 3))))
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(ValueError, match="prior must be a positive finite float"):
            SparseDirichlet(small_support(), prior=bad)
    d = SparseDirichlet(small_support())
    with pytest.raises(ValueError, match=r"s must be in \[0, 3\), got 3"):
        d.observe(3, 0, 0)
    with pytest.raises(ValueError, match=r"a must be in \[0, 2\), got 2"):
        d.observe(0, 2, 0)
    with pytest.raises(ValueError, match=r"s2 must be in \[0, 3\), got -1"):
        d.observe(0, 0, -1)
    with pytest.raises(ValueError, match="s must hold integer indices"):
        d.observe_many([0.5], [0], [0])
    with pytest.raises(ValueError, match="weight must be finite and >= 0"):
        d.observe(0, 0, 0, weight=-1.0)
    with pytest.raises(ValueError, match="1-D of one length"):
        d.observe_many([0, 1], [0], [0, 1])
    with pytest.raises(ValueError, match=r"rng must be a numpy\.random\.Generator"):
        d.sample(np.random.RandomState(0), 1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="k must be an integer >= 0"):
        d.sample(np.random.default_rng(0), -1)
    with pytest.raises(ValueError, match=r"rows must be a boolean mask of shape \(3,\) or \(6,\)"):
        d.set_known(small_support(), np.array([1, 0, 0]), 10.0)
    with pytest.raises(ValueError, match=r"tau must be a sparse matrix of shape \(6, 3\)"):
        d.set_known(sp.csr_array(np.eye(3)), np.ones(3, dtype=bool), 10.0)
    with pytest.raises(ValueError, match="strength must be a positive finite float"):
        d.set_known(small_support(), np.ones(3, dtype=bool), 0.0)
