"""An agent's brain: the interface every transport drives, and the composite agent.

A brain never touches a socket, a clock or global randomness (h11's ``Connection``): a
transport calls these methods with decoded messages and sends back what they return.
The in-process hub (``ail sim``) calls them directly; the agent's protocol endpoint
(``agent.endpoint``) does so for bytes, under Zenoh (``ail run``) or in process.

:class:`Brain` does nothing by default (it neither offers nor accepts); :class:`Agent`,
the brain every shipped agent runs, plans with a model-based learner (``mdp.learner``)
and adds an observer part (``observer_agent.brain``: imitate, price, pay), a mentor part
(``mentor_agent.brain``: accept, demonstrate) or both (fig4, flags).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np

from agent.settings import AgentConfig
from mdp.learner import ModelLearner, SupportKind, neighbour_support
from mdp.model import Transitions
from mdp.registry import REGISTRY, UnknownNameError
from mentor_agent.brain import MentorRole
from observer_agent.brain import ObserverRole
from observer_agent.empirical import EmpiricalPriorObserver
from protocol.messages import (
    Answers,
    GameEnd,
    GameEndReply,
    GameStart,
    Offer,
    OfferReply,
    Proposals,
    PublicModel,
    Reason,
    Settlement,
    StepRequest,
    Welcome,
)

__all__ = ["Agent", "Brain", "brain_class", "build_agent", "candidate_support"]


def candidate_support(model: PublicModel, kind: SupportKind) -> Transitions:
    """The candidate successors an agent's Dirichlet prior sits on (``learner.support``):
    the map's geometry as the world sends it (``"map"``), or the grid's 4-neighbourhood
    built from the public cells alone, warp destinations unknown (``"neighbours"``)."""
    if kind == "map":
        return model.support
    return neighbour_support(
        model.cells, model.shape, model.cell_bit, model.terminal, model.n_actions
    )


class Brain:
    """Base class: an agent that neither offers nor accepts, and must say how it acts."""

    def __init__(self, name: str) -> None:
        self.name = name

    def welcome(self, msg: Welcome) -> None:
        """A (condition, seed) begins: the public model, the agent's seed and settings."""

    def game_start(self, msg: GameStart) -> tuple[Offer, ...]:
        """A game begins; an observer returns its first offers (Alg. 1)."""
        return ()

    def answer_offers(self, msg: Proposals) -> tuple[OfferReply, ...]:
        """A mentor's answer to each proposed offer, in order (Alg. 2)."""
        return tuple(OfferReply(o, False, Reason.IGNORES_OFFERS) for o in msg.offers)

    def offers_answered(self, msg: Answers) -> tuple[Offer, ...]:
        """The answers to an observer's offers; it may offer again (probes of Alg. 1)."""
        return ()

    def act(self, msg: StepRequest) -> int:
        """The action for this agent's current state in ``msg.states``."""
        raise NotImplementedError

    def game_end(self, msg: GameEnd) -> GameEndReply:
        """The game's state histories; an observer returns the payments it makes."""
        return GameEndReply(msg.run_id, msg.game, self.name)

    def settlement(self, msg: Settlement) -> None:
        """The ledger's verdict on this game's contracts (a mentor's trust learns here)."""


class Agent(Brain):
    """The brain an agent process (or ``ail sim``) runs for one configured agent."""

    def __init__(self, cfg: AgentConfig) -> None:
        super().__init__(cfg.name)
        self.cfg = cfg
        self._model: PublicModel | None = None
        self._learner: ModelLearner | None = None
        self.observer: ObserverRole | None = None
        self.mentor: MentorRole | None = None
        self.rng = np.random.default_rng(0)
        self.actions: dict[int, int] = {}  # step t -> the action taken, this game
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
        ls = cfg.learner
        self._learner = ModelLearner(
            support=candidate_support(m, ls.support),
            R=m.R,
            terminal=m.terminal,
            gamma=m.gamma,
            prior=ls.prior,
            known=m.known,
            known_rows=m.known_rows,
            known_strength=ls.known_strength,
            # a pure mentor follows its optimal policy; anyone who learns explores
            epsilon=ls.epsilon if cfg.observes else 0.0,
            tie_rank=self.rng.random((m.n_states, m.n_actions)),
            prior_stay=ls.prior_stay,
        )
        self.observer = self.mentor = None
        if cfg.observes:
            mentors = [p for p, kind in sorted(msg.peers.items()) if kind.mentors]
            obs = cfg.observer
            role = EmpiricalPriorObserver if obs.ng_mu0 == "observer" else ObserverRole
            self.observer = role(
                self.name, m, self._learner, obs.make_honesty(), obs, mentors, msg.n_games
            )
        if cfg.mentors:
            self.mentor = MentorRole(
                self.name, m, self._learner, cfg.mentor.make_trust(), cfg.mentor
            )

    def game_start(self, msg: GameStart) -> tuple[Offer, ...]:
        self.actions = {}
        self.start = msg.states[self.name]
        if self.mentor is not None:
            self.mentor.game_start(msg.game, self.start)
        if self.observer is not None:
            return self.observer.game_start(msg.game, msg.states, self.rng)
        return ()

    def answer_offers(self, msg: Proposals) -> tuple[OfferReply, ...]:
        if self.mentor is None:
            return super().answer_offers(msg)
        return tuple(self.mentor.answer_all(msg.offers, self.rng))

    def offers_answered(self, msg: Answers) -> tuple[Offer, ...]:
        if self.observer is None:
            return ()
        return tuple(o for r in msg.replies for o in self.observer.offer_answered(r))

    def act(self, msg: StepRequest) -> int:
        s = msg.states[self.name]
        planned = self.mentor.action(s) if self.mentor is not None else None
        a = self.learner.act(s, self.rng) if planned is None else planned
        self.actions[msg.t] = a
        return a

    def game_end(self, msg: GameEnd) -> GameEndReply:
        if self.observer is None:
            return super().game_end(msg)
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
        return GameEndReply(msg.run_id, msg.game, self.name, transfers, dict(obs.metrics), maps)

    def settlement(self, msg: Settlement) -> None:
        if self.mentor is not None:
            self.mentor.settlement(msg)


REGISTRY.add("brain", "agent", Agent, "The shipped agent: learner, observer and mentor parts.")


def brain_class(name: str) -> Callable[[AgentConfig], Brain]:
    """What builds the brain ``name`` (``AgentConfig.brain``) from an agent's table: a
    Brain subclass whose constructor takes it (or a function returning one); ValueError
    if ``name`` names nothing of the kind."""
    try:
        obj = REGISTRY.get("brain", name)
    except UnknownNameError as err:
        raise ValueError(str(err)) from None
    if (isinstance(obj, type) and not issubclass(obj, Brain)) or not callable(obj):
        raise ValueError(f"brain {name!r} is {obj!r}, not a subclass of agent.brain.Brain")
    return cast("Callable[[AgentConfig], Brain]", obj)


def build_agent(cfg: AgentConfig) -> Brain:
    """The brain for one configured agent (its ``brain``, built with its table)."""
    brain = brain_class(cfg.brain)(cfg)
    if not isinstance(brain, Brain):
        raise TypeError(f"brain {cfg.brain!r} built {brain!r}, not an agent.brain.Brain")
    return brain
