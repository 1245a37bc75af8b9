"""`ail sim` end to end: the results folder's contract and byte-identical reruns."""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import msgspec
import pytest
from conftest import read_events

from ail.cli import main
from world_server.ledger import replay

CONTRACT_COLUMNS = [
    "condition", "seed", "game", "agent", "kind", "role", "steps", "env_return", "paid",
    "received", "net", "offers", "accepted", "honored",
]  # fmt: skip


def run(args: list[str]) -> int:
    return main(args)


@pytest.fixture(scope="module")
def fig2b_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    a = tmp_path_factory.mktemp("a")
    b = tmp_path_factory.mktemp("b")
    for out in (a, b):
        assert (
            run(["sim", "fig2b", "--seeds", "1", "--games", "30", "--out", str(out), "--quiet"])
            == 0
        )
    return a, b


def test_results_folder_has_the_contract_files(fig2b_runs: tuple[Path, Path]) -> None:
    out, _ = fig2b_runs
    for name in ("games.csv", "events.jsonl", "summary.json", "config.toml", "ledger.jsonl"):
        assert (out / name).is_file(), name
    with (out / "games.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[: len(CONTRACT_COLUMNS)] == CONTRACT_COLUMNS
    # one row per (condition, seed, game, agent): 2 conditions × 30 games × 2 agents
    keys = {(r["condition"], r["seed"], r["game"], r["agent"]) for r in rows}
    assert len(rows) == len(keys) == 2 * 30 * 2
    assert {r["condition"] for r in rows} == {"side_payments", "control"}
    assert {(r["agent"], r["kind"], r["role"]) for r in rows} == {
        ("observer", "observer", "observer"),
        ("mentor", "mentor", "mentor"),
    }  # fig2b's agents play the domain roles of their names
    for r in rows:
        net = float(r["env_return"]) - float(r["paid"]) + float(r["received"])
        assert float(r["net"]) == pytest.approx(net, abs=1e-9)
        assert 0 <= int(r["steps"]) <= 150
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert (cfg["name"], cfg["games"], cfg["seeds"]) == ("fig2b", 30, [1])
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["conditions"]) == {"side_payments", "control"}


def test_control_mentor_accepts_nothing(fig2b_runs: tuple[Path, Path]) -> None:
    out, _ = fig2b_runs
    with (out / "games.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["condition"] == "control"]
    assert sum(int(r["accepted"]) for r in rows) == 0
    assert sum(float(r["paid"]) for r in rows) == 0.0
    control = [e for e in read_events(out) if e["condition"] == "control"]
    assert control and {e["type"] for e in control} <= {"Offer", "Answer"}
    answers = [e for e in control if e["type"] == "Answer"]
    assert {(e["accepted"], e["reason"]) for e in answers} == {(False, "ignores_offers")}


def test_ledger_file_matches_the_rows(fig2b_runs: tuple[Path, Path]) -> None:
    out, _ = fig2b_runs
    with (out / "games.csv").open() as f:
        rows = list(csv.DictReader(f))
    for cond in ("side_payments", "control"):
        balances = replay(out / "ledger.jsonl", condition=cond, seed=1)
        assert sum(balances.values()) == pytest.approx(0.0, abs=1e-9)
        last = [r for r in rows if r["condition"] == cond and r["game"] == "29"]
        for r in last:
            assert balances[r["agent"]] == pytest.approx(float(r["balance"]), abs=1e-6)


def test_rerun_is_byte_identical(fig2b_runs: tuple[Path, Path]) -> None:
    a, b = fig2b_runs
    for name in ("games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_bad_experiment_file_is_one_precise_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ndomain = "open10"\ngames = "lots"\nagents = []\n')
    assert run(["sim", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "experiment.games: expected int, got str 'lots'" in err


def test_unknown_experiment_and_bad_flags(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["sim", "fig9"]) == 2
    assert "unknown experiment 'fig9'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        run(["sim", "fig2b", "--games", "0"])
    assert exc.value.code == 2
    for argv, why in [
        (["sim", "fig2b", "--games", "10000000"], "at most 1000000 games"),
        (["sim", "fig2b", "--seeds", "3-1"], "a <= b"),
        (["run", "fig2b", "--listen", "garbage"], "field '--listen'"),  # before any process
    ]:
        with pytest.raises(SystemExit) as exc:
            run(argv)
        assert exc.value.code == 2 and why in capsys.readouterr().err, argv


def test_a_bad_cluster_address_is_refused_before_the_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("distributed")
    for address, why in [("bogus", "expected tcp://HOST:PORT"),
                         ("tcp://127.0.0.1", "expected tcp://HOST:PORT")]:  # fmt: skip
        out = tmp_path / "out"
        assert run(["sim", "fig2b", "--cluster", address, "--out", str(out)]) == 2
        assert why in capsys.readouterr().err and not out.exists()


def test_console_script_lists_the_registry() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "ail.cli", "list"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    for name in ("maze12", "fig2b", "grim_trigger", "honest"):
        assert name in out


BAD_FILES = {
    # what is wrong -> (the text of the file after its name and map, the precise message)
    "honesty": ('[agents.observer]\nhonesty = "sometimes"\n', "unknown honesty 'sometimes'"),
    "condition trust": (
        '\n[[conditions]]\nname = "c"\ndescription = "d"\n[conditions.agents.mentor]\n'
        'mentor.trust = "nope"\n',
        "unknown trust 'nope'",
    ),
    "role": ('role = "purple"\n', "purple"),
}


@pytest.mark.parametrize("command", ["sim", "run", "world"])
@pytest.mark.parametrize("bad", list(BAD_FILES))
def test_every_launcher_refuses_a_bad_experiment_before_any_game(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, bad: str
) -> None:
    """A bad strategy name, a bad override in a later condition, a role the map lacks:
    exit 2 with one precise line, before any process starts or any file is written
    (``ail run`` used to exit 0 after 3,000 lines of no-op games)."""
    text, message = BAD_FILES[bad]
    head = (
        'name = "bad"\ndomain = "maze12"\ngames = 3\nseeds = [1]\n\n[[agents]]\n'
        'name = "observer"\nkind = "observer"\n'
    )
    tail = '\n[[agents]]\nname = "mentor"\nkind = "mentor"\n'
    body = head + tail + text if bad == "condition trust" else head + text + tail
    path = tmp_path / "bad.toml"
    path.write_text(body)
    out = tmp_path / "out"
    extra = ["--run", "r"] if command == "world" else []
    before = set(live_children())
    assert run([command, str(path), "--out", str(out), "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not out.exists()
    assert set(live_children()) == before  # no world, no agent was started


def live_children() -> list[int]:
    from conftest import children_of

    return children_of(os.getpid())


def test_version_list_and_every_subcommand_describes_itself(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from importlib.metadata import version

    from ail.cli import build_parser

    with pytest.raises(SystemExit) as exc:
        run(["--version"])
    assert (
        exc.value.code == 0
        and capsys.readouterr().out.strip() == f"ail {version('active-imitation')}"
    )
    with pytest.raises(SystemExit) as exc:
        run(["list", "foo"])
    assert exc.value.code == 2 and "invalid choice: 'foo'" in capsys.readouterr().err
    assert run(["list", "experiment"]) == 0
    shown = capsys.readouterr().out
    assert "fig2b" in shown and "side_payments, control" in shown and "maze12" in shown
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in sub.choices.items():
        assert command.description, f"ail {name} --help has no description"


def test_a_ctrl_c_while_the_cli_imports_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The ``ail`` command's first second is imports: a Ctrl-C there ends as any other
    interruption (exit 130, one line), not in a traceback."""
    import types

    from ail import entry

    class Importing(types.ModuleType):
        def __getattr__(self, name: str) -> object:
            raise KeyboardInterrupt

    monkeypatch.setitem(sys.modules, "ail.cli", Importing("ail.cli"))
    assert entry.main() == entry.EXIT_INTERRUPTED == 130
    assert capsys.readouterr().err == "ail: interrupted\n"


def test_a_second_signal_while_ail_run_stops_its_processes_changes_nothing() -> None:
    """The first signal raises (every child is then stopped); one more during the stop is
    ignored rather than cutting it short with a traceback; afterwards the handlers are
    the caller's again."""
    import signal

    from ail import launcher
    from ail.lifetime import Terminated, raising_on_signals

    before = signal.getsignal(signal.SIGINT)
    with raising_on_signals(*launcher.SIGNALS, once=True):  # as launch() sets them
        handler = signal.getsignal(signal.SIGINT)
        assert callable(handler)
        with pytest.raises(Terminated):
            handler(signal.SIGINT, None)
        assert all(signal.getsignal(s) == signal.SIG_IGN for s in launcher.SIGNALS)
    assert signal.getsignal(signal.SIGINT) == before


def test_the_summary_table_says_when_the_world_refused_what_an_agent_said() -> None:
    """A run whose agent broke a rule the world enforces (an offer answered ``invalid``, a
    mentor's answer replaced by ``timeout``) completes, and its table says so: the only
    other trace is the events."""
    from ail.cli import summary_table

    clean = {"status": "complete", "conditions": {}, "world": {"r1": {"bad_offers": 0,
             "bad_replies": 0}}}  # fmt: skip
    assert "the world answered" not in summary_table(clean)
    broke = {**clean, "world": {"r1": {"bad_offers": 3, "bad_replies": 0},
                                "r2": {"bad_offers": 2, "bad_replies": 1}}}  # fmt: skip
    assert "answered 5 offers invalid and replaced 1 mentor answers" in summary_table(broke)
    short = {**clean, "world": {"r1": {"insolvent": 2}, "r2": {"insolvent": 1}}}
    assert "3 contracts count as cheated because the payer's balance" in summary_table(short)
    assert "balance could not" not in summary_table(clean)


def test_a_results_folder_that_cannot_be_made_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An OSError from the results folder (here a file where a folder must go; a read-only
    or full disk alike) is one line naming the path, exit 1, not a traceback."""
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "x"
    assert run(["sim", "fig2b", "--seeds", "1", "--games", "1", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"ail sim: error: Not a directory: {out}"


def test_the_launcher_says_why_the_world_never_became_ready() -> None:
    """A world that exits before READY (a busy port, a refused folder: its own error is on
    stderr) and one that prints something else are told apart, not one vague line."""
    from ail.launcher import LaunchError, _read_ready

    cases = {
        "import sys; sys.exit(2)": "the world exited with code 2 before it was ready",
        "print('hello')": "the world printed 'hello' instead of 'READY'",
    }
    for code, said in cases.items():
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        with pytest.raises(LaunchError, match=said):
            _read_ready(proc, 30.0)
        proc.wait(10)
        assert proc.stdout is not None
        proc.stdout.close()


def test_the_worlds_output_after_ready_is_read_to_its_end() -> None:
    """A pipe nobody reads stops its writer once full (64 KiB): a world that printed more
    after READY (a plugin's prints, say) would hang its run."""
    from ail.launcher import _read_ready

    code = "import sys; print('READY r -', flush=True); sys.stdout.write('y' * 300_000)"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert _read_ready(proc, 30.0) == "READY r -"
        assert proc.wait(20) == 0
    finally:
        proc.kill()
        proc.wait()


def test_a_killed_runs_private_folder_is_removed_by_the_next(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``ail run --secure`` SIGKILLed cannot remove its passwords' folder: the next run
    removes this user's folders whose process is gone, and no other."""
    import tempfile

    from ail.lifetime import owned_tempdir

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    gone = subprocess.Popen([sys.executable, "-c", ""])
    gone.wait(10)
    dead = tmp_path / f"ail-acl-{gone.pid}-abc"
    (dead / "sub").mkdir(parents=True)
    (dead / "sub" / "users.txt").write_text("secret")
    live = tmp_path / f"ail-acl-{os.getppid()}-def"  # pytest's parent is alive
    live.mkdir()
    target = tmp_path / "elsewhere"
    target.mkdir()
    link = tmp_path / f"ail-acl-{gone.pid}-lnk"
    link.symlink_to(target)
    other_kind = tmp_path / f"ail-pool-{gone.pid}-x"
    other_kind.mkdir()
    mine = owned_tempdir("acl")
    try:
        assert Path(mine.name).name.startswith(f"ail-acl-{os.getpid()}-")
        assert not dead.exists()
        assert live.is_dir() and link.is_symlink() and target.is_dir() and other_kind.is_dir()
    finally:
        mine.cleanup()
    assert not Path(mine.name).exists()


def test_demo_and_tournament_replace_only_their_own_results(tmp_path: Path) -> None:
    """`ail demo` and `ail tournament` replace their own earlier results by default; a
    folder of another run (an `ail sim`'s, or one rewritten since) is refused: they wiped
    a finished fig2b folder (320 rows to 12) without a word."""
    from ail.config import ConfigError
    from ail.results import check_own, mark_own

    out = tmp_path / "r"
    check_own(out, "ail-demo", force=False)  # nothing there yet
    out.mkdir()
    (out / "games.csv").write_text("condition\n")
    (out / "summary.json").write_text('{"status": "complete"}')
    with pytest.raises(ConfigError, match="did not write"):
        check_own(out, "ail-demo", force=False)  # a sim's folder
    check_own(out, "ail-demo", force=True)
    mark_own(out, "ail-demo")
    check_own(out, "ail-demo", force=False)  # its own
    with pytest.raises(ConfigError, match="ail tournament did not write"):
        check_own(out, "ail-tournament", force=False)
    (out / "summary.json").write_text('{"status": "complete", "experiment": "other"}')
    with pytest.raises(ConfigError):  # another run wrote there since
        check_own(out, "ail-demo", force=False)


def test_force_replaces_the_figures_with_the_results(tmp_path: Path) -> None:
    """`--force` left the old run's figures beside the new results; a file of the user's
    own stays."""
    out = tmp_path / "r"
    args = ["sim", "fig2b", "--seeds", "1", "--games", "1", "--out", str(out), "--quiet"]
    assert main(args) == 0
    for name in ("fig2b_cumulative.png", "fig2b_map.png", "mine.png"):
        (out / name).write_bytes(b"png")
    assert main([*args, "--force"]) == 0
    assert sorted(p.name for p in out.glob("*.png")) == ["mine.png"]


def test_a_flag_a_subcommand_does_not_take_is_said_by_that_subcommand(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """`ail run --step-timeout 5` (a flag of `ail world`) said "ail: error:" with the top
    level's usage; it names the subcommand, with its own usage."""
    with pytest.raises(SystemExit) as end:
        run(["run", "fig2b", "--step-timeout", "5"])
    assert end.value.code == 2
    err = capsys.readouterr().err
    assert "ail run: error: unrecognized arguments: --step-timeout 5" in err
    assert err.startswith("usage: ail run ")


def test_an_agent_named_with_a_leading_dash_gets_its_name_and_a_long_run_id_fits_a_key() -> None:
    """Names are [A-Za-z0-9_.-]{1,64}: ``--name -m`` is argparse's option ``-m``, so the
    launcher writes ``--name=-m``; a run id from a 70-character experiment name is cut to
    one key chunk (64 characters), unique by its PID and clock tail (from a review on
    unseen experiments: both made ``ail run`` fail where ``ail sim`` ran)."""
    from ail.cli import build_parser
    from ail.config import load_experiment
    from ail.launcher import AgentProcess, agent_args, run_id_for
    from protocol.keys import check_name

    args = agent_args(AgentProcess("mentor", ("-m", "m.2")), "r1", "tcp/127.0.0.1:1", None, ())
    parsed = build_parser().parse_args(args)
    assert parsed.name == ["-m", "m.2"] and parsed.run == "r1"
    cfg = msgspec.structs.replace(load_experiment("fig2b"), name="e" * 70)
    rid = run_id_for(cfg)
    assert len(rid) == 64 and check_name("run", rid) == rid and rid.startswith("e" * 40)
    assert rid.split("-")[1] == str(os.getpid())


def test_an_agent_process_refusing_its_command_line_stops_the_run_at_once() -> None:
    """An agent that exits 2 (argparse refused its arguments) would fail the same way at
    every restart, and its world would wait out its join timeout: the launcher says so
    and returns 2 at once, its world stopped by the caller (``Launch.stop``)."""
    import time

    from ail.launcher import Launch, _supervise

    procs = Launch()
    procs.world = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                                   text=True)  # fmt: skip
    bad = [sys.executable, "-c", "import sys; sys.exit(2)"]
    procs.agents["m"] = subprocess.Popen(bad, text=True)
    try:
        t0 = time.monotonic()
        assert _supervise(procs, {"m": bad}, {"m": "agent 'm'"}, restart=True) == 2
        assert time.monotonic() - t0 < 20.0  # not the world's 120 s join timeout
    finally:
        procs.stop()
    assert procs.world.poll() is not None


def test_a_summary_says_which_ablation_was_run(tmp_path: Path) -> None:
    """summary.json names the ablation (it named the experiment alone: a folder of
    fig2d@mu0_observer read as fig2d's), and "" for the paper's method."""
    for label, ablation in (("fig2d@mu0_observer", "mu0_observer"), ("fig2d", "")):
        out = tmp_path / label
        code = main(["sim", label, "--seeds", "1", "--games", "1", "--out", str(out), "--quiet"])
        assert code == 0
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        assert (summary["experiment"], summary["ablation"]) == ("fig2d", ablation)


def test_ail_claims_checks_a_shipped_or_a_users_own_claims_and_exits_by_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``ail claims DIR``: a shipped experiment's claims by its name; ``--claims FILE``:
    a user's own (a user's experiment had no way to have claims: a researcher's review);
    exit 0 when all hold, 1 when one does not, 2 when none applies."""
    out = tmp_path / "fig2d"
    assert main(["sim", "fig2d", "--seeds", "1", "--games", "2", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["claims", str(out)]) == 1  # 2 games, 1 seed: the paper's claims cannot hold
    assert "[fig2d] DOES NOT HOLD" in capsys.readouterr().out
    mine = tmp_path / "mine.py"
    mine.write_text(
        "from ail.claims import Claim\n"
        "def claims(res):\n"
        "    n = len(res.games)\n"
        "    return [Claim('mine', 'rows were written', n > 0, {'rows': n}),\n"
        "            Claim('mine', 'more than a million rows', n > 10**6, {'rows': n})]\n",
        encoding="utf-8",
    )
    assert main(["claims", str(out), "--claims", str(mine)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("[mine] holds: rows were written")
    assert lines[1].startswith("[mine] DOES NOT HOLD: more than a million rows")
    mine.write_text("def claims(res):\n    return []\n", encoding="utf-8")
    assert main(["claims", str(out), "--claims", str(mine)]) == 2
    assert "no claims for experiment 'fig2d'" in capsys.readouterr().err
    assert main(["claims", str(out), "--claims", str(tmp_path / "missing.py")]) == 2
    mine.write_text(  # a dataclass needs its module registered; a bug of its own is exit 2
        "from __future__ import annotations\nfrom dataclasses import dataclass\n"
        "from ail.claims import Claim\n@dataclass\nclass Row:\n    y: int = 0\n"
        "def claims(res):\n    return [Claim('mine', 'a dataclass', Row().y == 0)]\n",
        encoding="utf-8",
    )
    assert main(["claims", str(out), "--claims", str(mine)]) == 0
    mine.write_text("def claims(res):\n    return 1 / 0\n", encoding="utf-8")
    assert main(["claims", str(out), "--claims", str(mine)]) == 2
    assert "ZeroDivisionError" in capsys.readouterr().err


def test_a_users_experiment_may_not_take_a_shipped_experiments_name(tmp_path: Path) -> None:
    """A user's file named ``market`` took the shipped market's claims and its rows in
    the report (a researcher's review): refused at its name; the shipped file by its own
    path still loads."""
    from ail.config import ConfigError, load_experiment
    from mdp.registry import REGISTRY

    shipped = Path(REGISTRY.entry("experiment", "market").meta["folder"]) / "experiment.toml"
    copy = tmp_path / "experiment.toml"
    copy.write_text(shipped.read_text(encoding="utf-8"), encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_experiment(copy)
    assert err.value.path == "experiment.name" and "shipped experiment's name" in err.value.message
    assert load_experiment(shipped).name == "market"
    renamed = tmp_path / "mine.toml"
    renamed.write_text(copy.read_text(encoding="utf-8").replace('name = "market"', 'name = "mine"',
                                                                1), encoding="utf-8")  # fmt: skip
    assert load_experiment(renamed).name == "mine"


def test_reproduce_refuses_an_experiment_that_is_not_shipped_before_playing_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It played a user's whole experiment, then failed with a traceback (exit 1)."""
    from ail.reproduce import main as reproduce

    exp = tmp_path / "mine.toml"
    exp.write_text('name = "mine"\ndomain = "open10"\ngames = 2\n[[agents]]\nname = "o"\n'
                   'kind = "observer"\n[[agents]]\nname = "m"\nkind = "mentor"\n',
                   encoding="utf-8")  # fmt: skip
    assert reproduce([str(exp), "--out", str(tmp_path / "r")]) == 2
    assert "not a shipped experiment" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_the_summary_table_shows_no_spread_for_one_seed() -> None:
    """One seed has no s.d.: the table said "± 0.00" (a researcher's review)."""
    from ail.cli import summary_table

    entry = {"kind": "observer", "cum_net_mean": 12.5, "cum_net_sd": 0.0, "offers": 3,
             "accepted": 1, "honored": 1}  # fmt: skip
    one = {"status": "complete", "seeds": [1], "conditions": {"c": {"o": entry}}}
    assert "12.50 (1 seed)" in summary_table(one) and "±" not in summary_table(one)
    two = {**one, "seeds": [1, 2], "conditions": {"c": {"o": {**entry, "cum_net_sd": 1.25}}}}
    assert "12.50 ± 1.25" in summary_table(two)
