"""The contract state machine against a hand-written list of its legal moves, and errors."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import protocol.negotiation as negotiation_module
from mdp.registry import Registry, UnknownNameError
from protocol import codec
from protocol.errors import (
    MAX_REPR,
    InvalidValueError,
    LocalProtocolError,
    ProtocolError,
    RemoteProtocolError,
    check_int,
    check_name,
    check_probability,
    check_real,
    describe,
)
from protocol.messages import Contract
from protocol.negotiation import (
    ACCEPTED_STATES,
    SETTLED_STATES,
    TERMINAL_STATES,
    TRANSITIONS,
    Event,
    IllegalTransitionError,
    Negotiation,
    State,
    Strategy,
    make_strategy,
    overpays,
    paid_in_full,
    settlement_event,
    strategy_parameters,
)

PRICE = 0.75
CONTRACT = Contract("c1", "obs", "men", game=4, s=17, s_m=3, price=PRICE, cell=17)

# Written from docs/DESIGN.md §2 and the task, not read off TRANSITIONS.
HAND_LEGAL: Mapping[tuple[State, Event], State] = {
    (State.DRAFT, Event.OFFER): State.OFFERED,
    (State.OFFERED, Event.ACCEPT): State.ACCEPTED,
    (State.OFFERED, Event.REJECT): State.REJECTED,
    (State.OFFERED, Event.TIMEOUT): State.TIMED_OUT,
    (State.ACCEPTED, Event.ATTEST): State.ATTESTED,
    (State.ACCEPTED, Event.EXPIRE): State.EXPIRED,
    (State.ATTESTED, Event.PAY): State.HONORED,
    (State.ATTESTED, Event.SETTLE_UNPAID): State.CHEATED,
}

# The detail each event is fed with in these tests (PAY must carry the full price).
DETAIL: Mapping[Event, dict[str, object]] = {
    Event.OFFER: {"step": 0},
    Event.ACCEPT: {"step": 1},
    Event.REJECT: {"reason": "distrust"},
    Event.TIMEOUT: {},
    Event.ATTEST: {"step": 9},
    Event.EXPIRE: {"step": 150},
    Event.PAY: {"paid": PRICE},
    Event.SETTLE_UNPAID: {"paid": 0.25},
}

# How to reach each state from DRAFT.
PATHS: Mapping[State, tuple[Event, ...]] = {
    State.DRAFT: (),
    State.OFFERED: (Event.OFFER,),
    State.ACCEPTED: (Event.OFFER, Event.ACCEPT),
    State.REJECTED: (Event.OFFER, Event.REJECT),
    State.TIMED_OUT: (Event.OFFER, Event.TIMEOUT),
    State.ATTESTED: (Event.OFFER, Event.ACCEPT, Event.ATTEST),
    State.EXPIRED: (Event.OFFER, Event.ACCEPT, Event.EXPIRE),
    State.HONORED: (Event.OFFER, Event.ACCEPT, Event.ATTEST, Event.PAY),
    State.CHEATED: (Event.OFFER, Event.ACCEPT, Event.ATTEST, Event.SETTLE_UNPAID),
}


def drive(state: State, contract: Contract = CONTRACT) -> Negotiation:
    n = Negotiation(contract)
    for event in PATHS[state]:
        n.handle(event, **DETAIL[event])
    assert n.state is state
    return n


ALL_PAIRS = list(itertools.product(State, Event))
TABLE_LEGAL = {(s, e) for s, out in TRANSITIONS.items() for e in out}
ILLEGAL = sorted(
    {p for p in ALL_PAIRS if p not in HAND_LEGAL} | {p for p in ALL_PAIRS if p not in TABLE_LEGAL}
)


# ------------------------------------------------------------------ the table


def test_table_is_the_hand_written_list() -> None:
    flat = {(s, e): nxt for s, out in TRANSITIONS.items() for e, nxt in out.items()}
    assert flat == dict(HAND_LEGAL)
    assert set(TRANSITIONS) == set(State)


def test_illegal_pair_count_by_hand() -> None:
    # 9 states x 8 events = 72 pairs, 8 of them legal.
    assert len(ALL_PAIRS) == 72
    assert len(ILLEGAL) == 64


def test_state_sets_by_hand() -> None:
    assert {State.REJECTED, State.TIMED_OUT, State.EXPIRED, State.HONORED, State.CHEATED} == (
        TERMINAL_STATES
    )
    assert {State.HONORED, State.CHEATED} == SETTLED_STATES
    assert {
        State.ACCEPTED,
        State.ATTESTED,
        State.EXPIRED,
        State.HONORED,
        State.CHEATED,
    } == ACCEPTED_STATES


def test_the_table_cannot_be_mutated() -> None:
    with pytest.raises(TypeError):
        TRANSITIONS[State.DRAFT][Event.ACCEPT] = State.HONORED  # type: ignore[index]
    with pytest.raises(TypeError):
        TRANSITIONS[State.HONORED] = {}  # type: ignore[index]


@pytest.mark.parametrize(("pair", "target"), list(HAND_LEGAL.items()), ids=str)
def test_every_legal_transition(pair: tuple[State, Event], target: State) -> None:
    state, event = pair
    n = drive(state)
    before = n.history
    assert n.handle(event, **DETAIL[event]) is target
    assert n.state is target
    assert n.history[:-1] == before
    assert n.history[-1].event is event
    assert dict(n.history[-1].detail) == DETAIL[event]


@pytest.mark.parametrize("pair", ILLEGAL, ids=str)
def test_every_illegal_pair_raises_and_changes_nothing(pair: tuple[State, Event]) -> None:
    state, event = pair
    n = drive(state)
    history, paid = n.history, n.paid
    with pytest.raises(IllegalTransitionError) as info:
        n.handle(event, **DETAIL[event])
    assert isinstance(info.value, LocalProtocolError)
    assert (info.value.state, info.value.event, info.value.contract_id) == (state, event, "c1")
    assert info.value.field == "event"
    assert info.value.got == event.name
    assert event.name in str(info.value) and state.name in str(info.value)
    assert n.state is state
    assert n.history == history
    assert n.paid == paid


def test_illegal_message_lists_the_legal_events() -> None:
    with pytest.raises(IllegalTransitionError) as info:
        drive(State.OFFERED).handle(Event.PAY, paid=PRICE)
    assert info.value.expected == "one of ACCEPT, REJECT, TIMEOUT"
    with pytest.raises(IllegalTransitionError) as info:
        drive(State.HONORED).handle(Event.PAY, paid=PRICE)
    assert info.value.expected == "nothing (the state is terminal)"


def test_a_non_event_is_refused_without_change() -> None:
    n = drive(State.OFFERED)
    with pytest.raises(LocalProtocolError) as info:
        n.handle("accept")  # type: ignore[arg-type]
    assert info.value.field == "event" and info.value.got == "accept"
    assert n.state is State.OFFERED and len(n.history) == 1


@settings(max_examples=200, deadline=None)
@given(events=st.lists(st.sampled_from(list(Event)), max_size=12))
def test_random_event_sequences_follow_the_hand_model(events: list[Event]) -> None:
    n, model, legal = Negotiation(CONTRACT), State.DRAFT, 0
    for event in events:
        nxt = HAND_LEGAL.get((model, event))
        if nxt is None:
            with pytest.raises(IllegalTransitionError):
                n.handle(event, **DETAIL[event])
        else:
            assert n.handle(event, **DETAIL[event]) is nxt
            model, legal = nxt, legal + 1
        assert n.state is model
    assert len(n.history) == legal


# ------------------------------------------------------------------ outcomes


# state: (accepted, honored, cheated, settled, done), by hand
OUTCOMES: Mapping[State, tuple[bool, bool, bool, bool, bool]] = {
    State.DRAFT: (False, False, False, False, False),
    State.OFFERED: (False, False, False, False, False),
    State.ACCEPTED: (True, False, False, False, False),
    State.REJECTED: (False, False, False, False, True),
    State.TIMED_OUT: (False, False, False, False, True),
    State.ATTESTED: (True, False, False, False, False),
    State.EXPIRED: (True, False, False, False, True),
    State.HONORED: (True, True, False, True, True),
    State.CHEATED: (True, False, True, True, True),
}


@pytest.mark.parametrize("state", list(State))
def test_outcome_helpers(state: State) -> None:
    n = drive(state)
    assert (n.accepted, n.honored, n.cheated, n.settled, n.done) == OUTCOMES[state]


def test_open_handles_the_offer_and_exposes_the_terms() -> None:
    n = Negotiation.open(CONTRACT, step=2)
    assert n.state is State.OFFERED
    assert [(h.event, dict(h.detail)) for h in n.history] == [(Event.OFFER, {"step": 2})]
    assert (n.contract_id, n.observer, n.mentor, n.game, n.s, n.s_m, n.price) == (
        "c1",
        "obs",
        "men",
        4,
        17,
        3,
        0.75,
    )
    assert n.paid is None


def test_history_is_a_read_only_copy() -> None:
    n = drive(State.ATTESTED)
    snapshot = n.history
    with pytest.raises(TypeError):
        snapshot[0].detail["step"] = 99  # type: ignore[index]
    n.handle(Event.PAY, paid=1.0)
    assert len(snapshot) == 3 and len(n.history) == 4


# ------------------------------------------------------------------ payment


def test_paid_in_full_boundary() -> None:
    assert paid_in_full(0.75, 0.75)
    assert paid_in_full(0.75 - 1e-10, 0.75)
    assert not paid_in_full(0.75 - 1e-8, 0.75)
    assert paid_in_full(2.0, 0.75)
    assert not paid_in_full(0.0, 0.75)
    assert paid_in_full(0.0, 0.0)
    # relative: a tiny or subnormal price is not paid by nothing (attacker review: an
    # absolute 1e-9 settled them as honoured with nothing paid)
    for price in (1e-9, 1e-10, 5e-324):
        assert not paid_in_full(0.0, price) and paid_in_full(price, price)
    assert not overpays(0.75 + 1e-10, 0.75) and overpays(0.75 + 1e-8, 0.75)
    assert overpays(2e-10, 1e-10) and not overpays(1e-10, 1e-10)
    assert settlement_event(0.75, 0.75) is Event.PAY
    assert settlement_event(0.5, 0.75) is Event.SETTLE_UNPAID


@pytest.mark.parametrize(
    ("paid", "state"),
    [
        (0.75, State.HONORED),
        (0.75 - 1e-10, State.HONORED),
        (1.5, State.HONORED),
        (0.75 - 1e-8, State.CHEATED),
        (0.5, State.CHEATED),
        (0.0, State.CHEATED),
    ],
)
def test_settle_decides_from_the_amount(paid: float, state: State) -> None:
    n = drive(State.ATTESTED)
    assert n.settle(paid) is state
    assert n.paid == paid
    assert dict(n.history[-1].detail) == {"paid": paid}


def test_a_short_pay_is_refused_without_change() -> None:
    n = drive(State.ATTESTED)
    with pytest.raises(LocalProtocolError) as info:
        n.handle(Event.PAY, paid=0.5)
    assert not isinstance(info.value, IllegalTransitionError)
    assert info.value.field == "paid" and info.value.got == 0.5
    assert "SETTLE_UNPAID" in str(info.value)
    assert n.state is State.ATTESTED and len(n.history) == 3 and n.paid is None


def test_pay_needs_the_amount() -> None:
    n = drive(State.ATTESTED)
    with pytest.raises(LocalProtocolError) as info:
        n.handle(Event.PAY)
    assert info.value.field == "paid"
    assert n.state is State.ATTESTED


def test_settle_unpaid_defaults_to_nothing_paid_and_refuses_a_full_payment() -> None:
    n = drive(State.ATTESTED)
    with pytest.raises(LocalProtocolError) as info:
        n.handle(Event.SETTLE_UNPAID, paid=PRICE)
    assert info.value.field == "paid" and "PAY" in str(info.value)
    assert n.state is State.ATTESTED
    assert n.handle(Event.SETTLE_UNPAID) is State.CHEATED
    assert n.paid == 0.0


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, "1.0", True, None])
def test_a_malformed_amount_is_refused(bad: Any) -> None:
    n = drive(State.ATTESTED)
    with pytest.raises(LocalProtocolError) as info:
        n.handle(Event.PAY, paid=bad)
    assert info.value.field == "paid"
    assert n.state is State.ATTESTED
    with pytest.raises(LocalProtocolError):
        n.settle(bad)
    assert n.state is State.ATTESTED


def test_a_free_contract_is_honored_by_paying_nothing_and_cannot_be_cheated() -> None:
    free = Contract("c0", "obs", "men", game=0, s=1, s_m=2, price=0.0, cell=1)
    n = drive(State.ATTESTED, free)
    with pytest.raises(LocalProtocolError):
        n.handle(Event.SETTLE_UNPAID)
    assert n.settle(0.0) is State.HONORED


def test_settle_before_attestation_is_illegal() -> None:
    n = drive(State.ACCEPTED)
    with pytest.raises(IllegalTransitionError):
        n.settle(PRICE)
    assert n.state is State.ACCEPTED


# ------------------------------------------------------------------ the contract


@pytest.mark.parametrize(
    ("field", "bad", "expected"),
    [
        ("observer", 7, "str"),
        ("mentor", None, "str"),
        ("game", -1, "int >= 0"),
        ("game", 1.0, "int"),
        ("s", True, "int"),
        ("s_m", "3", "int"),
        ("price", -0.5, "float >= 0.0"),
        ("price", math.nan, "float >= 0.0"),
        ("price", math.inf, "float <= 1.7976931348623157e+308"),
        ("price", "1", "float"),
    ],
)
def test_contract_terms_from_a_peer_are_checked_by_field(
    field: str, bad: object, expected: str
) -> None:
    """A contract's terms come off the wire validated: the decoder names the bad field."""
    import msgspec

    terms: dict[str, Any] = {
        "type": "Contract",
        "contract_id": "c",
        "observer": "o",
        "mentor": "m",
        "game": 0,
        "s": 1,
        "s_m": 2,
        "price": 1.0,
        "cell": 1,
    }
    terms[field] = bad
    data = msgspec.msgpack.encode({"v": codec.PROTOCOL_VERSION, "b": terms})
    with pytest.raises(RemoteProtocolError) as info:
        codec.decode(data, Contract)
    assert (info.value.field, info.value.expected) == (f"b.{field}", expected)


# ------------------------------------------------------------------ errors


def test_error_hierarchy() -> None:
    assert issubclass(LocalProtocolError, ProtocolError)
    assert issubclass(RemoteProtocolError, ProtocolError)
    assert issubclass(ProtocolError, Exception)
    assert not issubclass(RemoteProtocolError, LocalProtocolError)
    assert issubclass(IllegalTransitionError, LocalProtocolError)
    assert issubclass(InvalidValueError, ValueError)
    assert not issubclass(InvalidValueError, ProtocolError)


def test_remote_error_message_is_precise() -> None:
    err = RemoteProtocolError("bad Offer", field="price", expected="a number >= 0", got=-1.0)
    assert str(err) == "bad Offer: field 'price': expected a number >= 0, got -1.0"
    assert (err.field, err.expected, err.got, err.has_got) == ("price", "a number >= 0", -1.0, True)


def test_error_parts_are_optional_and_none_is_a_value() -> None:
    assert str(RemoteProtocolError()) == "invalid value"
    assert str(RemoteProtocolError("peer vanished")) == "peer vanished"
    assert str(RemoteProtocolError(field="v")) == "field 'v'"
    unset = RemoteProtocolError(field="v", expected="an int")
    assert str(unset) == "field 'v': expected an int"
    assert (unset.got, unset.has_got) == (None, False)
    got_none = RemoteProtocolError(field="v", expected="an int", got=None)
    assert str(got_none) == "field 'v': expected an int, got None"
    assert (got_none.got, got_none.has_got) == (None, True)
    assert not hasattr(got_none, "as_remote")  # only a local error can be re-blamed


def test_as_remote_keeps_an_absent_got_absent() -> None:
    local = LocalProtocolError("x", field="f")
    remote = local.as_remote()
    assert (remote.has_got, str(remote)) == (False, "x: field 'f'")


def test_huge_payloads_are_quoted_short() -> None:
    text = str(RemoteProtocolError(field="blob", got="x" * 10_000))
    assert len(text) < MAX_REPR + 40
    assert text.endswith("...")


def test_describe_and_invalid_value() -> None:
    assert describe("m", expected="e") == "m: expected e"
    err = InvalidValueError("cheat_with_probability", "q", "a number in [0, 1]", 2.0)
    assert str(err) == "cheat_with_probability: field 'q': expected a number in [0, 1], got 2.0"
    assert (err.owner, err.field, err.expected, err.got) == (
        "cheat_with_probability",
        "q",
        "a number in [0, 1]",
        2.0,
    )


def test_check_helpers() -> None:
    assert check_int("o", "f", np.int64(4), minimum=0) == 4
    assert type(check_int("o", "f", np.int64(4))) is int
    for bad in (True, 1.0, "1", None):
        with pytest.raises(InvalidValueError):
            check_int("o", "f", bad)
    with pytest.raises(InvalidValueError, match=r"expected an int >= 2, got 1"):
        check_int("o", "f", 1, minimum=2)
    assert check_real("o", "f", 3) == 3.0 and type(check_real("o", "f", 3)) is float
    assert check_real("o", "f", np.float32(0.5)) == 0.5
    for bad in (False, math.nan, -math.inf, "0.5", None):
        with pytest.raises(InvalidValueError):
            check_real("o", "f", bad)
    with pytest.raises(InvalidValueError, match=r"<= 1.0"):
        check_probability("o", "q", 1.5)
    with pytest.raises(InvalidValueError, match=r">= 0.0"):
        check_probability("o", "q", -0.01)
    assert check_probability("o", "q", 0) == 0.0 and check_probability("o", "q", 1) == 1.0
    assert check_name("o", "id", "a") == "a"
    for bad in ("", 3, None):
        with pytest.raises(InvalidValueError, match=r"non-empty str"):
            check_name("o", "id", bad)


# ------------------------------------------------------------------ strategy base


class _Positional(Strategy):
    kind = "test"
    name = "positional"

    def __init__(self, q: float = 0.5) -> None:
        self.q = q

    @property
    def classifier(self) -> dict[str, Any]:
        return {"memory_depth": 0, "stochastic": False}


class _NoDefault(_Positional):
    def __init__(self, *, q: float) -> None:
        self.q = q


class _Fine(_Positional):
    def __init__(self, *, q: float = 0.5, r: int = 2) -> None:
        self.q, self.r = q, r


def test_strategy_parameters_must_be_keyword_only_with_defaults() -> None:
    with pytest.raises(TypeError, match="keyword-only"):
        strategy_parameters(_Positional)
    with pytest.raises(TypeError, match="'q'"):
        strategy_parameters(_NoDefault)
    assert strategy_parameters(_Fine) == ("q", "r")


def test_strategy_base_params_clone_equality_repr() -> None:
    a = _Fine(q=0.25, r=3)
    assert a.params == {"q": 0.25, "r": 3}
    b = a.clone()
    assert b is not a and b == a and a != _Fine()
    assert repr(a) == "_Fine(q=0.25, r=3)"
    b.r = 4
    assert a.r == 3


def test_make_strategy_validates(monkeypatch: pytest.MonkeyPatch) -> None:
    registry = Registry(providers={})
    registry.add("test", "fine", _Fine)
    registry.add("test", "junk", object())
    monkeypatch.setattr(negotiation_module, "REGISTRY", registry)
    made = make_strategy("test", "fine", r=5)
    assert made == _Fine(q=0.5, r=5)
    with pytest.raises(InvalidValueError) as info:
        make_strategy("test", "fine", g=0.1)
    assert (info.value.owner, info.value.field, info.value.got) == ("fine", "g", 0.1)
    assert info.value.expected == "a parameter of fine (q, r)"
    with pytest.raises(UnknownNameError, match="known: fine, junk"):
        make_strategy("test", "nope")
    with pytest.raises(
        TypeError, match=r"is object, not a subclass of protocol\.negotiation\.Strategy"
    ):
        make_strategy("test", "junk")
