"""The msgpack codec: every message type round-trips, and no input bytes crash a decoder.

Strategies are built here from the type hints of the dataclasses found in
``protocol.messages`` (independently of the codec's own registry), so a message type
added there without a wire encoding fails ``test_every_message_type_is_registered`` and
its round trip.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import hashlib
import hmac
import inspect
import math
import re
import struct
import types
import typing
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from protocol import codec, messages
from protocol.codec import ErrorReply
from protocol.errors import InvalidValueError, LocalProtocolError, RemoteProtocolError
from protocol.messages import (
    Contract,
    GameEndReply,
    GameStart,
    Negotiated,
    Offer,
    OfferReply,
    PublicModel,
    Reason,
    StepRequest,
    Transfer,
    Welcome,
)

SECRET = b"s" * 32
INT64_MIN, UINT64_MAX = -(2**63), 2**64 - 1

# --------------------------------------------------------------- strategies from hints

MESSAGE_CLASSES = sorted(
    (
        obj
        for _, obj in inspect.getmembers(messages, inspect.isclass)
        if dataclasses.is_dataclass(obj) and obj.__module__ == messages.__name__
    ),
    key=lambda c: c.__name__,
)
ALL_CLASSES = [*MESSAGE_CLASSES, ErrorReply]

finite = st.floats(allow_nan=False, allow_infinity=False)
names = st.text(max_size=12)


def _csr() -> st.SearchStrategy[sp.csr_array]:
    def build(draw: st.DrawFn) -> sp.csr_array:
        rows, cols = draw(st.integers(0, 5)), draw(st.integers(1, 5))
        dense = draw(
            hnp.arrays(np.float64, (rows, cols), elements=st.sampled_from([0.0, 0.25, -1.5, 3e9]))
        )
        return sp.csr_array(dense)

    return st.composite(build)()


def strategy_for(tp: Any, where: str) -> st.SearchStrategy[Any]:
    """A strategy of values of the hinted type (``where`` = ``"Type.field"``)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is bool:
        return st.booleans()
    if tp is int:
        return st.integers(INT64_MIN, UINT64_MAX)
    if tp is float:
        return st.floats() if where in codec.NON_FINITE_OK else finite
    if tp is str:
        return names
    if tp is bytes:
        return st.binary(max_size=40)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return st.sampled_from(list(tp))
    if tp is sp.csr_array:
        return _csr()
    if origin is np.ndarray:
        dtype = np.dtype(typing.get_args(args[1])[0])
        elements = finite if dtype.kind == "f" else None
        shapes = hnp.array_shapes(min_dims=1, max_dims=2, min_side=0, max_side=5)
        return hnp.arrays(dtype, shapes, elements=elements)
    if origin in (typing.Union, types.UnionType):
        return st.one_of(*(strategy_for(a, where) for a in args))
    if tp is type(None):
        return st.none()
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(strategy_for(args[0], where), max_size=4).map(tuple)
        return st.tuples(*(strategy_for(a, where) for a in args))
    if origin is dict and args[0] is str:
        return st.dictionaries(names, strategy_for(args[1], where), max_size=4)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return message_strategy(tp)
    raise TypeError(f"{where}: the test has no strategy for {tp!r}; add one")


NAMES = st.text("abcxyz_.-0123456789", min_size=1, max_size=12).filter(lambda t: set(t) != {"."})


def message_strategy(cls: type) -> st.SearchStrategy[Any]:
    if cls is Contract:  # validates its terms on construction: draw valid ones
        count = st.integers(0, 2**40)
        return st.builds(Contract, NAMES, NAMES, NAMES, count, count, count,
                         st.floats(0, 1e9), count)  # fmt: skip
    hints = typing.get_type_hints(cls)
    fields = {
        f.name: strategy_for(hints[f.name], f"{cls.__name__}.{f.name}")
        for f in dataclasses.fields(cls)
    }
    return st.builds(cls, **fields)


any_message = st.one_of(*(message_strategy(c) for c in ALL_CLASSES))


def assert_same(a: Any, b: Any, path: str = "") -> None:
    """Deep equality with exact types; arrays and CSR compared by value."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), path
        assert a.dtype == b.dtype and a.shape == b.shape, path
        assert np.array_equal(a, b), path
    elif isinstance(a, sp.csr_array):
        assert isinstance(b, sp.csr_array) and a.shape == b.shape, path
        assert np.array_equal(a.indptr, b.indptr), path
        assert np.array_equal(a.indices, b.indices), path
        assert np.array_equal(a.data, b.data), path
    elif dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, tuple | list):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, dict):
        assert type(b) is dict and a.keys() == b.keys(), path
        for k in a:
            assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), path
    else:
        assert type(a) is type(b) and a == b, path


def raw(data: bytes) -> Any:
    return msgpack.unpackb(data, raw=False, strict_map_key=False)


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def remote_error(data: bytes, expected: Any = None, **kw: Any) -> RemoteProtocolError:
    with pytest.raises(RemoteProtocolError) as info:
        codec.decode(data, expected, **kw)
    return info.value


# ----------------------------------------------------------------------- round trips


def test_every_message_type_is_registered() -> None:
    assert len(MESSAGE_CLASSES) >= 15  # Welcome ... Settlement, PublicModel
    for cls in MESSAGE_CLASSES:
        assert codec.MESSAGE_TYPES[cls.__name__] is cls
    assert codec.MESSAGE_TYPES["Error"] is ErrorReply
    assert set(codec.MESSAGE_TYPES) == {c.__name__ for c in MESSAGE_CLASSES} | {"Error"}


@pytest.mark.parametrize("cls", ALL_CLASSES, ids=lambda c: c.__name__)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_round_trip_every_type(cls: type, data: st.DataObject) -> None:
    msg = data.draw(message_strategy(cls))
    wire = codec.encode(msg)
    back: object = codec.decode(wire, cls)
    assert_same(msg, back)
    # a signed copy round-trips too and verifies under the same secret
    assert_same(msg, codec.decode(codec.encode(msg, secret=SECRET), cls, secret=SECRET))


def test_wire_form_matches_the_spec_by_hand() -> None:
    # docs/PROTOCOL.md: {"v": 1, "t": name, "b": {fields in declaration order}}
    msg = OfferReply("c-1", True, Reason.ACCEPTED)
    expected = pack(
        {
            "v": 1,
            "t": "OfferReply",
            "b": {"contract_id": "c-1", "accepted": True, "reason": "accepted"},
        }
    )
    assert codec.encode(msg) == expected


def test_arrays_are_little_endian_bytes_with_dtype_and_shape() -> None:
    model = _model(R=np.array([1.0, -2.5]))
    body = raw(codec.encode(model))["b"]
    assert body["R"] == {"dtype": "float64", "shape": [2], "data": struct.pack("<2d", 1.0, -2.5)}
    assert body["cells"]["shape"] == [2, 2]
    assert body["cells"]["data"] == struct.pack("<4q", 0, 0, 0, 1)
    assert body["terminal"]["data"] == b"\x00\x01"
    csr = body["support"]  # 2x2 identity-like rows below
    assert csr["shape"] == [4, 2]
    assert csr["indptr"]["data"] == struct.pack("<5q", 0, 1, 2, 3, 3)
    assert csr["indices"]["data"] == struct.pack("<3q", 1, 1, 0)


def test_ints_floats_enums_decode_to_their_python_types() -> None:
    body = raw(codec.encode(Offer("c", 1, "o", "m", 2, 3, 4, 1.0)))["b"]
    body["price"] = 2  # a float field accepts an int on the wire
    back = codec.decode(pack({"v": 1, "t": "Offer", "b": body}), Offer)
    assert type(back.price) is float and back.price == 2.0
    reply = codec.decode(codec.encode(OfferReply("c", False, Reason.BUSY)), OfferReply)
    assert reply.reason is Reason.BUSY
    step = codec.decode(codec.encode(StepRequest(0, 0, {"a": 1}, ("a",))), StepRequest)
    assert type(step.active) is tuple and type(step.states["a"]) is int


def test_numpy_scalars_and_sequences_are_encoded_as_plain_values() -> None:
    msg = GameStart(np.int64(3), {"a": np.int64(5)})  # type: ignore[arg-type,dict-item]  # on purpose
    assert raw(codec.encode(msg))["b"] == {"game": 3, "states": {"a": 5}}
    maps = GameEndReply("o", maps={"vod": np.array([0.5, math.nan])})  # type: ignore[dict-item]
    back = codec.decode(codec.encode(maps), GameEndReply)
    assert back.maps["vod"][0] == 0.5 and math.isnan(back.maps["vod"][1])


# ------------------------------------------------------------ precise decode errors


def _contract() -> Contract:
    return Contract("c", "o", "m", 0, 2, 4, 1.5, 3)


def _offer_body(**changes: Any) -> dict[str, Any]:
    body: dict[str, Any] = raw(codec.encode(Offer("c", 1, "o", "m", 2, 3, 4, 1.5)))["b"]
    body.update(changes)
    return body


def _envelope(t: str, body: Any, v: Any = 1) -> bytes:
    return pack({"v": v, "t": t, "b": body})


@pytest.mark.parametrize(
    ("body", "field", "expected"),
    [
        (_offer_body(game=True), "b.game", "an int"),  # bool is not an int
        (_offer_body(game=1.0), "b.game", "an int"),
        (_offer_body(price=math.nan), "b.price", "a finite number"),
        (_offer_body(price=-math.inf), "b.price", "a finite number"),
        (_offer_body(price="1"), "b.price", "a finite number"),
        (_offer_body(contract_id=b"c"), "b.contract_id", "a str"),
        (_offer_body(extra=1), "b.extra", None),
        ({k: v for k, v in _offer_body().items() if k != "price"}, "b.price", None),
        ([1, 2], "b", None),
    ],
)
def test_bad_offer_fields_are_named(body: Any, field: str, expected: str | None) -> None:
    err = remote_error(_envelope("Offer", body))
    assert err.field == field
    if expected is not None:
        assert err.expected == expected


def test_nested_paths_name_the_innermost_field() -> None:
    good = raw(
        codec.encode(
            Negotiated(
                Offer("c", 1, "o", "m", 2, 3, 4, 1.5), OfferReply("c", True, Reason.ACCEPTED)
            )
        )
    )
    good["b"]["offer"]["price"] = math.inf
    assert remote_error(pack(good)).field == "b.offer.price"
    good["b"]["offer"]["price"] = 1.0
    good["b"]["reply"]["reason"] = "maybe"
    err = remote_error(pack(good))
    assert err.field == "b.reply.reason" and "'price_too_low'" in (err.expected or "")
    step = raw(codec.encode(StepRequest(0, 1, {"a": 1, "b": 2}, ("a", "b"), (_contract(),))))
    step["b"]["contracts"][0]["price"] = math.nan
    assert remote_error(pack(step)).field == "b.contracts[0].price"
    step["b"]["contracts"][0]["price"] = 1.0
    step["b"]["active"] = ["a", 7]
    assert remote_error(pack(step)).field == "b.active[1]"
    step["b"]["active"] = "ab"
    assert remote_error(pack(step)).field == "b.active"
    step["b"]["active"] = ["a"]
    step["b"]["states"] = {"a": 1, 5: 2}  # a non-str key
    err = remote_error(pack(step))
    assert (err.field, err.expected, err.got) == ("b.states", "str keys", 5)
    step["b"]["states"] = {"a": True}
    assert remote_error(pack(step)).field == "b.states['a']"


def test_non_finite_floats_only_where_allowed() -> None:
    reply = GameEndReply("o", metrics={"vod": math.inf}, maps={"v": (math.nan,)})
    back = codec.decode(codec.encode(reply), GameEndReply)
    assert back.metrics["vod"] == math.inf and math.isnan(back.maps["v"][0])
    bad = raw(codec.encode(GameEndReply("o", (Transfer("c", "o", "m", 1.0),))))
    bad["b"]["transfers"][0]["amount"] = math.nan
    assert remote_error(pack(bad)).field == "b.transfers[0].amount"


def test_version_type_and_expected_type() -> None:
    wire = codec.encode(Offer("c", 1, "o", "m", 2, 3, 4, 1.5))
    env = raw(wire)
    for v in (2, 0, True, "1", None):
        err = remote_error(_envelope("Offer", env["b"], v=v))
        assert (err.field, err.expected, err.got) == ("v", "1", v)
    err = remote_error(_envelope("Nope", env["b"]))
    assert (err.field, err.got) == ("t", "Nope")
    err = remote_error(wire, OfferReply)
    assert (err.field, err.expected, err.got) == ("t", "OfferReply", "Offer")
    err = remote_error(wire, (OfferReply, Transfer))
    assert err.expected == "OfferReply or Transfer"
    assert isinstance(codec.decode(wire, (OfferReply, Offer)), Offer)
    with pytest.raises(LocalProtocolError):
        codec.decode(wire, int)  # our misuse: not a message type


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\xc1",  # never used in msgpack
        pack([1, "Offer", {}]),  # not a map
        pack({"v": 1, "t": "Offer"}),  # no body
        pack({"v": 1, "t": "Offer", "b": {}, "x": 1}),  # unknown envelope key
        pack({"v": 1, "t": "Offer", "b": {}}) + b"\x00",  # trailing bytes
        b"\x84\xa1v\x01\xa1t\xa5Offer\xa1b\x80\xa1v\x01",  # duplicate "v"
        b"\x91" * 5000,  # nesting beyond the parser's stack
        pack({"v": 1, "t": "Offer", "b": msgpack.ExtType(5, b"x")}),
        b"\x83\xa1v\x01\xa1t\xa2\xff\xfe\xa1b\x80",  # invalid UTF-8 in t
    ],
)
def test_malformed_envelopes(data: bytes) -> None:
    remote_error(data)


def test_size_limits() -> None:
    big = _offer_body(contract_id="x" * codec.DEFAULT_LIMIT)
    err = remote_error(_envelope("Offer", big), Offer)  # refused before parsing
    assert "too large" in str(err)
    err = remote_error(_envelope("Offer", big))  # refused once the type is known
    assert "too large" in str(err)
    with pytest.raises(LocalProtocolError, match="too large"):
        codec.encode(Offer("x" * codec.DEFAULT_LIMIT, 1, "o", "m", 2, 3, 4, 1.5))
    remote_error(b"\x00" * (codec.MAX_MESSAGE_BYTES + 1))
    # a Welcome is allowed up to MAX_MESSAGE_BYTES: a 10,000-state model (~1 MB) passes
    n = 10_000
    model = _model(R=np.zeros(n), n_cells=n, support=sp.csr_array(sp.eye_array(4 * n, n)))
    wire = codec.encode(Welcome("r", "a", 1, model, 10))
    assert codec.DEFAULT_LIMIT < len(wire) < codec.MAX_MESSAGE_BYTES
    assert codec.decode(wire, Welcome).model.n_states == n


# ------------------------------------------------------------- arrays and CSR, by hand


def _model(
    R: np.ndarray[Any, Any] | None = None,
    n_cells: int = 2,
    support: sp.csr_array | None = None,
) -> PublicModel:
    R = np.array([0.0, 1.0]) if R is None else R
    n = R.shape[0]
    if support is None:
        support = sp.csr_array(np.array([[0, 1.0], [0, 1.0], [1.0, 0], [0, 0]]))
    return PublicModel(
        domain="d",
        role="observer",
        R=R,
        terminal=np.arange(n) == n - 1,
        support=support,
        start_states=np.array([0]),
        start_probs=np.array([1.0]),
        known=sp.csr_array((support.shape[0], n)),
        known_rows=np.zeros(support.shape[0], dtype=bool),
        cells=np.array([[0, c] for c in range(n_cells)]),
        cell_bit=np.zeros(n_cells, dtype=np.int64),
        shape=(1, n_cells),
        gamma=0.95,
        max_steps=150,
    )


def _model_body() -> dict[str, Any]:
    body: dict[str, Any] = raw(codec.encode(_model()))["b"]
    return body


def _arr(dtype: str, shape: list[int], data: bytes) -> dict[str, Any]:
    return {"dtype": dtype, "shape": shape, "data": data}


@pytest.mark.parametrize(
    ("field", "value", "error_field"),
    [
        ("R", _arr("float32", [2], b"\x00" * 8), "b.R.dtype"),
        ("R", _arr("float64", [3], b"\x00" * 16), "b.R.data"),  # 3 x 8 != 16
        ("R", _arr("float64", [2], struct.pack("<2d", 0.0, math.nan)), "b.R.data"),
        ("R", _arr("float64", [-1], b""), "b.R.shape"),
        ("R", _arr("float64", [1, 1, 1, 1, 1], b"\x00" * 8), "b.R.shape"),
        ("R", {"dtype": "float64", "shape": [0]}, "b.R.data"),  # missing
        ("R", [0.0, 1.0], "b.R"),  # a plain list is not an array map
        ("terminal", _arr("bool", [2], b"\x00\x02"), "b.terminal.data"),
        ("cells", _arr("float64", [2, 2], b"\x00" * 32), "b.cells.dtype"),
        ("shape", [1, 2, 3], "b.shape"),
        ("shape", [1, 2.0], "b.shape[1]"),
    ],
)
def test_bad_arrays(field: str, value: Any, error_field: str) -> None:
    body = _model_body()
    body[field] = value
    assert remote_error(_envelope("PublicModel", body)).field == error_field


@pytest.mark.parametrize(
    ("change", "error_field"),
    [
        ({"indptr": struct.pack("<5q", 0, 2, 1, 3, 3)}, "b.support.indptr"),  # decreasing
        ({"indptr": struct.pack("<5q", 1, 1, 2, 3, 3)}, "b.support.indptr"),  # not from 0
        ({"indptr": struct.pack("<4q", 0, 1, 2, 3)}, "b.support.indptr"),  # rows + 1 = 5
        ({"indptr": struct.pack("<5q", 0, 1, 2, 3, 4)}, "b.support.indices"),  # nnz 4 != 3
        ({"indices": struct.pack("<3q", 1, 2, 0)}, "b.support.indices"),  # col 2 >= 2
        ({"indices": struct.pack("<3q", 1, -1, 0)}, "b.support.indices"),
        ({"data": struct.pack("<3d", 1.0, math.inf, 1.0)}, "b.support.data.data"),
        ({"shape": [4]}, "b.support.shape"),
    ],
)
def test_bad_csr(change: dict[str, Any], error_field: str) -> None:
    body = _model_body()
    csr = body["support"]
    for k, v in change.items():
        if k == "shape":
            csr["shape"] = v
        else:
            csr[k]["data"] = v
            csr[k]["shape"] = [len(v) // 8]
    assert remote_error(_envelope("PublicModel", body)).field == error_field


# ------------------------------------------------------------------ encode side errors


@pytest.mark.parametrize(
    ("msg", "field"),
    [
        (Offer("c", 1, "o", "m", 2, 3, 4, math.nan), "b.price"),
        (Offer("c", 1, "o", "m", 2, 3, 4, "1.5"), "b.price"),  # type: ignore[arg-type]
        (Offer("c", True, "o", "m", 2, 3, 4, 1.5), "b.game"),
        (Offer("c", 2**64, "o", "m", 2, 3, 4, 1.5), "b.game"),  # beyond uint64
        (OfferReply("c", 1, Reason.BUSY), "b.accepted"),  # type: ignore[arg-type]
        (OfferReply("c", True, "nope"), "b.reason"),  # type: ignore[arg-type]
        (GameStart(0, {1: 2}), "b.states"),  # type: ignore[dict-item]
        (StepRequest(0, 0, {}, "ab"), "b.active"),  # type: ignore[arg-type]
    ],
)
def test_encode_refuses_what_a_peer_would_reject(msg: Any, field: str) -> None:
    with pytest.raises(LocalProtocolError) as info:
        codec.encode(msg)
    assert info.value.field == field


def test_encode_refuses_non_messages_and_bad_arrays() -> None:
    with pytest.raises(LocalProtocolError):
        codec.encode({"v": 1})
    with pytest.raises(LocalProtocolError) as info:
        codec.encode(_model(R=np.array([1.0, math.inf])))
    assert info.value.field == "b.R"
    with pytest.raises(LocalProtocolError) as info:
        codec.encode(_model(R=np.array(["a", "b"])))
    assert info.value.field == "b.R"


# ------------------------------------------------------------------ authentication


def test_sign_is_hmac_sha256_rfc4231_case_1() -> None:
    tag = codec.sign(b"Hi There", b"\x0b" * 20)
    assert tag.hex() == "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"
    assert codec.verify(b"Hi There", b"\x0b" * 20, tag)
    assert not codec.verify(b"Hi there", b"\x0b" * 20, tag)
    with pytest.raises(LocalProtocolError):
        codec.sign(b"x", b"short")


def test_auth_covers_the_exact_v_t_b_bytes() -> None:
    msg = Transfer("c", "obs", "men", 2.5)
    wire = codec.encode(msg, secret=SECRET)
    env = raw(wire)
    signed = pack(1) + pack("Transfer") + pack(env["b"])
    assert env["auth"] == hmac.new(SECRET, signed, hashlib.sha256).digest()
    assert codec.decode(wire, Transfer, secret=SECRET) == msg
    assert codec.decode(wire, Transfer) == msg  # a receiver not requiring auth ignores it


def test_auth_failures_are_remote_errors_on_auth() -> None:
    msg = Transfer("c", "obs", "men", 2.5)
    wire = codec.encode(msg, secret=SECRET)
    tampered = wire.replace(struct.pack(">d", 2.5), struct.pack(">d", 25.0))
    assert tampered != wire
    assert codec.decode(tampered, Transfer).amount == 25.0  # still well-formed...
    assert remote_error(tampered, Transfer, secret=SECRET).field == "auth"  # ...not authentic
    assert remote_error(wire, Transfer, secret=b"t" * 32).field == "auth"
    assert remote_error(codec.encode(msg), Transfer, secret=SECRET).field == "auth"  # unsigned
    env = raw(wire)
    env["auth"] = b"\x00" * 5
    assert remote_error(pack(env), Transfer).field == "auth"  # malformed even if not required


def test_secret_lookup_by_signer() -> None:
    secrets = {"obs": SECRET}
    wire = codec.encode(Transfer("c", "obs", "men", 1.0), secret=SECRET)
    back = codec.decode(wire, Transfer, secret=lambda m: secrets[m.payer])  # type: ignore[attr-defined]
    assert back.payer == "obs"
    spoof = codec.encode(Transfer("c", "ghost", "men", 1.0), secret=SECRET)
    err = remote_error(spoof, Transfer, secret=lambda m: secrets[m.payer])
    assert err.field == "auth" and "unknown signer" in str(err)
    err = remote_error(spoof, Transfer, secret=lambda m: secrets.get(m.payer))
    assert err.field == "auth"


# ------------------------------------------------------------------ error replies


def test_error_reply_of_a_remote_error() -> None:
    err = RemoteProtocolError(
        "bad Offer", field="b.price", expected="a finite number", got=math.nan
    )
    wire = codec.encode_error(err)
    env = raw(wire)
    assert env["t"] == "Error"
    assert env["b"] == {
        "code": "bad_message",
        "field": "b.price",
        "expected": "a finite number",
        "got": "nan",
        "message": "bad Offer",
    }
    reply = codec.decode_error(wire)
    again = reply.to_exception()
    assert isinstance(again, RemoteProtocolError)
    assert (again.field, again.expected, again.got) == ("b.price", "a finite number", "nan")


def test_error_reply_codes() -> None:
    internal = codec.decode_error(codec.encode_error(KeyError("x")))
    assert internal.code == "internal" and internal.message == "KeyError: 'x'"
    assert internal.field is None and internal.got is None
    bad = codec.decode_error(codec.encode_error(InvalidValueError("cfg", "n", "an int", "z")))
    assert (bad.code, bad.field, bad.got) == ("invalid_value", "n", "'z'")
    refused = codec.decode_error(codec.encode_error(RemoteProtocolError("no"), code="refused"))
    assert refused.code == "refused"
    auth = codec.decode_error(codec.encode_error(RemoteProtocolError("x", field="auth")))
    assert auth.code == "unauthenticated"
    long = codec.decode_error(codec.encode_error(ValueError("x" * 10_000)))
    assert len(long.message) <= codec.MAX_ERROR_TEXT
    assert (
        remote_error(codec.encode(Offer("c", 1, "o", "m", 2, 3, 4, 1.5)), ErrorReply).field == "t"
    )


# ------------------------------------------------------- no crash on any input bytes

msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(INT64_MIN, UINT64_MAX)
    | st.floats()
    | st.text(max_size=10)
    | st.binary(max_size=10),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.text(max_size=6) | st.integers(0, 3), inner, max_size=4)
    ),
    max_leaves=20,
)


def _decodes_or_remote_error(data: bytes) -> None:
    with contextlib.suppress(RemoteProtocolError):
        codec.decode(data)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_only_raise_remote_errors(data: bytes) -> None:
    _decodes_or_remote_error(data)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(codec.MESSAGE_TYPES)), msgpack_values, msgpack_values)
def test_random_bodies_only_raise_remote_errors(t: str, body: Any, top: Any) -> None:
    _decodes_or_remote_error(pack({"v": 1, "t": t, "b": body}))
    _decodes_or_remote_error(pack(top))


def _paths(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [path]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*path, i))
    return out


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(any_message, st.data())
def test_mutated_messages_only_raise_remote_errors(msg: Any, data: st.DataObject) -> None:
    tree = raw(codec.encode(msg))
    path = data.draw(st.sampled_from(_paths(tree)[1:]))
    replacement = data.draw(msgpack_values)
    node = tree
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = replacement
    _decodes_or_remote_error(pack(tree))


def test_truncated_messages_are_remote_errors() -> None:
    wire = codec.encode(Welcome("r", "a", 7, _model(), 3, {"m": "mentor"}))
    for cut in range(0, len(wire), 7):
        remote_error(wire[:cut])


# ------------------------------------------------------------ docs/PROTOCOL.md in sync

PROTOCOL_MD = (Path(__file__).resolve().parents[1] / "docs" / "PROTOCOL.md").read_text()


@pytest.mark.parametrize("name", sorted(codec.MESSAGE_TYPES))
def test_protocol_md_documents_every_type_and_field(name: str) -> None:
    section = PROTOCOL_MD.split(f"#### {name}\n", 1)
    assert len(section) == 2, f"docs/PROTOCOL.md has no '#### {name}' section"
    table = section[1].split("\n#### ", 1)[0]
    documented = set(re.findall(r"^\| `(\w+)` \|", table, flags=re.MULTILINE))
    cls = codec.MESSAGE_TYPES[name]
    assert documented == {f.name for f in dataclasses.fields(cls)}


def test_protocol_md_examples_hold() -> None:
    block = PROTOCOL_MD.split("is these 62 bytes:\n\n```\n", 1)[1].split("```", 1)[0]
    assert bytes.fromhex(block) == codec.encode(OfferReply("c-1", True, Reason.ACCEPTED))
    tag = re.search(r"`auth` =\s+`([0-9a-f]{64})`", PROTOCOL_MD)
    assert tag is not None
    secret = bytes(range(32))
    msg = Transfer("c-1", "obs", "men", 2.5)
    body = raw(codec.encode(msg))["b"]
    independent = hmac.new(secret, pack(1) + pack("Transfer") + pack(body), hashlib.sha256)
    assert independent.hexdigest() == tag.group(1)
    assert raw(codec.encode(msg, secret=secret))["auth"].hex() == tag.group(1)
