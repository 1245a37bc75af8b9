"""How the world's game loop talks to its agents: one small port interface, two transports.

The game loop (``world_server.game``) only ever calls an ``AgentHub``. ``InProcessHub``
calls brains directly (``ail sim`` and most tests — h11's ``ConnectionPair`` idea); the
Zenoh hub sends the same messages to separate processes (``ail run``). Calls are batched
per phase (all agents' actions for one step at once) so a networked hub can do one round
trip per step.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

from protocol.brain import Brain, negotiate
from protocol.messages import (
    GameEnd,
    GameEndReply,
    GameReady,
    GameStart,
    Offer,
    OfferReply,
    Reason,
    Settlement,
    StepRequest,
    Welcome,
)


class AgentHub(Protocol):
    """The world's view of all its agents."""

    def welcome(self, msgs: Mapping[str, Welcome]) -> None:
        """Deliver each agent its join information."""

    def game_start(self, msg: GameStart) -> dict[str, GameReady]:
        """Announce a game; observers negotiate; every agent reports ready."""

    def step(self, msg: StepRequest) -> dict[str, int]:
        """Collect the actions of ``msg.active`` (a missing one is the world's no-op)."""

    def game_end(self, msg: GameEnd) -> dict[str, GameEndReply]:
        """Hand out histories; collect the payments agents make."""

    def settlement(self, msg: Settlement) -> None:
        """Tell every agent how this game's contracts were settled."""

    def close(self) -> None:
        """Release the agents."""

    def monitor(self, condition: str, seed: int, event: Mapping[str, object]) -> None:
        """See a world event as it happens (a networked hub publishes it for watchers)."""


class InProcessHub:
    """Agents as brains in this process: every call is a direct method call."""

    def __init__(self, brains: Mapping[str, Brain]) -> None:
        self.brains = dict(brains)

    def _deliver(self, offer: Offer) -> OfferReply:
        mentor = self.brains.get(offer.mentor)
        if mentor is None or offer.mentor == offer.observer:
            return OfferReply(offer.contract_id, False, Reason.INVALID)
        return mentor.answer_offer(offer)

    def welcome(self, msgs: Mapping[str, Welcome]) -> None:
        for name, brain in self.brains.items():
            brain.welcome(msgs[name])

    def game_start(self, msg: GameStart) -> dict[str, GameReady]:
        # Every brain learns of the game first; only then do observers negotiate, so a
        # mentor answers offers knowing its own start (the Zenoh mentor waits likewise).
        first = {name: brain.game_start(msg) for name, brain in self.brains.items()}
        return {
            name: GameReady(
                name, negotiate(offers, self._deliver, self.brains[name].offer_answered)
            )
            for name, offers in first.items()
        }

    def step(self, msg: StepRequest) -> dict[str, int]:
        return {name: self.brains[name].act(msg) for name in msg.active}

    def game_end(self, msg: GameEnd) -> dict[str, GameEndReply]:
        return {name: brain.game_end(msg) for name, brain in self.brains.items()}

    def settlement(self, msg: Settlement) -> None:
        for brain in self.brains.values():
            brain.settlement(msg)

    def close(self) -> None:
        self.brains.clear()

    def monitor(self, condition: str, seed: int, event: Mapping[str, object]) -> None:
        """Nobody watches an in-process run live: its events go to events.jsonl only."""
