"""The mentor part of an agent: selfish acceptance (Alg. 2), trust, demonstration.

A mentor answers an offer only if its trust strategy still deals with that observer,
it is not already demonstrating this game, and the two-phase re-plan with the payment
passes the observer's cell often enough. On acceptance it executes that plan: to the
cell, then its own policy. Settlements tell it who honored and who cheated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mdp.learner import ModelLearner
from mentor_agent.acceptance import Decision, decide
from mentor_agent.settings import MentorSettings
from mentor_agent.trust import TrustBook, TrustStrategy
from protocol.messages import Offer, OfferReply, PublicModel, Reason, Settlement


@dataclass(slots=True)
class _Plan:
    contract_id: str
    cell: int
    decision: Decision
    passed: bool = False


class MentorRole:
    """Answers offers and, when it has accepted one, decides the agent's actions."""

    def __init__(
        self,
        name: str,
        model: PublicModel,
        learner: ModelLearner,
        trust: TrustStrategy,
        settings: MentorSettings,
    ) -> None:
        self.name = name
        self.model = model
        self.learner = learner
        self.settings = settings
        self.trust = TrustBook(trust)
        self.game = -1
        self.state = -1
        self.plan: _Plan | None = None

    def game_start(self, game: int, state: int) -> None:
        self.game, self.state, self.plan = game, state, None

    def _invalid(self, offer: Offer) -> str:
        m = self.model
        if offer.mentor != self.name:
            return f"offer.mentor is {offer.mentor!r}, not this mentor"
        if offer.game != self.game:
            return f"offer.game is {offer.game}, the current game is {self.game}"
        if offer.s_m != self.state:
            return f"offer.s_m is {offer.s_m}, this mentor is in state {self.state}"
        if not 0 <= offer.cell < m.n_cells:
            return f"offer.cell must be in [0, {m.n_cells}), got {offer.cell}"
        if not (math.isfinite(offer.price) and offer.price > 0):
            return f"offer.price must be a finite number > 0, got {offer.price!r}"
        return ""

    def answer(self, offer: Offer, rng: np.random.Generator) -> OfferReply:
        """Alg. 2 for one offer (:meth:`answer_all` of a round of one)."""
        return self.answer_all([offer], rng)[0]

    def answer_all(self, offers: Sequence[Offer], rng: np.random.Generator) -> list[OfferReply]:
        """One round's offers to this mentor, answered together: each passes the trust and
        availability checks and Alg. 2 on its own, and of those it would accept the mentor
        takes the best one — the highest value of its two-phase re-plan at its state,
        payment included (ties: the world's order) — and answers the others ``busy``. It
        sells one visit per game: once it accepted, every later offer is ``busy``."""
        replies: list[OfferReply | None] = []
        acceptable: list[tuple[float, int, Decision]] = []
        for i, offer in enumerate(offers):
            early = self._screen(offer, rng)
            if early is not None:
                replies.append(OfferReply(offer, False, early))
                continue
            decision = self._decide(offer, rng)
            if not decision.accept:
                replies.append(OfferReply(offer, False, Reason.PRICE_TOO_LOW))
                continue
            replies.append(None)
            acceptable.append((decision.value, -i, decision))
        chosen = -1
        if acceptable:
            _, neg_index, decision = max(acceptable, key=lambda x: (x[0], x[1]))
            chosen = -neg_index
            best = offers[chosen]
            self.plan = _Plan(best.contract_id, best.cell, decision)
        taken = OfferReply  # acceptable: the chosen one is accepted, the others busy
        return [
            r if r is not None
            else taken(o, True, Reason.ACCEPTED) if i == chosen
            else taken(o, False, Reason.BUSY)
            for i, (o, r) in enumerate(zip(offers, replies, strict=True))
        ]  # fmt: skip

    def _screen(self, offer: Offer, rng: np.random.Generator) -> Reason | None:
        """Why an offer is declined before Alg. 2 (None: it goes to Alg. 2)."""
        if not self.settings.responds:
            return Reason.IGNORES_OFFERS
        if self._invalid(offer):  # the world forwards only valid offers: a defence in depth
            return Reason.INVALID
        if self.plan is not None:
            return Reason.BUSY
        if not self.trust.will_negotiate(offer.observer, rng):
            return Reason.DISTRUST
        return None

    def _decide(self, offer: Offer, rng: np.random.Generator) -> Decision:
        """Alg. 2: re-plan with the payment on the offer's cell, then rollouts (or exact)."""
        m = self.model
        target = (np.arange(m.n_states) % m.n_cells) == offer.cell
        decision = decide(
            self.learner.mean_model(),
            m.R,
            m.gamma,
            target,
            offer.price,
            offer.s_m,
            horizon=m.max_steps,
            mode=self.settings.acceptance,
            fraction=self.settings.accept_fraction,
            n_rollouts=self.settings.rollouts,
            rng=rng,
            policy0=self.learner.policy,
        )
        return decision

    def action(self, s: int) -> int | None:
        """The demonstration's action at ``s``, or None once the cell has been passed."""
        plan = self.plan
        if plan is None or plan.passed:
            return None
        if s % self.model.n_cells == plan.cell:
            plan.passed = True  # payment earned: from here on, its own policy
            return None
        return int(plan.decision.policy[s])

    def settlement(self, msg: Settlement) -> None:
        for st in msg.settled:
            if st.contract.mentor == self.name:
                self.trust.record(st.contract.observer, st.outcome)
