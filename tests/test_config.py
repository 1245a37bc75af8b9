"""Experiment files: shipped ones load, bad ones fail naming the key and expected type."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import msgspec
import numpy as np
import pytest

from ail.config import (
    AgentConfig,
    ConfigError,
    ExperimentConfig,
    dump_experiment,
    format_seeds,
    load_experiment,
    parse_experiment,
    parse_seeds,
)
from mdp.registry import REGISTRY

ROOT = Path(__file__).resolve().parent.parent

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
    # the paper's 300 games; 10 seeds for a 95 % interval (issue 12.3)
    assert (fig2b.games, fig2b.seeds) == (300, tuple(range(1, 11)))
    assert fig2b.max_steps is None  # the map's own max_steps: 150 (the paper's)
    assert [c.name for c in fig2b.conditions] == ["side_payments", "control"]
    control = fig2b.agents_for(fig2b.condition("control"))
    assert {a.name: a.mentor.responds for a in control} == {"observer": True, "mentor": False}
    assert load_experiment("fig4").games == 1000
    assert [c.name for c in load_experiment("fig4").conditions][:2] == ["side_payments", "control"]


def test_record_games_minus_one_is_the_last_game_whatever_games_is() -> None:
    fig3 = load_experiment("fig3")  # explicit games only
    assert [g for g in range(fig3.games) if fig3.records(g)] == [0, 19]
    last = msgspec.structs.replace(fig3, record_games=(-1,))
    assert [g for g in range(fig3.games) if last.records(g)] == [19]
    short = msgspec.structs.replace(last, games=8)
    assert [g for g in range(8) if short.records(g)] == [7]
    both = msgspec.structs.replace(fig3, record_games=(0, -1), games=8)
    assert [g for g in range(8) if both.records(g)] == [0, 7]
    text = re.sub(r"record_games = \[[^]]*\]", "record_games = [-2]", dump_experiment(fig3))
    with pytest.raises(ConfigError, match="record_games"):
        parse_experiment(text)


@pytest.mark.parametrize(
    ("patch", "path", "expected"),
    [
        ('games = "many"', "experiment.games", "expected int, got str 'many'"),
        ("games = 2.5", "experiment.games", "expected int, got float 2.5"),
        ("gamma = true", "experiment.gamma", "expected float, got bool True"),
        ("seeds = 3", "experiment.seeds", "expected a list, got int 3"),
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
        [
            "",
            "[[agents]]",
            'name = "x"',
            'kind = "observer"',
            "[agents.learner]",
            'epsilon = "high"',
        ]
    )
    with pytest.raises(ConfigError) as err:
        parse_experiment(text)
    assert err.value.path == "experiment.agents[2].learner.epsilon"
    assert "expected float, got str 'high'" in str(err.value)


def test_an_optional_keys_wrong_type_is_said_in_toml_words_and_a_bom_is_ignored(
    tmp_path: Path,
) -> None:
    """msgspec says ``int | null``; TOML has no null: the key may be left out. A file that
    starts with a byte-order mark (Windows editors) is read as without it (before: "not
    valid TOML: Invalid statement (at line 1, column 1)")."""
    with pytest.raises(ConfigError) as err:
        parse_experiment(MINIMAL.replace("games = 3", "games = 3\nmax_steps = 1.5"))
    assert (err.value.path, err.value.message) == (
        "experiment.max_steps",
        "expected int (or the key left out), got float 1.5",
    )
    marked = tmp_path / "bom.toml"
    marked.write_bytes(b"\xef\xbb\xbf" + MINIMAL.encode())
    assert load_experiment(str(marked)) == parse_experiment(MINIMAL, base=tmp_path)


def test_a_strategys_own_message_keeps_its_first_letter() -> None:
    """Only msgspec's sentences are lowercased (Expected ... -> expected ...): a message
    that starts with a class's name (a plugin's, ``RefuseEveryOther: ...``) read
    ``refuseEveryOther``."""
    from ail.config import convert

    class Strict(msgspec.Struct):
        x: int = 0

        def __post_init__(self) -> None:
            if self.x:
                raise ValueError("RefuseEveryOther: parameter 'params' must be keyword-only")

    with pytest.raises(ConfigError) as err:
        convert({"x": 1}, Strict, "t")
    assert err.value.message == "RefuseEveryOther: parameter 'params' must be keyword-only"
    with pytest.raises(ConfigError) as err:
        convert({"x": "1"}, Strict, "t")
    assert err.value.message == "expected int, got str '1'"


def test_a_flat_key_of_a_part_is_an_unknown_key() -> None:
    """Each part owns its keys: epsilon belongs to [agents.learner], not to the agent."""
    with pytest.raises(ConfigError) as err:
        parse_experiment(MINIMAL.replace('kind = "observer"', 'kind = "observer"\nepsilon = 0.1'))
    assert (err.value.path, err.value.message) == (
        "experiment.agents[0].epsilon",
        "unknown key; expected one of name, kind, role, start_role, learner, observer, mentor, "
        "brain",
    )


@pytest.mark.parametrize(
    ("table", "line", "path", "message"),
    [
        ("", 'kind = "teacher"', "agents[0].kind",
         "expected one of 'observer', 'mentor', 'both', got str 'teacher'"),
        ("learner", "epsilon = 1.5", "agents[0].learner.epsilon",
         "expected float <= 1.0, got float 1.5"),
        ("observer", "mentor_prior = -1.0", "agents[0].observer.mentor_prior",
         "expected float >= 0.0, got float -1.0"),
        ("observer", "delta = 1.0", "agents[0].observer.delta",
         "expected float < 1.0, got float 1.0"),
        ("observer", "ng_alpha = 0.5", "agents[0].observer.ng_alpha",
         "expected float > 0.5, got float 0.5"),
        ("observer", 'honesty = "sometimes"', "agents[0].observer.honesty",
         "unknown honesty 'sometimes'"),
        ("mentor", "accept_fraction = 0.0", "agents[0].mentor.accept_fraction",
         "expected float > 0.0, got float 0.0"),
    ],
)  # fmt: skip
def test_literal_and_range_errors(table: str, line: str, path: str, message: str) -> None:
    extra = f"[agents.{table}]\n{line}" if table else line
    text = MINIMAL.replace(
        'kind = "observer"', extra if not table else f'kind = "observer"\n{extra}'
    )
    if not table:
        text = MINIMAL.replace('kind = "observer"', line)
    with pytest.raises(ConfigError) as err:
        parse_experiment(text)
    assert err.value.path == f"experiment.{path}"
    assert message in err.value.message


def test_a_strategy_parameter_is_checked_with_its_strategy() -> None:
    text = MINIMAL.replace(
        'kind = "mentor"',
        'kind = "mentor"\n[agents.mentor]\ntrust = "forgiving_tit_for_tat"\n'
        "trust_params = { g = 2.0 }",
    )
    with pytest.raises(ConfigError) as err:
        parse_experiment(text)
    assert err.value.path == "experiment.agents[1].mentor.trust_params.g"
    assert err.value.message.startswith("forgiving_tit_for_tat: expected ")
    assert err.value.message.endswith(", got 2.0")


def test_condition_overrides_are_validated_when_the_file_is_read() -> None:
    """Every condition's overrides fail at load, before any game of any condition."""
    text = (
        MINIMAL
        + '\n[[conditions]]\nname = "c"\n[conditions.agents.mentor]\nmentor.responds = "no"\n'
    )
    with pytest.raises(ConfigError) as err:
        parse_experiment(text)
    assert err.value.path == "experiment.conditions[0].agents.mentor.mentor.responds"
    bad = (
        MINIMAL
        + '\n[[conditions]]\nname = "c"\n[conditions.agents.nobody]\nmentor.responds = false\n'
    )
    with pytest.raises(ConfigError, match="no agent 'nobody' in the experiment") as err:
        parse_experiment(bad)
    assert err.value.path == "experiment.conditions[0].agents.nobody"


def test_condition_overrides_merge_into_their_table() -> None:
    """An override replaces one key of a part; the part's other keys stay the agent's."""
    text = (
        MINIMAL.replace(
            'kind = "mentor"', 'kind = "mentor"\n[agents.mentor]\ntrust = "grim_trigger"'
        )
        + '\n[[conditions]]\nname = "c"\n[conditions.agents.mentor]\nmentor.responds = false\n'
    )
    cfg = parse_experiment(text)
    mentor = cfg.agents_for(cfg.conditions[0])[1]
    assert (mentor.mentor.responds, mentor.mentor.trust) == (False, "grim_trigger")


def test_the_maps_own_failure_and_step_limit_apply_unless_set() -> None:
    from ail.session import max_steps_of
    from mdp.domain import load_domain

    text = (
        Path(REGISTRY.entry("experiment", "fig2c").meta["folder"]) / "experiment.toml"
    ).read_text()
    cfg = parse_experiment(text)
    assert (cfg.failure, cfg.max_steps) == (None, None)
    domain = load_domain(cfg.domain, failure=cfg.failure)
    assert (domain.failure, max_steps_of(cfg, domain)) == (0.15, 150)  # open10.map's own
    set_both = parse_experiment("max_steps = 40\nfailure = 0.3\n" + text)
    assert max_steps_of(set_both, domain) == 40
    assert load_domain(set_both.domain, failure=set_both.failure).failure == 0.3


def test_a_relative_map_path_is_read_beside_the_experiment_file(tmp_path: Path) -> None:
    from mdp.domain import load_domain

    (tmp_path / "maps").mkdir()
    src = load_domain("open10").to_text().replace("name: open10", "name: mine")
    (tmp_path / "maps" / "mine.map").write_text(src)
    exp = tmp_path / "exp.toml"
    exp.write_text(MINIMAL.replace('domain = "open10"', 'domain = "maps/mine.map"'))
    cfg = load_experiment(exp)
    assert cfg.domain == str((tmp_path / "maps" / "mine.map").resolve())
    assert load_domain(cfg.domain).name == "mine"


def test_missing_required_key() -> None:
    with pytest.raises(ConfigError) as err:
        parse_experiment(MINIMAL.replace('domain = "open10"', ""))
    assert err.value.path == "experiment.domain"


def test_invalid_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_experiment("name = ")
    with pytest.raises(ConfigError, match="no such experiment file"):
        load_experiment(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="a folder, not an experiment file"):
        load_experiment(tmp_path)


def test_seed_flag() -> None:
    assert parse_seeds("1") == (1,)
    assert parse_seeds("3") == (1, 2, 3)
    assert parse_seeds("4,9") == (4, 9)
    assert parse_seeds("2-4") == (2, 3, 4)
    assert parse_seeds("5-5") == (5,)
    for bad, why in [("0", "N in"), ("x", "a-b"), ("1,1", "distinct"), ("", "a-b"),
                     ("3-1", "a <= b"), ("18446744073709551616,1", r"\[0, 2\*\*63 - 1\]"),
                     ("99999999999999999999", "N in")]:  # fmt: skip
        with pytest.raises(ConfigError, match=why):
            parse_seeds(bad)


def test_seeds_written_for_another_process_read_back_exactly() -> None:
    """What ``ail run`` passes its world (``format_seeds``) is read back as the same seeds:
    a lone seed 3 is not "3" (seeds 1..3), the bug that made ``ail run`` play seeds the
    experiment did not ask for."""
    rng = np.random.default_rng(0)
    cases = [(0,), (1,), (3,), (2**63 - 1,), (4, 9), (9, 4, 2)]
    cases += [tuple(int(s) for s in rng.choice(10**6, size=k, replace=False))
              for k in rng.integers(1, 8, size=50)]  # fmt: skip
    for seeds in cases:
        assert parse_seeds(format_seeds(seeds)) == seeds
    assert format_seeds((3,)) != "3"


def test_overrides() -> None:
    cfg = parse_experiment(MINIMAL).with_overrides(seeds=(7,), games=2)
    assert (cfg.seeds, cfg.games) == ((7,), 2)
    assert isinstance(cfg, ExperimentConfig)
    assert isinstance(cfg.agents[0], AgentConfig)
    assert tomllib.loads(dump_experiment(cfg))["seeds"] == [7]


def _settings_rows() -> dict[str, str]:
    """docs/PROTOCOL.md §4.2: key -> documented default (the table's third column)."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "PROTOCOL.md").read_text()
    table = doc.split("### 4.2 Agent settings", 1)[1].split("\n### ", 1)[0]
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        if len(cells) == 4 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[2].strip("`")
    return rows


def test_protocol_md_documents_every_agent_setting_with_its_default() -> None:
    """What an agent written from docs/PROTOCOL.md alone must know of Welcome.config."""
    import json

    import msgspec

    rows = _settings_rows()
    expected: dict[str, str] = {"name": "(required)", "kind": "(required)"}
    info = msgspec.inspect.type_info(AgentConfig)
    assert isinstance(info, msgspec.inspect.StructType)
    for f in info.fields:
        if isinstance(f.type, msgspec.inspect.StructType):  # a part: its own keys
            for sub in msgspec.structs.fields(f.type.cls):
                default = sub.default_factory() if sub.default is msgspec.NODEFAULT else sub.default
                expected[f"{f.name}.{sub.name}"] = json.dumps(default)
        elif f.name not in expected:
            expected[f.name] = json.dumps(f.default)
    assert rows == expected


def test_protocol_md_lists_every_strategys_parameters_as_the_code_defines_them() -> None:
    """§4.2's strategy table against the registry: every honesty and trust strategy, each
    with its constructor's keyword parameters (what its ``*_params`` may set)."""
    from mdp.registry import REGISTRY

    doc = (Path(__file__).resolve().parents[1] / "docs" / "PROTOCOL.md").read_text()
    table = doc.split("| setting | strategy | parameters |", 1)[1].split("\n\n", 1)[0]
    rows = {}
    for line in table.splitlines()[2:]:
        setting, name, params = (c.strip().strip("`") for c in line.strip().strip("|").split("|"))
        rows[(setting, name)] = "" if params == "—" else params
    expected = {(setting, e.name): e.parameters()
                for kind, setting in (("honesty", "observer.honesty"), ("trust", "mentor.trust"))
                for e in REGISTRY.entries(kind)}  # fmt: skip
    assert rows == expected
    assert expected[("observer.honesty", "cheat_every")] == "k: int = 3"  # read, not pasted


ABLATED = (
    MINIMAL.replace('kind = "observer"', 'kind = "observer"\n[agents.observer]\ndelta = 0.9')
    + '\n[[conditions]]\nname = "paid"\n'
    + '\n[[conditions]]\nname = "control"\n[conditions.agents.mentor]\nmentor.responds = false\n'
    + '\n[[ablations]]\nname = "impatient"\ndescription = "δ = 0.7"\n'
    + "[ablations.agents.observer]\nobserver.delta = 0.7\n"
)


def test_an_ablation_changes_every_condition_and_keeps_their_own_overrides() -> None:
    base = parse_experiment(ABLATED)
    cfg = base.ablated("impatient")
    assert (cfg.label, cfg.name, cfg.ablation, cfg.ablations) == (
        "t@impatient",
        "t",
        "impatient",
        (),
    )
    for cond, responds in (("paid", True), ("control", False)):
        obs, men = cfg.agents_for(cfg.condition(cond))
        assert obs.observer.delta == 0.7 and men.mentor.responds is responds
    assert [a.observer.delta for a in base.agents_for(base.condition("paid"))][:1] == [0.9]
    again = parse_experiment(dump_experiment(cfg))  # a run's config.toml says what it ran
    assert again.label == "t@impatient" and again.agents[0].observer.delta == 0.7


def test_ablations_are_validated_when_the_file_is_read() -> None:
    with pytest.raises(ConfigError) as err:
        parse_experiment(ABLATED.replace("observer.delta = 0.7", "observer.delta = 7"))
    assert err.value.path == "experiment.ablations[0].agents.observer.observer.delta"
    with pytest.raises(ConfigError, match="no agent 'nobody' in the experiment") as err:
        parse_experiment(
            ABLATED.replace("[ablations.agents.observer]", "[ablations.agents.nobody]")
        )
    assert err.value.path == "experiment.ablations[0].agents.nobody"
    with pytest.raises(ConfigError, match="'impatient' is also ablations") as err:
        parse_experiment(ABLATED + '\n[[ablations]]\nname = "impatient"\ndescription = "x"\n')
    assert err.value.path == "experiment.ablations[1].name"
    with pytest.raises(ConfigError) as err:
        parse_experiment(ABLATED.replace('description = "δ = 0.7"\n', ""))
    assert err.value.path.startswith("experiment.ablations[0]")
    with pytest.raises(ConfigError, match="has no ablation 'lazy'; have: impatient"):
        parse_experiment(ABLATED).ablated("lazy")


def test_a_shipped_ablation_is_named_with_an_at(tmp_path: Path) -> None:
    cfg = load_experiment("fig2b@delta_0.7")
    assert cfg.label == "fig2b@delta_0.7" and cfg.agents[0].observer.delta == 0.7
    assert load_experiment("fig2b").agents[0].observer.delta == 0.9  # the paper's default
    with pytest.raises(ConfigError, match="no ablation"):
        load_experiment("fig2b@nope")
    (tmp_path / "x.map").write_text((ROOT / "mdp" / "domains" / "open10.map").read_text())
    text = ABLATED.replace('description = "δ = 0.7"', 'description = "x"\ndomain = "x.map"')
    (tmp_path / "e.toml").write_text(text)
    assert load_experiment(f"{tmp_path / 'e.toml'}@impatient").domain == str(tmp_path / "x.map")


@pytest.mark.parametrize(
    ("edit", "where", "why"),
    [
        ('name = "../evil"', "experiment.name", "matching regex"),  # a folder outside results/
        ("games = 100000000000000000000000", "experiment.games", "<= 1000000"),
        ("max_steps = 100000000000000000000000", "experiment.max_steps", "<= 1000000"),
        ("record_games = [50]", "experiment.record_games", "expected games in [-1, 3)"),
    ],
)
def test_values_no_run_could_use_are_refused_up_front(edit: str, where: str, why: str) -> None:
    key = edit.split(" = ", maxsplit=1)[0]
    text = "\n".join(
        line for line in MINIMAL.splitlines() if not line.startswith(f"{key} =")
    ).replace('domain = "open10"', f'domain = "open10"\n{edit}')
    with pytest.raises(ConfigError) as info:
        parse_experiment(text)
    assert info.value.path == where and why in info.value.message, str(info.value)


@pytest.mark.parametrize(
    ("table", "where", "message"),
    [
        ('kind = "spy"', "experiment.agents[0].kind",
         "expected one of 'observer', 'mentor', 'both', got str 'spy'"),
        ('kind = "observer"\n[agents.observer]\nng_mu0 = "mentor"',
         "experiment.agents[0].observer.ng_mu0", "expected one of a number, 'observer'"),
        ('kind = "observer"\n[agents.observer]\nask_only = ["ghost"]',
         "experiment.agents[0].observer.ask_only", "got ['ghost']"),  # not a condition's
    ],
)  # fmt: skip
def test_a_value_outside_its_choices_names_them(table: str, where: str, message: str) -> None:
    text = MINIMAL.replace('kind = "observer"', table, 1)
    with pytest.raises(ConfigError) as info:
        parse_experiment(text)
    assert info.value.path == where and message in info.value.message, str(info.value)


@pytest.mark.parametrize("reserved", ["world", "watcher", "router"])
def test_an_agent_may_not_take_a_name_the_run_reserves(reserved: str) -> None:
    """The ledger's world account, the listen-only login, a router's login."""
    with pytest.raises(ConfigError) as info:
        parse_experiment(MINIMAL.replace('name = "mentor"', f'name = "{reserved}"'))
    assert info.value.path == "experiment.agents[1].name" and reserved in info.value.message


BOTH = MINIMAL.replace('name = "mentor"\nkind = "mentor"', 'name = "mentor"\nkind = "both"')


def test_one_process_kind_hosts_an_agent_in_every_condition() -> None:
    """An agent of kind both that one condition makes a mentor sits in a mentor process
    (which hosts both too); observer in one condition and mentor in another: no process
    hosts it in both, refused where the second kind is written."""
    from ail.launcher import processes
    from protocol.messages import Kind

    cfg = parse_experiment(BOTH + '[[conditions]]\nname = "a"\n[conditions.agents.mentor]\n'
                           'kind = "mentor"\n[[conditions]]\nname = "b"\n')  # fmt: skip
    assert cfg.seats == {"observer": Kind.OBSERVER, "mentor": Kind.MENTOR}
    assert processes(cfg)["mentor"].command == "mentor"
    assert parse_experiment(BOTH).seats["mentor"] is Kind.BOTH
    text = BOTH + "".join(
        f'[[conditions]]\nname = "{c}"\n[conditions.agents.mentor]\nkind = "{k}"\n'
        for c, k in (("a", "observer"), ("b", "mentor"))
    )
    with pytest.raises(ConfigError) as info:
        parse_experiment(text)
    assert info.value.path == "experiment.conditions[1].agents.mentor.kind"
    assert "expected observer or both" in info.value.message


def test_an_ablations_games_must_reach_the_recorded_games() -> None:
    text = ABLATED.replace("games = 3", "games = 3\nrecord_games = [2]").replace(
        'description = "δ = 0.7"', 'description = "δ = 0.7"\ngames = 2'
    )
    with pytest.raises(ConfigError) as info:
        parse_experiment(text)
    assert info.value.path == "experiment.ablations[0].games"


def test_a_strategys_parameters_belong_to_it_in_an_override() -> None:
    """A condition that names another strategy drops the base's parameters (they were the
    other strategy's); a parameter table replaces the base's; the same strategy restated
    keeps them."""
    base = MINIMAL.replace(
        'name = "observer"\nkind = "observer"',
        'name = "observer"\nkind = "observer"\n[agents.observer]\nhonesty = "cheat_every"\n'
        "honesty_params = {k = 2}",
    )
    conds = {
        "other": 'observer.honesty = "always_cheat"',
        "cleared": 'observer.honesty = "always_cheat"\nobserver.honesty_params = {}',
        "same": 'observer.honesty = "cheat_every"',
        "params": "observer.honesty_params = {k = 3}",
    }
    cfg = parse_experiment(base + "".join(
        f'[[conditions]]\nname = "{c}"\n[conditions.agents.observer]\n{o}\n'
        for c, o in conds.items()
    ))  # fmt: skip
    got = {}
    for cond in cfg.conditions:
        obs = cfg.agents_for(cond)[0].observer
        got[cond.name] = (obs.honesty, obs.honesty_params)
    assert got == {
        "other": ("always_cheat", {}),
        "cleared": ("always_cheat", {}),
        "same": ("cheat_every", {"k": 2}),
        "params": ("cheat_every", {"k": 3}),
    }


PLUGIN = """
from mentor_agent.trust import TrustStrategy

class NotOne:
    pass
"""


@pytest.mark.parametrize(
    ("edit", "path", "message"),
    [
        # a Struct's own check of a field is placed at that field
        (
            'kind = "mentor"\n[agents.mentor]\ntrust = "nonesuch"',
            "agents[1].mentor.trust",
            "unknown trust 'nonesuch'; known: ",
        ),
        (
            'kind = "mentor"\n[agents.mentor]\ntrust = "grim_trigger"\ntrust_params = {g = 1}',
            "agents[1].mentor.trust_params.g",
            "grim_trigger: expected no parameter",
        ),
        ('kind = "mentor"\nbrain = "nonesuch"', "agents[1].brain", "unknown brain 'nonesuch'"),
        (
            'kind = "mentor"\n[agents.mentor]\ntrust = "plug.py:NotOne"',
            "agents[1].mentor.trust",
            "is the class NotOne, not a subclass of mentor_agent.trust.TrustStrategy",
        ),
        # a dict's key is named, not msgspec's [...]
        (
            'kind = "mentor"\n[[conditions]]\nname = "c"\n[conditions.agents]\nmentor = 5',
            "conditions[0].agents.mentor",
            "expected a table, got int 5",
        ),
        # what a missing key should be
        (
            'name = "x"',
            "agents[2].kind",
            "missing required key (one of 'observer', 'mentor', 'both')",
        ),
        (
            'kind = "mentor"\n[[conditions]]\nname = "a,b"',
            "conditions[0].name",
            "expected str matching regex",
        ),
        # a name is a folder and a part of every run id: at most 100 characters
        (
            'kind = "mentor"\n[[conditions]]\nname = "' + "c" * 101 + '"',
            "conditions[0].name",
            "expected str of length <= 100",
        ),
        (
            'kind = "mentor"\n[[ablations]]\nname = "other"\ndescription = "d"\n'
            'domain = "missing.map"',
            "ablations[0].domain",
            "no map file at ",
        ),
        # an ablation's own override of an agent is named there, with or without its map
        (
            'kind = "mentor"\n[[ablations]]\nname = "other"\ndescription = "d"\n'
            'domain = "maze12"\n[ablations.agents.mentor]\nrole = "ghost"',
            "ablations[0].agents.mentor.role",
            "no role 'ghost' in domain 'maze12'",
        ),
        (
            'kind = "mentor"\n[[ablations]]\nname = "other"\ndescription = "d"\n'
            '[ablations.agents.mentor]\nrole = "ghost"',
            "ablations[0].agents.mentor.role",
            "no role 'ghost' in domain 'open10'",
        ),
        # an ablation's map that lacks the agents' roles is the ablation's error
        (
            'kind = "mentor"\n[[ablations]]\nname = "other"\ndescription = "d"\n'
            'domain = "machine_shop"',
            "ablations[0].domain",
            "'machine_shop' does not fit the experiment: experiment.agents[0].role: no role",
        ),
    ],
)
def test_each_bad_value_is_named_where_it_was_written(
    tmp_path: Path, edit: str, path: str, message: str
) -> None:
    """The path points at the key the file got wrong (written by hand from the file below)
    and the message says what it should be; an ablation's map is checked with the file."""
    (tmp_path / "plug.py").write_text(PLUGIN)
    exp = tmp_path / "e.toml"
    exp.write_text(MINIMAL.replace('kind = "mentor"', edit) if "kind" in edit else
                   MINIMAL + "[[agents]]\n" + edit + "\n")  # fmt: skip
    with pytest.raises(ConfigError) as err:
        load_experiment(exp)
    assert err.value.path == "experiment." + path
    assert message in err.value.message, err.value.message


def test_no_conditions_and_the_summarys_own_name_are_refused() -> None:
    """``conditions = []`` played nothing and said complete; an agent named ``_combined``
    vanished from the summary under the condition's total."""
    with pytest.raises(ConfigError) as err:
        parse_experiment(MINIMAL.replace("games = 3", "games = 3\nconditions = []"))
    assert err.value.path == "experiment.conditions"
    with pytest.raises(ConfigError) as err:
        parse_experiment(MINIMAL.replace('name = "mentor"', 'name = "_combined"'))
    assert err.value.path == "experiment.agents[1].name"


def test_protocol_md_documents_every_experiment_key_with_its_default() -> None:
    """§12's table, for someone who writes an experiment file for agents of their own:
    every key in the Struct's order, a default written as it is where it is a value."""
    import json

    from ail.config import INTERNAL_KEYS

    doc = (Path(__file__).resolve().parents[1] / "docs" / "PROTOCOL.md").read_text()
    table = doc.split("## 12. A world for your own agents", 1)[1]
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[2]
    fields = [f for f in msgspec.structs.fields(ExperimentConfig) if f.name not in INTERNAL_KEYS]
    assert list(rows) == [f.name for f in fields]
    for f in fields:
        if f.required:
            assert rows[f.name] == "(required)", f.name
            continue
        default = f.default_factory() if f.default is msgspec.NODEFAULT else f.default
        if default is None or (isinstance(default, tuple) and default and not
                               all(isinstance(x, int) for x in default)):  # fmt: skip
            continue  # said in words: the map's own value, the one default condition
        value = list(default) if isinstance(default, tuple) else default
        assert rows[f.name] == f"`{json.dumps(value)}`", f.name


def test_many_agent_mistakes_are_named_where_they_are_written() -> None:
    """A repeated name at the repeat, a condition's unknown agent at its key, and an
    observer that would ask only itself (it would make no offer, silently)."""
    twice = MINIMAL + '\n[[agents]]\nname = "mentor"\nkind = "mentor"\n'
    with pytest.raises(ConfigError, match=r"'mentor' is also agents\[1\]\.name") as err:
        parse_experiment(twice)
    assert err.value.path == "experiment.agents[2].name"
    ghost = (
        MINIMAL + '\n[[conditions]]\nname = "a"\n[conditions.agents.o5]\nmentor.responds = false\n'
    )
    with pytest.raises(ConfigError, match=r"expected one of \['observer', 'mentor'\]") as err:
        parse_experiment(ghost)
    assert err.value.path == "experiment.conditions[0].agents.o5"
    selfish = MINIMAL.replace(
        'kind = "observer"', 'kind = "both"\nobserver.ask_only = ["observer"]'
    )
    with pytest.raises(ConfigError, match="not the agent's own") as err:
        parse_experiment(selfish)
    assert err.value.path == "experiment.agents[0].observer.ask_only"


def test_an_override_renames_nothing_and_an_ablation_keeps_one_kind_per_agent() -> None:
    """A condition or an ablation that renamed an agent passed the file's checks (the
    reserved names, one seat per name) and failed later, or played another agent; an
    ablation that made an agent a mentor where a condition makes it an observer gave
    ``ail run`` an agent no one process can host."""
    rename = MINIMAL + '\n[[conditions]]\nname = "c"\n[conditions.agents.mentor]\nname = "world"\n'
    with pytest.raises(ConfigError, match="cannot rename") as err:
        parse_experiment(rename)
    assert err.value.path == "experiment.conditions[0].agents.mentor.name"
    ablate = (MINIMAL + '\n[[ablations]]\nname = "x"\ndescription = "d"\n'
              '[ablations.agents.mentor]\nname = "m2"\n')  # fmt: skip
    with pytest.raises(ConfigError, match="cannot rename") as err:
        parse_experiment(ablate)
    assert err.value.path == "experiment.ablations[0].agents.mentor.name"
    flip = (MINIMAL.replace('name = "mentor"\nkind = "mentor"', 'name = "mentor"\nkind = "both"')
            + '\n[[conditions]]\nname = "a"\n[[conditions]]\nname = "b"\n'
            '[conditions.agents.mentor]\nkind = "observer"\n'
            '\n[[ablations]]\nname = "x"\ndescription = "d"\n'
            '[ablations.agents.mentor]\nkind = "mentor"\n')  # fmt: skip
    with pytest.raises(
        ConfigError, match=r"as at experiment\.ablations\[0\]\.agents\.mentor"
    ) as err:
        parse_experiment(flip)
    assert err.value.path == "experiment.conditions[1].agents.mentor.kind"


def test_a_plugins_parameters_read_well_without_postponed_annotations() -> None:
    """A plugin module without ``from __future__ import annotations`` holds classes, not
    strings: ``k: <class 'int'> = 3`` was printed, and ``<class 'inspect._empty'>`` for a
    parameter with no annotation (a code review)."""
    from mdp.registry import Entry

    source = "class C:\n    def __init__(self, *, k: int = 3, m=2, q: float) -> None: pass"
    for inherit in (False, True):  # evaluated annotations, then postponed ones (strings)
        ns: dict[str, object] = {}
        exec(compile(source, "<plugin>", "exec", dont_inherit=not inherit), ns)
        assert Entry("trust", "c", ns["C"]).parameters() == "k: int = 3, m = 2, q: float"
