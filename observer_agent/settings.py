"""The observer's settings: the ``[agents.observer]`` table (docs/PROTOCOL.md §4.2).

One frozen msgspec Struct is the schema, the defaults and the documentation of every key
(a ``#:`` comment per field). The defaults are the paper's where it gives one.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Annotated, Literal

import msgspec
import numpy as np
import numpy.typing as npt

from mdp.registry import UnknownNameError
from observer_agent.pricing import PricingConfig
from observer_agent.vod import NormalGamma
from protocol.errors import InvalidValueError, field_error, param_error
from protocol.messages import MAX_OFFERS_PER_GAME
from protocol.negotiation import Scalar

Positive = Annotated[float, msgspec.Meta(gt=0.0, le=1e300)]
MAX_SAMPLES = 1_000_000  # Monte Carlo samples: beyond, one VOD would take GiBs (Alg. 1)
MAX_MODELS = 10_000  # sampled transition models of the regret: each one is an MDP solve
if TYPE_CHECKING:
    from observer_agent.honesty import HonestyStrategy

TargetKind = Literal["start", "goal", "relevance"]
PricingKind = Literal["bayes", "regret"]
ScaleKind = Literal["fixed", "domain"]
AskKind = Literal["regret", "learned"]
FreeVisitKind = Literal["pay", "discount", "skip"]


class ObserverSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """How an observer learns from mentors, prices demonstrations and pays for them."""

    #: learn from mentors' state histories with the augmented backup (Eq. 2)
    imitate: bool = True
    #: make offers at the start of each game (Alg. 1); false: watch only
    offers: bool = True
    #: price demonstrations by Bayesian VOD (Eq. 7) or by policy regret (Eq. 3)
    pricing: PricingKind = "bayes"
    #: across-game discount δ of the VOD and the regret (Eqs. 3 and 7), in [0, 1)
    delta: Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)] = 0.9
    #: Monte Carlo samples N of Alg. 1
    vod_samples: Annotated[int, msgspec.Meta(ge=1, le=MAX_SAMPLES)] = 2000
    #: transition models K sampled from the Dirichlet counts for the policy regret (Eq. 3)
    regret_models: Annotated[int, msgspec.Meta(ge=1, le=MAX_MODELS)] = 20
    #: what an offer buys a visit of: "start" = the observer's own state (Alg. 1), "goal"
    #: = its best-reward cell in territory it does not know (observer_agent.brain.goal_states),
    #: "relevance" = the state and the mentor of highest relevance (Eq. 15),
    #: P(s | π_m from s_o)·VOD(s), each mentor's chain drawn from its Dirichlet (footnote 2;
    #: observer_agent.relevance), offered only where that relevance exceeds what the
    #: observer expects to learn there alone (the paper's §"Relevance")
    target: TargetKind = "start"
    #: Dirichlet mass c of the random-action chain Q in each row of a sampled mentor
    #: chain (target = "relevance"): Dir(counts(s, ·) + c·Q(·|s))
    relevance_prior: Positive = 1.0
    #: whom to ask, among the mentors present: "regret" = the one with the largest policy
    #: regret at the state the offer is for (Eq. 14); "learned" = that regret times the
    #: mentor's posterior probability of selling (Beta(1, 1) prior on accepted vs. not;
    #: every refusal, silence or timeout counts against it, except a price_too_low that
    #: the observer answers with a higher probe), so a mentor that never sells stops
    #: getting every offer and the next best is tried
    ask: AskKind = "regret"
    #: the mentors this observer may make offers to (it still watches and imitates every
    #: mentor); empty: every mentor present (the paper). Names must be mentors of the
    #: experiment
    ask_only: tuple[str, ...] = ()
    #: a visit the mentor's own route makes anyway: "pay" for it in full (Alg. 1 as
    #: printed); "discount" = pay only for the extra probability of the visit, the price
    #: ceiling times 1 − h, h = the probability that the mentor's estimated chain P_m
    #: from its state reaches the offered state within max_steps; "skip" = no offer
    #: when h ≥ 1/2
    free_visits: FreeVisitKind = "pay"
    #: Dirichlet pseudo-count mass c on each row of the mentor chain P_m that Eq. 2 plans
    #: with: P_m(·|s) = (counts + c·Q(·|s)) / (n + c), Q = the observer's own model under a
    #: uniformly random action, so following a path seen once is worth less than one seen
    #: often (Price & Boutilier's mentor model with a prior); 0 = the ML estimate
    mentor_prior: Annotated[float, msgspec.Meta(ge=0.0, le=1e300)] = 0.0
    #: offers the observer may make to one mentor per game (1: one offer; more: probes
    #: that bisect upward after a price_too_low)
    probes: Annotated[int, msgspec.Meta(ge=1, le=MAX_OFFERS_PER_GAME)] = 1
    #: normal-gamma prior mean μ0 of V_m(s) (Eqs. 6, 10): a number (0 as in the paper), or
    #: "observer" (empirical Bayes): until the mentor is seen at s, μ0(s) is the observer's
    #: own E_Dir[V̂_o(s)], so the policy regret (Eq. 3) starts at 0
    ng_mu0: float | Literal["observer"] = 0.0
    #: normal-gamma prior λ of V_m(s) (Eqs. 6, 10-13), > 0
    ng_lambda: Positive = 1.0
    #: normal-gamma prior α (> 0.5: a finite VOD)
    ng_alpha: Annotated[float, msgspec.Meta(gt=0.5, le=1e300)] = 2.0
    #: normal-gamma prior β (a rate), > 0
    ng_beta: Positive = 1.0
    #: units of the normal-gamma prior and of the bisection's absolute tolerances:
    #: "domain" = the domain's reward range u = max R − min R (1 if 0): μ0·u, β·u², so
    #: rewards ×c give every VOD and price ×c and change no decision; "fixed" = absolute
    #: reward units (the paper gives no values; this project's first version)
    ng_scale: ScaleKind = "domain"
    #: the honesty strategy (`ail list honesty`) that decides to pay or to cheat
    honesty: str = "honest"
    #: its parameters (e.g. {q = 0.3} for cheat_with_probability)
    honesty_params: dict[str, Scalar] = {}

    def __post_init__(self) -> None:
        if isinstance(self.ng_mu0, float) and not math.isfinite(self.ng_mu0):
            raise field_error(
                "ng_mu0", f'expected a finite number or "observer", got {self.ng_mu0}'
            )
        try:  # an unknown strategy or parameter fails here, before any game
            self.make_honesty()
        except (UnknownNameError, TypeError) as err:  # no such strategy, or not one
            raise field_error("honesty", str(err)) from None
        except InvalidValueError as err:
            raise param_error("honesty_params", err) from None

    def make_honesty(self) -> HonestyStrategy:
        """A fresh honesty strategy built from ``honesty`` and ``honesty_params``."""
        from observer_agent.honesty import make

        return make(self.honesty, **self.honesty_params)

    @property
    def prior(self) -> NormalGamma:
        """The normal-gamma prior of V_m(s); μ0 = 0 where it is re-centred (``observer``)."""
        mu0 = 0.0 if self.ng_mu0 == "observer" else float(self.ng_mu0)
        return NormalGamma(mu0, self.ng_lambda, self.ng_alpha, self.ng_beta)

    def reward_scale(self, R: npt.ArrayLike) -> float:
        """u: 1 under ``ng_scale = "fixed"``; else max R − min R over the states of ``R``
        (1 if 0): the brain passes the rewards of the states it can reach only."""
        if self.ng_scale == "fixed":
            return 1.0
        r = np.asarray(R, dtype=np.float64)
        u = float(r.max() - r.min()) if r.size else 0.0
        if not math.isfinite(u):
            raise ValueError(f"the reward range must be finite, got {u}")
        return u if u > 0.0 else 1.0

    def prior_for(self, R: npt.ArrayLike) -> NormalGamma:
        """:attr:`prior` in the units of ``reward_scale(R)``: μ0·u, β·u² (λ, α unitless)."""
        u = self.reward_scale(R)
        if u == 1.0:
            return self.prior
        p = self.prior
        return NormalGamma(p.mu0 * u, p.lam, p.alpha, p.beta * u * u)

    @property
    def pricing_config(self) -> PricingConfig:
        return PricingConfig()

    def pricing_config_for(self, R: npt.ArrayLike) -> PricingConfig:
        """:attr:`pricing_config` with its absolute tolerances (``abs_tol``, ``min_offer``,
        in reward units) times ``reward_scale(R)``."""
        cfg = self.pricing_config
        u = self.reward_scale(R)
        if u == 1.0:
            return cfg
        return dataclasses.replace(cfg, abs_tol=cfg.abs_tol * u, min_offer=cfg.min_offer * u)
