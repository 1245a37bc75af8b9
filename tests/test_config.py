"""Experiment files: shipped ones load, bad ones fail naming the key and expected type."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from ail.config import (
    AgentConfig,
    ExperimentConfig,
    dump_experiment,
    load_experiment,
    parse_experiment,
    parse_seeds,
)
from ail.schema import ConfigError
from mdp.registry import REGISTRY

MINIMAL = """
name = "t"
domain = "open10"
games = 3
[[agents]]
name = "observer"
kind = "observer"
[[agents]]
name = "mentor"
kind = "mentor"
"""

SHIPPED = ["fig2b", "fig2c", "fig2d", "fig3", "fig4", "flags"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_experiments_load_and_round_trip(name: str) -> None:
    assert name in REGISTRY.names("experiment")
    cfg = load_experiment(name)
    assert cfg.name == name
    again = parse_experiment(dump_experiment(cfg))
    assert again == cfg


def test_paper_counts() -> None:
    fig2b = load_experiment("fig2b")
    assert (fig2b.games, fig2b.seeds, fig2b.max_steps) == (300, (1, 2, 3, 4, 5), 150)
    assert [c.name for c in fig2b.conditions] == ["side_payments", "control"]
    control = fig2b.agents_for(fig2b.condition("control"))
    assert {a.name: a.responds for a in control} == {"observer": True, "mentor": False}
    assert load_experiment("fig4").games == 1000
    assert [c.name for c in load_experiment("fig4").conditions][:2] == ["side_payments", "control"]


@pytest.mark.parametrize(
    ("patch", "path", "expected"),
    [
        ('games = "many"', "experiment.games", "expected int, got str 'many'"),
        ("games = 2.5", "experiment.games", "expected int, got float 2.5"),
        ("gamma = true", "experiment.gamma", "expected float, got bool True"),
        ("seeds = 3", "experiment.seeds", "expected list of int, got int 3"),
        ("colour = 1", "experiment.colour", "unknown key"),
    ],
)
def test_bad_top_level_values(patch: str, path: str, expected: str) -> None:
    text = (
        MINIMAL.replace("games = 3", patch) if patch.startswith("games") else patch + "\n" + MINIMAL
    )
    with pytest.raises(ConfigError) as err:
        parse_experiment(text)
    assert err.value.path == path
    assert expected in str(err.value)


def test_bad_agent_key_names_its_index() -> None:
    text = MINIMAL + "\n".join(
        ["", "[[agents]]", 'name = "x"', 'kind = "observer"', 'epsilon = "high"']
    )
    with pytest.raises(ConfigError) as err:
        parse_experiment(text)
    assert err.value.path == "experiment.agents[2].epsilon"
    assert "expected float, got str 'high'" in str(err.value)


def test_literal_and_range_errors() -> None:
    with pytest.raises(
        ConfigError, match=r"agents\[0\]\.kind: expected one of 'observer' \| 'mentor' \| 'both'"
    ):
        parse_experiment(MINIMAL.replace('kind = "observer"', 'kind = "teacher"'))
    with pytest.raises(ConfigError, match="epsilon must be in"):
        parse_experiment(MINIMAL.replace('kind = "observer"', 'kind = "observer"\nepsilon = 1.5'))
    with pytest.raises(ConfigError, match=r"mentor_prior must be a finite number >= 0, got -1\.0"):
        parse_experiment(
            MINIMAL.replace('kind = "observer"', 'kind = "observer"\nmentor_prior = -1.0')
        )


def test_condition_overrides_are_validated() -> None:
    text = MINIMAL + '\n[[conditions]]\nname = "c"\n[conditions.agents.mentor]\nresponds = "no"\n'
    cfg = parse_experiment(text)
    with pytest.raises(ConfigError) as err:
        cfg.agents_for(cfg.conditions[0])
    assert err.value.path == "experiment.conditions[0].agents.mentor.responds"
    bad = MINIMAL + '\n[[conditions]]\nname = "c"\n[conditions.agents.nobody]\nresponds = false\n'
    with pytest.raises(ConfigError, match="unknown agent 'nobody'"):
        parse_experiment(bad)


def test_missing_required_key() -> None:
    with pytest.raises(ConfigError) as err:
        parse_experiment(MINIMAL.replace('domain = "open10"', ""))
    assert err.value.path == "experiment.domain"


def test_invalid_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_experiment("name = ")
    with pytest.raises(ConfigError, match="no such experiment file"):
        load_experiment(tmp_path / "nope.toml")


def test_seed_flag() -> None:
    assert parse_seeds("1") == (1,)
    assert parse_seeds("3") == (1, 2, 3)
    assert parse_seeds("4,9") == (4, 9)
    assert parse_seeds("2-4") == (2, 3, 4)
    for bad in ["0", "x", "1,1", ""]:
        with pytest.raises(ConfigError):
            parse_seeds(bad)


def test_overrides() -> None:
    cfg = parse_experiment(MINIMAL).with_overrides(seeds=(7,), games=2)
    assert (cfg.seeds, cfg.games) == ((7,), 2)
    assert isinstance(cfg, ExperimentConfig)
    assert isinstance(cfg.agents[0], AgentConfig)
    assert tomllib.loads(dump_experiment(cfg))["seeds"] == [7]
