"""msgpack encoding of every protocol message, with strict validation (docs/PROTOCOL.md).

Wire form: a msgpack map ``{"v": PROTOCOL_VERSION, "t": "<TypeName>", "b": {fields}}``,
optionally with ``"auth"``: an HMAC-SHA256 tag over the exact bytes of the ``v``, ``t`` and
``b`` values. Zenoh does not tell a receiver who sent a message (ZENOH.md), so whatever
moves money or an agent is signed with the secret the world issued at join.

The schema is *derived* from the dataclasses in :mod:`protocol.messages` and their type
hints: adding a message type there needs no code here (a field type outside the grammar
below fails at import). The grammar: ``int`` (bool is not an int), ``float`` (ints
accepted; finite unless the field is listed in :data:`NON_FINITE_OK`), ``bool``,
``str``, ``bytes``, ``StrEnum`` subclasses, ``X | None``, ``tuple[X, ...]``,
``tuple[X, Y]``, ``dict[str, X]``, nested dataclasses, numpy arrays of float64 / int64 /
bool (``{"dtype", "shape", "data"}``) and scipy CSR arrays (``{"shape", "indptr",
"indices", "data"}``).

Decoding never raises anything but :class:`RemoteProtocolError` on any input bytes: a
peer's garbage becomes a ``query.reply_err(...)`` or a counted drop, never a crash
(STYLE.md §5). Encoding checks the same schema and raises :class:`LocalProtocolError`, so
we never send what a peer would have to reject.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hmac
import math
import numbers
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final, TypeVar, overload

import msgpack
import numpy as np
import scipy.sparse as sp

from protocol import messages
from protocol.errors import (
    UNSET,
    InvalidValueError,
    LocalProtocolError,
    ProtocolError,
    RemoteProtocolError,
)

__all__ = [
    "AUTH_BYTES",
    "DEFAULT_LIMIT",
    "MAX_MESSAGE_BYTES",
    "MESSAGE_TYPES",
    "NON_FINITE_OK",
    "PROTOCOL_VERSION",
    "TYPE_LIMITS",
    "ErrorReply",
    "SecretLookup",
    "decode",
    "decode_error",
    "encode",
    "encode_error",
    "limit_of",
    "sign",
    "type_name",
    "verify",
]

PROTOCOL_VERSION: Final = 1
"""The major version: any change of a schema (a field added, renamed, retyped) bumps it."""

MAX_MESSAGE_BYTES: Final = 8 * 1024 * 1024
"""No message may be larger (a Welcome carrying a 10,000-state public model fits)."""

DEFAULT_LIMIT: Final = 64 * 1024
"""The size limit of every type not listed in :data:`TYPE_LIMITS`."""

TYPE_LIMITS: Final[Mapping[str, int]] = {
    "Welcome": MAX_MESSAGE_BYTES,
    "PublicModel": MAX_MESSAGE_BYTES,
    "GameEndReply": MAX_MESSAGE_BYTES,  # per-state maps (fig3): 6 maps x 10,000 floats
    "GameEnd": 1024 * 1024,  # state histories: max_steps x agents ints
}

NON_FINITE_OK: Final = frozenset({"GameEndReply.metrics", "GameEndReply.maps"})
"""Fields whose floats may be NaN or ±inf: reports only (VOD or regret undefined), never
money or dynamics. Every other float on the wire must be finite."""

AUTH_BYTES: Final = 32
"""Length of an HMAC-SHA256 tag."""

MIN_SECRET_BYTES: Final = 16
ARRAY_DTYPES: Final[Mapping[str, np.dtype[Any]]] = {
    "float64": np.dtype("<f8"),
    "int64": np.dtype("<i8"),
    "bool": np.dtype("|b1"),
}
"""Array dtypes allowed on the wire, with their byte order (little-endian)."""

MAX_NDIM: Final = 4
MAX_ERROR_TEXT: Final = 1000
INT_MIN: Final = -(2**63)
INT_MAX: Final = 2**64 - 1  # msgpack carries int64 and uint64 (seeds are uint64)
_ENVELOPE_KEYS: Final = ("v", "t", "b", "auth")

T = TypeVar("T")
SecretLookup = Callable[[object], bytes | None]
"""Finds the signer's secret from the decoded (not yet verified) message, e.g.
``lambda m: secrets[m.payer]``; ``None``, a ``KeyError`` or an ``AttributeError`` (a
message type without that field) means an unknown signer."""


# ----------------------------------------------------------------------- error reply


@dataclass(frozen=True, slots=True)
class ErrorReply:
    """The body of a ``query.reply_err(...)``: why a request was refused (wire type "Error").

    ``code`` is machine-readable: ``bad_message`` (the request was malformed: a
    RemoteProtocolError on our side), ``unauthenticated`` (its ``auth`` was missing or
    wrong), ``invalid_value``, ``refused`` (well-formed but not allowed), ``internal``
    (our bug). ``field`` / ``expected`` / ``got`` name the offending part when known.
    """

    code: str
    field: str | None
    expected: str | None
    got: str | None
    message: str

    def to_exception(self) -> RemoteProtocolError:
        """The refusal as an exception on the asking side (the answering peer complained)."""
        text = f"peer replied {self.code}" + (f": {self.message}" if self.message else "")
        return RemoteProtocolError(
            text,
            field=self.field,
            expected=self.expected,
            got=UNSET if self.got is None else self.got,
        )


# ------------------------------------------------------------------- schema nodes


class _SchemaError(Exception):
    """Internal: a value did not match its schema node (``path`` is the dotted field)."""

    def __init__(self, path: str, expected: str, got: object = UNSET, note: str = "") -> None:
        super().__init__(path)
        self.path, self.expected, self.got, self.note = path, expected, got, note


class _Node:
    """One schema node: ``encode`` checks our value, ``decode`` checks a peer's."""

    expected: str = "a value"

    def encode(self, value: Any, path: str) -> Any:
        raise NotImplementedError

    def decode(self, raw: Any, path: str) -> Any:
        raise NotImplementedError


class _Int(_Node):
    expected = "an int"

    def encode(self, value: Any, path: str) -> Any:
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
            raise _SchemaError(path, self.expected, value)
        number = int(value)
        if not INT_MIN <= number <= INT_MAX:
            raise _SchemaError(path, "an int that fits int64 or uint64", value)
        return number

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is not int:  # msgpack gives int or bool; bool is not an int
            raise _SchemaError(path, self.expected, raw)
        return raw


class _Float(_Node):
    def __init__(self, finite: bool) -> None:
        self.finite = finite
        self.expected = "a finite number" if finite else "a number"

    def encode(self, value: Any, path: str) -> Any:
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
            raise _SchemaError(path, self.expected, value)
        number = float(value)
        if self.finite and not math.isfinite(number):
            raise _SchemaError(path, self.expected, value)
        return number

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is int:
            return float(raw)  # |int| <= 2**64 always converts
        if type(raw) is not float or (self.finite and not math.isfinite(raw)):
            raise _SchemaError(path, self.expected, raw)
        return raw


class _Bool(_Node):
    expected = "a bool"

    def encode(self, value: Any, path: str) -> Any:
        if not isinstance(value, bool | np.bool_):
            raise _SchemaError(path, self.expected, value)
        return bool(value)

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is not bool:
            raise _SchemaError(path, self.expected, raw)
        return raw


class _Str(_Node):
    expected = "a str"

    def encode(self, value: Any, path: str) -> Any:
        if not isinstance(value, str):
            raise _SchemaError(path, self.expected, value)
        return str(value)

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is not str:
            raise _SchemaError(path, self.expected, raw)
        return raw


class _Bytes(_Node):
    expected = "bytes (msgpack bin)"

    def encode(self, value: Any, path: str) -> Any:
        if not isinstance(value, bytes | bytearray):
            raise _SchemaError(path, self.expected, value)
        return bytes(value)

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is not bytes:
            raise _SchemaError(path, self.expected, raw)
        return raw


class _Enum(_Node):
    def __init__(self, cls: type[enum.Enum]) -> None:
        self.cls = cls
        self.values = {str(m.value): m for m in cls}
        self.expected = "one of " + ", ".join(repr(v) for v in self.values)

    def encode(self, value: Any, path: str) -> Any:
        if isinstance(value, self.cls):
            return str(value.value)
        if isinstance(value, str) and value in self.values:
            return value
        raise _SchemaError(path, self.expected, value)

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is not str or raw not in self.values:
            raise _SchemaError(path, self.expected, raw)
        return self.values[raw]


class _Optional(_Node):
    def __init__(self, inner: _Node) -> None:
        self.inner = inner
        self.expected = f"{inner.expected} or nil"

    def encode(self, value: Any, path: str) -> Any:
        return None if value is None else self.inner.encode(value, path)

    def decode(self, raw: Any, path: str) -> Any:
        return None if raw is None else self.inner.decode(raw, path)


class _VarTuple(_Node):
    def __init__(self, item: _Node) -> None:
        self.item = item
        self.expected = "an array"

    def encode(self, value: Any, path: str) -> Any:
        if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | np.ndarray):
            raise _SchemaError(path, "a sequence", value)
        return [self.item.encode(x, f"{path}[{i}]") for i, x in enumerate(value)]

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is not list:
            raise _SchemaError(path, self.expected, raw)
        return tuple(self.item.decode(x, f"{path}[{i}]") for i, x in enumerate(raw))


class _FixedTuple(_Node):
    def __init__(self, items: Sequence[_Node]) -> None:
        self.items = tuple(items)
        self.expected = f"an array of {len(self.items)} items"

    def encode(self, value: Any, path: str) -> Any:
        if isinstance(value, str | bytes) or not isinstance(value, Sequence):
            raise _SchemaError(path, f"a sequence of {len(self.items)} items", value)
        if len(value) != len(self.items):
            raise _SchemaError(path, f"a sequence of {len(self.items)} items", value)
        return [
            n.encode(x, f"{path}[{i}]")
            for i, (n, x) in enumerate(zip(self.items, value, strict=True))
        ]

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is not list or len(raw) != len(self.items):
            raise _SchemaError(path, self.expected, raw)
        return tuple(
            n.decode(x, f"{path}[{i}]")
            for i, (n, x) in enumerate(zip(self.items, raw, strict=True))
        )


class _Dict(_Node):
    expected = "a map with str keys"

    def __init__(self, value: _Node) -> None:
        self.value = value

    def encode(self, value: Any, path: str) -> Any:
        if not isinstance(value, Mapping):
            raise _SchemaError(path, "a mapping", value)
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise _SchemaError(path, "str keys", k, "a key is not a str")
            out[str(k)] = self.value.encode(v, f"{path}[{_key(k)}]")
        return out

    def decode(self, raw: Any, path: str) -> Any:
        if type(raw) is not dict:
            raise _SchemaError(path, self.expected, raw)
        out = {}
        for k, v in raw.items():
            if type(k) is not str:
                raise _SchemaError(path, "str keys", k, "a key is not a str")
            out[k] = self.value.decode(v, f"{path}[{_key(k)}]")
        return out


def _key(key: str) -> str:
    """A map key as it appears in a field path (``b.states['alice']``), cut short."""
    text = repr(key)
    return text if len(text) <= 40 else text[:37] + "..."


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _map_fields(raw: Any, path: str, names: Sequence[str], what: str) -> dict[str, Any]:
    """``raw`` as a map holding exactly ``names`` (no unknown, none missing)."""
    if type(raw) is not dict:
        raise _SchemaError(path, what, raw)
    for k in raw:
        if type(k) is not str or k not in names:
            raise _SchemaError(
                _join(path, str(k)[:40]),
                "no such field: one of " + ", ".join(names),
                k,
                "unknown field",
            )
    for n in names:
        if n not in raw:
            raise _SchemaError(_join(path, n), "the field to be present", note="missing field")
    return raw


class _Array(_Node):
    """A numpy array: ``{"dtype": "float64"|"int64"|"bool", "shape": [..], "data": bytes}``."""

    def __init__(self, dtype: np.dtype[Any]) -> None:
        self.dtype = dtype
        self.name = dtype.name
        self.wire = ARRAY_DTYPES[self.name]
        self.expected = f"an array map {{dtype, shape, data}} of dtype {self.name}"

    def encode(self, value: Any, path: str) -> Any:
        if not isinstance(value, np.ndarray):
            raise _SchemaError(path, f"a numpy array of {self.name}", value)
        if not np.can_cast(value.dtype, self.dtype, casting="safe"):
            raise _SchemaError(path, f"a numpy array of {self.name}", value.dtype.name)
        if value.ndim > MAX_NDIM:
            raise _SchemaError(_join(path, "shape"), f"at most {MAX_NDIM} dimensions", value.shape)
        arr = np.ascontiguousarray(value, dtype=self.wire)
        if self.name == "float64" and not np.isfinite(arr).all():
            raise _SchemaError(path, "finite values", "a NaN or inf")
        return {"dtype": self.name, "shape": list(arr.shape), "data": arr.tobytes()}

    def decode(self, raw: Any, path: str) -> Any:
        fields = _map_fields(raw, path, ("dtype", "shape", "data"), self.expected)
        dtype, shape, data = fields["dtype"], fields["shape"], fields["data"]
        if type(dtype) is not str or dtype != self.name:
            raise _SchemaError(_join(path, "dtype"), repr(self.name), dtype)
        if (
            type(shape) is not list
            or len(shape) > MAX_NDIM
            or any(type(d) is not int or not 0 <= d <= MAX_MESSAGE_BYTES for d in shape)
        ):
            raise _SchemaError(
                _join(path, "shape"),
                f"an array of at most {MAX_NDIM} ints in [0, {MAX_MESSAGE_BYTES}]",
                shape,
            )
        if type(data) is not bytes:
            raise _SchemaError(_join(path, "data"), "bytes (msgpack bin)", data)
        size = math.prod(shape)
        if size * self.wire.itemsize != len(data):
            raise _SchemaError(
                _join(path, "data"),
                f"{size * self.wire.itemsize} bytes (shape {shape} x {self.wire.itemsize})",
                f"{len(data)} bytes",
            )
        if self.name == "bool" and (np.frombuffer(data, dtype=np.uint8) > 1).any():
            raise _SchemaError(_join(path, "data"), "bool bytes 0 or 1", "another byte")
        arr = np.frombuffer(data, dtype=self.wire).reshape(shape).astype(self.dtype, copy=True)
        if self.name == "float64" and not np.isfinite(arr).all():
            raise _SchemaError(_join(path, "data"), "finite values", "a NaN or inf")
        return arr


_INDEX_MAX: Final = 2**31 - 1
_F8: Final = _Array(np.dtype(np.float64))
_I8: Final = _Array(np.dtype(np.int64))


class _CSR(_Node):
    """A scipy CSR array: ``{"shape": [r, c], "indptr", "indices", "data"}`` (arrays)."""

    expected = "a CSR map {shape, indptr, indices, data}"

    def encode(self, value: Any, path: str) -> Any:
        if not isinstance(value, sp.csr_array | sp.csr_matrix):
            raise _SchemaError(path, "a scipy CSR array", type(value).__name__)
        return {
            "shape": [int(value.shape[0]), int(value.shape[1])],
            "indptr": _I8.encode(value.indptr, _join(path, "indptr")),
            "indices": _I8.encode(value.indices, _join(path, "indices")),
            "data": _F8.encode(value.data, _join(path, "data")),
        }

    def decode(self, raw: Any, path: str) -> Any:
        fields = _map_fields(raw, path, ("shape", "indptr", "indices", "data"), self.expected)
        shape = fields["shape"]
        if (
            type(shape) is not list
            or len(shape) != 2
            or any(type(d) is not int or not 0 <= d <= _INDEX_MAX for d in shape)
        ):
            raise _SchemaError(
                _join(path, "shape"), f"[rows, cols], ints in [0, {_INDEX_MAX}]", shape
            )
        rows, cols = shape
        indptr = _I8.decode(fields["indptr"], _join(path, "indptr"))
        indices = _I8.decode(fields["indices"], _join(path, "indices"))
        data = _F8.decode(fields["data"], _join(path, "data"))
        for name, arr in (("indptr", indptr), ("indices", indices), ("data", data)):
            if arr.ndim != 1:
                raise _SchemaError(_join(path, f"{name}.shape"), "one dimension", list(arr.shape))
        if indptr.shape[0] != rows + 1:
            raise _SchemaError(
                _join(path, "indptr"), f"{rows + 1} entries (rows + 1)", indptr.shape[0]
            )
        if indptr[0] != 0 or (np.diff(indptr) < 0).any():
            raise _SchemaError(_join(path, "indptr"), "non-decreasing from 0", "another sequence")
        nnz = int(indptr[-1])
        if indices.shape[0] != nnz or data.shape[0] != nnz:
            raise _SchemaError(
                _join(path, "indices"),
                f"indices and data of indptr[-1] = {nnz} entries",
                f"{indices.shape[0]} and {data.shape[0]}",
            )
        if nnz and (indices.min() < 0 or indices.max() >= cols):
            raise _SchemaError(_join(path, "indices"), f"column indices in [0, {cols})", "outside")
        return sp.csr_array((data, indices, indptr), shape=(rows, cols))


class _Dataclass(_Node):
    """A message (or nested record): a map of exactly its fields."""

    def __init__(self, cls: type) -> None:
        self.cls = cls
        self.expected = f"a map of {cls.__name__} fields"
        self.fields: dict[str, _Node] = {}

    def encode(self, value: Any, path: str) -> Any:
        if not isinstance(value, self.cls):
            raise _SchemaError(path, f"a {self.cls.__name__}", type(value).__name__)
        return {
            n: node.encode(getattr(value, n), _join(path, n)) for n, node in self.fields.items()
        }

    def decode(self, raw: Any, path: str) -> Any:
        names = tuple(self.fields)
        fields = _map_fields(raw, path, names, self.expected)
        values = {n: node.decode(fields[n], _join(path, n)) for n, node in self.fields.items()}
        try:
            return self.cls(**values)
        except (ProtocolError, InvalidValueError, ValueError, TypeError) as err:
            # a message that validates itself on construction refused the values
            raise _SchemaError(
                path, f"valid {self.cls.__name__} values", note=str(err)[:MAX_ERROR_TEXT]
            ) from err


# ------------------------------------------------------------------ schema building


_NODES: dict[type, _Dataclass] = {}


def _node_for(tp: Any, where: str) -> _Node:
    """The schema node of a type hint (``where``: ``"Type.field"``, for errors)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    finite = where not in NON_FINITE_OK
    if tp is bool:
        return _Bool()
    if tp is int:
        return _Int()
    if tp is float:
        return _Float(finite)
    if tp is str:
        return _Str()
    if tp is bytes:
        return _Bytes()
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return _Enum(tp)
    if isinstance(tp, type) and issubclass(tp, sp.csr_array):
        return _CSR()
    if origin is np.ndarray and len(args) == 2:
        (scalar,) = typing.get_args(args[1]) or (None,)
        dtype = np.dtype(scalar) if scalar is not None else None
        if dtype is None or dtype.name not in ARRAY_DTYPES:
            raise TypeError(f"{where}: arrays on the wire are {list(ARRAY_DTYPES)}, got {tp}")
        return _Array(dtype)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1 and len(args) == 2:
            return _Optional(_node_for(inner[0], where))
        raise TypeError(f"{where}: only `X | None` unions are supported, got {tp}")
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _VarTuple(_node_for(args[0], where))
        if args:
            return _FixedTuple([_node_for(a, where) for a in args])
    if origin is dict and len(args) == 2 and args[0] is str:
        return _Dict(_node_for(args[1], where))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _dataclass_node(tp)
    raise TypeError(f"{where}: no wire encoding for field type {tp!r}")


def _dataclass_node(cls: type) -> _Dataclass:
    node = _NODES.get(cls)
    if node is None:
        node = _NODES[cls] = _Dataclass(cls)
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            node.fields[f.name] = _node_for(hints[f.name], f"{cls.__name__}.{f.name}")
    return node


def _discover() -> dict[str, type]:
    """Every dataclass defined in protocol.messages, plus ErrorReply (wire name "Error")."""
    found: dict[str, type] = {
        obj.__name__: obj
        for obj in vars(messages).values()
        if isinstance(obj, type)
        and dataclasses.is_dataclass(obj)
        and obj.__module__ == messages.__name__
    }
    found["Error"] = ErrorReply
    return found


MESSAGE_TYPES: Final[Mapping[str, type]] = _discover()
"""Wire type name → message class. Built (and every schema compiled) at import."""

_NAME_OF: Final = {cls: name for name, cls in MESSAGE_TYPES.items()}
for _cls in MESSAGE_TYPES.values():
    _dataclass_node(_cls)


def type_name(cls: type) -> str:
    """The wire name (``"t"``) of a message class."""
    try:
        return _NAME_OF[cls]
    except KeyError:
        raise LocalProtocolError(
            "not a protocol message type", field="t", expected="a message class", got=cls
        ) from None


def limit_of(name: str) -> int:
    """The size limit in bytes of the message type ``name``."""
    return TYPE_LIMITS.get(name, DEFAULT_LIMIT)


# ------------------------------------------------------------------ authentication


def _check_secret(secret: object) -> bytes:
    if not isinstance(secret, bytes) or len(secret) < MIN_SECRET_BYTES:
        raise LocalProtocolError(
            "bad secret", field="secret", expected=f"bytes of length >= {MIN_SECRET_BYTES}"
        )
    return secret


def sign(data: bytes, secret: bytes) -> bytes:
    """HMAC-SHA256 of ``data`` under ``secret`` (32 bytes)."""
    return hmac.digest(_check_secret(secret), data, "sha256")


def verify(data: bytes, secret: bytes, tag: bytes) -> bool:
    """Whether ``tag`` is the HMAC-SHA256 of ``data`` (constant-time comparison)."""
    return hmac.compare_digest(sign(data, secret), tag)


# ------------------------------------------------------------------ encode / decode


def _packb(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def encode(msg: object, *, secret: bytes | None = None) -> bytes:
    """The wire bytes of ``msg``; signed with ``secret`` if given.

    Raises :class:`LocalProtocolError` (naming the field) if ``msg`` does not fit its
    schema or its type's size limit: our bug, caught before a peer has to reject it.
    """
    fast = _fast_encode(msg, secret)
    if fast is not None:
        return fast
    name = type_name(type(msg))
    try:
        body = _NODES[type(msg)].encode(msg, "b")
    except _SchemaError as err:
        raise LocalProtocolError(
            f"cannot encode {name}" + (f": {err.note}" if err.note else ""),
            field=err.path or None,
            expected=err.expected,
            got=err.got,
        ) from None
    v, t = _packb(PROTOCOL_VERSION), _packb(name)
    b = _packb(body)
    parts = [b"\xa1v", v, b"\xa1t", t, b"\xa1b", b]
    if secret is not None:
        parts += [b"\xa4auth", _packb(sign(v + t + b, secret))]
    data = _packb_map_header(len(parts) // 2) + b"".join(parts)
    if len(data) > limit_of(name):
        raise LocalProtocolError(
            f"{name} too large", expected=f"at most {limit_of(name)} bytes", got=len(data)
        )
    return data


def _packb_map_header(n: int) -> bytes:
    return bytes([0x80 | n])  # fixmap: the envelope has at most 4 entries


def _summary(got: object) -> object:
    """A peer's value, cut short: an error quotes it, but never costs a huge ``repr``."""
    if isinstance(got, list | dict) and len(got) > 8:
        return f"<{type(got).__name__} of {len(got)} items>"
    if isinstance(got, str) and len(got) > 100:
        return got[:100] + "..."
    if isinstance(got, bytes) and len(got) > 100:
        return got[:100] + b"..."
    return got


def _remote(err: _SchemaError, message: str) -> RemoteProtocolError:
    return RemoteProtocolError(
        f"{message}: {err.note}" if err.note else message,
        field=err.path or None,
        expected=err.expected,
        got=_summary(err.got),
    )


def _envelope(data: bytes) -> dict[str, tuple[Any, bytes]]:
    """The envelope's entries: key → (value, its exact bytes). Peer bytes only raise
    RemoteProtocolError."""
    unpacker = msgpack.Unpacker(
        raw=False, strict_map_key=False, use_list=True, max_buffer_size=MAX_MESSAGE_BYTES
    )
    entries: dict[str, tuple[Any, bytes]] = {}
    try:
        unpacker.feed(data)
        n = unpacker.read_map_header()
        for _ in range(n):
            key = unpacker.unpack()
            if type(key) is not str or key not in _ENVELOPE_KEYS:
                raise _SchemaError(
                    str(key)[:40], "an envelope key: v, t, b or auth", key, "unknown field"
                )
            if key in entries:
                raise _SchemaError(key, "each envelope key once", key, "duplicate key")
            start = unpacker.tell()
            value = unpacker.unpack()
            entries[key] = (value, data[start : unpacker.tell()])
        if unpacker.tell() != len(data):
            raise _SchemaError(
                "", "one msgpack map", f"{len(data) - unpacker.tell()} trailing bytes"
            )
    except _SchemaError as err:
        raise _remote(err, "malformed envelope") from None
    except Exception as err:  # any parser failure on peer bytes is the peer's fault
        raise RemoteProtocolError(
            "malformed msgpack", expected="a msgpack map (the envelope)", got=f"{err!r}"[:200]
        ) from None
    return entries


@overload
def decode(
    data: bytes,
    expected: type[T],
    *,
    secret: bytes | SecretLookup | None = None,
) -> T: ...


@overload
def decode(
    data: bytes,
    expected: tuple[type, ...] | None = None,
    *,
    secret: bytes | SecretLookup | None = None,
) -> object: ...


def decode(
    data: bytes,
    expected: type[Any] | tuple[type, ...] | None = None,
    *,
    secret: bytes | SecretLookup | None = None,
) -> object:
    """The message in ``data``, fully validated; ``expected`` restricts its type.

    With ``secret`` (bytes, or a :data:`SecretLookup` of the signer's secret from the
    decoded message), the ``auth`` tag must be present and valid. Every problem raises
    :class:`RemoteProtocolError` naming the field (``"v"``, ``"t"``, ``"b.offer.price"``,
    ``"auth"``), what was expected and what arrived; nothing else escapes (a
    :class:`LocalProtocolError` only for our misuse: ``expected`` not a message type,
    ``data`` not bytes).
    """
    allowed = _expected_names(expected)  # type: ignore[arg-type]  # types and tuples hash
    if not isinstance(data, bytes | bytearray | memoryview):
        raise LocalProtocolError("decode takes bytes", expected="bytes", got=type(data).__name__)
    if type(data) is not bytes:
        data = bytes(data)
    cap = _cap(allowed)
    if len(data) > cap:
        raise RemoteProtocolError(
            "message too large", expected=f"at most {cap} bytes", got=len(data)
        )
    fast = _fast_decode(data, allowed, secret)
    if fast is not None:
        return fast
    entries = _envelope(data)
    for key in ("v", "t", "b"):
        if key not in entries:
            raise RemoteProtocolError(
                "missing field", field=key, expected="the field to be present"
            )
    (v, v_bytes), (t, t_bytes), (b, b_bytes) = entries["v"], entries["t"], entries["b"]
    if type(v) is not int or v != PROTOCOL_VERSION:
        raise RemoteProtocolError(
            "unsupported protocol version", field="v", expected=str(PROTOCOL_VERSION), got=v
        )
    if type(t) is not str or t not in MESSAGE_TYPES:
        raise RemoteProtocolError(
            "unknown message type", field="t", expected="a known message type name", got=t
        )
    if allowed and t not in allowed:
        raise RemoteProtocolError(
            "unexpected message type", field="t", expected=" or ".join(sorted(allowed)), got=t
        )
    if len(data) > limit_of(t):
        raise RemoteProtocolError(
            f"{t} too large", expected=f"at most {limit_of(t)} bytes", got=len(data)
        )
    auth: object = entries["auth"][0] if "auth" in entries else None
    if auth is not None and (type(auth) is not bytes or len(auth) != AUTH_BYTES):
        raise RemoteProtocolError(
            "malformed auth", field="auth", expected=f"{AUTH_BYTES} bytes", got=auth
        )
    try:
        msg = _NODES[MESSAGE_TYPES[t]].decode(b, "b")
    except _SchemaError as err:
        raise _remote(err, f"bad {t} message") from None
    if secret is not None:
        _check_auth(msg, auth, v_bytes + t_bytes + b_bytes, secret)
    return msg


# ------------------------------------------------------------ the lockstep step's fast path
#
# StepRequest and Action cross the wire every step, so they skip the schema tree when
# they are exactly well formed. The fast path produces the very bytes of the generic
# encoder and accepts only what the generic decoder accepts, in canonical form; anything
# else falls back to the generic path (which then gives the precise error).


def _is_int(x: object) -> bool:
    return type(x) is int and INT_MIN <= x <= INT_MAX


def _ints_by_name(states: object) -> bool:
    """A dict of str → int in range (a loop: cheaper than ``all`` over a generator)."""
    if type(states) is not dict:
        return False
    for k, v in states.items():
        if type(k) is not str or type(v) is not int or not INT_MIN <= v <= INT_MAX:
            return False
    return True


def _strs(items: Any, kind: type) -> bool:
    """A ``kind`` (tuple or list) of str."""
    if type(items) not in (kind,):  # ("is not" would narrow Any to object for mypy)
        return False
    for a in items:  # noqa: SIM110 (a loop: cheaper than ``all`` over a generator)
        if type(a) is not str:
            return False
    return True


def _action_body(msg: messages.Action) -> bytes | None:
    """An Action's packed body, or None to take the generic path."""
    if type(msg.agent) is str and _is_int(msg.game) and _is_int(msg.t) and _is_int(msg.action):
        return _packb({"agent": msg.agent, "game": msg.game, "t": msg.t, "action": msg.action})
    return None


_CONTRACT_FIELDS: Final = (
    "contract_id", "observer", "mentor", "game", "s", "s_m", "price", "cell",
)  # fmt: skip
_CONTRACT_KEYS: Final = frozenset(_CONTRACT_FIELDS)


def _contract_values(v: Sequence[Any]) -> bool:
    """The eight values of a Contract, each of its exact wire type (a finite float price),
    ints in range (written out: this runs for every contract of every step)."""
    return (
        type(v[0]) is str and type(v[1]) is str and type(v[2]) is str
        and type(v[3]) is int and type(v[4]) is int and type(v[5]) is int
        and type(v[6]) is float and type(v[7]) is int
        and 0 <= v[3] <= INT_MAX and 0 <= v[4] <= INT_MAX and 0 <= v[5] <= INT_MAX
        and 0 <= v[7] <= INT_MAX and math.isfinite(v[6])
    )  # fmt: skip


def _fast_contracts_out(contracts: object) -> list[dict[str, Any]] | None:
    """A StepRequest's contracts as the generic encoder writes them, or None."""
    if type(contracts) is not tuple:
        return None
    out = []
    for c in contracts:
        if type(c) is not messages.Contract:
            return None
        values = (c.contract_id, c.observer, c.mentor, c.game, c.s, c.s_m, c.price, c.cell)
        if not _contract_values(values):
            return None
        out.append(dict(zip(_CONTRACT_FIELDS, values, strict=True)))
    return out


# a game's contracts travel with every step: decoded (validated) once, then looked up
_CONTRACTS_SEEN: dict[tuple[Any, ...], messages.Contract] = {}
_CONTRACTS_CACHE_MAX: Final = 1024


def _fast_contracts_in(raw: object) -> tuple[messages.Contract, ...] | None:
    """The Contract records of a StepRequest body, or None (then the generic path runs)."""
    if type(raw) is not list:
        return None
    out = []
    for c in raw:
        if type(c) is not dict or c.keys() != _CONTRACT_KEYS:
            return None
        values = (c["contract_id"], c["observer"], c["mentor"], c["game"], c["s"],
                  c["s_m"], c["price"], c["cell"])  # fmt: skip
        if not _contract_values(values):  # before the lookup: True == 1 as a dict key
            return None
        hit = _CONTRACTS_SEEN.get(values)
        if hit is None:
            try:
                hit = messages.Contract(*values)
            except (ProtocolError, InvalidValueError, ValueError, TypeError):
                return None  # the generic path gives the precise error
            if len(_CONTRACTS_SEEN) >= _CONTRACTS_CACHE_MAX:
                _CONTRACTS_SEEN.clear()
            _CONTRACTS_SEEN[values] = hit
        out.append(hit)
    return tuple(out)


_HOT: Final = ("StepRequest", "Action")
# the envelope's bytes before the body, by (type, number of entries): v, t, then b's key
_PREFIX: Final = {
    (name, n): bytes([0x80 | n]) + b"\xa1v" + _packb(PROTOCOL_VERSION) + b"\xa1t"
    + _packb(name) + b"\xa1b"
    for name in _HOT for n in (3, 4)
}  # fmt: skip
_SIGNED_HEAD: Final = {name: _packb(PROTOCOL_VERSION) + _packb(name) for name in _HOT}
_AUTH_HEAD: Final = b"\xa4auth\xc4\x20"  # the key "auth", then bin8 of 32 bytes


# the world sends one game's contracts (one tuple) with every step: packed once
_PACKED_CONTRACTS: list[tuple[object, bytes]] = []


def _packed_contracts(contracts: object) -> bytes | None:
    """``contracts`` packed as the generic encoder packs them (cached for the last tuple)."""
    last = _PACKED_CONTRACTS[-1] if _PACKED_CONTRACTS else None
    if last is not None and last[0] is contracts:
        return last[1]
    out = _fast_contracts_out(contracts)
    if out is None:
        return None
    packed = _packb(out)
    _PACKED_CONTRACTS[:] = [(contracts, packed)]  # holds the tuple: its id is not reused
    return packed


def _step_body(msg: messages.StepRequest) -> bytes | None:
    """A StepRequest's packed body (the map the generic path packs), or None."""
    if not (
        _is_int(msg.game) and _is_int(msg.t) and _ints_by_name(msg.states)
        and _strs(msg.active, tuple)
    ):  # fmt: skip
        return None
    if not msg.contracts:  # one packb of the map is cheapest
        return _packb({"game": msg.game, "t": msg.t, "states": msg.states,
                       "active": list(msg.active), "contracts": []})  # fmt: skip
    packed = _packed_contracts(msg.contracts)
    if packed is None:
        return None
    return b"".join((b"\x85\xa4game", _packb(msg.game), b"\xa1t", _packb(msg.t),
                     b"\xa6states", _packb(msg.states), b"\xa6active",
                     _packb(list(msg.active)), b"\xa9contracts", packed))  # fmt: skip


def _fast_encode(msg: object, secret: bytes | None) -> bytes | None:
    """The generic encoder's exact bytes for a hot message, or None."""
    if type(msg) is messages.StepRequest:
        b = _step_body(msg)
    elif type(msg) is messages.Action:
        b = _action_body(msg)
    else:
        return None
    if b is None:
        return None
    name = type(msg).__name__
    if secret is None:
        data = _PREFIX[name, 3] + b
    else:
        tag = hmac.digest(_check_secret(secret), _SIGNED_HEAD[name] + b, "sha256")
        data = _PREFIX[name, 4] + b + _AUTH_HEAD + tag
    if len(data) > DEFAULT_LIMIT:
        return None  # the generic path raises the precise error
    return data


_STEP_KEYS: Final = frozenset({"game", "t", "states", "active", "contracts"})
_ACTION_KEYS: Final = frozenset({"agent", "game", "t", "action"})


def _fast_message(t: str, b: Any) -> object | None:
    if type(b) is not dict:
        return None
    if t == "Action" and b.keys() == _ACTION_KEYS:
        if (
            type(b["agent"]) is str
            and _is_int(b["game"])
            and _is_int(b["t"])
            and _is_int(b["action"])
        ):
            return messages.Action(b["agent"], b["game"], b["t"], b["action"])
        return None
    if t == "StepRequest" and b.keys() == _STEP_KEYS:
        active = b["active"]
        if (
            _is_int(b["game"]) and _is_int(b["t"])
            and _ints_by_name(b["states"]) and _strs(active, list)
        ):  # fmt: skip
            contracts = _fast_contracts_in(b["contracts"])
            if contracts is not None:
                return messages.StepRequest(
                    b["game"], b["t"], b["states"], tuple(active), contracts
                )
    return None


def _fast_decode(
    data: bytes, allowed: frozenset[str], secret: bytes | SecretLookup | None
) -> object | None:
    """A StepRequest or Action in canonical form, or None (then the generic path runs).

    Canonical: the envelope's entries v, t, b (then auth) in this order, each once, with
    the exact bytes the encoder writes before the body and after it.
    """
    if not data or data[0] not in (0x83, 0x84) or len(data) > DEFAULT_LIMIT:
        return None
    try:
        env = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception:  # malformed: the generic path says precisely how
        return None
    n = data[0] & 0x0F
    if type(env) is not dict or len(env) != n:  # duplicate keys: the generic path
        return None
    t = env.get("t")
    if t not in _HOT or (allowed and t not in allowed) or not data.startswith(_PREFIX[t, n]):
        return None  # the prefix fixes v's value, t and the order of v, t, b
    end = len(data)
    if n == 4:  # the signed bytes are the body exactly as sent: slice them out
        auth = env.get("auth")
        if type(auth) is not bytes or len(auth) != AUTH_BYTES:
            return None
        if not data.endswith(_AUTH_HEAD + auth):
            return None
        end -= len(_AUTH_HEAD) + AUTH_BYTES
    else:
        auth = None
    msg = _fast_message(t, env.get("b"))
    if msg is None:
        return None
    if secret is not None:
        _check_auth(msg, auth, _SIGNED_HEAD[t] + data[len(_PREFIX[t, n]) : end], secret)
    return msg


@functools.lru_cache(maxsize=64)
def _expected_names(expected: type | tuple[type, ...] | None) -> frozenset[str]:
    """The wire names of the expected types (cached: decode runs every step)."""
    if expected is None:
        return frozenset()
    classes = expected if isinstance(expected, tuple) else (expected,)
    return frozenset(type_name(c) for c in classes)


@functools.lru_cache(maxsize=64)
def _cap(allowed: frozenset[str]) -> int:
    """The largest message a receiver expecting ``allowed`` accepts."""
    return max((limit_of(n) for n in allowed), default=MAX_MESSAGE_BYTES)


def _check_auth(msg: object, auth: object, signed: bytes, secret: bytes | SecretLookup) -> None:
    if callable(secret):
        try:
            key = secret(msg)
        except (KeyError, AttributeError):  # no such agent / no signer field in this type
            key = None
        if key is None:
            raise RemoteProtocolError(
                "unknown signer", field="auth", expected="a message from an agent with a secret"
            )
    else:
        key = secret
    if type(auth) is not bytes:
        raise RemoteProtocolError(
            "authentication required", field="auth", expected="an HMAC-SHA256 tag", got=None
        )
    if not verify(signed, key, auth):
        raise RemoteProtocolError(
            "authentication failed",
            field="auth",
            expected="the HMAC-SHA256 of v, t and b under the sender's secret",
            got="another tag",
        )


# ------------------------------------------------------------------ error replies


def _text(text: str) -> str:
    return text if len(text) <= MAX_ERROR_TEXT else text[: MAX_ERROR_TEXT - 3] + "..."


def encode_error(err: BaseException, code: str | None = None) -> bytes:
    """The payload of ``query.reply_err(...)`` for ``err``.

    ``code`` defaults from the error's kind: ``bad_message`` for a RemoteProtocolError
    (the request we received was malformed), ``unauthenticated`` if that error is about
    ``auth``, ``invalid_value`` for InvalidValueError, ``internal`` for anything else
    (including our own LocalProtocolError).
    """
    field = expected = got = None
    if isinstance(err, ProtocolError):
        field, expected = err.field, err.expected
        got = _text(repr(err.got)) if err.has_got else None
        message = err.message
        default = "internal"  # our own LocalProtocolError is our bug
        if isinstance(err, RemoteProtocolError):
            default = "unauthenticated" if err.field == "auth" else "bad_message"
    elif isinstance(err, InvalidValueError):
        field, expected, got = err.field, err.expected, _text(repr(err.got))
        message, default = err.owner, "invalid_value"
    else:
        message, default = f"{type(err).__name__}: {err}", "internal"
    reply = ErrorReply(
        code=code or default,
        field=None if field is None else _text(field),
        expected=None if expected is None else _text(expected),
        got=got,
        message=_text(message),
    )
    return encode(reply)


def decode_error(data: bytes) -> ErrorReply:
    """The :class:`ErrorReply` in an error reply's payload (RemoteProtocolError if not one)."""
    return decode(data, ErrorReply)
