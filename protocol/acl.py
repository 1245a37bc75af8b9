"""Who may say what on a run's keys: Zenoh authentication and access control for one run.

Agents sign what they send the world (HMAC, docs/PROTOCOL.md §6), but nothing the world
sends is signed, and Zenoh never tells a receiver who sent a message: who may serve,
publish, query, subscribe or hold a token on which key must be enforced by the router
the run's processes connect through. Every process logs in with its own user name and
password (Zenoh ``usrpwd``); the router's ``access_control`` denies everything by
default and allows each subject exactly what its role needs, per message and flow:

- agent X may serve and answer its own ``agent/X/control`` and ``agent/X/batch``,
  publish its own ``agent/X/act``, subscribe to ``world/states``, ask for its own seat
  (``world/join/X``), hold its own token (``alive/<kind>/X``) and watch the world's;
  the router passes to it only the states, the world's queries to its control and batch
  keys, the replies to its own join and the world's token;
- the world may serve the join keys, publish ``world/**``, query the agents' control
  and batch keys, subscribe to their actions and hold the world's token (when the world is the
  router itself, its own operations are local and need no rule);
- the ``watcher`` (``ail watch``) may only subscribe to ``world/game``, ``world/states``,
  ``world/events`` and the run's tokens;
- an agent host (one process serving several agents, ``agent.host``) logs in as itself
  and may do exactly what each agent it hosts may, the union of their rules: its own
  agents' keys, none of another's. Its agents have no logins of their own.

Zenoh grants a message only if an allow rule's key expression *includes* the message's
key (a subscriber on ``**`` or a query on ``agent/*/control`` is included in no agent's
rule), so wide selectors get nothing (tests/test_acl.py probes every subject with a
matrix of concrete keys and wildcards). :func:`write_deployment` writes the files for
one run (the user dictionary and one Zenoh config per process); ``ail run --secure``
uses them, as does a deployment by hand (``ail acl``).

Across hosts, add ``tls``: the endpoint becomes ``tls/HOST:PORT``, the run gets its own CA
(``protocol.tls``) and every link is mutually authenticated and encrypted, so passwords
and payloads do not cross the network in clear and a client logs in only to the run's
router. The login stays on top of the certificate (defence in depth: a stolen key file
alone is not a login, a stolen password alone does not open a link), and each subject of
the access control names both: a process whose certificate and login disagree matches no
subject and is allowed nothing.
"""

from __future__ import annotations

import ipaddress
import json
import os
import secrets
import stat
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Final

from protocol import codec, keys
from protocol.errors import InvalidValueError
from protocol.messages import Kind
from protocol.zconfig import changeable_by_others, check_endpoint

if TYPE_CHECKING:
    from protocol.tls import KeyType

__all__ = [
    "WATCHER",
    "WORLD",
    "TLSUnavailableError",
    "access_control",
    "check_hosts",
    "check_tls_available",
    "logins",
    "tls_endpoint",
    "write_deployment",
]

WORLD: Final = keys.WORLD
WATCHER: Final = "watcher"
ROUTER: Final = "router"  # the router's config (and certificate) when it runs on its own
RESERVED: Final = (WORLD, WATCHER, ROUTER)
COMBINED: Final = "_combined"  # summary.json's key for a condition's agents together
NOT_AGENT_NAMES: Final = (*RESERVED, COMBINED)
"""Names no agent may take: the ledger's, the watcher's, the router's, the summary's."""
Grant = tuple[str, tuple[str, ...], tuple[str, ...]]
"""(flow, messages, key expressions): what one rule allows."""


def _check_agents(agents: Mapping[str, Kind]) -> dict[str, Kind]:
    names = tuple(keys.check_name("agent", a) for a in agents)
    for a in names:
        if a in RESERVED:
            raise InvalidValueError("deployment", "agents", f"agent names other than {RESERVED}", a)
    return dict(agents)


def check_hosts(
    agents: Mapping[str, Kind], hosts: Mapping[str, Sequence[str]] | None
) -> dict[str, tuple[str, ...]]:
    """``hosts`` (host name → the agents it serves) checked against ``agents``: each host
    a valid name that is no agent's and not reserved, serving at least one known agent,
    and no agent in two hosts."""
    out: dict[str, tuple[str, ...]] = {}
    owner = "deployment"
    where: dict[str, str] = {}
    for host, served in (hosts or {}).items():
        keys.check_name("host", host)
        if host in RESERVED or host in agents:
            raise InvalidValueError(owner, "hosts", "host names other than the agents' and "
                                    f"{RESERVED}", host)  # fmt: skip
        if isinstance(served, str) or not served:
            raise InvalidValueError(owner, f"hosts[{host!r}]", "a non-empty list of agents",
                                    served)  # fmt: skip
        for a in served:
            if a not in agents:
                raise InvalidValueError(owner, f"hosts[{host!r}]", "agents of the run", a)
            if a in where:
                raise InvalidValueError(owner, f"hosts[{host!r}]", "each agent in one host "
                                        f"(already in {where[a]!r})", a)  # fmt: skip
            where[a] = host
        out[host] = tuple(served)
    return out


def logins(agents: Mapping[str, Kind], hosts: Mapping[str, Sequence[str]]) -> tuple[str, ...]:
    """Every process's user name but the world's and the watcher's: each agent that is
    not hosted, then each host."""
    hosted = {a for served in hosts.values() for a in served}
    return (*(a for a in agents if a not in hosted), *hosts)


def _agent_grants(run: str, agent: str, kind: Kind) -> list[Grant]:
    control, act, join = keys.agent_control(run, agent), keys.act(run, agent), keys.join(run, agent)
    batch = keys.batch(run, agent)  # a host serves its agents together there (§8.11)
    hosts = [k for k in (Kind.OBSERVER, Kind.MENTOR) if k.hosts(kind)]  # its process kinds
    tokens = tuple(keys.alive(run, str(k), agent) for k in hosts)
    world_token = keys.alive(run, "world", "world")
    return [
        ("ingress", ("declare_queryable", "reply"), (control, batch)),
        ("ingress", ("put",), (act,)),
        ("ingress", ("declare_subscriber",), (keys.states(run),)),
        ("ingress", ("query",), (join,)),
        ("ingress", ("liveliness_token",), tokens),
        ("ingress", ("declare_liveliness_subscriber",), (keys.alive_role(run, "world"),)),
        ("egress", ("put",), (keys.states(run),)),
        ("egress", ("query",), (control, batch)),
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
        ("ingress", ("query",), (keys.control_all(run), keys.batch_all(run))),
        ("ingress", ("declare_subscriber",), (keys.act_all(run),)),
        ("ingress", ("liveliness_token",), (keys.alive(run, "world", "world"),)),
        ("ingress", ("declare_liveliness_subscriber",), (keys.alive_all(run),)),
        ("egress", ("put",), (keys.act_all(run),)),
        ("egress", ("reply",), (keys.control_all(run), keys.batch_all(run))),
        ("egress", ("query",), (keys.join_all(run),)),
        ("egress", ("declare_queryable",), (keys.control_all(run), keys.batch_all(run))),
        # the subscribers to what it publishes (the agents' to the states, a watcher's to
        # all three): a publisher that knows of none sends nothing through the router
        ("egress", ("declare_subscriber",), published),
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


def access_control(
    run: str,
    agents: Mapping[str, Kind],
    *,
    certificates: bool = False,
    hosts: Mapping[str, Sequence[str]] | None = None,
) -> dict[str, object]:
    """The ``access_control`` block of the router of ``run`` (user names are the agents'
    names, plus :data:`WORLD` and :data:`WATCHER`): deny by default, allow per subject.
    Each host of ``hosts`` (:func:`check_hosts`) is one subject instead of its agents,
    allowed the union of their rules.

    With ``certificates`` (TLS links with client certificates), a subject is the user
    name *and* the certificate's common name (Zenoh matches a subject only if every
    attribute it lists matches), so one process's certificate with another's password
    gets nothing."""
    seats = _check_agents(agents)
    served = check_hosts(seats, hosts)
    keys.check_name("run", run)
    grants = {WORLD: _world_grants(run), WATCHER: _watcher_grants(run)}
    for user in logins(seats, served):
        hosted = served.get(user, (user,))
        # the union of its agents' rules, each once (every agent subscribes to the states)
        union = (g for a in hosted for g in _agent_grants(run, a, seats[a]))
        grants[user] = list(dict.fromkeys(union))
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
        "subjects": [
            {
                "id": f"user-{u}",
                "usernames": [u],
                **({"cert_common_names": [u]} if certificates else {}),
            }
            for u in grants
        ],
        "policies": policies,
    }


MAX_LINK_MESSAGE_BYTES = 2 * codec.MAX_MESSAGE_BYTES  # the envelope and Zenoh's framing
#: connections the listener holds open before their login (Zenoh's default: 100), and
#: how long one may take to log in (default 10 s): 100 silent connections, refreshed as
#: they were dropped, kept every agent of a plain-tcp secure run from logging in (an
#: attacker needing no login); now it takes 10x as many, refreshed every 5 s. A link
#: over TLS (--tls) did not suffer it; the rest is a firewall's job (PROTOCOL §6)
ACCEPT_PENDING = 1000
ACCEPT_MS = 5000


def _config(
    mode: str,
    endpoints_key: str,
    endpoint: str,
    usrpwd: dict[str, str],
    tls: dict[str, object] | None = None,
) -> dict[str, object]:
    """One process's Zenoh config: its mode, its one endpoint, no multicast scouting,
    its login (and its TLS link settings), and a cap on what one message may be: no
    protocol message exceeds ``codec.MAX_MESSAGE_BYTES``, so a link refuses (and closes
    on) anything much larger before it is buffered, instead of Zenoh's 1 GiB default."""
    link: dict[str, object] = {"rx": {"max_message_size": MAX_LINK_MESSAGE_BYTES}}
    transport: dict[str, object] = {"auth": {"usrpwd": usrpwd}, "link": link}
    if tls is not None:
        link["tls"] = tls
    if endpoints_key == "listen":  # before any login: see ACCEPT_PENDING
        transport["unicast"] = {"accept_pending": ACCEPT_PENDING, "accept_timeout": ACCEPT_MS}
    return {
        "mode": mode,
        endpoints_key: {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": transport,
    }


class TLSUnavailableError(RuntimeError):
    """TLS was asked for but the ``cryptography`` package (extra ``tls``) is missing."""

    def __init__(self) -> None:
        super().__init__(
            "TLS certificates need the 'cryptography' package: pip install 'active-imitation[tls]'"
        )


def check_tls_available() -> None:
    """Nothing if certificates can be made here, else :class:`TLSUnavailableError`
    (before a run starts any process)."""
    try:
        import protocol.tls  # noqa: F401
    except ModuleNotFoundError as err:
        if (err.name or "").partition(".")[0] != "cryptography":
            raise
        raise TLSUnavailableError from None


def tls_endpoint(endpoint: str) -> str:
    """``tls/HOST:PORT`` for ``tcp/HOST:PORT`` or ``tls/HOST:PORT`` (a suffix kept).

    HOST is what every client connects to and what the server certificate names, so it
    must be a host the clients can reach: not an unspecified address (``0.0.0.0``), and
    not an IPv6 literal, which Zenoh 1.10's TLS client fails to connect to (it checks
    ``[::1]`` as a DNS name: give a DNS name of the host instead)."""
    check_endpoint(endpoint, field="endpoint")
    proto, _, rest = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        raise InvalidValueError("deployment", "endpoint", "tcp/HOST:PORT or tls/HOST:PORT "
                                "for TLS", endpoint)  # fmt: skip
    host = _tls_host(rest)
    if host.startswith("["):  # its client passes "[::1]" to rustls as a DNS name: refused
        expected = "an IPv4 address or a DNS name (Zenoh 1.10's TLS client takes no [IPv6])"
        raise InvalidValueError("deployment", "endpoint", expected, host)
    if _unspecified(host):
        expected = "the host the clients connect to (the certificate names it), not 0.0.0.0"
        raise InvalidValueError("deployment", "endpoint", expected, host)
    return f"tls/{rest}"


def _unspecified(host: str) -> bool:
    """``0.0.0.0``: listen on every interface, name none."""
    try:
        return ipaddress.ip_address(host).is_unspecified
    except ValueError:
        return False  # a DNS name


def _tls_host(address: str) -> str:
    """The HOST of ``HOST:PORT[?metadata][#config]`` (IPv6 in brackets)."""
    for sep in "?#":
        address = address.partition(sep)[0]
    return address.rpartition(":")[0]


def _write(path: Path, text: str) -> Path:
    """A file only its owner can read (it holds a password)."""
    return write_exact(path, text.encode("utf-8"), 0o600)


def write_exact(path: Path, data: bytes, mode: int) -> Path:
    """``data`` in a fresh file of exactly ``mode`` (whatever the umask) renamed onto
    ``path``: a file planted there before (with a mode others can read) or a symlink (to
    a file they can read) is replaced, never written through; no byte is written before
    the mode is set."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, mode)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _irreplaceable(path: Path, field: str) -> None:
    """Refuse ``path`` if another user could replace it (:func:`changeable_by_others`)."""
    if (why := changeable_by_others(path)) is not None:
        raise InvalidValueError(
            "deployment", field, "a folder no other user can replace: every folder above "
            "it this user's or root's, and writable by no one else unless sticky", why,
        )  # fmt: skip


def private_folder(directory: Path, field: str = "directory") -> Path:
    """``directory``, made if missing (mode 0700), refused if another user owns it or could
    write it (so could swap the files written there for their own): writable by its group
    or by anyone, unless sticky (then nobody else can replace a file of ours); and refused
    if another user could replace it: a folder above it that is another's (root's aside)
    or that others may write, unless sticky (``changeable_by_others``)."""
    missing = [p for p in (directory, *directory.parents) if not p.exists()]
    above = directory.parents[len(missing) - 1] if missing else directory.parent
    _irreplaceable(above, field)  # before anything is made
    for p in reversed(missing):
        p.mkdir(mode=0o700, exist_ok=True)  # parents too: none group-writable by umask
    st = directory.stat()
    if st.st_uid != os.geteuid() or (st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX):
        raise InvalidValueError(
            "deployment", field, "a folder this user owns that other users cannot write",
            f"{directory} (owner uid {st.st_uid}, mode {stat.S_IMODE(st.st_mode):o})",
        )  # fmt: skip
    _irreplaceable(directory, field)
    return directory


def write_deployment(
    run: str,
    agents: Mapping[str, Kind],
    endpoint: str,
    directory: Path,
    *,
    passwords: Mapping[str, str] | None = None,
    tls: bool = False,
    key_type: KeyType = "ec-p256",
    router: bool = False,
    mounted_at: str | None = None,
    hosts: Mapping[str, Sequence[str]] | None = None,
) -> dict[str, Path]:
    """Write one run's credentials and Zenoh configs into ``directory``.

    The world is a router listening on ``endpoint`` with the user dictionary and
    :func:`access_control`; every agent and the watcher is a client connecting to it
    with its own password (fresh random ones unless ``passwords`` gives them). Returns
    the config file of each process: ``{"world": ..., <agent>: ..., "watcher": ...}``.
    With ``hosts`` (host name → the agents that process serves, :func:`check_hosts`), a
    host logs in as itself (its file is ``<host>``'s) and its agents get no login.

    With ``router``, a router process of its own (``ail router``, or ``eclipse/zenoh``)
    holds the dictionary and the access control (``router.json5``), and the world is a
    client too, logged in as :data:`WORLD` (its subject's rules are the same). Files
    name each other by ``mounted_at`` (the folder as the processes see it, e.g. a
    container's mount point) instead of ``directory``'s own path.

    With ``tls``, the endpoint is :func:`tls_endpoint` of ``endpoint``, a fresh run CA
    signs the world's server certificate and a client certificate per other process
    (``protocol.tls``, keys of ``key_type``), every link requires both sides'
    certificates (``enable_mtls``) and the access control binds each subject to its
    certificate's name too; :class:`TLSUnavailableError` without ``cryptography``.
    """
    names = _check_agents(agents)
    served = check_hosts(names, hosts)
    keys.check_name("run", run)
    check_endpoint(endpoint, field="endpoint")
    if tls:
        check_tls_available()
        endpoint = tls_endpoint(endpoint)
    elif endpoint.startswith("tls/"):
        raise InvalidValueError("deployment", "endpoint", "tcp/HOST:PORT (a tls/ endpoint "
                                "needs tls=True: certificates)", endpoint)  # fmt: skip
    # the logins: a world that is the router logs in nowhere, so it has none (a password
    # it does not need is one more to steal: with it, any process could speak as the world)
    users = (*((WORLD,) if router else ()), *logins(names, served), WATCHER)
    given = dict(passwords or {})
    pw = {u: given.get(u) or secrets.token_hex(16) for u in users}
    for u, p in pw.items():
        if not isinstance(p, str) or ":" in p or "\n" in p:
            raise InvalidValueError(  # never echo a password: its type only
                "deployment", f"passwords[{u!r}]", "a str without ':' or newlines",
                type(p).__name__,
            )  # fmt: skip
    private_folder(directory)

    def seen_as(path: Path) -> str:
        return f"{mounted_at.rstrip('/')}/{path.name}" if mounted_at else str(path.resolve())

    server = ROUTER if router else WORLD
    clients = (*((WORLD,) if router else ()), *logins(names, served), WATCHER)
    links = _tls_links(directory, run, endpoint, server, clients, key_type, seen_as) if tls else {}
    dictionary = _write(directory / "users.txt", "".join(f"{u}:{pw[u]}\n" for u in users))
    usrpwd = {"dictionary_file": seen_as(dictionary)}
    hub = _config("router", "listen", endpoint, usrpwd, links.get(server))
    hub["access_control"] = access_control(run, names, certificates=tls, hosts=served)
    out = {server: _write(directory / f"{server}.json5", json.dumps(hub, indent=2))}
    for u in clients:
        login = {"user": u, "password": pw[u]}
        conf = _config("client", "connect", endpoint, login, links.get(u))
        out[u] = _write(directory / f"{u}.json5", json.dumps(conf, indent=2))  # JSON5 reads JSON
    return out


def _tls_links(
    directory: Path, run: str, endpoint: str, server: str, clients: tuple[str, ...],
    key_type: KeyType, seen_as: Callable[[Path], str],
) -> dict[str, dict[str, object]]:  # fmt: skip
    """Each process's ``transport/link/tls`` block, with the certificates it names."""
    from protocol.tls import write_certificates

    host = _tls_host(endpoint.partition("/")[2])
    made = write_certificates(directory, run, server, host, clients, key_type=key_type)
    ca = seen_as(made.ca)
    cert, key = made.certificates[server]
    links: dict[str, dict[str, object]] = {
        server: {"root_ca_certificate": ca, "listen_certificate": seen_as(cert),
                 "listen_private_key": seen_as(key), "enable_mtls": True},
    }  # fmt: skip
    for c in clients:
        cert, key = made.certificates[c]
        links[c] = {"root_ca_certificate": ca, "connect_certificate": seen_as(cert),
                    "connect_private_key": seen_as(key), "enable_mtls": True}  # fmt: skip
    return links
