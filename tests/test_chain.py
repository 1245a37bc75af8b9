"""mdp.chain against closed forms and hand-enumerated small chains."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mdp.chain import expected_visits, hitting_probability
from mdp.model import FloatArray


def random_walk(N: int, p: float, *, absorbing_zero: str) -> FloatArray:
    """States 0..N; interior steps +1 w.p. p, −1 w.p. 1−p; N absorbs (self-loop);
    0 absorbs by a self-loop or stops (empty row)."""
    P = np.zeros((N + 1, N + 1))
    for i in range(1, N):
        P[i, i + 1], P[i, i - 1] = p, 1.0 - p
    P[N, N] = 1.0
    if absorbing_zero == "loop":
        P[0, 0] = 1.0
    return P


@pytest.mark.parametrize("absorbing_zero", ["loop", "stop"])
@pytest.mark.parametrize("as_sparse", [False, True])
def test_gamblers_ruin_fair_walk(absorbing_zero: str, as_sparse: bool) -> None:
    N = 20
    P = random_walk(N, 0.5, absorbing_zero=absorbing_zero)
    h = hitting_probability(sp.csr_array(P) if as_sparse else P, N)
    np.testing.assert_allclose(h, np.arange(N + 1) / N, rtol=0, atol=1e-12)


def test_gamblers_ruin_biased_walk() -> None:
    N, p = 15, 0.6
    r = (1 - p) / p
    h = hitting_probability(sp.csr_array(random_walk(N, p, absorbing_zero="loop")), [N])
    i = np.arange(N + 1)
    np.testing.assert_allclose(h, (1 - r**i) / (1 - r**N), rtol=0, atol=1e-12)
    # hitting either end is certain from every state
    both = hitting_probability(random_walk(N, p, absorbing_zero="loop"), np.array([0, N]))
    np.testing.assert_allclose(both, 1.0, rtol=0, atol=1e-12)


def stopping_chain() -> FloatArray:
    # 0 → 1 w.p. 0.5 (stops w.p. 0.5); 1 → 2 w.p. 0.6, → 0 w.p. 0.2 (stops w.p. 0.2);
    # 2 is the target; 3 → 3 forever, cannot reach 2.
    P = np.zeros((4, 4))
    P[0, 1] = 0.5
    P[1, 2], P[1, 0] = 0.6, 0.2
    P[2, 2] = 1.0
    P[3, 3] = 1.0
    return P


def test_chain_with_stopping_rows() -> None:
    # h0 = 0.5 h1, h1 = 0.6 + 0.2 h0  ⇒  h1 = 0.6/0.9 = 2/3, h0 = 1/3; h3 = 0
    h = hitting_probability(stopping_chain(), 2)
    np.testing.assert_allclose(h, [1 / 3, 2 / 3, 1.0, 0.0], rtol=0, atol=1e-12)


def test_finite_horizon_by_hand() -> None:
    P = stopping_chain()
    # H = 0: only the target itself
    np.testing.assert_array_equal(hitting_probability(P, 2, horizon=0), [0, 0, 1, 0])
    # H = 1: from 1 directly (0.6); from 0 the target is 2 steps away
    np.testing.assert_allclose(hitting_probability(P, 2, horizon=1), [0, 0.6, 1, 0])
    # H = 2: paths 0→1→2 (0.5·0.6); 1→2 (0.6), 1→0→? needs 3 steps
    np.testing.assert_allclose(hitting_probability(P, 2, horizon=2), [0.3, 0.6, 1, 0])
    # H = 3: adds 1→0→1→2 (0.2·0.5·0.6 = 0.06); from 0 no new path of length 3
    np.testing.assert_allclose(hitting_probability(P, 2, horizon=3), [0.3, 0.66, 1, 0])
    # H = 4: adds 0→1→0→1→2 (0.5·0.2·0.5·0.6 = 0.03)
    np.testing.assert_allclose(hitting_probability(P, 2, horizon=4), [0.33, 0.66, 1, 0])
    # long horizons converge to the unbounded answer
    np.testing.assert_allclose(
        hitting_probability(P, 2, horizon=200), [1 / 3, 2 / 3, 1, 0], rtol=0, atol=1e-12
    )


def test_hitting_is_the_minimal_solution_on_random_chains() -> None:
    # a certificate: h = 1 on targets, h = P h elsewhere, and h = 0 exactly where no path
    # leads to a target (found here by a dense transitive closure)
    rng = np.random.default_rng(11)
    S = 60
    P = rng.random((S, S)) * (rng.random((S, S)) < 0.05)
    P /= np.maximum(P.sum(axis=1, keepdims=True), 1e-300) / rng.uniform(0.7, 1.0, (S, 1))
    targets = np.array([3, 17])
    h = hitting_probability(sp.csr_array(P), targets)
    reach = np.zeros(S, dtype=bool)
    reach[targets] = True
    adj = P > 0
    for _ in range(S):
        reach = reach | (adj[:, reach].any(axis=1))
    others = np.setdiff1d(np.arange(S), targets)
    np.testing.assert_allclose(h[targets], 1.0)
    np.testing.assert_allclose(h[others], (P @ h)[others], rtol=0, atol=1e-12)
    assert (h[~reach] == 0).all()
    assert (h[reach] > 0).all()


def test_expected_visits_closed_forms() -> None:
    # 0 → 1 surely, 1 → 1 w.p. 0.5 (stops otherwise): from 0, one visit to 0 and
    # Σ_t γ^t 0.5^{t−1} (t ≥ 1) = γ/(1 − 0.5γ) to 1
    P = np.array([[0.0, 1.0], [0.0, 0.5]])
    np.testing.assert_allclose(expected_visits(P, 0), [1.0, 2.0])
    np.testing.assert_allclose(expected_visits(P, 0, gamma=0.9), [1.0, 0.9 / 0.55])
    np.testing.assert_allclose(expected_visits(P, 0, horizon=2), [1.0, 1.5])
    np.testing.assert_allclose(expected_visits(P, np.array([0.5, 0.5])), [0.5, 2.0])
    with pytest.raises(ValueError, match="reaches state 0, from which no path stops"):
        expected_visits(np.array([[0.0, 1.0], [0.0, 1.0]]), 0)


def test_validation_errors() -> None:
    P = stopping_chain()
    with pytest.raises(ValueError, match=r"square S×S matrix, got shape \(2, 3\)"):
        hitting_probability(np.zeros((2, 3)), 0)
    with pytest.raises(ValueError, match=r"2-D S×S matrix, got shape \(4,\)"):
        hitting_probability(np.zeros(4), 0)
    with pytest.raises(ValueError, match=r"row 0 sums to 1\.5, expected at most 1"):
        hitting_probability(np.array([[1.0, 0.5], [0.0, 1.0]]), 1)
    with pytest.raises(ValueError, match="non-negative"):
        hitting_probability(np.array([[-0.5, 0.5], [0.0, 1.0]]), 1)
    with pytest.raises(ValueError, match=r"targets must be states in \[0, 4\), got 4"):
        hitting_probability(P, [1, 4])
    with pytest.raises(ValueError, match="targets must be a state index"):
        hitting_probability(P, [1.0])
    with pytest.raises(ValueError, match="horizon must be None or an integer >= 0, got -1"):
        hitting_probability(P, 2, horizon=-1)
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\]"):
        expected_visits(P, 0, gamma=1.5)
    with pytest.raises(ValueError, match="start must be a state"):
        expected_visits(P, 7)
