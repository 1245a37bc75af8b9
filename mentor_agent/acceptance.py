"""Alg. 2: does a selfish mentor accept payment p to pass the observer's cell?

"Add p to R(s)" must pay once, or the re-planned mentor would loop on s forever, so the
mentor plans on a two-phase MDP (docs/DESIGN.md §2): phase 0 is "not yet passed the target
cell", phase 1 the original MDP. A phase-0 state on a target cell earns R(s) + p and
moves on as phase 1 does, so the payment is collected exactly once. The mentor then
either simulates N rollouts of that policy from its state s_m and accepts if at least a
fraction ε reach the target (the paper's Alg. 2), or computes the exact probability of
the same event within the game's remaining steps (a deterministic alternative).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp

from mdp.chain import hitting_probability
from mdp.model import BoolArray, FloatArray, IntArray, Transitions
from mdp.solve import solve_policy_iteration


@dataclass(frozen=True, slots=True)
class TwoPhase:
    """The two-phase MDP of one offer: states ``phase * S + s``."""

    T: Transitions
    R: FloatArray
    targets: IntArray  # phase-0 states on the target cell(s): where p is earned

    @property
    def n_states(self) -> int:
        return int(self.R.shape[0])


def two_phase_mdp(T: Transitions, R: FloatArray, target: BoolArray, price: float) -> TwoPhase:
    """Build the two-phase MDP for paying ``price`` once on entering a ``target`` state.

    Rows of phase-0 non-target states lead to phase 0 (or to the phase-0 copy of a target
    they reach); rows of phase-0 target states are the phase-1 rows (the payment is taken,
    the mentor continues with its own MDP); phase 1 is T itself.
    """
    S = T.shape[1]
    A = T.shape[0] // S
    target = np.asarray(target, dtype=bool)
    if target.shape != (S,):
        raise ValueError(f"target must have shape ({S},), got {target.shape}")
    blocks = []
    for a in range(A):
        Ta = sp.csr_array(T[a * S : (a + 1) * S, :])
        # phase 0 → phase 0: all successors (targets included: their phase-0 copy pays)
        top_left = sp.csr_array(sp.diags_array((~target).astype(np.float64)) @ Ta)
        # a phase-0 target state moves on as phase 1 does
        top_right = sp.csr_array(sp.diags_array(target.astype(np.float64)) @ Ta)
        blocks.append(sp.block_array([[top_left, top_right], [None, Ta]], format="csr"))
    T2 = sp.csr_array(sp.vstack(blocks, format="csr"))
    R2 = np.concatenate([R + price * target, R]).astype(np.float64)
    return TwoPhase(T2, R2, np.flatnonzero(target).astype(np.int64))


@dataclass(frozen=True, slots=True)
class Decision:
    """The mentor's answer with its evidence."""

    accept: bool
    reach: float  # fraction of rollouts (or exact probability) that pass the target
    policy: IntArray  # the two-phase policy, executed on acceptance
    mdp: TwoPhase
    value: float  # V of the two-phase MDP at s_m: what accepting is worth, payment included


def decide(
    T: Transitions,
    R: FloatArray,
    gamma: float,
    target: BoolArray,
    price: float,
    s_m: int,
    *,
    horizon: int,
    mode: Literal["rollouts", "exact"],
    fraction: float,
    n_rollouts: int,
    rng: np.random.Generator,
    policy0: IntArray | None = None,
) -> Decision:
    """Alg. 2: re-plan with the payment and accept if the target is reached often enough."""
    tp = two_phase_mdp(T, R, target, price)
    p0 = None if policy0 is None else np.concatenate([policy0, policy0])
    policy, V = solve_policy_iteration(tp.T, tp.R, gamma, policy0=p0)
    if mode == "exact":
        chain = sp.csr_array(tp.T[policy * tp.n_states + np.arange(tp.n_states), :])
        reach = float(hitting_probability(chain, tp.targets, horizon=horizon)[s_m])
    else:
        reach = rollout_reach(tp, policy, s_m, horizon, n_rollouts, rng)
    return Decision(reach >= fraction, reach, policy, tp, float(V[s_m]))


def rollout_reach(
    tp: TwoPhase,
    policy: IntArray,
    s_m: int,
    horizon: int,
    n: int,
    rng: np.random.Generator,
) -> float:
    """Fraction of n simulated runs of ``policy`` from phase-0 ``s_m`` passing a target.

    All runs advance together (vectorised); each step draws one uniform per live run. A
    row's missing mass (a substochastic model) ends a run, as it does in the exact mode.
    """
    S2 = tp.n_states
    is_target = np.zeros(S2, dtype=bool)
    is_target[tp.targets] = True
    if is_target[s_m]:
        return 1.0
    rows = policy * S2 + np.arange(S2)
    chain = sp.csr_array(tp.T[rows, :])
    succ, cum = _padded(chain)
    x = np.full(n, s_m, dtype=np.int64)
    live = np.ones(n, dtype=bool)
    hit = np.zeros(n, dtype=bool)
    for _ in range(horizon):
        idx = np.flatnonzero(live)
        if idx.size == 0:
            break
        u = rng.random(idx.size)
        c = cum[x[idx]]
        k = (u[:, None] > c).sum(axis=1)
        nxt = succ[x[idx], np.minimum(k, succ.shape[1] - 1)]
        # an ended (terminal) state, or a draw in a row's missing mass: the run stops
        # there, as the exact mode's substochastic rows stop it
        dead = u >= c[:, -1]
        nxt = np.where(dead, x[idx], nxt)
        x[idx] = nxt
        got = is_target[nxt] & ~dead
        hit[idx[got]] = True
        live[idx[got | dead]] = False
    return float(hit.mean())


def _padded(chain: Transitions) -> tuple[IntArray, FloatArray]:
    """Successors and cumulative probabilities of each row, padded to the widest row."""
    n = chain.shape[0]
    lengths = np.diff(chain.indptr)
    width = max(1, int(lengths.max(initial=1)))
    succ = np.zeros((n, width), dtype=np.int64)
    cum = np.zeros((n, width))
    for r in range(n):
        lo, hi = chain.indptr[r], chain.indptr[r + 1]
        k = hi - lo
        if k:
            succ[r, :k] = chain.indices[lo:hi]
            succ[r, k:] = chain.indices[hi - 1]
            cs = np.cumsum(chain.data[lo:hi])
            cum[r, :k] = cs
            cum[r, k:] = cs[-1]
    return succ, cum
