"""Who may say what on a run's keys: Zenoh authentication and access control for one run.

Agents sign what they send the world (HMAC, PROTOCOL.md §6), but nothing the world sends
is signed: an agent trusts a ``StepRequest``, ``GameStart`` or ``Shutdown`` because only
the world can send it. That holds when the world is the run's router and enforces it:
every process logs in with its own user name and password (Zenoh ``usrpwd``), and the
world's ``access_control`` drops, at ingress, whatever a process sends in another's name:

- only the world queries the agents' ``control`` and ``act`` keys and publishes under
  ``world/**``; no one else declares a queryable there (the join), replies there, or
  holds the world's liveliness token (so no one forges a step, a game, a Welcome or a
  Shutdown, nor seats an agent);
- only agent X declares queryables on, replies on and holds liveliness tokens for
  ``agent/X/**``, ``mentor/X/**`` and ``alive/*/X`` (so no one answers an offer, a step
  or a phase in X's name);
- the ``watcher`` (``ail watch``) may only listen.

Default permission is ``allow``: the rules deny exactly the above, so Zenoh's own traffic
and everything the protocol needs pass. :func:`write_deployment` writes the files for one
run (the user dictionary and one Zenoh config per process); ``ail run --secure`` uses
them, as does a deployment by hand (``ail acl``).
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Final

from protocol import keys
from protocol.errors import InvalidValueError
from protocol.zconfig import check_endpoint

__all__ = ["WATCHER", "WORLD", "access_control", "write_deployment"]

WORLD: Final = "world"
WATCHER: Final = "watcher"
RESERVED: Final = (WORLD, WATCHER)
_SPEAK: Final = ["put", "delete", "query"]
_SERVE: Final = ["declare_queryable", "reply", "liveliness_token"]


def _check_agents(agents: Sequence[str]) -> tuple[str, ...]:
    names = tuple(keys.check_name("agent", a) for a in agents)
    for a in names:
        if a in RESERVED:
            raise InvalidValueError("deployment", "agents", f"agent names other than {RESERVED}", a)
    if len(set(names)) != len(names):
        raise InvalidValueError("deployment", "agents", "distinct agent names", list(names))
    return names


def access_control(run: str, agents: Sequence[str]) -> dict[str, object]:
    """The world's ``access_control`` block for ``run`` with these agents (user names are
    agent names, plus :data:`WORLD` and :data:`WATCHER`)."""
    names = _check_agents(agents)
    root = keys.run_all(run)[: -len("/**")]
    rules: list[dict[str, object]] = [
        {"id": "world-commands", "permission": "deny", "flows": ["ingress"], "messages": _SPEAK,
         "key_exprs": [keys.control_all(run)]},
        {"id": "world-publishes", "permission": "deny", "flows": ["ingress"],
         "messages": ["put", "delete"], "key_exprs": [f"{root}/world/**"]},
        {"id": "world-serves", "permission": "deny", "flows": ["ingress"], "messages": _SERVE,
         "key_exprs": [f"{root}/world/**", keys.alive_role(run, WORLD)]},
        {"id": "listen-only", "permission": "deny", "flows": ["ingress"],
         "messages": [*_SPEAK, *_SERVE], "key_exprs": [keys.run_all(run)]},
    ]  # fmt: skip
    applies: dict[str, list[str]] = {u: ["world-commands", "world-publishes", "world-serves"]
                                     for u in (*names, WATCHER)}  # fmt: skip
    applies[WATCHER].append("listen-only")
    for a in names:
        rules.append(
            {
                "id": f"agent-{a}",
                "permission": "deny",
                "flows": ["ingress"],
                "messages": [*_SPEAK, *_SERVE],
                "key_exprs": [
                    f"{root}/agent/{a}/**",
                    f"{root}/alive/*/{a}",
                    keys.join(run, a),
                ],
            }
        )
        for u, rs in applies.items():
            if u != a:
                rs.append(f"agent-{a}")
    # one subject per user, one policy per subject: plain to read and to audit
    subjects = [{"id": f"user-{u}", "usernames": [u]} for u in applies]
    policies = [{"rules": r, "subjects": [f"user-{u}"]} for u, r in applies.items()]
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": rules,
        "subjects": subjects,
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
    agents: Sequence[str],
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
