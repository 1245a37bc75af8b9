"""The world as a PettingZoo ParallelEnv (``ail.env``).

- PettingZoo's own API test passes on every shipped domain, registered or carried by an
  experiment (agents built from the domain's roles alone: the first an observer, the
  others mentors), and on a domain generated here that nobody tuned;
- driven by the agents' own brains (``suggest``), the environment plays exactly the
  games ``ail sim`` plays: every record equals the sim's row;
- a policy of one's own acts for one agent while the others keep their brains; rewards
  are R of the state entered, terminated and truncated are told apart.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import read_csv, run_sim

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test

from ail.config import AgentConfig, ExperimentConfig, load_experiment
from ail.env import ParallelWorldEnv
from mdp.domain import load_domain
from mdp.registry import REGISTRY
from protocol.messages import Kind


def experiment_on(domain: str, *, max_steps: int = 40) -> ExperimentConfig:
    """An experiment made from a domain's roles alone (no shipped file needed)."""
    roles = load_domain(domain).roles
    agents = tuple(
        AgentConfig(name=r, kind=Kind.OBSERVER if i == 0 else Kind.MENTOR)
        for i, r in enumerate(roles)
    )
    return ExperimentConfig(name=f"env_{Path(domain).stem}", domain=domain, games=3,
                            agents=agents, max_steps=max_steps)  # fmt: skip


#: the maps experiments carry beside their TOML (fig4's headline runs on one)
EXPERIMENT_MAPS = sorted(
    str(p) for p in (Path(__file__).resolve().parent.parent / "ail" / "experiments").glob("*/*.map")
)


@pytest.mark.parametrize("domain", [*REGISTRY.names("domain"), *EXPERIMENT_MAPS])
def test_pettingzoo_parallel_api_test_passes_on_every_shipped_domain(domain: str) -> None:
    env = ParallelWorldEnv(experiment_on(domain))
    parallel_api_test(env, num_cycles=200)


@pytest.mark.parametrize("domain", ["maze12", "flags"])
def test_pettingzoo_aec_api_test_passes_through_parallel_to_aec(domain: str) -> None:
    """PettingZoo's AEC api_test checks each observation's dtype against its space's
    (int64): a plain int failed it (from a review on unseen domains)."""
    from pettingzoo.test import api_test
    from pettingzoo.utils.conversions import parallel_to_aec

    api_test(parallel_to_aec(ParallelWorldEnv(experiment_on(domain))), num_cycles=100)


def test_pettingzoo_parallel_api_test_passes_on_a_generated_domain(tmp_path: Path) -> None:
    from mdp.generate import generate

    path = tmp_path / "generated.map"
    path.write_text(generate(7))
    env = ParallelWorldEnv(experiment_on(str(path)))
    parallel_api_test(env, num_cycles=200)


@pytest.mark.parametrize("experiment", ["fig2b", "flags"])
def test_the_brains_own_moves_replay_ail_sim_game_for_game(tmp_path: Path, experiment: str) -> None:
    """Every agent controlled, every move the brain's own (``suggest``): the records of
    each game equal ``ail sim``'s rows (same condition, seed, games)."""
    games = 6
    cfg = load_experiment(experiment).with_overrides(seeds=(1,), games=games)
    cond = cfg.conditions[0].name
    run_sim(experiment, tmp_path / "sim", "--seeds", "1", "--games", str(games))
    rows = [r for r in read_csv(tmp_path / "sim" / "games.csv") if r["condition"] == cond]
    env = ParallelWorldEnv(cfg, condition=cond, seed=1)
    got = []
    for _ in range(games):
        env.reset()
        while env.agents:
            env.step({a: env.suggest(a) for a in env.agents})
        got += env.last_game
    assert len(got) == len(rows)
    for rec, row in zip(got, rows, strict=True):
        assert (rec.agent, rec.start_state, rec.end_state, rec.steps) == (
            row["agent"], int(row["start_state"]), int(row["end_state"]), int(row["steps"])
        )  # fmt: skip
        for field in ("env_return", "paid", "received", "balance"):
            assert getattr(rec, field) == pytest.approx(float(row[field]), rel=1e-9, abs=1e-9)
        assert (rec.offers, rec.accepted, rec.honored, rec.cheated) == (
            int(row["offers"]), int(row["accepted"]), int(row["honored"]), int(row["cheated"])
        )  # fmt: skip


def test_a_policy_of_ones_own_acts_for_one_agent() -> None:
    """Only the observer is the environment's: it always moves "up" (action 0) while the
    mentor plays its brain. Rewards are R(s') of the observer's role; with 5 steps a game
    that reaches no terminal is truncated, not terminated."""
    cfg = experiment_on("maze12", max_steps=5)
    env = ParallelWorldEnv(cfg, controlled=["observer"], seed=3)
    R = env.domain.mdp("observer").R
    terminal = env.domain.mdp("observer").terminal
    obs, infos = env.reset()
    assert env.agents == ["observer"] and set(infos["observer"]["states"]) == {"observer", "mentor"}
    assert env.observation_space("observer").contains(obs["observer"])
    steps = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step({"observer": 0})
        steps += 1
        s = obs["observer"]
        assert rew["observer"] == R[s]
        assert term["observer"] == bool(terminal[s])
        assert trunc["observer"] == (steps == 5 and not terminal[s])
    assert steps <= 5
    [observer, mentor] = env.last_game
    assert observer.steps == steps and mentor.agent == "mentor"
    # an invalid move is the world's no-op, counted
    env.reset()
    env.step({"observer": 99})
    assert env.world.current.rec["observer"].noops == 1 or not env.agents


def test_reset_with_a_seed_starts_a_fresh_run() -> None:
    env = ParallelWorldEnv(experiment_on("maze12"), seed=1)
    first, _ = env.reset(seed=5)
    env.reset()
    assert env.game == 1
    again, _ = env.reset(seed=5)
    assert env.game == 0 and again == first


def test_render_warns_and_a_closed_env_is_not_kept_alive() -> None:
    """``render`` without render modes warns and returns None (it raised the base class's
    NotImplementedError); the spaces are the same objects each time, and no cache keeps
    an env alive once dropped (``functools.cache`` on the methods held every one)."""
    import gc
    import weakref

    env = ParallelWorldEnv(load_experiment("fig2b"), seed=1)
    with pytest.warns(UserWarning, match="no render modes"):
        assert env.render() is None
    agent = env.possible_agents[0]
    assert env.observation_space(agent) is env.observation_space(agent)
    assert env.action_space(agent) is env.action_space(agent)
    ref = weakref.ref(env)
    env.close()
    del env
    gc.collect()
    assert ref() is None
