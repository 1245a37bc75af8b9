"""Results are never lost nor silently replaced, and an interrupted run resumes exactly.

- ``ail sim`` and ``ail run`` SIGKILLed at three points of a fig2b run (in its first,
  second and last (condition, seed) run), then ``--resume``: every file byte-identical to
  an undisturbed run's (``ail sim``: the whole folder, summary and journal included);
- a folder with results is refused without ``--resume`` or ``--force``, and left as it
  was; ``--force`` replaces it; ``--resume`` of another experiment is refused;
- a torn last line (a write cut by the kill) is dropped and reported, a corrupt journal
  line before the last one is an error;
- ``summary.json`` says ``running`` while the folder is written, ``interrupted`` after a
  signal, ``complete`` at the end.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from conftest import (
    CLI,
    EXIT_TIMEOUT_S,
    Child,
    ProcessGroup,
    _stat,
    alive,
    assert_same_results,
    children_of,
    cmdline,
    games_done,
    wait_until,
)

from ail.cli import main

GAMES = 30  # per (condition, seed) run: fig2b has 2 conditions, seeds 1,2: 4 runs
FLAGS = ("--seeds", "1,2", "--games", str(GAMES), "--quiet")
# in the first, the second and the last of the four runs (games finished when killed)
KILL_AT = {"first": GAMES // 2, "second": GAMES + GAMES // 2, "last": 3 * GAMES + GAMES // 4}
EVERY_FILE = ("games.csv", "events.jsonl", "ledger.jsonl", "metrics.csv", "config.toml",
              "progress.jsonl", "summary.json")  # fmt: skip


# ail run plays over Zenoh, several times slower: a shorter fig2b, killed in its second run
RUN_GAMES = 12
RUN_FLAGS = ("--seeds", "1,2", "--games", str(RUN_GAMES), "--quiet")


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """fig2b undisturbed, in process."""
    out = tmp_path_factory.mktemp("reference") / "out"
    assert main(["sim", "fig2b", "--out", str(out), *FLAGS]) == 0
    return out


@pytest.fixture(scope="module")
def run_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shorter fig2b undisturbed, in process."""
    out = tmp_path_factory.mktemp("run_reference") / "out"
    assert main(["sim", "fig2b", "--out", str(out), *RUN_FLAGS]) == 0
    return out


def status(out: Path) -> str:
    return str(json.loads((out / "summary.json").read_text())["status"])


def kill_when(
    child: Child, out: Path, games: int, pid: int | None = None, total: int = 4 * GAMES
) -> None:
    """SIGKILL ``pid`` (default: the child) once ``games`` of the run's ``total`` games
    are in ``out``."""
    wait_until(lambda: games_done(out) >= games or child.proc.poll() is not None,
               EXIT_TIMEOUT_S * 2, f"{games} finished games")  # fmt: skip
    os.kill(pid or child.pid, signal.SIGKILL)
    assert child.wait() != 0
    assert games_done(out) < total, "the run finished before the kill: nothing tested"


@pytest.mark.timeout(180)
@pytest.mark.parametrize("point", list(KILL_AT))
def test_a_sigkilled_sim_resumes_byte_identical(
    procs: ProcessGroup, tmp_path: Path, reference: Path, point: str
) -> None:
    out = tmp_path / "out"
    procs.markers.append(str(out))
    one = ("--jobs", "1")  # rows per game, so the kill lands inside a run
    sim = procs.start("sim", [*CLI, "sim", "fig2b", "--out", str(out), *FLAGS, *one])
    kill_when(sim, out, KILL_AT[point])
    assert status(out) == "running"  # SIGKILL: nothing could say otherwise
    assert main(["sim", "fig2b", "--out", str(out), *FLAGS]) == 2  # refused: --resume?
    assert main(["sim", "fig2b", "--out", str(out), "--resume", *FLAGS, *one]) == 0
    assert_same_results(out, reference, EVERY_FILE)


@pytest.mark.timeout(180)
def test_parallel_sim_equals_one_job_and_resumes_after_a_sigkill(
    procs: ProcessGroup, tmp_path: Path, reference: Path, request: pytest.FixtureRequest
) -> None:
    """``--jobs 2``: the same bytes as one job (the reference); SIGKILLed after its first
    run was absorbed, its workers (and the fork server they came from) die with it and
    ``--resume --jobs 2`` finishes the folder byte-identically; the workers' folders are
    gone, their temporary ones too, and the fork server's socket folder."""
    both = tmp_path / "both"
    assert main(["sim", "fig2b", "--out", str(both), *FLAGS, "--jobs", "2"]) == 0
    assert_same_results(both, reference, EVERY_FILE)
    out = tmp_path / "out"
    procs.markers.append(str(out))
    # the workers' temporary directory: short, or the fork server's socket in it would not
    # fit a Unix socket's path and the pool would spawn its workers (test_a_pool_spawns...)
    tmp = Path(tempfile.mkdtemp(prefix="ail-test-"))
    request.addfinalizer(lambda: shutil.rmtree(tmp, ignore_errors=True))
    sim = procs.start("sim", [*CLI, "sim", "fig2b", "--out", str(out), *FLAGS, "--jobs", "2"],
                      env={"TMPDIR": str(tmp)})  # fmt: skip
    workers: list[int] = []  # the fork server, its two workers, the resource tracker

    def pool_up() -> bool:
        kids = children_of(sim.pid)
        workers[:] = [*kids, *(w for k in kids for w in children_of(k))]
        return len(workers) >= 4 or sim.proc.poll() is not None

    wait_until(pool_up, EXIT_TIMEOUT_S * 2, "the pool's processes")
    assert len(workers) >= 4, (workers, sim.proc.poll(), sim.stderr())
    kill_when(sim, out, GAMES)  # once the first run is absorbed
    wait_until(lambda: not any(alive(p) for p in workers), 10.0, "the workers to die")
    assert not list(tmp.iterdir()), "a worker left its folder behind"
    assert main(["sim", "fig2b", "--out", str(out), "--resume", *FLAGS, "--jobs", "2"]) == 0
    assert_same_results(out, reference, EVERY_FILE)
    assert not (out / ".parts").exists()


def test_a_pool_forks_its_workers_from_a_server_unless_its_socket_path_is_too_long() -> None:
    """The fork server's socket is a file under ``TMPDIR``; a Unix socket's path holds at
    most 103 bytes here (and on macOS), so a longer folder gets spawned workers: before,
    a run under a long ``TMPDIR`` failed at its pool's start (seen in this suite)."""
    from ail.session import pool_context

    assert pool_context("/tmp/pymp-abcdefgh").get_start_method() == "forkserver"
    fits = "/" + "d" * (103 - len("/listener-12345678") - 1)  # 103 bytes with the socket
    assert pool_context(fits).get_start_method() == "forkserver"
    assert pool_context(fits + "d").get_start_method() == "spawn"
    assert pool_context("/tmp/" + "é" * 45).get_start_method() == "spawn"  # bytes, not chars


def world_of(launcher: Child) -> int:
    found: list[int] = []

    def seen() -> bool:
        found[:] = [p for p in children_of(launcher.pid) if " world " in f" {cmdline(p)} "]
        return bool(found) or launcher.proc.poll() is not None

    wait_until(seen, EXIT_TIMEOUT_S, "the world process of ail run")
    assert found, launcher.stderr()
    return found[0]


def playing_world(procs: ProcessGroup, tmp_path: Path) -> tuple[Path, Child, int]:
    """``ail run fig2b`` into ``tmp_path/out``, two games in: the folder, the launcher, the
    world's pid."""
    out = tmp_path / "out"
    procs.markers.append(str(out))
    launcher = procs.start("ail-run", [*CLI, "run", "fig2b", "--out", str(out), *FLAGS])
    world = world_of(launcher)
    wait_until(lambda: games_done(out) >= 2, EXIT_TIMEOUT_S * 2, "two finished games")
    return out, launcher, world


@pytest.mark.timeout(240)
def test_ail_run_with_its_world_sigkilled_resumes_byte_identical(
    procs: ProcessGroup, tmp_path: Path, run_reference: Path
) -> None:
    """The world dies; its agents see its token go and exit 3; ``ail run`` says the world
    failed (exit 1) and stops. ``ail run --resume`` finishes the folder. One kill point,
    within a later run (the resume is the world's own ``ail sim`` code, killed at every
    point of KILL_AT above; here what ``ail run`` adds: a world process that dies)."""
    out = tmp_path / "out"
    procs.markers.append(str(out))
    launcher = procs.start("ail-run", [*CLI, "run", "fig2b", "--out", str(out), *RUN_FLAGS])
    kill_when(launcher, out, RUN_GAMES + RUN_GAMES // 2, pid=world_of(launcher),
              total=4 * RUN_GAMES)  # fmt: skip
    assert "the world exited with code -9" in launcher.stderr()
    assert status(out) == "interrupted"  # said by the launcher: the world could not
    assert main(["run", "fig2b", "--out", str(out), "--resume", *RUN_FLAGS]) == 0
    assert status(out) == "complete"
    assert_same_results(out, run_reference)  # the data; summary.json says transport zenoh


@pytest.mark.timeout(120)
def test_a_world_stopped_when_its_launcher_is_killed_does_not_stay_stopped(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """A world SIGSTOPped when ``ail run`` is SIGKILLed: its death signal waits while it
    is stopped, and in the launcher's process group it stayed stopped for ever, holding
    its folder's lock (a reliability review). Each child has a group of its own, which
    the launcher's death orphans: the kernel sends it SIGHUP and SIGCONT, and the world
    ends, its folder saying interrupted."""
    out, launcher, world = playing_world(procs, tmp_path)
    assert os.getpgid(world) == world != os.getpgid(launcher.pid)
    os.kill(world, signal.SIGSTOP)
    # stopped before the launcher dies: the kernel looks for stopped members of the
    # group it orphans at that moment (a SIGSTOP is delivered when the target next runs)
    wait_until(lambda: (_stat(world) or ("",))[0] == "T", EXIT_TIMEOUT_S, "the world stopped")
    os.kill(launcher.pid, signal.SIGKILL)
    assert launcher.wait() == -signal.SIGKILL
    wait_until(lambda: not alive(world), EXIT_TIMEOUT_S * 2, "the stopped world to end")
    assert status(out) == "interrupted"


@pytest.mark.timeout(120)
def test_a_world_stopped_when_its_launcher_is_terminated_leaves_its_folder_interrupted(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """A world SIGSTOPped when ``ail run`` gets SIGTERM cannot say interrupted: the
    launcher kills it after its stop timeout, and then says so itself (its folder said
    running for ever: a failure review), exiting 128 + 15."""
    out, launcher, world = playing_world(procs, tmp_path)
    os.kill(world, signal.SIGSTOP)
    wait_until(lambda: (_stat(world) or ("",))[0] == "T", EXIT_TIMEOUT_S, "the world stopped")
    os.kill(launcher.pid, signal.SIGTERM)
    assert launcher.wait() == 128 + signal.SIGTERM
    assert not alive(world)
    assert status(out) == "interrupted"
    assert "now says interrupted" in launcher.stderr()


def test_results_are_never_replaced_silently(tmp_path: Path) -> None:
    out = tmp_path / "out"
    flags = ("--seeds", "1", "--games", "3", "--quiet")
    assert main(["sim", "fig2b", "--out", str(out), *flags]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert status(out) == "complete"
    assert main(["sim", "fig2b", "--out", str(out), *flags]) == 2
    assert main(["run", "fig2b", "--out", str(out), *flags]) == 2  # before any process
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # another experiment (here: more games) cannot resume this folder
    assert main(["sim", "fig2b", "--out", str(out), "--resume", "--seeds", "1", "--games",
                 "4", "--quiet"]) == 2  # fmt: skip
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # resuming a complete folder plays nothing and changes nothing
    assert main(["sim", "fig2b", "--out", str(out), "--resume", *flags]) == 0
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert main(["sim", "fig2b", "--out", str(out), "--force", "--seeds", "1", "--games", "2",
                 "--quiet"]) == 0  # fmt: skip
    assert json.loads((out / "summary.json").read_text())["games"] == 2
    file = tmp_path / "file"
    file.write_text("x")
    assert main(["sim", "fig2b", "--out", str(file), *flags]) == 2


def test_a_torn_last_line_is_dropped_and_reported(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """What a kill can leave: half a row in games.csv after the last journaled run, half
    a journal line. Both go, the note says so, the folder ends as an undisturbed one."""
    flags = ("--seeds", "1,2", "--games", "3", "--quiet")
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert main(["sim", "fig2b", "--out", str(ref), *flags]) == 0
    assert main(["sim", "fig2b", "--out", str(out), *flags]) == 0
    journal = (out / "progress.jsonl").read_text().splitlines(keepends=True)
    assert len(journal) == 4  # one line per (condition, seed)
    sizes = json.loads(journal[0])["sizes"]
    for name, size in sizes.items():  # back to the end of the first run...
        with (out / name).open("r+b") as f:
            f.truncate(size)
    with (out / "games.csv").open("a") as f:
        f.write("side_payments,2,0,observer,obs")  # ...plus a torn row
    (out / "progress.jsonl").write_text(journal[0] + journal[1][: len(journal[1]) // 2])
    capsys.readouterr()
    assert main(["sim", "fig2b", "--out", str(out), "--resume", *flags]) == 0
    err = capsys.readouterr().err
    assert "a torn last line was dropped" in err and "bytes of an unfinished run removed" in err
    assert_same_results(out, ref, EVERY_FILE)
    # a corrupt line that is not the last is not a torn write: refuse, change nothing
    lines = (out / "progress.jsonl").read_text().splitlines(keepends=True)
    (out / "progress.jsonl").write_text(lines[0] + '{"condition": 1}\n' + "".join(lines[1:]))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["sim", "fig2b", "--out", str(out), "--resume", *flags]) == 2
    assert "line 2" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _delete_first_journal_line(out: Path) -> None:
    lines = (out / "progress.jsonl").read_text().splitlines(keepends=True)
    (out / "progress.jsonl").write_text("".join(lines[1:]))


def _swap_two_rows(out: Path) -> None:  # rows 1 and 2 of the first run: same size, new order
    lines = (out / "games.csv").read_text().splitlines(keepends=True)
    lines[1], lines[2] = lines[2], lines[1]
    (out / "games.csv").write_text("".join(lines))


def _change_one_byte(out: Path) -> None:
    data = bytearray((out / "ledger.jsonl").read_bytes())
    i = data.index(b'"amount":') + len(b'"amount":')
    data[i] = ord("9") if data[i] != ord("9") else ord("8")
    (out / "ledger.jsonl").write_bytes(bytes(data))


EDITS = {  # an edit of a finished folder -> what the refusal says
    "games.csv deleted": (lambda out: (out / "games.csv").unlink(), "games.csv is missing"),
    "events.jsonl deleted": (lambda out: (out / "events.jsonl").unlink(), "events.jsonl is "),
    "ledger in CRLF": (lambda out: (out / "ledger.jsonl").write_bytes(
        (out / "ledger.jsonl").read_bytes().replace(b"\n", b"\r\n")), "ledger.jsonl: its first"),
    "a byte of the ledger": (_change_one_byte, "was changed since it was written"),
    "two rows swapped": (_swap_two_rows, "games.csv: its first"),
    "first journal line deleted": (_delete_first_journal_line, "line 1 is entry 1"),
}  # fmt: skip


EDITED_FLAGS = ("--seeds", "1,2", "--games", "2", "--quiet")


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """fig2b played to its end once, for each edit to start from a copy."""
    out = tmp_path_factory.mktemp("finished") / "out"
    assert main(["sim", "fig2b", "--out", str(out), *EDITED_FLAGS]) == 0
    return out


@pytest.mark.parametrize("edit", list(EDITS))
def test_resume_refuses_a_folder_edited_since_it_was_written_and_changes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: str, finished: Path
) -> None:
    """Resume keeps only what the journal recorded: each data file present, at least as
    long, and its bytes hashing to each entry's SHA-256 digest, the entries in order.
    Before, a deleted games.csv was written afresh with the other condition's rows alone,
    a deleted journal line replayed its run into the file again, a changed byte was kept,
    and the run ended complete, exit 0 (a reliability review)."""
    import shutil

    flags = EDITED_FLAGS
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    change, said = EDITS[edit]
    change(out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert main(["sim", "fig2b", "--out", str(out), "--resume", *flags]) == 2
    assert said in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_parallel_runs_merge_per_state_maps_in_order(tmp_path: Path) -> None:
    """fig3 writes states.csv (per-state maps): two workers' parts merge to the bytes of
    one job, and every other file too."""
    flags = ("--seeds", "1,2", "--games", "4", "--quiet")
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["sim", "fig3", "--out", str(one), *flags, "--jobs", "1"]) == 0
    assert main(["sim", "fig3", "--out", str(two), *flags, "--jobs", "2"]) == 0
    assert_same_results(two, one, (*EVERY_FILE, "states.csv"))


def test_a_dask_cluster_sweep_equals_one_process(tmp_path: Path, reference: Path) -> None:
    """A real Dask cluster of two worker processes, started (and closed) by this test:
    ``--cluster ADDRESS`` gives the reference's bytes, summary and journal included."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:  # fmt: skip
        out = tmp_path / "dask"
        assert main(["sim", "fig2b", "--out", str(out), *FLAGS,
                     "--cluster", cluster.scheduler_address]) == 0  # fmt: skip
        workers = [w.pid for w in cluster.workers.values()]
    assert_same_results(out, reference, EVERY_FILE)
    wait_until(lambda: not any(alive(p) for p in workers if p), 10.0, "the workers to stop")


def test_a_folder_being_written_is_refused_to_any_other_writer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A ``--resume`` (or any run) into a folder another writer holds is refused before it
    touches a file: two writers would interleave rows (seen: 710 rows for 450, the
    summary saying complete)."""
    from ail.config import dump_experiment, load_experiment
    from ail.results import ResultsWriter

    out = tmp_path / "out"
    flags = ("--seeds", "1", "--games", "2", "--quiet")
    cfg = load_experiment("fig2b").with_overrides(seeds=(1,), games=2)
    writer = ResultsWriter(out, dump_experiment(cfg), {}, mode="new")  # a run in progress
    try:
        before = {p.name: p.read_bytes() for p in out.iterdir()}
        capsys.readouterr()
        for mode in ("--resume", "--force"):
            assert main(["sim", "fig2b", "--out", str(out), mode, *flags]) == 2
            assert "being written by another process" in capsys.readouterr().err
        assert main(["run", "fig2b", "--out", str(out), "--resume", *flags]) == 2
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    finally:
        writer.close()
    assert main(["sim", "fig2b", "--out", str(out), "--resume", *flags]) == 0  # free again
    assert status(out) == "complete"


def test_resume_refuses_a_folder_whose_map_file_changed(tmp_path: Path) -> None:
    """config.toml names the map by path; its digest beside it makes an edited map another
    experiment (the folder would hold games of two maps)."""
    root = Path(__file__).resolve().parent.parent
    (tmp_path / "m.map").write_bytes((root / "mdp/domains/maze12.map").read_bytes())
    exp = tmp_path / "e.toml"
    exp.write_text('name = "e"\ndomain = "m.map"\ngames = 2\n'
                   '[[agents]]\nname = "observer"\nkind = "observer"\n'
                   '[[agents]]\nname = "mentor"\nkind = "mentor"\n')  # fmt: skip
    out = tmp_path / "out"
    assert main(["sim", str(exp), "--out", str(out), "--seeds", "1", "--quiet"]) == 0
    assert main(["sim", str(exp), "--out", str(out), "--resume", "--seeds", "1", "--quiet"]) == 0
    text = (tmp_path / "m.map").read_text().replace("failure: 0.15", "failure: 0.3")
    assert "failure: 0.3" in text
    (tmp_path / "m.map").write_text(text)
    assert main(["sim", str(exp), "--out", str(out), "--resume", "--seeds", "1", "--quiet"]) == 2


def test_resume_refuses_a_folder_whose_strategy_file_changed(tmp_path: Path) -> None:
    """A strategy plugin (``file.py:Class``) edited between the kill and the resume: the
    folder would hold games of two strategies, the summary saying complete (seen: seed 1
    accepting, seeds 2 and 3 refusing). Its digest in config.toml makes it another
    experiment."""
    (tmp_path / "mine.py").write_text(
        "from mentor_agent.trust import TrustClassifier, TrustStrategy\n"
        "ANSWER = True\n"
        "class Flip(TrustStrategy):\n"
        '    name = "flip"\n'
        "    CLASSIFIER = TrustClassifier(memory_depth=0, stochastic=False, retaliates=False,"
        " forgives=True)\n"
        "    def will_negotiate(self, history, rng):\n"
        "        return ANSWER\n"
    )
    exp = tmp_path / "e.toml"
    exp.write_text('name = "e"\ndomain = "maze12"\ngames = 2\n'
                   '[[agents]]\nname = "observer"\nkind = "observer"\n'
                   '[[agents]]\nname = "mentor"\nkind = "mentor"\n'
                   '[agents.mentor]\ntrust = "mine.py:Flip"\n')  # fmt: skip
    out = tmp_path / "out"
    flags = ("--seeds", "1", "--quiet")
    assert main(["sim", str(exp), "--out", str(out), *flags]) == 0
    assert main(["sim", str(exp), "--out", str(out), "--resume", *flags]) == 0
    code = (tmp_path / "mine.py").read_text().replace("ANSWER = True", "ANSWER = False")
    (tmp_path / "mine.py").write_text(code)
    assert main(["sim", str(exp), "--out", str(out), "--resume", *flags]) == 2


@pytest.mark.timeout(60)
def test_a_world_waiting_for_its_agents_holds_its_folder(
    procs: ProcessGroup, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """From READY, while its agents have not come yet, the world's folder is taken: a run
    into it with --force is refused (it finished there, then the world replaced its
    results when its agents came)."""
    out = tmp_path / "out"
    world = procs.world("fig2b", out, "--seeds", "1", "--games", "2", "--force")
    capsys.readouterr()
    try:
        assert main(["sim", "fig2b", "--out", str(out), "--force", *FLAGS]) == 2
        assert "being written by another process" in capsys.readouterr().err
        assert not (out / "games.csv").exists()
    finally:
        world.proc.send_signal(signal.SIGTERM)
        world.wait(EXIT_TIMEOUT_S)


def test_a_resume_keeps_what_the_earlier_invocation_said_of_its_transport(
    tmp_path: Path,
) -> None:
    """`ail sim --resume` on a folder `ail run` played relabelled it in-process and dropped
    its `wire` block, the only record of a mentor that never answered. The earlier
    invocation's transport and wire counts stay (counts added to the new ones)."""
    out = tmp_path / "r"
    args = ["sim", "fig2b", "--seeds", "1", "--games", "1", "--out", str(out), "--quiet"]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    wire = {"missing_actions": 0, "missing_replies": 3, "by_kind": {"missing_Replies": 3}}
    summary |= {"transport": "zenoh", "wire": wire}  # as `ail run` left it
    (out / "summary.json").write_text(json.dumps(summary))
    assert main([*args, "--resume"]) == 0
    after = json.loads((out / "summary.json").read_text())
    assert after["transport"] == "zenoh, in-process" and after["wire"] == wire


def test_a_resume_removes_a_part_left_by_a_killed_parallel_run(tmp_path: Path) -> None:
    """A ``--jobs`` run SIGKILLed while it absorbed its last run leaves ``.parts/<run>/``;
    a resume with one run (or none) left plays in process and left the part there (a
    reliability review). Any resume removes it and changes nothing else."""
    out = tmp_path / "out"
    flags = ("--seeds", "1", "--games", "2", "--quiet", "--jobs", "1")
    assert main(["sim", "fig2b", "--out", str(out), *flags]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    part = out / ".parts" / "control__seed1"
    part.mkdir(parents=True)
    (part / "games.csv").write_bytes((out / "games.csv").read_bytes())
    assert main(["sim", "fig2b", "--out", str(out), "--resume", *flags]) == 0
    assert not (out / ".parts").exists()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.timeout(60)
def test_a_worker_without_a_pidfd_still_ends_with_the_process_it_works_for(
    tmp_path: Path,
) -> None:
    """``os.pidfd_open`` refused (a kernel before 5.3, a seccomp profile: ENOSYS, EPERM)
    raised out of the pool's initializer, and every ``--jobs`` run failed as a lost
    worker (a code review). Without a pidfd the worker looks for its owner once a second
    and ends as its SIGTERM would (exit 143), its leftover folder removed."""
    leftover = tmp_path / "left"
    leftover.mkdir()
    script = f"""
import errno, os, subprocess, sys, time
def refused(pid):
    raise OSError(errno.ENOSYS, "pidfd_open")
os.pidfd_open = refused
from pathlib import Path
from ail.lifetime import die_with
owner = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"],
                         stdin=subprocess.PIPE)
die_with(owner.pid, Path({str(leftover)!r}))
owner.stdin.close(); owner.wait()
time.sleep(30)  # die_with ends this process first
sys.exit(0)
"""
    root = Path(__file__).parent.parent
    done = subprocess.run([sys.executable, "-c", script], check=False, timeout=40, cwd=root)
    assert done.returncode == 128 + signal.SIGTERM
    assert not leftover.exists()


def _a_task_that_loses_its_connection(task: object) -> dict[str, bytes]:
    raise ConnectionResetError("a plugin's remote service went away")


def test_a_tasks_own_connection_error_is_raised_as_it_is_not_as_a_lost_worker() -> None:
    """Only the pool's start (a fork server lost) and a broken pool are a lost worker: a
    task's ConnectionResetError or EOFError said "killed, or out of memory" (a code
    review)."""
    from ail.session import local_pool

    with pytest.raises(ConnectionResetError, match="remote service went away"):
        list(local_pool(2)(_a_task_that_loses_its_connection, [object(), object()]))  # type: ignore[list-item]


@pytest.mark.timeout(120)
def test_a_world_ended_by_a_signal_of_its_own_makes_ail_run_exit_1(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    """A world SIGTERMed alone exits 143 with its folder interrupted; ``ail run`` names
    that code and exits 1, not 143, which is its own exit when it is SIGTERMed (a failure
    review: a caller could not tell the two apart)."""
    out, launcher, world = playing_world(procs, tmp_path)
    os.kill(world, signal.SIGTERM)
    assert launcher.wait() == 1
    assert "the world exited with code 143" in launcher.stderr()
    assert status(out) == "interrupted"
