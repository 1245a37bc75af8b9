"""Value of demonstration: Eqs. 3–15 against hand arithmetic, closed forms, quadrature."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from observer_agent.vod import (
    NormalGamma,
    StateValuePosteriors,
    bayesian_vod,
    bayesian_vod_exact,
    clamp_price,
    first_visit_returns,
    policy_regret,
    regret_price,
    relevance,
    select_mentor,
)

PRIOR = NormalGamma(0.0, 1.0, 1.0, 1.0)


# ------------------------------------------------------------------ NormalGamma


def test_update_matches_eqs_10_to_13_by_hand() -> None:
    # returns 1, 2, 3: n = 3, V̄ = 2, Ṽ = (1 + 4 + 9)/3 = 14/3, Ṽ − V̄² = 2/3
    post = PRIOR.update([1.0, 2.0, 3.0])
    assert post.mu0 == pytest.approx((1 * 0 + 3 * 2) / (1 + 3))  # 1.5
    assert post.mu0 == pytest.approx(1.5)
    assert post.lam == pytest.approx(4.0)
    assert post.alpha == pytest.approx(2.5)
    # β' = 1 + ½·3·(2/3) + 3·1·(2 − 0)²/(2·4) = 1 + 1 + 1.5
    assert post.beta == pytest.approx(3.5)
    assert post.mean == post.mu0
    assert post.mean_precision == pytest.approx(2.5 / 3.5)
    assert post.variance_of_mean == pytest.approx(3.5 / (4.0 * 1.5))  # β/(λ(α−1))
    assert PRIOR.variance_of_mean == math.inf  # α = 1: Student-t with 2 d.o.f.


def test_update_non_trivial_prior_by_hand() -> None:
    # prior μ0 = 1, λ = 2, α = 3, β = 0.5; returns −1, 5: V̄ = 2, Σ(x−V̄)² = 9 + 9 = 18
    post = NormalGamma(1.0, 2.0, 3.0, 0.5).update([-1.0, 5.0])
    assert post.mu0 == pytest.approx((2 * 1 + 2 * 2) / 4)  # 1.5
    assert post.lam == pytest.approx(4.0)
    assert post.alpha == pytest.approx(4.0)
    assert post.beta == pytest.approx(0.5 + 9.0 + 2 * 2 * 1.0 / (2 * 4))  # 10.0


def test_empty_update_is_identity() -> None:
    ng = NormalGamma(0.3, 2.0, 1.5, 0.7)
    assert ng.update([]) is ng


def test_update_is_stable_for_large_nearly_equal_returns() -> None:
    # Ṽ − V̄² (≈1e16 minus ≈1e16) would lose every digit here; ½Σ(x − V̄)² = ½·2·(1e-3)²
    x = np.array([1e8 - 1e-3, 1e8 + 1e-3])
    post = NormalGamma(1e8, 1.0, 1.0, 1.0).update(x)
    assert post.beta == pytest.approx(1.0 + 0.5 * 2 * 1e-6, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    xs=st.lists(st.floats(-50, 50, allow_nan=False), min_size=1, max_size=12),
    mu0=st.floats(-5, 5),
    lam=st.floats(0.1, 10),
    alpha=st.floats(0.6, 10),
    beta=st.floats(0.1, 10),
)
def test_sequential_updates_equal_batch(
    xs: list[float], mu0: float, lam: float, alpha: float, beta: float
) -> None:
    prior = NormalGamma(mu0, lam, alpha, beta)
    batch = prior.update(xs)
    seq = prior
    for x in xs:
        seq = seq.update([x])
    for name in ("mu0", "lam", "alpha", "beta"):
        assert getattr(seq, name) == pytest.approx(getattr(batch, name), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize(
    ("args", "field"),
    [
        ((0.0, 0.0, 1.0, 1.0), "lam"),
        ((0.0, 1.0, -1.0, 1.0), "alpha"),
        ((0.0, 1.0, 1.0, 0.0), "beta"),
        ((math.nan, 1.0, 1.0, 1.0), "mu0"),
        ((0.0, math.inf, 1.0, 1.0), "lam"),
    ],
)
def test_normal_gamma_validation(args: tuple[float, float, float, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        NormalGamma(*args)


def test_update_rejects_bad_returns() -> None:
    with pytest.raises(ValueError, match="returns"):
        PRIOR.update([1.0, math.nan])
    with pytest.raises(ValueError, match="1-D"):
        PRIOR.update([[1.0, 2.0]])


# ------------------------------------------------------------------ Bayesian VOD


@pytest.mark.parametrize(
    "ng",
    [
        PRIOR.update([1.0, 2.0, 3.0]),  # (1.5, 4, 2.5, 3.5)
        NormalGamma(-2.0, 0.5, 4.0, 2.0),
        NormalGamma(10.0, 30.0, 16.0, 7.0),
    ],
)
def test_mc_vod_within_2_percent_of_exact(ng: NormalGamma) -> None:
    rng = np.random.default_rng(20070722)
    mc = bayesian_vod(ng, 0.9, 20_000, rng)
    assert mc == pytest.approx(bayesian_vod_exact(ng, 0.9), rel=0.02)


def test_exact_vod_by_hand() -> None:
    # α = 1.5: Γ(1)/Γ(1.5) = 2/√π, so E|μ−μ0| = sqrt(2β/(πλ))·2/√π
    ng = NormalGamma(0.0, 2.0, 1.5, 1.25)
    expected = math.sqrt(2 * 1.25 / (math.pi * 2.0)) * 2 / math.sqrt(math.pi)
    assert bayesian_vod_exact(ng, 0.0) == pytest.approx(expected, rel=1e-12)
    assert bayesian_vod_exact(ng, 0.75) == pytest.approx(4 * expected, rel=1e-12)


@pytest.mark.parametrize(
    ("lam", "alpha", "beta"),
    [(3.0, 0.8, 2.0), (4.0, 2.5, 3.5), (100.0, 30.0, 5.0), (0.2, 1.0, 0.3)],
)
def test_exact_matches_quadrature(lam: float, alpha: float, beta: float) -> None:
    # E|μ−μ0| = ∫ Gamma(η; α, rate β) · E|N(0, 1/(λη))| dη, E|N(0, σ²)| = σ·sqrt(2/π)
    def integrand(eta: float) -> float:
        dens = float(scipy.stats.gamma.pdf(eta, a=alpha, scale=1.0 / beta))
        return dens * math.sqrt(2.0 / (math.pi * lam * eta))

    value, _ = scipy.integrate.quad(integrand, 0.0, math.inf, limit=200)
    ng = NormalGamma(0.0, lam, alpha, beta)
    assert bayesian_vod_exact(ng, 0.0) == pytest.approx(value, rel=1e-6)


@settings(max_examples=25, deadline=None)
@given(
    ng=st.builds(
        NormalGamma,
        st.floats(-100, 100),
        st.floats(0.05, 50),
        st.floats(3.0, 60),
        st.floats(0.05, 50),
    ),
    delta=st.floats(0.0, 0.95),
    seed=st.integers(0, 2**32 - 1),
)
def test_mc_vod_agrees_with_exact_within_sampling_error(
    ng: NormalGamma, delta: float, seed: int
) -> None:
    n = 4000
    mean = bayesian_vod_exact(ng, 0.0)
    # sd of |μ−μ0| (α > 2, so the CLT applies): E(μ−μ0)² = β/(λ(α−1)), minus the mean²
    sd = math.sqrt(ng.beta / (ng.lam * (ng.alpha - 1.0)) - mean**2)
    mc = bayesian_vod(ng, delta, n, np.random.default_rng(seed))
    assert abs(mc * (1.0 - delta) - mean) <= 6.0 * sd / math.sqrt(n)


def _near_constant_posterior(n_demos: int) -> NormalGamma:
    rng = np.random.default_rng(3)
    returns = 1.0 + 1e-3 * rng.standard_normal(n_demos)
    ng = PRIOR
    for x in returns:  # one demonstration at a time, as the observer sees them
        ng = ng.update([x])
    return ng


def test_vod_drops_after_20_demonstrations() -> None:
    one, twenty = _near_constant_posterior(1), _near_constant_posterior(20)
    assert bayesian_vod_exact(twenty, 0.9) < 0.15 * bayesian_vod_exact(one, 0.9)
    rng = np.random.default_rng(11)
    mc_one = bayesian_vod(one, 0.9, 20_000, rng)
    mc_twenty = bayesian_vod(twenty, 0.9, 20_000, rng)
    assert mc_twenty < 0.15 * mc_one


def test_exact_vod_refuses_alpha_at_most_half() -> None:
    with pytest.raises(ValueError, match="infinite"):
        bayesian_vod_exact(NormalGamma(0.0, 1.0, 0.5, 1.0), 0.5)


@pytest.mark.parametrize("delta", [-0.1, 1.0, math.nan])
def test_vod_rejects_bad_delta(delta: float) -> None:
    with pytest.raises(ValueError, match="delta"):
        bayesian_vod(PRIOR, delta, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="delta"):
        bayesian_vod_exact(PRIOR, delta)


def test_vod_rejects_bad_n_samples() -> None:
    with pytest.raises(ValueError, match="n_samples"):
        bayesian_vod(PRIOR, 0.5, 0, np.random.default_rng(0))


def test_mc_vod_is_seed_deterministic() -> None:
    a = bayesian_vod(PRIOR, 0.5, 100, np.random.default_rng(5))
    b = bayesian_vod(PRIOR, 0.5, 100, np.random.default_rng(5))
    c = bayesian_vod(PRIOR, 0.5, 100, np.random.default_rng(6))
    assert a == b
    assert a != c


# ------------------------------------------------------------------ policy regret


def test_policy_regret_single_state_by_hand() -> None:
    # E_Dir[V̂_o] = (1 + 1.5 + 0.5)/3 = 1; (2 − 1)/(1 − 0.5) = 2
    mentor = NormalGamma(2.0, 3.0, 2.0, 1.0)
    assert policy_regret(mentor, [1.0, 1.5, 0.5], 0.5) == pytest.approx(2.0)
    assert policy_regret(2.0, [1.0, 1.5, 0.5], 0.5) == pytest.approx(2.0)
    # unclamped: the observer already beats the mentor → negative regret, price 0
    assert policy_regret(0.0, [1.0, 1.5, 0.5], 0.75) == pytest.approx(-4.0)
    assert regret_price(0.0, [1.0, 1.5, 0.5], 0.75) == 0.0
    assert regret_price(2.0, [1.0, 1.5, 0.5], 0.5) == pytest.approx(2.0)


def test_policy_regret_all_states_by_hand() -> None:
    obs = np.array([[0.0, 1.0, 4.0], [2.0, 3.0, 0.0]])  # K = 2: means [1, 2, 2]
    mentor = np.array([3.0, 2.0, 1.0])
    out = policy_regret(mentor, obs, 0.0)
    np.testing.assert_allclose(out, [2.0, 0.0, -1.0])
    np.testing.assert_allclose(policy_regret(5.0, obs, 0.5), [8.0, 6.0, 6.0])
    np.testing.assert_allclose(regret_price(mentor, obs, 0.0), [2.0, 0.0, 0.0])


def test_policy_regret_shape_errors() -> None:
    with pytest.raises(ValueError, match="mentor_value"):
        policy_regret([1.0, 2.0], [1.0, 2.0], 0.5)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        policy_regret([1.0, 2.0], np.zeros((4, 3)), 0.5)
    with pytest.raises(ValueError, match="observer_values"):
        policy_regret(1.0, np.zeros((0,)), 0.5)


def test_clamp_price() -> None:
    assert clamp_price(-1.0) == 0.0
    assert clamp_price(2.5) == 2.5
    np.testing.assert_array_equal(clamp_price(np.array([-1.0, 3.0])), [0.0, 3.0])


# ------------------------------------------------------------ relevance, selection


def test_relevance_is_elementwise_product() -> None:
    out = relevance([0.5, 0.0, 1.0], [2.0, 7.0, 0.25])
    np.testing.assert_allclose(out, [1.0, 0.0, 0.25])
    with pytest.raises(ValueError, match="hit_prob"):
        relevance([1.5], [1.0])
    with pytest.raises(ValueError, match="same shape"):
        relevance([0.5, 0.5], [1.0])
    with pytest.raises(ValueError, match="vod"):
        relevance([0.5], [-1.0])


def test_select_mentor() -> None:
    assert select_mentor({}) is None
    assert select_mentor({"b": 1.0, "a": 0.5, "c": 2.0}) == "c"
    assert select_mentor({"zed": 3.0, "bob": 3.0, "amy": 1.0}) == "bob"
    assert select_mentor({"m2": -1.0, "m1": -2.0}) == "m2"
    with pytest.raises(ValueError, match="NaN"):
        select_mentor({"a": math.nan})


# ---------------------------------------------------------- per-state posteriors


def test_first_visit_returns_by_hand() -> None:
    # history 0 1 0 2, R = (1, 2, 3), γ = 0.5: rewards along it 1, 2, 1, 3
    # G3 = 3; G2 = 1 + .5·3 = 2.5; G1 = 2 + .5·2.5 = 3.25; G0 = 1 + .5·3.25 = 2.625
    states, returns = first_visit_returns([0, 1, 0, 2], [1.0, 2.0, 3.0], 0.5)
    np.testing.assert_array_equal(states, [0, 1, 2])
    np.testing.assert_allclose(returns, [2.625, 3.25, 3.0])


def test_first_visit_returns_long_history_no_overflow() -> None:
    # constant reward 1 over 20,000 steps: G_0 = (1 − γ^T)/(1 − γ)
    T, g = 20_000, 0.95
    h = np.zeros(T, dtype=np.int64)
    h[-1] = 1
    _, returns = first_visit_returns(h, [1.0, 1.0], g)
    assert returns[0] == pytest.approx((1 - g**T) / (1 - g))
    assert returns[1] == pytest.approx(1.0)


def test_first_visit_returns_validation() -> None:
    with pytest.raises(ValueError, match="outside"):
        first_visit_returns([0, 3], [1.0, 2.0], 0.5)
    with pytest.raises(ValueError, match="gamma"):
        first_visit_returns([0], [1.0], 1.5)
    with pytest.raises(ValueError, match="ints"):
        first_visit_returns([0.5], [1.0], 0.5)


def test_state_posteriors_update_by_hand() -> None:
    post = StateValuePosteriors(4, PRIOR)
    post.update_from_history([0, 1, 0, 2], [1.0, 2.0, 3.0, -1.0], 0.5)
    # state 0 got one sample x = 2.625: μ0' = 2.625/2, λ' = 2, α' = 1.5,
    # β' = 1 + 0 + 1·1·2.625²/(2·2)
    s0 = post.posterior(0)
    assert (s0.mu0, s0.lam, s0.alpha) == pytest.approx((1.3125, 2.0, 1.5))
    assert s0.beta == pytest.approx(1.0 + 2.625**2 / 4)
    assert post.posterior(3) == PRIOR  # never visited
    np.testing.assert_array_equal(post.counts, [1, 1, 1, 0])
    np.testing.assert_allclose(post.means(), [1.3125, 3.25 / 2, 3.0 / 2, 0.0])


def test_state_posteriors_agree_with_per_state_normal_gamma() -> None:
    rng = np.random.default_rng(8)
    S = 6
    R = rng.normal(size=S)
    post = StateValuePosteriors(S, PRIOR)
    samples: dict[int, list[float]] = {s: [] for s in range(S)}
    for _ in range(5):
        h = rng.integers(0, S - 1, size=15)  # state S−1 is never visited
        for s, x in zip(*first_visit_returns(h, R, 0.9), strict=True):
            samples[int(s)].append(float(x))
        post.update_from_history(h, R, 0.9)
    # a batch with repeated states must match the same samples absorbed state by state
    batch = StateValuePosteriors(S, PRIOR)
    flat = [(s, x) for s, xs in samples.items() for x in xs]
    batch.update_returns(np.array([s for s, _ in flat]), np.array([x for _, x in flat]))
    for s in range(S):
        want = PRIOR.update(samples[s])
        for got in (post.posterior(s), batch.posterior(s)):
            for name in ("mu0", "lam", "alpha", "beta"):
                assert getattr(got, name) == pytest.approx(getattr(want, name), rel=1e-10)


def test_vod_maps() -> None:
    post = StateValuePosteriors(3, NormalGamma(0.0, 1.0, 2.0, 1.0))
    for _ in range(20):
        post.update_returns(np.array([0]), np.array([1.0]))
    exact = post.vod_exact_all(0.5)
    for s in range(3):
        assert exact[s] == pytest.approx(bayesian_vod_exact(post.posterior(s), 0.5))
    assert exact[0] < 0.3 * exact[1]
    mc = post.vod_all(0.5, 20_000, np.random.default_rng(1))
    np.testing.assert_allclose(mc, exact, rtol=0.03)
    np.testing.assert_allclose(
        post.vod_all(0.5, 20_000, np.random.default_rng(1), states=[1]), exact[[1]], rtol=0.03
    )
    with pytest.raises(ValueError, match="states"):
        post.vod_exact_all(0.5, states=[3])


def test_centred_prior_by_hand() -> None:
    prior = NormalGamma(0.0, 1.0, 2.0, 1.0)
    post = StateValuePosteriors(3, prior)
    post.center_unvisited([-1.0, 2.0, 0.5])
    np.testing.assert_array_equal(post.means(), [-1.0, 2.0, 0.5])
    # before any demonstration, Eq. 3 against the same self-evaluation is exactly 0
    values = np.array([[-1.5, 2.5, 0.0], [-0.5, 1.5, 1.0]])  # mean over K: (-1, 2, 0.5)
    np.testing.assert_array_equal(policy_regret(post.means(), values, 0.5), [0.0, 0.0, 0.0])
    post.update_returns(np.array([0]), np.array([3.0]))
    # state 0 from prior (−1, 1, 2, 1) and one return 3: μ0' = (1·(−1) + 3)/2 = 1, λ' = 2,
    # α' = 2.5, β' = 1 + 0 + 1·1·(3 − (−1))²/(2·2) = 5
    post.center_unvisited([7.0, 7.0, 7.0])  # leaves the state with a sample alone
    assert post.posterior(0) == NormalGamma(1.0, 2.0, 2.5, 5.0)
    np.testing.assert_array_equal(post.means(), [1.0, 7.0, 7.0])
    # regret at state 0 is now (1 − (−1))/(1 − 0.5) = 4
    assert policy_regret(post.means(), values, 0.5)[0] == pytest.approx(4.0)
    # λ, α, β of unvisited states are the prior's: their VOD does not move with μ0
    np.testing.assert_array_equal(
        post.vod_exact_all(0.5, states=[1, 2]), [bayesian_vod_exact(prior, 0.5)] * 2
    )
    with pytest.raises(ValueError, match=r"means must have shape \(3,\)"):
        post.center_unvisited([1.0, 2.0])
    with pytest.raises(ValueError, match="means must be finite"):
        post.center_unvisited([1.0, math.nan, 2.0])
