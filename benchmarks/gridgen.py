"""Open gridworlds of any size, built vectorised, for benchmarks.

The dynamics are the paper's (DESIGN.md §2): 4 actions N, S, E, W; an action fails with
probability 0.15 and is then replaced by one of the three other directions uniformly; a
move off the border stays put. One terminal goal cell in the top-right corner pays +1,
every other cell costs 0.04 per step. Built directly as the ``(A*S, S)`` CSR ``T`` of
``mdp.model`` so that 100,000 states take well under a second.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mdp.model import BoolArray, FloatArray, Transitions

FAIL = 0.15
STEP_REWARD = -0.04
GOAL_REWARD = 1.0
# (row, column) offsets of N, S, E, W
MOVES = np.array([[-1, 0], [1, 0], [0, 1], [0, -1]], dtype=np.int64)


def open_grid(n: int, fail: float = FAIL) -> tuple[Transitions, FloatArray, BoolArray]:
    """``(T, R, terminal)`` of an ``n×n`` open gridworld with the goal at ``(0, n-1)``."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    S, A = n * n, len(MOVES)
    s = np.arange(S, dtype=np.int64)
    r, c = np.divmod(s, n)
    # succ[d, s]: the cell reached from s by moving in direction d (stay at the border)
    succ = np.empty((A, S), dtype=np.int64)
    for d, (dr, dc) in enumerate(MOVES):
        r2, c2 = r + dr, c + dc
        inside = (r2 >= 0) & (r2 < n) & (c2 >= 0) & (c2 < n)
        succ[d] = np.where(inside, r2 * n + c2, s)
    goal = n - 1
    terminal = np.zeros(S, dtype=bool)
    terminal[goal] = True
    live = s[~terminal]
    # prob[a, d]: probability that intended action a moves in direction d
    prob = np.full((A, A), fail / (A - 1)) if A > 1 else np.zeros((A, A))
    np.fill_diagonal(prob, 1.0 - fail if A > 1 else 1.0)
    rows = (np.arange(A)[:, None, None] * S + live[None, None, :]).repeat(A, axis=1)
    cols = np.broadcast_to(succ[None, :, live], (A, A, live.size))
    vals = np.broadcast_to(prob[:, :, None], (A, A, live.size))
    T = sp.csr_array(sp.coo_array((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(A * S, S)))
    T.sum_duplicates()
    T.eliminate_zeros()
    R = np.full(S, STEP_REWARD)
    R[goal] = GOAL_REWARD
    return T, R, terminal
