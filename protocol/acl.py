"""Who may say what on a run's keys: Zenoh authentication and access control for one run.

Agents sign what they send the world (HMAC, docs/PROTOCOL.md §6), but nothing the world
sends is signed, and Zenoh never tells a receiver who sent a message: who may serve,
publish, query, subscribe or hold a token on which key must be enforced by the router
the run's processes connect through. Every process logs in with its own user name and
password (Zenoh ``usrpwd``); the router's ``access_control`` denies everything by
default and allows each subject exactly what its role needs, per message and flow:

- agent X may serve and answer its own ``agent/X/control``, publish its own
  ``agent/X/act``, subscribe to ``world/states``, ask for its own seat
  (``world/join/X``), hold its own token (``alive/<kind>/X``) and watch the world's;
  the router passes to it only the states, the world's queries to its control key, the
  replies to its own join and the world's token;
- the world may serve the join keys, publish ``world/**``, query the agents' control
  keys, subscribe to their actions and hold the world's token (when the world is the
  router itself, its own operations are local and need no rule);
- the ``watcher`` (``ail watch``) may only subscribe to ``world/game``, ``world/states``,
  ``world/events`` and the run's tokens.

Zenoh grants a message only if an allow rule's key expression *includes* the message's
key (a subscriber on ``**`` or a query on ``agent/*/control`` is included in no agent's
rule), so wide selectors get nothing (tests/test_acl.py probes every subject with a
matrix of concrete keys and wildcards). :func:`write_deployment` writes the files for
one run (the user dictionary and one Zenoh config per process); ``ail run --secure``
uses them, as does a deployment by hand (``ail acl``).
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Mapping
from pathlib import Path
from typing import Final

from protocol import keys
from protocol.errors import InvalidValueError
from protocol.messages import Kind
from protocol.zconfig import check_endpoint

__all__ = ["WATCHER", "WORLD", "access_control", "write_deployment"]

WORLD: Final = "world"
WATCHER: Final = "watcher"
RESERVED: Final = (WORLD, WATCHER)
Grant = tuple[str, tuple[str, ...], tuple[str, ...]]
"""(flow, messages, key expressions): what one rule allows."""


def _check_agents(agents: Mapping[str, Kind]) -> dict[str, Kind]:
    names = tuple(keys.check_name("agent", a) for a in agents)
    for a in names:
        if a in RESERVED:
            raise InvalidValueError("deployment", "agents", f"agent names other than {RESERVED}", a)
    return dict(agents)


def _agent_grants(run: str, agent: str, kind: Kind) -> list[Grant]:
    control, act, join = keys.agent_control(run, agent), keys.act(run, agent), keys.join(run, agent)
    hosts = [k for k in (Kind.OBSERVER, Kind.MENTOR) if k.hosts(kind)]  # its process kinds
    tokens = tuple(keys.alive(run, str(k), agent) for k in hosts)
    world_token = keys.alive(run, "world", "world")
    return [
        ("ingress", ("declare_queryable", "reply"), (control,)),
        ("ingress", ("put",), (act,)),
        ("ingress", ("declare_subscriber",), (keys.states(run),)),
        ("ingress", ("query",), (join,)),
        ("ingress", ("liveliness_token",), tokens),
        ("ingress", ("declare_liveliness_subscriber",), (keys.alive_role(run, "world"),)),
        ("egress", ("put",), (keys.states(run),)),
        ("egress", ("query",), (control,)),
        ("egress", ("reply",), (join,)),
        # the world's subscriber to every action (``agent/*/act``): without its declaration
        # the agent's publisher would believe nobody listens and send nothing
        ("egress", ("declare_subscriber",), (keys.act_all(run),)),
        ("egress", ("declare_queryable",), (join,)),
        ("egress", ("liveliness_token",), (world_token,)),
    ]


def _world_grants(run: str) -> list[Grant]:
    root = keys.run_all(run)[: -len("/**")]
    published = (keys.game(run), keys.states(run), keys.events(run))
    return [
        ("ingress", ("declare_queryable", "reply"), (keys.join_all(run),)),
        ("ingress", ("put",), published),
        ("ingress", ("query",), (keys.control_all(run),)),
        ("ingress", ("declare_subscriber",), (keys.act_all(run),)),
        ("ingress", ("liveliness_token",), (keys.alive(run, "world", "world"),)),
        ("ingress", ("declare_liveliness_subscriber",), (keys.alive_all(run),)),
        ("egress", ("put",), (keys.act_all(run),)),
        ("egress", ("reply",), (keys.control_all(run),)),
        ("egress", ("query",), (keys.join_all(run),)),
        ("egress", ("declare_queryable",), (keys.control_all(run),)),
        ("egress", ("declare_subscriber",), (keys.states(run),)),
        ("egress", ("liveliness_token",), (f"{root}/alive/*/*",)),
    ]


def _watcher_grants(run: str) -> list[Grant]:
    published = (keys.game(run), keys.states(run), keys.events(run))
    return [
        ("ingress", ("declare_subscriber",), published),
        ("ingress", ("declare_liveliness_subscriber", "liveliness_query"), (keys.alive_all(run),)),
        ("egress", ("put",), published),
        ("egress", ("liveliness_token", "reply"), (keys.alive_all(run),)),
    ]


def access_control(run: str, agents: Mapping[str, Kind]) -> dict[str, object]:
    """The ``access_control`` block of the router of ``run`` (user names are the agents'
    names, plus :data:`WORLD` and :data:`WATCHER`): deny by default, allow per subject."""
    seats = _check_agents(agents)
    keys.check_name("run", run)
    grants = {WORLD: _world_grants(run), WATCHER: _watcher_grants(run)}
    grants |= {a: _agent_grants(run, a, k) for a, k in seats.items()}
    rules: list[dict[str, object]] = []
    policies: list[dict[str, object]] = []
    for user, granted in grants.items():
        ids = []
        for i, (flow, messages, exprs) in enumerate(granted):
            ids.append(f"{user}-{i}")
            rules.append({"id": ids[-1], "permission": "allow", "flows": [flow],
                          "messages": list(messages), "key_exprs": list(exprs)})  # fmt: skip
        policies.append({"rules": ids, "subjects": [f"user-{user}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": f"user-{u}", "usernames": [u]} for u in grants],
        "policies": policies,
    }


def _config(
    mode: str, endpoints_key: str, endpoint: str, usrpwd: dict[str, str]
) -> dict[str, object]:
    """One process's Zenoh config: its mode, its one endpoint, no multicast scouting,
    its login."""
    return {
        "mode": mode,
        endpoints_key: {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": usrpwd}},
    }


def _write(path: Path, text: str) -> Path:
    """A file only its owner can read (it holds a password)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    return path


def write_deployment(
    run: str,
    agents: Mapping[str, Kind],
    endpoint: str,
    directory: Path,
    *,
    passwords: Mapping[str, str] | None = None,
) -> dict[str, Path]:
    """Write one run's credentials and Zenoh configs into ``directory``.

    The world is a router listening on ``endpoint`` with the user dictionary and
    :func:`access_control`; every agent and the watcher is a client connecting to it
    with its own password (fresh random ones unless ``passwords`` gives them). Returns
    the config file of each process: ``{"world": ..., <agent>: ..., "watcher": ...}``.
    """
    names = _check_agents(agents)
    keys.check_name("run", run)
    check_endpoint(endpoint, field="endpoint")
    users = (WORLD, *names, WATCHER)
    given = dict(passwords or {})
    pw = {u: given.get(u) or secrets.token_hex(16) for u in users}
    for u, p in pw.items():
        if not isinstance(p, str) or ":" in p or "\n" in p:
            raise InvalidValueError(  # never echo a password: its type only
                "deployment", f"passwords[{u!r}]", "a str without ':' or newlines",
                type(p).__name__,
            )  # fmt: skip
    directory.mkdir(parents=True, exist_ok=True)
    dictionary = _write(directory / "users.txt", "".join(f"{u}:{pw[u]}\n" for u in users))
    usrpwd = {"user": WORLD, "password": pw[WORLD], "dictionary_file": str(dictionary.resolve())}
    world = _config("router", "listen", endpoint, usrpwd)
    world["access_control"] = access_control(run, names)
    out = {WORLD: _write(directory / f"{WORLD}.json5", json.dumps(world, indent=2))}
    for u in (*names, WATCHER):
        conf = _config("client", "connect", endpoint, {"user": u, "password": pw[u]})
        out[u] = _write(directory / f"{u}.json5", json.dumps(conf, indent=2))  # JSON5 reads JSON
    return out
