"""Seeded maze12-like domains, and the checks that make one a test of active imitation.

Issue 12 (point 7): the shipped maps must not be the only evidence. :func:`generate`
draws, from a ``numpy.random.Generator`` seeded by ``seed`` alone, a map with what makes
maze12 such a test, laid out differently every time:

* the observer O has a **low terminal** t at the end of a short, safe corridor;
* a **high terminal** T lies at the end of a long corridor from O lined by warps back to
  O: to a naive model (every landing equally likely) it is a random walk past traps,
  whereas the mentor, expert everywhere, knows the true dynamics a priori;
* the mentor M reaches T by its own corridor, walled off from everything the observer
  can reach, so its own route shows the observer nothing it can use; a dead-end spur off
  that corridor ends in a warp to O, so a *paid* mentor passes O with a detour while an
  unpaid one practically never does.

Walls, positions, corridor shapes, warp placement, rewards and the size (10–20) are
random. Every candidate map is parsed and :func:`check`-ed with the project's own math
(policy iteration on the true per-role MDPs, hitting probabilities, the observer's prior
as its learner builds it, the mentor's Alg. 2 in exact mode); the generator retries from
the same generator until one passes, so a generated map is a test by measurement, not
by eye. The checks import the mentor's Alg. 2 and the world's public model on purpose
(the one place in ``mdp`` that reaches into the role packages): a map is judged by the
very code the agents run, not by a second copy of it.

``python -m mdp.generate SEED [--size N]`` prints a map; generated maps are not
registered (pass the file's path as an experiment's domain).
"""

from __future__ import annotations

import argparse
import heapq
import math
import sys
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.sparse import csgraph

from mdp.chain import expected_visits, hitting_probability
from mdp.domain import (
    DEFAULT_FAILURE,
    DEFAULT_MAX_STEPS,
    DEFAULT_STEP_REWARD,
    DELTAS,
    Domain,
    MapError,
    parse_map,
)
from mdp.learner import ModelLearner
from mdp.model import BoolArray, IntArray, Transitions, policy_matrix
from mdp.solve import solve_policy_iteration

__all__ = [
    "MAX_ATTEMPTS",
    "SIZES",
    "Criteria",
    "GenerationError",
    "Measures",
    "check",
    "generate",
    "generate_domain",
    "judge",
    "main",
    "measure",
]

SIZES = (10, 20)
"""Smallest and largest side of a generated (square) map."""
MAX_ATTEMPTS = 200
"""Candidate layouts drawn per seed before :func:`generate` gives up."""

Cell = tuple[int, int]
CharGrid = npt.NDArray[np.str_]

_WALL, _FLOOR, _LIGHT, _WARP = "#", ".", "+", "*"
_HIGH, _LOW, _OBSERVER, _MENTOR = "T", "t", "O", "M"
_LIGHT_REWARD = -0.01  # maze12's lighter cells near the high terminal
_STEPS = [(int(dr), int(dc)) for dr, dc in DELTAS]


class GenerationError(RuntimeError):
    """No candidate layout of a seed passed :func:`check` within the attempt budget."""


# ---------------------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Criteria:
    """Thresholds of :func:`check`, with the reasons for their defaults. They are the
    project's choices, not the paper's (which describes maze12 only); maze12 passes."""

    observer: str = "observer"
    mentor: str = "mentor"
    #: within-game discount (docs/DESIGN.md §2; the experiments' default)
    gamma: float = 0.95
    #: most P(an unpaid mentor passes O in one game). Far below "a small threshold such
    #: as 0.05": at 0.05 a 300-game control would be shown O's route ~15 times, and
    #: maze12's history says once was enough for its unpaid observer to learn it
    #: (maze12 itself: 2.0e-4)
    accident_max: float = 0.002
    #: Alg. 2's ε (the mentors' default accept_fraction)
    accept_fraction: float = 0.5
    #: expected visits per game that put a cell on a role's route
    route_visits: float = 0.5
    #: least P(a role's optimal policy ends the game at a terminal within max_steps)
    reach_min: float = 0.5
    #: least gain per game, V*(O) minus the best from O if T paid no more than a plain
    #: step: a high terminal barely worth the walk cannot repay its demonstrations in a
    #: few hundred games (maze12: 0.43)
    gain_min: float = 0.25
    #: least share of the observer's route whose dynamics it does not know a priori
    unknown_min: float = 0.5
    #: how many times more the low terminal must add to the observer's prior V(O) than
    #: the high one: clearly better, so a little exploration does not change its mind
    #: (maze12: about 200)
    prior_ratio: float = 10.0


@dataclass(frozen=True, slots=True)
class Measures:
    """What :func:`check` measured; P(...) are probabilities, V values, per game."""

    high: tuple[Cell, ...]  # the best-paying terminal cell(s)
    low: tuple[Cell, ...]  # every other terminal cell
    high_reward: float
    low_reward: float  # the best of the low terminals
    mentor_ends: tuple[float, float]  # P(end at high), P(end at low): π* from M
    observer_ends: tuple[float, float]  # the same from O (the true MDP)
    values: tuple[float, float]  # V*(O), V*(M)
    gain: float  # V*(O) minus V*(O) of the MDP where T pays only the least reward
    prior_shares: tuple[float, float]  # high's and low's part of V̂(O) under O's prior
    prior_reach_high: float  # P(reach high) under the observer's prior model
    accident: float  # P(the unpaid mentor passes O's cell within a game)
    min_price: float | None  # least payment Alg. 2 (exact) accepts; None: none ≤ cap
    price_cap: float  # the cap: one high reward
    reach_terminal: tuple[float, float]  # P(a terminal within max_steps): O, M
    observer_route: tuple[Cell, ...]  # cells π* from O visits ≥ route_visits times
    mentor_route: tuple[Cell, ...]  # the same from M
    route_unknown_to_observer: float  # share of the observer's route rows it lacks
    route_known_to_mentor: float  # share of the same rows the mentor knows
    shared: tuple[Cell, ...]  # cells of the mentor's route the observer can reach
    round_trips: bool  # parse_map(d.to_text()) == d, and the text is stable


def _one_start(d: Domain, role: str) -> int:
    states, _ = d.starts(role)
    if states.size != 1:
        raise ValueError(f"role {role!r} needs exactly one start cell, has {states.size}")
    return int(states[0])


def _cells(d: Domain, role: str, states: IntArray) -> tuple[Cell, ...]:
    return tuple(d.cell_of(role, int(s)) for s in states)


def _optimal_chain(d: Domain, role: str, gamma: float) -> tuple[Transitions, float, int]:
    """The chain of the role's optimal policy on its true MDP, V* and the start state."""
    m = d.mdp(role)
    policy, V = solve_policy_iteration(m.T, m.R, gamma)
    s0 = _one_start(d, role)
    return policy_matrix(m.T, policy), float(V[s0]), s0


def _prior_learner(d: Domain, role: str, gamma: float) -> ModelLearner:
    """The learner an agent of ``role`` starts with: the public model it is welcomed
    with (support from geometry, τ rows of its expertise) and the learner's defaults,
    which are the agents' defaults (a test holds them equal)."""
    from world_server.join import public_model  # the agents' own view: judged as they see it

    pm = public_model(d, role, gamma=gamma, max_steps=d.max_steps)
    return ModelLearner(
        support=pm.support,
        R=pm.R,
        terminal=pm.terminal,
        gamma=gamma,
        known=pm.known,
        known_rows=pm.known_rows,
    )


def _min_price(d: Domain, c: Criteria, cap: float, target_cell: int) -> float | None:
    """The least payment for which the mentor's Alg. 2 (exact hitting probability, its
    prior model, as it answers offers) accepts to pass ``target_cell``: bisection on
    ``decide``, which is monotone in the price; None if it refuses even ``cap``."""
    learner = _prior_learner(d, c.mentor, c.gamma)
    T = learner.mean_model()
    S = learner.n_states
    target = (np.arange(S) % d.n_cells) == target_cell
    s_m = _one_start(d, c.mentor)
    rng = np.random.default_rng(0)  # exact mode draws nothing; decide wants a generator

    from mentor_agent.acceptance import decide  # the mentor's own Alg. 2, not a copy

    def accepts(price: float) -> bool:
        return decide(
            T,
            learner.R,
            c.gamma,
            target,
            price,
            s_m,
            horizon=d.max_steps,
            mode="exact",
            fraction=c.accept_fraction,
            n_rollouts=1,
            rng=rng,
            policy0=learner.policy,
        ).accept

    if not accepts(cap):
        return None
    lo, hi = 0.0, cap
    while hi - lo > 1e-3 * cap:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if accepts(mid) else (mid, hi)
    return hi


def _reachable(d: Domain, role: str, s0: int) -> BoolArray:
    """States the role can reach from ``s0`` under the true τ (any actions)."""
    m = d.mdp(role)
    S = m.n_states
    edges = sp.coo_array(m.T)  # row a*S + s → s' for any action a
    graph = sp.csr_array((np.ones(edges.nnz), (edges.row % S, edges.col)), shape=(S, S))
    order = csgraph.breadth_first_order(graph, s0, directed=True, return_predecessors=False)
    seen = np.zeros(S, dtype=bool)
    seen[order] = True
    return seen


def _round_trips(d: Domain) -> bool:
    text = d.to_text()
    try:
        again = parse_map(text)
    except MapError:
        return False
    return again == d and again.to_text() == text


def measure(domain: Domain, criteria: Criteria | None = None) -> Measures:
    """Every number :func:`check` judges; ValueError if the domain lacks the roles, the
    single starts or the two kinds of terminal these numbers need."""
    c = Criteria() if criteria is None else criteria
    d, obs, men = domain, c.observer, c.mentor
    for role in (obs, men):
        if role not in d.roles:
            raise ValueError(f"no role {role!r} in domain {d.name!r} (roles: {d.roles})")
    mo, mm = d.mdp(obs), d.mdp(men)
    if mo.n_states != d.n_cells or mm.n_states != d.n_cells:
        raise ValueError("roles with flags are not maze12-like: states must be cells")
    term = np.flatnonzero(mo.terminal)
    rewards = mo.R[term]
    if term.size < 2 or rewards.max() == rewards.min():
        raise ValueError("needs a high and a low terminal (two terminal rewards)")
    high = term[rewards == rewards.max()]
    low = term[rewards < rewards.max()]
    high_reward, low_reward = float(rewards.max()), float(mo.R[low].max())

    C_o, V_o, s_o = _optimal_chain(d, obs, c.gamma)
    C_m, V_m, s_m = _optimal_chain(d, men, c.gamma)
    plain = mo.R.copy()
    plain[high] = mo.R.min()
    _, V_plain = solve_policy_iteration(mo.T, plain, c.gamma)

    def ends(C: Transitions, s0: int) -> tuple[float, float]:
        return (
            float(hitting_probability(C, high)[s0]),
            float(hitting_probability(C, low)[s0]),
        )

    prior = _prior_learner(d, obs, c.gamma)
    C_prior = policy_matrix(prior.mean_model(), prior.policy)
    x_prior = expected_visits(C_prior, s_o, gamma=c.gamma)  # Σ_s x(s) R(s) = V̂(O)
    o_cell = d.project(obs, s_o)
    at_o = np.flatnonzero(np.arange(mm.n_states) % d.n_cells == o_cell)

    def route(C: Transitions, s0: int, terminal: BoolArray) -> IntArray:
        x = expected_visits(C, s0, gamma=1.0, horizon=d.max_steps)
        return np.flatnonzero((x >= c.route_visits) & ~terminal)

    o_route, m_route = route(C_o, s_o, mo.terminal), route(C_m, s_m, mm.terminal)
    known_o: BoolArray = np.asarray(d.known_rows(obs).reshape(mo.n_actions, -1).all(axis=0))
    known_m: BoolArray = np.asarray(d.known_rows(men).reshape(mm.n_actions, -1).all(axis=0))
    reach_o = _reachable(d, obs, s_o)
    return Measures(
        high=_cells(d, obs, high),
        low=_cells(d, obs, low),
        high_reward=high_reward,
        low_reward=low_reward,
        mentor_ends=ends(C_m, s_m),
        observer_ends=ends(C_o, s_o),
        values=(V_o, V_m),
        gain=V_o - float(V_plain[s_o]),
        prior_shares=(
            float(x_prior[high] @ mo.R[high]),
            float(x_prior[low] @ mo.R[low]),
        ),
        prior_reach_high=float(hitting_probability(C_prior, high)[s_o]),
        accident=float(hitting_probability(C_m, at_o, horizon=d.max_steps)[s_m]),
        min_price=_min_price(d, c, high_reward, o_cell),
        price_cap=high_reward,
        reach_terminal=(
            float(hitting_probability(C_o, term, horizon=d.max_steps)[s_o]),
            float(hitting_probability(C_m, term, horizon=d.max_steps)[s_m]),
        ),
        observer_route=_cells(d, obs, o_route),
        mentor_route=_cells(d, men, m_route),
        route_unknown_to_observer=float(np.mean(~known_o[o_route])) if o_route.size else 0.0,
        route_known_to_mentor=float(np.mean(known_m[o_route])) if o_route.size else 0.0,
        shared=_cells(d, men, m_route[reach_o[m_route]]),
        round_trips=_round_trips(d),
    )


def judge(m: Measures, criteria: Criteria | None = None) -> list[str]:
    """The problems of measured numbers (empty: the domain is a test of active imitation).

    Each problem starts with a stable tag (``mentor-goal:``, ``gain:``,
    ``prior:``, ``knowledge:``, ``accident:``, ``detour:``, ``separation:``, ``reach:``,
    ``round-trip:``) and then says what was measured.
    """
    c = Criteria() if criteria is None else criteria
    out: list[str] = []
    mh, ml = m.mentor_ends
    if not mh > ml:
        out.append(
            f"mentor-goal: the mentor's optimal policy from its start ends at the high "
            f"terminal with P={mh:.3g}, at the low one with P={ml:.3g}"
        )
    if not m.gain >= c.gain_min:
        oh, ol = m.observer_ends
        out.append(
            f"gain: from O the high terminal is worth {m.gain:.3g} a game (at least "
            f"{c.gain_min:g}): the optimal policy ends there with P={oh:.3g}, at the low "
            f"one with P={ol:.3g}, so a demonstration of its route is worth little"
        )
    sh, sl = m.prior_shares
    if not (sl > c.prior_ratio * sh or m.prior_reach_high < 0.01):
        out.append(
            f"prior: under the observer's prior model the high terminal adds {sh:.3g} to "
            f"V(O), the low one {sl:.3g} (not {c.prior_ratio:g} times more), and "
            f"P(reach high)={m.prior_reach_high:.3g}: a naive learner need not settle on "
            "the low terminal"
        )
    if m.route_unknown_to_observer < c.unknown_min or m.route_known_to_mentor < 1.0:
        out.append(
            f"knowledge: of the rows along the observer's optimal route the observer "
            f"knows {1 - m.route_unknown_to_observer:.0%} a priori, the mentor "
            f"{m.route_known_to_mentor:.0%}: the route must be the mentor's knowledge"
        )
    if not m.accident < c.accident_max:
        out.append(
            f"accident: the unpaid mentor passes O with P={m.accident:.3g} per game "
            f"(at least {c.accident_max:g}): the control would be shown the route"
        )
    if m.min_price is None:
        out.append(
            f"detour: the mentor's Alg. 2 refuses to pass O even for {m.price_cap:g} (one "
            "high reward): no demonstration at a modest cost"
        )
    if m.shared:
        out.append(
            f"separation: the observer can reach {len(m.shared)} cells of the mentor's own "
            f"route (e.g. {m.shared[0]}): an unpaid mentor would teach it by accident"
        )
    ro, rm = m.reach_terminal
    if ro < c.reach_min or rm < c.reach_min:
        out.append(
            f"reach: within max_steps the optimal policy ends at a terminal with "
            f"P={ro:.3g} (observer), {rm:.3g} (mentor)"
        )
    if not m.round_trips:
        out.append("round-trip: parse_map(domain.to_text()) differs from the domain")
    return out


def check(domain: Domain, criteria: Criteria | None = None) -> list[str]:
    """What keeps ``domain`` from being a maze12-like test of active imitation; empty
    when nothing does. A domain the numbers cannot be computed for is one problem
    tagged ``structure:``."""
    try:
        m = measure(domain, criteria)
    except ValueError as e:
        return [f"structure: {e}"]
    return judge(m, criteria)


# ---------------------------------------------------------------------------------------
# Layout
# ---------------------------------------------------------------------------------------


class _Canvas:
    """A grid being carved: corridors and warps, all else wall.

    A new corridor cell may touch (4-neighbour) no carved cell but the ones it joins, so
    corridors stay one cell wide and the observer's and the mentor's sides never meet
    except where a path is meant to (at T, and through the spur's one-way warp).
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.chars: CharGrid = np.full((n, n), _WALL, dtype="<U1")
        self.carved = np.zeros((n, n), dtype=bool)  # floor and warps

    def inside(self, p: Cell) -> bool:
        return 0 <= p[0] < self.n and 0 <= p[1] < self.n

    def neighbours(self, p: Cell) -> list[Cell]:
        out = [(p[0] + dr, p[1] + dc) for dr, dc in _STEPS]
        return [q for q in out if self.inside(q)]

    def may_carve(self, p: Cell, joins: Sequence[Cell]) -> bool:
        """``p`` is wall and touches no carved cell except those in ``joins``."""
        if not self.inside(p) or self.carved[p]:
            return False
        return all(not self.carved[q] or q in joins for q in self.neighbours(p))

    def carve(self, cells: Sequence[Cell], char: str = _FLOOR) -> None:
        for p in cells:
            self.chars[p] = char
            self.carved[p] = True


def _tree(
    rng: np.random.Generator, canvas: _Canvas, start: Cell, joins: Sequence[Cell]
) -> dict[Cell, Cell]:
    """Predecessors of a shortest-path tree from ``start`` over carvable cells, under
    random cell weights (twisty corridors): Dijkstra with a deterministic heap order."""
    n = canvas.n
    weight = rng.uniform(1.0, 8.0, size=(n, n))
    dist = {start: 0.0}
    prev: dict[Cell, Cell] = {}
    heap: list[tuple[float, Cell]] = [(0.0, start)]
    while heap:
        d, p = heapq.heappop(heap)
        if d > dist[p]:
            continue
        for q in canvas.neighbours(p):
            if q not in joins and not canvas.may_carve(q, (p, *joins)):
                continue
            nd = d + float(weight[q])
            if nd < dist.get(q, math.inf):
                dist[q], prev[q] = nd, p
                heapq.heappush(heap, (nd, q))
    return prev


def _path_to(prev: dict[Cell, Cell], start: Cell, goal: Cell) -> list[Cell] | None:
    if goal != start and goal not in prev:
        return None
    path = [goal]
    while path[-1] != start:
        path.append(prev[path[-1]])
    return path[::-1]


def _walk(rng: np.random.Generator, canvas: _Canvas, root: Cell, length: int) -> list[Cell]:
    """A dead end of up to ``length`` cells off ``root`` that touches nothing else."""
    path: list[Cell] = []
    at = root
    for _ in range(length):
        options = [q for q in canvas.neighbours(at) if canvas.may_carve(q, (at,))]
        if not options:
            break
        at = options[int(rng.integers(len(options)))]
        canvas.carve([at])
        path.append(at)
    return path


def _pick(rng: np.random.Generator, cells: Sequence[Cell]) -> Cell:
    return cells[int(rng.integers(len(cells)))]


@dataclass(frozen=True, slots=True)
class _Layout:
    grid: tuple[str, ...]
    high_reward: float
    low_reward: float
    high_route: int  # cells from O to T
    low_route: int  # cells from O to t
    mentor_route: int  # cells from M to T
    spur: int  # cells of the dead end before its warp
    guards: int  # warps along the high route


def _distance(p: Cell, q: Cell) -> int:
    return abs(p[0] - q[0]) + abs(p[1] - q[1])


def _at_distance(n: int, p: Cell, lo: int, hi: int) -> list[Cell]:
    """Cells of the n×n grid whose Manhattan distance from ``p`` is in [lo, hi]."""
    return [(r, c) for r in range(n) for c in range(n) if lo <= _distance((r, c), p) <= hi]


def _draw(rng: np.random.Generator, n: int) -> _Layout | None:
    """One candidate layout, or None when the random corridors do not fit.

    O (``home``) anywhere; T (``top``) 10-16 steps from O as the crow flies (maze12: 16):
    with γ = 0.95 and warps along the way, a high route much over 20 cells is worth
    nothing whatever the size of the grid; M (``seat``) 3-9 steps from T and farther from
    O than T is. Larger grids hold more random dead ends around these corridors rather
    than longer routes.
    """
    home = (int(rng.integers(n)), int(rng.integers(n)))
    far = int(rng.integers(10, 17))
    targets = _at_distance(n, home, far, far)
    if not targets:
        return None
    top = _pick(rng, targets)
    places = [p for p in _at_distance(n, top, 3, 9) if _distance(p, home) > far]
    if not places:
        return None
    seat = _pick(rng, places)
    canvas = _Canvas(n)

    # the mentor's corridor M → T first, then the observer's high route O → T around it
    mentor = _path_to(_tree(rng, canvas, seat, (top,)), seat, top)
    if mentor is None:
        return None
    canvas.carve(mentor)
    canvas.carved[top] = False  # T joins both corridors: the high route may touch it
    if not canvas.may_carve(home, ()):
        return None
    high = _path_to(_tree(rng, canvas, home, (top,)), home, top)
    if high is None:
        return None
    canvas.carve(high)

    # the low corridor: a short safe path from O to t
    prev = _tree(rng, canvas, home, (home,))
    lo, hi = 4, min(8, far // 2 + 1)  # maze12: 7
    ends = [p for p in prev if lo <= len(_path_to(prev, home, p) or ()) - 1 <= hi]
    if not ends:
        return None
    low = _path_to(prev, home, _pick(rng, sorted(ends)))
    assert low is not None
    canvas.carve(low[1:])

    # the spur: a dead end of 2-3 cells off the mentor's first cells, ending in a warp
    root = _pick(rng, mentor[:3])
    spur = _walk(rng, canvas, root, int(rng.integers(2, 4)))
    if not spur:
        return None
    tip = [w for w in canvas.neighbours(spur[-1]) if canvas.may_carve(w, (spur[-1],))]
    if not tip:
        return None
    canvas.carve([_pick(rng, tip)], _WARP)

    # random dead ends on both sides (the random walls), some on the observer's side
    # ending in a warp as maze12's interior loop does
    own = high[:-1] + low[:-1]
    for _ in range(int(rng.integers(n, 2 * n + 1))):
        side = rng.random() < 0.7
        branch = _walk(
            rng, canvas, _pick(rng, own if side else mentor[:-1]), int(rng.integers(2, n))
        )
        if side and branch and rng.random() < 0.4:
            tip = [w for w in canvas.neighbours(branch[-1]) if canvas.may_carve(w, branch[-1:])]
            if tip:
                canvas.carve([_pick(rng, tip)], _WARP)

    # warps lining the high route (not beside O): a slip sends the agent back to O
    on_route = set(high[1:-1])
    beside_home = set(canvas.neighbours(home))
    spots = sorted(
        {
            w
            for p in on_route
            for w in canvas.neighbours(p)
            if not canvas.carved[w]
            and w not in beside_home
            and all(not canvas.carved[x] or x in on_route for x in canvas.neighbours(w))
        }
    )
    k = min(len(spots), max(2, round(rng.uniform(0.3, 0.6) * len(on_route))))
    if k < 2:
        return None
    for i in rng.choice(len(spots), size=k, replace=False):
        canvas.carve([spots[int(i)]], _WARP)

    # lighter cells on the last third of both routes into T, as maze12's top row
    for route in (high, mentor):
        tail = route[-1 - len(route) // 3 : -1]
        canvas.carve([p for p in tail if canvas.chars[p] == _FLOOR], _LIGHT)
    for p, ch in ((home, _OBSERVER), (seat, _MENTOR), (top, _HIGH), (low[-1], _LOW)):
        canvas.chars[p] = ch
    return _Layout(
        grid=tuple("".join(row) for row in canvas.chars),
        high_reward=float(rng.choice([2.5, 3.0, 3.5, 4.0])),
        low_reward=float(rng.choice([0.4, 0.5, 0.6])),
        high_route=len(high) - 1,
        low_route=len(low) - 1,
        mentor_route=len(mentor) - 1,
        spur=len(spur),
        guards=k,
    )


def _text(seed: int, layout: _Layout, description: str) -> str:
    lines = [
        f"name: gen{seed}",
        "description:",
        *(f"    {line}" for line in textwrap.wrap(description, 88)),
        f"failure: {DEFAULT_FAILURE}",
        f"max_steps: {DEFAULT_MAX_STEPS}",
        f"step_reward: {DEFAULT_STEP_REWARD}",
        "",
        "roles:",
        "    observer  expert=none",
        "    mentor    expert=all",
        "",
        "legend:",
        f"    {_WALL}  wall",
        f"    {_FLOOR}  floor",
        f"    {_LIGHT}  floor     reward={_LIGHT_REWARD}",
        f"    {_HIGH}  terminal  reward={layout.high_reward}",
        f"    {_LOW}  terminal  reward={layout.low_reward}",
        f"    {_WARP}  warp      to={_OBSERVER}",
        f"    {_OBSERVER}  start     roles=observer",
        f"    {_MENTOR}  start     roles=mentor",
        "",
        "grid:",
        *(f"    {row}" for row in layout.grid),
    ]
    return "\n".join(lines) + "\n"


def _describe(seed: int, n: int, attempt: int, lay: _Layout, m: Measures) -> str:
    price = "none" if m.min_price is None else f"{m.min_price:.2f}"
    return (
        f"Generated by mdp.generate from seed {seed} ({n}x{n}, candidate {attempt}), "
        "not a shipped map: laid out like maze12 so that side payments can matter. The "
        f"observer O has the low terminal t (+{lay.low_reward:g}) {lay.low_route} steps "
        f"away along a safe corridor; the high terminal T (+{lay.high_reward:g}) is "
        f"{lay.high_route} steps away along a corridor lined by {lay.guards} warps back "
        "to O, which a naive model (every landing equally likely) reads as a random walk "
        f"past traps (under that prior T adds {m.prior_shares[0]:.2g} to V(O), t "
        f"{m.prior_shares[1]:.2g}), while with the true dynamics the best policy from O "
        f"takes T (P={m.observer_ends[0]:.2f}). The mentor M, expert everywhere, reaches T "
        f"along its own corridor ({lay.mentor_route} steps), walled off from all the "
        f"observer can reach; a dead end of {lay.spur} cells off it ends in a warp to O, "
        "so a paid mentor demonstrates the observer's route (least payment its Alg. 2 "
        f"accepts: {price}), while going about its business it lands on O with "
        f"P={m.accident:.1e} per game. Lighter '+' cells (-0.01) lead into T."
    )


def generate(seed: int, *, size: int | None = None) -> str:
    """The text of a maze12-like ``.map`` named ``gen<seed>``: same seed, same bytes.

    Everything is drawn from ``numpy.random.default_rng(seed)``: the side (``size``, or
    uniform in 10..20), then candidate layouts until one passes :func:`check`
    (:data:`MAX_ATTEMPTS` at most; then :class:`GenerationError`).
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    lo, hi = SIZES
    if size is not None and (isinstance(size, bool) or not lo <= size <= hi):
        raise ValueError(f"size must be in [{lo}, {hi}], got {size!r}")
    rng = np.random.default_rng(seed)
    n = int(rng.integers(lo, hi + 1)) if size is None else int(size)
    last: list[str] = ["no layout fitted the grid"]
    for attempt in range(1, MAX_ATTEMPTS + 1):
        layout = _draw(rng, n)
        if layout is None:
            continue
        domain = parse_map(_text(seed, layout, "draft"), source=f"gen{seed}")
        try:
            m = measure(domain)
        except ValueError as e:
            last = [f"structure: {e}"]
            continue
        last = judge(m)
        if not last:
            text = _text(seed, layout, _describe(seed, n, attempt, layout, m))
            return parse_map(text, source=f"gen{seed}").to_text()
    raise GenerationError(
        f"seed {seed}: none of {MAX_ATTEMPTS} candidate {n}x{n} layouts passed check(); "
        f"the last one's problems: {'; '.join(last)}"
    )


def generate_domain(seed: int, *, size: int | None = None) -> Domain:
    """:func:`generate`, parsed."""
    return parse_map(generate(seed, size=size), source=f"gen{seed}")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mdp.generate SEED [--size N]``: print the generated map."""
    parser = argparse.ArgumentParser(
        prog="python -m mdp.generate", description="Print a seeded maze12-like map."
    )
    parser.add_argument("seed", type=int, help="the seed (an integer >= 0)")
    parser.add_argument("--size", type=int, default=None, help="side of the grid, 10..20")
    args = parser.parse_args(argv)
    try:
        text = generate(args.seed, size=args.size)
    except (ValueError, GenerationError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
