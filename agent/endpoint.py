"""An agent's side of the protocol, sans-I/O: bytes in, bytes out (h11's ``Connection``).

:class:`AgentEndpoint` owns everything an agent does with the wire: the join request,
the secret it is given, decoding and checking every message of the world, calling the
brain, encoding and signing the answers. A transport only moves bytes: the Zenoh shell
(``agent.node``) between keys, the world's loopback hub (``world_server.wire``) by
direct calls in one process, so both run exactly this code.

A message that does not belong to the current run and game, a Welcome for another
agent, a second GameEnd or Settlement of a game (or an offer round after its end), a
state or cell outside the agent's model: each raises :class:`RemoteProtocolError`, which
the transport turns into an error reply or a counted drop. A step before the next one
(a replay) is ignored and counted. The brain never sees either, so a replayed or forged
message of the world changes nothing and crashes nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from agent.brain import Brain
from agent.settings import AgentConfig, agent_config
from protocol import codec
from protocol.errors import RemoteProtocolError
from protocol.messages import (
    Ack,
    Action,
    Answers,
    GameEnd,
    GameStart,
    Joined,
    JoinRequest,
    Kind,
    Offers,
    Proposals,
    Replies,
    Settlement,
    Shutdown,
    StepRequest,
    Welcome,
)

__all__ = ["AgentEndpoint", "BrainFactory", "EndpointStats"]

BrainFactory = Callable[[AgentConfig], Brain]
"""Builds the brain for the settings a Welcome carries (``agent.brain.build_agent``)."""

CONTROL_TYPES = (Welcome, GameStart, Proposals, Answers, GameEnd, Settlement, Shutdown)
"""What an agent's control key (and a Batch item for it) may carry, decoded as one union."""
_IN_GAME = GameStart | Proposals | Answers | GameEnd | Settlement  # of one run and game


@dataclass
class EndpointStats:
    """What the endpoint refused and did (bad messages never reach the brain)."""

    #: control requests refused (each one answered with an error reply)
    bad_messages: int = 0
    #: state publications dropped as malformed, of another run or of another game
    bad_states: int = 0
    #: state publications of the current game not acted on: this agent is not active in
    #: it, or its step is not after the last one answered (a replay)
    ignored_steps: int = 0
    #: state publications answered with an Action
    acted: int = 0
    #: control requests answered, by message type
    handled: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {"bad_messages": self.bad_messages, "bad_states": self.bad_states,
                "ignored_steps": self.ignored_steps, "acted": self.acted,
                "handled": dict(sorted(self.handled.items()))}  # fmt: skip


class AgentEndpoint:
    """One agent's protocol state: its seat, its current run and game, its brain."""

    def __init__(self, name: str, kind: Kind, factory: BrainFactory) -> None:
        self.name = name
        self.kind = kind
        self.factory = factory
        self.stats = EndpointStats()
        self.secret = b""
        self.brain: Brain | None = None
        self.run_id = ""
        self.game = -1
        self.next_t = 0
        self.ended = False  # the current game's GameEnd was answered
        self.settled = False  # the current game's Settlement was answered
        self.shut_down = False
        #: the (run, game) of a StepRequest that shows the world past this agent: a game
        #: (or a run) it was never started on, so the world may have freed its seat while
        #: its link was down (a pause past the lease); its node then asks for the seat again
        self.behind: tuple[str, int] | None = None
        #: the batch key its process serves it on (an agent host's lead agent, §8.11)
        self.batch = ""
        self.model_sizes = (0, 0)  # the Welcome's model: its states and cells (none before)

    # -- the join ------------------------------------------------------------------

    def join_request(self) -> bytes:
        return codec.encode(JoinRequest(self.name, self.kind, self.batch))

    def joined(self, data: bytes) -> None:
        """The world's reply to the join: the secret this agent signs with."""
        msg = codec.decode(data, Joined)
        if msg.agent != self.name:
            raise RemoteProtocolError("seat for another agent", field="b.agent",
                                      expected=self.name, got=msg.agent)  # fmt: skip
        self.secret = msg.secret

    # -- the world's requests --------------------------------------------------------

    def control(self, data: bytes) -> bytes:
        """The reply to one control query (raises RemoteProtocolError for a bad one)."""
        try:
            msg = codec.decode(data, CONTROL_TYPES)
            out = self._dispatch(msg)
        except RemoteProtocolError:
            self.stats.bad_messages += 1
            raise
        name = type(msg).__name__
        self.stats.handled[name] = self.stats.handled.get(name, 0) + 1
        return out

    def _sign(self, msg: Offers | Replies | Action) -> bytes:
        return codec.encode(msg, secret=self.secret)

    def _dispatch(self, msg: object) -> bytes:
        if isinstance(msg, Welcome):
            return self._welcome(msg)
        if isinstance(msg, Shutdown):
            self.shut_down = True
            return codec.encode(Ack(self.name, "bye"))
        assert isinstance(msg, _IN_GAME)
        brain = self._current(msg.run_id)
        if isinstance(msg, GameStart):
            if msg.game <= self.game:
                raise RemoteProtocolError("not a new game", field="b.game",
                                          expected=f"> {self.game}", got=msg.game)  # fmt: skip
            if self.name not in msg.states:
                raise RemoteProtocolError("no state for this agent", field="b.states",
                                          expected=f"a state for {self.name!r}")  # fmt: skip
            self._in_model(msg)
            self.game, self.next_t, self.ended, self.settled = msg.game, 0, False, False
            return self._sign(Offers(msg.run_id, msg.game, self.name, brain.game_start(msg)))
        self._this_game(msg.game)
        if self.settled or (self.ended and not isinstance(msg, Settlement)):
            what = "settled" if self.settled else "ended"
            raise RemoteProtocolError(f"{type(msg).__name__} after the game has {what}",
                                      field="b.game", expected=f"a game after {self.game}",
                                      got=msg.game)  # fmt: skip
        self._in_model(msg)
        if isinstance(msg, Proposals):
            replies = brain.answer_offers(msg)
            return self._sign(Replies(msg.run_id, msg.game, self.name, replies))
        if isinstance(msg, Answers):
            offers = brain.offers_answered(msg)
            return self._sign(Offers(msg.run_id, msg.game, self.name, offers))
        if isinstance(msg, GameEnd):
            self.ended = True
            return codec.encode(brain.game_end(msg), secret=self.secret)
        self.settled = True
        brain.settlement(msg)
        return codec.encode(Ack(self.name, "settled"))

    def _welcome(self, msg: Welcome) -> bytes:
        if msg.agent != self.name:
            raise RemoteProtocolError("Welcome for another agent", field="b.agent",
                                      expected=self.name, got=msg.agent)  # fmt: skip
        cfg = agent_config(msg.config)
        if cfg.name != self.name:
            raise RemoteProtocolError("config for another agent", field="b.config.name",
                                      expected=self.name, got=cfg.name)  # fmt: skip
        if not self.kind.hosts(cfg.kind):
            raise RemoteProtocolError("an agent this process cannot host",
                                      field="b.config.kind", expected=str(self.kind),
                                      got=str(cfg.kind))  # fmt: skip
        brain = self.factory(cfg)
        brain.welcome(msg)
        self.brain, self.run_id, self.game, self.next_t = brain, msg.run_id, -1, 0
        self.model_sizes = (msg.model.n_states, msg.model.n_cells)
        self.ended = self.settled = False
        return codec.encode(Ack(self.name, "welcomed"))

    def _in_model(self, msg: object) -> None:
        """Every state of this agent's own space and every cell that ``msg`` gives it
        lies inside its Welcome's model (another agent's state is read through its cell,
        ``s % C``, which any int >= 0 is): else RemoteProtocolError, before the brain
        could index out of its arrays."""
        mine: list[tuple[str, int]] = []
        cells: list[tuple[str, int]] = []
        if isinstance(msg, GameStart) and self.name in msg.states:
            mine.append((f"b.states.{self.name}", msg.states[self.name]))
        elif isinstance(msg, Proposals):  # offers to this mentor: its state, the cell
            for i, o in enumerate(msg.offers):
                mine.append((f"b.offers[{i}].s_m", o.s_m))
                cells.append((f"b.offers[{i}].cell", o.cell))
        elif isinstance(msg, Answers):  # this observer's own offers, answered
            for i, r in enumerate(msg.replies):
                mine.append((f"b.replies[{i}].offer.s", r.offer.s))
                cells.append((f"b.replies[{i}].offer.cell", r.offer.cell))
        elif isinstance(msg, GameEnd):
            for t, st in enumerate(msg.histories.get(self.name, ())):
                mine.append((f"b.histories.{self.name}[{t}]", st))
            for i, c in enumerate(msg.contracts):
                cells.append((f"b.contracts[{i}].cell", c.cell))
                if c.mentor == self.name:
                    mine.append((f"b.contracts[{i}].s_m", c.s_m))
                if c.observer == self.name:
                    mine.append((f"b.contracts[{i}].s", c.s))
        for (where, value), bound, what in [
            *((m, self.model_sizes[0], "a state outside this agent's model") for m in mine),
            *((c, self.model_sizes[1], "a cell outside the map") for c in cells),
        ]:
            if value >= bound:
                raise RemoteProtocolError(what, field=where, expected=f"< {bound}", got=value)

    def _current(self, run_id: str) -> Brain:
        if self.brain is None:
            raise RemoteProtocolError("no Welcome received yet", field="b.type",
                                      expected="Welcome first")  # fmt: skip
        if run_id != self.run_id:
            raise RemoteProtocolError("another run", field="b.run_id",
                                      expected=self.run_id, got=run_id)  # fmt: skip
        return self.brain

    def _this_game(self, game: int) -> None:
        if game != self.game:
            raise RemoteProtocolError("another game", field="b.game",
                                      expected=str(self.game), got=game)  # fmt: skip

    # -- the world's states ----------------------------------------------------------

    def states(self, data: bytes) -> bytes | None:
        """This agent's signed Action for a StepRequest, or None (not active, or a step
        of the current game already past: ignored and counted)."""
        try:
            msg = codec.decode(data, StepRequest)
        except RemoteProtocolError:
            self.stats.bad_states += 1
            raise
        return self.step(msg)

    def step(self, msg: StepRequest) -> bytes | None:
        """:meth:`states` of a StepRequest already decoded (an agent host decodes each
        publication once for all the agents it serves, ``agent.host``)."""
        try:
            brain = self._current(msg.run_id)
            self._this_game(msg.game)
            if self.ended:
                raise RemoteProtocolError("a step after the game has ended", field="b.game",
                                          expected=f"a game after {self.game}",
                                          got=msg.game)  # fmt: skip
        except RemoteProtocolError:
            self.stats.bad_states += 1
            if (
                self.brain is not None
                and self.name in msg.states
                and (msg.run_id != self.run_id or msg.game > self.game)
            ):  # steps of a run or game we were never started on, with us in it
                self.behind = (msg.run_id, msg.game)
            raise
        if self.name not in msg.active or msg.t < self.next_t or self.name not in msg.states:
            self.stats.ignored_steps += 1
            return None
        if (s := msg.states[self.name]) >= self.model_sizes[0]:
            self.stats.bad_states += 1
            raise RemoteProtocolError("a state outside this agent's model",
                                      field=f"b.states.{self.name}",
                                      expected=f"< {self.model_sizes[0]}", got=s)  # fmt: skip
        self.next_t = msg.t + 1
        self.stats.acted += 1
        action = brain.act(msg)
        return self._sign(Action(msg.run_id, msg.game, msg.t, self.name, int(action)))
