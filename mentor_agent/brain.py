"""The mentor part of an agent: selfish acceptance (Alg. 2), trust, demonstration.

A mentor answers an offer only if its trust strategy still deals with that observer,
it is not already demonstrating this game, and the two-phase re-plan with the payment
passes the observer's cell often enough. On acceptance it executes that plan: to the
cell, then its own policy. Settlements tell it who honored and who cheated.
"""

from __future__ import annotations

import math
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
        self.last_reach = math.nan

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
        """Alg. 2, after the trust and availability checks."""
        if not self.settings.responds:
            return OfferReply(offer, False, Reason.IGNORES_OFFERS)
        if self._invalid(offer):  # the world forwards only valid offers: a defence in depth
            return OfferReply(offer, False, Reason.INVALID)
        if self.plan is not None:
            return OfferReply(offer, False, Reason.BUSY)
        if not self.trust.will_negotiate(offer.observer, rng):
            return OfferReply(offer, False, Reason.DISTRUST)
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
        self.last_reach = decision.reach
        if not decision.accept:
            return OfferReply(offer, False, Reason.PRICE_TOO_LOW)
        self.plan = _Plan(offer.contract_id, offer.cell, decision)
        return OfferReply(offer, True, Reason.ACCEPTED)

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
