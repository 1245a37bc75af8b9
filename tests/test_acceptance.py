"""Alg. 2 on a hand-built corridor: the mentor accepts exactly when p covers its detour.

Corridor of five cells 0..4, deterministic moves (W, E, stay), step reward −0.1, a
terminal at cell 4 worth 1. The mentor stands at cell 2; the observer's cell is 0.
Without payment the mentor walks east: V = R2 + γR3 + γ²R4. With the detour it walks
2→1→0→1→2→3→4 and earns p on entering 0 at t = 2, so it prefers the detour iff
γ²p > V − V_detour(p=0). The threshold is computed here by hand from those sums.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mdp.model import stack
from mdp.solve import solve_policy_iteration
from mentor_agent.acceptance import decide, two_phase_mdp

GAMMA = 0.9
STEP, GOAL = -0.1, 1.0
R = np.array([STEP, STEP, STEP, STEP, GOAL])
WEST, EAST, STAY = 0, 1, 2


def corridor() -> sp.csr_array:
    S = 5
    P = np.zeros((3, S, S))
    for s in range(S - 1):  # cell 4 is terminal: empty rows
        P[WEST, s, max(s - 1, 0)] = 1.0
        P[EAST, s, s + 1] = 1.0
        P[STAY, s, s] = 1.0
    return stack(P)


def threshold() -> float:
    g = GAMMA
    v_straight = R[2] + g * R[3] + g**2 * R[4]
    v_detour0 = (R[2] + g * R[1] + g**2 * R[0] + g**3 * R[1] + g**4 * R[2]
                 + g**5 * R[3] + g**6 * R[4])  # fmt: skip
    return float((v_straight - v_detour0) / g**2)


TARGET = np.array([True, False, False, False, False])


@pytest.mark.parametrize("mode", ["rollouts", "exact"])
@pytest.mark.parametrize(
    ("offset", "accept"), [(-1e-6, False), (1e-6, True), (-0.1, False), (0.5, True)]
)
def test_accepts_exactly_above_the_detour_cost(mode: str, offset: float, accept: bool) -> None:
    p = threshold() + offset
    d = decide(corridor(), R, GAMMA, TARGET, p, 2, horizon=150, mode=mode,  # type: ignore[arg-type]
               fraction=0.5, n_rollouts=50, rng=np.random.default_rng(0))  # fmt: skip
    assert d.accept is accept
    assert d.reach == (1.0 if accept else 0.0)


def test_threshold_value_by_hand() -> None:
    # straight: -0.1 - 0.09 + 0.81 = 0.62; detour(0): -0.1 -0.09 -0.081 -0.0729 -0.06561
    # -0.059049 + 0.531441 = 0.0627; threshold = (0.62 - 0.0627...)/0.81
    assert threshold() == pytest.approx((0.62 - 0.062882) / 0.81, abs=1e-6)


def test_payment_is_earned_once() -> None:
    """With a huge p the plan visits 0 once and then finishes like the original policy."""
    T = corridor()
    tp = two_phase_mdp(T, R, TARGET, price=100.0)
    pol, V = solve_policy_iteration(tp.T, tp.R, GAMMA)
    S = 5
    base, _ = solve_policy_iteration(T, R, GAMMA)
    assert list(pol[1:4]) == [WEST, WEST, WEST]  # phase 0: head for the target
    assert list(pol[S : S + 4]) == list(base[:4]) == [EAST] * 4  # phase 1: the original MDP
    # the value at phase-0 cell 2 counts p once: V = straight-from-0 value + γ²·100
    g = GAMMA
    v_from0 = sum(g**k * R[c] for k, c in enumerate([0, 1, 2, 3, 4]))
    assert V[2] == pytest.approx(R[2] + g * R[1] + g**2 * (100.0 + v_from0), abs=1e-9)


def test_start_on_target_always_accepts() -> None:
    d = decide(corridor(), R, GAMMA, TARGET, 1e-9, 0, horizon=150, mode="rollouts", fraction=1.0,
               n_rollouts=10, rng=np.random.default_rng(0))  # fmt: skip
    assert d.accept and d.reach == 1.0


def test_horizon_limits_reach() -> None:
    """A target five steps away cannot be reached within four steps."""
    T = corridor()
    target = np.array([False, False, False, False, True])
    for mode in ("rollouts", "exact"):
        d = decide(T, R, GAMMA, target, 1.0, 0, horizon=3, mode=mode,  # type: ignore[arg-type]
                   fraction=0.5, n_rollouts=20, rng=np.random.default_rng(1))  # fmt: skip
        assert d.reach == 0.0
        d = decide(T, R, GAMMA, target, 1.0, 0, horizon=4, mode=mode,  # type: ignore[arg-type]
                   fraction=0.5, n_rollouts=20, rng=np.random.default_rng(1))  # fmt: skip
        assert d.reach == 1.0


def test_stochastic_rollouts_agree_with_exact_probability() -> None:
    """A slippery corridor: the rollout fraction estimates the exact hitting probability."""
    S = 5
    P = np.zeros((3, S, S))
    for s in range(S - 1):
        for a, dest in ((WEST, max(s - 1, 0)), (EAST, s + 1), (STAY, s)):
            P[a, s, dest] += 0.7
            P[a, s, s] += 0.3
    T = stack(P)
    exact = decide(T, R, GAMMA, TARGET, 2.0, 2, horizon=3, mode="exact", fraction=0.5,
                   n_rollouts=1, rng=np.random.default_rng(0))  # fmt: skip
    mc = decide(T, R, GAMMA, TARGET, 2.0, 2, horizon=3, mode="rollouts", fraction=0.5,
                n_rollouts=20000, rng=np.random.default_rng(0))  # fmt: skip
    assert 0.0 < exact.reach < 1.0
    sd = np.sqrt(exact.reach * (1 - exact.reach) / 20000)
    assert abs(mc.reach - exact.reach) < 5 * sd


def test_rollouts_stop_in_a_rows_missing_mass_as_the_exact_mode_does() -> None:
    """A substochastic model (0 -> 1 with probability 0.5, the rest leaks; 1 -> target):
    the exact reach is 0.5 by hand; rollouts renormalising the row said 1."""
    T = sp.csr_array(np.array([[0, 0.5, 0], [0, 0, 1.0], [0, 0, 1.0]]))
    target = np.array([False, False, True])
    exact = decide(T, np.zeros(3), 0.9, target, 1.0, 0, horizon=10, mode="exact",
                   fraction=0.75, n_rollouts=1, rng=np.random.default_rng(0))  # fmt: skip
    mc = decide(T, np.zeros(3), 0.9, target, 1.0, 0, horizon=10, mode="rollouts",
                fraction=0.75, n_rollouts=4000, rng=np.random.default_rng(0))  # fmt: skip
    assert exact.reach == pytest.approx(0.5)
    assert abs(mc.reach - 0.5) < 5 * np.sqrt(0.25 / 4000), mc.reach
    assert (exact.accept, mc.accept) == (False, False)
