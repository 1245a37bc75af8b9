"""The Zenoh shell around one agent brain: decode, call the brain, encode (sans-I/O).

One process hosts one agent (observer, mentor or both). It joins the world, then serves
three queryables — ``control`` (Welcome, GameStart, GameEnd, Settlement, Shutdown),
``act`` (the world's lockstep StepRequest) and ``offer`` (observers' offers) — and, as
an observer, sends its own offers to mentors' ``offer`` keys. A peer's bad bytes get a
``reply_err`` and are counted, never a crash. Brain calls are serialised by one lock;
an offer for a game the brain has not started yet waits for that GameStart (bounded).
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from protocol import codec, keys
from protocol.brain import Brain, negotiate
from protocol.errors import ProtocolError, RemoteProtocolError
from protocol.messages import (
    Ack,
    Action,
    GameEnd,
    GameReady,
    GameStart,
    JoinRequest,
    Offer,
    OfferReply,
    Reason,
    Settlement,
    Shutdown,
    StepRequest,
    Welcome,
)
from protocol.zconfig import query_payload

log = logging.getLogger("ail.agent")

BrainFactory = Callable[[Welcome], Brain]
POLL_S = 0.05  # the main thread wakes this often, so SIGTERM is never slept through


@dataclass
class NodeStats:
    """What the shell counted (bad messages never reach the brain)."""

    bad_messages: int = 0
    offer_timeouts: int = 0
    queries: dict[str, int] = field(default_factory=dict)


class AgentNode:
    """Serves one agent of a run until Shutdown, SIGTERM/SIGINT, or the world's death."""

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        name: str,
        kind: str,
        factory: BrainFactory,
        *,
        offer_timeout: float = 5.0,
    ) -> None:
        self.session = session
        self.run = keys.check_name("run", run)
        self.name = keys.check_name("agent", name)
        self.kind = kind
        self.factory = factory
        self.offer_timeout = offer_timeout
        self.stats = NodeStats()
        self.stop = threading.Event()
        self.lock = threading.RLock()
        self.started = threading.Condition(self.lock)
        self.brain: Brain | None = None
        self.secret = b""
        self.game = -1
        self._entities: list[Any] = []
        # our three keys, built (and validated) once: replies reuse them on the hot path
        self._control_key = keys.agent_control(self.run, self.name)
        self._act_key = zenoh.KeyExpr(keys.act(self.run, self.name))
        self._offer_key = keys.offer(self.run, self.name)

    # -- lifecycle -----------------------------------------------------------------

    def serve(self, *, join_timeout: float = 30.0) -> None:
        """Declare the queryables and the liveliness token, join, serve until stopped."""
        s = self.session
        self._entities = [
            s.declare_queryable(self._control_key, self._on_control),
            s.declare_queryable(self._act_key, self._on_act),
            s.declare_queryable(self._offer_key, self._on_offer),
        ]
        # the token comes after the queryables: seeing it means they are routable
        self._entities.append(
            s.liveliness().declare_token(keys.alive(self.run, self.kind, self.name))
        )
        world_gone = threading.Event()

        def on_world(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                world_gone.set()
                self.stop.set()

        self._entities.append(
            s.liveliness().declare_subscriber(keys.alive_role(self.run, "world"), on_world)
        )
        self._join(join_timeout)
        while not self.stop.wait(POLL_S):
            pass
        for e in reversed(self._entities):
            e.undeclare()
        self._entities.clear()
        if world_gone.is_set():
            log.info("agent %s: the world went away", self.name)

    def _join(self, timeout: float) -> None:
        """Ask the world to seat us; retried until it answers (it may start later)."""
        payload = codec.encode(JoinRequest(self.name, self.kind))
        deadline = time.monotonic() + timeout
        while not self.stop.is_set():
            for reply in self.session.get(keys.join(self.run), payload=payload, timeout=2.0):
                if reply.ok is not None:
                    codec.decode(reply.ok.payload.to_bytes(), Ack)
                    return
                assert reply.err is not None  # a reply is either ok or err
                err = codec.decode_error(reply.err.payload.to_bytes())
                raise RuntimeError(f"the world refused agent {self.name!r}: {err.message}")
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"no world answered the join of {self.name!r} on run {self.run!r}"
                )
            self.stop.wait(0.1)  # no world yet: try again shortly

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stop.set())

    # -- helpers -------------------------------------------------------------------

    def _count(self, what: str) -> None:
        self.stats.queries[what] = self.stats.queries.get(what, 0) + 1

    def _bad(self, query: zenoh.Query, err: Exception) -> None:
        self.stats.bad_messages += 1
        log.warning("agent %s: bad message on %s: %s", self.name, query.key_expr, err)
        query.reply_err(codec.encode_error(err))

    def _brain(self) -> Brain:
        if self.brain is None:
            raise RemoteProtocolError(
                "no Welcome received yet", field="t", expected="Welcome first"
            )
        return self.brain

    # -- queryables ----------------------------------------------------------------

    def _on_control(self, query: zenoh.Query) -> None:
        with query:
            try:
                data = query_payload(query)
                msg = codec.decode(data, (Welcome, GameStart, GameEnd, Settlement, Shutdown))
                self._count(type(msg).__name__)
                out = self._control(msg)
            except ProtocolError as err:
                self._bad(query, err)
                return
            query.reply(self._control_key, out)

    def _control(self, msg: object) -> bytes:
        if isinstance(msg, Welcome):
            if msg.agent != self.name:
                raise RemoteProtocolError("Welcome for another agent", field="b.agent",
                                          expected=self.name, got=msg.agent)  # fmt: skip
            with self.lock:
                brain = self.factory(msg)
                brain.welcome(msg)
                self.brain, self.secret, self.game = brain, msg.secret, -1
            return codec.encode(Ack(self.name, "welcomed"))
        if isinstance(msg, GameStart):
            with self.lock:
                brain = self._brain()
                first = brain.game_start(msg)
                self.game = msg.game
                self.started.notify_all()

            def answered(offer: Offer, reply: OfferReply) -> tuple[Offer, ...]:
                with self.lock:
                    return brain.offer_answered(offer, reply)

            done = negotiate(first, self._deliver, answered)
            return codec.encode(GameReady(self.name, done), secret=self.secret)
        if isinstance(msg, GameEnd):
            with self.lock:
                reply = self._brain().game_end(msg)
            return codec.encode(reply, secret=self.secret)
        if isinstance(msg, Settlement):
            with self.lock:
                self._brain().settlement(msg)
            return codec.encode(Ack(self.name, "settled"))
        assert isinstance(msg, Shutdown)
        self.stop.set()
        return codec.encode(Ack(self.name, "bye"))

    def _on_act(self, query: zenoh.Query) -> None:
        with query:
            try:
                data = query_payload(query)
                msg = codec.decode(data, StepRequest)
                if self.name not in msg.active:
                    return  # finished without a reply: the world expects none from us
                with self.lock:
                    a = self._brain().act(msg)
                out = codec.encode(Action(self.name, msg.game, msg.t, int(a)), secret=self.secret)
            except ProtocolError as err:
                self._bad(query, err)
                return
            query.reply(self._act_key, out)

    def _on_offer(self, query: zenoh.Query) -> None:
        with query:
            try:
                data = query_payload(query)
                offer = codec.decode(data, Offer)
                deadline = time.monotonic() + self.offer_timeout
                with self.lock:
                    # the world's GameStart may reach us after an eager observer's offer
                    while self.brain is not None and self.game < offer.game:
                        left = deadline - time.monotonic()
                        if left <= 0 or not self.started.wait(left):
                            break
                    brain = self._brain()
                    if offer.game != self.game:
                        reply = OfferReply(offer.contract_id, False, Reason.INVALID)
                    else:
                        reply = brain.answer_offer(offer)
                out = codec.encode(reply)
            except ProtocolError as err:
                self._bad(query, err)
                return
            query.reply(self._offer_key, out)

    # -- the observer's side of a negotiation ----------------------------------------

    def _deliver(self, offer: Offer) -> OfferReply:
        """Carry one offer to its mentor; no answer in time is a rejection (TIMEOUT)."""
        try:
            key = keys.offer(self.run, offer.mentor)
        except ProtocolError:
            return OfferReply(offer.contract_id, False, Reason.INVALID)
        replies = self.session.get(key, payload=codec.encode(offer), timeout=self.offer_timeout)
        for r in replies:
            if r.ok is None:
                continue
            try:
                reply = codec.decode(r.ok.payload.to_bytes(), OfferReply)
            except ProtocolError:
                self.stats.bad_messages += 1
                continue
            if reply.contract_id == offer.contract_id:
                return reply
        self.stats.offer_timeouts += 1
        return OfferReply(offer.contract_id, False, Reason.TIMEOUT)
