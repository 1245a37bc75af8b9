"""One Zenoh configuration and one set of CLI flags for every process (zenoh-python's
``examples/common/common.py`` style).

Defaults are for one machine and are safe there: multicast scouting is off (it would
join whatever else scouts on the LAN), a peer listens on an ephemeral loopback port, a
router on ``tcp/127.0.0.1:7447``, a client connects to that router. Across hosts, give
``--listen`` / ``--connect`` explicitly or a ``--config`` file; flags override the file.

Sessions must always be closed — a process that declared a callback and never closed
its session hangs at exit (docs/ZENOH.md) — hence :func:`open_session`. :func:`wait_for_tokens`
waits for liveliness tokens with a deadline: readiness is never a fixed sleep.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import ipaddress
import json
import os
import re
import socket
import stat
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Final, Literal, get_args

import zenoh

from protocol.errors import InvalidValueError

__all__ = [
    "DEFAULT_PEER_LISTEN",
    "DEFAULT_ROUTER",
    "IP_PROTOCOLS",
    "READY",
    "Mode",
    "add_zenoh_args",
    "check_endpoint",
    "config_from_args",
    "free_tcp_endpoint",
    "open_session",
    "pick_port",
    "wait_for_tokens",
    "zenoh_config",
]

Mode = Literal["peer", "client", "router"]
MODES: Final[tuple[str, ...]] = get_args(Mode)
DEFAULT_ROUTER: Final = "tcp/127.0.0.1:7447"
DEFAULT_PEER_LISTEN: Final = "tcp/127.0.0.1:0"
IP_PROTOCOLS: Final = ("tcp", "udp", "tls", "quic", "ws")
READY: Final = "READY"
"""The first stdout line of a world (``READY <run> <endpoint>``, PROTOCOL §8.1) and of a
router (``READY router <endpoint> <zenoh id>``) once its session is up."""
UNIX_PROTOCOL: Final = "unixsock-stream"
MAX_PORT: Final = 65535
_HOST: Final = re.compile(r"[A-Za-z0-9]([A-Za-z0-9._-]*[A-Za-z0-9])?")  # "_": compose names
_EXPECTED_ENDPOINT: Final = (
    "PROTOCOL/HOST:PORT (PROTOCOL one of tcp, udp, tls, quic, ws; HOST a name, an IPv4 "
    "address or [IPv6]) or unixsock-stream/PATH"
)


def check_endpoint(text: object, *, field: str = "endpoint", listen: bool = False) -> str:
    """``text`` if it is a Zenoh endpoint we accept, else InvalidValueError.

    ``tcp/127.0.0.1:7447``, ``udp/[::1]:7447``, ``tls/host.example:7447``,
    ``unixsock-stream//tmp/x.sock``; an optional ``?metadata`` / ``#config`` suffix is
    passed through to Zenoh. Port 0 (an ephemeral port) only makes sense to listen on.
    """
    if not isinstance(text, str):
        raise InvalidValueError("zenoh endpoint", field, _EXPECTED_ENDPOINT, text)
    proto, sep, rest = text.partition("/")
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if not sep or not address:
        raise InvalidValueError("zenoh endpoint", field, _EXPECTED_ENDPOINT, text)
    if proto == UNIX_PROTOCOL:
        return text
    if proto not in IP_PROTOCOLS:
        raise InvalidValueError(
            "zenoh endpoint", field, f"a protocol of {(*IP_PROTOCOLS, UNIX_PROTOCOL)}", proto
        )
    host, colon, port = address.rpartition(":")
    if not colon or not host:
        raise InvalidValueError("zenoh endpoint", field, f"{proto}/HOST:PORT", text)
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            raise InvalidValueError(
                "zenoh endpoint", field, "an IPv6 address in [ ]", host
            ) from None
    elif _HOST.fullmatch(host) is None:
        raise InvalidValueError("zenoh endpoint", field, "a host name or IPv4 address", host)
    lowest = 0 if listen else 1
    if not port.isdigit() or not lowest <= int(port) <= MAX_PORT:
        raise InvalidValueError("zenoh endpoint", field, f"a port in [{lowest}, {MAX_PORT}]", port)
    return text


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/HOST:PORT`` with a port that was free a moment ago (:func:`pick_port`).

    A tiny race remains (another process may take the port before Zenoh binds it); on
    one test machine that is rare, and ``unixsock-stream`` endpoints avoid it entirely.
    """
    return pick_port(f"tcp/[{host}]:0" if ":" in host else f"tcp/{host}:0")


def pick_port(endpoint: str) -> str:
    """``endpoint`` with a port 0 replaced by one free a moment ago on its host (bound
    to port 0 there); any other endpoint as it is. Zenoh does not say which port a
    listener on port 0 took, and the world's READY line must name one agents can reach."""
    proto, _, rest = endpoint.partition("/")
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    host, _, port = address.rpartition(":")
    if proto not in IP_PROTOCOLS or port != "0" or not host:
        return endpoint
    kind = socket.SOCK_DGRAM if proto in ("udp", "quic") else socket.SOCK_STREAM
    try:
        family, _, _, _, where = socket.getaddrinfo(host.strip("[]"), 0, type=kind)[0]
        with socket.socket(family, kind) as sock:
            sock.bind(where)
            chosen = int(sock.getsockname()[1])
    except OSError:  # an unknown host: Zenoh's own error says so when it listens
        return endpoint
    return f"{proto}/{host}:{chosen}{rest[len(address) :]}"


def _insert(conf: zenoh.Config, key: str, value: object, field: str) -> None:
    try:
        conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as err:
        raise InvalidValueError("zenoh config", field, f"a valid value for {key}", value) from err


def zenoh_config(
    *,
    mode: Mode | None = None,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | None = None,
    multicast: bool = False,
    lease_ms: int | None = None,
) -> zenoh.Config:
    """The Zenoh configuration of one process; explicit arguments override the file.

    Without a file, ``mode`` defaults to peer and the endpoints to loopback (a peer
    listens on an ephemeral loopback port, a router on :data:`DEFAULT_ROUTER`, a client
    connects to it). Multicast scouting is off unless ``multicast``. ``lease_ms`` sets
    how soon a silent (e.g. SIGSTOPped) peer is declared gone (Zenoh's default 10 s).
    """
    if mode is not None and mode not in MODES:
        raise InvalidValueError("zenoh config", "mode", f"one of {MODES}", mode)
    listen = [check_endpoint(e, field="listen", listen=True) for e in listen]
    connect = [check_endpoint(e, field="connect") for e in connect]
    if config_file is None:
        conf = zenoh.Config()
        mode = mode or "peer"
        if not listen and mode != "client":
            listen = [DEFAULT_PEER_LISTEN if mode == "peer" else DEFAULT_ROUTER]
        if not connect and mode == "client":
            connect = [DEFAULT_ROUTER]
    else:
        try:
            conf = zenoh.Config.from_file(config_file)
        except zenoh.ZError as err:
            why = " ".join(str(err).split(" at /")[0].split())  # Zenoh's reason, one line
            raise InvalidValueError(
                "zenoh config",
                "config",
                "a readable Zenoh JSON5 config file",
                f"{config_file} ({why})",
            ) from err
    if mode is not None:
        _insert(conf, "mode", mode, "mode")
    if listen:
        _insert(conf, "listen/endpoints", listen, "listen")
    if connect:
        _insert(conf, "connect/endpoints", connect, "connect")
    _insert(conf, "scouting/multicast/enabled", multicast, "multicast")
    if lease_ms is not None:
        if isinstance(lease_ms, bool) or not isinstance(lease_ms, int) or lease_ms < 1:
            raise InvalidValueError("zenoh config", "lease_ms", "an int >= 1", lease_ms)
        _insert(conf, "transport/link/tx/lease", lease_ms, "lease_ms")
    return conf


def endpoint_arg(*, listen: bool) -> Callable[[str], str]:
    def parse(text: str) -> str:
        try:
            return check_endpoint(text, field="--listen" if listen else "--connect", listen=listen)
        except InvalidValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    parse.__name__ = "endpoint"
    return parse


def _lease_arg(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a lease in ms (an int >= 1), got {text!r}")
    return int(text)


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    """The Zenoh flags every process takes (``ail world`` / ``observer`` / ``mentor``),
    with zenoh-python's examples' short forms (``-m``, ``-l``, ``-e``, ``-c``)."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "-m", "--mode", choices=MODES, default=None,
        help="session mode (default: peer, or the file's)",
    )  # fmt: skip
    g.add_argument(
        "-l",
        "--listen",
        metavar="ENDPOINT",
        action="append",
        default=[],
        type=endpoint_arg(listen=True),
        help=f"endpoint to listen on, repeatable (default for a peer: {DEFAULT_PEER_LISTEN})",
    )
    g.add_argument(
        "-e",
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=[],
        type=endpoint_arg(listen=False),
        help="endpoint to connect to, repeatable (e.g. tcp/127.0.0.1:7447)",
    )
    g.add_argument("-c", "--config", metavar="FILE", default=None, help="a Zenoh JSON5 config file")
    g.add_argument(
        "--multicast",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="multicast scouting (default: off; --no-multicast is the default)",
    )
    g.add_argument(  # zenoh-python's examples spell it so
        "--no-multicast-scouting", dest="multicast", action="store_false", help=argparse.SUPPRESS
    )
    g.add_argument(
        "--lease-ms",
        type=_lease_arg,
        default=None,
        help="link lease in ms: how soon a silent peer is declared gone (Zenoh: 10000)",
    )


@functools.lru_cache(maxsize=64)
def _private_group(gid: int) -> bool:
    """Whether group ``gid`` is this user's own private group (those of Debian, Ubuntu
    and Fedora, whose umask 002 makes every new folder group-writable): this user's
    primary group, named as the user, no member but this user, and no other account's
    primary group. An empty group is not enough (a code review: ``staff``, ``tty`` or a
    directory's "Domain Users" list no members, and a process may hold them by a
    service's or a container's supplementary groups)."""
    import grp
    import pwd

    try:
        me = pwd.getpwuid(os.geteuid())
        group = grp.getgrgid(gid)
    except KeyError:  # a uid or gid with no name (a container's): not shown to be alone
        return False
    if gid != me.pw_gid or group.gr_name != me.pw_name or set(group.gr_mem) - {me.pw_name}:
        return False
    return all(u.pw_gid != gid or u.pw_name == me.pw_name for u in pwd.getpwall())


_ACL_USER, _ACL_GROUP, _ACL_MASK, _ACL_WRITE = 0x02, 0x08, 0x10, 0x02  # <linux/posix_acl.h>


def _acl_writers(p: Path) -> str | None:
    """Another user or group a POSIX ACL lets write ``p`` (its mode's group bits are then
    the ACL's mask, not the owning group's: an entry for ``nobody`` read as mode 775,
    attacker review), or None; none where the file system keeps no ACL."""
    try:
        raw = os.getxattr(p, "system.posix_acl_access")
    except (OSError, AttributeError):  # no ACL, no xattrs, or no os.getxattr (macOS)
        return None
    entries = [(int.from_bytes(raw[i : i + 2], "little"), int.from_bytes(raw[i + 2 : i + 4],
                "little"), int.from_bytes(raw[i + 4 : i + 8], "little"))
               for i in range(4, len(raw) - 7, 8)]  # fmt: skip
    mask = next((perm for tag, perm, _ in entries if tag == _ACL_MASK), 0o7)
    for tag, perm, who in entries:
        if not perm & mask & _ACL_WRITE:
            continue
        if tag == _ACL_USER and who not in (os.geteuid(), 0):
            return f"{p} may be written by uid {who} (its ACL)"
        if tag == _ACL_GROUP and not _private_group(who):
            return f"{p} may be written by the members of group {who} (its ACL)"
    return None


def _exposed(p: Path, st: os.stat_result) -> str | None:
    """Why another user could change ``p`` (its stat ``st``), or None."""
    if st.st_uid not in (os.geteuid(), 0):
        return f"{p} belongs to uid {st.st_uid}"
    mode = stat.S_IMODE(st.st_mode)
    is_dir = stat.S_ISDIR(st.st_mode)
    if (not is_dir or not mode & stat.S_ISVTX) and (why := _acl_writers(p)) is not None:
        return why
    if mode & 0o002 and (not is_dir or not mode & stat.S_ISVTX):
        return f"{p} may be written by any user (mode {mode:o})"
    group_writes = mode & 0o020 and (not is_dir or not mode & stat.S_ISVTX)
    if group_writes and not _private_group(st.st_gid):
        return f"{p} may be written by the members of group {st.st_gid} (mode {mode:o})"
    return None


def changeable_by_others(path: Path) -> str | None:
    """Why another user could replace or change ``path`` (a file or a folder), or None.

    Every folder the path goes through, as the kernel walks it, must be this user's or
    root's, writable by no one else (a folder others may write is safe only with its
    sticky bit, which keeps them from renaming what is not theirs; a group of this user
    alone counts as no one else), and every symbolic link on the way this user's or
    root's (another's could be repointed later). Checked for each prefix of the path as
    given (``..`` and links taken as the kernel takes them) and for every folder above
    where each prefix really is. A missing part is not a risk here (it is said where the
    path is used). An attacker who owns a parent folder can swap a whole folder of
    secrets or configs for their own, however private the folder itself (attacker and
    code reviews)."""
    given = path if path.is_absolute() else Path.cwd() / path
    parts = given.parts
    seen: set[str] = set()
    for i in range(1, len(parts) + 1):
        prefix = Path(*parts[:i])
        try:
            link = prefix.lstat()
        except OSError:
            return None
        if stat.S_ISLNK(link.st_mode) and link.st_uid not in (os.geteuid(), 0):
            return f"{prefix} is a link belonging to uid {link.st_uid}"
        real = Path(os.path.realpath(prefix))
        for p in (real, *real.parents):
            if str(p) in seen:
                continue
            seen.add(str(p))
            try:
                st = p.stat()
            except OSError as err:
                return f"{p} cannot be read ({err.strerror})"
            if (why := _exposed(p, st)) is not None:
                return why
    return None


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """:func:`zenoh_config` from the flags of :func:`add_zenoh_args`; a ``--config`` that
    another user could change is warned of on stderr (its logins and access control would
    be theirs to set), not refused: a container's mounted files may belong to its host's
    user."""
    if args.config is not None and (why := changeable_by_others(Path(args.config))):
        print(f"warning: --config {args.config}: {why}: another user could change this "
              "process's Zenoh config (its logins, its access control)",
              file=sys.stderr, flush=True)  # fmt: skip
    return zenoh_config(
        mode=args.mode,
        listen=args.listen,
        connect=args.connect,
        config_file=args.config,
        multicast=args.multicast,
        lease_ms=args.lease_ms,
    )


@contextlib.contextmanager
def open_session(conf: zenoh.Config) -> Iterator[zenoh.Session]:
    """A Zenoh session that is closed however the block ends (``zenoh.ZError`` if it
    cannot open, e.g. a client with no reachable router). A close that fails once the
    block is done is said on stderr, not raised: what the session was for is over (a
    peer that froze, a watcher's stopped process, made the world's close time out, and
    a complete run exit 1)."""
    session = zenoh.open(conf)
    try:
        yield session
    finally:
        try:
            session.close()  # type: ignore[no-untyped-call]  # zenoh's stub lacks a hint
        except zenoh.ZError as err:
            print(f"Zenoh: the session did not close cleanly: {err}", file=sys.stderr,
                  flush=True)  # fmt: skip


def wait_for_tokens(
    session: zenoh.Session, selector: str, count: int = 1, timeout: float = 10.0
) -> frozenset[str]:
    """The keys of the live tokens matching ``selector``, once at least ``count`` exist.

    Event-driven (a liveliness subscriber with history), so it returns as soon as the
    tokens are seen; raises TimeoutError naming what was seen if the deadline passes.
    """
    alive: set[str] = set()
    lock = threading.Lock()
    enough = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            key = str(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT:
                alive.add(key)
            else:
                alive.discard(key)
            if len(alive) >= count:
                enough.set()

    with session.liveliness().declare_subscriber(selector, on_sample, history=True):
        ready = enough.wait(timeout)
        with lock:
            seen = frozenset(alive)
    if not ready:
        raise TimeoutError(
            f"{count} liveliness token(s) on {selector!r} expected within {timeout:g} s, "
            f"saw {sorted(seen)}"
        )
    return seen


def query_payload(query: zenoh.Query) -> bytes:
    """The bytes a query carries (none is an empty payload, which no message decodes)."""
    payload = query.payload  # each access builds a new wrapper: read it once
    return payload.to_bytes() if payload is not None else b""
