"""Offers for the observer's goal (``target = "goal"``) on a hand-built flags world.

The 2×6 map below: cells are numbered row-major, so row 0 is cells 0..5 and row 1 is
cells 6..11. Black's flags are cells 0 (bit 1, west) and 5 (bit 2, east), white's cells 6
(bit 1, west) and 11 (bit 2, east); black knows the west (columns 0-2), white the east.
Holding both flags pays 2, so the cells whose entry can pay 2 are a role's two flag
cells; the goal is the one in the partition it does not know, as the state it would be
in on entering it: black from its start (cell 1, no flags) → cell 5 with bit 2, state
2·12 + 5 = 29; white from cell 3 → cell 6 with bit 1, state 1·12 + 6 = 18.
"""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from agent.brain import build_agent
from agent.settings import AgentConfig
from mdp.domain import parse_map
from observer_agent.brain import goal_states
from observer_agent.settings import ObserverSettings
from protocol.messages import GameStart, Kind, PublicModel, Welcome
from world_server.join import public_model

TINY = """\
name: tiny_flags
description:
    Two partitions, two flags per role, for hand-checked goal targets.
failure: 0.0
step_reward: -0.1
roles:
    black  expert=west  goal=2.0
    white  expert=east  goal=2.0
legend:
    .  floor
    b  flag   role=black
    w  flag   role=white
    B  start  roles=black
    W  start  roles=white
partitions:
    <  west
    >  east
grid:
    bB.W.b
    w....w
regions:
    <<<>>>
    <<<>>>
"""
N_CELLS = 12


def model(role: str, text: str = TINY) -> PublicModel:
    return public_model(parse_map(text), role, gamma=0.95, max_steps=20)


@pytest.mark.parametrize(
    ("role", "s", "expected"),
    [
        ("black", 1, [2 * N_CELLS + 5]),  # start, no flags: east flag sets bit 2
        ("black", 1 * N_CELLS + 2, [3 * N_CELLS + 5]),  # holding the west flag already
        ("white", 3, [1 * N_CELLS + 6]),  # white's goal is its west flag
    ],
)
def test_goal_is_the_best_reward_cell_outside_the_known_partition(
    role: str, s: int, expected: list[int]
) -> None:
    assert goal_states(model(role), s).tolist() == expected


def test_an_expert_everywhere_has_no_goal_to_be_shown() -> None:
    text = TINY.replace("black  expert=west", "black  expert=west,east")
    assert goal_states(model("black", text), 1).size == 0


def observer_map(legend: str, grid: str) -> str:
    """A deterministic map of one naive observer role: its legend entries, its grid."""
    lines = "\n".join(f"    {x}" for x in (*legend.splitlines(), "O  start     roles=observer"))
    rows = "\n".join(f"    {r}" for r in grid.splitlines())
    return (f"name: goals\ndescription:\n    Goals.\nfailure: 0.0\nstep_reward: -0.1\n"
            f"roles:\n    observer  expert=none\nlegend:\n{lines}\ngrid:\n{rows}\n")  # fmt: skip


def test_goal_without_flags_is_the_best_terminal() -> None:
    """A terminal worth 1 at each end of a corridor and a better one, worth 3, beside."""
    text = observer_map(".  floor\nT  terminal  reward=1.0\nH  terminal  reward=3.0",
                        "T.O.T\n...H.")  # fmt: skip
    # cells: row 0 = 0..4, row 1 = 5..9; H is cell 8
    assert goal_states(model("observer", text), 2).tolist() == [8]


def test_a_goal_the_observer_cannot_reach_is_none() -> None:
    """A terminal worth 9 behind walls is no goal (code review: the walled-in cell of
    test_scale_free's map was picked); the best reachable one, worth 3, is."""
    text = observer_map("#  wall\n.  floor\nH  terminal  reward=3.0\nX  terminal  reward=9.0",
                        "O.H#X")  # fmt: skip
    # cells 0..4 (the wall is cell 3); X is cell 4, unreachable; H is cell 2
    assert goal_states(model("observer", text), 0).tolist() == [2]


def test_settings_refuse_an_unknown_target() -> None:
    with pytest.raises(msgspec.ValidationError, match="Invalid enum value 'nearest'"):
        msgspec.convert({"target": "nearest"}, ObserverSettings)


def both(name: str, target: str) -> AgentConfig:
    return msgspec.convert(
        {"name": name, "kind": "both", "observer": {"target": target}}, AgentConfig
    )


@pytest.mark.parametrize(("target", "s", "cell"), [("start", 1, 1), ("goal", 29, 5)])
def test_the_offer_carries_the_target_state_and_its_cell(target: str, s: int, cell: int) -> None:
    cfg = both("black", target)
    agent = build_agent(cfg)
    agent.welcome(Welcome("run", "black", 7, model("black"), 10, {"white": Kind.BOTH}, {}))
    (offer,) = agent.game_start(GameStart("run", 0, {"black": 1, "white": 3}))
    assert (offer.s, offer.cell, offer.s_m, offer.mentor) == (s, cell, 3, "white")
    assert np.isfinite(offer.price) and offer.price > 0


def test_a_lifted_mentor_path_ends_where_the_observers_game_would() -> None:
    # white walks from its start over both of black's flags (cell 0 west, cell 5 east)
    # and on: for black the game ends on entering cell 5 holding both flags (aux 3)
    agent = build_agent(both("black", "goal"))
    agent.welcome(Welcome("run", "black", 7, model("black"), 10, {"white": Kind.BOTH}, {}))
    observer = agent.observer
    assert observer is not None
    path = observer._lift_path([3, 2, 1, 0, 1, 2, 3, 4, 5, 4, 3])
    n = N_CELLS
    assert list(path) == [3, 2, 1, n + 0, n + 1, n + 2, n + 3, n + 4, 3 * n + 5]
    assert observer.model.terminal[path[-1]] and not observer.model.terminal[path[:-1]].any()
