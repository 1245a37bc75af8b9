"""``learner.support``: which successors carry the Dirichlet prior (docs/MODEL.md).

On a hand-made 3×3 map with one wall and one warp, the candidate sets of every state are
derived by hand under both settings: ``"map"`` (the map's geometry, the warp's
destination included) and ``"neighbours"`` (staying and every neighbouring state cell, no
warp destination). Under ``"neighbours"`` the warp's destination enters the counts only
once a warp has been observed, with that observation's count.
"""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
import scipy.sparse as sp

from agent.brain import Agent, build_agent, candidate_support
from agent.settings import AgentConfig
from mdp.domain import N_ACTIONS, load_domain, parse_map
from mdp.learner import LearnerSettings, ModelLearner, neighbour_support
from mdp.model import Transitions
from mdp.registry import REGISTRY
from protocol.messages import Kind, PublicModel, Welcome
from world_server.join import public_model

TINY = """\
name: tiny
failure: 0.15
max_steps: 20
step_reward: -0.04
roles:
    observer  expert=none
    mentor    expert=all
legend:
    #  wall
    .  floor
    T  terminal  reward=1.0
    *  warp      to=M
    O  start     roles=observer
    M  start     roles=mentor
grid:
    O.*
    #.T
    M..
"""
# cells in row-major order, walls (1,0) and the warp (0,2) are not states:
#   (0,0) O = 0   (0,1) = 1   (1,1) = 2   (1,2) T = 3   (2,0) M = 4   (2,1) = 5   (2,2) = 6
# the warp east of cell 1 leads to M = cell 4
E = 2  # the action east (ACTIONS = N, S, E, W)

MAP = {  # where N, S, E, W land (wall or border: stay; the warp: cell 4), plus staying
    0: {0, 1},
    1: {0, 1, 2, 4},  # east is the warp: its destination, cell 4
    2: {1, 2, 3, 5},
    3: set(),  # terminal
    4: {4, 5},
    5: {2, 4, 5, 6},
    6: {3, 5, 6},
}
NEIGHBOURS = {**MAP, 1: {0, 1, 2}}  # staying and the neighbouring state cells: no cell 4


def tiny_model() -> PublicModel:
    return public_model(parse_map(TINY), "observer", gamma=0.95, max_steps=20)


def candidates(T: Transitions, s: int, a: int) -> set[int]:
    """The successors stored in row (s, a) of an (A*S, S) pattern or counts."""
    S = int(T.shape[1])
    return {int(c) for c in sp.csr_array(T[[a * S + s]]).indices}


@pytest.mark.parametrize(("kind", "expected"), [("map", MAP), ("neighbours", NEIGHBOURS)])
def test_the_candidate_successors_of_every_state_and_action(
    kind: str, expected: dict[int, set[int]]
) -> None:
    m = tiny_model()
    support = candidate_support(m, kind)  # type: ignore[arg-type]
    assert support.shape == (N_ACTIONS * 7, 7)
    for s, cands in expected.items():
        for a in range(N_ACTIONS):  # the same candidates for every action
            assert candidates(support, s, a) == cands, (kind, s, a)


def test_map_is_the_default_and_is_the_public_support() -> None:
    assert LearnerSettings().support == "map"
    m = tiny_model()
    assert candidate_support(m, "map") is m.support


def test_an_observed_warp_adds_its_destination_with_its_count() -> None:
    m = tiny_model()
    learner = ModelLearner(
        support=candidate_support(m, "neighbours"), R=m.R, terminal=m.terminal, gamma=0.95
    )
    S = m.n_states
    row = E * S + 1  # (s = 1, east): the move into the warp
    assert candidates(learner.counts.counts(), 1, E) == {0, 1, 2}
    assert learner.mean_model()[[row]].toarray()[0, 4] == 0.0  # unknown, not merely unlikely
    learner.observe([1, 4], {0: E})  # one game: east from cell 1 lands on M (cell 4)
    alpha = learner.counts.counts()[[row]].toarray()[0]
    assert candidates(learner.counts.counts(), 1, E) == {0, 1, 2, 4}
    assert alpha[4] == pytest.approx(0.1 + 1.0)  # the prior of a new candidate + 1 observed
    assert alpha[[0, 1, 2]] == pytest.approx([0.1, 0.1, 0.1])
    assert learner.counts.observed()[[row]].toarray()[0, 4] == 1.0
    assert learner.mean_model()[[row]].toarray()[0, 4] == pytest.approx(1.1 / 1.4)
    # the map's prior knew the destination before any observation
    mapped = ModelLearner(support=m.support, R=m.R, terminal=m.terminal, gamma=0.95)
    assert mapped.counts.counts()[[row]].toarray()[0, 4] == pytest.approx(0.1)


def test_an_agent_builds_its_learner_on_the_setting() -> None:
    m = tiny_model()
    for kind, expected in (("map", MAP), ("neighbours", NEIGHBOURS)):
        cfg = msgspec.convert(
            {"name": "observer", "kind": "observer", "learner": {"support": kind}}, AgentConfig
        )
        agent = build_agent(cfg)
        assert isinstance(agent, Agent)
        agent.welcome(Welcome("run", "observer", 3, m, 5, {"mentor": Kind.MENTOR}, {}))
        counts = agent.learner.counts.counts()
        assert {s: candidates(counts, s, E) for s in expected} == expected


def test_an_unknown_support_is_refused() -> None:
    with pytest.raises(msgspec.ValidationError, match="Invalid enum value 'grid'"):
        msgspec.convert({"support": "grid"}, LearnerSettings)


def test_known_rows_keep_the_true_rows_under_neighbours() -> None:
    # the mentor knows τ everywhere on the tiny map: its rows are τ's, warp included
    pm = public_model(parse_map(TINY), "mentor", gamma=0.95, max_steps=20)
    learner = ModelLearner(
        support=candidate_support(pm, "neighbours"),
        R=pm.R,
        terminal=pm.terminal,
        gamma=0.95,
        known=pm.known,
        known_rows=pm.known_rows,
    )
    T = parse_map(TINY).mdp("mentor").T
    assert abs(learner.mean_model() - T).max() < 1e-12


@pytest.mark.parametrize("name", sorted(REGISTRY.names("domain")))
def test_neighbours_hold_every_non_warp_move_of_every_shipped_domain(name: str) -> None:
    """On every shipped map and role: the candidates are the state itself and states one
    grid step away, and they hold every successor of τ that a move reaches without a warp
    (flag bits included)."""
    d = load_domain(name)
    for role in d.roles:
        pm = public_model(d, role, gamma=0.95, max_steps=d.max_steps)
        nb = neighbour_support(pm.cells, pm.shape, pm.cell_bit, pm.terminal, pm.n_actions)
        n, S = pm.n_cells, pm.n_states
        rc = pm.cells
        coo = nb.tocoo()
        src, dst = coo.row % S, coo.col
        step = np.abs(rc[src % n] - rc[dst % n]).sum(axis=1)
        assert (step <= 1).all()
        T = d.mdp(role).T.tocoo()
        near = np.abs(rc[(T.row % S) % n] - rc[T.col % n]).sum(axis=1) <= 1
        pattern = {(int(r), int(c)) for r, c in zip(coo.row, coo.col, strict=True)}
        for r, c in zip(T.row[near], T.col[near], strict=True):
            assert (int(r), int(c)) in pattern, (name, role, int(r), int(c))
