"""The Zenoh shell around one agent's protocol endpoint: it only moves bytes.

It declares the agent's ``control`` queryable, subscribes to the world's states,
publishes the agent's actions, holds its liveliness token, and joins the world by a
query on its own join key; everything the bytes mean is the endpoint's business
(``agent.endpoint``). A peer's bad bytes get an error reply or a counted drop, never a
crash. Brain calls are serialised by one lock (the queryable and the subscriber run on
their own threads).
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from typing import Any, Final

import zenoh

from agent.endpoint import AgentEndpoint
from protocol import codec, keys
from protocol.errors import ProtocolError
from protocol.zconfig import query_payload

log = logging.getLogger("ail.agent")

POLL_S: Final = 0.05  # the main thread wakes this often, so SIGTERM is never slept through
JOIN_RETRY_S: Final = 0.1
JOIN_QUERY_S: Final = 2.0


class JoinRefusedError(RuntimeError):
    """The world answered the join with a refusal (or another error)."""


class AgentNode:
    """Serves one agent of a run until Shutdown, SIGTERM/SIGINT, or the world's death."""

    def __init__(self, session: zenoh.Session, run: str, endpoint: AgentEndpoint) -> None:
        self.session = session
        self.run = keys.check_name("run", run)
        self.endpoint = endpoint
        self.name = keys.check_name("agent", endpoint.name)
        self.stop = threading.Event()
        self.world_gone = threading.Event()
        self.lock = threading.Lock()
        self._entities: list[Any] = []
        self._control_key = keys.agent_control(self.run, self.name)

    # -- lifecycle -----------------------------------------------------------------

    def serve(self, *, join_timeout: float) -> None:
        """Declare everything, join, and serve until stopped."""
        s = self.session
        self._act = s.declare_publisher(
            keys.act(self.run, self.name),
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._entities = [
            s.declare_queryable(self._control_key, self._on_control),
            s.declare_subscriber(keys.states(self.run), self._on_states),
            self._act,
        ]
        # the token after the queryable and subscriber: seeing it means they are routable
        self._entities.append(
            s.liveliness().declare_token(keys.alive(self.run, str(self.endpoint.kind), self.name))
        )
        self._entities.append(
            s.liveliness().declare_subscriber(keys.alive_role(self.run, "world"), self._on_world)
        )
        try:
            self._join(join_timeout)
            while not self.stop.wait(POLL_S):
                pass
        finally:
            for e in reversed(self._entities):
                e.undeclare()
            self._entities.clear()

    def _on_world(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            if not self.endpoint.shut_down:
                log.warning("agent %s: the world went away without a Shutdown", self.name)
            self.world_gone.set()
            self.stop.set()

    def _join(self, timeout: float) -> None:
        """Ask the world for our seat; retried until a world answers (it may start later)."""
        key = keys.join(self.run, self.name)
        payload = self.endpoint.join_request()
        deadline = time.monotonic() + timeout
        while not self.stop.is_set():
            for reply in self.session.get(key, payload=payload, timeout=JOIN_QUERY_S):
                ok = reply.ok
                if ok is not None:
                    self.endpoint.joined(ok.payload.to_bytes())
                    return
                err = reply.err
                assert err is not None  # a reply is either ok or err
                why = codec.decode_error(err.payload.to_bytes())
                if why.code != "transport":  # Zenoh's own Timeout: no world yet, try again
                    raise JoinRefusedError(
                        f"the world refused agent {self.name!r}: {why.code}: {why.message}"
                    )
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"no world answered the join of {self.name!r} on run {self.run!r}"
                )
            self.stop.wait(JOIN_RETRY_S)

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stop.set())

    # -- the world's messages --------------------------------------------------------

    def _on_control(self, query: zenoh.Query) -> None:
        with query:
            try:
                with self.lock:
                    out = self.endpoint.control(query_payload(query))
            except ProtocolError as err:
                log.warning("agent %s: bad request on %s: %s", self.name, query.key_expr, err)
                query.reply_err(codec.encode_error(err))
                return
            query.reply(self._control_key, out)
        if self.endpoint.shut_down:
            self.stop.set()

    def _on_states(self, sample: zenoh.Sample) -> None:
        try:
            with self.lock:
                out = self.endpoint.states(sample.payload.to_bytes())
        except ProtocolError as err:
            log.debug("agent %s: dropped states: %s", self.name, err)
            return
        if out is not None:
            self._act.put(out)
