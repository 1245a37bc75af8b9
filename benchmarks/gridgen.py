"""Gridworlds of any size, built vectorised, for benchmarks.

The dynamics are the paper's (docs/DESIGN.md §2): 4 actions N, S, E, W; an action fails with
probability 0.15 and is then replaced by one of the three other directions uniformly; a
move off the border stays put. Built directly as the ``(A*S, S)`` CSR ``T`` of
``mdp.model`` so that 100,000 states take well under a second.

- :func:`open_grid`: one terminal goal cell in the top-right corner pays +1 (its rows are
  empty: the game ends), every other cell costs 0.04 per step.
- :func:`warp_grid`: the same with warps (as in the shipped maps: entering a warp cell lands
  on the start at the lower left; a warp is no state) and a goal that starts the next game
  at the start instead of ending it, so that every row sums to 1 as pymdptoolbox requires.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from mdp.model import BoolArray, FloatArray, IntArray, Transitions

FAIL = 0.15
STEP_REWARD = -0.04
GOAL_REWARD = 1.0
WARP_FRACTION = 0.05
# (row, column) offsets of N, S, E, W
MOVES = np.array([[-1, 0], [1, 0], [0, 1], [0, -1]], dtype=np.int64)


def _moves(n: int) -> IntArray:
    """succ[d, c]: the cell reached from cell c of an n×n grid by moving in direction d."""
    c = np.arange(n * n, dtype=np.int64)
    r, k = np.divmod(c, n)
    succ = np.empty((len(MOVES), n * n), dtype=np.int64)
    for d, (dr, dc) in enumerate(MOVES):
        r2, k2 = r + dr, k + dc
        inside = (r2 >= 0) & (r2 < n) & (k2 >= 0) & (k2 < n)
        succ[d] = np.where(inside, r2 * n + k2, c)
    return succ


def _transitions(succ: IntArray, live: IntArray, S: int, fail: float) -> Transitions:
    """T from per-direction successor states ``succ[d, s]`` of the ``live`` states."""
    A = succ.shape[0]
    # prob[a, d]: probability that intended action a moves in direction d
    prob = np.full((A, A), fail / (A - 1)) if A > 1 else np.zeros((A, A))
    np.fill_diagonal(prob, 1.0 - fail if A > 1 else 1.0)
    rows = (np.arange(A)[:, None, None] * S + live[None, None, :]).repeat(A, axis=1)
    cols = np.broadcast_to(succ[None, :, live], (A, A, live.size))
    vals = np.broadcast_to(prob[:, :, None], (A, A, live.size))
    T = sp.csr_array(sp.coo_array((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(A * S, S)))
    T.sum_duplicates()
    T.eliminate_zeros()
    return T


def open_grid(n: int, fail: float = FAIL) -> tuple[Transitions, FloatArray, BoolArray]:
    """``(T, R, terminal)`` of an ``n×n`` open gridworld with the goal at ``(0, n-1)``."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    S = n * n
    goal = n - 1
    terminal = np.zeros(S, dtype=bool)
    terminal[goal] = True
    T = _transitions(_moves(n), np.flatnonzero(~terminal), S, fail)
    R = np.full(S, STEP_REWARD)
    R[goal] = GOAL_REWARD
    return T, R, terminal


def warp_grid(
    n_states: int, warp_fraction: float = WARP_FRACTION, seed: int = 0, fail: float = FAIL
) -> tuple[Transitions, FloatArray]:
    """``(T, R)`` of a square gridworld with exactly ``n_states`` states and random warps.

    The side is the smallest that holds ``n_states`` cells besides a ``warp_fraction``
    of warps; the cells left over are warps, drawn by ``seed`` (never the start at the
    lower left or the goal at the top right). Every row of T sums to 1.
    """
    if n_states < 2:
        raise ValueError(f"n_states must be >= 2, got {n_states}")
    if not 0.0 <= warp_fraction < 1.0:
        raise ValueError(f"warp_fraction must be in [0, 1), got {warp_fraction!r}")
    n = max(2, math.ceil(math.sqrt(n_states / (1.0 - warp_fraction))))
    start_cell, goal_cell = (n - 1) * n, n - 1
    free = np.setdiff1d(np.arange(n * n), [start_cell, goal_cell])
    warps = np.random.default_rng(seed).choice(free, size=n * n - n_states, replace=False)
    is_warp = np.zeros(n * n, dtype=bool)
    is_warp[warps] = True
    # state of each cell (warps: the start's, since entering one lands there)
    state = np.cumsum(~is_warp) - 1
    start = int(state[start_cell])
    state[is_warp] = start
    cells = np.flatnonzero(~is_warp)
    succ = state[_moves(n)[:, cells]]
    goal = int(state[goal_cell])
    succ[:, goal] = start  # the goal starts the next game
    T = _transitions(succ, np.arange(n_states, dtype=np.int64), n_states, fail)
    R = np.full(n_states, STEP_REWARD)
    R[goal] = GOAL_REWARD
    return T, R
