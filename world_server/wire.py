"""The world's side of the protocol: encode every request, check every answer (sans-I/O).

:class:`WireHub` is the ``AgentHub`` of a world whose agents are reached by bytes. It
encodes each phase's messages, and decodes, authenticates and checks every answer: the
signature is the one issued to the agent it asked at join, the run and the game are the
current ones, the agent named inside is the one that answered. Anything else is dropped
and counted (:class:`HubStats`): to the game loop, a dropped answer is a missing one.
Subclasses only move bytes:

- ``world_server.node.ZenohHub`` over Zenoh (``ail run``, ``ail world``);
- :class:`LoopbackHub` by direct calls to the agents' own endpoints in this process
  (``agent.endpoint``: h11's ``ConnectionPair``), so that a test or ``ail sim --wire``
  plays an experiment through the very codec the network uses.

:class:`Seating` decides joins: who may take which seat, and the secret each is given.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Final, Generic, TypeVar

from agent.endpoint import AgentEndpoint
from protocol import codec, keys
from protocol.errors import SEAT_TAKEN, InvalidValueError, ProtocolError, RemoteProtocolError
from protocol.messages import (
    Ack,
    Action,
    Answers,
    BadMessage,
    GameEnd,
    GameEndReply,
    GameStart,
    Joined,
    JoinRequest,
    Kind,
    Message,
    Offer,
    OfferReply,
    Offers,
    Proposals,
    Replies,
    RunStart,
    Settlement,
    Shutdown,
    StepRequest,
    Welcome,
    WorldEvent,
)
from world_server.ports import Departure, RunStoppedError

M = TypeVar("M", bound=Message)
SECRET_BYTES = 32
_NO_FIELD: Final = object()  # a message type without the field (``WireHub._check``)


@dataclass
class HubStats:
    """What went wrong on the wire, by kind (the world counts, it does not crash)."""

    missing_actions: int = 0
    bad_replies: int = 0
    missing_replies: int = 0
    by_kind: dict[str, int] = field(default_factory=dict)
    #: the counts that came on a seat's own key, by that seat: who a count is about
    by_agent: dict[str, dict[str, int]] = field(default_factory=dict)

    def count(self, kind: str, n: int = 1, agent: str | None = None) -> None:
        """One more of ``kind``; with ``agent``, a seat (the name of the key it came on,
        never a name a message claims), also in that agent's counts."""
        self.by_kind[kind] = self.by_kind.get(kind, 0) + n
        if agent is not None:
            self.blame(agent, kind, n)

    def blame(self, agent: str, kind: str, n: int = 1) -> None:
        mine = self.by_agent.setdefault(agent, {})
        mine[kind] = mine.get(kind, 0) + n

    def summary(self, bad_joins: int) -> dict[str, object]:
        """The ``wire`` block of a Zenoh run's ``summary.json`` (with the node's refused
        joins): what the results say went wrong on the wire."""
        by_agent = {a: dict(sorted(k.items())) for a, k in sorted(self.by_agent.items())}
        return {"missing_actions": self.missing_actions, "bad_replies": self.bad_replies,
                "missing_replies": self.missing_replies,
                "by_kind": dict(sorted(self.by_kind.items())), "bad_joins": bad_joins,
                "by_agent": by_agent}  # fmt: skip


@dataclass(frozen=True, slots=True)
class Deadlines:
    """How long the world waits for agents over a network, per exchange (seconds)."""

    #: one lockstep step: an action missing at the deadline is a no-op
    step: float = 5.0
    #: one control query (a Welcome, a game's start, a negotiation round, its end)
    phase: float = 60.0
    #: all the control queries of one game together: once spent, the game's negotiation
    #: ends and its end and settlement wait at most ``FLOOR_S`` each (a peer that holds
    #: every query costs a game this much, not a phase per round)
    game: float = 120.0
    #: how long the world waits for every seat to be taken, and an agent tries to join
    join: float = 120.0


class Seating:
    """Who may sit where: the run's seats, who holds each, and their secrets.

    A join names its seat (the key it arrives on, and ``JoinRequest.agent``, which must
    agree); it is refused (code ``refused``) for a seat the run does not have, a kind the
    seat cannot host, or a seat already held. A join may name the batch key its process
    serves it on (``JoinRequest.batch``, an agent host: docs/PROTOCOL.md §8.11), kept in
    :attr:`batch` while the seat is held.
    """

    def __init__(self, seats: Mapping[str, Kind]) -> None:
        self.seats = dict(seats)
        self.secrets: dict[str, bytes] = {}
        self.batch: dict[str, str] = {}  # agent -> the agent whose batch key serves it
        self.roles: dict[str, str] = {}  # agent -> its holder's token role (its JoinRequest.kind)

    def join(self, key_agent: str, data: bytes) -> bytes:
        """The reply (a Joined) to a join query arriving on ``key_agent``'s join key;
        raises RemoteProtocolError (malformed) or a refusal (:class:`RefusedError`)."""
        req = codec.decode(data, JoinRequest)
        if req.batch:
            try:
                keys.check_name("agent", req.batch)
            except InvalidValueError as err:
                raise RemoteProtocolError(
                    "not an agent name", field="b.batch", expected=err.expected, got=req.batch
                ) from None
        if req.agent != key_agent:
            raise RefusedError("a join for another seat", field="b.agent", expected=key_agent,
                          got=req.agent)  # fmt: skip
        kind = self.seats.get(req.agent)
        if kind is None:
            raise RefusedError("no such seat in this run", field="b.agent",
                          expected=" | ".join(sorted(self.seats)), got=req.agent)  # fmt: skip
        if not req.kind.hosts(kind):
            raise RefusedError("this process cannot host the seat", field="b.kind",
                          expected=f"{kind} (or a process that hosts it)",
                          got=str(req.kind))  # fmt: skip
        if req.agent in self.secrets:
            raise RefusedError(SEAT_TAKEN, field="b.agent",
                          expected="a seat nobody holds", got=req.agent)  # fmt: skip
        secret = os.urandom(SECRET_BYTES)
        self.secrets[req.agent] = secret
        self.roles[req.agent] = str(req.kind)
        if req.batch:
            self.batch[req.agent] = req.batch
        return codec.encode(Joined(req.agent, secret))

    def leave(self, agent: str) -> None:
        """The holder of ``agent``'s seat is gone: the seat may be taken again."""
        self.secrets.pop(agent, None)
        self.batch.pop(agent, None)
        self.roles.pop(agent, None)

    @property
    def full(self) -> bool:
        return set(self.secrets) == set(self.seats)


class RefusedError(RemoteProtocolError):
    """A well-formed request that is not allowed (error code ``refused``)."""


class Inbox(Generic[M]):
    """One phase's answers, checked as each arrives: a transport hands every payload to
    :meth:`add` from its receiving loop, so that checking the first answers overlaps the
    wait for the rest (and for the end of a query).

    Per agent the first payload that is an authentic ``expected`` answer to its own
    request wins (in peer mode another process may answer on the key too); each one
    before it is dropped and counted, one after it is not looked at, and an agent that
    sent nothing is counted missing by :meth:`result`. So once every agent of a query has
    its answer (:meth:`answered`), a transport need not wait for the query's end.
    """

    def __init__(
        self, hub: WireHub, expected: type[M], about: Mapping[str, Message], *, signed: bool
    ) -> None:
        self._hub, self._expected, self._about, self._signed = hub, expected, about, signed
        self._heard: set[str] = set()
        self._got: dict[str, M] = {}

    def add(self, agent: str, reply: bytes | codec.ErrorReply) -> None:
        """One payload (or error reply) that came on ``agent``'s key for this phase."""
        about = self._about.get(agent)
        if about is None or agent in self._got:
            return
        self._heard.add(agent)
        stats = self._hub.stats
        if isinstance(reply, codec.ErrorReply):
            stats.bad_replies += 1
            # the code is the peer's text: a counter of its own per made-up code would let
            # one agent fill summary.json (each key up to the message's 64 KiB)
            known = reply.code in codec.ERROR_CODES
            stats.count(f"error_{reply.code}" if known else "error_other", agent=agent)
            return
        msg = self._hub._check(agent, reply, self._expected, signed=self._signed, about=about)
        if msg is not None:
            self._got[agent] = msg

    def answered(self, agents: Sequence[str]) -> bool:
        """Every one of ``agents`` has its authentic answer: nothing later can change it."""
        return all(agent in self._got for agent in agents)

    def result(self) -> dict[str, M | None]:
        """Every asked agent's answer (None where none was valid), in the order asked."""
        stats = self._hub.stats
        for agent, about in self._about.items():
            if agent not in self._heard:
                stats.missing_replies += 1
                stats.count(f"missing_{type(about).__name__}", agent=agent)
        return {agent: self._got.get(agent) for agent in self._about}


class WireHub:
    """The game loop's hub for agents reached by bytes; subclasses move the bytes.

    An agent whose process is lost (``agent_left``: the transport saw its liveliness
    token go) frees its seat; the game goes on without it (its actions are no-ops, its
    answers missing), and a process that joins that seat again is welcomed to the
    current run, a fresh brain, before the next game. With ``stop_on_loss`` the run
    instead stops before the next game (:class:`RunStoppedError`). Either way the loss
    is in ``departures``, and so in the results.
    """

    def __init__(
        self,
        agents: Sequence[str],
        seating: Seating,
        stats: HubStats | None = None,
        *,
        stop_on_loss: bool = False,
    ):
        self.agents = tuple(agents)
        self.seating = seating
        self.stats = stats if stats is not None else HubStats()
        self.stop_on_loss = stop_on_loss
        self.departures: list[Departure] = []
        self.run_id, self.game = "", -1
        self._welcomes: dict[str, Welcome] = {}  # this (condition, seed)'s, for returns
        self._unwelcomed: set[str] = set()  # not (yet) welcomed to this run: not waited for
        # lost for a Welcome they did not acknowledge: their token's end is the same loss
        self._welcome_lost: set[str] = set()
        self._quiet: dict[str, int] = {}  # agent -> first game of this run it left unanswered
        self._seat_lock = threading.Lock()  # departures come on a transport's thread

    # -- agents that come and go -----------------------------------------------------

    def agent_left(self, agent: str) -> None:
        """``agent``'s process is gone: its seat is free for a process that comes back."""
        with self._seat_lock:
            self.seating.leave(agent)
            self._unwelcomed.add(agent)
            if agent in self._welcome_lost:  # the Welcome it never acknowledged: said
                self._welcome_lost.discard(agent)
            else:
                self.departures.append(Departure(agent, self.run_id, self.game, "lost"))

    @property
    def degraded(self) -> bool:
        """An agent was lost during the run (whether or not it came back) or fell silent."""
        return bool(self.departures)

    def _absentees(self) -> set[str]:
        with self._seat_lock:
            return set(self._unwelcomed)

    def _rewelcome(self, next_game: int) -> None:
        """Welcome, before ``next_game``, every lost agent whose seat is taken again."""
        with self._seat_lock:
            back = sorted(a for a in self._unwelcomed if a in self.seating.secrets)
        if not back or not self._welcomes:
            return
        acks = self._ask_for({a: self._welcomes[a] for a in back}, Ack, signed=False)
        for agent, ack in acks.items():
            if ack is not None:
                with self._seat_lock:
                    self._unwelcomed.discard(agent)
                    self.departures.append(Departure(agent, self.run_id, next_game, "rejoined"))

    # -- what a transport provides ---------------------------------------------------

    def _ask(self, requests: Mapping[str, bytes], inbox: Inbox[Any]) -> None:
        """One control query to each named agent, concurrently; every payload that comes
        back handed to ``inbox`` as it arrives."""
        raise NotImplementedError

    def _ask_for(
        self, msgs: Mapping[str, Message], expected: type[M], *, signed: bool
    ) -> dict[str, M | None]:
        """Each agent's answer to its request in ``msgs`` (one encoding per distinct
        message), None where none was a valid ``expected``."""
        encoded: dict[int, bytes] = {}
        requests: dict[str, bytes] = {}
        for agent, msg in msgs.items():
            if id(msg) not in encoded:
                encoded[id(msg)] = codec.encode(msg)
            requests[agent] = encoded[id(msg)]
        inbox = Inbox(self, expected, msgs, signed=signed)
        self._ask(requests, inbox)
        return inbox.result()

    def _ask_present(
        self, msgs: Mapping[str, Message], expected: type[M], *, signed: bool
    ) -> dict[str, M | None]:
        """:meth:`_ask_for` of the agents of ``msgs`` that are in the run: one lost and
        not yet welcomed back is asked nothing (PROTOCOL §8.10), and its answer is none."""
        away = self._absentees()
        asked = {a: m for a, m in msgs.items() if a not in away}
        got = self._ask_for(asked, expected, signed=signed)
        self._silent([a for a, m in got.items() if m is None])
        return got

    def _silent(self, agents: Sequence[str]) -> None:
        """Agents in the run that left a request of this game (or a step) without a valid
        answer: noted with the game, said by :meth:`_say_silent`."""
        if not agents:
            return
        away = self._absentees()
        with self._seat_lock:
            for agent in set(agents) - away:
                self._quiet.setdefault(agent, self.game)

    def _say_silent(self) -> None:
        """Before the next game and at the run's end: a ``silent`` departure for each agent
        noted, unless it was lost in this run meanwhile (a process killed mid-game misses a
        step before its token is seen gone: that is its loss, said once)."""
        with self._seat_lock:
            lost = {d.agent for d in self.departures if d.run_id == self.run_id
                    and d.what in ("lost", "silent")}  # fmt: skip
            for agent, game in sorted(self._quiet.items(), key=lambda kv: (kv[1], kv[0])):
                if agent not in lost:
                    self.departures.append(Departure(agent, self.run_id, game, "silent"))
            self._quiet.clear()

    def _ask_all(self, msg: Message, expected: type[M], *, signed: bool) -> dict[str, M | None]:
        """The same request to every agent in the run; their answers."""
        return self._ask_present(dict.fromkeys(self.agents, msg), expected, signed=signed)

    def _step(self, data: bytes, msg: StepRequest) -> dict[str, int]:
        """Publish the states; collect each active agent's action (via :meth:`action_of`)."""
        raise NotImplementedError

    def _announce(self, msg: Message) -> None:
        """Publish ``msg`` for monitors (``world/game`` or ``world/events``)."""

    # -- checking answers --------------------------------------------------------------

    def _check(
        self, agent: str, reply: bytes, expected: type[M], *, signed: bool, about: Message
    ) -> M | None:
        """One payload as ``agent``'s answer to ``about``, or None (dropped and counted).
        Signed, it must verify under the secret of ``agent`` (whose key it came on) and
        name that agent: an answer in another's name fails one or the other."""
        try:
            secret = None
            if signed and (secret := self.seating.secrets.get(agent)) is None:
                raise RemoteProtocolError("unknown signer", field="auth",
                                          expected="an answer from a seated agent")  # fmt: skip
            msg = codec.decode(reply, expected, secret=secret)
            if (signer := getattr(msg, "agent", agent)) != agent:
                raise RemoteProtocolError("an answer in another agent's name", field="b.agent",
                                          expected=agent, got=signer)  # fmt: skip
            for name in ("run_id", "game"):
                got = getattr(msg, name, _NO_FIELD)
                if got is not _NO_FIELD and got != (want := getattr(about, name)):
                    raise RemoteProtocolError(f"an answer for another {name}", field=f"b.{name}",
                                              expected=str(want), got=got)  # fmt: skip
        except ProtocolError:
            self.stats.bad_replies += 1
            self.stats.count(f"bad_{expected.__name__}", agent=agent)
            return None
        return msg

    def action_of(self, agent: str, data: bytes, msg: StepRequest) -> int | None:
        """The action in ``agent``'s published ``data`` for step ``msg``, or None."""
        secret = self.seating.secrets.get(agent)
        if secret is None:
            self.stats.count("unseated_Action", agent=agent)
            return None
        try:  # signed with the secret of the agent whose key it came on, in its name
            a = codec.decode(data, Action, secret=secret)
            if a.agent != agent:
                raise RemoteProtocolError("an Action in another agent's name", field="b.agent")
        except ProtocolError:
            self.stats.bad_replies += 1
            self.stats.count("bad_Action", agent=agent)
            return None
        if (a.run_id, a.game, a.t) != (msg.run_id, msg.game, msg.t):
            self.stats.count("stale_Action", agent=agent)
            return None
        return a.action

    @staticmethod
    def _offers(answers: Mapping[str, Offers | None]) -> dict[str, tuple[Offer, ...]]:
        return {agent: got.offers for agent, got in answers.items() if got is not None}

    # -- AgentHub --------------------------------------------------------------------

    def welcome(self, run: RunStart, msgs: Mapping[str, Welcome]) -> None:
        with self._seat_lock:
            # a loss between runs (run_id "") is this run's, before its first game
            self.departures = [replace(d, run_id=run.run_id) if not d.run_id else d
                               for d in self.departures]  # fmt: skip
            self.run_id, self.game, self._welcomes = run.run_id, -1, dict(msgs)
            seated = [a for a in self.agents if a in self.seating.secrets]
            returning = {a for a in self._unwelcomed if a in seated}
            missing = set(self.agents) - set(seated)
            for agent in sorted(missing):  # still away from an earlier run: this one lacks it
                if not any(d.agent == agent and d.run_id == run.run_id for d in self.departures):
                    self.departures.append(Departure(agent, run.run_id, -1, "lost"))
            self._unwelcomed = missing
        self._announce(run)
        with self._seat_lock:
            before, self._welcome_lost = len(self.departures), set()
        acks = self._ask_for({a: msgs[a] for a in seated}, Ack, signed=False)
        for agent, ack in acks.items():
            ok = ack is not None
            with self._seat_lock:
                if not ok:  # seated, but not playing: as good as lost (once: a process
                    # killed while its Welcome was in flight also loses its token)
                    self._unwelcomed.add(agent)
                    if not any(d.agent == agent and d.run_id == run.run_id
                               for d in self.departures[before:]):  # fmt: skip
                        self.departures.append(Departure(agent, run.run_id, -1, "lost"))
                        self._welcome_lost.add(agent)
                elif agent in returning:
                    self.departures.append(Departure(agent, run.run_id, 0, "rejoined"))

    def game_start(self, msg: GameStart) -> dict[str, tuple[Offer, ...]]:
        self._say_silent()
        lost = next((d for d in self.departures if d.what == "lost"), None)
        if self.stop_on_loss and lost is not None:  # a silent agent is no loss to stop at
            raise RunStoppedError(
                f"agent {lost.agent!r} was lost in {lost.run_id} at game {lost.game}, and "
                "the policy is to stop (--on-agent-lost stop)"
            )
        self._rewelcome(msg.game)
        with self._seat_lock:
            self.game = msg.game
        self._announce(msg)
        return self._offers(self._ask_all(msg, Offers, signed=True))

    def propose(self, msgs: Mapping[str, Proposals]) -> dict[str, tuple[OfferReply, ...]]:
        got = self._ask_present(msgs, Replies, signed=True)  # a lost mentor's: timeout
        return {mentor: r.replies for mentor, r in got.items() if r is not None}

    def answer(self, msgs: Mapping[str, Answers]) -> dict[str, tuple[Offer, ...]]:
        return self._offers(self._ask_present(msgs, Offers, signed=True))

    def step(self, msg: StepRequest) -> dict[str, int]:
        actions = self._step(codec.encode(msg), msg)
        missing = set(msg.active) - set(actions)
        self.stats.missing_actions += len(missing)
        for agent in missing:
            self.stats.blame(agent, "missing_actions")
        self._silent(sorted(missing))
        return actions

    def game_end(self, msg: GameEnd) -> dict[str, GameEndReply]:
        self._announce(msg)
        got = self._ask_all(msg, GameEndReply, signed=True)
        return {agent: r for agent, r in got.items() if r is not None}

    def settlement(self, msg: Settlement) -> None:
        self._ask_all(msg, Ack, signed=False)

    def monitor(self, msg: WorldEvent) -> None:
        # a mentor's Replies refused for what they say (terms changed, an acceptance from
        # a control mentor, a count that does not match): its answer was no answer
        if isinstance(msg.event, BadMessage) and msg.event.what == "replies":
            self._silent([msg.event.agent])
        self._announce(msg)

    def close(self) -> None:
        """The agents stay seated for the next (condition, seed); a loss from now on is
        the next run's."""
        self._say_silent()
        with self._seat_lock:
            self.run_id, self.game = "", -1

    def shutdown(self, reason: str = "done") -> dict[str, bool]:
        """Tell every agent the run is over (``done``, or ``interrupted`` / ``stopped``
        when it ends early); who acknowledged."""
        msg = Shutdown(reason)  # to every seat: a process back but not yet welcomed ends too
        acks = self._ask_for(dict.fromkeys(self.agents, msg), Ack, signed=False)
        return {a: ack is not None for a, ack in acks.items()}


class LoopbackHub(WireHub):
    """Agents' protocol endpoints in this process, every message passed as bytes."""

    def __init__(
        self, endpoints: Mapping[str, AgentEndpoint], stats: HubStats | None = None
    ) -> None:
        self.endpoints = dict(endpoints)
        seating = Seating({name: ep.kind for name, ep in self.endpoints.items()})
        super().__init__(list(self.endpoints), seating, stats)
        for name, ep in self.endpoints.items():
            ep.joined(seating.join(name, ep.join_request()))

    def _ask(self, requests: Mapping[str, bytes], inbox: Inbox[Any]) -> None:
        for agent, data in requests.items():
            try:
                inbox.add(agent, self.endpoints[agent].control(data))
            except ProtocolError as err:
                inbox.add(agent, codec.decode_error(codec.encode_error(err)))

    def _step(self, data: bytes, msg: StepRequest) -> dict[str, int]:
        out = {}
        for agent, ep in self.endpoints.items():  # a publication reaches every agent
            try:
                reply = ep.states(data)
            except ProtocolError:
                continue
            if reply is not None and (a := self.action_of(agent, reply, msg)) is not None:
                out[agent] = a
        return out
