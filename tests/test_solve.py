"""mdp.solve against brute force, closed forms and Bellman certificates.

The reference for small MDPs enumerates every deterministic policy and evaluates each by
a dense ``numpy.linalg.solve``; the elementwise maximum is V* (some deterministic policy
is optimal in every state at once).
"""

from __future__ import annotations

import itertools
from typing import Any
from unittest.mock import patch

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import mdp.solve as solve_module
from mdp.domain import open_grid
from mdp.model import FloatArray, IntArray, RowBlock, stack, unstack
from mdp.solve import (
    evaluate_many,
    evaluate_rows,
    greedy,
    policy_evaluation,
    policy_iteration,
    q_values,
    run_policy_iteration,
    solve_policy_iteration,
    solve_value_iteration,
    value_iteration,
)

# ---------------------------------------------------------------------------- references


def dense_value(P: FloatArray, R: FloatArray, gamma: float, pi: IntArray) -> FloatArray:
    """V_π by numpy: P (A, S, S) dense, R (S,) or (S, A)."""
    S = P.shape[1]
    s = np.arange(S)
    Ppi = P[pi, s, :]
    Rpi = R if R.ndim == 1 else R[s, pi]
    V = np.asarray(np.linalg.solve(np.eye(S) - gamma * Ppi, Rpi), dtype=np.float64)
    return V


def brute_optimum(P: FloatArray, R: FloatArray, gamma: float) -> FloatArray:
    A, S = P.shape[0], P.shape[1]
    best = np.full(S, -np.inf)
    for pi in itertools.product(range(A), repeat=S):
        best = np.maximum(best, dense_value(P, R, gamma, np.array(pi)))
    return best


def random_mdp(
    rng: np.random.Generator, S: int, A: int, *, terminal_frac: float, sa_reward: bool
) -> tuple[FloatArray, FloatArray]:
    """Dense P (A, S, S) with sparse-ish stochastic rows, some terminal states, and R."""
    P = rng.random((A, S, S)) * (rng.random((A, S, S)) < 0.6)
    for a, s in itertools.product(range(A), range(S)):
        if P[a, s].sum() == 0.0:
            P[a, s, rng.integers(S)] = 1.0
    P /= P.sum(axis=2, keepdims=True)
    terminal = rng.random(S) < terminal_frac
    P[:, terminal, :] = 0.0
    if rng.random() < 0.3 and A > 1:  # duplicate actions: exact ties
        P[A - 1] = P[0]
    shape = (S, A) if sa_reward else (S,)
    # small integer rewards make ties common; continuous ones make them rare
    R = (
        rng.integers(-2, 3, size=shape).astype(float)
        if rng.random() < 0.5
        else rng.normal(size=shape)
    )
    return P, R


def as_input(P: FloatArray, form: str) -> Any:
    if form == "3d":
        return P
    if form == "dense_list":
        return [P[a] for a in range(P.shape[0])]
    if form == "csr_matrix":
        return [sp.csr_matrix(P[a]) for a in range(P.shape[0])]
    return [sp.csc_array(P[a]) for a in range(P.shape[0])]


mdps = st.tuples(
    st.integers(1, 5),  # S
    st.integers(1, 3),  # A
    st.integers(0, 2**32 - 1),  # seed
    st.floats(0.0, 0.99),  # gamma
    st.sampled_from([0.0, 0.25, 0.5]),  # fraction of terminal states
    st.booleans(),  # R on (s, a)?
    st.sampled_from(["3d", "dense_list", "csr_matrix", "csc_array"]),
)


@settings(max_examples=300, deadline=None)
@given(mdps)
def test_policy_iteration_matches_brute_force(
    case: tuple[int, int, int, float, float, bool, str],
) -> None:
    S, A, seed, gamma, frac, sa, form = case
    P, R = random_mdp(np.random.default_rng(seed), S, A, terminal_frac=frac, sa_reward=sa)
    V_star = brute_optimum(P, R, gamma)
    pi, V = policy_iteration(as_input(P, form), R, gamma)
    assert pi.dtype == np.int64 and pi.shape == (S,)
    assert V.dtype == np.float64 and V.shape == (S,)
    assert np.all((pi >= 0) & (pi < A))
    np.testing.assert_allclose(V, V_star, rtol=0, atol=1e-8)
    # V is the exact value of the returned policy, and that policy is optimal
    np.testing.assert_allclose(dense_value(P, R, gamma, pi), V_star, rtol=0, atol=1e-8)
    np.testing.assert_allclose(V, dense_value(P, R, gamma, pi), rtol=0, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(mdps)
def test_value_iteration_within_its_tolerance(
    case: tuple[int, int, int, float, float, bool, str],
) -> None:
    S, A, seed, gamma, frac, sa, form = case
    P, R = random_mdp(np.random.default_rng(seed), S, A, terminal_frac=frac, sa_reward=sa)
    V_star = brute_optimum(P, R, gamma)
    eps = 1e-6
    pi, V = value_iteration(as_input(P, form), R, gamma, epsilon=eps)
    # documented: ‖V − V*‖ < ε/2 and the greedy policy is ε-optimal
    assert np.abs(V - V_star).max() < eps / 2
    assert (dense_value(P, R, gamma, pi) >= V_star - eps).all()


@settings(max_examples=60, deadline=None)
@given(mdps)
def test_policy0_warm_start_reaches_the_same_optimum(
    case: tuple[int, int, int, float, float, bool, str],
) -> None:
    S, A, seed, gamma, frac, sa, form = case
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A, terminal_frac=frac, sa_reward=sa)
    pi0 = rng.integers(A, size=S)
    _, V = policy_iteration(as_input(P, form), R, gamma, policy0=pi0)
    np.testing.assert_allclose(V, brute_optimum(P, R, gamma), rtol=0, atol=1e-8)


# ---------------------------------------------------------------------------- closed forms


def two_state_chain() -> list[FloatArray]:
    stay = np.eye(2)
    switch = np.array([[0.0, 1.0], [1.0, 0.0]])
    return [stay, switch]


def test_two_state_chain_by_hand() -> None:
    # R = (0, 1), γ = 0.9: stay in 1 forever, V1 = 1/(1−γ) = 10; from 0 switch: V0 = γ·10
    pi, V = policy_iteration(two_state_chain(), np.array([0.0, 1.0]), 0.9)
    np.testing.assert_array_equal(pi, [1, 0])
    np.testing.assert_allclose(V, [9.0, 10.0], rtol=0, atol=1e-12)
    piv, Vv = value_iteration(two_state_chain(), np.array([0.0, 1.0]), 0.9, epsilon=1e-9)
    np.testing.assert_array_equal(piv, [1, 0])
    np.testing.assert_allclose(Vv, [9.0, 10.0], rtol=0, atol=1e-9)


def test_two_state_chain_with_state_action_rewards() -> None:
    # R[s, a]: switching from 0 costs 0.5, staying in 1 pays 1; V1 = 10, V0 = −0.5 + 0.9·10
    R = np.array([[0.0, -0.5], [1.0, 0.0]])
    pi, V = policy_iteration(two_state_chain(), R, 0.9)
    np.testing.assert_array_equal(pi, [1, 0])
    np.testing.assert_allclose(V, [8.5, 10.0], rtol=0, atol=1e-12)
    # with a switching cost above γ·10 − 0 staying in 0 forever (V0 = 0) wins
    R2 = np.array([[0.0, -9.5], [1.0, 0.0]])
    pi2, V2 = policy_iteration(two_state_chain(), R2, 0.9)
    np.testing.assert_array_equal(pi2, [0, 0])
    np.testing.assert_allclose(V2, [0.0, 10.0], rtol=0, atol=1e-12)


def test_three_state_risky_versus_safe_with_a_terminal_state() -> None:
    # state 2 is terminal (R=1); R0 = R1 = −0.1; from 0, action 0 ("risky") reaches 2 w.p.
    # 0.5 else stays, action 1 ("safe") goes to 1; both actions of 1 go to 2.
    # V1 = −0.1 + 0.9 = 0.8; risky: V0 = −0.1 + 0.9(0.5 + 0.5 V0) = 0.35/0.55 = 7/11;
    # safe: V0 = −0.1 + 0.9·0.8 = 0.62 < 7/11.
    risky = np.array([[0.5, 0.0, 0.5], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    safe = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    R = np.array([-0.1, -0.1, 1.0])
    pi, V = policy_iteration([risky, safe], R, 0.9)
    np.testing.assert_allclose(V, [7 / 11, 0.8, 1.0], rtol=0, atol=1e-12)
    # state 0 strictly prefers risky; states 1 and 2 tie exactly: lowest action index
    np.testing.assert_array_equal(pi, [0, 0, 0])
    # γ = 0.5: risky V0 = (−0.1 + 0.25)/0.75 = 0.2, safe V0 = −0.1 + 0.5·0.4 = 0.1
    pi5, V5 = policy_iteration([risky, safe], R, 0.5)
    np.testing.assert_allclose(V5, [0.2, 0.4, 1.0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(pi5, [0, 0, 0])
    # a warm start wins ties (states 1, 2) but not where it is strictly worse (state 0)
    pi0, V0 = policy_iteration([risky, safe], R, 0.9, policy0=[1, 1, 1])
    np.testing.assert_array_equal(pi0, [0, 1, 1])
    np.testing.assert_allclose(V0, [7 / 11, 0.8, 1.0], rtol=0, atol=1e-12)


def test_gamma_zero_is_the_immediate_reward() -> None:
    R = np.array([[1.0, 3.0], [2.0, -1.0], [0.5, 0.5]])  # (S, A)
    P = np.full((2, 3, 3), 1 / 3)
    pi, V = policy_iteration(P, R, 0.0)
    np.testing.assert_array_equal(pi, [1, 0, 0])
    np.testing.assert_allclose(V, [3.0, 2.0, 0.5])


def test_q_values_and_greedy_by_hand() -> None:
    T = stack(two_state_chain())
    V = np.array([9.0, 10.0])
    Q = q_values(T, np.array([0.0, 1.0]), 0.9, V)
    # Q[stay] = R + 0.9 V, Q[switch] = R + 0.9 V[::-1]
    np.testing.assert_allclose(Q, [[8.1, 10.0], [9.0, 9.1]])
    np.testing.assert_array_equal(greedy(T, np.array([0.0, 1.0]), 0.9, V), [1, 0])
    # a tolerance turns near-ties into ties, broken toward action 0
    np.testing.assert_array_equal(greedy(T, np.array([0.0, 1.0]), 0.9, V, tol=1.0), [0, 0])


# ---------------------------------------------------------------------------- evaluation


def random_T(rng: np.random.Generator, S: int, A: int, terminal: np.ndarray) -> sp.csr_array:
    P = rng.random((A, S, S)) * (rng.random((A, S, S)) < 3.0 / S)
    P[:, :, 0] += 1e-3  # no empty row by chance
    P /= P.sum(axis=2, keepdims=True)
    P[:, terminal, :] = 0.0
    return stack(P)


@pytest.mark.parametrize("sa_reward", [False, True])
def test_policy_evaluation_and_evaluate_many_match_numpy(sa_reward: bool) -> None:
    rng = np.random.default_rng(7)
    S, A, K, gamma = 40, 3, 6, 0.93
    terminal = rng.random(S) < 0.1
    models = [random_T(rng, S, A, terminal) for _ in range(K)]
    R = rng.normal(size=(S, A) if sa_reward else S)
    pi = rng.integers(A, size=S)
    expected = []
    for T in models:
        P = np.stack([T[a * S : (a + 1) * S].toarray() for a in range(A)])
        expected.append(dense_value(P, R, gamma, pi))
        np.testing.assert_allclose(
            policy_evaluation(T, R, gamma, pi), expected[-1], rtol=0, atol=1e-10
        )
    got = evaluate_many(models, R, gamma, pi)
    assert got.shape == (K, S)
    np.testing.assert_allclose(got, np.array(expected), rtol=0, atol=1e-10)
    np.testing.assert_allclose(
        got[:, terminal],
        np.broadcast_to(
            (R if R.ndim == 1 else R[np.arange(S), pi])[terminal], (K, int(terminal.sum()))
        ),
    )


def test_evaluate_rows_matches_numpy_and_evaluate_many() -> None:
    rng = np.random.default_rng(8)
    S, A, K, gamma = 30, 3, 4, 0.9
    terminal = rng.random(S) < 0.1
    models = [random_T(rng, S, A, terminal) for _ in range(K)]
    R = rng.normal(size=S)
    pi = rng.integers(A, size=S)
    rows = pi * S + np.arange(S)
    blocks = []
    for T in models:
        P = sp.csr_array(T[rows])
        blocks.append(RowBlock(P.data, P.indices.astype(np.int64), P.indptr.astype(np.int64)))
    got = evaluate_rows(blocks, R, gamma, pi, A)
    expected = [
        dense_value(np.stack([T[a * S : (a + 1) * S].toarray() for a in range(A)]), R, gamma, pi)
        for T in models
    ]
    np.testing.assert_allclose(got, np.array(expected), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(got, evaluate_many(models, R, gamma, pi))
    short = RowBlock(blocks[0].data, blocks[0].indices, blocks[0].indptr[:-1])
    with pytest.raises(ValueError, match=r"blocks\[1\] must be the 30 policy rows"):
        evaluate_rows([blocks[0], short], R, gamma, pi, A)
    with pytest.raises(ValueError, match="at least one policy matrix"):
        evaluate_rows([], R, gamma, pi, A)
    with pytest.raises(ValueError, match=r"policy\[0\] must be an action in \[0, 2\)"):
        evaluate_rows(blocks, R, gamma, np.full(S, 2), 2)


def test_larger_sparse_mdp_satisfies_the_bellman_optimality_equation() -> None:
    # a certificate that needs no enumeration: if max_a Q(V) = V within r, then
    # ‖V − V*‖ ≤ r/(1−γ); and V must be the exact value of the returned policy
    rng = np.random.default_rng(3)
    S, A, gamma = 300, 4, 0.97
    terminal = rng.random(S) < 0.02
    T = random_T(rng, S, A, terminal)
    R = rng.normal(size=S)
    res = run_policy_iteration(T, R, gamma)
    P = np.stack([T[a * S : (a + 1) * S].toarray() for a in range(A)])
    Q = R[None, :] + gamma * np.einsum("ast,t->as", P, res.V)
    assert np.abs(Q.max(axis=0) - res.V).max() * 1 / (1 - gamma) < 1e-9
    np.testing.assert_allclose(res.V, dense_value(P, R, gamma, res.policy), rtol=0, atol=1e-10)
    assert res.n_improvements >= 1
    pi, V = solve_policy_iteration(T, R, gamma, policy0=res.policy)
    np.testing.assert_allclose(V, res.V, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(pi, res.policy)  # an optimal warm start is kept
    _, Vv = solve_value_iteration(T, R, gamma, epsilon=1e-8)
    assert np.abs(Vv - res.V).max() < 0.5e-8


# ---------------------------------------------------------------------------- large-MDP path
# From _LARGE states on, policy iteration rounds its sweeps the fused way and evaluates
# the policy it found by sweeps to their floating-point fixed point instead of a sparse
# LU; the tests move the threshold so that small MDPs take that path too, or large ones
# the classic path.


def polished() -> Any:
    """Every MDP, however small, on the large-MDP path (LU only as its fallback)."""
    return patch.object(solve_module, "_LARGE", 1)


def factored() -> Any:
    """Every MDP on the classic path: unfused sweeps, exact evaluation by sparse LU."""
    return patch.object(solve_module, "_LARGE", 2**62)


def same_up_to_ties(P: FloatArray, R: FloatArray, gamma: float, a: IntArray, b: IntArray) -> None:
    """Policies ``a`` and ``b`` differ only where both actions are optimal (to 1e-9)."""
    S = P.shape[1]
    s = np.arange(S)
    V = brute_optimum(P, R, gamma)
    Rsa = np.broadcast_to(R[:, None], (S, P.shape[0])) if R.ndim == 1 else R
    Q = Rsa.T + gamma * P @ V  # (A, S)
    diff = a != b
    assert (Q[a, s][diff] >= V[diff] - 1e-9).all() and (Q[b, s][diff] >= V[diff] - 1e-9).all()


@settings(max_examples=200, deadline=None)
@given(mdps)
def test_polished_policy_iteration_matches_brute_force_and_the_lu(
    case: tuple[int, int, int, float, float, bool, str],
) -> None:
    S, A, seed, gamma, frac, sa, form = case
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A, terminal_frac=frac, sa_reward=sa)
    pi0 = rng.integers(A, size=S) if rng.random() < 0.5 else None
    V_star = brute_optimum(P, R, gamma)
    with polished():
        pi, V = policy_iteration(as_input(P, form), R, gamma, policy0=pi0)
    with factored():
        pi_lu, V_lu = policy_iteration(as_input(P, form), R, gamma, policy0=pi0)
    np.testing.assert_allclose(V, V_star, rtol=0, atol=1e-8)
    np.testing.assert_allclose(V, dense_value(P, R, gamma, pi), rtol=0, atol=1e-9)
    # the same optimum as the classic path; near-ties may break the other way (the warm
    # start's last bits decide them), exact ones do not
    same_up_to_ties(P, R, gamma, pi, pi_lu)
    np.testing.assert_allclose(V, V_lu, rtol=0, atol=1e-8)


def test_polished_two_state_chain_by_hand() -> None:
    # as test_two_state_chain_by_hand: V1 = 1/(1−γ) = 10, V0 = γ·10 = 9
    with polished():
        pi, V = policy_iteration(two_state_chain(), np.array([0.0, 1.0]), 0.9)
    np.testing.assert_array_equal(pi, [1, 0])
    np.testing.assert_allclose(V, [9.0, 10.0], rtol=0, atol=1e-12)


def test_gridworld_above_the_threshold_polishes_like_the_lu() -> None:
    m = open_grid(40).mdp("observer")  # 1,600 states: the default takes the polish
    assert m.n_states >= solve_module._LARGE
    res = run_policy_iteration(m.T, m.R, 0.95)
    with factored():
        lu = run_policy_iteration(m.T, m.R, 0.95)
    # the far side of an open grid is full of near-ties (the goal's pull there is below
    # the tie tolerance, 1e-12 of max |V|): they may break the other way, each choice
    # optimal to that tolerance (plus the ulps between the two V)
    Q_lu = q_values(m.T, m.R, 0.95, lu.V)
    s = np.arange(m.n_states)
    diff = res.policy != lu.policy
    assert (Q_lu[res.policy, s][diff] >= lu.V[diff] - 1.5e-12).all()
    # so their values agree to that tolerance over 1 − γ
    np.testing.assert_allclose(res.V, lu.V, rtol=0, atol=1.5e-12 / (1 - 0.95))
    # Bellman certificate on the polished values: no action better by the tie tolerance
    Q = q_values(m.T, m.R, 0.95, res.V)
    assert np.abs(Q.max(axis=0) - res.V).max() <= 1e-12


def test_a_policy_that_holds_is_swept_to_the_handover_in_one_go() -> None:
    # 1,200 states, two actions with the same random successor row; action 0 pays 1, action
    # 1 nothing: the greedy policy at V = max R is already optimal (all 0), V = 1/(1 − γ).
    # Improvement 1 picks it, 25 sweeps follow; improvement 2 finds it unchanged, so the
    # sweeps run as far as the handover needs at rate γ; improvement 3 meets the handover.
    # With a fixed 25 sweeps an improvement the warm start would take 1 + ⌈log_γ(handover ×
    # scale / residual) / 25⌉ improvements (12 here).
    S, gamma = 1_200, 0.9
    rng = np.random.default_rng(7)
    succ = rng.integers(S, size=S)
    row = sp.csr_array((np.ones(S), (np.arange(S), succ)), shape=(S, S))
    T = sp.csr_array(sp.vstack([row, row]))
    R = np.zeros((S, 2))
    R[:, 0] = 1.0
    assert S >= solve_module._LARGE
    res = run_policy_iteration(T, R, gamma)
    np.testing.assert_array_equal(res.policy, np.zeros(S, dtype=np.int64))
    np.testing.assert_allclose(res.V, 1.0 / (1.0 - gamma), rtol=1e-14)
    assert res.n_mpi_improvements == 3
    assert res.n_improvements == 1


def test_polish_declines_when_gamma_is_close_to_one() -> None:
    # at γ = 0.999 the sweeps to the fixed point would number ~10⁴: the policy found is
    # evaluated by the LU instead, bit for bit what policy_evaluation returns for it
    m = open_grid(40).mdp("observer")
    pi, V = solve_policy_iteration(m.T, m.R, 0.999)
    np.testing.assert_array_equal(V, policy_evaluation(m.T, m.R, 0.999, pi))


def previous_large_path() -> Any:
    """The large-MDP path before the padded gathers and the 12 sweeps an improvement of
    _HUGE MDPs: 25 sweeps, P_π by scipy's row gather (a padding budget below 0 never pads)."""
    return patch.multiple(solve_module, _SWEEPS_LARGE=25, _MAX_PADDING=-1.0)


def duplicate_actions(T: Any, S: int, A: int) -> list[tuple[int, int, int]]:
    """(s, a, b), a < b, where actions a and b have the very same row of T: exact ties."""
    rows = [T[a * S : (a + 1) * S] for a in range(A)]
    out = []
    for a, b in itertools.combinations(range(A), 2):
        diff = abs(rows[a] - rows[b]).sum(axis=1)
        out += [(int(s), a, b) for s in np.flatnonzero(np.asarray(diff).ravel() == 0.0)]
    return out


@settings(max_examples=12, deadline=None)
@given(
    st.sampled_from([1_200, 2_500, 4_000]),
    st.floats(0.0, 0.2),
    st.integers(0, 2**16),
    st.sampled_from([0.9, 0.95, 0.99]),
)
def test_large_path_agrees_with_its_previous_form_on_gridworlds_with_warps(
    S: int, warps: float, seed: int, gamma: float
) -> None:
    from benchmarks.gridgen import warp_grid

    T, R = warp_grid(S, warp_fraction=warps, seed=seed)
    assert S >= solve_module._LARGE
    with patch.object(solve_module, "_HUGE", 1):  # the 12 sweeps of 100,000 states
        new = run_policy_iteration(T, R, gamma)
    with previous_large_path():
        old = run_policy_iteration(T, R, gamma)
    with patch.multiple(solve_module, _MAX_PADDING=-1.0, _HUGE=1):  # scipy's gather
        unpadded = run_policy_iteration(T, R, gamma)
    # the padded gather changes no bit: only the number of sweeps does
    np.testing.assert_array_equal(unpadded.policy, new.policy)
    np.testing.assert_array_equal(unpadded.V, new.V)
    # the same optimum: values within the tie tolerance over 1 − γ; the policies differ only
    # at near-ties (the warm start's last bits break them), both actions within it of the best
    tol = solve_module._tie_tol(gamma, float(np.abs(old.V).max()))
    np.testing.assert_allclose(new.V, old.V, rtol=0, atol=1.5 * tol / (1 - gamma))
    Q = q_values(T, R, gamma, old.V)
    s = np.arange(S)
    diff = new.policy != old.policy
    best = Q.max(axis=0)
    assert (Q[new.policy, s][diff] >= best[diff] - 1.5 * tol).all()
    assert (Q[old.policy, s][diff] >= best[diff] - 1.5 * tol).all()
    # exact ties (two actions with the same row: corners, cells between warps) go to the
    # lower action on both paths
    for st_, a, b in duplicate_actions(T, S, T.shape[0] // S):
        assert new.policy[st_] != b and old.policy[st_] != b, (st_, a, b)
    # and the Bellman certificate of the new path's values
    Qn = q_values(T, R, gamma, new.V)
    assert np.abs(Qn.max(axis=0) - new.V).max() <= tol


def test_padded_rows_are_scipys_rows_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    P, _ = random_mdp(rng, 30, 3, terminal_frac=0.2, sa_reward=False)
    K = solve_module._CSR.of(sp.csr_array(stack(list(P))))
    padded = solve_module._Padded.of(K)
    assert padded is None  # random rows vary in length: padding them would cost too much
    with patch.object(solve_module, "_MAX_PADDING", 10.0):
        padded = solve_module._Padded.of(K)
    assert padded is not None
    x = rng.normal(size=30)
    rows = rng.integers(0, 90, size=30)
    want = K.rows(rows).matvec(x)
    got = padded.rows(rows)
    np.testing.assert_array_equal(got.matvec(x), want)
    at = np.array([3, 17, 29])  # in place, as after an improvement
    new_rows = rows.copy()
    new_rows[at] = rng.integers(0, 90, size=3)
    padded.update(got, at, new_rows[at])
    np.testing.assert_array_equal(got.matvec(x), K.rows(new_rows).matvec(x))


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 5).flatmap(
        lambda A: st.lists(
            st.lists(st.sampled_from([-1.0, -0.0, 0.0, 0.5, 2.0]), min_size=A, max_size=A),
            min_size=1,
            max_size=12,
        )
    )
)
def test_argmax_over_actions_is_numpys_first_best(columns: list[list[float]]) -> None:
    # small value sets make ties (and signed zeros) common: the lowest best action wins
    Q = np.array(columns).T  # (A, S)
    np.testing.assert_array_equal(solve_module._argmax0(Q), np.argmax(Q, axis=0))


# ---------------------------------------------------------------------------- input forms


def test_sparse_mdp_and_its_T_are_accepted_as_P() -> None:
    m = open_grid(4, 5).mdp("observer")
    expected = policy_iteration(unstack(m.T, m.n_actions), m.R, 0.95)
    for P in (m, m.T, sp.coo_array(m.T)):
        pi, V = policy_iteration(P, m.R, 0.95)
        np.testing.assert_array_equal(pi, expected[0])
        np.testing.assert_array_equal(V, expected[1])
        piv, Vv = value_iteration(P, m.R, 0.95, epsilon=1e-9)
        np.testing.assert_array_equal(piv, expected[0])
        assert np.abs(Vv - expected[1]).max() < 0.5e-9
    with pytest.raises(ValueError, match=r"T must have shape \(A\*S, S\), got \(3, 2\)"):
        policy_iteration(sp.csr_array(np.ones((3, 2)) / 2), np.zeros(2), 0.9)


# ---------------------------------------------------------------------------- validation


def test_validation_errors_name_the_argument() -> None:
    T = stack(two_state_chain())
    R = np.array([0.0, 1.0])
    for g in (1.0, -0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\)"):
            solve_policy_iteration(T, R, g)
    with pytest.raises(ValueError, match="gamma must be a float"):
        solve_policy_iteration(T, R, True)
    with pytest.raises(ValueError, match=r"R must have shape \(2,\) or \(2, 2\), got \(3,\)"):
        solve_policy_iteration(T, np.zeros(3), 0.9)
    with pytest.raises(ValueError, match="R must be finite"):
        solve_policy_iteration(T, np.array([0.0, np.inf]), 0.9)
    with pytest.raises(ValueError, match=r"T must have shape \(A\*S, S\), got \(3, 2\)"):
        solve_policy_iteration(sp.csr_array(np.ones((3, 2)) / 2), R, 0.9)
    with pytest.raises(ValueError, match=r"T must be a scipy\.sparse matrix"):
        solve_policy_iteration(np.eye(2), R, 0.9)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"row for state 1, action 0 sums to 1\.5"):
        solve_policy_iteration(sp.csr_array(np.array([[1, 0], [1, 0.5], [0, 1], [1, 0]])), R, 0.9)
    with pytest.raises(ValueError, match="non-negative"):
        solve_policy_iteration(
            sp.csr_array(np.array([[1.5, -0.5], [1, 0], [0, 1], [1, 0]])), R, 0.9
        )
    with pytest.raises(ValueError, match=r"P\[1\] must be 2×2, got \(3, 3\)"):
        policy_iteration([np.eye(2), np.eye(3)], R, 0.9)
    with pytest.raises(ValueError, match=r"policy0 must have shape \(2,\), got \(3,\)"):
        solve_policy_iteration(T, R, 0.9, policy0=[0, 0, 0])
    with pytest.raises(ValueError, match=r"policy\[1\] must be an action in \[0, 2\), got 2"):
        policy_evaluation(T, R, 0.9, [0, 2])
    with pytest.raises(ValueError, match="policy must hold integer actions"):
        policy_evaluation(T, R, 0.9, [0.0, 1.0])
    with pytest.raises(ValueError, match="max_iter must be an integer >= 1, got 0"):
        solve_policy_iteration(T, R, 0.9, max_iter=0)
    with pytest.raises(ValueError, match="epsilon must be a positive float"):
        solve_value_iteration(T, R, 0.9, epsilon=0.0)
    with pytest.raises(ValueError, match=r"V must have shape \(2,\), got \(1,\)"):
        q_values(T, R, 0.9, [1.0])
    with pytest.raises(ValueError, match="at least one transition model, got 0"):
        evaluate_many([], R, 0.9, [0, 0])
    with pytest.raises(ValueError, match=r"models\[1\] must have shape \(4, 2\), got \(2, 2\)"):
        evaluate_many([T, sp.csr_array(np.eye(2))], R, 0.9, [0, 0])
    with pytest.raises(RuntimeError, match="value iteration did not reach"):
        solve_value_iteration(T, R, 0.9, max_iter=3)
