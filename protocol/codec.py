"""The one codec of the protocol (docs/PROTOCOL.md §3): an envelope, msgspec, and HMAC.

Wire form: a msgpack map ``{"v": PROTOCOL_VERSION, "b": <body>, ["auth": <bin 32>]}``. The
body is one message (``protocol.messages``), a map of its fields tagged by ``"type"``;
``auth`` is HMAC-SHA256 under the sender's secret over the body's exact bytes as they
appear in the envelope (msgspec hands them over as ``Raw``: nothing is re-encoded).

Decoding validates as it parses (msgspec, against the Struct types): a bool is never an
int, floats are finite where the field says so, unknown fields and types are refused, and
the size limit of the expected types is checked before anything is parsed. numpy arrays
and CSR matrices go through :func:`_enc_hook` / :func:`_dec_hook`, which check dtype,
shape, byte length and CSR structure. Whatever a peer sends, :func:`decode` raises only
:class:`RemoteProtocolError`, naming the field path (``b.offers[0].price``), what was
expected and what came: a peer's garbage becomes an error reply or a counted drop.
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import math
import re
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Final, TypeVar, overload

import msgspec
import numpy as np
import scipy.sparse as sp

from protocol import keys, messages
from protocol.errors import (
    UNSET,
    InvalidValueError,
    LocalProtocolError,
    ProtocolError,
    RemoteProtocolError,
    split_validation,
)
from protocol.messages import Message

__all__ = [
    "AUTH_BYTES",
    "BATCH_BUDGET",
    "DEFAULT_LIMIT",
    "ITEM_FRAMING",
    "MAX_MESSAGE_BYTES",
    "MESSAGE_TYPES",
    "PROTOCOL_VERSION",
    "TYPE_LIMITS",
    "ErrorReply",
    "SecretLookup",
    "decode",
    "decode_error",
    "encode",
    "encode_error",
    "fit_batches",
    "limit_of",
    "sign",
    "verify",
]

PROTOCOL_VERSION: Final = 2
"""The major version: any change of a schema (a field added, renamed, retyped) bumps it."""

MAX_MESSAGE_BYTES: Final = 8 * 1024 * 1024
"""No message may be larger (a Welcome carrying a 10,000-state public model fits)."""

DEFAULT_LIMIT: Final = 64 * 1024
"""The size limit of every type not listed in :data:`TYPE_LIMITS`."""

AUTH_BYTES: Final = 32
MIN_SECRET_BYTES: Final = 16
MAX_NDIM: Final = 4
MAX_ERROR_TEXT: Final = 1000
_INDEX_MAX: Final = 2**31 - 1
ARRAY_DTYPES: Final[Mapping[str, np.dtype[Any]]] = {
    "float64": np.dtype("<f8"),
    "int64": np.dtype("<i8"),
    "bool": np.dtype("|b1"),
}
"""Array dtypes allowed on the wire, with their byte order (little-endian)."""

T = TypeVar("T", bound=Message)
SecretLookup = Callable[[Any], bytes | None]
"""Finds the signer's secret from the decoded (not yet verified) message, e.g.
``lambda m: secrets[m.agent]``; ``None`` or a ``KeyError`` means an unknown signer."""


ERROR_CODES: Final = frozenset(
    {"bad_message", "unauthenticated", "refused", "invalid_value", "internal", "transport"}
)
"""The codes of :class:`ErrorReply` (``transport``: :func:`decode_error`'s, for an error
reply that is not an ``Error``); a counter names one of these, never a peer's own text."""


class ErrorReply(Message, frozen=True, tag="Error"):
    """The body of every ``query.reply_err(...)`` of this protocol: why a request was refused.

    ``code``: ``bad_message`` (malformed), ``unauthenticated`` (``auth`` missing or
    wrong), ``refused`` (well formed, not allowed), ``invalid_value``, ``internal``.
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
            text, field=self.field, expected=self.expected,
            got=UNSET if self.got is None else self.got,
        )  # fmt: skip


class _Envelope(msgspec.Struct, frozen=True, forbid_unknown_fields=True, omit_defaults=True):
    v: int
    b: msgspec.Raw
    auth: bytes | None = None


MESSAGE_TYPES: Final[Mapping[str, type[Message]]] = {
    **{cls.__name__: cls for cls in messages.MESSAGES},
    "Error": ErrorReply,
}
"""Wire type name (the body's ``type``) → message class."""

TYPE_LIMITS: Final[Mapping[type[Message], int]] = {
    messages.Welcome: MAX_MESSAGE_BYTES,  # a 10,000-state public model
    messages.GameEndReply: MAX_MESSAGE_BYTES,  # per-state maps (fig3): 6 x 10,000 floats
    # what grows with the number of agents: state histories (max_steps x agents ints),
    # and up to MAX_OFFERS_PER_GAME offers, contracts and transfers per observer
    messages.GameEnd: MAX_MESSAGE_BYTES,
    messages.Settlement: MAX_MESSAGE_BYTES,
    messages.Proposals: MAX_MESSAGE_BYTES,  # every observer's offers to one mentor
    messages.Replies: MAX_MESSAGE_BYTES,
    # a host's batch: the world packs its requests up to the message limit, a host its
    # replies likewise (one GameEndReply may fill it alone, plus its item's framing)
    messages.Batch: MAX_MESSAGE_BYTES,
    messages.BatchReply: MAX_MESSAGE_BYTES + DEFAULT_LIMIT,
}


BATCH_BUDGET: Final = MAX_MESSAGE_BYTES - DEFAULT_LIMIT
"""What the items of one ``Batch`` or ``BatchReply`` may total, each counted as its data plus
:data:`ITEM_FRAMING` (docs/PROTOCOL.md §8.11): within those messages' limits."""
ITEM_FRAMING: Final = 64 + keys.MAX_NAME_LENGTH  # an item's agent name and msgpack framing


def fit_batches(sizes: Sequence[int], budget: int = BATCH_BUDGET) -> list[list[int]]:
    """The items of ``sizes`` (their data's lengths) in order, as few consecutive runs as
    fit ``budget`` each (an item larger than it alone): the indices of each run."""
    out: list[list[int]] = []
    total = 0
    for i, size in enumerate(sizes):
        cost = size + ITEM_FRAMING
        if not out or total + cost > budget:
            out.append([])
            total = 0
        out[-1].append(i)
        total += cost
    return out


def limit_of(cls: type[Message]) -> int:
    """The size limit in bytes of the message type ``cls`` (envelope included)."""
    return TYPE_LIMITS.get(cls, DEFAULT_LIMIT)


# ------------------------------------------------------------------ array hooks


def _array_dtype(tp: Any) -> str:
    """The wire dtype of an ``npt.NDArray[...]`` annotation."""
    (scalar,) = typing.get_args(typing.get_args(tp)[1])
    return str(np.dtype(scalar).name)


def _enc_hook(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        name = obj.dtype.name
        if name not in ARRAY_DTYPES or obj.ndim > MAX_NDIM:
            raise LocalProtocolError(
                "no wire form", field="array", expected="float64/int64/bool, <= 4 dims",
                got=f"{name}, {obj.ndim} dims",
            )  # fmt: skip
        arr = np.ascontiguousarray(obj, dtype=ARRAY_DTYPES[name])
        return {"dtype": name, "shape": list(arr.shape), "data": arr.tobytes()}
    if isinstance(obj, sp.csr_array | sp.csr_matrix):
        return {
            "shape": [int(obj.shape[0]), int(obj.shape[1])],
            "indptr": _enc_hook(np.asarray(obj.indptr, dtype=np.int64)),
            "indices": _enc_hook(np.asarray(obj.indices, dtype=np.int64)),
            "data": _enc_hook(np.asarray(obj.data, dtype=np.float64)),
        }
    raise NotImplementedError(f"no wire form for {type(obj).__name__}")


def _fields(raw: object, names: tuple[str, ...], what: str) -> dict[str, Any]:
    if not isinstance(raw, dict) or set(raw) != set(names):
        got = sorted(map(str, raw)) if isinstance(raw, dict) else type(raw).__name__
        raise ValueError(f"expected {what} with exactly the fields {list(names)}, got {got}")
    return raw


def _decode_array(raw: object, dtype: str) -> np.ndarray[Any, Any]:
    f = _fields(raw, ("dtype", "shape", "data"), "an array map")
    shape, data = f["shape"], f["data"]
    if f["dtype"] != dtype:
        raise ValueError(f"expected an array of dtype {dtype!r}, got dtype {f['dtype']!r}")
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_NDIM
        or any(type(d) is not int or not 0 <= d <= MAX_MESSAGE_BYTES for d in shape)
    ):
        raise ValueError(f"expected a shape of at most {MAX_NDIM} ints >= 0, got {shape!r}"[:200])
    wire = ARRAY_DTYPES[dtype]
    if not isinstance(data, bytes) or len(data) != math.prod(shape) * wire.itemsize:
        size = len(data) if isinstance(data, bytes) else type(data).__name__
        raise ValueError(
            f"expected data of {math.prod(shape) * wire.itemsize} bytes for shape {shape}, "
            f"got {size}"
        )
    if dtype == "bool" and (np.frombuffer(data, dtype=np.uint8) > 1).any():
        raise ValueError("expected bool bytes 0 or 1, got another byte")
    arr = np.frombuffer(data, dtype=wire).reshape(shape).astype(wire.newbyteorder("="))
    if dtype == "float64" and not np.isfinite(arr).all():
        raise ValueError("expected finite array values, got a NaN or inf")
    return arr


def _decode_csr(raw: object) -> sp.csr_array:
    f = _fields(raw, ("shape", "indptr", "indices", "data"), "a CSR map")
    shape = f["shape"]
    if (
        not isinstance(shape, list)
        or len(shape) != 2
        or any(type(d) is not int or not 0 <= d <= _INDEX_MAX for d in shape)
    ):
        raise ValueError(f"expected a CSR shape [rows, cols] in [0, 2**31), got {shape!r}"[:200])
    rows, cols = shape
    indptr = _decode_array(f["indptr"], "int64")
    indices = _decode_array(f["indices"], "int64")
    data = _decode_array(f["data"], "float64")
    if indptr.ndim != 1 or indices.ndim != 1 or data.ndim != 1:
        raise ValueError("expected one-dimensional indptr, indices and data")
    if indptr.shape[0] != rows + 1 or indptr[0] != 0 or (np.diff(indptr) < 0).any():
        raise ValueError(f"expected indptr of {rows + 1} entries, non-decreasing from 0")
    nnz = int(indptr[-1])
    if indices.shape[0] != nnz or data.shape[0] != nnz:
        raise ValueError(f"expected indices and data of indptr[-1] = {nnz} entries")
    if nnz and (indices.min() < 0 or indices.max() >= cols):
        raise ValueError(f"expected column indices in [0, {cols})")
    return sp.csr_array((data, indices, indptr), shape=(rows, cols))


def _dec_hook(tp: Any, obj: Any) -> Any:
    if tp is sp.csr_array:
        return _decode_csr(obj)
    if typing.get_origin(tp) is np.ndarray:
        return _decode_array(obj, _array_dtype(tp))
    raise NotImplementedError(f"no wire form for {tp!r}")


_ENCODER: Final = msgspec.msgpack.Encoder(enc_hook=_enc_hook)
_ENVELOPE: Final = msgspec.msgpack.Decoder(_Envelope)


@functools.lru_cache(maxsize=128)
def _body_decoder(expected: tuple[type[Message], ...]) -> msgspec.msgpack.Decoder[Any]:
    union = expected[0] if len(expected) == 1 else typing.Union[expected]  # noqa: UP007
    return msgspec.msgpack.Decoder(union, dec_hook=_dec_hook)


_WRITERS: Final[Mapping[type[Message], tuple[msgspec.msgpack.Decoder[Any], int]]] = {
    cls: (_body_decoder((cls,)), limit_of(cls)) for cls in MESSAGE_TYPES.values()
}
"""Each message type's own decoder and size limit, by class: what :func:`encode` checks
its bytes with (one lookup a message)."""


@functools.lru_cache(maxsize=128)
def _reader(
    expected: type[Message] | tuple[type[Message], ...],
) -> tuple[tuple[type[Message], ...], int, msgspec.msgpack.Decoder[Any]]:
    """What decoding one of ``expected`` needs, once per type or set of types: the types,
    the size cap before parsing, and the body's decoder."""
    types = expected if isinstance(expected, tuple) else (expected,)
    return types, max(limit_of(t) for t in types), _body_decoder(types)


# ------------------------------------------------------------------ authentication


def _check_secret(secret: object) -> bytes:
    if not isinstance(secret, bytes) or len(secret) < MIN_SECRET_BYTES:
        raise LocalProtocolError(
            "bad secret", field="secret", expected=f"bytes of length >= {MIN_SECRET_BYTES}"
        )
    return secret


_IPAD: Final = bytes(x ^ 0x36 for x in range(256))  # RFC 2104's pads, as translate tables
_OPAD: Final = bytes(x ^ 0x5C for x in range(256))
_SHA256_BLOCK: Final = 64


@functools.lru_cache(maxsize=4096)
def _keyed(secret: bytes) -> tuple[Any, Any]:
    """The SHA-256 states after the inner and the outer padded key of HMAC (RFC 2104 §2),
    once per secret: an HMAC is then two copies, two updates and two digests, 0.9 µs a
    message against 2.1 µs for ``hmac.digest`` (which keys OpenSSL afresh every call),
    and the world and an agent host sign or verify one per request, reply and action.
    The secret is checked on a miss (a bad one raises, and is not cached)."""
    _check_secret(secret)
    key = hashlib.sha256(secret).digest() if len(secret) > _SHA256_BLOCK else secret
    key = key.ljust(_SHA256_BLOCK, b"\0")
    return hashlib.sha256(key.translate(_IPAD)), hashlib.sha256(key.translate(_OPAD))


def sign(data: bytes, secret: bytes) -> bytes:
    """HMAC-SHA256 of ``data`` under ``secret`` (32 bytes; what ``hmac.digest(secret, data,
    "sha256")`` gives)."""
    try:
        inner, outer = _keyed(secret)
    except TypeError:  # unhashable, so no secret: say so
        _check_secret(secret)
        raise
    i = inner.copy()
    i.update(data)
    o = outer.copy()
    o.update(i.digest())
    tag: bytes = o.digest()
    return tag


def verify(data: bytes, secret: bytes, tag: bytes) -> bool:
    """Whether ``tag`` is the HMAC-SHA256 of ``data`` (constant-time comparison)."""
    return hmac.compare_digest(sign(data, secret), tag)


# ------------------------------------------------------------------ encode / decode


def encode(msg: Message, *, secret: bytes | None = None) -> bytes:
    """The wire bytes of ``msg``, signed with ``secret`` if given.

    The bytes are checked by the very decoder a peer uses: :class:`LocalProtocolError`
    (naming the field) if ``msg`` is no message, does not fit its schema (a NaN price, a
    bool for an int) or exceeds its type's size limit — our bug, caught before a peer has
    to reject it.
    """
    cls = type(msg)
    writer = _WRITERS.get(cls)  # exactly one of the protocol's message types
    if writer is None:
        raise LocalProtocolError("not a protocol message", field="t", got=cls.__name__)
    check, limit = writer
    body = _ENCODER.encode(msg)
    try:  # what a peer would refuse, refused here: our bug, named before it is sent
        check.decode(body)
    except msgspec.MsgspecError as err:
        bad = _remote(err, "b", f"cannot encode {cls.__name__}")
        raise LocalProtocolError(bad.message, field=bad.field, expected=bad.expected,
                                 got=bad.got if bad.has_got else UNSET) from None  # fmt: skip
    except (ProtocolError, ValueError) as err:  # an array hook's complaint
        raise LocalProtocolError(f"cannot encode {cls.__name__}: {err}", field="b") from None
    auth = None if secret is None else sign(body, secret)
    data = _ENCODER.encode(_Envelope(PROTOCOL_VERSION, msgspec.Raw(body), auth))
    if len(data) > limit:
        raise LocalProtocolError(
            f"{cls.__name__} too large", expected=f"at most {limit} bytes", got=len(data)
        )
    return data


_EXPECTED_GOT: Final = re.compile(r"^Expected (?P<exp>.+?)(?:, got `(?P<got>[^`]*)`)?$", re.DOTALL)
_INVALID: Final = re.compile(r"^Invalid (?:enum )?value '?(?P<v>.*?)'?$", re.DOTALL)
_FIELD: Final = re.compile(
    r"^Object (?P<what>contains unknown|missing required) field `(?P<f>.*)`$"
)


def _remote(err: msgspec.MsgspecError, root: str, message: str) -> RemoteProtocolError:
    """msgspec's complaint as (field path, expected, got)."""
    text, where = split_validation(err)
    path = root + where  # "" for the envelope itself
    if (f := _FIELD.match(text)) is not None:
        if f["what"] == "contains unknown":
            return RemoteProtocolError(
                f"{message}: unknown field", field=f"{path}.{f['f']}".lstrip(".")[:200],
                expected="no such field", got=f["f"][:100],
            )  # fmt: skip
        return RemoteProtocolError(
            f"{message}: missing field", field=f"{path}.{f['f']}".lstrip("."),
            expected="the field to be present",
        )  # fmt: skip
    if (e := _EXPECTED_GOT.match(text)) is not None:
        got: object = e["got"] if e["got"] is not None else UNSET
        expected = e["exp"].replace("`", "")
        return RemoteProtocolError(message, field=path or None, expected=expected, got=got)
    if (v := _INVALID.match(text)) is not None:
        got = v["v"][:100]
        return RemoteProtocolError(message, field=path or None, expected="a known value", got=got)
    return RemoteProtocolError(f"{message}: {text}"[:MAX_ERROR_TEXT], field=path or None)


def _names(types: tuple[type[Message], ...]) -> list[str]:
    return [t.__struct_config__.tag for t in types]  # type: ignore[misc]  # always a str here


@overload
def decode(data: bytes, expected: type[T], *, secret: bytes | SecretLookup | None = None) -> T: ...


@overload
def decode(
    data: bytes,
    expected: tuple[type[Message], ...],
    *,
    secret: bytes | SecretLookup | None = None,
) -> Message: ...


def decode(
    data: bytes,
    expected: type[Message] | tuple[type[Message], ...],
    *,
    secret: bytes | SecretLookup | None = None,
) -> Message:
    """The message of one of the ``expected`` types in ``data``, fully validated.

    With ``secret`` (bytes, or a :data:`SecretLookup` of the signer's secret from the
    decoded message), ``auth`` must be present and valid. Every problem with the bytes
    raises :class:`RemoteProtocolError` naming the field (``v``, ``auth``, ``b.type``,
    ``b.offers[0].price``), what was expected and what arrived.
    """
    if type(data) is not bytes and not isinstance(data, bytes | bytearray | memoryview):
        raise LocalProtocolError("decode takes bytes", expected="bytes", got=type(data).__name__)
    types, cap, body = _reader(expected)
    if len(data) > cap:
        raise RemoteProtocolError("message too large", expected=f"at most {cap} bytes",
                                  got=len(data))  # fmt: skip
    try:
        env = _ENVELOPE.decode(data)
    except msgspec.MsgspecError as err:
        raise _remote(err, "", "malformed envelope") from None
    except RecursionError:  # msgspec recurses per level: a peer's bytes never crash us
        raise RemoteProtocolError("malformed envelope: nested too deeply") from None
    if env.v != PROTOCOL_VERSION:
        raise RemoteProtocolError("unsupported protocol version", field="v",
                                  expected=str(PROTOCOL_VERSION), got=env.v)  # fmt: skip
    if env.auth is not None and len(env.auth) != AUTH_BYTES:
        raise RemoteProtocolError("malformed auth", field="auth",
                                  expected=f"{AUTH_BYTES} bytes", got=len(env.auth))  # fmt: skip
    try:
        msg: Message = body.decode(env.b)
    except msgspec.MsgspecError as err:
        bad = _remote(err, "b", "bad message")
        if bad.field == "b.type":
            bad = RemoteProtocolError("unexpected message type", field="b.type",
                                      expected=" or ".join(_names(types)), got=bad.got)  # fmt: skip
        raise bad from None
    except (ProtocolError, InvalidValueError) as err:  # a hook's own complaint
        raise RemoteProtocolError(f"bad message: {err}"[:MAX_ERROR_TEXT], field="b") from None
    except RecursionError:
        raise RemoteProtocolError("bad message: nested too deeply", field="b") from None
    if len(types) > 1 and len(data) > (limit := limit_of(type(msg))):  # one type: its cap
        raise RemoteProtocolError(f"{type(msg).__name__} too large",
                                  expected=f"at most {limit} bytes", got=len(data))  # fmt: skip
    if secret is not None:
        _check_auth(msg, env.auth, bytes(env.b), secret)
    return msg


def _check_auth(
    msg: Message, auth: bytes | None, body: bytes, secret: bytes | SecretLookup
) -> None:
    key: bytes | None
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
    if auth is None:
        raise RemoteProtocolError("authentication required", field="auth",
                                  expected="an HMAC-SHA256 tag", got=None)  # fmt: skip
    if not verify(body, key, auth):
        raise RemoteProtocolError(
            "authentication failed", field="auth",
            expected="the HMAC-SHA256 of b under the sender's secret", got="another tag",
        )  # fmt: skip


# ------------------------------------------------------------------ error replies


def _text(text: str) -> str:
    return text if len(text) <= MAX_ERROR_TEXT else text[: MAX_ERROR_TEXT - 3] + "..."


def encode_error(err: BaseException, code: str | None = None) -> bytes:
    """The payload of ``query.reply_err(...)`` for ``err``.

    ``code`` defaults from the error's kind: ``bad_message`` for a RemoteProtocolError
    (the request we received was malformed), ``unauthenticated`` if it is about
    ``auth``, ``invalid_value`` for InvalidValueError, ``internal`` for anything else
    (including our own LocalProtocolError).
    """
    field = expected = got = None
    if isinstance(err, ProtocolError):
        field, expected = err.field, err.expected
        got = _text(repr(err.got)) if err.has_got else None
        message, default = err.message, "internal"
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
    """The :class:`ErrorReply` in an error reply's payload.

    Zenoh itself answers a query that timed out with an error reply of its own text
    (``Timeout``), not an envelope: that becomes an ``ErrorReply`` with code
    ``transport`` and the text, so no caller has to special-case it.
    """
    try:
        return decode(data, ErrorReply)
    except RemoteProtocolError:
        text = bytes(data[:200]).decode("utf-8", errors="replace")
        return ErrorReply("transport", None, None, None, _text(text))
