"""The interface every agent brain offers to a transport (sans-I/O, as h11's Connection).

A brain never touches a socket, a clock or global randomness: a transport calls these
methods with decoded messages and sends back what they return. The in-process hub
(``ail sim``) calls them directly; the Zenoh shells (``ail run``) decode, call, encode.
A brain may hold an observer part, a mentor part or both (fig4, flags), so every method
has a do-nothing default here.
"""

from __future__ import annotations

from collections.abc import Callable

from protocol.messages import (
    GameEnd,
    GameEndReply,
    GameStart,
    Negotiated,
    Offer,
    OfferReply,
    Reason,
    Settlement,
    StepRequest,
    Welcome,
)


class Brain:
    """Base class: an agent that neither offers nor accepts, and must say how it acts."""

    name: str

    def __init__(self, name: str) -> None:
        self.name = name

    def welcome(self, msg: Welcome) -> None:
        """Join: the public model and the agent's seed."""

    def game_start(self, msg: GameStart) -> tuple[Offer, ...]:
        """A game begins; an observer returns its first offers (Alg. 1)."""
        return ()

    def offer_answered(self, offer: Offer, reply: OfferReply) -> tuple[Offer, ...]:
        """An offer was answered; an observer may probe again within the same game."""
        return ()

    def answer_offer(self, offer: Offer) -> OfferReply:
        """A mentor's answer to an offer (Alg. 2)."""
        return OfferReply(offer.contract_id, False, Reason.IGNORES_OFFERS)

    def act(self, msg: StepRequest) -> int:
        """The action for this agent's current state in ``msg.states``."""
        raise NotImplementedError

    def game_end(self, msg: GameEnd) -> GameEndReply:
        """The game's state histories; an observer returns the payments it makes."""
        return GameEndReply(self.name)

    def settlement(self, msg: Settlement) -> None:
        """The ledger's verdict on this game's contracts (a mentor's trust learns here)."""


MAX_OFFERS_PER_GAME = 64  # a runaway prober is cut off, whatever its configuration


def negotiate(
    first: tuple[Offer, ...],
    deliver: Callable[[Offer], OfferReply],
    answered: Callable[[Offer, OfferReply], tuple[Offer, ...]],
) -> tuple[Negotiated, ...]:
    """Run one game's negotiation of an observer: offer, answer, maybe probe again.

    ``deliver`` carries one offer to its mentor and returns the answer (a direct call in
    process; a Zenoh query between processes, where a timeout becomes a rejection with
    ``Reason.TIMEOUT``); ``answered`` is the observer's ``offer_answered``. The order of
    offers is the observer's, so both transports see the same sequence.
    """
    done: list[Negotiated] = []
    pending = list(first)
    while pending and len(done) < MAX_OFFERS_PER_GAME:
        offer = pending.pop(0)
        reply = deliver(offer)
        done.append(Negotiated(offer, reply))
        pending.extend(answered(offer, reply))
    return tuple(done)
