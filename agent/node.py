"""The Zenoh shell around one agent's protocol endpoint: it only moves bytes.

It declares the agent's ``control`` queryable, subscribes to the world's states,
publishes the agent's actions, holds its liveliness token, and joins the world by a
query on its own join key; everything the bytes mean is the endpoint's business
(``agent.endpoint``). A peer's bad bytes get an error reply or a counted drop, never a
crash. Brain calls are serialised by one lock per agent (the queryable and the
subscriber run on their own threads). :meth:`AgentNode.serve` is :meth:`~AgentNode.open`,
:meth:`~AgentNode.join`, :meth:`~AgentNode.poll` until stopped and
:meth:`~AgentNode.close`: an agent host (``agent.host``) runs the same pieces for each
agent it serves.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Callable
from typing import Any, Final

import zenoh

from agent.endpoint import AgentEndpoint
from protocol import codec, keys
from protocol.errors import SEAT_TAKEN, ProtocolError
from protocol.messages import StepRequest
from protocol.zconfig import query_payload

log = logging.getLogger("ail.agent")

POLL_S: Final = 0.05  # the main thread wakes this often, so SIGTERM is never slept through
JOIN_RETRY_S: Final = 0.1
JOIN_QUERY_S: Final = 2.0
SEATED_POLL_S: Final = 0.05  # a control request waiting for our seat looks at stop this often
#: how long a held seat may stay held: the world frees the seat of a process it saw go
#: (at once for a killed one, after the lease for a stopped one), so a restarted agent
#: whose join races that is refused a little while before it is seated
SEAT_GRACE_S: Final = 15.0
#: how long the world's token may be gone before the agent believes the world is: a
#: link closed by a lease (this process was paused) comes back at once, a dead world not
WORLD_GRACE_S: Final = 3.0


class JoinRefusedError(RuntimeError):
    """The world answered the join with a refusal (or another error); ``seatless``: the
    run has no seat this process can take for the name (none of that name, or of another
    kind), which no retry and no restart changes; ``held``: another process held the
    seat for all of ``SEAT_GRACE_S``."""

    def __init__(self, message: str, *, seatless: bool = False, held: bool = False) -> None:
        super().__init__(message)
        self.seatless, self.held = seatless, held


class AgentNode:
    """Serves one agent of a run until Shutdown, SIGTERM/SIGINT, or the world's death."""

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        endpoint: AgentEndpoint,
        *,
        stop: threading.Event | None = None,
    ) -> None:
        self.session = session
        self.run = keys.check_name("run", run)
        self.endpoint = endpoint
        self.name = keys.check_name("agent", endpoint.name)
        self.stop = stop if stop is not None else threading.Event()  # set: serve() returns
        self.world_gone = threading.Event()
        #: the agent's own brain raised (a bug, not a peer's bad bytes): the agent stops,
        #: and its process exits 1, so the world sees it go and the run says degraded
        self.failure: Exception | None = None
        #: set once the agent holds its seat and has read its secret: a control request
        #: waits for it (the world's first request can overtake our reading of Joined,
        #: which arrives on another thread), for at most JOIN_QUERY_S
        self.seated = threading.Event()
        self.lock = threading.Lock()
        self._world_lost_at: float | None = None  # when its token went, until it returns
        self._world_back = threading.Event()
        self._entities: list[Any] = []
        self._presence: list[Any] = []  # the control queryable and the token, once declared
        self._asked_behind: tuple[str, int] | None = None  # the last (run, game) rejoined at
        self._control_key = keys.agent_control(self.run, self.name)

    # -- lifecycle -----------------------------------------------------------------

    def serve(self, *, join_timeout: float) -> None:
        """Declare everything, join, and serve until stopped."""
        self.open()
        try:
            self.join(join_timeout)
            while not self.stop.wait(POLL_S):
                self.poll()
        finally:
            self.close()

    # :meth:`serve` in pieces, for a process that serves several agents (``agent.host``)

    def open(self, *, states: bool = True) -> None:
        """Declare the agent's entities; without ``states``, no subscriber of its own to
        the world's states: its host hands it each decoded step (:meth:`on_step`)."""
        s = self.session
        self._act = s.declare_publisher(
            keys.act(self.run, self.name),
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._entities = [self._act]
        if states:
            self._entities.append(s.declare_subscriber(keys.states(self.run), self._on_states))
        self._entities.append(  # history: a token declared before us is seen too
            s.liveliness().declare_subscriber(
                keys.alive_role(self.run, "world"), self._on_world, history=True
            )
        )
        self._present()

    def _present(self) -> None:
        """Declare the control queryable, then the token (seeing it means the queryable is
        routable): what a join needs up before it is asked (docs/PROTOCOL.md §2)."""
        s = self.session
        self._presence = [
            s.declare_queryable(self._control_key, self._on_control),
            s.liveliness().declare_token(keys.alive(self.run, str(self.endpoint.kind), self.name)),
        ]
        self._entities += self._presence

    def _withdraw(self) -> None:
        """Undeclare the token and the control queryable while our seat is held by another
        process: Zenoh merges the tokens of one key where they meet, so ours could hide
        that holder's end (a review saw a restarted agent refused for all SEAT_GRACE_S
        after its holder was killed while a duplicate waited), and the world's requests
        to the holder would reach our queryable too."""
        for e in reversed(self._presence):
            self._entities.remove(e)
            try:
                e.undeclare()
            except RuntimeError as err:  # its callback is running: it goes with the session
                log.debug("agent %s: left to the session's close: %s", self.name, err)
        self._presence = []

    def join(self, timeout: float) -> None:
        """Take the agent's seat (see :meth:`_join`); returns at once once stopped."""
        self._join(timeout)

    def poll(self) -> None:
        """One look at the world's presence: rejoin it, or end as ``world_gone``; and at
        the world's steps: ones of a game we were never started on mean the world may
        have freed our seat without our seeing its token go (a pause of 15 s: the link
        came back before the token's end reached us), so the seat is asked for again
        (once per such game: a seat still ours stays ours)."""
        self._watch_world()
        behind = self.endpoint.behind
        if behind is not None and behind != self._asked_behind and self.seated.is_set():
            self._asked_behind = behind
            log.warning("agent %s: the world plays %s game %d without us: joining again",
                        self.name, *behind)  # fmt: skip
            self._join(JOIN_QUERY_S + SEAT_GRACE_S, rejoin=True)

    def close(self) -> None:
        """Undeclare everything, the world's watch and the token first. An entity whose
        callback is running on another thread right now cannot be undeclared (zenoh-python
        raises ``RuntimeError: Already borrowed``): it goes when the session closes."""
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except RuntimeError as err:
                log.debug("agent %s: left to the session's close: %s", self.name, err)
        self._entities.clear()

    def _on_world(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.DELETE:
            self._world_back.set()
            return
        if self.endpoint.shut_down:
            self.stop.set()
            return
        self._world_back.clear()
        if self._world_lost_at is None:
            log.warning("agent %s: the world's token went without a Shutdown", self.name)
            self._world_lost_at = time.monotonic()

    def _watch_world(self) -> None:
        """After the world's token went: rejoin when it is back (our link was closed, by
        a lease that ran out while this process was paused, and the world may have freed
        our seat), or end as ``world_gone`` when it stays away for ``WORLD_GRACE_S``."""
        lost = self._world_lost_at
        if lost is None:
            return
        if self._world_back.is_set():
            self._world_lost_at = None
            log.warning("agent %s: the world is back: joining again", self.name)
            self._join(JOIN_QUERY_S + SEAT_GRACE_S, rejoin=True)
        elif time.monotonic() - lost > WORLD_GRACE_S:
            log.warning("agent %s: the world went away without a Shutdown", self.name)
            self.world_gone.set()
            self.stop.set()

    def _join(self, timeout: float, *, rejoin: bool = False) -> None:
        """Ask the world for our seat; retried until a world answers (it may start later)
        and, for ``SEAT_GRACE_S``, while the world says the seat is taken (it may not
        have seen the seat's last holder go yet). When rejoining, a held seat is ours."""
        key = keys.join(self.run, self.name)
        payload = self.endpoint.join_request()
        if rejoin:
            self.seated.clear()
        deadline = time.monotonic() + timeout
        taken_since: float | None = None
        while not self.stop.is_set():
            if not self._presence:  # withdrawn while the seat was taken: up again to ask
                self._present()
            for reply in self.session.get(key, payload=payload, timeout=JOIN_QUERY_S):
                ok = reply.ok
                if ok is not None:
                    with self.lock:
                        self.endpoint.joined(ok.payload.to_bytes())
                    self.seated.set()
                    return
                err = reply.err
                assert err is not None  # a reply is either ok or err
                why = codec.decode_error(err.payload.to_bytes())
                if why.code == "transport":  # Zenoh's own Timeout: no world yet, try again
                    continue
                if why.code == "refused" and why.message == SEAT_TAKEN:
                    if rejoin:
                        self.seated.set()
                        return  # the world never saw us go: we still hold the seat
                    if taken_since is None:
                        taken_since = time.monotonic()
                        log.warning("agent %s: the seat is taken; asking again for up to "
                                    "%g s", self.name, SEAT_GRACE_S)  # fmt: skip
                    self._withdraw()  # until the next try: the holder's end must show
                    if time.monotonic() - taken_since < SEAT_GRACE_S:
                        continue
                raise JoinRefusedError(  # refused, but not for a held seat: no seat here
                    f"the world refused agent {self.name!r}: {why.code}: {why.message}",
                    seatless=why.code == "refused" and why.message != SEAT_TAKEN,
                    held=why.code == "refused" and why.message == SEAT_TAKEN,
                )
            lost = self._world_lost_at
            if (
                taken_since is not None
                and lost is not None
                and not self._world_back.is_set()
                and time.monotonic() - lost > WORLD_GRACE_S
            ):  # the world that said the seat is taken went away: nothing to wait for
                raise JoinRefusedError(f"the world refused agent {self.name!r} (the seat "
                                       "was taken) and then went away", held=True)  # fmt: skip
            if time.monotonic() > deadline:
                if taken_since is not None:
                    raise JoinRefusedError(f"the world refused agent {self.name!r}: the seat "
                                           "stayed taken (another process holds it)",
                                           held=True)  # fmt: skip
                raise TimeoutError(
                    f"no world answered the join of {self.name!r} on run {self.run!r} (is the "
                    "world up, on this run and endpoint? under access control, a --config "
                    "whose login is not this agent's is dropped without a word)"
                )
            self.stop.wait(JOIN_RETRY_S)

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stop.set())

    # -- the world's messages --------------------------------------------------------

    def handle(self, data: bytes) -> tuple[bool, bytes]:
        """One control request: ``(True, reply)``, or ``(False, error reply)`` for a bad
        one (the bytes a ``reply_err`` carries). Its caller ends the agent, after the
        reply is sent, if it was the Shutdown (:meth:`done`)."""
        # a request right behind our Joined: read it first; but a process whose join
        # failed (or that is stopping) answers at once: in peer mode the holder's requests
        # reach it too, and a queue of them, each waiting, would keep it from exiting
        deadline = time.monotonic() + JOIN_QUERY_S
        while not (self.seated.is_set() or self.stop.is_set()) and time.monotonic() < deadline:
            self.seated.wait(SEATED_POLL_S)
        try:
            with self.lock:
                return True, self.endpoint.control(data)
        except ProtocolError as err:
            log.warning("agent %s: bad control request: %s", self.name, err)
            return False, codec.encode_error(err)
        except Exception as err:  # its own brain's bug (not a peer's): it ends the agent
            self._fail(err)
            return False, codec.encode_error(err, "internal")

    def _fail(self, err: Exception) -> None:
        """The brain raised: the error logged with its traceback, the agent stopped."""
        log.error("agent %s: its brain raised; the agent stops", self.name, exc_info=err)
        if self.failure is None:
            self.failure = err
        self.stop.set()

    def done(self) -> None:
        """After a reply: the agent stops once it has answered its Shutdown."""
        if self.endpoint.shut_down:
            self.stop.set()

    def _on_control(self, query: zenoh.Query) -> None:
        with query:
            ok, out = self.handle(query_payload(query))
            if ok:
                query.reply(self._control_key, out)
            else:
                query.reply_err(out)
        self.done()

    def _on_states(self, sample: zenoh.Sample) -> None:
        self._act_on(self.endpoint.states, sample.payload.to_bytes())

    def on_step(self, msg: StepRequest) -> None:
        """A StepRequest its host decoded: the agent's Action, if it acts, is published."""
        self._act_on(self.endpoint.step, msg)

    def _act_on(self, answer: Callable[[Any], bytes | None], step: Any) -> None:
        """The endpoint's answer to one step (its bytes, or decoded), published if any."""
        try:
            with self.lock:
                out = answer(step)
        except ProtocolError as err:
            log.debug("agent %s: dropped states: %s", self.name, err)
            return
        except Exception as err:  # its own brain's bug (not a peer's): it ends the agent
            self._fail(err)
            return
        if out is not None:
            self._act.put(out)
