"""The world's game loop on a hand-checked corridor, with scripted brains.

Values below are computed by hand from the map: a 1×4 corridor ``O M . G`` with
deterministic moves (failure 0), step reward −0.1 and a terminal G worth 1.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from mdp.domain import parse_map
from protocol.brain import Brain
from protocol.messages import (
    GameEnd,
    GameEndReply,
    GameStart,
    Offer,
    OfferReply,
    Outcome,
    Reason,
    Settlement,
    StepRequest,
    Transfer,
)
from world_server.game import Seat, World
from world_server.ledger import Ledger
from world_server.ports import InProcessHub

CORRIDOR = """\
name: corridor
description:
    A 1x4 corridor for hand-checked tests.
failure: 0.0
max_steps: 10
step_reward: -0.1
roles:
    observer  expert=none
    mentor    expert=all
legend:
    .  floor
    G  terminal  reward=1.0
    O  start  roles=observer
    M  start  roles=mentor
grid:
    OM.G
"""
N, S, E, W = 0, 1, 2, 3
GAMMA = 0.9


class Scripted(Brain):
    """Plays a fixed action list; optionally offers, accepts and pays."""

    def __init__(
        self,
        name: str,
        actions: list[Any],
        *,
        offer: dict[str, Any] | None = None,
        accept: bool = False,
        pay: float | None = None,
    ) -> None:
        super().__init__(name)
        self.actions = actions
        self.offer = offer
        self.accept = accept
        self.pay = pay
        self.t = 0
        self.ends: list[GameEnd] = []
        self.settled: list[Settlement] = []
        self.offers_seen: list[Offer] = []

    def game_start(self, msg: GameStart) -> tuple[Offer, ...]:
        self.t = 0
        if self.offer is None:
            return ()
        o = dict(self.offer)
        s = o.pop("s", msg.states[self.name])  # default: its own state (Alg. 1)
        return (
            Offer(
                f"g{msg.game}",
                msg.game,
                self.name,
                o.pop("mentor"),
                s,
                s % 4,
                msg.states["mentor"],
                **o,
            ),
        )

    def answer_offer(self, offer: Offer) -> OfferReply:
        self.offers_seen.append(offer)
        reason = Reason.ACCEPTED if self.accept else Reason.PRICE_TOO_LOW
        return OfferReply(offer.contract_id, self.accept, reason)

    def act(self, msg: StepRequest) -> int:
        a = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return a  # type: ignore[no-any-return]

    def game_end(self, msg: GameEnd) -> GameEndReply:
        self.ends.append(msg)
        if self.pay is None:
            return GameEndReply(self.name)
        return GameEndReply(
            self.name,
            tuple(Transfer(c.contract_id, self.name, c.mentor, self.pay) for c in msg.contracts),
        )

    def settlement(self, msg: Settlement) -> None:
        self.settled.append(msg)


def make_world(
    obs: Scripted, men: Scripted, events: list[dict[str, Any]], *, target: str = "start"
) -> World:
    domain = parse_map(CORRIDOR)
    hub = InProcessHub({"observer": obs, "mentor": men})
    ledger = Ledger(["observer", "mentor"])
    return World(
        domain,
        [
            Seat("observer", "observer", "observer", target=target),
            Seat("mentor", "mentor", "mentor"),
        ],
        hub,
        np.random.default_rng(0),
        gamma=GAMMA,
        ledger=ledger,
        endowment=10.0,
        on_event=events.append,
    )


def test_game_returns_histories_and_termination_by_hand() -> None:
    events: list[dict[str, Any]] = []
    obs, men = Scripted("observer", [E]), Scripted("mentor", [E])
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    # observer: cells 0,1,2,3 → R = -0.1, -0.1, -0.1, then G=1 at t=3
    assert rec["observer"].steps == 3
    assert rec["observer"].env_return == pytest.approx(
        -0.1 - 0.1 * GAMMA - 0.1 * GAMMA**2 + GAMMA**3
    )
    assert rec["observer"].terminal
    # mentor: cells 1,2,3 → two steps
    assert rec["mentor"].steps == 2
    assert rec["mentor"].env_return == pytest.approx(-0.1 - 0.1 * GAMMA + GAMMA**2)
    end = obs.ends[0]
    # state-only histories (indices of cells 0..3), the same for every agent
    assert end.histories == {"observer": (0, 1, 2, 3), "mentor": (1, 2, 3)}
    assert men.ends[0].histories == end.histories
    assert world.ledger.total() == pytest.approx(0.0, abs=1e-12)
    assert world.ledger.balance("observer") == pytest.approx(10.0 + rec["observer"].env_return)
    assert events == []


def test_honored_contract_flows_through_the_ledger() -> None:
    events: list[dict[str, Any]] = []
    obs = Scripted("observer", [N], offer={"mentor": "mentor", "price": 0.5}, pay=0.5)
    men = Scripted("mentor", [W, E], accept=True)  # steps onto the observer's cell at t=1
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    kinds = [e["type"] for e in events]
    assert kinds == ["offer", "accept", "contract", "attest", "transfer", "settle"]
    assert events[3]["t"] == 1
    assert events[-1]["outcome"] == "honored"
    assert (rec["observer"].paid, rec["mentor"].received) == (0.5, 0.5)
    assert rec["observer"].net == pytest.approx(rec["observer"].env_return - 0.5)
    assert rec["mentor"].demonstrated == 1 and rec["observer"].honored == 1
    assert men.settled[0].settled[0].outcome is Outcome.HONORED
    assert world.ledger.balance("mentor") == pytest.approx(10.0 + rec["mentor"].env_return + 0.5)
    assert world.ledger.total() == pytest.approx(0.0, abs=1e-12)


def test_offer_for_another_state_is_attested_at_that_cell() -> None:
    # the observer (at cell 0) asks for a visit of cell 3, G: the mentor steps E, E from
    # cell 1 and is on G at t=2, so the contract is due then and the payment is booked
    events: list[dict[str, Any]] = []
    obs = Scripted("observer", [W], offer={"mentor": "mentor", "price": 0.5, "s": 3}, pay=0.5)
    men = Scripted("mentor", [E, E], accept=True)
    world = make_world(obs, men, events, target="goal")
    rec = {r.agent: r for r in world.play(0)}
    kinds = [e["type"] for e in events]
    assert kinds == ["offer", "accept", "contract", "attest", "transfer", "settle"]
    assert (events[0]["s"], events[0]["cell"]) == (3, 3)
    assert events[3]["t"] == 2
    assert (rec["observer"].paid, rec["mentor"].received) == (0.5, 0.5)


@pytest.mark.parametrize("s", [4, -1])
def test_offer_for_a_state_outside_the_observer_space_is_dropped(s: int) -> None:
    events: list[dict[str, Any]] = []
    obs = Scripted("observer", [W], offer={"mentor": "mentor", "price": 0.5, "s": s})
    men = Scripted("mentor", [E], accept=True)
    world = make_world(obs, men, events, target="goal")
    world.play(0)
    assert [e["type"] for e in events] == ["bad_report"]
    assert "offer.s" in events[0]["reason"]


def test_an_observer_that_buys_its_own_state_may_not_offer_another() -> None:
    # target = "start" (Alg. 1 as written): the world holds the observer to its own state
    events: list[dict[str, Any]] = []
    obs = Scripted("observer", [W], offer={"mentor": "mentor", "price": 0.5, "s": 3})
    men = Scripted("mentor", [E, E], accept=True)
    world = make_world(obs, men, events)
    world.play(0)
    assert [e["type"] for e in events] == ["bad_report"]
    assert "expected the observer's state 0" in events[0]["reason"]


def test_cheating_is_settled_as_cheated() -> None:
    events: list[dict[str, Any]] = []
    obs = Scripted("observer", [N], offer={"mentor": "mentor", "price": 0.5}, pay=None)
    men = Scripted("mentor", [W, E], accept=True)
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    assert [e["type"] for e in events][-1] == "settle"
    assert events[-1]["outcome"] == "cheated"
    assert rec["observer"].cheated == 1 and rec["mentor"].received == 0.0
    assert men.settled[0].settled[0].outcome is Outcome.CHEATED


def test_payment_not_due_when_mentor_never_passes() -> None:
    events: list[dict[str, Any]] = []
    obs = Scripted("observer", [N], offer={"mentor": "mentor", "price": 0.5}, pay=0.5)
    men = Scripted("mentor", [E], accept=True)  # walks away to G
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    refused = [e for e in events if e["type"] == "transfer_refused"]
    assert [e["reason"] for e in refused] == ["not_due"]
    assert events[-1]["outcome"] == "expired"
    assert rec["observer"].paid == 0.0 and world.stats.refused_transfers == 1


def test_rejected_offer_makes_no_contract() -> None:
    events: list[dict[str, Any]] = []
    obs = Scripted("observer", [E], offer={"mentor": "mentor", "price": 0.1})
    men = Scripted("mentor", [E], accept=False)
    world = make_world(obs, men, events)
    world.play(0)
    assert [e["type"] for e in events] == ["offer", "reject"]
    assert events[1]["reason"] == "price_too_low"


def test_invalid_actions_are_counted_noops() -> None:
    events: list[dict[str, Any]] = []
    obs, men = Scripted("observer", [7, "x", E]), Scripted("mentor", [None, E])
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    # 7 is out of range and "x" is not an action: two no-ops, then three steps east
    assert (rec["observer"].noops, rec["mentor"].noops, world.stats.noops) == (2, 1, 3)
    assert obs.ends[0].histories["observer"] == (0, 0, 0, 1, 2, 3)
    assert obs.ends[0].histories["mentor"] == (1, 1, 2, 3)


def test_bad_offer_report_is_dropped_and_counted() -> None:
    events: list[dict[str, Any]] = []
    obs = Scripted("observer", [E], offer={"mentor": "mentor", "price": -1.0})
    men = Scripted("mentor", [E], accept=True)
    world = make_world(obs, men, events)
    world.play(0)
    assert [e["type"] for e in events] == ["bad_report"]
    assert "price" in events[0]["reason"]
    assert world.stats.bad_reports == 1


def test_same_seed_same_game() -> None:
    domain = parse_map(CORRIDOR.replace("failure: 0.0", "failure: 0.6"))

    def play(seed: int) -> tuple[tuple[int, ...], ...]:
        obs, men = Scripted("observer", [E]), Scripted("mentor", [E])
        world = World(
            domain,
            [Seat("observer", "observer", "observer"), Seat("mentor", "mentor", "mentor")],
            InProcessHub({"observer": obs, "mentor": men}),
            np.random.default_rng(seed),
            gamma=GAMMA,
            ledger=Ledger(["observer", "mentor"]),
        )
        for g in range(3):
            world.play(g)
        return tuple(h for e in obs.ends for h in e.histories.values())

    assert play(1) == play(1)
    assert play(1) != play(2)
