"""Implicit imitation: the mentor chain, KL action inference, the augmented backup (Eq. 2)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mdp.dirichlet import SparseDirichlet
from mdp.domain import load_domain
from mdp.model import stack
from mdp.solve import solve_policy_iteration
from observer_agent.imitation import (
    MentorChain,
    augmented_policy_iteration,
    infer_actions,
    kl_divergences,
    random_action_chain,
)
from world_server.game import _RoleDynamics
from world_server.join import public_model


def test_chain_is_the_ml_estimate_of_observed_cell_moves() -> None:
    d = load_domain("open10")
    m = public_model(d, "observer", gamma=0.95, max_steps=150)
    chain = MentorChain(m)
    chain.observe([0, 1, 2, 1, 2, 12])  # 0→1, 1→2 (twice), 2→1, 2→12
    P = chain.chain().toarray()
    assert P[0, 1] == 1.0
    assert P[1, 2] == 1.0
    assert P[2, 1] == pytest.approx(0.5) and P[2, 12] == pytest.approx(0.5)
    assert list(np.flatnonzero(chain.seen())) == [0, 1, 2]


def test_chain_prior_is_the_dirichlet_posterior_mean_over_the_base_chain() -> None:
    d = load_domain("open10")
    m = public_model(d, "observer", gamma=0.95, max_steps=150)
    S = m.n_states
    chain = MentorChain(m)
    chain.observe([0, 1, 2, 1, 2, 12])  # 0→1 once, 1→2 twice, 2→1 and 2→12 once each
    base = sp.lil_array((S, S))
    base[0, 0], base[0, 10] = 0.5, 0.5  # Q(·|0)
    base[1, 2] = 1.0  # Q(·|1) agrees with the mentor
    base[2, 3] = 1.0
    base[5, 6] = 1.0  # a state the mentor was never seen leaving
    P = chain.chain(2.0, sp.csr_array(base)).toarray()
    # (counts + 2·Q) / (n + 2), by hand
    assert P[0, 1] == pytest.approx(1 / 3) and P[0, 0] == pytest.approx(1 / 3)
    assert P[0, 10] == pytest.approx(1 / 3)
    assert P[1, 2] == pytest.approx(1.0)
    assert P[2, 1] == pytest.approx(0.25) and P[2, 12] == pytest.approx(0.25)
    assert P[2, 3] == pytest.approx(0.5)
    assert not P[5].any()  # unseen rows stay empty: follow does not exist there
    assert np.array_equal(chain.chain(0.0, sp.csr_array(base)).toarray(), chain.chain().toarray())
    with pytest.raises(ValueError, match="prior must be >= 0"):
        chain.chain(-1.0, sp.csr_array(base))
    with pytest.raises(ValueError, match="needs a base chain of shape"):
        chain.chain(1.0)


def test_random_action_chain_averages_the_action_rows() -> None:
    # 2 actions, 2 states: a0 stays, a1 swaps; state 1 is terminal under a1 (empty row)
    tau = sp.csr_array(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [0.0, 0.0]]))
    Q = random_action_chain(tau).toarray()
    assert np.allclose(Q, [[0.5, 0.5], [0.0, 0.5]])


def test_chain_lifts_flag_bits_into_the_observer_space() -> None:
    d = load_domain("flags")
    m = public_model(d, "white", gamma=0.95, max_steps=150)
    white_flag = int(np.flatnonzero(m.cell_bit)[0])  # a cell holding one of white's flags
    bit = int(m.cell_bit[white_flag])
    neighbours = [c for c in range(m.n_cells)
                  if abs(m.cells[c] - m.cells[white_flag]).sum() == 1]  # fmt: skip
    c0 = neighbours[0]
    chain = MentorChain(m)
    chain.observe([c0, white_flag])  # a mentor (any role) steps onto white's flag cell
    C = chain.counts()
    n = m.n_cells
    # from (c0, no flags) the observer would hold that flag; from (c0, bit) it keeps it
    assert C[c0, bit * n + white_flag] == 1.0
    assert C[bit * n + c0, bit * n + white_flag] == 1.0


def _mentor_histories(domain_name: str, n: int, seed: int) -> tuple[list[list[int]], np.ndarray]:
    d = load_domain(domain_name)
    mdp = d.mdp("mentor")
    pi, _ = solve_policy_iteration(mdp.T, mdp.R, 0.95)
    dyn = _RoleDynamics.build(d, "mentor", "")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = dyn.sample_start(rng)
        h = [s]
        for _t in range(150):
            if mdp.terminal[s]:
                break
            s = dyn.sample_next(s, int(pi[s]), rng)
            h.append(s)
        out.append(h)
    return out, pi


@pytest.mark.parametrize("domain_name", ["maze12", "maze16"])
def test_kl_recovers_the_mentors_actions_from_states_alone(domain_name: str) -> None:
    histories, pi = _mentor_histories(domain_name, 50, seed=3)
    d = load_domain(domain_name)
    m = public_model(d, "observer", gamma=0.95, max_steps=150)
    chain = MentorChain(m)
    for h in histories:
        chain.observe(h)
    seen = chain.seen()
    # the observer's own model: counts from its own random exploration (30 tries per (s, a))
    counts = SparseDirichlet(m.support, prior=0.1)
    rng = np.random.default_rng(7)
    dyn = _RoleDynamics.build(d, "observer", "")
    S, A = m.n_states, m.n_actions
    for s in range(S):
        if m.terminal[s]:
            continue
        for a in range(A):
            nxt = [dyn.sample_next(s, a, rng) for _ in range(30)]
            counts.observe_many(np.full(30, s), np.full(30, a), np.array(nxt))
    inferred = infer_actions(chain.chain(), counts.mean(), seen)
    visited = np.flatnonzero(seen)
    agree = np.mean(inferred[visited] == pi[visited])
    assert visited.size >= 10
    assert agree >= 0.9, f"{agree:.2%} of {visited.size} visited states"
    assert np.all(inferred[~seen] == -1)


def test_augmented_backup_matches_eq2_by_value_iteration() -> None:
    """A 4-state chain where only the mentor's transitions reveal the way to the goal.

    States 0..3, goal 3 (terminal, R=1), step −0.05. The observer's model says both its
    actions keep it in place or move it back; the mentor was seen going 0→1→2→3. Eq. 2's
    fixed point, computed here by plain value iteration on the max of both backups,
    must equal the augmented policy iteration's V, and follow must be chosen on 0..2.
    """
    S, g = 4, 0.9
    R = np.array([-0.05, -0.05, -0.05, 1.0])
    P = np.zeros((2, S, S))
    for s in range(3):
        P[0, s, s] = 1.0
        P[1, s, max(s - 1, 0)] = 1.0
    tau_hat = stack(P)
    Pm = np.zeros((S, S))
    Pm[0, 1] = Pm[1, 2] = Pm[2, 3] = 1.0
    seen = np.array([True, True, True, False])
    pol, V = augmented_policy_iteration(tau_hat, sp.csr_array(Pm), seen, R, g)
    ref = np.zeros(S)
    for _ in range(2000):
        own = np.max([P[a] @ ref for a in range(2)], axis=0)
        mentor = np.where(seen, Pm @ ref, -np.inf)
        ref = R + g * np.where(np.arange(S) == 3, 0.0, np.maximum(own, mentor))
    assert pytest.approx(ref, abs=1e-9) == V
    assert list(pol[:3]) == [2, 2, 2]  # action index A = follow-mentor


def test_follow_is_never_chosen_where_the_mentor_was_not_seen() -> None:
    S, g = 3, 0.9
    R = np.array([0.0, 0.0, 1.0])
    P = np.zeros((2, S, S))
    P[0, 0, 1] = P[0, 1, 2] = 1.0
    P[1, 0, 0] = P[1, 1, 1] = 1.0
    Pm = sp.csr_array((S, S))
    pol, V = augmented_policy_iteration(stack(P), Pm, np.zeros(S, dtype=bool), R, g)
    assert list(pol[:2]) == [0, 0]
    assert V[0] == pytest.approx(g**2)


def test_kl_of_a_mentor_never_seen_to_move_is_zero() -> None:
    """No stored transition: every row is one the mentor never left (all zero), not a
    crash (scipy indexes an empty selection as a sparse array)."""
    tau = sp.csr_array(np.tile(np.eye(3), (2, 1)))
    assert (kl_divergences(sp.csr_array((3, 3)), tau) == np.zeros((2, 3))).all()
