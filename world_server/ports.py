"""How the world's game loop talks to its agents: one small port interface, its transports.

The game loop (``world_server.game``) only ever calls an ``AgentHub``, one batched call
per phase (every agent's action of a step at once, every mentor's proposals of a
negotiation round at once), so a networked hub needs one round trip per phase.

- :class:`InProcessHub` calls the brains directly (``ail sim``, most tests);
- ``world_server.wire.LoopbackHub`` passes every message through the codec as bytes to
  the agents' own protocol endpoints, in this process (h11's ``ConnectionPair``);
- ``world_server.node.ZenohHub`` sends the same bytes to other processes (``ail run``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

from protocol.messages import (
    Answers,
    GameEnd,
    GameEndReply,
    GameStart,
    Offer,
    OfferReply,
    Proposals,
    RunStart,
    Settlement,
    StepRequest,
    Welcome,
    WorldEvent,
)

if TYPE_CHECKING:
    from agent.brain import Brain


@dataclass(frozen=True, slots=True)
class Departure:
    """An agent's process lost during a run (its liveliness token went), seated again, or
    ``silent``: in the run (its token held) but leaving a request or a step of the game
    without a valid answer (said once per run: a process that died while another held its
    token, or one that stopped answering, loses the run's data as surely as a lost one).

    ``game`` is the game being played (or, for a return, the first game it plays again);
    -1: before the run's first game.
    """

    agent: str
    run_id: str
    game: int
    what: Literal["lost", "rejoined", "silent"]


class RunStoppedError(RuntimeError):
    """A hub stops the run early: an agent was lost and the policy is to stop."""


class AgentHub(Protocol):
    """The world's view of all its agents."""

    @property
    def departures(self) -> Sequence[Departure]:
        """Every agent lost and seated again so far, in order (a run with one is degraded)."""

    def welcome(self, run: RunStart, msgs: Mapping[str, Welcome]) -> None:
        """A (condition, seed) begins: announce it, deliver each agent its Welcome."""

    def game_start(self, msg: GameStart) -> dict[str, tuple[Offer, ...]]:
        """Announce a game; every agent replies with its first offers (maybe none)."""

    def propose(self, msgs: Mapping[str, Proposals]) -> dict[str, tuple[OfferReply, ...]]:
        """Each mentor's proposals of a round; its answers (missing: none came in time)."""

    def answer(self, msgs: Mapping[str, Answers]) -> dict[str, tuple[Offer, ...]]:
        """Each observer the answers to its offers; its further offers (maybe none)."""

    def step(self, msg: StepRequest) -> dict[str, int]:
        """Collect the actions of ``msg.active`` (a missing one is the world's no-op)."""

    def game_end(self, msg: GameEnd) -> dict[str, GameEndReply]:
        """Hand out histories; collect the payments agents make."""

    def settlement(self, msg: Settlement) -> None:
        """Tell every agent how this game's contracts were settled."""

    def monitor(self, msg: WorldEvent) -> None:
        """See a world event as it happens (a networked hub publishes it for watchers)."""

    def close(self) -> None:
        """Release the agents of this (condition, seed)."""


class InProcessHub:
    """Agents as brains in this process: every call is a direct method call."""

    def __init__(self, brains: Mapping[str, Brain]) -> None:
        self.brains = dict(brains)
        self.departures: tuple[Departure, ...] = ()  # nothing is lost in one process

    def welcome(self, run: RunStart, msgs: Mapping[str, Welcome]) -> None:
        for name, brain in self.brains.items():
            brain.welcome(msgs[name])

    def game_start(self, msg: GameStart) -> dict[str, tuple[Offer, ...]]:
        return {name: brain.game_start(msg) for name, brain in self.brains.items()}

    def propose(self, msgs: Mapping[str, Proposals]) -> dict[str, tuple[OfferReply, ...]]:
        return {m: self.brains[m].answer_offers(p) for m, p in msgs.items()}

    def answer(self, msgs: Mapping[str, Answers]) -> dict[str, tuple[Offer, ...]]:
        return {o: self.brains[o].offers_answered(a) for o, a in msgs.items()}

    def step(self, msg: StepRequest) -> dict[str, int]:
        return {name: self.brains[name].act(msg) for name in msg.active}

    def game_end(self, msg: GameEnd) -> dict[str, GameEndReply]:
        return {name: brain.game_end(msg) for name, brain in self.brains.items()}

    def settlement(self, msg: Settlement) -> None:
        for brain in self.brains.values():
            brain.settlement(msg)

    def monitor(self, msg: WorldEvent) -> None:
        """Nobody watches an in-process run live: its events go to events.jsonl only."""

    def close(self) -> None:
        self.brains.clear()
