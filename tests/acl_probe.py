"""Probe a run's access policy with real sessions: every subject, action and key, wide or not.

The router is a session opened from the world's generated config (its own operations are
local: no rule applies to them, so it is the witness); the observer, the mentor and the
watcher are client sessions from their own configs. Each probe makes one subject try one
action on one key expression — concrete protocol keys and wildcards that include or
merely intersect them — and records what got through. :func:`expected` says, from
docs/PROTOCOL.md §6 and independently of ``protocol.acl``, what each subject's role
needs; :func:`violations` compares. No sleeps: after each action the subject makes an
allowed round trip on its own link (:meth:`Net.sync`), so anything the router accepted
before it has been delivered.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from protocol import keys
from protocol.acl import ROUTER, WATCHER, WORLD
from protocol.zconfig import open_session, zenoh_config

RUN = "acl-probe"
OBSERVER, MENTOR = "observer", "mentor"
SUBJECTS = (OBSERVER, MENTOR, WATCHER)
WAIT_S = 5.0

ACTIONS = ("put", "subscribe", "query", "serve", "token", "liveliness_subscribe",
           "liveliness_query")  # fmt: skip


def concrete() -> dict[str, str]:
    """Every concrete key of the run that a probe can aim at, by a short name."""
    r = RUN
    return {
        "join/observer": keys.join(r, OBSERVER), "join/mentor": keys.join(r, MENTOR),
        "game": keys.game(r), "states": keys.states(r), "events": keys.events(r),
        "control/observer": keys.agent_control(r, OBSERVER),
        "control/mentor": keys.agent_control(r, MENTOR),
        "batch/observer": keys.batch(r, OBSERVER), "batch/mentor": keys.batch(r, MENTOR),
        "act/observer": keys.act(r, OBSERVER), "act/mentor": keys.act(r, MENTOR),
        "alive/world": keys.alive(r, "world", "world"),
        "alive/observer": keys.alive(r, "observer", OBSERVER),
        "alive/mentor": keys.alive(r, "mentor", MENTOR),
        "alive/mentor-as-observer": keys.alive(r, "observer", MENTOR),
        "bench": keys.bench(r, "x"),
    }  # fmt: skip


def standins() -> dict[str, str]:
    """Tokens the router holds for the liveliness probes, under names no subject has."""
    return {
        "alive/other-observer": keys.alive(RUN, "observer", "other-o"),
        "alive/other-mentor": keys.alive(RUN, "mentor", "other-m"),
    }


def selectors() -> list[str]:
    """Every key expression probed: the concrete keys and wildcards over them."""
    r = RUN
    wide = [
        "**", "ail/**", "ail/*/**", f"ail/{r}/**", f"ail/{r}/*", f"ail/{r}/*/*",
        f"ail/{r}/agent/**", f"ail/{r}/agent/*/control", f"ail/{r}/agent/*/act",
        f"ail/{r}/agent/*/batch", f"ail/{r}/agent/*/*", f"ail/{r}/agent/{MENTOR}/*",
        f"ail/{r}/agent/{OBSERVER}/**",
        f"ail/*/agent/{MENTOR}/control", f"ail/{r}/world/**", f"ail/{r}/world/*",
        f"ail/{r}/world/join/*", "ail/*/world/states", f"ail/{r}/alive/**",
        f"ail/{r}/alive/*/*", f"ail/{r}/alive/world/*", f"ail/{r}/alive/*/{MENTOR}",
    ]  # fmt: skip
    return [*concrete().values(), *wide]


def expected(subject: str, action: str, selector: str, target: str | None = None) -> bool | None:
    """Whether ``subject`` doing ``action`` on ``selector`` (reaching concrete key
    ``target``, for the actions that reach one) must get through: what its role needs
    (None: either way is fine).

    An agent serves and answers its own control and batch keys, publishes its own actions, reads
    the states, asks for its own seat, holds its own token and watches the world's; the
    watcher reads the monitor keys and the tokens. Nothing else, through no selector.
    """
    k = concrete()
    if action in ("liveliness_subscribe", "liveliness_query"):
        # what a liveliness subscription or query reveals is which tokens exist: an agent
        # may learn of the world's token, the watcher of every token of the run, and no
        # selector may reveal another; through its own selector it must learn them
        # (agents: alive/world/*, the watcher: alive/*/*), through a wider one it may
        assert target is not None
        if not (subject == WATCHER or target == k["alive/world"]):
            return False
        own = keys.alive_all(RUN) if subject == WATCHER else keys.alive_role(RUN, "world")
        if selector == own:  # agents subscribe there; only the watcher also queries
            return True if action == "liveliness_subscribe" or subject == WATCHER else None
        return None if zenoh.KeyExpr(selector).intersects(target) else False
    if subject == WATCHER:
        if action == "subscribe":
            return selector in (k["game"], k["states"], k["events"]) and target == selector
        return False
    own = {"control": k[f"control/{subject}"], "act": k[f"act/{subject}"],
           "batch": k[f"batch/{subject}"], "join": k[f"join/{subject}"],
           "alive": k[f"alive/{subject}"]}  # fmt: skip
    if action == "put":
        return selector == own["act"]
    if action == "subscribe":
        return selector == k["states"] and target == selector
    if action == "query":
        return selector == own["join"]
    if action == "serve":  # its control key, and its batch key (a host's, §8.11)
        return selector in (own["control"], own["batch"]) and target == selector
    return action == "token" and selector == own["alive"]


@dataclass
class Net:
    router: zenoh.Session
    clients: dict[str, zenoh.Session]
    witness: list[tuple[str, str]] = field(default_factory=list)  # (kind, key) at the router
    every: list[tuple[str, str]] = field(default_factory=list)  # all of them, never drained
    lock: threading.Lock = field(default_factory=threading.Lock)

    def sync(self, subject: str) -> None:
        """An allowed round trip on ``subject``'s link: whatever the router took from it
        before has been handled, whatever the router sent it before has arrived."""
        s = self.clients[subject]
        if subject == WATCHER:  # the query's end is the round trip (even with no token)
            list(s.liveliness().get(keys.alive_all(RUN), timeout=WAIT_S))
        else:
            got = list(s.get(keys.join(RUN, subject), timeout=WAIT_S))
            assert got and got[0].ok is not None, f"{subject}'s own join key is unreachable"

    def await_hit(self, kind: str, key: str) -> list[str]:
        """Wait (with a deadline, polling the witness) for one expected effect."""
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            hits = [k for what, k in self.seen() if what == kind and k == key]
            if hits:
                return hits
            time.sleep(0.005)
        return []

    def seen(self) -> list[tuple[str, str]]:
        with self.lock:
            out, self.witness[:] = list(self.witness), []
        return out


@contextmanager
def network(files: dict[str, Path]) -> Iterator[Net]:
    """The router (from the world's config, or the router's own when it runs apart) and
    one client session per subject."""
    hub = files.get(ROUTER, files[WORLD])
    with open_session(zenoh_config(config_file=str(hub))) as router:
        clients = {s: zenoh.open(zenoh_config(config_file=str(files[s]))) for s in SUBJECTS}
        net = Net(router, clients)

        def note(kind: str) -> Any:
            def record(x: Any) -> None:
                with net.lock:
                    net.witness.append((kind, str(x.key_expr)))
                    net.every.append((kind, str(x.key_expr)))
                if kind == "query":
                    with x:
                        x.reply(x.key_expr, b"witness")

            return record

        remote = zenoh.Locality.REMOTE  # the router's own puts and queries are no evidence
        entities = [
            router.declare_subscriber("**", note("put"), allowed_origin=remote),
            router.declare_queryable("**", note("query"), allowed_origin=remote),
            router.liveliness().declare_subscriber("**", note("token")),
            # as in a run: the world's token is always there (the watcher syncs on it)
            router.liveliness().declare_token(keys.alive(RUN, "world", "world")),
        ]
        try:
            for s in SUBJECTS:
                net.sync(s)
            yield net
        finally:
            for e in entities:
                e.undeclare()
            for c in clients.values():
                c.close()


@dataclass(frozen=True)
class Outcome:
    subject: str
    action: str
    selector: str
    target: str | None
    got_through: bool
    allowed: bool | None  # None: either way is fine


def probe(net: Net, subject: str, action: str, selector: str) -> list[Outcome]:
    """One subject's one action on one selector: every concrete effect it had."""
    s, k = net.clients[subject], concrete()
    out: list[Outcome] = []

    def outcome(target: str | None, through: bool) -> None:
        out.append(Outcome(subject, action, selector, target, through,
                           expected(subject, action, selector, target)))  # fmt: skip

    if action in ("put", "query", "token"):
        net.seen()
        try:
            if action == "put":
                s.put(selector, b"probe")
            elif action == "query":
                list(s.get(selector, timeout=0.5))
            else:
                token = s.liveliness().declare_token(selector)
        except zenoh.ZError:  # the API refuses (e.g. a put on a wildcard): nothing sent
            outcome(None, False)
            return out
        net.sync(subject)
        hits = [key for what, key in net.seen() if what == action and key == selector]
        if not hits and expected(subject, action, selector):  # a needed one: give it time
            hits = net.await_hit(action, selector)
        if action == "token":
            token.undeclare()
            net.sync(subject)
            net.seen()
        outcome(None, bool(hits))
    elif action == "subscribe":
        got: list[str] = []
        sub = s.declare_subscriber(selector, lambda x: got.append(str(x.key_expr)))
        net.sync(subject)
        for key in k.values():
            net.router.put(key, b"probe")
        net.sync(subject)
        # the samples are in, but the callback runs on its own thread: a needed one may
        # still be on its way to ``got`` (on a loaded machine)
        _wait_for([key for key in k.values() if expected(subject, action, selector, key)], got)
        sub.undeclare()
        for key in k.values():
            outcome(key, key in got)
    elif action == "serve":
        q = s.declare_queryable(selector, lambda x: _answer(x, subject))
        net.sync(subject)
        for key in k.values():
            answered = _served(net, key, subject, 1.0)
            if not answered and expected(subject, action, selector, key):  # give it time
                answered = _served(net, key, subject, WAIT_S)
            outcome(key, answered)
        q.undeclare()
    else:  # liveliness_subscribe / liveliness_query: which tokens does it learn of
        others = standins()
        tokens = [net.router.liveliness().declare_token(key) for key in others.values()]
        seen: list[str] = []
        targets = (k["alive/world"], *others.values())
        needed = [key for key in targets if expected(subject, action, selector, key)]
        if action == "liveliness_subscribe":
            sub = s.liveliness().declare_subscriber(
                selector, lambda x: seen.append(str(x.key_expr)), history=True
            )
            net.sync(subject)
            _wait_for(needed, seen)  # (its callback's thread, as for a subscriber)
            sub.undeclare()
        else:
            # a needed token missing: ask again (right after other tokens of the router
            # went, one query in thirty here missed the world's, for a moment)
            deadline = time.monotonic() + WAIT_S
            while True:
                replies = s.liveliness().get(selector, timeout=1.0)
                seen += [str(r.ok.key_expr) for r in replies if r.ok is not None]
                if all(key in seen for key in needed) or time.monotonic() > deadline:
                    break
                time.sleep(0.01)
        for t in tokens:
            t.undeclare()
        for key in targets:
            outcome(key, key in seen)
    return out


def _wait_for(needed: list[str], got: list[str]) -> None:
    """Until every key of ``needed`` is in ``got`` (filled by a callback), or WAIT_S."""
    deadline = time.monotonic() + WAIT_S
    while any(key not in got for key in needed) and time.monotonic() < deadline:
        time.sleep(0.005)


def _served(net: Net, key: str, subject: str, timeout: float) -> bool:
    """Whether the router's query on ``key`` reached ``subject``'s queryable."""
    answers = [r.ok.payload.to_bytes() for r in net.router.get(
        key, timeout=timeout, target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE) if r.ok is not None]  # fmt: skip
    return subject.encode() in answers


def _answer(query: zenoh.Query, subject: str) -> None:
    with query:
        query.reply(query.key_expr, subject.encode())


def run_matrix(files: dict[str, Path]) -> list[Outcome]:
    """Every subject × action × selector against the policy in ``files``; then, whatever
    reached the router at any time (a late arrival included) that no subject may send."""
    out: list[Outcome] = []
    with network(files) as net:
        for subject in SUBJECTS:
            for action in ACTIONS:
                for selector in selectors():
                    out += probe(net, subject, action, selector)
        for subject in SUBJECTS:
            net.sync(subject)
        permitted = {(o.action, o.selector) for o in out if o.allowed and o.target is None}
        own_syncs = {("query", keys.join(RUN, a)) for a in (OBSERVER, MENTOR)}
        routers = {("token", key) for key in (concrete()["alive/world"], *standins().values())}
        for kind, key in net.every:
            if (kind, key) not in permitted | own_syncs | routers:
                out.append(Outcome("?", f"late {kind}", key, None, True, False))
    return out


def violations(outcomes: list[Outcome]) -> list[Outcome]:
    """Probes whose effect differs from the role's need: forbidden ones that got
    through, and needed ones that did not."""
    return [o for o in outcomes if o.allowed is not None and o.got_through != o.allowed]
