"""The world over Zenoh: the same game loop, with agents in other processes.

``ZenohHub`` implements the port interface (``world_server.ports.AgentHub``) on the wire:
one query per phase to every agent's ``control`` queryable, one query per lockstep step
to every agent's ``act`` queryable (replies signed with the agent's secret), states and
game boundaries published for watchers. ``WorldNode`` owns the session side of the world
process: the join queryable, the liveliness token, the record of who joined.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import zenoh

from protocol import codec, keys
from protocol.errors import ProtocolError, RemoteProtocolError
from protocol.messages import (
    Ack,
    Action,
    GameEnd,
    GameEndReply,
    GameReady,
    GameStart,
    JoinRequest,
    RunStart,
    Settlement,
    Shutdown,
    StepRequest,
    Welcome,
    WorldEvent,
)
from protocol.zconfig import query_payload

log = logging.getLogger("ail.world")
M = TypeVar("M")


@dataclass
class HubStats:
    """What went wrong on the wire, by kind (the world counts, it does not crash)."""

    missing_actions: int = 0
    bad_replies: int = 0
    missing_replies: int = 0
    by_kind: dict[str, int] = field(default_factory=dict)

    def count(self, kind: str) -> None:
        self.by_kind[kind] = self.by_kind.get(kind, 0) + 1


@dataclass(frozen=True, slots=True)
class Deadlines:
    """How long the world waits, per phase (seconds)."""

    step: float = 5.0  # one lockstep step: a missing action becomes a no-op
    phase: float = 60.0  # game start (observers negotiate) and game end (agents re-plan)
    welcome: float = 60.0


class ZenohHub:
    """The world's agents, reached over Zenoh."""

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        agents: Sequence[str],
        configs: Mapping[str, str],
        *,
        deadlines: Deadlines = Deadlines(),
        stats: HubStats | None = None,
    ) -> None:
        self.session = session
        self.run = run
        self.agents = tuple(agents)
        self.configs = dict(configs)
        self.deadlines = deadlines
        self.stats = stats if stats is not None else HubStats()
        self.secrets: dict[str, bytes] = {}
        self._act = session.declare_querier(
            keys.act_all(run), target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE, timeout=deadlines.step,
        )  # fmt: skip
        self._control = session.declare_querier(
            keys.control_all(run), target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE, timeout=deadlines.phase,
        )  # fmt: skip
        # reply key -> agent, for the step's hot path (any other key is parsed and refused)
        self._act_keys = {keys.act(run, a): (run, a) for a in self.agents}
        self._states = session.declare_publisher(keys.states(run))
        self._watched = threading.Event()  # a subscriber matches the states key
        self._watching = self._states.declare_matching_listener(
            lambda st: self._watched.set() if st.matching else self._watched.clear()
        )
        self._game = session.declare_publisher(keys.game(run))
        self._events = session.declare_publisher(keys.events(run))
        self.run_start: RunStart | None = None  # set by the launcher before each welcome
        self._run_id = ""

    # -- wire helpers --------------------------------------------------------------

    def _secret_of(self, msg: object) -> bytes:
        """The signer's secret; an agent we never welcomed is an unknown signer (KeyError)."""
        return self.secrets[getattr(msg, "agent", "")]

    def _collect(
        self,
        replies: Any,
        expected: type[M],
        parse: Any,
        *,
        signed: bool = False,
        until: frozenset[str] = frozenset(),
    ) -> dict[str, M]:
        """Decoded replies by agent; a reply from the wrong key or badly signed is dropped.

        With ``until``, stop as soon as those agents have answered: the query's final
        message (that no more replies come) is not waited for.
        """
        out: dict[str, M] = {}
        secret = self._secret_of if signed else None
        for r in replies:
            ok = r.ok  # each access builds a new wrapper: read it once
            if ok is None:
                self.stats.bad_replies += 1
                self.stats.count("error_reply")
                continue
            try:
                _run, agent = parse(str(ok.key_expr))
                msg = codec.decode(ok.payload.to_bytes(), expected, secret=secret)
                if getattr(msg, "agent", agent) != agent or agent not in self.agents:
                    raise RemoteProtocolError(
                        "reply from another agent's key", field="b.agent",
                        expected=agent, got=getattr(msg, "agent", None),
                    )  # fmt: skip
            except ProtocolError as err:
                self.stats.bad_replies += 1
                self.stats.count("bad_reply")
                log.warning("world: dropped a bad reply: %s", err)
                continue
            out[agent] = msg
            if until and until <= out.keys():
                break
        return out

    def _broadcast(self, msg: object, expected: type[M], *, signed: bool = False) -> dict[str, M]:
        replies = self._control.get(payload=codec.encode(msg))
        got = self._collect(replies, expected, keys.parse_agent_control, signed=signed)
        missing = [a for a in self.agents if a not in got]
        if missing:
            self.stats.missing_replies += len(missing)
            self.stats.count(f"missing_{type(msg).__name__}")
        return got

    # -- AgentHub ------------------------------------------------------------------

    def welcome(self, msgs: Mapping[str, Welcome]) -> None:
        """Each agent its own Welcome: its public model, config and a fresh secret."""
        if self.run_start is not None:
            self._run_id = self.run_start.run_id
            self._game.put(codec.encode(self.run_start))
        for name in self.agents:
            secret = os.urandom(16)
            self.secrets[name] = secret
            msg = dataclasses.replace(msgs[name], config=self.configs[name], secret=secret)
            replies = self.session.get(
                keys.agent_control(self.run, name), payload=codec.encode(msg),
                timeout=self.deadlines.welcome,
            )  # fmt: skip
            got = self._collect(replies, Ack, keys.parse_agent_control)
            if name not in got:  # gone or broken: it plays no-ops, the run goes on
                self.stats.missing_replies += 1
                self.stats.count("missing_Welcome")
                log.warning("world: agent %s did not acknowledge its Welcome", name)

    def game_start(self, msg: GameStart) -> dict[str, GameReady]:
        if self.run_start is not None:  # again every game, so a late watcher can draw
            self._game.put(codec.encode(self.run_start))
        self._game.put(codec.encode(msg))
        return self._broadcast(msg, GameReady, signed=True)

    def step(self, msg: StepRequest) -> dict[str, int]:
        payload = codec.encode(msg)
        if self._watched.is_set():  # publish only when someone watches
            self._states.put(payload)
        known = self._act_keys

        def parse(key: str) -> tuple[str, str]:
            hit = known.get(key)
            return hit if hit is not None else keys.parse_act(key)

        got = self._collect(
            self._act.get(payload=payload), Action, parse, signed=True,
            until=frozenset(msg.active),
        )  # fmt: skip
        actions: dict[str, int] = {}
        for agent in msg.active:
            a = got.get(agent)
            if a is None or a.game != msg.game or a.t != msg.t:
                self.stats.missing_actions += 1
                continue
            actions[agent] = a.action
        return actions

    def game_end(self, msg: GameEnd) -> dict[str, GameEndReply]:
        self._game.put(codec.encode(msg))
        return self._broadcast(msg, GameEndReply, signed=True)

    def settlement(self, msg: Settlement) -> None:
        self._broadcast(msg, Ack)

    def close(self) -> None:
        """Nothing per run: the agents stay for the next condition or seed."""

    def monitor(self, condition: str, seed: int, event: Mapping[str, object]) -> None:
        detail = json.dumps({k: v for k, v in event.items() if k not in ("game", "type")})
        game = event.get("game", -1)
        kind = str(event.get("type", ""))
        msg = WorldEvent(self._run_id, game if isinstance(game, int) else -1, kind, detail)
        self._events.put(codec.encode(msg))

    def shutdown(self) -> None:
        """Tell every agent the run is over (they close their sessions and exit)."""
        self._control.get(payload=codec.encode(Shutdown()))

    def undeclare(self) -> None:
        self._watching.undeclare()  # type: ignore[no-untyped-call]  # zenoh stub lacks a hint
        for e in (self._act, self._control, self._states, self._game, self._events):
            e.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub lacks a hint


def _compatible(process: str, kind: str) -> bool:
    """An ``observer`` process may host an observer or a both-agent; likewise mentors."""
    return process == kind or (process in ("observer", "mentor") and kind == "both")


class WorldNode:
    """The world process's session: who joined, its liveliness, agents' departures."""

    def __init__(self, session: zenoh.Session, run: str, expected: Mapping[str, str]) -> None:
        self.session = session
        self.run = keys.check_name("run", run)
        self.expected = dict(expected)  # agent name -> kind
        self.joined: dict[str, str] = {}
        self.left: set[str] = set()
        self.bad_joins = 0
        self._cv = threading.Condition()
        self._entities: list[Any] = [
            session.declare_queryable(keys.join(self.run), self._on_join),
        ]
        self._entities.append(
            session.liveliness().declare_subscriber(keys.alive_all(self.run), self._on_alive)
        )
        self._entities.append(
            session.liveliness().declare_token(keys.alive(self.run, "world", "world"))
        )

    def _on_join(self, query: zenoh.Query) -> None:
        with query:
            try:
                data = query_payload(query)
                req = codec.decode(data, JoinRequest)
                kind = self.expected.get(req.agent)
                if kind is None:
                    raise RemoteProtocolError(
                        "unknown agent for this run", field="b.agent",
                        expected=" | ".join(sorted(self.expected)), got=req.agent,
                    )  # fmt: skip
                if not _compatible(req.kind, kind):
                    raise RemoteProtocolError("wrong kind for this agent", field="b.kind",
                                              expected=kind, got=req.kind)  # fmt: skip
            except ProtocolError as err:
                self.bad_joins += 1
                query.reply_err(codec.encode_error(err))
                return
            with self._cv:
                self.joined[req.agent] = req.kind
                self._cv.notify_all()
            query.reply(keys.join(self.run), codec.encode(Ack(req.agent, "joined")))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            try:
                _run, role, agent = keys.parse_alive(str(sample.key_expr))
            except ProtocolError:
                return
            if role == "world":
                return
            with self._cv:
                self.left.add(agent)
            log.warning("world: agent %s left the run", agent)

    def wait_for_agents(self, timeout: float) -> None:
        """Block until every expected agent has joined (a ready signal, not a sleep)."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while set(self.joined) != set(self.expected):
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(self.expected) - set(self.joined))
                    raise TimeoutError(f"agents {missing} did not join within {timeout:g} s")
                self._cv.wait(min(left, 0.05))

    def close(self) -> None:
        for e in reversed(self._entities):
            e.undeclare()
        self._entities.clear()
