"""The world as a PettingZoo ``ParallelEnv``: your own policy acts for any agent.

``ParallelWorldEnv`` plays one (condition, seed) of an experiment, one game per
``reset``, through the very loop ``ail sim`` runs (``World.start_game``, ``step``,
``finish_game``). Every agent keeps its brain: brains negotiate (offers, Alg. 1; answers,
Alg. 2), learn from each game's histories and pay or cheat, exactly as in a run. The
agents in ``controlled`` (default: all) are the environment's agents: their *moves*
come from the caller's ``step(actions)``; the others move by their brains. ``suggest``
gives what a controlled agent's own brain would do, so a loop that always plays
``suggest`` reproduces ``ail sim`` game for game.

- observation: the agent's own state index (``Discrete(n_states)`` of its role's MDP);
  ``infos[agent]["states"]`` holds every agent's state;
- action: ``Discrete(n_actions)``; an invalid one is the world's no-op (the agent stays);
- reward: R(s') of the state entered (undiscounted; side payments come at the game's end,
  in ``last_game``);
- terminated: a terminal state was reached; truncated: ``max_steps`` came first;
- infos: ``game``, ``t``, ``states``, and the contracts of the game that involve the agent
  (``contracts``, at reset) and were attested in this step (``attested``).

Install the extra: ``pip install 'active-imitation[env]'``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

try:
    from gymnasium.spaces import Discrete
    from pettingzoo import ParallelEnv
except ImportError as err:  # pragma: no cover (the extra is missing)
    raise ImportError("ail.env needs PettingZoo: pip install 'active-imitation[env]'") from err

from agent.brain import Agent, Brain, build_agent
from ail.config import ConditionConfig, ExperimentConfig, load_experiment, resolve
from ail.session import open_run
from mdp.domain import Domain
from protocol.messages import Contract, StepRequest
from world_server.game import AgentGame, World
from world_server.ports import InProcessHub

__all__ = ["ParallelWorldEnv"]

Infos = dict[str, dict[str, Any]]
Obs = np.int64  # a state index in its Discrete space's own dtype (PettingZoo's api_test checks)
StepResult = tuple[dict[str, Obs], dict[str, float], dict[str, bool], dict[str, bool], Infos]


class ParallelWorldEnv(ParallelEnv[str, Obs, int]):  # type: ignore[misc]  # untyped base
    """One (condition, seed) of an experiment as a PettingZoo parallel environment."""

    metadata: ClassVar[dict[str, Any]] = {"name": "active_imitation_v0", "render_modes": []}
    render_mode: str | None = None  # none: `ail watch` draws a running world, `ail plot` a run

    def __init__(
        self,
        experiment: str | Path | ExperimentConfig,
        *,
        condition: str | None = None,
        seed: int = 1,
        controlled: Sequence[str] | None = None,
    ) -> None:
        cfg = (
            experiment if isinstance(experiment, ExperimentConfig) else load_experiment(experiment)
        )
        self.cfg = cfg
        self.domain: Domain = resolve(cfg)
        names = [c.name for c in cfg.conditions]
        if condition is not None and condition not in names:
            raise ValueError(f"unknown condition {condition!r}; the experiment has {names}")
        self.condition: ConditionConfig = cfg.conditions[names.index(condition or names[0])]
        self.agent_cfgs = {a.name: a for a in cfg.agents_for(self.condition)}
        chosen = list(self.agent_cfgs) if controlled is None else list(controlled)
        unknown = [a for a in chosen if a not in self.agent_cfgs]
        if unknown:
            raise ValueError(
                f"unknown agents {unknown}; the experiment has {list(self.agent_cfgs)}"
            )
        self.possible_agents: list[str] = chosen
        self.agents: list[str] = []
        self.seed = seed
        self.game = -1
        self.last_game: list[AgentGame] = []  # the records of the last finished game
        self._world: World | None = None
        self._brains: dict[str, Brain] = {}
        self._spaces: dict[str, tuple[Discrete, Discrete]] = {}

    # -- spaces --------------------------------------------------------------------

    def observation_space(self, agent: str) -> Discrete:
        """The same object each time for an agent (kept by the env, not by a cache that
        would keep every env alive: an ecosystem review)."""
        if agent not in self._spaces:
            mdp = self.domain.mdp(self.agent_cfgs[agent].domain_role)
            self._spaces[agent] = (Discrete(mdp.n_states), Discrete(mdp.n_actions))
        return self._spaces[agent][0]

    def action_space(self, agent: str) -> Discrete:
        self.observation_space(agent)
        return self._spaces[agent][1]

    def render(self) -> None:
        """No render modes (``ail watch`` draws a running world, ``ail plot`` a run): a
        warning and None, as PettingZoo's environments do without a ``render_mode``."""
        import warnings

        warnings.warn("active_imitation_v0 has no render modes: use `ail watch` or `ail plot`",
                      stacklevel=2)  # fmt: skip

    # -- the loop --------------------------------------------------------------------

    @property
    def world(self) -> World:
        if self._world is None:
            raise RuntimeError("call reset() first")
        return self._world

    def reset(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, Obs], Infos]:
        """The next game of the run; with ``seed``, the first game of a fresh run (new
        world generator, new brains) from that master seed. After the run's last game
        (the experiment's ``games``) the run starts again from its first game, fresh, from
        the same seed: a game past the horizon is one its agents were not told of (their
        ``PaymentContext.total_games``, a trust strategy's last round)."""
        if seed is None and self._world is not None and self.game + 1 >= self.cfg.games:
            if self.world._game is not None:  # the last game is finished (and settled)
                self._finish()
            self._world = None
        if seed is not None or self._world is None:
            self.seed = self.seed if seed is None else int(seed)
            self._brains = {n: build_agent(a) for n, a in self.agent_cfgs.items()}
            hub = InProcessHub(self._brains)
            self._world = open_run(self.cfg, self.domain, self.condition, self.seed, hub)
            self.game = -1
        elif self.world._game is not None:  # an unfinished game is finished (and settled)
            self._finish()
        self.game += 1
        states = self.world.start_game(self.game, record=self.cfg.records(self.game))
        active = set(self.world.current.active)
        self.agents = [a for a in self.possible_agents if a in active]
        mine = self._contracts(self.world.current.contracts)
        infos = {a: {"game": self.game, "t": 0, "states": dict(states), "contracts": mine[a]}
                 for a in self.possible_agents}  # fmt: skip
        if not active:
            self._finish()
        return {a: np.int64(states[a]) for a in self.possible_agents}, infos

    def suggest(self, agent: str) -> int:
        """The action ``agent``'s own brain takes now (and records as taken)."""
        request = self._request()
        return int(self._brains[agent].act(request))

    def step(self, actions: Mapping[str, int]) -> StepResult:
        request = self._request()
        others = tuple(a for a in request.active if a not in self.possible_agents)
        moves = dict(self.world.hub.step(StepRequest(
            request.run_id, request.game, request.t, request.states, others,
        ))) if others else {}  # fmt: skip
        for a in self.agents:
            act = actions.get(a)
            moves[a] = int(act) if isinstance(act, int | np.integer) else -1  # -1: a no-op
            brain = self._brains[a]
            if isinstance(brain, Agent):  # it learns from what it did (a no-op: nothing)
                if self.action_space(a).contains(moves[a]):
                    brain.actions[request.t] = moves[a]
                else:
                    brain.actions.pop(request.t, None)
        out = self.world.step(moves)
        live = self.agents
        mine = self._contracts(out.attested)
        obs = {a: np.int64(out.states[a]) for a in live}
        rewards = {a: out.rewards.get(a, 0.0) for a in live}
        terminated = {a: out.terminated.get(a, False) for a in live}
        truncated = {a: out.truncated.get(a, False) for a in live}
        t = self.world.current.t
        infos = {a: {"game": self.game, "t": t, "states": dict(out.states), "attested": mine[a]}
                 for a in live}  # fmt: skip
        self.agents = [a for a in live if not (terminated[a] or truncated[a])]
        if not self.agents:  # the rest of the game is the brains' (or it is over)
            self._finish()
        return obs, rewards, terminated, truncated, infos

    def close(self) -> None:
        self._world = None
        self.agents = []

    # -- helpers -----------------------------------------------------------------------

    def _request(self) -> StepRequest:
        request = self.world.step_request() if self.world._game is not None else None
        if request is None:
            raise RuntimeError("the game is over: call reset() for the next one")
        return request

    def _finish(self) -> None:
        """Play the uncontrolled agents to the end, then end and settle the game."""
        world = self.world
        while (request := world.step_request()) is not None:  # controlled ones are done
            world.step(world.hub.step(request))
        self.last_game = world.finish_game()
        self.agents = []

    def _contracts(self, contracts: Sequence[Contract]) -> dict[str, list[str]]:
        return {
            a: [c.contract_id for c in contracts if a in (c.observer, c.mentor)]
            for a in self.possible_agents
        }
