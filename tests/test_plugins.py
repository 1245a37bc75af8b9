"""Strategies and brains from outside the project; axelrod's players; ``ail tournament``.

- a trust strategy, an honesty strategy and a brain written in a file outside the
  project, named ``file.py:Class`` (relative to the experiment file) or ``module:Class``
  (on PYTHONPATH), run in ``ail sim`` and in ``ail run`` (separate processes) alike and
  do what they say (checked against the events they cause);
- a missing plugin fails when the experiment is read, with one precise line;
- axelrod's TitForTat, Grudger and TitFor2Tats as trust policies decide as their
  definitions say (hand-written histories), and as honesty Defector always cheats;
- ``ail tournament`` over 5 trust x 3 honesty strategies prints its table and writes
  its CSV, whose every cell is that pair's condition's summary.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import read_csv, read_events, snapshot_map

from ail.cli import main
from ail.config import ConfigError, load_experiment
from mdp.registry import PluginError
from mentor_agent.trust import make as make_trust
from observer_agent.honesty import PaymentContext
from observer_agent.honesty import make as make_honesty
from protocol.negotiation import State

PLUGINS = '''\
"""Strategies and a brain a user wrote, outside the project."""

from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from agent.brain import Agent
from mentor_agent.trust import TrustStrategy
from observer_agent.honesty import HonestyStrategy, PaymentContext
from protocol.negotiation import State


class RefuseEveryOther(TrustStrategy):
    """Negotiates on even offers only (counting its own history's length)."""

    name: ClassVar[str] = "refuse_every_other"
    CLASSIFIER = {"memory_depth": float("inf"), "stochastic": False, "retaliates": False,
                  "forgives": True}

    def will_negotiate(self, history: Sequence[State], rng: np.random.Generator) -> bool:
        return len(history) % 2 == 0


class PayOnce(HonestyStrategy):
    """Pays the first contract with a mentor, cheats on every later one."""

    name: ClassVar[str] = "pay_once"
    CLASSIFIER = {"memory_depth": float("inf"), "stochastic": False, "cheats": True,
                  "uses_horizon": False, "uses_value": False}

    def will_pay(self, context: PaymentContext, rng: np.random.Generator) -> bool:
        return not context.history


class Idle(Agent):
    """The shipped agent, except that it never moves (its action is never a valid one)."""

    def act(self, msg):
        return -1
'''

EXPERIMENT = """\
name = "plugins"
domain = "{map}"
games = 12
seeds = [1]
max_steps = 60

[[agents]]
name = "observer"
kind = "observer"
brain = "{brain}"
[agents.observer]
delta = 0.99
honesty = "{honesty}"

[[agents]]
name = "mentor"
kind = "mentor"
[agents.mentor]
trust = "{trust}"
"""


def write(tmp: Path, *, honesty: str, trust: str, brain: str) -> Path:
    (tmp / "my_strategies.py").write_text(PLUGINS)
    path = tmp / "plugins.toml"
    path.write_text(EXPERIMENT.format(map=snapshot_map(tmp, "maze12"), honesty=honesty,
                                      trust=trust, brain=brain))  # fmt: skip
    return path


def check_behaviour(out: Path) -> None:
    """What the plugins say they do, read off the results."""
    evs = read_events(out)
    answers = [e for e in evs if e["type"] == "Answer"]
    settled = [e for e in evs if e["type"] == "Settled"]
    assert answers and settled, "no offer was made or settled: nothing was tested"
    # PayOnce: the first settled contract honored, every later one cheated
    outcomes = [e["outcome"] for e in settled if e["outcome"] in ("honored", "cheated")]
    assert outcomes[0] == "honored" and set(outcomes[1:]) <= {"cheated"}, outcomes
    # RefuseEveryOther: after each mark of its history it alternates trust and distrust
    assert "distrust" in {e["reason"] for e in answers}


def check_idle(out: Path) -> None:
    """Idle: the observer never moved, every step a counted no-op."""
    rows = [r for r in read_csv(out / "games.csv") if r["agent"] == "observer"]
    assert rows and all(r["noops"] == r["steps"] == "60" for r in rows), rows[0]


def test_plugins_from_a_file_beside_the_experiment_run_in_sim_and_in_run(tmp_path: Path) -> None:
    exp = write(tmp_path, honesty="my_strategies.py:PayOnce",
                trust="my_strategies.py:RefuseEveryOther",
                brain="my_strategies.py:Idle")  # fmt: skip
    cfg = load_experiment(exp)
    assert cfg.agents[0].observer.honesty == f"{tmp_path / 'my_strategies.py'}:PayOnce"
    sim, run = tmp_path / "sim", tmp_path / "run"
    assert main(["sim", str(exp), "--out", str(sim), "--quiet", "--jobs", "1"]) == 0
    check_behaviour(sim)
    check_idle(sim)
    assert main(["run", str(exp), "--out", str(run), "--quiet"]) == 0  # separate processes
    for name in ("games.csv", "events.jsonl", "ledger.jsonl"):
        assert (sim / name).read_bytes() == (run / name).read_bytes(), name


def test_a_plugin_module_on_the_python_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    monkeypatch.syspath_prepend(str(tmp_path))
    exp = write(tmp_path, honesty="my_strategies:PayOnce", trust="my_strategies:RefuseEveryOther",
                brain="agent")  # fmt: skip
    out = tmp_path / "run"
    assert main(["run", str(exp), "--out", str(out), "--quiet"]) == 0  # children inherit it
    check_behaviour(out)


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("honesty", "nowhere_module:X", "cannot import 'nowhere_module'"),
        ("honesty", "my_strategies.py:Missing", "has no 'Missing'"),
        ("trust", "missing.py:X", "no such file"),
        ("brain", "my_strategies.py:PayOnce", "not a subclass of agent.brain.Brain"),
    ],
)
def test_a_bad_plugin_fails_when_the_experiment_is_read(
    tmp_path: Path, field: str, value: str, says: str
) -> None:
    names = {"honesty": "honest", "trust": "always_trust", "brain": "agent", field: value}
    exp = write(tmp_path, **names)
    with pytest.raises(ConfigError) as err:
        load_experiment(exp)
    assert says in str(err.value), err.value


# ------------------------------------------------------------------- axelrod

pytest.importorskip("axelrod")

H, C, R = State.HONORED, State.CHEATED, State.REJECTED


@pytest.mark.parametrize(
    ("strategy", "history", "negotiates"),
    [
        ("TitForTat", [], True),  # cooperates first
        ("TitForTat", [H, C], False),  # copies the last move: a cheat
        ("TitForTat", [C, R], True),  # the observer "cooperated" in the refused round
        ("Grudger", [H, C, R, R, R, H], False),  # one defection, forever
        ("Grudger", [H, H, H], True),
        ("TitFor2Tats", [C], True),  # two defections in a row before it retaliates
        ("TitFor2Tats", [C, C], False),
    ],
)
def test_axelrod_strategies_as_trust_decide_as_defined(
    strategy: str, history: list[State], negotiates: bool
) -> None:
    t = make_trust(f"axelrod:{strategy}")
    assert t.will_negotiate(history, np.random.default_rng(0)) is negotiates


@pytest.mark.parametrize(
    "strategy",
    ["ForgetfulGrudger", "CyclerCCD", "Gradual", "Retaliate", "OnceBitten", "ThueMorse",
     "ContriteTitForTat", "SecondByYamachi", "TitForTat"],
)  # fmt: skip
def test_an_axelrod_strategy_plays_as_in_axelrods_own_match(strategy: str) -> None:
    """Every move, after the same rounds, is the one axelrod's own ``Match`` plays against
    a fixed opponent: a strategy with state (a grudge's count, a cycle) builds it only if
    asked for its move each round (the replay recorded the moves alone: ForgetfulGrudger
    played tit-for-tat, CyclerCCD always C; ContriteTitForTat raised; an ecosystem review)."""
    import axelrod as axl

    from protocol.negotiation import AxelrodPlay

    c, d = axl.Action.C, axl.Action.D
    seq = [c, d, c, c, d, d, c, c, c, d, c, c, c, c, d, c, c, c, c, c, c, c, d, d, d, c]
    match = axl.Match((getattr(axl, strategy)(), axl.MockPlayer(actions=seq)), turns=len(seq))
    rounds = match.play()
    own, other = [a == c for a, _ in rounds], [b == c for _, b in rounds]
    play = AxelrodPlay(strategy)
    rng = np.random.default_rng(0)
    assert [play.cooperates(own[:i], other[:i], rng) for i in range(len(seq))] == own


def test_axelrod_as_honesty_and_bad_names() -> None:
    rng = np.random.default_rng(0)
    defector, cooperator = make_honesty("axelrod:Defector"), make_honesty("axelrod:Cooperator")
    for n in range(4):
        ctx = PaymentContext(n, None, 1.0, 1.0, (True,) * n)
        assert not defector.will_pay(ctx, rng) and cooperator.will_pay(ctx, rng)
    assert defector.classifier["cheats"] and not cooperator.classifier["cheats"]
    with pytest.raises(PluginError, match=r"axelrod\.Player class name"):
        make_trust("axelrod:NoSuchPlayer")


def test_tournament_prints_and_writes_every_pair(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    trusts = "always_trust,grim_trigger,axelrod:TitForTat,axelrod:Grudger,axelrod:TitFor2Tats"
    honesties = "honest,always_cheat,axelrod:Defector"
    out = tmp_path / "t"
    code = main(["tournament", "--trust", trusts, "--honesty", honesties, "--games", "8",
                 "--out", str(out), "--quiet", "--jobs", "1"])  # fmt: skip
    assert code == 0
    shown = capsys.readouterr().out
    for name in [*trusts.split(","), *honesties.split(",")]:
        assert name in shown
    with (out / "tournament.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 15
    summary = json.loads((out / "summary.json").read_text())
    for r in rows:  # each cell is its condition's summary, summed over the agents
        cond = next(c for c in summary["conditions"] if c.startswith(
            r["trust"].replace(":", "-") + "__vs__" + r["honesty"].replace(":", "-")))  # fmt: skip
        block = summary["conditions"][cond]
        assert float(r["observers_net"]) == pytest.approx(block["observer"]["cum_net_mean"])
        assert float(r["mentors_net"]) == pytest.approx(block["mentor"]["cum_net_mean"])
    # always_cheat against grim_trigger: after the first cheat, no contract again
    grim = next(r for r in rows if (r["trust"], r["honesty"]) == ("grim_trigger", "always_cheat"))
    assert float(grim["cheated_per_seed"]) <= 1


def test_a_tournaments_counts_are_per_seed_over_every_observer() -> None:
    """Its nets were means over seeds summed over the observers, but its counts the first
    observer's totals over seeds (an ecosystem review): now all per seed, over all."""
    from ail.tournament import matches, tournament_experiment

    cfg = tournament_experiment(load_experiment("market"), None, ["grim_trigger"], ["honest"])
    (cond,) = cfg.conditions
    block = {a.name: {"cum_net_mean": 1.0, "seeds": 2, "accepted": 0, "honored": 0,
                      "cheated": 0} for a in cfg.agents_for(cond)}  # fmt: skip
    block["o1"] |= {"accepted": 10, "honored": 8, "cheated": 2}
    block["o2"] |= {"accepted": 6, "honored": 6, "cheated": 0}
    (m,) = matches({"conditions": {cond.name: block}}, cfg, ["grim_trigger"], ["honest"])
    assert (m.accepted, m.honored, m.cheated) == (8.0, 7.0, 1.0)  # (10 + 6) / 2, ...


def test_an_agent_process_loads_only_the_plugins_its_operator_named(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Welcome comes from the network: naming a file or module as a brain must not make
    an agent run it (the file below writes a marker when it is executed). An agent
    process allows what its ``--plugin`` flags name (``ail run`` passes its experiment's,
    which the two tests above run): the same Welcome is then played."""
    import msgspec

    from agent.brain import build_agent
    from agent.endpoint import AgentEndpoint
    from ail.config import resolve
    from ail.session import run_id, welcomes
    from mdp.registry import REGISTRY
    from protocol import codec
    from protocol.errors import ProtocolError
    from protocol.messages import Joined

    marker = tmp_path / "ran"
    plugin = tmp_path / "probe.py"
    plugin.write_text(f"import pathlib\npathlib.Path({str(marker)!r}).write_text('x')\n"
                      "from agent.brain import Agent as Probe\n")  # fmt: skip
    cfg = load_experiment("fig2b").with_overrides(seeds=(1,), games=1)
    agents = cfg.agents_for(cfg.conditions[0])
    w = welcomes(cfg, resolve(cfg), agents, run_id(cfg, cfg.conditions[0].name, 1), 1)
    welcome = msgspec.structs.replace(
        w["observer"], config={**w["observer"].config, "brain": f"{plugin}:Probe"}
    )

    def endpoint() -> AgentEndpoint:
        ep = AgentEndpoint("observer", agents[0].kind, build_agent)
        ep.joined(codec.encode(Joined("observer", b"k" * 32)))
        return ep

    monkeypatch.setattr(REGISTRY, "_allowed", None)  # restored after the test
    REGISTRY.allow_only(["axelrod_is_not_this.py:X"])
    with pytest.raises(ProtocolError, match="not a plugin this process was allowed"):
        endpoint().control(codec.encode(welcome))
    assert not marker.exists(), "the agent ran a file a message named"
    monkeypatch.chdir(tmp_path)
    REGISTRY.allow_only(["probe.py:Probe"])  # relative to the agent's folder
    endpoint().control(codec.encode(welcome))
    assert marker.exists()
