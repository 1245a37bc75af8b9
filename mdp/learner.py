"""The model-based learner every agent plans with.

An agent's knowledge of τ is a set of sparse Dirichlet counts (a small prior on every
candidate successor, strong counts on the rows it knows a priori, its own observed
transitions on top). The candidates are the map's geometry (``support = "map"``) or the
grid's 4-neighbourhood without warp destinations (``"neighbours"``, built by
:func:`neighbour_support`); docs/MODEL.md says what every agent knows a priori. Its
policy is policy iteration on the mean model τ̂, recomputed at the end of every game (the
paper's "Results" section). A mentor that knows τ everywhere is this learner with
nothing left to learn; an observer adds imitation (``observer_agent.imitation``) by
planning on an augmented model instead.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Annotated, Final, Literal

import msgspec
import numpy as np
import scipy.sparse as sp

from mdp.dirichlet import SparseDirichlet
from mdp.model import BoolArray, FloatArray, IntArray, Transitions
from mdp.solve import q_values, solve_policy_iteration

TIE_TOL = 1e-9  # actions whose Q is this close (relative) to the best are equally good
_Positive = Annotated[float, msgspec.Meta(gt=0.0, le=1e300)]
SupportKind = Literal["map", "neighbours"]


class LearnerSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """How an agent learns τ̂ and acts on it (the ``[agents.learner]`` table of an experiment)."""

    #: ε of ε-greedy exploration (the paper: 0.05); a pure mentor never explores
    epsilon: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.05
    #: which successors of each (s, a) are candidates carrying the prior: "map" = where
    #: each of the four moves lands on the map (a wall or the border: stay; a warp: its
    #: destination) plus staying, the public PublicModel.support; "neighbours" = staying
    #: and every 4-neighbouring cell that is a state, no warp destination among them (a
    #: warp's real successor becomes a candidate only once observed)
    support: SupportKind = "map"
    #: Dirichlet pseudo-count for each candidate successor of (s, a)
    prior: _Positive = 0.1
    #: extra pseudo-count on "stays in place" for every (s, a): a prior belief that an
    #: untried move most likely does nothing
    prior_stay: Annotated[float, msgspec.Meta(ge=0.0, le=1e300)] = 0.0
    #: pseudo-count mass of the τ rows the agent knows a priori (its expertise)
    known_strength: _Positive = 1000.0


_DEFAULT: Final = LearnerSettings()  # the defaults below are the settings', written once


class ModelLearner:
    """Dirichlet counts → τ̂ → policy iteration, with ε-greedy action selection."""

    def __init__(
        self,
        *,
        support: Transitions,
        R: FloatArray,
        terminal: BoolArray,
        gamma: float,
        prior: float = _DEFAULT.prior,
        known: Transitions | None = None,
        known_rows: BoolArray | None = None,
        known_strength: float = _DEFAULT.known_strength,
        epsilon: float = _DEFAULT.epsilon,
        tie_rank: FloatArray | None = None,
        prior_stay: float = _DEFAULT.prior_stay,
    ) -> None:
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
        self.R = np.asarray(R, dtype=np.float64)
        self.terminal = np.asarray(terminal, dtype=bool)
        self.gamma = float(gamma)
        self.epsilon = float(epsilon)
        self.n_states = int(self.R.shape[0])
        self.n_actions = int(support.shape[0] // self.n_states)
        self.counts = SparseDirichlet(support, prior=prior)
        if prior_stay > 0:  # a priori an untried move most likely leaves the agent in place
            live = np.flatnonzero(~self.terminal)
            s_all = np.tile(live, self.n_actions)
            a_all = np.repeat(np.arange(self.n_actions), live.size)
            self.counts.observe_many(s_all, a_all, s_all, prior_stay)
        if known is not None and known_rows is not None and np.any(known_rows):
            self.counts.set_known(known, np.asarray(known_rows, dtype=bool), known_strength)
        self.policy: IntArray = np.zeros(self.n_states, dtype=np.int64)
        self.V: FloatArray = np.zeros(self.n_states)
        # per state, the equally good greedy actions (more than one where τ̂ cannot tell
        # actions apart, as in unexplored states); among them the agent takes the one it
        # ranks first, a fixed random order per state drawn once from its own generator:
        # an unexplored region is then crossed in a consistent, arbitrary direction
        # rather than by a diffusing random walk
        self.choices: BoolArray = np.zeros((self.n_states, self.n_actions), dtype=bool)
        shape = (self.n_states, self.n_actions)
        self.tie_rank: FloatArray = (
            np.zeros(shape) if tie_rank is None else np.asarray(tie_rank, dtype=np.float64)
        )
        if self.tie_rank.shape != shape:
            raise ValueError(f"tie_rank must have shape {shape}, got {self.tie_rank.shape}")
        self.replan()

    def mean_model(self) -> Transitions:
        """τ̂: the mean of the Dirichlet counts."""
        return self.counts.mean()

    def observe(self, states: Sequence[int], actions: Mapping[int, int]) -> None:
        """Count this agent's own transitions s_t --a_t--> s_{t+1} of one game.

        ``actions`` maps each step t to the action taken there; a step without one (an
        action that never reached the world, which then left the agent in place) teaches
        nothing and is skipped.
        """
        ts = np.array([t for t in sorted(actions) if 0 <= t < len(states) - 1], dtype=np.int64)
        if ts.size == 0:
            return
        path = np.asarray(states, dtype=np.int64)
        a = np.array([actions[int(t)] for t in ts], dtype=np.int64)
        self.counts.observe_many(path[ts], a, path[ts + 1])

    def replan(self) -> None:
        """Policy iteration on τ̂, warm-started from the current policy."""
        T = self.mean_model()
        self.policy, self.V = solve_policy_iteration(T, self.R, self.gamma, policy0=self.policy)
        self.set_choices(tied_actions(q_values(T, self.R, self.gamma, self.V)))

    def set_choices(self, choices: BoolArray) -> None:
        """The equally good actions per state, shape (S, A); the policy's own always in.

        The action taken greedily at each state is fixed here, once per re-plan: the
        first-ranked of the equally good ones (the policy's own where it is alone).
        """
        choices = np.asarray(choices, dtype=bool).copy()
        choices[np.arange(self.n_states), self.policy] = True
        self.choices = choices
        ranked = np.argmax(np.where(choices, self.tie_rank, -np.inf), axis=1)
        alone = choices.sum(axis=1) <= 1
        self._greedy: list[int] = np.where(alone, self.policy, ranked).astype(int).tolist()

    def greedy_action(self, s: int) -> int:
        """The policy's action, or the first-ranked of equally good ones."""
        return self._greedy[s]

    def act(self, s: int, rng: np.random.Generator) -> int:
        """ε-greedy on the current policy (the paper: ε = 0.05)."""
        if self.epsilon > 0.0 and rng.random() < self.epsilon:
            return int(rng.integers(self.n_actions))
        return self.greedy_action(s)


def neighbour_support(
    cells: IntArray,
    shape: tuple[int, int],
    cell_bit: IntArray,
    terminal: BoolArray,
    n_actions: int,
) -> Transitions:
    """Candidate successors from the grid's 4-neighbourhood alone (``support = "neighbours"``).

    For every live state s (``aux * n_cells + cell``) and every action, the same
    candidates: s itself (and s re-entering its own cell, whose flag bit that sets), and,
    for each in-grid 4-neighbour of its cell that is a state cell (``cells`` lists them;
    walls and warp cells are not states), the state entered there (its flag bit set,
    ``cell_bit``). Nothing says what lies behind a non-state
    neighbour (a wall, which leaves the agent in place, or a warp, which sends it
    elsewhere): a warp's destination is no candidate and is learned as an out-of-support
    observation (``mdp.dirichlet``). Terminal rows are empty. A 0/1 pattern (A*S, S).
    """
    cells = np.asarray(cells, dtype=np.int64)
    terminal = np.asarray(terminal, dtype=bool)
    n = int(cells.shape[0])
    S = int(terminal.shape[0])
    rows, cols = int(shape[0]), int(shape[1])
    cell_id = np.full((rows, cols), -1, dtype=np.int64)
    cell_id[cells[:, 0], cells[:, 1]] = np.arange(n, dtype=np.int64)
    bit = np.asarray(cell_bit, dtype=np.int64)
    s_all = np.arange(S, dtype=np.int64)
    aux, cell = np.divmod(s_all, n)
    # staying: s itself, and s re-entering its own cell (which sets a flag cell's bit)
    src, dst = [s_all, s_all], [s_all, (aux | bit[cell]) * n + cell]
    for dr, dc in ((-1, 0), (1, 0), (0, 1), (0, -1)):
        r, c = cells[cell, 0] + dr, cells[cell, 1] + dc
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        nb = np.full(S, -1, dtype=np.int64)
        nb[inside] = cell_id[r[inside], c[inside]]
        ok = nb >= 0
        src.append(s_all[ok])
        dst.append((aux[ok] | bit[nb[ok]]) * n + nb[ok])
    s_, d_ = np.concatenate(src), np.concatenate(dst)
    live = ~terminal[s_]
    one = sp.csr_array((np.ones(int(live.sum())), (s_[live], d_[live])), shape=(S, S))
    one.sum_duplicates()
    one.data[:] = 1.0
    out = sp.csr_array(sp.vstack([one] * int(n_actions), format="csr"))
    out.sort_indices()
    return out


def tied_actions(Q: FloatArray) -> BoolArray:
    """(S, A) mask of the actions within TIE_TOL (relative) of each state's best Q (A, S)."""
    best = Q.max(axis=0)
    tol = TIE_TOL * np.maximum(1.0, np.abs(best))
    return np.asarray((best - tol <= Q).T, dtype=bool)
