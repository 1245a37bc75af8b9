"""Errors shared by every role: whose fault it was, and exactly what was wrong.

Two kinds of protocol error, as in h11: a :class:`LocalProtocolError` is *our* bug or
misuse (we tried to send a malformed message, or drove a state machine with an event it
does not allow); a :class:`RemoteProtocolError` is a *peer* that misbehaved (it sent a
malformed message or an event its state did not allow). The distinction decides the
reaction: a local error is a bug to fix and may crash; a remote one becomes a
``query.reply_err(...)`` or a counted drop, never a crash of the receiver.

The same validation serves both directions: our encoder checks its own bytes with the
decoder a peer uses and raises ``LocalProtocolError``; the decoder raises
``RemoteProtocolError``; and a local error raised while a peer's message drove our state
can be re-blamed on the peer with ``raise err.as_remote() from err`` (h11's
``_reraise_as_remote_protocol_error``).

Both carry the optional ``field`` / ``expected`` / ``got`` triple so that the message
names the offending field, what was expected and what arrived. :class:`InvalidValueError` is
the same triple for values that are not protocol data (strategy parameters, config).
"""

from __future__ import annotations

import math
import numbers
import re
from typing import Final

__all__ = [
    "SEAT_TAKEN",
    "InvalidValueError",
    "LocalProtocolError",
    "ProtocolError",
    "RemoteProtocolError",
    "check_int",
    "check_name",
    "check_probability",
    "check_real",
    "describe",
    "split_validation",
    "value_at",
]

SEAT_TAKEN: Final = "the seat is taken"
"""The world's refusal of a join for a seat someone holds (PROTOCOL §4.4): the one refusal
an agent retries, for a while (its last holder may not be seen gone yet)."""

MAX_REPR: Final = 200
"""A peer may send megabytes; an error message quotes at most this many characters."""


class _Unset:
    """Sentinel type: ``got`` was not given (``None`` is a legitimate thing to receive)."""

    def __repr__(self) -> str:
        return "<unset>"


UNSET: Final = _Unset()


def _short_repr(value: object) -> str:
    text = repr(value)
    return text if len(text) <= MAX_REPR else text[: MAX_REPR - 3] + "..."


def describe(
    message: str = "",
    *,
    field: str | None = None,
    expected: str | None = None,
    got: object = UNSET,
) -> str:
    """``"<message>: field 'price': expected a number >= 0, got -1.0"``, parts optional."""
    parts = [message] if message else []
    if field is not None:
        parts.append(f"field {field!r}")
    tail = []
    if expected is not None:
        tail.append(f"expected {expected}")
    if not isinstance(got, _Unset):
        tail.append(f"got {_short_repr(got)}")
    if tail:
        parts.append(", ".join(tail))
    return ": ".join(parts) or "invalid value"


class ProtocolError(Exception):
    """Base of both protocol errors; ``field``, ``expected``, ``got`` are all optional.

    ``got`` is ``None`` both when nothing was given and when ``None`` arrived;
    :attr:`has_got` tells the two apart.
    """

    def __init__(
        self,
        message: str = "",
        *,
        field: str | None = None,
        expected: str | None = None,
        got: object = UNSET,
    ) -> None:
        self.message = message
        self.field = field
        self.expected = expected
        self.has_got = not isinstance(got, _Unset)
        self.got: object = got if self.has_got else None
        super().__init__(describe(message, field=field, expected=expected, got=got))


class LocalProtocolError(ProtocolError):
    """We (this process) broke the protocol: a bug or a misuse of the API."""

    def as_remote(self) -> RemoteProtocolError:
        """The same complaint blamed on the peer, for data that came off the wire."""
        return RemoteProtocolError(
            self.message,
            field=self.field,
            expected=self.expected,
            got=self.got if self.has_got else UNSET,
        )


class RemoteProtocolError(ProtocolError):
    """A peer broke the protocol: a malformed message or an event its state forbids."""


class InvalidValueError(ValueError):
    """A non-protocol value (a strategy parameter, a record field) failed validation.

    ``owner`` names what was being built (``"cheat_with_probability"``, ``"PaymentContext"``).
    """

    def __init__(
        self, owner: str, field: str, expected: str | None = None, got: object = UNSET
    ) -> None:
        self.owner, self.field, self.expected = owner, field, expected
        self.got: object = None if isinstance(got, _Unset) else got
        super().__init__(describe(owner, field=field, expected=expected, got=got))


# ----------------------------------------------------------------- validation helpers
# Each returns the value normalised (a plain int / float / str) or raises InvalidValueError
# naming owner, field, what was expected and what was got. Protocol records catch the
# InvalidValueError and re-raise it as a LocalProtocolError with the same triple.


def check_int(owner: str, field: str, value: object, *, minimum: int | None = None) -> int:
    """An integer (numpy integers too, ``bool`` not), at least ``minimum`` if given."""
    expected = "an int" if minimum is None else f"an int >= {minimum}"
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidValueError(owner, field, expected, value)
    number = int(value)
    if minimum is not None and number < minimum:
        raise InvalidValueError(owner, field, expected, value)
    return number


def check_real(
    owner: str,
    field: str,
    value: object,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
) -> float:
    """A finite real number (``bool`` not), within ``[minimum, maximum]`` if given."""
    bounds = []
    if minimum is not None:
        bounds.append(f">= {minimum}")
    if maximum is not None:
        bounds.append(f"<= {maximum}")
    expected = "a finite number" + (" " + " and ".join(bounds) if bounds else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidValueError(owner, field, expected, value)
    number = float(value)
    if not math.isfinite(number):
        raise InvalidValueError(owner, field, expected, value)
    if (minimum is not None and number < minimum) or (maximum is not None and number > maximum):
        raise InvalidValueError(owner, field, expected, value)
    return number


def check_probability(owner: str, field: str, value: object) -> float:
    """A number in [0, 1]."""
    return check_real(owner, field, value, minimum=0.0, maximum=1.0)


def check_name(owner: str, field: str, value: object) -> str:
    """A non-empty string (agent ids, contract ids)."""
    if not isinstance(value, str) or not value:
        raise InvalidValueError(owner, field, "a non-empty str", value)
    return value


# ----------------------------------------------------------------- msgspec's errors


def split_validation(err: Exception) -> tuple[str, str]:
    """msgspec's ``"Expected `int`, got `str` - at `$.agents[0].epsilon`"`` as the text and
    the path after ``$`` (``".agents[0].epsilon"``; ``""`` at the top). A Struct's own
    check of one of its fields (:func:`field_error`) is placed at that field."""
    text, _, where = str(err).partition(" - at `$")
    where = where.removesuffix("`")
    if m := _FIELD.match(text):
        return text[m.end() :], f"{where}.{m[1]}"
    return text, where


_FIELD: Final = re.compile(r"\[field ([\w.\[\]+-]+)\] ")


def field_error(field: str, message: str) -> ValueError:
    """What a Struct's ``__post_init__`` raises for its field ``field`` (dotted below the
    Struct): msgspec reports it at the Struct, :func:`split_validation` at the field."""
    return ValueError(f"[field {field}] {message}")


def param_error(params: str, err: InvalidValueError) -> ValueError:
    """:func:`field_error` for a strategy's parameter table ``params`` (``trust_params``)
    whose entry ``err.field`` the strategy refused."""
    said = f"{err.owner}: expected {err.expected}, got {err.got!r}" if err.expected else str(err)
    return field_error(f"{params}.{err.field}", said)


_STEP: Final = re.compile(r"\.([^.\[]+)|\[(\d+)\]|\[\.\.\.\]")


def value_at(data: object, path: str) -> object:
    """The value at a msgspec error path in the untyped ``data`` it came from, or UNSET
    (a dict key msgspec does not name, ``[...]``, cannot be followed)."""
    node = data
    for m in _STEP.finditer(path):
        key, index = m.group(1), m.group(2)
        if key is not None and isinstance(node, dict) and key in node:
            node = node[key]
        elif index is not None and isinstance(node, list | tuple) and int(index) < len(node):
            node = node[int(index)]
        else:
            return UNSET
    return node
