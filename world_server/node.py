"""The world over Zenoh: the same game loop and the same checks, with agents in other processes.

:class:`ZenohHub` is the world's :class:`~world_server.wire.WireHub` on Zenoh: control
queries to ``agent/<name>/control`` (one per agent, concurrently: a query names exactly
the agent it is for, so that access control can pass it to that agent alone), every
step's StepRequest published on ``world/states`` (reliable, blocking congestion
control: an agent that keeps up gets every one; a monitor that cannot keep up may miss
some, the world never waits for it), actions collected from
``agent/*/act`` by a subscriber until every active agent has answered or the step's
deadline passes. An agent host's agents (those whose joins named one batch key, §8.11)
get one query for all of them on that key instead of one each: the same bytes, the same
checks of each answer, one Zenoh query's cost. Replies come through FIFO channels and are
checked as they come; a query is cancelled (``zenoh.CancellationToken``) once every agent
it is for has answered, or is gone, and when Zenoh has not ended it past its deadline.
:class:`WorldNode` owns the session side of the world process: the join queryables, the
liveliness token and the record of who joined and who left.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import zenoh

from protocol import codec, keys
from protocol.errors import LocalProtocolError, ProtocolError, RemoteProtocolError
from protocol.messages import (
    Answers,
    Batch,
    BatchItem,
    BatchReply,
    GameEnd,
    GameStart,
    Kind,
    Message,
    Offer,
    OfferReply,
    Proposals,
    RunStart,
    StepRequest,
    WorldEvent,
)
from protocol.zconfig import query_payload
from world_server.wire import Deadlines, HubStats, Inbox, RefusedError, Seating, WireHub

log = logging.getLogger("ail.world")
DEADLINES = Deadlines()
FLOOR_S = 1.0  # a control query's shortest deadline, once the game's budget is spent
QUERY_MARGIN_S = 5.0  # past a query's own timeout, how long Zenoh is given to end it
WATCHDOG_POLL_S = 1.0  # how often the queries past that are looked for (and cancelled)
LATE_GRACE_S = 0.05  # past a step's deadline, how long actions already sent are awaited
REJOIN_GRACE_S = 15.0  # once one agent is back, how long the world waits for the rest


def plan_queries(
    requests: Mapping[str, bytes], batch: Mapping[str, str], budget: int = codec.BATCH_BUDGET
) -> list[tuple[str, tuple[str, ...]]]:
    """The queries for one phase's ``requests``: ``(lead, agents)`` for one Batch on
    ``lead``'s batch key, ``("", (agent,))`` for an agent's own control query.

    Agents are batched when their joins named the same lead (``batch``: agent → lead)
    and the lead's own join named itself (an agent that names another's key only sends
    its own requests there), in groups of at least two whose requests fit ``budget``
    (docs/PROTOCOL.md §8.11); the requests' order is kept within each group."""
    out: list[tuple[str, tuple[str, ...]]] = []
    by_lead: dict[str, list[str]] = {}
    for agent, data in requests.items():
        lead = batch.get(agent, "")
        if not lead or batch.get(lead) != lead or len(data) + codec.ITEM_FRAMING > budget:
            out.append(("", (agent,)))
        else:
            by_lead.setdefault(lead, []).append(agent)
    for lead, agents in by_lead.items():
        sizes = [len(requests[a]) for a in agents]
        if sum(sizes) + len(sizes) * codec.ITEM_FRAMING <= budget:  # the usual case: one
            out.append((lead, tuple(agents)) if len(agents) > 1 else ("", (agents[0],)))
            continue
        for run in codec.fit_batches(sizes, budget):
            names = tuple(agents[i] for i in run)
            out.append((lead, names) if len(names) > 1 else ("", names))
    return out


MAX_REPLIES_PER_AGENT = 8  # kept of one query's replies, per agent it is for (and 8 more)
MAX_REPLY_BYTES = codec.MAX_MESSAGE_BYTES + codec.DEFAULT_LIMIT  # a BatchReply's limit
"""Of one query's replies' payloads, kept per agent it is for (and one more): what its
agents' answers can legitimately total (a host packs its items into as few replies as
fit a message's limit)."""


class _Replies:
    """One control query's replies, taken on Zenoh's thread without ever blocking it.

    A bounded channel blocks the thread that delivers into it once full, and that
    thread delivers every other query's replies too: one agent answering its own query
    a thousand times, while the world read an earlier query's channel, stalled the
    world for ever (attacker review, session 13). Here at most ``cap`` replies are kept
    (a host's batch may come in several), and at most ``max_bytes`` of their payloads
    (each up to a message's limit: 39 replies of 8 MB a query held the world at 724 MB,
    attacker review, session 15), each reduced at once to what the world reads (ok or
    error, key, payload); the rest are dropped and counted (``replies_dropped``).
    Iterating yields the kept ones as they come, until Zenoh ends the query (its drop)
    or ``deadline`` passes, whichever is first.
    """

    def __init__(self, cap: int, deadline: float, max_bytes: int) -> None:
        self._cv = threading.Condition()
        self._items: deque[tuple[bool, str, bytes]] = deque()
        self._cap, self._deadline = cap, deadline
        self._kept = 0
        self._bytes_left = max_bytes
        self.dropped = 0
        self.ended = False

    def handler(self) -> zenoh.handlers.Callback[zenoh.Reply]:
        return zenoh.handlers.Callback(self._put, self._end, indirect=False)

    def _put(self, r: zenoh.Reply) -> None:  # Zenoh's thread: a few µs, never a wait
        if self._kept >= self._cap:  # no lock: a flood costs none; two delivering threads
            # (replies over two links) may miscount by one, and the cap is only a bound
            self.dropped += 1
            return
        self._kept += 1
        ok = r.ok  # each access builds a new wrapper: read it once
        if ok is not None:
            item = (True, str(ok.key_expr), ok.payload.to_bytes())
        elif (err := r.err) is not None:
            item = (False, "", err.payload.to_bytes())
        else:
            return
        self._bytes_left -= len(item[2])
        if self._bytes_left < 0:  # past the query's byte budget: dropped like the count's
            self.dropped += 1
            return
        with self._cv:
            self._items.append(item)
            self._cv.notify()

    def _end(self) -> None:
        with self._cv:
            self.ended = True
            self._cv.notify()

    def __iter__(self) -> Iterator[tuple[bool, str, bytes]]:
        deadline = self._deadline
        while True:
            with self._cv:
                while not self._items and not self.ended:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        if deadline > self._deadline:
                            return
                        deadline = time.monotonic() + LATE_GRACE_S  # once: replies on their way
                        continue
                    self._cv.wait(left)
                if not self._items:
                    return
                item = self._items.popleft()
            yield item


class _Watchdog:
    """Cancels the control queries of a phase that Zenoh has not ended by their deadline
    (counted ``query_not_ended`` by the waiting side): a daemon thread, started with the
    first phase, that looks once a second (a deadline is a phase's timeout plus
    QUERY_MARGIN_S, so a second late is within its margin)."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._watched: dict[int, tuple[float, list[zenoh.CancellationToken]]] = {}
        self._next = 0
        self._thread: threading.Thread | None = None
        self._stopped = False

    def watch(self, deadline: float, tokens: list[zenoh.CancellationToken]) -> int:
        with self._cv:
            self._next += 1
            self._watched[self._next] = (deadline, tokens)
            if self._thread is None and not self._stopped:
                self._thread = threading.Thread(target=self._run, name="ail-query-watchdog",
                                                daemon=True)  # fmt: skip
                self._thread.start()
            return self._next

    def unwatch(self, key: int) -> None:
        with self._cv:
            self._watched.pop(key, None)

    def stop(self) -> None:
        with self._cv:
            self._stopped = True
            self._cv.notify_all()
            thread = self._thread
        if thread is not None:
            thread.join(WATCHDOG_POLL_S * 5)

    def _run(self) -> None:
        while True:
            with self._cv:
                if self._stopped:
                    return
                self._cv.wait(WATCHDOG_POLL_S)
                now = time.monotonic()
                due = [k for k, (deadline, _) in self._watched.items() if deadline <= now]
                expired = [tok for k in due for tok in self._watched.pop(k)[1]]
            for tok in expired:
                tok.cancel()  # type: ignore[no-untyped-call]  # zenoh stub lacks a hint


class ZenohHub(WireHub):
    """The world's agents, reached over Zenoh."""

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        agents: Sequence[str],
        seating: Seating,
        *,
        deadlines: Deadlines = DEADLINES,
        stats: HubStats | None = None,
        stop_on_loss: bool = False,
        rejoin: Callable[[float, int | None], None] | None = None,
    ) -> None:
        super().__init__(agents, seating, stats, stop_on_loss=stop_on_loss)
        self.session = session
        self.run = run
        self.deadlines = deadlines
        #: waits until every seat is taken, or raises TimeoutError (``WorldNode.wait_for_agents``)
        self._rejoin = rejoin
        self._control_keys = {a: keys.agent_control(run, a) for a in self.agents}
        self._control_of = {k: a for a, k in self._control_keys.items()}
        self._act_of = {keys.act(run, a): a for a in self.agents}
        self._states = session.declare_publisher(
            keys.states(run),
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._game = session.declare_publisher(keys.game(run))
        self._events = session.declare_publisher(keys.events(run))
        # the step in flight: who must still answer, and what they answered
        self._lock = threading.Lock()
        self._current: StepRequest | None = None
        self._absent: set[str] = set()  # agents whose liveliness token is gone
        self._waiting: set[str] = set()
        self._actions: dict[str, int] = {}
        self._complete = threading.Event()
        # the control queries in flight: each one's cancellation token and its agents;
        # a query is cancelled once every agent it is for is gone (presence)
        self._inflight: list[tuple[zenoh.CancellationToken, frozenset[str]]] = []
        self._watchdog = _Watchdog()
        self._slow: set[str] = set()  # missed a step deadline: not waited for in this game
        # each agent's time to answer this game's steps, summed: past the game's budget it
        # is not waited for again this game (an agent answering each step just before its
        # deadline would otherwise stretch a game to max_steps deadlines)
        self._took: dict[str, float] = {}
        self._put_at = 0.0  # when this step's states went out
        self._game_ends: float | None = None  # when this game's control budget is spent
        self._acts = session.declare_subscriber(keys.act_all(run), self._on_action)

    # -- the step --------------------------------------------------------------------

    def _on_action(self, sample: zenoh.Sample) -> None:
        agent = self._act_of.get(str(sample.key_expr))
        if agent is None:
            self.stats.count("foreign_action_key")
            return
        msg = self._current  # read once: the step this action should belong to
        if msg is None or agent not in self._waiting:
            self.stats.count("late_Action", agent=agent)
            return
        action = self.action_of(agent, sample.payload.to_bytes(), msg)
        if action is None:
            return
        with self._lock:
            if self._current is msg and agent in self._waiting:
                self._waiting.discard(agent)
                self._actions[agent] = action
                took = max(0.0, time.monotonic() - self._put_at)  # 0 while the put lasts
                self._took[agent] = self._took.get(agent, 0.0) + took
                if not self._waiting:
                    self._complete.set()

    def presence(self, agent: str, present: bool) -> None:
        """An agent's token came or went: a step or a control query never waits for an
        agent that is gone, whose seat is free for its return (``WireHub.agent_left``).
        A loss seen again before the agent's token is back is the same loss (Zenoh may
        report a token's end twice, zenoh#1438): one departure."""
        with self._lock:
            if present:
                self._absent.discard(agent)
                return
            if agent in self._absent:
                return
            self._absent.add(agent)
            if agent in self._waiting:
                self._waiting.discard(agent)
                if not self._waiting:
                    self._complete.set()
            gone = [tok for tok, agents in self._inflight
                    if agent in agents and agents <= self._absent]  # fmt: skip
        for tok in gone:  # a query to a process that died may otherwise hang to its timeout
            tok.cancel()  # type: ignore[no-untyped-call]  # zenoh's stub lacks a hint
        self.agent_left(agent)

    def _step(self, data: bytes, msg: StepRequest) -> dict[str, int]:
        with self._lock:
            self._current, self._actions = msg, {}
            self._waiting = set(msg.active) - self._absent - self._absentees() - self._slow
            self._complete.clear()
            if not self._waiting:
                self._complete.set()
            self._put_at = math.inf  # until the put returns: a put blocked by a frozen
            # subscriber (congestion control BLOCK) is not the agents' time (attacker review)
        self._states.put(data)
        self._put_at = time.monotonic()  # one store: the callback reads inf or this
        if not self._complete.wait(self.deadlines.step):
            # the deadline passed: once more, briefly, for actions already on their way
            # (a world stopped and continued — SIGSTOP, a VM paused — wakes past every
            # deadline while the callbacks that deliver them wake too: the agents it
            # would rule slow did nothing wrong; reliability review, session 13)
            self._complete.wait(LATE_GRACE_S)
        with self._lock:
            self._current = None
            spent = {a for a, took in self._took.items() if took > self.deadlines.game}
            # an agent this late is not waited for again this game, nor one whose
            # answers took the game's whole budget
            for agent in sorted(self._waiting | (spent - self._slow)):
                self.stats.count("slow_agent", agent=agent)
            self._slow |= self._waiting | spent
            return dict(self._actions)

    # -- control queries -----------------------------------------------------------

    def _control_reply(self, r: tuple[bool, str, bytes], agent: str, inbox: Inbox[Any]) -> None:
        """One reply (ok, key, payload) to a query to ``agent`` alone, into ``inbox``: its
        refusal, or a payload that came on its control key (one on another key is dropped,
        counted)."""
        ok, where, payload = r
        if not ok:
            inbox.add(agent, codec.decode_error(payload))
            return
        if self._control_of.get(where) != agent:
            self.stats.count("foreign_reply_key")
            return
        inbox.add(agent, payload)

    def _ask(self, requests: Mapping[str, bytes], inbox: Inbox[Any]) -> None:
        # every query is under way before the first answer is awaited; ALL: were another
        # process serving the key too (peer mode), the agent's own answer still comes.
        # Each query's replies are taken by a callback that never blocks Zenoh's thread
        # (_Replies: a bounded channel, ~70-100 µs a query faster, let one agent's reply
        # flood stall every link), each checked as it comes; the wait for a query ends
        # once every agent it is for has its authentic answer (then it is cancelled: in
        # peer mode another process on the key may never finish it), when Zenoh ends it,
        # when every agent it is for is gone (presence cancels it), or, whatever Zenoh
        # does, QUERY_MARGIN_S past its timeout (the watchdog cancels it, and the wait
        # for its replies ends there too)
        queries = plan_queries(requests, dict(self.seating.batch))  # a copy: joins change it
        timeout = self._timeout()
        deadline = time.monotonic() + timeout + QUERY_MARGIN_S
        inflight: list[tuple[zenoh.CancellationToken, frozenset[str]]] = []
        # per query: its token, its key, its replies
        handles: list[tuple[zenoh.CancellationToken, str, _Replies | tuple[()]]] = []
        for lead, agents in queries:
            tok, members = zenoh.CancellationToken(), frozenset(agents)
            with self._lock:
                gone = members <= self._absent
                if not gone:
                    self._inflight.append((tok, members))
            if gone:  # nobody to ask: no replies (its answers are missing)
                handles.append((tok, "", ()))
                continue
            inflight.append((tok, members))
            if lead:
                items = tuple(BatchItem(a, requests[a]) for a in agents)
                self.stats.count("batch_queries")
                selector, data = keys.batch(self.run, lead), codec.encode(Batch(items))
            else:
                selector, data = self._control_keys[agents[0]], requests[agents[0]]
            replies = _Replies(MAX_REPLIES_PER_AGENT * (len(agents) + 1), deadline,
                               max_bytes=(len(agents) + 1) * MAX_REPLY_BYTES)  # fmt: skip
            try:
                self.session.get(
                    selector, replies.handler(), payload=data, target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout,
                    cancellation_token=tok,
                )  # fmt: skip
                handles.append((tok, selector, replies))
            except zenoh.ZError as err:  # cancelled already: its agents went meanwhile
                self._unless_gone(members, deadline, err)
                handles.append((tok, selector, ()))
        watch = self._watchdog.watch(deadline, [tok for tok, _ in inflight])
        try:
            for (lead, agents), (tok, selector, handle) in zip(queries, handles, strict=True):
                try:
                    for reply in handle:
                        if lead:
                            self._batch_reply(reply, selector, agents, inbox)
                        else:
                            self._control_reply(reply, agents[0], inbox)
                        if inbox.answered(agents):  # no need to wait for the query's end
                            tok.cancel()  # type: ignore[no-untyped-call]  # stub lacks a hint
                            break
                except zenoh.ZError as err:  # cancelled: its agents are gone, or past its deadline
                    self._unless_gone(frozenset(agents), deadline, err)
                if isinstance(handle, _Replies) and handle.dropped:
                    self.stats.count("replies_dropped", handle.dropped)
                if time.monotonic() >= deadline:  # ended by the watchdog
                    with self._lock:
                        left = [a for a in agents if a not in self._absent]
                    self.stats.count("query_not_ended", len(left))
        finally:
            self._watchdog.unwatch(watch)
            with self._lock:
                self._inflight = [q for q in self._inflight if q not in inflight]

    def _unless_gone(self, agents: frozenset[str], deadline: float, err: zenoh.ZError) -> None:
        """A query's Zenoh error, counted (``zenoh_error``) and logged unless it is the
        cancellation of a query whose agents are all gone or whose deadline passed."""
        with self._lock:
            gone = agents <= self._absent
        if not gone and time.monotonic() < deadline:
            self.stats.count("zenoh_error")
            log.warning("a query to %s failed: %s", ", ".join(sorted(agents)), err)

    def _batch_reply(
        self, r: tuple[bool, str, bytes], key: str, agents: tuple[str, ...], inbox: Inbox[Any]
    ) -> None:
        """One reply to a Batch (ok, key, payload), into ``inbox``: each item as if it had
        come on its agent's own control key (an error reply of the whole query, as for each
        of them); an item for an agent not asked, or a reply on another key, is dropped
        and counted."""
        ok, where, payload = r
        if not ok:
            why = codec.decode_error(payload)
            for agent in agents:
                inbox.add(agent, why)
            return
        if where != key:
            self.stats.count("foreign_reply_key")
            return
        try:
            msg = codec.decode(payload, BatchReply)
        except ProtocolError:
            self.stats.bad_replies += 1
            self.stats.count("bad_BatchReply")
            return
        for item in msg.items:
            if item.agent not in agents:
                self.stats.count("foreign_batch_item")
                continue
            inbox.add(item.agent, codec.decode_error(item.data) if item.error else item.data)

    # -- the game's budget (Deadlines.game) -------------------------------------------

    def _timeout(self) -> float:
        """A control query's deadline: a phase, but never past the game's budget (and
        at least ``FLOOR_S``, so that a game can still end and settle once it is spent)."""
        phase = self.deadlines.phase
        if self._game_ends is None:
            return phase
        return min(phase, max(FLOOR_S, self._game_ends - time.monotonic()))

    def _spent(self) -> bool:
        if self._game_ends is None or time.monotonic() < self._game_ends:
            return False
        self.stats.count("game_budget_spent")
        return True

    def _await_return(self) -> None:
        """Before a game whose every seat is free: wait, as at the run's start (at most
        ``deadlines.join``), for a first seat to be taken again. With nobody to wait for a
        game costs nothing: the world played the rest of its run in a second, before the
        agents ``ail run`` restarted after a 20 s SIGSTOP of the world were up
        (reliability review, session 13). Once the first is back the others have
        :data:`REJOIN_GRACE_S` more (processes restarted together start together; one
        whose restarts ran out never comes). A run not taken back in time plays on, and
        does not wait again."""
        if self._rejoin is None or self.stop_on_loss or self.seating.secrets:
            return
        log.warning("world: every agent is gone: waiting up to %g s for them to join again",
                    self.deadlines.join)  # fmt: skip
        try:
            self._rejoin(self.deadlines.join, 1)
            self._rejoin(min(REJOIN_GRACE_S, self.deadlines.join), None)
        except TimeoutError as err:
            log.warning("world: %s: the run plays on without them", err)
            if not self.seating.secrets:  # nobody came back: never wait again
                self._rejoin = None

    def game_start(self, msg: GameStart) -> dict[str, tuple[Offer, ...]]:
        self._await_return()
        with self._lock:
            self._game_ends = time.monotonic() + self.deadlines.game
            self._slow, self._took = set(), {}
        return super().game_start(msg)

    def propose(self, msgs: Mapping[str, Proposals]) -> dict[str, tuple[OfferReply, ...]]:
        return {} if self._spent() else super().propose(msgs)  # unanswered: timeout

    def answer(self, msgs: Mapping[str, Answers]) -> dict[str, tuple[Offer, ...]]:
        return {} if self._spent() else super().answer(msgs)  # no more offers: it ends

    def close(self) -> None:
        with self._lock:
            self._game_ends = None
        super().close()

    def _announce(self, msg: Message) -> None:
        """For monitors only: one the codec refuses (our bug) is counted, not sent."""
        try:
            if isinstance(msg, WorldEvent):
                self._events.put(codec.encode(msg))
            elif isinstance(msg, RunStart | GameStart | GameEnd):
                self._game.put(codec.encode(msg))
        except LocalProtocolError:
            self.stats.count(f"unsent_{type(msg).__name__}")

    def undeclare(self) -> None:
        self._watchdog.stop()
        for e in (self._acts, self._states, self._game, self._events):
            e.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub lacks a hint


class WorldNode:
    """The world process's session: the join queryables, its token, who is present."""

    def __init__(self, session: zenoh.Session, run: str, seats: Mapping[str, Kind]) -> None:
        self.session = session
        self.run = keys.check_name("run", run)
        self.seating = Seating(seats)
        self.bad_joins = 0
        self.closing = False  # set once Shutdown is sent: departures are then expected
        self.hub: ZenohHub | None = None  # told who comes and goes (it must not wait for them)
        self._cv = threading.Condition()
        self._tokens: dict[str, set[str]] = {}  # agent name -> roles of its tokens up now
        self._entities: list[Any] = [
            session.declare_queryable(keys.join_all(self.run), self._on_join),
            session.liveliness().declare_subscriber(keys.alive_all(self.run), self._on_alive),
        ]
        # the token last: seeing it means the join queryables are routable
        self._token = session.liveliness().declare_token(keys.alive(self.run, "world", "world"))

    def _on_join(self, query: zenoh.Query) -> None:
        with query:
            try:
                _run, agent = keys.parse_join(str(query.key_expr))
                with self._cv:
                    reply = self.seating.join(agent, query_payload(query))
                    back = self.seating.roles[agent] in self._tokens.get(agent, ())
                    self._cv.notify_all()
                if back and self.hub is not None:  # its token came before its join
                    self.hub.presence(agent, True)
            except RefusedError as err:
                self.bad_joins += 1
                query.reply_err(codec.encode_error(err, "refused"))
                return
            except ProtocolError as err:
                self.bad_joins += 1
                query.reply_err(codec.encode_error(err))
                return
            query.reply(keys.join(self.run, agent), reply)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            _run, role, agent = keys.parse_alive(str(sample.key_expr))
        except RemoteProtocolError:
            return
        if role == "world" or agent not in self.seating.seats or self.closing:
            return
        present = sample.kind != zenoh.SampleKind.DELETE
        with self._cv:  # only the token of the seat's holder says it came or went: one of
            up = self._tokens.setdefault(agent, set())  # another role with its name (a
            (up.add if present else up.discard)(role)  # refused process's) says nothing
            if self.seating.roles.get(agent) != role:
                return
            if not present and self.hub is None:  # before the run: its seat is free again
                self.seating.leave(agent)
        if self.hub is not None:
            self.hub.presence(agent, present)
        if not present:
            log.warning("world: agent %s left the run", agent)

    def attach(self, hub: ZenohHub) -> None:
        """From now on the run's hub is told who comes and goes (it frees their seats)."""
        with self._cv:
            self.hub = hub

    def wait_for_agents(self, timeout: float, at_least: int | None = None) -> None:
        """Block until every seat is taken, or ``at_least`` of them (a ready signal, not a
        sleep); TimeoutError naming the seats still free."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while not (
                self.seating.full if at_least is None else len(self.seating.secrets) >= at_least
            ):
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(self.seating.seats) - set(self.seating.secrets))
                    raise TimeoutError(f"agents {missing} did not join within {timeout:g} s")
                self._cv.wait(left)

    def close(self) -> None:
        """Undeclare everything; the token goes last (agents watch it to know the world)."""
        for e in reversed(self._entities):
            e.undeclare()
        self._entities.clear()
        self._token.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub lacks a hint
