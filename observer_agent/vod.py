"""The observer's value of demonstration (paper Eqs. 3–15, Alg. 1), as pure math.

The mentor's value V̂_m(s) at each state is modelled as a normal with unknown mean μ and
precision η under a normal-gamma prior (Eqs. 5–6), updated with one sample per mentor
history that visits s: the discounted return-to-go from its first visit (Eqs. 8–13,
DeGroot 1986). Two prices derive from it:

* **Bayesian VOD** (Eq. 7, Alg. 1): the expected gain |μ − μ0| of learning the true mean,
  summed over an infinite series of games discounted by δ. Read with docs/DESIGN.md §2's two
  fixes: μ_i ~ N(μ0, 1/(λη_i)) (the printed 1/η would not shrink with more data), and
  Alg. 1 line 5's ``(1−δ)^N`` is ``(1−δ)·N``. It has the closed form
  E|μ−μ0| = sqrt(2β/(πλ))·Γ(α−½)/Γ(α), which :func:`bayesian_vod_exact` computes and the
  Monte Carlo estimate :func:`bayesian_vod` must agree with.
* **Policy regret** (Eq. 3): the discounted gap between the mentor's expected value and
  the observer's current policy's value averaged over sampled transition models.

Mentor selection (Eq. 14) and state relevance (Eq. 15) are thin functions on top.
Nothing here does I/O or draws from global randomness.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.special

from mdp.model import FloatArray, IntArray

__all__ = [
    "NormalGamma",
    "StateValuePosteriors",
    "bayesian_vod",
    "bayesian_vod_exact",
    "clamp_price",
    "first_visit_returns",
    "policy_regret",
    "regret_price",
    "relevance",
    "select_mentor",
]

# Monte Carlo draws are made in blocks of about this many numbers, so that vod_all over
# 10,000 states × 1,000 samples never holds more than a few MB at once.
_MC_BLOCK = 1 << 20


# --------------------------------------------------------------------------- validation


def _real(name: str, value: object) -> float:
    """``value`` as a finite float, or a ValueError naming the field."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return x


def _count(name: str, value: object, minimum: int) -> int:
    """``value`` as an int ≥ ``minimum`` (bools refused: they are a typo, not a count)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    n = int(value)
    if n < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {n}")
    return n


def _check_delta(delta: object) -> float:
    d = _real("delta", delta)
    if not 0.0 <= d < 1.0:
        raise ValueError(f"delta (the across-game discount) must satisfy 0 <= delta < 1, got {d}")
    return d


def _finite_array(name: str, values: npt.ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of real numbers: {exc}") from None
    if not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr.ravel()))[0]
        raise ValueError(f"{name} must be finite, got {arr.ravel()[bad]!r} at flat index {bad}")
    return arr


# ---------------------------------------------------------- shared (scalar/array) math


def _ng_posterior(
    prior: tuple[Any, Any, Any, Any], n: Any, xbar: Any, ss: Any
) -> tuple[Any, Any, Any, Any]:
    """Eqs. 10–13: (mu0, lam, alpha, beta) after n samples, mean ``xbar``, ss = Σ(x − x̄)².

    ½n(Ṽ − V̄²) of Eq. 13 equals ½·ss; the sum of squared deviations is used because
    Ṽ − V̄² cancels catastrophically when the returns are large and nearly equal. Works
    elementwise on floats or arrays (the per-state posteriors share it).
    """
    mu0, lam, alpha, beta = prior
    lam_n = lam + n
    mu0_n = (lam * mu0 + n * xbar) / lam_n
    alpha_n = alpha + 0.5 * n
    beta_n = beta + 0.5 * ss + n * lam * (xbar - mu0) ** 2 / (2.0 * lam_n)
    return mu0_n, lam_n, alpha_n, beta_n


def _expected_abs_dev(lam: Any, alpha: Any, beta: Any) -> Any:
    """E|μ − μ0| under the normal-gamma: E_η[sqrt(2/(πλη))] = sqrt(2β/(πλ))·Γ(α−½)/Γ(α).

    Γ ratios via gammaln: Γ(α) overflows for α > 171, i.e. after about 340 demonstrations.
    """
    log_ratio = scipy.special.gammaln(alpha - 0.5) - scipy.special.gammaln(alpha)
    return np.sqrt(2.0 * beta / (math.pi * lam)) * np.exp(log_ratio)


def _mc_abs_dev(
    lam: FloatArray, alpha: FloatArray, beta: FloatArray, n_samples: int, rng: np.random.Generator
) -> FloatArray:
    """Alg. 1 lines 1–4 for each row's parameters: mean of |μ_i − μ0| over N draws.

    η_i ~ Gamma(α, rate β) (numpy takes scale = 1/β); μ_i − μ0 = z_i / sqrt(λ η_i) with
    z_i ~ N(0, 1), which is μ_i ~ N(μ0, 1/(λη_i)) without the cancellation of
    subtracting a large μ0 back out.
    """
    m = lam.shape[0]
    out = np.empty(m, dtype=np.float64)
    rows = max(1, _MC_BLOCK // n_samples)
    for lo in range(0, m, rows):
        hi = min(m, lo + rows)
        shape = (hi - lo, n_samples)
        eta = rng.gamma(alpha[lo:hi, None], 1.0 / beta[lo:hi, None], size=shape)
        z = rng.standard_normal(shape)
        with np.errstate(divide="ignore"):  # an η that underflows to 0: an infinite VOD,
            # which the pricing turns into no offer (metric ceiling_overflow)
            out[lo:hi] = np.mean(np.abs(z) / np.sqrt(lam[lo:hi, None] * eta), axis=1)
    return out


def _need_finite_mean(alpha: float | FloatArray, what: str) -> None:
    bad = np.asarray(alpha) <= 0.5
    if bad.any():
        a = float(np.asarray(alpha)[bad].ravel()[0])
        raise ValueError(
            f"E|μ−μ0| is infinite for alpha <= 1/2 ({what} has alpha = {a}): Γ(α−½) diverges; "
            "use a prior with alpha > 1/2"
        )


# ---------------------------------------------------------------------- normal-gamma


@dataclass(frozen=True, slots=True)
class NormalGamma:
    """Normal-gamma belief over the mean μ and precision η of V̂_m(s) (Eqs. 5–6).

    μ | η ~ N(mu0, 1/(lam·η)), η ~ Gamma(alpha, rate=beta). ``beta`` is a RATE: numpy's
    gamma sampler takes scale = 1/beta.
    """

    mu0: float
    lam: float
    alpha: float
    beta: float

    def __post_init__(self) -> None:
        for name in ("mu0", "lam", "alpha", "beta"):
            x = _real(name, getattr(self, name))
            if name != "mu0" and x <= 0.0:
                raise ValueError(f"{name} must be > 0, got {x}")
            object.__setattr__(self, name, x)

    def update(self, returns: npt.ArrayLike) -> NormalGamma:
        """Posterior after n returns (Eqs. 8–13); no returns give back ``self``.

        Each return is one mentor history's discounted return-to-go from s. Conjugacy
        makes n one-at-a-time updates equal one batch update.
        """
        x = _finite_array("returns", returns)
        if x.ndim > 1:
            raise ValueError(f"returns must be a scalar or 1-D, got shape {x.shape}")
        x = x.ravel()
        n = x.size
        if n == 0:
            return self
        xbar = float(x.mean())
        ss = float(np.sum((x - xbar) ** 2))
        post = _ng_posterior((self.mu0, self.lam, self.alpha, self.beta), n, xbar, ss)
        return NormalGamma(*post)

    @property
    def mean(self) -> float:
        """E[μ] = mu0: the estimate E[V̂_m(s)] used by policy regret (Eq. 3)."""
        return self.mu0

    @property
    def mean_precision(self) -> float:
        """E[η] = alpha/beta."""
        return self.alpha / self.beta

    @property
    def variance_of_mean(self) -> float:
        """Var[μ] = β/(λ(α−1)) (a Student-t marginal); infinite for α ≤ 1."""
        if self.alpha <= 1.0:
            return math.inf
        return self.beta / (self.lam * (self.alpha - 1.0))

    def expected_abs_deviation(self) -> float:
        """E|μ − μ0| = sqrt(2β/(πλ))·Γ(α−½)/Γ(α); raises for α ≤ ½ (infinite)."""
        _need_finite_mean(self.alpha, "this NormalGamma")
        return float(_expected_abs_dev(self.lam, self.alpha, self.beta))


def bayesian_vod(ng: NormalGamma, delta: float, n_samples: int, rng: np.random.Generator) -> float:
    """Bayesian VOD (Eq. 7 / Alg. 1) by Monte Carlo: Σ_i |μ_i − μ0| / ((1−δ)·N).

    For alpha ≤ 1 the gain |μ−μ0| has infinite variance (and for alpha ≤ ½ infinite
    mean), so the estimate converges slowly or not at all; prefer priors with alpha > 1.
    """
    d = _check_delta(delta)
    n = _count("n_samples", n_samples, 1)
    gain = _mc_abs_dev(np.array([ng.lam]), np.array([ng.alpha]), np.array([ng.beta]), n, rng)
    return float(gain[0]) / (1.0 - d)


def bayesian_vod_exact(ng: NormalGamma, delta: float) -> float:
    """The closed form of Eq. 7: E|μ − μ0| / (1 − δ); ValueError for alpha ≤ ½."""
    d = _check_delta(delta)
    return ng.expected_abs_deviation() / (1.0 - d)


# ---------------------------------------------------------------------- policy regret


def policy_regret(
    mentor_value: NormalGamma | float | npt.ArrayLike,
    observer_values: npt.ArrayLike,
    delta: float,
) -> float | FloatArray:
    """Policy regret (Eq. 3): (E[V̂_m(s)] − E_Dir[V̂_o(s)]) / (1 − δ), unclamped.

    ``observer_values`` holds the observer's current policy's value under K transition
    models sampled from its Dirichlet counts: shape (K,) for one state (→ float), or
    (K, S) for every state (→ array (S,)). ``mentor_value`` is a NormalGamma (its mean),
    a number, or — with (K, S) observer values — an array (S,) of means.
    """
    d = _check_delta(delta)
    vo = _finite_array("observer_values", observer_values)
    if vo.ndim not in (1, 2) or vo.shape[0] == 0:
        raise ValueError(
            f"observer_values must have shape (K,) or (K, S) with K >= 1, got {vo.shape}"
        )
    e_obs = vo.mean(axis=0)
    if isinstance(mentor_value, NormalGamma):
        vm = np.asarray(mentor_value.mean)
    else:
        vm = _finite_array("mentor_value", mentor_value)
    if vo.ndim == 1:
        if vm.ndim != 0:
            raise ValueError(
                "observer_values of shape (K,) describe one state, so mentor_value must be "
                f"a scalar or a NormalGamma, got shape {vm.shape}"
            )
        return float(vm - e_obs) / (1.0 - d)
    S = vo.shape[1]
    if vm.ndim != 0 and vm.shape != (S,):
        raise ValueError(
            f"mentor_value must be a scalar or have shape ({S},) to match observer_values "
            f"{vo.shape}, got shape {vm.shape}"
        )
    return np.asarray((vm - e_obs) / (1.0 - d), dtype=np.float64)


def clamp_price(value: float | FloatArray) -> float | FloatArray:
    """max(0, value): a regret used as a price cannot be negative (docs/DESIGN.md §2)."""
    if isinstance(value, np.ndarray):
        return np.maximum(value, 0.0)
    return max(0.0, float(value))


def regret_price(
    mentor_value: NormalGamma | float | npt.ArrayLike,
    observer_values: npt.ArrayLike,
    delta: float,
) -> float | FloatArray:
    """Policy regret clamped at 0, for regret pricing (Fig. 2(c))."""
    return clamp_price(policy_regret(mentor_value, observer_values, delta))


# ------------------------------------------------------------ selection and relevance


def relevance(hit_prob: npt.ArrayLike, vod: npt.ArrayLike) -> FloatArray:
    """State relevance (Eq. 15): Rel(s) = P(s | π_m from s_o) · VOD(s), elementwise."""
    p = _finite_array("hit_prob", hit_prob)
    v = _finite_array("vod", vod)
    if p.shape != v.shape:
        raise ValueError(f"hit_prob {p.shape} and vod {v.shape} must have the same shape")
    if ((p < 0.0) | (p > 1.0)).any():
        raise ValueError("hit_prob must be probabilities in [0, 1]")
    if (v < 0.0).any():
        raise ValueError("vod must be >= 0")
    return np.asarray(p * v, dtype=np.float64)


def select_mentor(regrets: Mapping[str, float]) -> str | None:
    """Eq. 14: the mentor with the largest policy regret; ties → lowest name; none → None."""
    best: str | None = None
    best_r = -math.inf
    for name in sorted(regrets):
        r = float(regrets[name])
        if math.isnan(r):
            raise ValueError(f"regret of mentor {name!r} is NaN")
        if best is None or r > best_r:
            best, best_r = name, r
    return best


# ---------------------------------------------------------- per-state value posteriors


def first_visit_returns(
    history: npt.ArrayLike, R: npt.ArrayLike, gamma: float
) -> tuple[IntArray, FloatArray]:
    """The visited states of one history and the return-to-go from each's first visit.

    G_t = Σ_{k≥0} γ^k R(s_{t+k}) (R(s_t) included), computed for all t at once by the
    reverse recursion G_t = R(s_t) + γ G_{t+1} (a first-order IIR filter run backwards;
    no γ^{−t} rescaling, which would overflow on long histories). Returns (states,
    returns), states ascending.
    """
    r_all = _finite_array("R", R)
    if r_all.ndim != 1:
        raise ValueError(f"R must have shape (S,), got {r_all.shape}")
    g = _real("gamma", gamma)
    if not 0.0 <= g <= 1.0:
        raise ValueError(f"gamma must satisfy 0 <= gamma <= 1, got {g}")
    h = np.asarray(history)
    if h.ndim != 1 or (h.size and not np.issubdtype(h.dtype, np.integer)):
        raise ValueError(f"history must be a 1-D sequence of state ints, got {h.dtype} {h.shape}")
    h = h.astype(np.int64)
    S = r_all.shape[0]
    if h.size and (h.min() < 0 or h.max() >= S):
        bad = h[(h < 0) | (h >= S)][0]
        raise ValueError(f"history holds state {bad}, outside 0..{S - 1}")
    if h.size == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.float64)
    rewards = r_all[h]
    rtg = np.empty(rewards.size)
    acc = 0.0
    for i in range(rewards.size - 1, -1, -1):  # G_t = R(s_t) + γ G_{t+1}, backwards
        acc = float(rewards[i]) + g * acc
        rtg[i] = acc
    states, first = np.unique(h, return_index=True)
    return states.astype(np.int64), np.asarray(rtg[first], dtype=np.float64)


class StateValuePosteriors:
    """One NormalGamma per state (shared prior), fed by the mentor's state histories.

    Parameters are kept as arrays (S,) so that updates and VOD maps (Fig. 3(b)) are
    vectorised over states.
    """

    def __init__(self, n_states: int, prior: NormalGamma) -> None:
        S = _count("n_states", n_states, 1)
        if not isinstance(prior, NormalGamma):
            raise ValueError(f"prior must be a NormalGamma, got {type(prior).__name__}")
        self.prior = prior
        self.mu0 = np.full(S, prior.mu0)
        self.lam = np.full(S, prior.lam)
        self.alpha = np.full(S, prior.alpha)
        self.beta = np.full(S, prior.beta)
        # how many samples (histories) each state's posterior has absorbed
        self.counts = np.zeros(S, dtype=np.int64)

    @property
    def n_states(self) -> int:
        return int(self.mu0.shape[0])

    def posterior(self, s: int) -> NormalGamma:
        """State s's posterior as a NormalGamma."""
        i = _count("s", s, 0)
        if i >= self.n_states:
            raise ValueError(f"s must be < {self.n_states}, got {i}")
        return NormalGamma(
            float(self.mu0[i]), float(self.lam[i]), float(self.alpha[i]), float(self.beta[i])
        )

    def means(self) -> FloatArray:
        """E[V̂_m(s)] for every state (the first term of Eq. 3)."""
        return self.mu0.copy()

    def center_unvisited(self, means: npt.ArrayLike) -> None:
        """Empirical-Bayes prior mean: μ0(s) = ``means[s]`` where s has no sample yet.

        Before any demonstration from s the observer expects a mentor there to be worth
        what it is worth itself, so Eq. 3's regret is 0 until the mentor shows more; the
        first sample at s then updates from that prior (Eqs. 10–13) and later calls leave
        the state alone. λ, α, β are untouched, so Bayesian VOD (Eq. 7) at an unvisited
        state is the same as with a fixed μ0.
        """
        m = _finite_array("means", means)
        if m.shape != (self.n_states,):
            raise ValueError(f"means must have shape ({self.n_states},), got {m.shape}")
        fresh = self.counts == 0
        self.mu0[fresh] = m[fresh]

    def update_returns(self, states: npt.ArrayLike, returns: npt.ArrayLike) -> None:
        """Absorb samples ``returns[i]`` of state ``states[i]`` (a state may repeat)."""
        st = np.asarray(states)
        x = _finite_array("returns", returns)
        if st.ndim != 1 or x.shape != st.shape:
            raise ValueError(
                f"states and returns must be 1-D of equal length, got {st.shape} and {x.shape}"
            )
        if st.size == 0:
            return
        if not np.issubdtype(st.dtype, np.integer):
            raise ValueError(f"states must be ints, got dtype {st.dtype}")
        st = st.astype(np.int64)
        S = self.n_states
        if st.min() < 0 or st.max() >= S:
            raise ValueError(f"states must lie in 0..{S - 1}")
        n = np.bincount(st, minlength=S)
        hit = n > 0
        xbar = np.zeros(S)
        xbar[hit] = np.bincount(st, weights=x, minlength=S)[hit] / n[hit]
        ss = np.bincount(st, weights=(x - xbar[st]) ** 2, minlength=S)
        prior = (self.mu0[hit], self.lam[hit], self.alpha[hit], self.beta[hit])
        post = _ng_posterior(prior, n[hit], xbar[hit], ss[hit])
        self.mu0[hit], self.lam[hit], self.alpha[hit], self.beta[hit] = post
        self.counts += n

    def update_from_history(self, history: npt.ArrayLike, R: npt.ArrayLike, gamma: float) -> None:
        """Absorb one mentor history: one first-visit return-to-go per visited state."""
        R_arr = _finite_array("R", R)
        if R_arr.shape != (self.n_states,):
            raise ValueError(f"R must have shape ({self.n_states},), got {R_arr.shape}")
        states, returns = first_visit_returns(history, R_arr, gamma)
        self.update_returns(states, returns)

    def _state_index(self, states: npt.ArrayLike | None) -> IntArray:
        if states is None:
            return np.arange(self.n_states, dtype=np.int64)
        idx = np.asarray(states)
        if idx.ndim != 1 or (idx.size and not np.issubdtype(idx.dtype, np.integer)):
            raise ValueError(f"states must be a 1-D array of ints, got {idx.dtype} {idx.shape}")
        idx = idx.astype(np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_states):
            raise ValueError(f"states must lie in 0..{self.n_states - 1}")
        return idx

    def vod_all(
        self,
        delta: float,
        n_samples: int,
        rng: np.random.Generator,
        states: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """Monte Carlo Bayesian VOD (Alg. 1) of every state (or of ``states``)."""
        d = _check_delta(delta)
        n = _count("n_samples", n_samples, 1)
        idx = self._state_index(states)
        gain = _mc_abs_dev(self.lam[idx], self.alpha[idx], self.beta[idx], n, rng)
        return gain / (1.0 - d)

    def vod_exact_all(self, delta: float, states: npt.ArrayLike | None = None) -> FloatArray:
        """Closed-form Bayesian VOD of every state (or of ``states``)."""
        d = _check_delta(delta)
        idx = self._state_index(states)
        _need_finite_mean(self.alpha[idx], "a state posterior")
        gain = _expected_abs_dev(self.lam[idx], self.alpha[idx], self.beta[idx])
        return np.asarray(gain, dtype=np.float64) / (1.0 - d)
