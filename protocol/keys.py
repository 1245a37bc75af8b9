"""Every Zenoh key expression of the protocol, built from validated parts (docs/PROTOCOL.md §2).

All keys live under ``ail/<run>/`` so that runs sharing a network are isolated, and are
grouped by the process that *owns* them (declares the queryable, publishes, holds the
token), which is what an access-control rule names:

- ``ail/<run>/world/...``          the world: the join queryables and what it publishes
- ``ail/<run>/agent/<name>/...``   one agent: its control queryable and its actions
- ``ail/<run>/alive/<role>/<name>`` liveliness tokens

The world publishes every step's states on ``world/states``; each agent publishes its
action on its own ``agent/<name>/act``, to which the world subscribes with
``agent/*/act``. Everything else the world asks an agent (a Welcome, a game's start, the
offers proposed to a mentor, the answers to an observer, the game's end, the settlement,
the shutdown) is a query to that agent's ``agent/<name>/control``; a process hosting
several agents may serve them together on one agent's ``agent/<name>/batch`` (§8.11).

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
    "WORLD",
    "KeyInfo",
    "act",
    "act_all",
    "agent_control",
    "alive",
    "alive_all",
    "alive_role",
    "batch",
    "batch_all",
    "bench",
    "check_name",
    "check_role",
    "control_all",
    "events",
    "game",
    "join",
    "join_all",
    "parse_act",
    "parse_agent_control",
    "parse_alive",
    "parse_batch",
    "parse_join",
    "parse_key",
    "run_all",
    "states",
]

PREFIX: Final = "ail"
MAX_NAME_LENGTH: Final = 64
NAME_PATTERN: Final = re.compile(r"[A-Za-z0-9_.-]+")
"""Run ids and agent names: one key chunk, never a wildcard or a Zenoh special character
(``*``, ``$``, ``/``, ``#``, ``?``), never a chunk of only dots (``.``, ``..``)."""

WORLD: Final = "world"
"""The world's name: its token's role and name, its login, its ledger account (no agent's)."""
ROLES: Final = (WORLD, "observer", "mentor", "both", "bench")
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


def join(run: str, agent: str) -> str:
    """Agent ``agent``'s join queryable (the world's): a JoinRequest, answered Joined.

    One key per agent, so that access control can let only the login of ``agent`` ask
    for its seat (docs/PROTOCOL.md §6).
    """
    return f"{_run(run)}/world/join/{check_name('agent', agent)}"


def join_all(run: str) -> str:
    """What the world declares its join queryable on: every agent's join key."""
    return f"{_run(run)}/world/join/*"


def game(run: str) -> str:
    """RunStart, GameStart and GameEnd, published by the world for monitors."""
    return f"{_run(run)}/world/game"


def states(run: str) -> str:
    """Every step's StepRequest (every agent's state), published by the world."""
    return f"{_run(run)}/world/states"


def events(run: str) -> str:
    """Every world event (offers, answers, contracts, attestations, transfers, settlements)
    as it happens, published by the world for monitors (``ail watch``)."""
    return f"{_run(run)}/world/events"


# ------------------------------------------------------------------ per-agent keys


def act(run: str, agent: str) -> str:
    """Where agent ``agent`` publishes its signed Action of every step."""
    return f"{_run(run)}/agent/{check_name('agent', agent)}/act"


def act_all(run: str) -> str:
    """Every agent's actions: the world subscribes here."""
    return f"{_run(run)}/agent/*/act"


def agent_control(run: str, agent: str) -> str:
    """An agent's control queryable: every request of the world to that agent."""
    return f"{_run(run)}/agent/{check_name('agent', agent)}/control"


def control_all(run: str) -> str:
    """Every agent's control queryable (one query for a message every agent gets alike)."""
    return f"{_run(run)}/agent/*/control"


def batch(run: str, agent: str) -> str:
    """An agent host's batch queryable, under one of its agents' names: the world's
    control requests to several of the host's agents in one query (docs/PROTOCOL.md §8.11)."""
    return f"{_run(run)}/agent/{check_name('agent', agent)}/batch"


def batch_all(run: str) -> str:
    """Every agent's batch key (what the world's access rule names)."""
    return f"{_run(run)}/agent/*/batch"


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
    """A diagnostics key (the benchmarks), outside the game keys."""
    return f"{_run(run)}/bench/{check_name('name', name)}"


def run_all(run: str) -> str:
    """Everything of one run (monitoring)."""
    return f"{_run(run)}/**"


# -------------------------------------------------------------------------- parsing


@dataclass(frozen=True, slots=True)
class KeyInfo:
    """A received key, taken apart: which key kind, which run, and whose."""

    kind: str  # join | game | states | events | act | agent_control | batch | alive | bench
    run: str
    agent: str | None = None
    role: str | None = None


_FIXED: Final = {
    ("world", "game"): "game",
    ("world", "states"): "states",
    ("world", "events"): "events",
}
_PER_AGENT: Final = {
    ("agent", "act"): "act",
    ("agent", "control"): "agent_control",
    ("agent", "batch"): "batch",
}


def _bad_key(key: object, expected: str) -> RemoteProtocolError:
    return RemoteProtocolError("unexpected key expression", field="key", expected=expected, got=key)


def parse_key(key: object) -> KeyInfo:
    """Take apart any concrete protocol key (``str(sample.key_expr)``); wildcards and
    keys of other shapes raise RemoteProtocolError."""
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
        if len(rest) == 3 and rest[:2] == ("world", "join"):
            return KeyInfo("join", run, check_name("agent", rest[2]))
        if len(rest) == 3 and rest[0] == "alive":
            return KeyInfo("alive", run, check_name("agent", rest[2]), check_role(rest[1]))
        if len(rest) == 3 and (rest[0], rest[2]) in _PER_AGENT:
            return KeyInfo(_PER_AGENT[rest[0], rest[2]], run, check_name("agent", rest[1]))
        if len(rest) == 2 and rest[0] == "bench":
            return KeyInfo("bench", run, check_name("name", rest[1]))
    except InvalidValueError as err:
        raise _bad_key(key, f"{err.field}: {err.expected}") from None
    raise _bad_key(key, "a protocol key (docs/PROTOCOL.md, Keys)")


def _parse_agent(key: object, kind: str) -> tuple[str, str]:
    info = parse_key(key)
    if info.kind != kind or info.agent is None:
        raise _bad_key(key, f"a {kind} key, not {info.kind}")
    return info.run, info.agent


def parse_act(key: object) -> tuple[str, str]:
    """``(run, agent)`` of an ``ail/<run>/agent/<agent>/act`` key (an action's key)."""
    return _parse_agent(key, "act")


def parse_agent_control(key: object) -> tuple[str, str]:
    """``(run, agent)`` of an ``ail/<run>/agent/<agent>/control`` key (a reply's key)."""
    return _parse_agent(key, "agent_control")


def parse_batch(key: object) -> tuple[str, str]:
    """``(run, agent)`` of an ``ail/<run>/agent/<agent>/batch`` key (a batch reply's key)."""
    return _parse_agent(key, "batch")


def parse_join(key: object) -> tuple[str, str]:
    """``(run, agent)`` of an ``ail/<run>/world/join/<agent>`` key (a join query's key)."""
    return _parse_agent(key, "join")


def parse_alive(key: object) -> tuple[str, str, str]:
    """``(run, role, agent)`` of a liveliness token's key."""
    info = parse_key(key)
    if info.kind != "alive" or info.role is None or info.agent is None:
        raise _bad_key(key, f"an alive key, not {info.kind}")
    return info.run, info.role, info.agent
