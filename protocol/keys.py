"""Every Zenoh key expression of the protocol, built from validated parts (docs/PROTOCOL.md).

All keys live under ``ail/<run>/`` so that runs sharing a network are isolated, and are
grouped by the process that *owns* them (declares the queryable or publishes), which is
what an access-control rule names:

- ``ail/<run>/world/...``        the world: join, game announcements, states, ledger
- ``ail/<run>/agent/<name>/...`` one agent: its step queryable and its control queryable
- ``ail/<run>/mentor/<name>/...`` one mentor: its negotiation queryable
- ``ail/<run>/alive/<role>/<name>`` liveliness tokens

Per-agent keys put the name in the same chunk position under one prefix, so the world's
lockstep step is one query to ``ail/<run>/agent/*/act`` (QueryTarget.ALL,
ConsolidationMode.NONE) collecting every agent's reply in one round trip, and an
observer asks a mentor directly at ``ail/<run>/mentor/<name>/offer``.

Building a key from a bad part (a run id or name from configuration) raises
:class:`InvalidValueError`; parsing a key received from the network that does not fit
raises :class:`RemoteProtocolError`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final

from protocol.errors import InvalidValueError, RemoteProtocolError

__all__ = [
    "MAX_NAME_LENGTH",
    "NAME_PATTERN",
    "PREFIX",
    "ROLES",
    "KeyInfo",
    "act",
    "act_all",
    "agent_control",
    "alive",
    "alive_all",
    "alive_role",
    "bench",
    "check_name",
    "check_role",
    "contracts",
    "control_all",
    "game",
    "join",
    "ledger",
    "ledger_events",
    "offer",
    "offer_all",
    "parse_act",
    "parse_agent_control",
    "parse_alive",
    "parse_key",
    "parse_offer",
    "run_all",
    "states",
]

PREFIX: Final = "ail"
MAX_NAME_LENGTH: Final = 64
NAME_PATTERN: Final = re.compile(r"[A-Za-z0-9_.-]+")
"""Run ids and agent names: one key chunk, never a wildcard or a Zenoh special character
(``*``, ``$``, ``/``, ``#``, ``?``), never a chunk of only dots (``.``, ``..``)."""

ROLES: Final = ("world", "observer", "mentor", "both", "bench")
"""Roles that declare liveliness tokens (``both``: an agent with both parts; ``bench``:
diagnostics)."""


def check_name(field: str, value: object) -> str:
    """``value`` if it is a valid run id / agent name (one key chunk), else InvalidValueError."""
    if (
        not isinstance(value, str)
        or len(value) > MAX_NAME_LENGTH
        or NAME_PATTERN.fullmatch(value) is None
        or set(value) == {"."}
    ):
        raise InvalidValueError(
            "key expression",
            field,
            f"1 to {MAX_NAME_LENGTH} characters of [A-Za-z0-9_.-], not only dots",
            value,
        )
    return value


def check_role(value: object) -> str:
    """``value`` if it is one of :data:`ROLES`."""
    if not isinstance(value, str) or value not in ROLES:
        raise InvalidValueError("key expression", "role", "one of " + ", ".join(ROLES), value)
    return value


def _run(run: str) -> str:
    return f"{PREFIX}/{check_name('run', run)}"


# -------------------------------------------------------------------- the world's keys


def join(run: str) -> str:
    """The world's join queryable: an agent's join request, answered by a Welcome."""
    return f"{_run(run)}/world/join"


def game(run: str) -> str:
    """Game start / end announcements, published by the world."""
    return f"{_run(run)}/world/game"


def states(run: str) -> str:
    """Every agent's state, published by the world every step."""
    return f"{_run(run)}/world/states"


def ledger(run: str) -> str:
    """The world's ledger queryable: signed transfer requests, answered with the verdict."""
    return f"{_run(run)}/world/ledger/transfer"


def events(run: str) -> str:
    """Every world event (offers, answers, contracts, attestations, transfers,
    settlements) as it happens, published by the world for monitors (``ail watch``)."""
    return f"{_run(run)}/world/events"


def ledger_events(run: str) -> str:
    """Ledger events (transfers, refusals, settlements), published by the world."""
    return f"{_run(run)}/world/ledger/events"


def contracts(run: str) -> str:
    """Contracts as the world recorded them, published by the world."""
    return f"{_run(run)}/world/contracts"


# ------------------------------------------------------------------ per-agent keys


def act(run: str, agent: str) -> str:
    """An agent's step queryable: the world's StepRequest, answered with its action."""
    return f"{_run(run)}/agent/{check_name('agent', agent)}/act"


def act_all(run: str) -> str:
    """Every agent's step queryable: the lockstep step is one query here."""
    return f"{_run(run)}/agent/*/act"


def agent_control(run: str, agent: str) -> str:
    """An agent's control queryable: game start, game end and settlement, by query."""
    return f"{_run(run)}/agent/{check_name('agent', agent)}/control"


def control_all(run: str) -> str:
    """Every agent's control queryable (one query per phase, like :func:`act_all`)."""
    return f"{_run(run)}/agent/*/control"


def offer(run: str, mentor: str) -> str:
    """A mentor's negotiation queryable: an observer's Offer, answered with OfferReply."""
    return f"{_run(run)}/mentor/{check_name('mentor', mentor)}/offer"


def offer_all(run: str) -> str:
    """Every mentor's negotiation queryable (for monitoring; offers go to one mentor)."""
    return f"{_run(run)}/mentor/*/offer"


def alive(run: str, role: str, agent: str) -> str:
    """The liveliness token of one process (declared after its queryables: seeing the
    token means they are routable)."""
    return f"{_run(run)}/alive/{check_role(role)}/{check_name('agent', agent)}"


def alive_role(run: str, role: str) -> str:
    """The liveliness tokens of every process of one role."""
    return f"{_run(run)}/alive/{check_role(role)}/*"


def alive_all(run: str) -> str:
    """The liveliness tokens of every process of the run."""
    return f"{_run(run)}/alive/*/*"


def bench(run: str, name: str) -> str:
    """A diagnostics queryable (benchmarks/bench_zenoh_rtt.py), outside the game keys."""
    return f"{_run(run)}/bench/{check_name('name', name)}"


def run_all(run: str) -> str:
    """Everything of one run (for access-control rules and monitoring)."""
    return f"{_run(run)}/**"


# -------------------------------------------------------------------------- parsing


@dataclass(frozen=True, slots=True)
class KeyInfo:
    """A received key, taken apart: which key kind, which run, and whose."""

    kind: str  # join | game | states | ledger | ledger_events | contracts | act | ...
    run: str
    agent: str | None = None
    role: str | None = None


_FIXED: Final = {
    ("world", "join"): "join",
    ("world", "game"): "game",
    ("world", "states"): "states",
    ("world", "events"): "events",
    ("world", "ledger", "transfer"): "ledger",
    ("world", "ledger", "events"): "ledger_events",
    ("world", "contracts"): "contracts",
}
_PER_AGENT: Final = {
    ("agent", "act"): "act",
    ("agent", "control"): "agent_control",
    ("mentor", "offer"): "offer",
}


def _bad_key(key: object, expected: str) -> RemoteProtocolError:
    return RemoteProtocolError("unexpected key expression", field="key", expected=expected, got=key)


def parse_key(key: object) -> KeyInfo:
    """Take apart any concrete protocol key (``str(sample.key_expr)``); wildcards and
    keys of other runs' shapes raise RemoteProtocolError."""
    if not isinstance(key, str):
        raise _bad_key(key, "a key expression str")
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != PREFIX:
        raise _bad_key(key, f"a key {PREFIX}/<run>/...")
    run, rest = parts[1], tuple(parts[2:])
    try:
        check_name("run", run)
        if rest in _FIXED:
            return KeyInfo(_FIXED[rest], run)
        if len(rest) == 3 and rest[0] == "alive":
            return KeyInfo("alive", run, check_name("agent", rest[2]), check_role(rest[1]))
        if len(rest) == 3 and (rest[0], rest[2]) in _PER_AGENT:
            return KeyInfo(_PER_AGENT[rest[0], rest[2]], run, check_name("agent", rest[1]))
        if len(rest) == 2 and rest[0] == "bench":
            return KeyInfo("bench", run, check_name("name", rest[1]))
    except InvalidValueError as err:
        raise _bad_key(key, f"{err.field}: {err.expected}") from None
    raise _bad_key(key, "a protocol key (docs/PROTOCOL.md, Keys)")


def _parse_kind(key: object, kind: str) -> KeyInfo:
    info = parse_key(key)
    if info.kind != kind:
        raise _bad_key(key, f"a {kind} key, not {info.kind}")
    return info


def parse_act(key: object) -> tuple[str, str]:
    """``(run, agent)`` of an ``ail/<run>/agent/<agent>/act`` key (a step reply's key)."""
    info = _parse_kind(key, "act")
    assert info.agent is not None  # set for every per-agent kind
    return info.run, info.agent


def parse_agent_control(key: object) -> tuple[str, str]:
    """``(run, agent)`` of an ``ail/<run>/agent/<agent>/control`` key."""
    info = _parse_kind(key, "agent_control")
    assert info.agent is not None
    return info.run, info.agent


def parse_offer(key: object) -> tuple[str, str]:
    """``(run, mentor)`` of an ``ail/<run>/mentor/<mentor>/offer`` key."""
    info = _parse_kind(key, "offer")
    assert info.agent is not None
    return info.run, info.agent


def parse_alive(key: object) -> tuple[str, str, str]:
    """``(run, role, agent)`` of a liveliness token key."""
    info = _parse_kind(key, "alive")
    assert info.agent is not None and info.role is not None
    return info.run, info.role, info.agent
