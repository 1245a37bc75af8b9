"""Experiment files: typed dataclasses that are the TOML schema and its documentation.

An experiment names a domain, its agents (each an observer, a mentor or both), the
conditions to compare (each a set of per-agent overrides, e.g. ``control`` makes the
mentor ignore offers) and the seeds. ``load_experiment`` accepts a shipped name or a
path; a bad file gets an error naming the key and the expected type.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ail.schema import ConfigError, build, to_table

Scalar = str | int | float | bool


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise ValueError(message)


@dataclass(frozen=True, slots=True)
class AgentConfig:
    """One agent of an experiment (one process under ``ail run``)."""

    #: unique name; also names its random stream and its ledger account
    name: str
    #: "observer" learns and buys demonstrations, "mentor" sells them, "both" does both
    kind: Literal["observer", "mentor", "both"]
    #: the domain role it plays (start cells, rewards, expertise); default: its name
    role: str = ""
    #: whose start cells the agent starts from (default: its own role's); fig2d's mentor
    #: starts where the observer does
    start_role: str = ""
    #: ε of ε-greedy exploration (the paper: 0.05)
    epsilon: float = 0.05
    #: Dirichlet pseudo-count for each geometrically possible successor of (s, a)
    prior: float = 0.1
    #: extra pseudo-count on "stays in place" for every (s, a): a prior belief that an
    #: untried move most likely does nothing
    prior_stay: float = 0.0
    #: pseudo-count mass of the τ rows the agent knows a priori (its expertise)
    known_strength: float = 1000.0
    #: learn from mentors' state histories with the augmented backup (Eq. 2)
    imitate: bool = True
    #: an observer makes offers at the start of each game (Alg. 1)
    offers: bool = True
    #: price demonstrations by Bayesian VOD (Eq. 7) or by policy regret (Eq. 3)
    pricing: Literal["bayes", "regret"] = "bayes"
    #: across-game discount δ of the VOD (Eqs. 3 and 7)
    delta: float = 0.9
    #: Monte Carlo samples N of Alg. 1
    vod_samples: int = 2000
    #: transition models K sampled from the Dirichlet counts for policy regret
    regret_models: int = 20
    #: what an offer buys a visit of: "start" = the observer's own state (Alg. 1), "goal"
    #: = its best-reward cell in territory it does not know (observer_agent.brain.goal_states)
    target: Literal["start", "goal"] = "start"
    #: Dirichlet pseudo-count mass c on each row of the mentor chain P_m that Eq. 2 plans
    #: with: P_m(·|s) = (counts + c·Q(·|s)) / (n + c), Q = the observer's own model under a
    #: uniformly random action, so following a path seen once is worth less than one seen
    #: often (Price & Boutilier's mentor model with a prior); 0 = the ML estimate
    mentor_prior: float = 0.0
    #: offers an observer may make per game (1: one offer; more: bisection probes)
    probes: int = 1
    #: normal-gamma prior mean μ0 of V_m(s) (Eqs. 6, 10): a number (0 as in the paper), or
    #: "observer" (empirical Bayes): until the mentor is seen at s, μ0(s) is the observer's
    #: own E_Dir[V̂_o(s)], so policy regret (Eq. 3) starts at 0 and only a demonstration
    #: moves it (with pricing = "regret" no first demonstration is ever worth buying)
    ng_mu0: float | Literal["observer"] = 0.0
    #: normal-gamma prior λ, α, β of V_m(s) (Eqs. 6, 10-13)
    ng_lambda: float = 1.0
    ng_alpha: float = 2.0
    ng_beta: float = 1.0
    #: the observer's honesty strategy (registry kind "honesty") and its parameters
    honesty: str = "honest"
    honesty_params: dict[str, Scalar] = field(default_factory=dict)
    #: a mentor answers offers; false is the paper's control (it ignores every offer)
    responds: bool = True
    #: Alg. 2 by simulated rollouts, or by the exact hitting probability of the same chain
    acceptance: Literal["rollouts", "exact"] = "rollouts"
    #: rollouts N of Alg. 2
    rollouts: int = 100
    #: accept when at least this fraction ε of rollouts reach s (Alg. 2; 0 < ε ≤ 1)
    accept_fraction: float = 0.5
    #: the mentor's trust strategy (registry kind "trust") and its parameters
    trust: str = "always_trust"
    trust_params: dict[str, Scalar] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check(
            bool(self.name) and self.name.isidentifier(),
            f"name must be an identifier, got {self.name!r}",
        )
        _check(0.0 <= self.epsilon <= 1.0, f"epsilon must be in [0, 1], got {self.epsilon}")
        _check(self.prior > 0, f"prior must be > 0, got {self.prior}")
        _check(self.known_strength > 0, f"known_strength must be > 0, got {self.known_strength}")
        _check(0.0 <= self.delta < 1.0, f"delta must be in [0, 1), got {self.delta}")
        _check(self.vod_samples >= 1, f"vod_samples must be >= 1, got {self.vod_samples}")
        _check(self.regret_models >= 1, f"regret_models must be >= 1, got {self.regret_models}")
        _check(
            math.isfinite(self.mentor_prior) and self.mentor_prior >= 0,
            f"mentor_prior must be a finite number >= 0, got {self.mentor_prior}",
        )
        _check(self.probes >= 1, f"probes must be >= 1, got {self.probes}")
        mu0 = self.ng_mu0
        _check(
            mu0 == "observer" or (not isinstance(mu0, str) and math.isfinite(mu0)),
            f'ng_mu0 must be a finite number or "observer", got {mu0!r}',
        )
        _check(self.ng_lambda > 0 and self.ng_beta > 0, "ng_lambda and ng_beta must be > 0")
        _check(self.ng_alpha > 0.5, f"ng_alpha must be > 0.5 (finite VOD), got {self.ng_alpha}")
        _check(self.rollouts >= 1, f"rollouts must be >= 1, got {self.rollouts}")
        _check(
            0.0 < self.accept_fraction <= 1.0,
            f"accept_fraction must be in (0, 1], got {self.accept_fraction}",
        )

    @property
    def domain_role(self) -> str:
        return self.role or self.name

    @property
    def starts_as(self) -> str:
        return self.start_role or self.domain_role

    @property
    def observes(self) -> bool:
        return self.kind in ("observer", "both")

    @property
    def mentors(self) -> bool:
        return self.kind in ("mentor", "both")


@dataclass(frozen=True, slots=True)
class ConditionConfig:
    """One arm of the comparison: per-agent overrides of the agents' settings."""

    #: the condition's name in games.csv (e.g. side_payments, control)
    name: str
    #: what this condition tests
    description: str = ""
    #: agent name -> {key: value} overriding that agent's settings
    agents: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ExperimentConfig:
    """An experiment: a domain, agents, conditions, seeds and game counts."""

    #: the experiment's name (results folder, summary)
    name: str
    #: a registered domain name or a path to a .map file
    domain: str
    #: games per (condition, seed)
    games: int
    #: the agents (at least one)
    agents: tuple[AgentConfig, ...]
    #: the conditions compared (default: one, "default", with no overrides)
    conditions: tuple[ConditionConfig, ...] = (ConditionConfig("default"),)
    #: what the experiment reproduces
    description: str = ""
    #: master seeds; each derives the seed of the world and of every agent
    seeds: tuple[int, ...] = (1,)
    #: step limit per game (the paper: 150)
    max_steps: int = 150
    #: within-game discount γ (the paper gives none; DESIGN.md: 0.95)
    gamma: float = 0.95
    #: probability that an action fails to one of the other three directions
    failure: float = 0.15
    #: opening balance of every agent's ledger account
    endowment: float = 1000.0
    #: per-state data to write (e.g. "state_values" for fig3) at these games (0-based)
    record_games: tuple[int, ...] = ()
    #: which observer's per-state data to record (default: every observer)
    record_agent: str = ""

    def __post_init__(self) -> None:
        _check(self.games >= 1, f"games must be >= 1, got {self.games}")
        _check(len(self.agents) >= 1, "at least one agent is required")
        names = [a.name for a in self.agents]
        _check(len(set(names)) == len(names), f"agent names must be unique, got {names}")
        _check(len(self.seeds) >= 1, "at least one seed is required")
        _check(all(s >= 0 for s in self.seeds), f"seeds must be >= 0, got {list(self.seeds)}")
        _check(
            len(set(self.seeds)) == len(self.seeds), f"seeds must be distinct: {list(self.seeds)}"
        )
        _check(self.max_steps >= 1, f"max_steps must be >= 1, got {self.max_steps}")
        _check(0.0 <= self.gamma < 1.0, f"gamma must be in [0, 1), got {self.gamma}")
        _check(0.0 <= self.failure <= 1.0, f"failure must be in [0, 1], got {self.failure}")
        _check(math.isfinite(self.endowment) and self.endowment >= 0, "endowment must be >= 0")
        conds = [c.name for c in self.conditions]
        _check(len(set(conds)) == len(conds), f"condition names must be unique, got {conds}")
        for c in self.conditions:
            for agent in c.agents:
                _check(agent in names, f"condition {c.name!r} overrides unknown agent {agent!r}")

    def agents_for(self, condition: ConditionConfig) -> tuple[AgentConfig, ...]:
        """The agents with this condition's overrides applied (validated like the file)."""
        out = []
        for a in self.agents:
            over = condition.agents.get(a.name, {})
            if not over:
                out.append(a)
                continue
            ci = self.conditions.index(condition)
            merged = {**to_table(a), **over}
            out.append(build(AgentConfig, merged, f"experiment.conditions[{ci}].agents.{a.name}"))
        return tuple(out)

    def condition(self, name: str) -> ConditionConfig:
        for c in self.conditions:
            if c.name == name:
                return c
        raise KeyError(f"no condition {name!r}; have {[c.name for c in self.conditions]}")

    def with_overrides(
        self, *, seeds: tuple[int, ...] | None = None, games: int | None = None
    ) -> ExperimentConfig:
        changes: dict[str, Any] = {}
        if seeds is not None:
            changes["seeds"] = seeds
        if games is not None:
            changes["games"] = games
        return dataclasses.replace(self, **changes) if changes else self


def parse_experiment(text: str, *, source: str = "<string>") -> ExperimentConfig:
    """An experiment from TOML text; errors name the file, the key and the expected type."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(source, f"not valid TOML: {err}") from err
    return build(ExperimentConfig, data, "experiment")


def load_experiment(name_or_path: str | Path) -> ExperimentConfig:
    """A shipped experiment by name (``fig2b`` ...) or a TOML file path."""
    from mdp.registry import REGISTRY

    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(str(p), "no such experiment file")
        return parse_experiment(p.read_text(encoding="utf-8"), source=str(p))
    text: str = REGISTRY.get("experiment", str(name_or_path))
    return parse_experiment(text, source=f"experiment {name_or_path}")


def dump_experiment(cfg: ExperimentConfig) -> str:
    """The resolved experiment as TOML (written to ``config.toml`` of every run)."""
    import tomli_w

    return tomli_w.dumps(to_table(cfg))


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds``: ``N`` means seeds 1..N; ``a,b,c`` lists them; ``a-b`` is a range."""
    text = text.strip()
    try:
        if "," in text:
            seeds = tuple(int(x) for x in text.split(",") if x.strip())
        elif "-" in text[1:]:
            lo, hi = text.split("-", 1)
            seeds = tuple(range(int(lo), int(hi) + 1))
        else:
            n = int(text)
            if n < 1:
                raise ValueError
            seeds = tuple(range(1, n + 1))
    except ValueError:
        raise ConfigError(
            "--seeds", f"expected N (seeds 1..N), a,b,c or a-b, got {text!r}"
        ) from None
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ConfigError("--seeds", f"expected distinct seeds >= 0, got {text!r}")
    return seeds
