"""The codec: every message type round-trips, errors name the field, no bytes crash a decoder.

Values are drawn from each Struct's own type information (``msgspec.inspect``, read here
independently of the codec), so a message type added to ``protocol.messages`` is covered
without a word here; the wire form is checked against bytes built by hand with msgpack.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import math
import re
import struct
import typing
from pathlib import Path
from typing import Any

import msgpack
import msgspec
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
    Ack,
    Action,
    Contract,
    GameEndReply,
    GameStart,
    Offer,
    OfferReply,
    Offers,
    PublicModel,
    Reason,
    StepRequest,
    Transfer,
    Welcome,
)

SECRET = b"s" * 32
INT64_MIN, UINT64_MAX = -(2**63), 2**64 - 1
ALL_CLASSES = [*messages.MESSAGES, ErrorReply]

# ------------------------------------------------------ strategies from the type info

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


def _public_model() -> st.SearchStrategy[PublicModel]:
    """Models whose arrays agree (PublicModel.__post_init__): S = aux·C states of C cells
    on a grid, A actions, random contents."""

    def build(draw: st.DrawFn) -> PublicModel:
        n_cells, aux, n_actions = (
            draw(st.integers(1, 4)),
            draw(st.integers(1, 2)),
            draw(st.integers(1, 3)),
        )
        S, rows = aux * n_cells, draw(st.integers(1, 3))
        cols = -(-n_cells // rows)
        entries = st.sampled_from([0.0, 0.25, -1.5, 3e9])
        n = draw(st.integers(1, 3))
        return PublicModel(
            domain=draw(st.text(max_size=8)),
            role=draw(st.text(max_size=8)),
            R=draw(hnp.arrays(np.float64, S, elements=finite)),
            terminal=draw(hnp.arrays(np.bool_, S)),
            support=sp.csr_array(
                draw(hnp.arrays(np.float64, (n_actions * S, S), elements=entries))
            ),
            start_states=draw(hnp.arrays(np.int64, n, elements=st.integers(0, S - 1))),
            start_probs=np.full(n, 1.0 / n),
            known=sp.csr_array(draw(hnp.arrays(np.float64, (n_actions * S, S), elements=entries))),
            known_rows=draw(hnp.arrays(np.bool_, n_actions * S)),
            cells=np.array([[i // cols, i % cols] for i in range(n_cells)], dtype=np.int64),
            cell_bit=draw(hnp.arrays(np.int64, n_cells, elements=st.integers(0, aux - 1))),
            shape=(rows, cols),
            gamma=draw(st.floats(0.0, 1.0)),
            max_steps=draw(st.integers(0, 10**6)),
        )

    return st.composite(build)()


def _bounded(lo: Any, hi: Any, gt: Any, lt: Any, base: Any) -> Any:
    return lo if lo is not None else (gt if gt is not None else base), (
        hi if hi is not None else (lt if lt is not None else None)
    )


def strategy_for(t: msgspec.inspect.Type) -> st.SearchStrategy[Any]:
    """Values of one msgspec type node, within its constraints."""
    i = msgspec.inspect
    if isinstance(t, i.BoolType):
        return st.booleans()
    if isinstance(t, i.IntType):
        lo = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else INT64_MIN)
        return st.integers(lo, UINT64_MAX if lo >= 0 else 2**63 - 1)
    if isinstance(t, i.FloatType):
        if t.ge is None and t.gt is None and t.le is None:
            return st.floats()  # reports only: NaN and inf allowed
        lo = t.ge if t.ge is not None else t.gt
        return st.floats(lo, t.le, exclude_min=t.gt is not None, allow_nan=False)
    if isinstance(t, i.StrType):
        return names
    if isinstance(t, i.BytesType):
        return st.binary(max_size=40)
    if isinstance(t, i.EnumType):
        return st.sampled_from(list(t.cls))
    if isinstance(t, i.LiteralType):
        return st.sampled_from(list(t.values))
    if isinstance(t, i.NoneType):
        return st.none()
    if isinstance(t, i.UnionType):
        return st.one_of(*(strategy_for(x) for x in t.types))
    if isinstance(t, i.VarTupleType):
        return st.lists(strategy_for(t.item_type), max_size=3).map(tuple)
    if isinstance(t, i.TupleType):
        return st.tuples(*(strategy_for(x) for x in t.item_types))
    if isinstance(t, i.DictType):
        return st.dictionaries(names, strategy_for(t.value_type), max_size=3)
    if isinstance(t, i.AnyType):  # Welcome.config: any plain table
        return st.dictionaries(names, st.integers(0, 9) | names, max_size=3)
    if isinstance(t, i.StructType):
        return message_strategy(t.cls)
    raise TypeError(f"the test has no strategy for {t!r}; add one")


def custom_strategy(hint: Any) -> st.SearchStrategy[Any]:
    """numpy arrays (dtype from the annotation ``npt.NDArray[...]``) and CSR matrices."""
    if hint is sp.csr_array:
        return _csr()
    dtype = np.dtype(typing.get_args(typing.get_args(hint)[1])[0])
    shapes = hnp.array_shapes(min_dims=1, max_dims=2, min_side=0, max_side=5)
    return hnp.arrays(dtype, shapes, elements=finite if dtype.kind == "f" else None)


def message_strategy(cls: type) -> st.SearchStrategy[Any]:
    if cls is PublicModel:  # its arrays must agree: drawn together
        return _public_model()
    info = msgspec.inspect.type_info(cls)
    assert isinstance(info, msgspec.inspect.StructType)
    hints = typing.get_type_hints(cls)
    fields = {
        f.name: custom_strategy(hints[f.name])
        if isinstance(f.type, msgspec.inspect.CustomType)
        else strategy_for(f.type)
        for f in info.fields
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
        for part in ("indptr", "indices", "data"):
            assert np.array_equal(getattr(a, part), getattr(b, part)), path
    elif isinstance(a, msgspec.Struct):
        assert type(a) is type(b), path
        for name in a.__struct_fields__:
            assert_same(getattr(a, name), getattr(b, name), f"{path}.{name}")
    elif isinstance(a, tuple | list):
        assert type(a) is type(b) and len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{k}]")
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


def envelope(body: Any, v: Any = codec.PROTOCOL_VERSION) -> bytes:
    return pack({"v": v, "b": body})


def remote_error(data: bytes, expected: Any, **kw: Any) -> RemoteProtocolError:
    with pytest.raises(RemoteProtocolError) as info:
        codec.decode(data, expected, **kw)
    return info.value


# ----------------------------------------------------------------------- round trips


def test_every_message_type_is_registered_under_its_tag() -> None:
    defined = {
        obj
        for obj in vars(messages).values()
        if isinstance(obj, type)
        and issubclass(obj, messages.Message)
        and obj is not messages.Message
    }
    assert defined == set(messages.MESSAGES)
    assert {c.__name__: c for c in messages.MESSAGES} | {"Error": ErrorReply} == codec.MESSAGE_TYPES


@pytest.mark.parametrize("cls", ALL_CLASSES, ids=lambda c: c.__name__)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_round_trip_every_type(cls: type, data: st.DataObject) -> None:
    msg = data.draw(message_strategy(cls))
    try:
        wire = codec.encode(msg)
    except LocalProtocolError as err:  # only a message over its size limit may be refused
        assert "too large" in str(err)
        return
    assert_same(msg, codec.decode(wire, cls))
    assert_same(msg, codec.decode(codec.encode(msg, secret=SECRET), cls, secret=SECRET))


def test_wire_form_matches_the_spec_by_hand() -> None:
    # docs/PROTOCOL.md §3: {"v": 2, "b": {"type": name, fields in declaration order}}
    msg = Action("r", 3, 17, "m", 2)
    body = {"type": "Action", "run_id": "r", "game": 3, "t": 17, "agent": "m", "action": 2}
    assert codec.encode(msg) == pack({"v": 2, "b": body})
    tag = hmac.new(SECRET, pack(body), hashlib.sha256).digest()
    assert codec.encode(msg, secret=SECRET) == pack({"v": 2, "b": body, "auth": tag})


def test_arrays_are_little_endian_bytes_with_dtype_and_shape() -> None:
    model = _model(R=np.array([1.0, -2.5]))
    body = raw(codec.encode(model))["b"]
    assert body["R"] == {"dtype": "float64", "shape": [2], "data": struct.pack("<2d", 1.0, -2.5)}
    assert body["cells"]["shape"] == [2, 2]
    assert body["cells"]["data"] == struct.pack("<4q", 0, 0, 0, 1)
    assert body["terminal"]["data"] == b"\x00\x01"
    csr = body["support"]
    assert csr["shape"] == [4, 2]
    assert csr["indptr"]["data"] == struct.pack("<5q", 0, 1, 2, 3, 3)
    assert csr["indices"]["data"] == struct.pack("<3q", 1, 1, 0)


def test_ints_floats_enums_decode_to_their_python_types() -> None:
    body = raw(codec.encode(Offer("c", 1, "o", "m", 2, 3, 4, 1.0)))["b"]
    body["price"] = 2  # a float field accepts an int on the wire
    back = codec.decode(envelope(body), Offer)
    assert type(back.price) is float and back.price == 2.0
    o = Offer("c", 1, "o", "m", 2, 3, 4, 1.0)
    reply = codec.decode(codec.encode(OfferReply(o, False, Reason.BUSY)), OfferReply)
    assert reply.reason is Reason.BUSY and reply.offer == o
    step = codec.decode(codec.encode(StepRequest("r", 0, 0, {"a": 1}, ("a",))), StepRequest)
    assert type(step.active) is tuple and type(step.states["a"]) is int


# ------------------------------------------------------------ precise decode errors


def _offer_body(**changes: Any) -> dict[str, Any]:
    body: dict[str, Any] = raw(codec.encode(Offer("c", 1, "o", "m", 2, 3, 4, 1.5)))["b"]
    body.update(changes)
    return body


@pytest.mark.parametrize(
    ("body", "field", "expected"),
    [
        (_offer_body(game=True), "b.game", "int"),  # bool is not an int
        (_offer_body(game=1.0), "b.game", "int"),
        (_offer_body(game=-1), "b.game", "int >= 0"),
        (_offer_body(price=math.nan), "b.price", "float >= 0.0"),
        (_offer_body(price=-math.inf), "b.price", "float >= 0.0"),
        (_offer_body(price=math.inf), "b.price", "float <= 1.7976931348623157e+308"),
        (_offer_body(price="1"), "b.price", "float"),
        (_offer_body(contract_id=b"c"), "b.contract_id", "str"),
        (_offer_body(extra=1), "b.extra", "no such field"),
        ({k: v for k, v in _offer_body().items() if k != "price"}, "b.price",
         "the field to be present"),
        ([1, 2], "b", "object"),
    ],
)  # fmt: skip
def test_bad_offer_fields_are_named(body: Any, field: str, expected: str) -> None:
    err = remote_error(envelope(body), Offer)
    assert (err.field, err.expected) == (field, expected)


def test_nested_paths_name_the_innermost_field() -> None:
    o = Offer("c", 1, "o", "m", 2, 3, 4, 1.5)
    good = raw(codec.encode(Offers("r", 1, "o", (o, o))))
    good["b"]["offers"][1]["price"] = math.inf
    assert remote_error(pack(good), Offers).field == "b.offers[1].price"
    reply = raw(codec.encode(OfferReply(o, True, Reason.ACCEPTED)))
    reply["b"]["reason"] = "maybe"
    err = remote_error(pack(reply), OfferReply)
    assert (err.field, err.got) == ("b.reason", "maybe")
    step = raw(codec.encode(StepRequest("r", 0, 1, {"a": 1, "b": 2}, ("a", "b"))))
    step["b"]["active"] = ["a", 7]
    assert remote_error(pack(step), StepRequest).field == "b.active[1]"
    step["b"]["active"] = "ab"
    assert remote_error(pack(step), StepRequest).field == "b.active"
    step["b"]["active"] = ["a"]
    step["b"]["states"] = {"a": True}
    assert remote_error(pack(step), StepRequest).field == "b.states[...]"


def test_non_finite_floats_only_where_allowed() -> None:
    reply = GameEndReply("r", 0, "o", metrics={"vod": math.inf}, maps={"v": (math.nan,)})
    back = codec.decode(codec.encode(reply), GameEndReply)
    assert back.metrics["vod"] == math.inf and math.isnan(back.maps["v"][0])
    bad = raw(codec.encode(GameEndReply("r", 0, "o", (Transfer("c", "o", "m", 1.0),))))
    bad["b"]["transfers"][0]["amount"] = math.nan
    assert remote_error(pack(bad), GameEndReply).field == "b.transfers[0].amount"


def test_version_type_and_expected_type() -> None:
    wire = codec.encode(Offer("c", 1, "o", "m", 2, 3, 4, 1.5))
    body = raw(wire)["b"]
    for v in (1, 3, 0):
        err = remote_error(envelope(body, v=v), Offer)
        assert (err.field, err.expected, err.got) == ("v", "2", v)
    for v in (True, "2", None):
        assert remote_error(envelope(body, v=v), Offer).field == ".v"
    err = remote_error(envelope({**body, "type": "Nope"}), Offer)
    assert (err.field, err.got) == ("b.type", "Nope")
    err = remote_error(wire, OfferReply)
    assert (err.field, err.expected, err.got) == ("b.type", "OfferReply", "Offer")
    err = remote_error(wire, (OfferReply, Transfer))
    assert err.expected == "OfferReply or Transfer"
    assert isinstance(codec.decode(wire, (OfferReply, Offer)), Offer)


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\xc1",  # never used in msgpack
        pack([2, {}]),  # not a map
        pack({"v": 2}),  # no body
        pack({"v": 2, "b": {"type": "Offer"}, "x": 1}),  # unknown envelope key
        envelope(_offer_body()) + b"\x00",  # trailing bytes
        b"\x91" * 5000,  # nesting beyond the parser's stack
        pack({"v": 2, "b": msgpack.ExtType(5, b"x")}),
        b"\x82\xa1v\x02\xa1b\x81\xa4type\xa2\xff\xfe",  # invalid UTF-8 in the type
    ],
)
def test_malformed_envelopes(data: bytes) -> None:
    remote_error(data, Offer)


def test_size_limits() -> None:
    big = {"type": "Ack", "agent": "a", "note": "x" * codec.DEFAULT_LIMIT}  # no other bound
    err = remote_error(envelope(big), Ack)  # refused before parsing
    assert "too large" in str(err)
    # a type's own limit holds even when a larger type was acceptable
    err = remote_error(envelope(big), (Ack, Welcome))
    assert "Ack too large" in str(err)
    with pytest.raises(LocalProtocolError, match="too large"):
        codec.encode(Ack("a", "x" * codec.DEFAULT_LIMIT))


@pytest.mark.parametrize(
    ("body", "field"),
    [
        (_offer_body(observer="o" * 65), "b.observer"),
        (_offer_body(mentor="\x01" * 65), "b.mentor"),
        (_offer_body(contract_id="o:" + "c" * 264), "b.contract_id"),
    ],
)
def test_names_and_contract_ids_are_bounded(body: dict[str, Any], field: str) -> None:
    """What the world echoes into events and settlements (a name, a contract id) is as
    long as a seat's name (64) or a contract id (64 + 1 + 200) at most."""
    err = remote_error(envelope(body), Offer)
    assert err.field == field and "length <= " in str(err)
    ok = _offer_body(observer="o" * 64, mentor="m" * 64, contract_id="o" * 64 + ":" + "c" * 200)
    assert codec.decode(envelope(ok), Offer).contract_id.endswith("c" * 200)
    remote_error(b"\x00" * (codec.MAX_MESSAGE_BYTES + 1), Welcome)
    # a Welcome is allowed up to MAX_MESSAGE_BYTES: a 10,000-state model (~1 MB) passes
    n = 10_000
    model = _model(R=np.zeros(n), n_cells=n, support=sp.csr_array(sp.eye_array(4 * n, n)))
    wire = codec.encode(Welcome("r", "a", 1, model, 10, {}, {}))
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
    ("field", "value", "error_field", "text"),
    [
        ("R", _arr("float32", [2], b"\x00" * 8), "b.R", "dtype 'float64'"),
        ("R", _arr("float64", [3], b"\x00" * 16), "b.R", "24 bytes"),  # 3 x 8 != 16
        ("R", _arr("float64", [2], struct.pack("<2d", 0.0, math.nan)), "b.R", "finite"),
        ("R", _arr("float64", [-1], b""), "b.R", "shape"),
        ("R", _arr("float64", [1, 1, 1, 1, 1], b"\x00" * 8), "b.R", "at most 4"),
        ("R", {"dtype": "float64", "shape": [0]}, "b.R", "exactly the fields"),
        ("R", [0.0, 1.0], "b.R", "an array map"),
        ("terminal", _arr("bool", [2], b"\x00\x02"), "b.terminal", "0 or 1"),
        ("cells", _arr("float64", [2, 2], b"\x00" * 32), "b.cells", "dtype 'int64'"),
        ("shape", [1, 2, 3], "b.shape", ""),
        ("shape", [1, 2.0], "b.shape[1]", ""),
        # well-formed arrays that do not describe one model (PublicModel.__post_init__)
        ("R", _arr("float64", [3], b"\x00" * 24), "b.R", "R and terminal of one length"),
        ("start_states", _arr("int64", [1], struct.pack("<q", 2)), "b.start_states", "[0, 2)"),
        ("cells", _arr("int64", [2, 2], struct.pack("<4q", 0, 0, 0, 5)), "b.cells", "1x2 grid"),
    ],
)
def test_bad_arrays(field: str, value: Any, error_field: str, text: str) -> None:
    body = _model_body()
    body[field] = value
    err = remote_error(envelope(body), PublicModel)
    assert err.field == error_field
    assert text in str(err)


@pytest.mark.parametrize(
    ("change", "text"),
    [
        ({"indptr": struct.pack("<5q", 0, 2, 1, 3, 3)}, "non-decreasing"),
        ({"indptr": struct.pack("<5q", 1, 1, 2, 3, 3)}, "non-decreasing from 0"),
        ({"indptr": struct.pack("<4q", 0, 1, 2, 3)}, "indptr of 5 entries"),
        ({"indptr": struct.pack("<5q", 0, 1, 2, 3, 4)}, "indptr[-1] = 4"),
        ({"indices": struct.pack("<3q", 1, 2, 0)}, "column indices in [0, 2)"),
        ({"indices": struct.pack("<3q", 1, -1, 0)}, "column indices"),
        ({"data": struct.pack("<3d", 1.0, math.inf, 1.0)}, "finite"),
        ({"shape": [4]}, "CSR shape"),
    ],
)
def test_bad_csr(change: dict[str, Any], text: str) -> None:
    body = _model_body()
    csr = body["support"]
    for k, v in change.items():
        if k == "shape":
            csr["shape"] = v
        else:
            csr[k]["data"] = v
            csr[k]["shape"] = [len(v) // 8]
    err = remote_error(envelope(body), PublicModel)
    assert err.field == "b.support" and text in str(err)


# ------------------------------------------------------------------ encode side errors


@pytest.mark.parametrize(
    ("msg", "field"),
    [
        (Offer("c", 1, "o", "m", 2, 3, 4, math.nan), "b.price"),
        (Offer("c", 1, "o", "m", 2, 3, 4, "1.5"), "b.price"),  # type: ignore[arg-type]
        (Offer("c", True, "o", "m", 2, 3, 4, 1.5), "b.game"),
        (Offer("c", -1, "o", "m", 2, 3, 4, 1.5), "b.game"),
        (GameStart("r", 0, {"a": -2}), "b.states[...]"),
        (StepRequest("r", 0, 0, {}, "ab"), "b.active"),  # type: ignore[arg-type]
    ],
)
def test_encode_refuses_what_a_peer_would_reject(msg: Any, field: str) -> None:
    with pytest.raises(LocalProtocolError) as info:
        codec.encode(msg)
    assert info.value.field == field


def test_encode_refuses_non_messages_and_bad_arrays() -> None:
    with pytest.raises(LocalProtocolError):
        codec.encode({"v": 2})  # type: ignore[arg-type]
    with pytest.raises(LocalProtocolError) as info:
        codec.encode(_model(R=np.array([1.0, math.inf])))
    assert info.value.field == "b.R"
    with pytest.raises(LocalProtocolError):
        codec.encode(_model(R=np.array(["a", "b"])))


# ------------------------------------------------------------------ authentication


def test_sign_is_hmac_sha256_rfc4231_case_1() -> None:
    tag = codec.sign(b"Hi There", b"\x0b" * 20)
    assert tag.hex() == "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"
    assert codec.verify(b"Hi There", b"\x0b" * 20, tag)
    assert not codec.verify(b"Hi there", b"\x0b" * 20, tag)
    with pytest.raises(LocalProtocolError):
        codec.sign(b"x", b"short")


def test_sign_with_keys_longer_than_a_block_rfc4231_cases_6_and_7() -> None:
    # codec.sign keys SHA-256 once per secret (RFC 2104's pads): a key over 64 bytes is
    # hashed first; the references are RFC 4231's, and stdlib hmac on every length
    key = b"\xaa" * 131
    case6 = b"Test Using Larger Than Block-Size Key - Hash Key First"
    assert codec.sign(case6, key).hex() == (
        "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"
    )
    case7 = (
        b"This is a test using a larger than block-size key and a larger than block-size "
        b"data. The key needs to be hashed before being used by the HMAC algorithm."
    )
    assert codec.sign(case7, key).hex() == (
        "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2"
    )
    rng = np.random.default_rng(3)
    for n in (16, 32, 63, 64, 65, 128):
        secret = rng.bytes(n)
        for m in (0, 1, 64, 151, 5000):
            data = rng.bytes(m)
            assert codec.sign(data, secret) == hmac.digest(secret, data, "sha256")
            assert codec.sign(data, secret) == codec.sign(data, secret)  # the keyed state is copied


def test_auth_covers_the_exact_body_bytes() -> None:
    msg = GameEndReply("r", 0, "obs", (Transfer("c", "obs", "men", 2.5),))
    wire = codec.encode(msg, secret=SECRET)
    env = raw(wire)
    assert env["auth"] == hmac.new(SECRET, pack(env["b"]), hashlib.sha256).digest()
    assert codec.decode(wire, GameEndReply, secret=SECRET) == msg
    assert codec.decode(wire, GameEndReply) == msg  # a receiver not requiring auth ignores it


def test_auth_failures_are_remote_errors_on_auth() -> None:
    msg = GameEndReply("r", 0, "obs", (Transfer("c", "obs", "men", 2.5),))
    wire = codec.encode(msg, secret=SECRET)
    tampered = wire.replace(struct.pack(">d", 2.5), struct.pack(">d", 25.0))
    assert tampered != wire
    assert codec.decode(tampered, GameEndReply).transfers[0].amount == 25.0  # well formed...
    assert remote_error(tampered, GameEndReply, secret=SECRET).field == "auth"  # ...not signed
    assert remote_error(wire, GameEndReply, secret=b"t" * 32).field == "auth"
    assert remote_error(codec.encode(msg), GameEndReply, secret=SECRET).field == "auth"
    env = raw(wire)
    env["auth"] = b"\x00" * 5
    assert remote_error(pack(env), GameEndReply).field == "auth"  # malformed, even unasked


def test_secret_lookup_by_signer() -> None:
    secrets = {"obs": SECRET}
    wire = codec.encode(Action("r", 0, 0, "obs", 1), secret=SECRET)
    back = codec.decode(wire, Action, secret=lambda m: secrets[m.agent])
    assert back.agent == "obs"
    spoof = codec.encode(Action("r", 0, 0, "ghost", 1), secret=SECRET)
    err = remote_error(spoof, Action, secret=lambda m: secrets[m.agent])
    assert err.field == "auth" and "unknown signer" in str(err)
    err = remote_error(spoof, Action, secret=lambda m: secrets.get(m.agent))
    assert err.field == "auth"


# ------------------------------------------------------------------ error replies


def test_error_reply_of_a_remote_error() -> None:
    err = RemoteProtocolError(
        "bad Offer", field="b.price", expected="a finite number", got=math.nan
    )
    wire = codec.encode_error(err)
    assert raw(wire)["b"] == {
        "type": "Error",
        "code": "bad_message",
        "field": "b.price",
        "expected": "a finite number",
        "got": "nan",
        "message": "bad Offer",
    }
    again = codec.decode_error(wire).to_exception()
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


def test_zenohs_own_error_payload_is_an_error_reply_too() -> None:
    """A timed-out query comes back with Zenoh's own text, not an envelope (docs/ZENOH.md)."""
    reply = codec.decode_error(b"Timeout")
    assert (reply.code, reply.message) == ("transport", "Timeout")
    assert codec.decode_error(b"\xff\xfe").code == "transport"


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


def _decodes_or_remote_error(data: bytes, expected: Any = tuple(ALL_CLASSES)) -> None:
    with contextlib.suppress(RemoteProtocolError):
        codec.decode(data, expected)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_only_raise_remote_errors(data: bytes) -> None:
    _decodes_or_remote_error(data)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(codec.MESSAGE_TYPES)), msgpack_values, msgpack_values)
def test_random_bodies_only_raise_remote_errors(t: str, body: Any, top: Any) -> None:
    if isinstance(body, dict):
        body["type"] = t
    _decodes_or_remote_error(envelope(body))
    _decodes_or_remote_error(pack(top))


def _paths(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [path]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*path, k))
    elif isinstance(obj, list):
        for k, v in enumerate(obj):
            out += _paths(v, (*path, k))
    return out


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(any_message, st.data())
def test_mutated_messages_only_raise_remote_errors(msg: Any, data: st.DataObject) -> None:
    with contextlib.suppress(LocalProtocolError):  # a drawn message over its size limit
        tree = raw(codec.encode(msg))
        path = data.draw(st.sampled_from(_paths(tree)[1:]))
        replacement = data.draw(msgpack_values)
        node = tree
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = replacement
        _decodes_or_remote_error(pack(tree), type(msg))


def test_truncated_messages_are_remote_errors() -> None:
    wire = codec.encode(Welcome("r", "a", 7, _model(), 3, {"m": messages.Kind.MENTOR}, {}))
    for cut in range(0, len(wire), 7):
        remote_error(wire[:cut], Welcome)


# ------------------------------------------------------------ docs/PROTOCOL.md in sync

PROTOCOL_MD = (Path(__file__).resolve().parents[1] / "docs" / "PROTOCOL.md").read_text()


@pytest.mark.parametrize("name", sorted(codec.MESSAGE_TYPES))
def test_protocol_md_documents_every_type_and_field(name: str) -> None:
    section = PROTOCOL_MD.split(f"#### {name}\n", 1)
    assert len(section) == 2, f"docs/PROTOCOL.md has no '#### {name}' section"
    table = section[1].split("\n#### ", 1)[0].split("\n## ", 1)[0]
    documented = set(re.findall(r"^\| `(\w+)` \|", table, flags=re.MULTILINE))
    assert documented == set(codec.MESSAGE_TYPES[name].__struct_fields__)


def test_protocol_md_examples_hold() -> None:
    block = PROTOCOL_MD.split("is these bytes:\n\n```\n", 1)[1].split("```", 1)[0]
    assert bytes.fromhex(block) == codec.encode(Action("r1", 0, 5, "mentor", 2))
    tag = re.search(r"`auth` =\s+`([0-9a-f]{64})`", PROTOCOL_MD)
    assert tag is not None
    secret = bytes(range(32))
    msg = Action("r1", 0, 5, "mentor", 2)
    independent = hmac.new(secret, pack(raw(codec.encode(msg))["b"]), hashlib.sha256)
    assert independent.hexdigest() == tag.group(1)
    assert raw(codec.encode(msg, secret=secret))["auth"].hex() == tag.group(1)


def test_contract_of_an_offer_keeps_its_terms() -> None:
    o = Offer("c", 4, "o", "m", 17, 17, 3, 0.75, 2)
    assert Contract.of(o) == Contract("c", "o", "m", 4, 17, 3, 0.75, 17)


@pytest.mark.parametrize(
    "data",
    [
        b"\x83\xa1v\x02\xa1b" + b"\x91" * 60_000 + b"\xc0" + b"\xa4auth\xc4\x20" + b"\0" * 32,
        b"\x82\xa1v\x02\xa1b" + b"\x81\xa1k" * 20_000 + b"\xc0",
        b"\x91" * 100_000 + b"\xc0",
    ],
    ids=["array_in_b", "map_in_b", "array"],
)
def test_bytes_nested_too_deeply_are_a_remote_error_not_a_crash(data: bytes) -> None:
    """msgspec recurses once per level: a few kB nested thousands deep raised
    RecursionError through decode, which ended the world (an agent's own login could send
    it as a reply). They are a peer's malformed bytes like any other."""
    from protocol.messages import JoinRequest, Replies

    for expected in (Action, Replies, JoinRequest):
        with pytest.raises(RemoteProtocolError):  # too deep, or too large for the type
            codec.decode(data, expected, secret=b"k" * 32 if expected is not JoinRequest else None)
    assert codec.decode_error(data).code == "transport"
