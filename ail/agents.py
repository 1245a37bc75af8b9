"""One agent brain from its config: a learner plus an observer part, a mentor part or both.

Every agent plans with a model-based learner (``mdp.learner``). An observer part
(``observer_agent.brain``) imitates, prices and pays; a mentor part
(``mentor_agent.brain``) answers offers and demonstrates. The machine-shop and flags
agents have both. This composite is the only thing a transport hosts.
"""

from __future__ import annotations

import numpy as np

from ail.config import AgentConfig
from mdp.learner import ModelLearner
from mentor_agent.brain import MentorRole, MentorSettings
from mentor_agent.trust import make as make_trust
from observer_agent.brain import ObserverRole, ObserverSettings
from observer_agent.empirical import EmpiricalPriorObserver
from observer_agent.honesty import make as make_honesty
from observer_agent.pricing import PricingConfig
from observer_agent.vod import NormalGamma
from protocol.brain import Brain
from protocol.messages import (
    GameEnd,
    GameEndReply,
    GameStart,
    Offer,
    OfferReply,
    PublicModel,
    Reason,
    Settlement,
    StepRequest,
    Welcome,
)


def observer_settings(cfg: AgentConfig) -> ObserverSettings:
    return ObserverSettings(
        imitate=cfg.imitate,
        offers=cfg.offers,
        delta=cfg.delta,
        regret_models=cfg.regret_models,
        # "observer": μ0 is re-centred on the observer's own value (EmpiricalPriorObserver)
        prior=NormalGamma(
            0.0 if cfg.ng_mu0 == "observer" else float(cfg.ng_mu0),
            cfg.ng_lambda,
            cfg.ng_alpha,
            cfg.ng_beta,
        ),
        pricing=PricingConfig(
            pricing=cfg.pricing, n_samples=cfg.vod_samples, probes_per_game=cfg.probes
        ),
        target=cfg.target,
        mentor_prior=cfg.mentor_prior,
    )


def mentor_settings(cfg: AgentConfig) -> MentorSettings:
    return MentorSettings(
        responds=cfg.responds,
        acceptance=cfg.acceptance,
        rollouts=cfg.rollouts,
        accept_fraction=cfg.accept_fraction,
    )


class Agent(Brain):
    """The brain an agent process (or ``ail sim``) runs."""

    def __init__(self, cfg: AgentConfig) -> None:
        super().__init__(cfg.name)
        self.cfg = cfg
        # fail at construction, not mid-run, on a bad strategy name or parameter
        self._honesty = make_honesty(cfg.honesty, **cfg.honesty_params)
        self._trust = make_trust(cfg.trust, **cfg.trust_params)
        self._model: PublicModel | None = None
        self._learner: ModelLearner | None = None
        self.observer: ObserverRole | None = None
        self.mentor: MentorRole | None = None
        self.rng = np.random.default_rng(0)
        self.actions: list[int] = []
        self.start = -1

    @property
    def model(self) -> PublicModel:
        if self._model is None:
            raise RuntimeError(f"agent {self.name!r} has not been welcomed yet")
        return self._model

    @property
    def learner(self) -> ModelLearner:
        if self._learner is None:
            raise RuntimeError(f"agent {self.name!r} has not been welcomed yet")
        return self._learner

    def welcome(self, msg: Welcome) -> None:
        m, cfg = msg.model, self.cfg
        self._model = m
        self.rng = np.random.default_rng(msg.seed)
        self._learner = ModelLearner(
            support=m.support,
            R=m.R,
            terminal=m.terminal,
            gamma=m.gamma,
            prior=cfg.prior,
            known=m.known,
            known_rows=m.known_rows,
            known_strength=cfg.known_strength,
            # a pure mentor follows its optimal policy; anyone who learns explores
            epsilon=cfg.epsilon if cfg.observes else 0.0,
            tie_rank=self.rng.random((m.n_states, m.n_actions)),
            prior_stay=cfg.prior_stay,
        )
        if cfg.observes:
            mentors = [p for p, kind in sorted(msg.peers.items()) if kind in ("mentor", "both")]
            role = EmpiricalPriorObserver if cfg.ng_mu0 == "observer" else ObserverRole
            self.observer = role(
                self.name,
                m,
                self._learner,
                self._honesty.clone(),
                observer_settings(cfg),
                mentors,
                msg.n_games,
            )
        if cfg.mentors:
            self.mentor = MentorRole(
                self.name, m, self._learner, self._trust.clone(), mentor_settings(cfg)
            )

    def game_start(self, msg: GameStart) -> tuple[Offer, ...]:
        self.actions = []
        self.start = msg.states[self.name]
        if self.mentor is not None:
            self.mentor.game_start(msg.game, self.start)
        if self.observer is not None:
            return self.observer.game_start(msg.game, msg.states, self.rng)
        return ()

    def offer_answered(self, offer: Offer, reply: OfferReply) -> tuple[Offer, ...]:
        if self.observer is None:
            return ()
        return self.observer.offer_answered(offer, reply)

    def answer_offer(self, offer: Offer) -> OfferReply:
        if self.mentor is None:
            return OfferReply(offer.contract_id, False, Reason.IGNORES_OFFERS)
        return self.mentor.answer(offer, self.rng)

    def act(self, msg: StepRequest) -> int:
        s = msg.states[self.name]
        planned = self.mentor.action(s) if self.mentor is not None else None
        a = self.learner.act(s, self.rng) if planned is None else planned
        self.actions.append(a)
        return a

    def game_end(self, msg: GameEnd) -> GameEndReply:
        if self.observer is None:
            return GameEndReply(self.name)
        obs = self.observer
        self.learner.observe(msg.histories.get(self.name, ()), self.actions)
        obs.learn(msg)
        transfers = obs.payments(msg, self.rng)
        obs.replan()
        maps: dict[str, tuple[float, ...]] = {}
        if msg.record:
            maps = {
                k: tuple(float(x) for x in v)
                for k, v in obs.state_maps(self.rng, self.start).items()
            }
        return GameEndReply(self.name, transfers, dict(obs.metrics), maps)

    def settlement(self, msg: Settlement) -> None:
        if self.mentor is not None:
            self.mentor.settlement(msg)


def build_agent(cfg: AgentConfig) -> Agent:
    """The brain for one configured agent."""
    return Agent(cfg)
