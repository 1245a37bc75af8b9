"""The world brokers every offer (world_server.game, phase 1), checked with scripted brains.

On the hand-checked corridor of test_world (``O M . G``, deterministic moves): what the
world forwards, to whom and in which order, what it answers itself, and what it records,
whatever the agents claim. Expected values follow from the rules in the module docstring
of ``world_server.game`` and docs/PROTOCOL.md, not from running the code.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import msgspec
import numpy as np
import pytest
from test_world import CORRIDOR, GAMMA, E, N, Scripted

from agent.brain import Brain
from mdp.domain import parse_map
from protocol.messages import (
    Answer,
    Answers,
    BadMessage,
    Contract,
    Event,
    GameEnd,
    GameEndReply,
    GameStart,
    Kind,
    Offer,
    OfferReply,
    Proposals,
    Reason,
)
from world_server.game import MAX_OFFERS_PER_GAME, Seat, World
from world_server.ledger import Ledger
from world_server.ports import InProcessHub

Answerer = Callable[[Proposals], tuple[OfferReply, ...]]


class Mentor(Brain):
    """A mentor whose answers are scripted by a function; it records what it was proposed."""

    def __init__(self, name: str, answer: Answerer | None = None) -> None:
        super().__init__(name)
        self.proposals: list[Proposals] = []
        self.answer = answer or (
            lambda p: tuple(OfferReply(o, True, Reason.ACCEPTED) for o in p.offers)
        )

    def answer_offers(self, msg: Proposals) -> tuple[OfferReply, ...]:
        self.proposals.append(msg)
        return self.answer(msg)

    def act(self, msg: object) -> int:
        return E


class Prober(Scripted):
    """An observer that offers ``first`` at game start and ``then(answers)`` afterwards."""

    def __init__(
        self,
        name: str,
        first: Callable[[GameStart], tuple[Offer, ...]],
        then: Callable[[Answers], tuple[Offer, ...]] | None = None,
    ) -> None:
        super().__init__(name, [N])
        self.first, self.then = first, then or (lambda a: ())

    def game_start(self, msg: GameStart) -> tuple[Offer, ...]:
        return self.first(msg)

    def offers_answered(self, msg: Answers) -> tuple[Offer, ...]:
        self.answers.extend(msg.replies)
        return self.then(msg)


def offer(msg: GameStart, sender: str, mentor: str = "mentor", **kw: object) -> Offer:
    """A valid offer of ``sender`` for its own state (Alg. 1), with overrides."""
    observer = sender
    s = msg.states[observer]
    terms: dict[str, object] = {
        "contract_id": f"{observer}:{mentor}-g{msg.game}", "game": msg.game,
        "observer": observer, "mentor": mentor, "s": s, "cell": s % 4,
        "s_m": msg.states.get(mentor, 0), "price": 0.5, "probe": 0,
    }  # fmt: skip
    terms.update(kw)
    return Offer(**terms)  # type: ignore[arg-type]


def world(
    brains: Sequence[Brain], kinds: dict[str, Kind], **settings: dict[str, Any]
) -> tuple[World, list[Event]]:
    """A world of ``brains`` on the corridor; ``settings``: agent -> Seat fields (what the
    world enforces of its settings: offers, ask_only, responds)."""
    events: list[Event] = []
    seats = [
        Seat(
            b.name,
            "mentor" if kinds[b.name] is Kind.MENTOR else "observer",
            kinds[b.name],
            **settings.get(b.name, {}),
        )
        for b in brains
    ]
    w = World(
        parse_map(CORRIDOR), seats, InProcessHub({b.name: b for b in brains}),
        np.random.default_rng(0), run_id="run", gamma=GAMMA,
        ledger=Ledger([b.name for b in brains]), endowment=10.0,
        on_event=lambda game, e: events.append(e),
    )  # fmt: skip
    return w, events


OBS, MEN = Kind.OBSERVER, Kind.MENTOR


def answers(events: Sequence[Event]) -> list[tuple[str, bool, Reason]]:
    return [(e.contract_id, e.accepted, e.reason) for e in events if isinstance(e, Answer)]


def contracts(events: Sequence[Event]) -> list[str]:
    return [e.contract_id for e in events if isinstance(e, Contract)]


@pytest.mark.parametrize(
    "cid",
    ["obs_a:1\ng0   transfer  mentor -> obs_a  500.00\x1b[2K", "obs_a:", "obs_a:" + "x" * 201],
)
def test_a_contract_id_that_could_forge_a_log_line_is_invalid(cid: str) -> None:
    """A newline or a terminal escape in an id would print a fake line in ``ail watch``
    and in every log: such an offer (or an empty or overlong id) is answered invalid."""
    a = Prober("obs_a", lambda m: (offer(m, "obs_a", contract_id=cid),))
    men = Mentor("mentor")
    w, events = world([a, men], {"obs_a": OBS, "mentor": MEN})
    w.play(0)
    assert men.proposals == [] and [r.reason for r in a.answers] == [Reason.INVALID]
    (bad,) = [e for e in events if isinstance(e, BadMessage)]
    assert "\n" not in bad.reason and "\x1b" not in bad.reason  # the repr: escaped


# ------------------------------------------------------------ order and consistency


def test_an_observer_cannot_squat_another_observers_contract_ids() -> None:
    """Ids are unique within a game; were they one namespace, obs_a (seated first) could
    send cheap offers under obs_b's predictable ids so that obs_b's own offers come back
    ``invalid`` (duplicate) and are booked as obs_b's fault. Every id is ``<observer>:``:
    the squatter's offers are its own invalid ones, the victim's reach the mentor."""
    squat = "obs_b:mentor-g0"  # what obs_b will use (offer() below)
    a = Prober("obs_a", lambda m: (offer(m, "obs_a", contract_id=squat, price=0.01),))
    b = Prober("obs_b", lambda m: (offer(m, "obs_b"),))
    men = Mentor("mentor")
    w, events = world([a, b, men], {"obs_a": OBS, "obs_b": OBS, "mentor": MEN})
    w.play(0)
    (p,) = men.proposals
    assert [(o.observer, o.contract_id) for o in p.offers] == [("obs_b", squat)]
    assert contracts(events) == [squat]
    bad = [e for e in events if isinstance(e, BadMessage)]
    assert [(e.agent, e.reason) for e in bad] == [
        (
            "obs_a",
            f"offer.contract_id is {squat!r}, expected 'obs_a:' then 1-200 of A-Z a-z 0-9 _ . : -",
        )
    ]
    assert [(r.accepted, r.reason) for r in a.answers] == [(False, Reason.INVALID)]


def test_two_observers_one_mentor_in_seat_order_and_one_sale_per_game() -> None:
    """Both offers reach the mentor in ONE proposal, in seat order; the mentor (here one
    that accepts everything) sells one visit: the second acceptance is answered busy."""
    a = Prober("obs_a", lambda m: (offer(m, "obs_a"),))
    b = Prober("obs_b", lambda m: (offer(m, "obs_b"),))
    men = Mentor("mentor")
    w, events = world([b, men, a], {"obs_a": OBS, "obs_b": OBS, "mentor": MEN})  # seats b, a
    w.play(0)
    (p,) = men.proposals
    assert [o.observer for o in p.offers] == ["obs_b", "obs_a"]
    assert answers(events) == [
        ("obs_b:mentor-g0", True, Reason.ACCEPTED),
        ("obs_a:mentor-g0", False, Reason.BUSY),
    ]
    assert contracts(events) == ["obs_b:mentor-g0"]
    assert [(r.accepted, r.reason) for r in a.answers] == [(False, Reason.BUSY)]
    assert [(r.accepted, r.reason) for r in b.answers] == [(True, Reason.ACCEPTED)]
    assert w.stats.overaccepted == 1  # the world's busy, not the mentor's


def test_a_mentor_that_accepted_in_an_earlier_round_is_busy_for_the_rest_of_the_game() -> None:
    a = Prober("obs_a", lambda m: (offer(m, "obs_a"),))

    # obs_b's first offer is refused on price; its probe arrives in round 2
    def probe(ans: Answers) -> tuple[Offer, ...]:
        (r,) = ans.replies
        if r.reason is not Reason.PRICE_TOO_LOW:
            return ()
        return (msgspec.structs.replace(r.offer, contract_id="obs_b:b2", price=0.9, probe=1),)

    b = Prober("obs_b", lambda m: (offer(m, "obs_b", price=0.1),), probe)

    def mentor(p: Proposals) -> tuple[OfferReply, ...]:
        return tuple(
            OfferReply(
                o, o.price >= 0.5, Reason.ACCEPTED if o.price >= 0.5 else Reason.PRICE_TOO_LOW
            )
            for o in p.offers
        )

    men = Mentor("mentor", mentor)
    w, events = world([a, b, men], {"obs_a": OBS, "obs_b": OBS, "mentor": MEN})
    w.play(0)
    assert [[o.contract_id for o in p.offers] for p in men.proposals] == [
        ["obs_a:mentor-g0", "obs_b:mentor-g0"],
        ["obs_b:b2"],
    ]
    assert answers(events) == [
        ("obs_a:mentor-g0", True, Reason.ACCEPTED),
        ("obs_b:mentor-g0", False, Reason.PRICE_TOO_LOW),
        ("obs_b:b2", False, Reason.BUSY),  # the mentor's own yes, overruled: one visit per game
    ]
    assert contracts(events) == ["obs_a:mentor-g0"]
    assert w.stats.overaccepted == 1


def test_each_mentor_gets_only_its_own_offers() -> None:
    a = Prober("obs_a", lambda m: (offer(m, "obs_a", "m1"), offer(m, "obs_a", "m2")))
    m1, m2 = Mentor("m1"), Mentor("m2")
    w, events = world([a, m1, m2], {"obs_a": OBS, "m1": MEN, "m2": MEN})
    w.play(0)
    assert [o.mentor for p in m1.proposals for o in p.offers] == ["m1"]
    assert [o.mentor for p in m2.proposals for o in p.offers] == ["m2"]
    assert contracts(events) == ["obs_a:m1-g0", "obs_a:m2-g0"]


# ------------------------------------------------------------- what the world refuses


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"observer": "obs_b"}, "expected the sender 'obs_a'"),
        ({"mentor": "obs_b", "s_m": 0}, "not another agent that mentors"),
        ({"mentor": "ghost"}, "not another agent that mentors"),
        ({"game": 3}, "offer.game is 3, expected 0"),
        ({"s": 1}, "expected the observer's state 0"),
        ({"s_m": 0}, "expected the mentor's state"),
        ({"cell": 2}, "expected the cell of s"),
        ({"price": 0.0}, "offer.price must be a finite number > 0"),
        ({"probe": 1}, "offer.probe is 1, expected 0"),
    ],
)
def test_an_invalid_offer_is_answered_invalid_by_the_world_and_never_forwarded(
    change: dict[str, object], why: str
) -> None:
    a = Prober("obs_a", lambda m: (offer(m, "obs_a", **change),))
    b = Prober("obs_b", lambda m: ())
    men = Mentor("mentor")
    w, events = world([a, b, men], {"obs_a": OBS, "obs_b": OBS, "mentor": MEN})
    w.play(0)
    assert men.proposals == []
    (bad,) = [e for e in events if isinstance(e, BadMessage)]
    assert (bad.agent, bad.what) == ("obs_a", "offer") and why in bad.reason
    assert [(r.accepted, r.reason) for r in a.answers] == [(False, Reason.INVALID)]
    assert contracts(events) == [] and w.stats.bad_offers == 1


def test_duplicate_ids_are_invalid() -> None:
    a = Prober("obs_a", lambda m: (offer(m, "obs_a"), offer(m, "obs_a", probe=1)))
    men = Mentor(
        "mentor", lambda p: tuple(OfferReply(o, False, Reason.PRICE_TOO_LOW) for o in p.offers)
    )
    w, events = world([a, men], {"obs_a": OBS, "mentor": MEN})
    w.play(0)
    assert [o.contract_id for p in men.proposals for o in p.offers] == ["obs_a:mentor-g0"]
    (bad,) = [e.reason for e in events if isinstance(e, BadMessage)]
    assert "duplicate contract_id 'obs_a:mentor-g0'" in bad


def test_an_observer_that_never_stops_offering_is_cut_off_at_the_cap() -> None:
    """Offers past the cap (valid or not) are dropped unanswered, the ones before it are
    answered, no further offer is taken: the game goes on."""
    count = iter(range(10**6))

    def again(ans: Answers | GameStart) -> tuple[Offer, ...]:
        return tuple(
            Offer(f"obs_a:x{next(count)}", 0, "obs_a", "mentor", 0, 0, 1, 0.5, 99) for _ in range(3)
        )

    a = Prober("obs_a", again, again)  # probe 99: every offer is invalid
    men = Mentor("mentor")
    w, events = world([a, men], {"obs_a": OBS, "mentor": MEN})
    w.play(0)
    assert men.proposals == []
    bad = [e.reason for e in events if isinstance(e, BadMessage)]
    assert len(bad) == MAX_OFFERS_PER_GAME + 1 and "the rest dropped" in bad[-1]
    # rounds of 3: the 22nd brings offers 64 to 66 and crosses the cap: the 64th is
    # answered with the 63 before it, 65 and 66 are not, and no 23rd round is played
    assert len(a.answers) == MAX_OFFERS_PER_GAME
    assert [r.offer.contract_id for r in a.answers] == [f"obs_a:x{i}" for i in range(64)]


# ------------------------------------------------------ what the world believes of a mentor


def _forged(change: dict[str, object]) -> Answerer:
    def answer(p: Proposals) -> tuple[OfferReply, ...]:
        out = []
        for o in p.offers:
            terms = {k: v for k, v in change.items() if k in Offer.__struct_fields__}
            rest = {k: v for k, v in change.items() if k not in terms}
            forged = msgspec.structs.replace(o, **terms)  # type: ignore[arg-type]
            reply = OfferReply(forged, True, Reason.ACCEPTED)
            out.append(msgspec.structs.replace(reply, **rest))  # type: ignore[arg-type]
        return tuple(out)

    return answer


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"price": 5.0}, "other terms than the offer"),  # a changed price
        ({"observer": "obs_b"}, "other terms than the offer"),  # for another observer
        ({"mentor": "m2"}, "other terms than the offer"),  # in another mentor's name
        ({"game": 7}, "other terms than the offer"),  # an acceptance of another game
        ({"reason": Reason.PRICE_TOO_LOW}, "accepted=True with reason price_too_low"),
        ({"reason": Reason.TIMEOUT, "accepted": False}, "only the world answers timeout"),
    ],
)
def test_an_answer_that_is_not_to_the_offer_forwarded_makes_no_contract(
    change: dict[str, object], why: str
) -> None:
    a = Prober("obs_a", lambda m: (offer(m, "obs_a"),))
    men = Mentor("mentor", _forged(change))
    w, events = world([a, men], {"obs_a": OBS, "mentor": MEN})
    rec = {r.agent: r for r in w.play(0)}
    assert contracts(events) == []
    (bad,) = [e for e in events if isinstance(e, BadMessage)]
    assert (bad.agent, bad.what) == ("mentor", "replies") and why in bad.reason
    assert answers(events) == [("obs_a:mentor-g0", False, Reason.TIMEOUT)]
    assert (rec["obs_a"].accepted, rec["mentor"].accepted) == (0, 0)


def test_missing_and_surplus_answers() -> None:
    a = Prober("obs_a", lambda m: (offer(m, "obs_a", "m1"),))
    b = Prober("obs_b", lambda m: (offer(m, "obs_b", "m1"),))
    m1 = Mentor("m1", lambda p: (OfferReply(p.offers[0], True, Reason.ACCEPTED),))  # one of two
    w, events = world([a, b, m1], {"obs_a": OBS, "obs_b": OBS, "m1": MEN})
    w.play(0)
    assert answers(events) == [
        ("obs_a:m1-g0", True, Reason.ACCEPTED),
        ("obs_b:m1-g0", False, Reason.TIMEOUT),
    ]
    assert [e.reason for e in events if isinstance(e, BadMessage)] == ["1 answers to 2 offers"]


# ------------------------------------------------- a real mentor takes the best offer

LANE = CORRIDOR.replace("OM.G", "M....G\n    O.....").replace("1x4 corridor", "2x6 lane")


def real_mentor() -> tuple[Brain, int]:
    """The shipped agent as a pure mentor (exact Alg. 2) on the lane, welcomed; its
    start state. Its own route runs east along the top row to G (deterministic moves)."""
    from agent.brain import build_agent
    from ail.config import AgentConfig, ExperimentConfig
    from ail.session import welcomes

    mentor = AgentConfig(name="mentor", kind=MEN, mentor=msgspec.convert(
        {"acceptance": "exact"}, type=type(AgentConfig(name="x", kind=MEN).mentor)))  # fmt: skip
    agents = (AgentConfig(name="obs_a", kind=OBS, role="observer"),
              AgentConfig(name="obs_b", kind=OBS, role="observer"), mentor)  # fmt: skip
    domain = parse_map(LANE)
    cfg = ExperimentConfig(name="lane", domain="lane", games=1, agents=agents, gamma=GAMMA)
    brain = build_agent(mentor)
    brain.welcome(welcomes(cfg, domain, agents, "run", 1)["mentor"])
    (s_m,) = domain.starts("mentor")[0]
    return brain, int(s_m)


def proposal(s_m: int, *terms: tuple[str, int, float]) -> Proposals:
    """Offers of (observer, cell, price) for visits of top-row cells, in this order."""
    offers = tuple(
        Offer(f"{o}:c{cell}", 0, o, "mentor", 6 + cell, cell, s_m, price, 0)
        for o, cell, price in terms
    )  # s = the observer's state on the bottom row below the cell: any valid state
    return Proposals("run", 0, offers)


@pytest.mark.parametrize(
    ("terms", "winner"),
    [
        # the same cell: the higher payment is worth more (γ^k·p with the same k)
        ((("obs_a", 3, 0.5), ("obs_b", 3, 2.0)), "obs_b:c3"),
        ((("obs_b", 3, 2.0), ("obs_a", 3, 0.5)), "obs_b:c3"),
        # the same price: the cell reached first is worth more (γ^1·p > γ^3·p)
        ((("obs_a", 3, 1.0), ("obs_b", 1, 1.0)), "obs_b:c1"),
        # equal worth: the world's order decides
        ((("obs_a", 2, 1.0), ("obs_b", 2, 1.0)), "obs_a:c2"),
    ],
)
def test_a_mentor_takes_the_best_acceptable_offer_of_a_round(
    terms: tuple[tuple[str, int, float], ...], winner: str
) -> None:
    """Both offers are for cells on the mentor's own route (it accepts either); it takes
    the one whose two-phase re-plan is worth most and answers the other busy."""
    brain, s_m = real_mentor()
    brain.game_start(GameStart("run", 0, {"obs_a": 6, "obs_b": 7, "mentor": s_m}))
    replies = brain.answer_offers(proposal(s_m, *terms))
    got = {r.offer.contract_id: (r.accepted, r.reason) for r in replies}
    assert got[winner] == (True, Reason.ACCEPTED)
    assert [v for k, v in got.items() if k != winner] == [(False, Reason.BUSY)]
    # and it stays sold for the rest of the game
    (again,) = brain.answer_offers(proposal(s_m, ("obs_a", 4, 9.0)))
    assert (again.accepted, again.reason) == (False, Reason.BUSY)


# ------------------------------------------------- what the world enforces of the settings


def test_answers_come_in_the_order_the_observer_made_its_offers() -> None:
    """Invalid ones (answered by the world at once) and forwarded ones (answered by their
    mentors, proposed mentor by mentor) back in the observer's own order."""
    a = Prober("obs_a", lambda m: (
        offer(m, "obs_a", "m2"),
        offer(m, "obs_a", "m1", contract_id="obs_a:bad", price=0.0),  # invalid: no price
        offer(m, "obs_a", "m1"),
    ))  # fmt: skip
    m1, m2 = Mentor("m1"), Mentor("m2")
    w, _ = world([a, m1, m2], {"obs_a": OBS, "m1": MEN, "m2": MEN})
    w.play(0)
    assert [(r.offer.contract_id, r.reason) for r in a.answers] == [
        ("obs_a:m2-g0", Reason.ACCEPTED),
        ("obs_a:bad", Reason.INVALID),
        ("obs_a:m1-g0", Reason.ACCEPTED),
    ]


@pytest.mark.parametrize(
    ("settings", "why"),
    [
        ({"offers": False}, "observer.offers is false"),
        ({"ask_only": ("m2",)}, "not in observer.ask_only ['m2']"),
    ],
)
def test_an_observer_cannot_offer_against_its_own_settings(
    settings: dict[str, object], why: str
) -> None:
    """An agent written elsewhere may ignore observer.offers or observer.ask_only: the
    world answers such an offer ``invalid`` and never forwards it."""
    a = Prober("obs_a", lambda m: (offer(m, "obs_a", "m1"),))
    m1, m2 = Mentor("m1"), Mentor("m2")
    w, events = world([a, m1, m2], {"obs_a": OBS, "m1": MEN, "m2": MEN}, obs_a=settings)
    w.play(0)
    assert m1.proposals == [] and contracts(events) == []
    bad = [e.reason for e in events if isinstance(e, BadMessage)]
    assert len(bad) == 1 and why in bad[0], bad
    assert [r.reason for r in a.answers] == [Reason.INVALID]


def test_a_control_mentor_that_accepts_anyway_makes_no_contract() -> None:
    """mentor.responds = false is the paper's control: a mentor that accepts regardless
    (written elsewhere) has its answer replaced by ``timeout`` and recorded, so the
    control condition never holds a contract."""
    a = Prober("obs_a", lambda m: (offer(m, "obs_a"),))
    men = Mentor("mentor")  # accepts everything
    w, events = world([a, men], {"obs_a": OBS, "mentor": MEN}, mentor={"responds": False})
    w.play(0)
    assert len(men.proposals) == 1 and contracts(events) == []
    assert answers(events) == [("obs_a:mentor-g0", False, Reason.TIMEOUT)]
    (bad,) = [e for e in events if isinstance(e, BadMessage)]
    assert bad.agent == "mentor" and "mentor.responds is false" in bad.reason
    ignoring = Mentor("mentor", lambda p: tuple(OfferReply(o, False, Reason.IGNORES_OFFERS)
                                                for o in p.offers))  # fmt: skip
    a = Prober("obs_a", lambda m: (offer(m, "obs_a"),))
    w, events = world([a, ignoring], {"obs_a": OBS, "mentor": MEN}, mentor={"responds": False})
    w.play(0)  # the honest control mentor: its answer stands, nothing is recorded
    assert answers(events) == [("obs_a:mentor-g0", False, Reason.IGNORES_OFFERS)]
    assert not [e for e in events if isinstance(e, BadMessage)]


# ------------------------------------------------------------- what an agent reports


class Reporter(Scripted):
    """An observer whose GameEndReply reports the given metrics and maps."""

    def __init__(
        self, name: str, metrics: dict[str, float], maps: dict[str, tuple[float, ...]]
    ) -> None:
        super().__init__(name, [N])
        self.metrics, self.maps = metrics, maps

    def game_end(self, msg: GameEnd) -> GameEndReply:
        return GameEndReply(msg.run_id, msg.game, self.name, (), self.metrics, self.maps)


CELLS = 4  # the corridor's states for every role: 4 cells, no flags
GOOD_MAPS = {"vod": (0.0, 0.5, float("nan"), 1.0), "x.y:z-1": (1.0,) * CELLS}


@pytest.mark.parametrize(
    ("record", "metrics", "maps", "kept_metrics", "kept_maps"),
    [
        (True, {"vod": 1.0}, GOOD_MAPS, True, True),
        (False, {"vod": 1.0}, GOOD_MAPS, True, False),  # maps of a game nobody recorded
        (True, {"vod": 1.0}, {**GOOD_MAPS, "regret": (0.0,) * (CELLS - 1)}, True, False),
        (True, {"vod": 1.0}, {**GOOD_MAPS, "regret": (0.0,) * (CELLS + 1)}, True, False),
        (True, {"a b": 1.0}, GOOD_MAPS, False, True),  # no column holds a space
        (True, {"x" * 65: 1.0}, GOOD_MAPS, False, True),
        (True, {f"m{i}": 1.0 for i in range(65)}, GOOD_MAPS, False, True),  # 65 > 64
        (True, {"vod": 1.0}, {f"m{i}": (0.0,) * CELLS for i in range(65)}, True, False),
        (True, {"vod": 1.0}, {"\n": (0.0,) * CELLS}, True, False),
    ],
)
def test_the_world_keeps_only_well_formed_reports(
    record: bool,
    metrics: dict[str, float],
    maps: dict[str, tuple[float, ...]],
    kept_metrics: bool,
    kept_maps: bool,
) -> None:
    """Metrics and maps go into the results only well formed: names a column can hold,
    at most 64 of each, maps only when asked for and one value per state; one rogue
    reply cannot grow the results without bound or break their writer."""
    w, events = world([Reporter("observer", metrics, maps), Mentor("mentor")],
                      {"observer": OBS, "mentor": MEN})  # fmt: skip
    rec = {r.agent: r for r in w.play(0, record=record)}
    assert rec["observer"].metrics == (metrics if kept_metrics else {})
    assert (rec["observer"].maps.keys() == maps.keys()) is kept_maps
    bad = [e.what for e in events if isinstance(e, BadMessage)]
    want = [w for w, kept in (("metrics", kept_metrics), ("maps", kept_maps)) if not kept]
    assert bad == want and w.stats.bad_reports == len(want)


def test_a_report_refused_for_its_name_says_which_name() -> None:
    """The BadMessage names the offending key, not how many keys there were."""
    w, events = world([Reporter("observer", {"vod": 1.0, "a b": 2.0}, {}), Mentor("mentor")],
                      {"observer": OBS, "mentor": MEN})  # fmt: skip
    w.play(0, record=False)
    (bad,) = [e.reason for e in events if isinstance(e, BadMessage)]
    assert "got 'a b'" in bad, bad


def test_a_pure_mentors_offers_are_refused_and_said_not_dropped_silently() -> None:
    """A mentor written elsewhere answers GameStart with offers of its own: a pure mentor
    makes none, so they are never forwarded, and the world says so (a BadMessage, counted
    in ``bad_offers``), as it does for an observer's offers against its settings; they
    vanished without a trace before (clean-room review, session 13)."""

    class Offering(Mentor):
        def game_start(self, msg: GameStart) -> tuple[Offer, ...]:
            return (offer(msg, "obs_a", "mentor", contract_id="mentor:x"),)

    a, men = Prober("obs_a", lambda m: ()), Offering("mentor")
    w, events = world([a, men], {"obs_a": OBS, "mentor": MEN})
    w.play(0)
    (bad,) = [e for e in events if isinstance(e, BadMessage)]
    assert (bad.agent, bad.what) == ("mentor", "offer") and "pure mentor" in bad.reason
    assert w.stats.bad_offers == 1 and men.proposals == [] and contracts(events) == []
