"""Many agents in one process: one Zenoh session, one :class:`~agent.node.AgentNode` each.

A 64-mentor run should not need 64 interpreters (issue 10). An :class:`AgentHost` serves
several agents of one run over one session; each agent keeps everything it would have in
a process of its own: its seat and secret (from its own join), its brain and stats (its
own :class:`~agent.endpoint.AgentEndpoint`), its control queryable, act publisher and
liveliness token, and its own lock, so the world's control queries to two agents do not
wait for each other. Only the world's states are received once: one subscriber decodes
each StepRequest once and hands it to every hosted agent in turn (what each then does is
exactly what its own subscriber would have done, so its stats and actions are the same).
Likewise the world's control requests: a host of two or more agents serves them all on
its first agent's ``agent/<first>/batch`` key and names that key in every join, so the
world asks all of them in one query (a :class:`~protocol.messages.Batch`, §8.11); each
request is handled exactly as on the agent's own control key, which stays served (the
world uses it for an agent it does not batch).

The host ends when every hosted agent got its Shutdown (not at the first), when stopped
(SIGTERM/SIGINT: :attr:`AgentHost.stop`), or when the world is gone (each agent judges
that as a process of its own would, ``agent.node``). Joins are all or nothing: every
agent asks for its seat at once; if any join fails, every agent is closed again (its
seat freed) and :class:`JoinFailedError` names each agent that failed, so a launcher that
restarts the host restarts all of them together. The exceptions are a name the run has
no seat for (a typo, a seat of another kind) and one whose seat another process held for
all of ``SEAT_GRACE_S``: the run may already have started with the others (the world
starts once every seat is taken), so those agents are closed and named in
:attr:`AgentHost.refused` while the host serves the rest (``ail mentor`` then exits 1
at its end).
"""

from __future__ import annotations

import concurrent.futures
import logging
import threading
from collections.abc import Sequence
from typing import Final

import zenoh

from agent.endpoint import AgentEndpoint
from agent.node import POLL_S, AgentNode, JoinRefusedError
from protocol import codec, keys
from protocol.acl import NOT_AGENT_NAMES
from protocol.errors import InvalidValueError, RemoteProtocolError
from protocol.messages import Batch, BatchItem, BatchReply, StepRequest
from protocol.zconfig import query_payload

__all__ = ["MAX_HOSTED", "AgentHost", "JoinFailedError", "hosted_names", "pack_replies"]

log = logging.getLogger("ail.agent")

MAX_HOSTED: Final = 1024  # agents one process may host (a bound on threads and keys)
JOIN_THREADS: Final = 16  # joins in flight at once


class JoinFailedError(RuntimeError):
    """Some hosted agents could not join: ``failures`` maps each to why."""

    def __init__(self, failures: dict[str, Exception]) -> None:
        self.failures = failures
        super().__init__("; ".join(str(e) for e in failures.values()))


def hosted_names(names: Sequence[str], count: int | None = None) -> tuple[str, ...]:
    """The agents a host serves: ``names`` as given, or with ``count`` K and one name P,
    ``P1`` .. ``PK`` (experiments number their agents from 1: ``m1``, ``m2``, ...).

    Every name is checked as a key chunk; duplicates and empty lists are refused."""
    owner = "agent host"
    if not names:
        raise InvalidValueError(owner, "--name", "at least one agent name", "none")
    if count is not None:
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise InvalidValueError(owner, "--count", "a positive integer", count)
        if len(names) != 1:
            raise InvalidValueError(owner, "--count", "exactly one --name (the prefix)",
                                    f"{len(names)} names")  # fmt: skip
        names = [f"{names[0]}{i}" for i in range(1, count + 1)]
    if len(names) > MAX_HOSTED:
        raise InvalidValueError(owner, "--name", f"at most {MAX_HOSTED} agents", len(names))
    out = tuple(keys.check_name("--name", n) for n in names)
    seen: set[str] = set()
    for n in out:
        if n in NOT_AGENT_NAMES:  # no run has such a seat: said now, not after the join timeout
            others = ", ".join(NOT_AGENT_NAMES)
            raise InvalidValueError(owner, "--name", f"a name other than {others}", n)
        if n in seen:
            raise InvalidValueError(owner, "--name", "distinct agent names", n)
        seen.add(n)
    return out


def pack_replies(items: Sequence[BatchItem], budget: int = codec.BATCH_BUDGET) -> list[bytes]:
    """``items`` in order, as few encoded BatchReplies as fit ``budget`` each (a single
    larger one alone: the codec's limit of a BatchReply leaves room for it)."""
    runs = codec.fit_batches([len(item.data) for item in items], budget) or [[]]
    return [codec.encode(BatchReply(tuple(items[i] for i in run))) for run in runs]


class AgentHost:
    """Serves every agent of ``endpoints`` on one session until all are done."""

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        endpoints: Sequence[AgentEndpoint],
        *,
        stop: threading.Event | None = None,
        shared_states: bool = True,
        batch: bool = True,
    ) -> None:
        hosted_names([e.name for e in endpoints])  # distinct, valid, at least one
        self.session = session
        self.run = keys.check_name("run", run)
        self.stop = stop if stop is not None else threading.Event()  # set: serve() returns
        # each agent its own stop: set by its Shutdown or the world's loss, or by ours
        self.nodes = [AgentNode(session, run, e, stop=threading.Event()) for e in endpoints]
        self.shared_states = shared_states
        self._by_name = {n.name: n for n in self.nodes}
        self.refused: dict[str, JoinRefusedError] = {}  # names the run has no seat for
        self._batch_key = ""
        if batch and len(self.nodes) > 1:  # named in every join: set before any
            lead = self.nodes[0].name
            self._batch_key = keys.batch(self.run, lead)
            for e in endpoints:
                e.batch = lead

    @property
    def failure(self) -> tuple[str, Exception] | None:
        """The first hosted agent whose brain raised, and what: the process ends."""
        return next(((n.name, n.failure) for n in self.nodes if n.failure is not None), None)

    @property
    def world_gone(self) -> bool:
        """Some agent saw the world vanish without its Shutdown."""
        return any(n.world_gone.is_set() and not n.endpoint.shut_down for n in self.nodes)

    def serve(self, *, join_timeout: float) -> None:
        """Declare every agent's entities, join them all, serve until every one is done."""
        states = batch = None
        if self.shared_states:  # before the tokens: seeing one means the states reach it
            states = self.session.declare_subscriber(keys.states(self.run), self._on_states)
        if self._batch_key:  # before the joins that name it
            batch = self.session.declare_queryable(self._batch_key, self._on_batch)
        try:
            for node in self.nodes:
                node.open(states=not self.shared_states)
            self._join_all(join_timeout)
            while not all(n.stop.is_set() for n in self.nodes):
                if self.stop.wait(POLL_S) or self.failure is not None:
                    break  # a signal, or a broken brain: the whole process goes
                for node in self.nodes:
                    if not node.stop.is_set():
                        node.poll()
        finally:
            for node in self.nodes:
                node.stop.set()
            for node in reversed(self.nodes):
                node.close()
            for entity in (batch, states):
                if entity is not None:
                    entity.undeclare()  # type: ignore[no-untyped-call]  # zenoh stub lacks a hint

    def _join_all(self, timeout: float) -> None:
        """Every agent's join at once (a world that is not up yet is waited for by each)."""
        failures: dict[str, Exception] = {}
        workers = min(JOIN_THREADS, len(self.nodes))
        with concurrent.futures.ThreadPoolExecutor(workers, "ail-join") as pool:
            futures = {pool.submit(n.join, timeout): n for n in self.nodes}
            pending = set(futures)
            while pending:
                done, pending = concurrent.futures.wait(pending, timeout=POLL_S)
                if self.stop.is_set():  # a signal: every join gives up at its next try
                    for node in self.nodes:
                        node.stop.set()
                for f in done:
                    err = f.exception()
                    if isinstance(err, TimeoutError | JoinRefusedError):
                        failures[futures[f].name] = err
                    elif err is not None:
                        raise err
        # no seat for the name, or one another process held throughout: the others may
        # be playing already (the world starts once every seat is taken), so they stay
        seatless = {name: err for name, err in failures.items() if isinstance(err, JoinRefusedError)
                    and (err.seatless or err.held)}  # fmt: skip
        if failures and (seatless != failures or len(seatless) == len(self.nodes)):
            raise JoinFailedError({n.name: failures[n.name] for n in self.nodes
                                   if n.name in failures})  # fmt: skip
        for name, err in seatless.items():  # the others are seated: they play
            log.error("agent host: %s; serving the others", err)
            node = self._by_name.pop(name)
            node.stop.set()
            node.close()
            self.nodes.remove(node)
            self.refused[name] = err

    def _on_states(self, sample: zenoh.Sample) -> None:
        """One decode for every hosted agent; each counts a bad publication as its own
        subscriber would have."""
        try:
            msg = codec.decode(sample.payload.to_bytes(), StepRequest)
        except RemoteProtocolError as err:
            log.debug("agent host: dropped states: %s", err)
            for node in self.nodes:
                with node.lock:
                    node.endpoint.stats.bad_states += 1
            return
        for node in self.nodes:
            node.on_step(msg)

    def _on_batch(self, query: zenoh.Query) -> None:
        """The world's requests to several hosted agents: each handled as on its own
        control key; a request for an agent not hosted here is refused, alone."""
        with query:
            try:
                msg = codec.decode(query_payload(query), Batch)
            except RemoteProtocolError as err:
                log.warning("agent host: bad batch: %s", err)
                query.reply_err(codec.encode_error(err))
                return
            items = []
            for item in msg.items:
                node = self._by_name.get(item.agent)
                if node is None or item.error:
                    why = (
                        RemoteProtocolError("not an agent of this host", field="b.items.agent",
                                            expected=" | ".join(self._by_name), got=item.agent)
                        if node is None
                        else RemoteProtocolError("a request marked as an error",
                                                 field="b.items.error", expected="false", got=True)
                    )  # fmt: skip
                    items.append(BatchItem(item.agent, codec.encode_error(why, "refused"), True))
                    continue
                ok, out = node.handle(item.data)
                items.append(BatchItem(item.agent, out, not ok))
            for data in pack_replies(items):
                query.reply(self._batch_key, data)
        for item in msg.items:
            if (node := self._by_name.get(item.agent)) is not None:
                node.done()
