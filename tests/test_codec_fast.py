"""The lockstep step's codec fast path is invisible: same bytes, same messages, same errors.

StepRequest and Action skip the schema tree when exactly well formed. These tests compare
against the generic path (the fast path switched off) on valid messages and on malformed
variants of them.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from contextlib import contextmanager
from unittest import mock

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import codec
from protocol.errors import RemoteProtocolError
from protocol.messages import Action, Contract, StepRequest

SECRET = bytes(range(16))
NAMES = st.text("abcdefghij_.-0123456789", min_size=1, max_size=10)
INTS = st.integers(-(2**63), 2**64 - 1)


@contextmanager
def generic_only() -> Iterator[None]:
    with mock.patch.object(codec, "_fast_encode", lambda msg, secret: None), \
         mock.patch.object(codec, "_fast_decode", lambda *a: None):  # fmt: skip
        yield


def both(fn: object) -> tuple[object, object]:
    """The outcome of ``fn()`` with and without the fast path (value or error)."""

    def outcome() -> object:
        try:
            return fn()  # type: ignore[operator]
        except RemoteProtocolError as err:
            return ("error", err.field, err.expected, str(err))

    fast = outcome()
    with generic_only():
        slow = outcome()
    return fast, slow


NATS = st.integers(0, 2**64 - 1)
contracts = st.builds(Contract, NAMES, NAMES, NAMES, NATS, NATS, NATS,
                      st.floats(0.0, 1e9, allow_nan=False), NATS)  # fmt: skip
steps = st.builds(StepRequest, INTS, INTS, st.dictionaries(NAMES, INTS, max_size=4),
                  st.lists(NAMES, max_size=4).map(tuple),
                  st.lists(contracts, max_size=2).map(tuple))  # fmt: skip
actions = st.builds(Action, NAMES, INTS, INTS, INTS)


@settings(max_examples=200, deadline=None)
@given(msg=st.one_of(steps, actions), signed=st.booleans())
def test_same_bytes_and_same_message(msg: StepRequest | Action, signed: bool) -> None:
    secret = SECRET if signed else None
    fast_bytes, slow_bytes = both(lambda: codec.encode(msg, secret=secret))
    assert fast_bytes == slow_bytes
    assert isinstance(fast_bytes, bytes)
    back = both(lambda: codec.decode(fast_bytes, type(msg), secret=secret))
    assert back[0] == back[1] == msg


@settings(max_examples=300, deadline=None)
@given(msg=st.one_of(steps, actions), data=st.data())
def test_mutations_are_judged_the_same(msg: StepRequest | Action, data: st.DataObject) -> None:
    wire = bytearray(codec.encode(msg, secret=SECRET))
    i = data.draw(st.integers(0, len(wire) - 1))
    wire[i] = data.draw(st.integers(0, 255))
    fast, slow = both(lambda: codec.decode(bytes(wire), type(msg), secret=SECRET))
    assert fast == slow


@pytest.mark.parametrize(
    "body",
    [
        {"agent": "a", "game": 1, "t": 2, "action": True},  # bool is not an int
        {"agent": "a", "game": 1, "t": 2},  # missing field
        {"agent": "a", "game": 1, "t": 2, "action": 0, "x": 1},  # unknown field
        {"agent": 3, "game": 1, "t": 2, "action": 0},  # wrong type
    ],
)
def test_bad_action_bodies_get_the_generic_errors(body: dict[str, object]) -> None:
    data = msgpack.packb({"v": 1, "t": "Action", "b": body}, use_bin_type=True)
    fast, slow = both(lambda: codec.decode(data, Action))
    assert fast == slow and fast[0] == "error"  # type: ignore[index]


CONTRACT = {"contract_id": "o-g1-m-p0", "observer": "o", "mentor": "m", "game": 1, "s": 4,
            "s_m": 9, "price": 2.5, "cell": 4}  # fmt: skip


@pytest.mark.parametrize(
    "change",
    [
        {"game": True},  # equal to 1 as a dict key, but a bool is not an int
        {"price": 2},  # an int price: the generic path converts it
        {"price": -1.0},  # refused by Contract's own validation
        {"price": float("inf")},
        {"observer": ""},
        {"cell": -4},
    ],
)
def test_contract_variants_are_judged_the_same(change: dict[str, object]) -> None:
    """Also after the valid contract was decoded once (the fast path caches contracts)."""

    def step(contract: dict[str, object]) -> bytes:
        body = {"game": 1, "t": 0, "states": {"o": 4}, "active": ["o"], "contracts": [contract]}
        return msgpack.packb({"v": 1, "t": "StepRequest", "b": body}, use_bin_type=True)

    assert codec.decode(step(CONTRACT), StepRequest).contracts[0].price == 2.5
    fast, slow = both(lambda: codec.decode(step(CONTRACT | change), StepRequest))
    assert fast == slow


def test_duplicate_envelope_keys_are_not_taken_by_the_fast_path() -> None:
    body = msgpack.packb({"agent": "a", "game": 1, "t": 2, "action": 0})
    # a fixmap of 4 entries holding "v" twice: msgpack.unpackb would keep the last one
    data = b"\x84\xa1v\x01\xa1t\xa6Action\xa1b" + body + b"\xa1v\x01"
    fast, slow = both(lambda: codec.decode(data, Action))
    assert fast == slow and fast[0] == "error"  # type: ignore[index]


def test_a_games_contracts_packed_once_and_never_stale() -> None:
    """The world sends one tuple of contracts with every step of a game (packed once);
    the next game's tuple is packed anew."""
    a = (Contract("o-g1-m-p0", "o", "m", 1, 4, 9, 2.5, 4),)
    b = (Contract("o-g2-m-p0", "o", "m", 2, 5, 9, 3.0, 5), *a)
    for terms in (a, a, b, b, a):
        for t in (0, 1):
            msg = StepRequest(terms[0].game, t, {"o": 4, "m": 9}, ("o", "m"), terms)
            fast, slow = both(functools.partial(codec.encode, msg))
            assert fast == slow and isinstance(fast, bytes)
            assert codec.decode(fast, StepRequest) == msg
