"""ng_mu0: the prior mean of V_m(s), fixed or centred on the observer's own value.

fig2d's setting (the mentor demonstrates from the observer's start every game, no offers)
run for a few games under ng_mu0 = 0 (the paper's) and "observer". The prior mean moves
no decision there (pricing is not used and centring draws no random numbers), so both
runs see the same histories and the same E_Dir[V̂_o(s)], and Eq. 3's regrets must differ
exactly as Eq. 10 says.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from agent.brain import Agent, build_agent
from ail.config import ConfigError, ExperimentConfig, load_experiment, parse_experiment
from ail.plot import load_results
from ail.session import run_experiment, welcomes
from mdp.domain import load_domain
from observer_agent.brain import ObserverRole
from observer_agent.empirical import EmpiricalPriorObserver

MINIMAL = """
name = "t"
domain = "open10"
games = 3
[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
{line}
[[agents]]
name = "mentor"
kind = "mentor"
"""


def observer_cfg(line: str) -> ExperimentConfig:
    return parse_experiment(MINIMAL.format(line=line))


def test_ng_mu0_parses_a_number_or_observer() -> None:
    assert observer_cfg("").agents[0].observer.ng_mu0 == 0.0  # the paper's prior mean
    assert observer_cfg("ng_mu0 = -1").agents[0].observer.ng_mu0 == -1.0
    assert observer_cfg('ng_mu0 = "observer"').agents[0].observer.ng_mu0 == "observer"
    with pytest.raises(ConfigError) as err:
        observer_cfg('ng_mu0 = "own"')
    assert err.value.path == "experiment.agents[0].observer.ng_mu0"
    assert "expected one of a number, 'observer', got str 'own'" in str(err.value)
    with pytest.raises(ConfigError) as err:
        observer_cfg("ng_mu0 = nan")
    assert (err.value.path, err.value.message) == (
        "experiment.agents[0].observer.ng_mu0",
        'expected a finite number or "observer", got float nan',
    )
    with pytest.raises(ConfigError) as err:
        observer_cfg("ng_mu0 = true")
    assert err.value.message == "expected float | str, got bool True"


def welcomed(line: str) -> Agent:
    cfg = observer_cfg(line)
    agent = build_agent(cfg.agents[0])
    agent.welcome(welcomes(cfg, load_domain("open10"), cfg.agents, "t", 1)["observer"])
    return agent


def test_ng_mu0_sets_the_prior_mean() -> None:
    fixed = welcomed('ng_mu0 = -0.25\nng_scale = "fixed"')
    assert fixed.cfg.observer.prior.mu0 == -0.25
    assert type(fixed.observer) is ObserverRole
    assert fixed.observer.posteriors["mentor"].means()[0] == -0.25
    scaled = welcomed("ng_mu0 = -0.25")  # the default: in units of open10's reward range
    R = load_domain("open10").mdp("observer").R
    u = float(R.max() - R.min())
    assert scaled.observer.posteriors["mentor"].means()[0] == pytest.approx(-0.25 * u)
    centred = welcomed('ng_mu0 = "observer"')
    assert isinstance(centred.observer, EmpiricalPriorObserver)


def regrets(tmp: Path, mu0: float | str) -> tuple[dict[int, float], float, float]:
    """Per game, the start state's regret; and fig2d's δ and λ."""
    cfg = load_experiment("fig2d").with_overrides(seeds=(1,), games=3)
    replace = msgspec.structs.replace
    agents = tuple(
        replace(a, observer=replace(a.observer, ng_mu0=mu0)) if a.kind == "observer" else a
        for a in cfg.agents
    )
    cfg = replace(cfg, agents=agents)
    run_experiment(cfg, tmp, show_progress=False)
    res = load_results(tmp)
    by_game = {m.game: m.value for m in res.metrics if m.metric == "regret"}
    obs = next(a for a in cfg.agents if a.kind == "observer").observer
    return by_game, obs.delta, obs.ng_lambda


def test_centred_prior_starts_regret_at_zero_and_updates_by_eq_10(tmp_path: Path) -> None:
    zero, delta, lam = regrets(tmp_path / "zero", 0.0)
    own, _, _ = regrets(tmp_path / "own", "observer")
    # game 0, no demonstration yet: (0 − V_o)/(1 − δ) with the paper's prior, 0 with ours
    v_o = -zero[0] * (1 - delta)
    assert v_o < 0  # step costs: the naive observer's own value of its start
    assert own[0] == pytest.approx(0.0, abs=1e-12)
    # every game demonstrates once from the start: after g samples Eq. 10 gives
    # μ = (λ μ0 + Σx)/(λ + g), so the two means differ by λ (V_o − 0)/(λ + g): the prior is
    # fixed at game 0's V_o once s has a sample, not re-centred on later (higher) values
    for g in (1, 2):
        assert own[g] - zero[g] == pytest.approx(lam / (lam + g) * v_o / (1 - delta), rel=1e-9)
