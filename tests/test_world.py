"""The world's game loop on a hand-checked corridor, with scripted brains.

Values below are computed by hand from the map: a 1×4 corridor ``O M . G`` with
deterministic moves (failure 0), step reward −0.1 and a terminal G worth 1.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agent.brain import Brain
from mdp.domain import parse_map
from protocol.messages import (
    Answer,
    Answers,
    Attestation,
    Event,
    GameEnd,
    GameEndReply,
    GameStart,
    Kind,
    Offer,
    OfferReply,
    Proposals,
    Reason,
    Settled,
    Settlement,
    StepRequest,
    Transfer,
    TransferReceipt,
)
from protocol.negotiation import State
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
        self.answers: list[OfferReply] = []

    def game_start(self, msg: GameStart) -> tuple[Offer, ...]:
        self.t = 0
        if self.offer is None:
            return ()
        o = dict(self.offer)
        s = o.pop("s", msg.states[self.name])  # default: its own state (Alg. 1)
        mentor = o.pop("mentor")
        return (
            Offer(f"{self.name}:g{msg.game}", msg.game, self.name, mentor, s, s % 4,
                  msg.states[mentor], **o),
        )  # fmt: skip

    def answer_offers(self, msg: Proposals) -> tuple[OfferReply, ...]:
        self.offers_seen.extend(msg.offers)
        reason = Reason.ACCEPTED if self.accept else Reason.PRICE_TOO_LOW
        return tuple(OfferReply(o, self.accept, reason) for o in msg.offers)

    def offers_answered(self, msg: Answers) -> tuple[Offer, ...]:
        self.answers.extend(msg.replies)
        return ()

    def act(self, msg: StepRequest) -> int:
        a = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return a  # type: ignore[no-any-return]

    def game_end(self, msg: GameEnd) -> GameEndReply:
        self.ends.append(msg)
        if self.pay is None:
            return GameEndReply(msg.run_id, msg.game, self.name)
        return GameEndReply(
            msg.run_id,
            msg.game,
            self.name,
            tuple(Transfer(c.contract_id, self.name, c.mentor, self.pay) for c in msg.contracts),
        )

    def settlement(self, msg: Settlement) -> None:
        self.settled.append(msg)


Events = list[Event]


def make_world(
    obs: Brain, men: Brain, events: Events, *, target: str = "start", domain: str = CORRIDOR
) -> World:
    hub = InProcessHub({"observer": obs, "mentor": men})
    ledger = Ledger(["observer", "mentor"])
    return World(
        parse_map(domain),
        [
            Seat("observer", "observer", Kind.OBSERVER, target=target),
            Seat("mentor", "mentor", Kind.MENTOR),
        ],
        hub,
        np.random.default_rng(0),
        run_id="run",
        gamma=GAMMA,
        ledger=ledger,
        endowment=10.0,
        on_event=lambda game, e: events.append(e),
    )


def types(events: Events) -> list[str]:
    return [type(e).__name__ for e in events]


def test_game_returns_histories_and_termination_by_hand() -> None:
    events: Events = []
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
    events: Events = []
    obs = Scripted("observer", [N], offer={"mentor": "mentor", "price": 0.5}, pay=0.5)
    men = Scripted("mentor", [W, E], accept=True)  # steps onto the observer's cell at t=1
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    assert types(events) == ["Offer", "Answer", "Contract", "Attestation", "Transfer", "Settled"]
    assert events[3] == Attestation("observer:g0", 1)
    assert events[-1] == Settled(events[2], State.HONORED, 0.5)  # type: ignore[arg-type]
    assert (rec["observer"].paid, rec["mentor"].received) == (0.5, 0.5)
    assert rec["observer"].net == pytest.approx(rec["observer"].env_return - 0.5)
    assert rec["mentor"].demonstrated == 1 and rec["observer"].honored == 1
    assert men.settled[0].settled[0].outcome is State.HONORED
    assert world.ledger.balance("mentor") == pytest.approx(10.0 + rec["mentor"].env_return + 0.5)
    assert world.ledger.total() == pytest.approx(0.0, abs=1e-12)


def test_offer_for_another_state_is_attested_at_that_cell() -> None:
    # the observer (at cell 0) asks for a visit of cell 3, G: the mentor steps E, E from
    # cell 1 and is on G at t=2, so the contract is due then and the payment is booked
    events: Events = []
    obs = Scripted("observer", [W], offer={"mentor": "mentor", "price": 0.5, "s": 3}, pay=0.5)
    men = Scripted("mentor", [E, E], accept=True)
    world = make_world(obs, men, events, target="goal")
    rec = {r.agent: r for r in world.play(0)}
    assert types(events) == ["Offer", "Answer", "Contract", "Attestation", "Transfer", "Settled"]
    offer = events[0]
    assert isinstance(offer, Offer) and (offer.s, offer.cell) == (3, 3)
    assert events[3] == Attestation("observer:g0", 2)
    assert (rec["observer"].paid, rec["mentor"].received) == (0.5, 0.5)


@pytest.mark.parametrize("s", [4, -1])
def test_offer_for_a_state_outside_the_observer_space_is_dropped(s: int) -> None:
    events: Events = []
    obs = Scripted("observer", [W], offer={"mentor": "mentor", "price": 0.5, "s": s})
    men = Scripted("mentor", [E], accept=True)
    world = make_world(obs, men, events, target="goal")
    world.play(0)
    assert types(events) == ["BadMessage"]
    assert "offer.s" in events[0].reason  # type: ignore[union-attr]
    assert [(r.accepted, r.reason) for r in obs.answers] == [(False, Reason.INVALID)]
    assert men.offers_seen == []  # never forwarded


def test_an_observer_that_buys_its_own_state_may_not_offer_another() -> None:
    # target = "start" (Alg. 1 as written): the world holds the observer to its own state
    events: Events = []
    obs = Scripted("observer", [W], offer={"mentor": "mentor", "price": 0.5, "s": 3})
    men = Scripted("mentor", [E, E], accept=True)
    world = make_world(obs, men, events)
    world.play(0)
    assert types(events) == ["BadMessage"]
    assert "expected the observer's state 0" in events[0].reason  # type: ignore[union-attr]


def test_cheating_is_settled_as_cheated() -> None:
    events: Events = []
    obs = Scripted("observer", [N], offer={"mentor": "mentor", "price": 0.5}, pay=None)
    men = Scripted("mentor", [W, E], accept=True)
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    assert isinstance(events[-1], Settled) and events[-1].outcome is State.CHEATED
    assert rec["observer"].cheated == 1 and rec["mentor"].received == 0.0
    assert men.settled[0].settled[0].outcome is State.CHEATED


def test_a_promise_beyond_the_payers_balance_is_invalid_or_counted_insolvent() -> None:
    """The observer holds 10. An offer of 50 is more than it can pay: the world answers it
    invalid and the mentor never sees it (a mentor takes the best offer: an unpayable
    one took it from honest observers for free). An offer of 9.95 it can cover when it
    is made, but the game's step costs (10 steps of -0.1, discounted: about -0.65) leave
    less: the payment it sends is refused, the contract cheated (the mentor was not
    paid), and counted insolvent, apart from a cheat that sends nothing."""
    events: Events = []
    obs = Scripted("observer", [N], offer={"mentor": "mentor", "price": 50.0}, pay=50.0)
    men = Scripted("mentor", [W, E], accept=True)
    world = make_world(obs, men, events)
    world.play(0)
    assert types(events)[0] == "BadMessage" and "Contract" not in types(events)
    assert "more than observer can pay: its balance 10 less 0 promised" in events[0].reason  # type: ignore[union-attr]
    assert obs.answers[0].reason is Reason.INVALID and men.offers_seen == []
    for pay, insolvent in ((9.95, 1), (None, 0)):
        events = []
        obs = Scripted("observer", [N], offer={"mentor": "mentor", "price": 9.95}, pay=pay)
        men = Scripted("mentor", [W, E], accept=True)
        world = make_world(obs, men, events)
        rec = {r.agent: r for r in world.play(0)}
        receipts = [(e.accepted, e.reason) for e in events if isinstance(e, TransferReceipt)]
        assert receipts == ([(False, "insufficient_balance")] if pay else [])
        assert isinstance(events[-1], Settled) and events[-1].outcome is State.CHEATED
        assert rec["observer"].cheated == 1 and world.stats.insolvent == insolvent


def test_a_transfer_in_anothers_name_is_refused_under_its_senders_name() -> None:
    """The observer's reply carries a transfer naming the mentor as its payer: refused
    (not_payer), and the receipt every agent gets names the observer, who signed it, not
    the mentor, who said nothing (a trust strategy reading receipts was misled)."""

    class Forger(Scripted):
        def game_end(self, msg: GameEnd) -> GameEndReply:
            forged = Transfer("observer:g0", "mentor", "observer", 0.5)
            return GameEndReply(msg.run_id, msg.game, self.name, (forged,))

    events: Events = []
    obs = Forger("observer", [N], offer={"mentor": "mentor", "price": 0.5})
    men = Scripted("mentor", [W, E], accept=True)
    world = make_world(obs, men, events)
    world.play(0)
    (receipt,) = [e for e in events if isinstance(e, TransferReceipt)]
    assert (receipt.payer, receipt.accepted, receipt.reason) == ("observer", False, "not_payer")
    assert men.settled[0].receipts == (receipt,)


def test_a_refused_transfers_id_reaches_the_events_as_printable_ascii() -> None:
    """A transfer's id is its sender's text; refused (no such contract), its receipt goes
    into every agent's Settlement and events.jsonl, whose JSON escapes only C0: a C1
    control (U+009B, a terminal's CSI), a bidi override or a newline is escaped there, a
    well-formed id is kept as it came."""
    bad = "observer:\x9b2J\u202eevil\n"

    class Prankster(Scripted):
        def game_end(self, msg: GameEnd) -> GameEndReply:
            made_up = (Transfer(bad, "observer", "mentor", 0.5),
                       Transfer("observer:nope", "observer", "mentor", 0.5))  # fmt: skip
            return GameEndReply(msg.run_id, msg.game, self.name, made_up)

    events: Events = []
    world = make_world(Prankster("observer", [N]), Scripted("mentor", [W, E]), events)
    world.play(0)
    ids = [e.contract_id for e in events if isinstance(e, TransferReceipt)]
    assert ids == ["observer:\\x9b2J\\u202eevil\\n", "observer:nope"]
    assert all(i.isascii() and i.isprintable() for i in ids)


def test_payment_not_due_when_mentor_never_passes() -> None:
    events: Events = []
    obs = Scripted("observer", [N], offer={"mentor": "mentor", "price": 0.5}, pay=0.5)
    men = Scripted("mentor", [E], accept=True)  # walks away to G
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    refused = [e for e in events if isinstance(e, TransferReceipt)]
    assert [(e.accepted, e.reason) for e in refused] == [(False, "not_due")]
    assert isinstance(events[-1], Settled) and events[-1].outcome is State.EXPIRED
    assert rec["observer"].paid == 0.0 and world.stats.refused_transfers == 1


def test_rejected_offer_makes_no_contract() -> None:
    events: Events = []
    obs = Scripted("observer", [E], offer={"mentor": "mentor", "price": 0.1})
    men = Scripted("mentor", [E], accept=False)
    world = make_world(obs, men, events)
    world.play(0)
    assert types(events) == ["Offer", "Answer"]
    assert events[1] == Answer("observer:g0", False, Reason.PRICE_TOO_LOW)
    assert [r.offer for r in obs.answers] == [events[0]]  # the observer hears the answer


def test_invalid_actions_are_counted_noops() -> None:
    events: Events = []
    obs, men = Scripted("observer", [7, "x", E]), Scripted("mentor", [None, E])
    world = make_world(obs, men, events)
    rec = {r.agent: r for r in world.play(0)}
    # 7 is out of range and "x" is not an action: two no-ops, then three steps east
    assert (rec["observer"].noops, rec["mentor"].noops, world.stats.noops) == (2, 1, 3)
    assert obs.ends[0].histories["observer"] == (0, 0, 0, 1, 2, 3)
    assert obs.ends[0].histories["mentor"] == (1, 1, 2, 3)


def test_bad_offer_report_is_dropped_and_counted() -> None:
    events: Events = []
    obs = Scripted("observer", [E], offer={"mentor": "mentor", "price": -1.0})
    men = Scripted("mentor", [E], accept=True)
    world = make_world(obs, men, events)
    world.play(0)
    assert types(events) == ["BadMessage"]
    assert "price" in events[0].reason  # type: ignore[union-attr]
    assert world.stats.bad_offers == 1


def test_same_seed_same_game() -> None:
    domain = parse_map(CORRIDOR.replace("failure: 0.0", "failure: 0.6"))

    def play(seed: int) -> tuple[tuple[int, ...], ...]:
        obs, men = Scripted("observer", [E]), Scripted("mentor", [E])
        world = World(
            domain,
            [Seat("observer", "observer", Kind.OBSERVER), Seat("mentor", "mentor", Kind.MENTOR)],
            InProcessHub({"observer": obs, "mentor": men}),
            np.random.default_rng(seed),
            run_id="run",
            gamma=GAMMA,
            ledger=Ledger(["observer", "mentor"]),
            endowment=0.0,
        )
        for g in range(3):
            world.play(g)
        return tuple(h for e in obs.ends for h in e.histories.values())

    assert play(1) == play(1)
    assert play(1) != play(2)
