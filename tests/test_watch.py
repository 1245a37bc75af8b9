"""``ail watch``: the pure frame (WatchState + render) on hand-built messages, and the
real command under a pseudo-terminal against a short distributed run.

Expected characters are worked out by hand from the grids written here: a state's cell
is the k-th non-wall, non-warp cell in row-major order (``s % n_cells`` whatever its
flags), and the display rule is walls ``#``, warps ``*``, start cells ``.``, terminals as
their map symbol, agents overlaid (upper case observers, lower case mentors).

The real tests start every process with ``subprocess`` through the ``procs`` fixture (no
fork; this process opens no Zenoh session), wait on signals with deadlines (the
world's READY line, text appearing on the watcher's terminal, a notice in its stderr)
and leave no process behind.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import pty
import re
import signal
import struct
import subprocess
import sys
import termios
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest
from conftest import CLI, Child, ProcessGroup, wait_until, write_experiment
from hypothesis import given, settings
from hypothesis import strategies as st

from ail.watch import (
    Board,
    WatchState,
    add_watch_parser,
    assign_letter,
    board_for,
    cmd_watch,
    format_event,
    render,
)
from mdp.domain import load_domain, parse_map
from protocol.messages import Contract, GameEnd, GameStart, RunStart, StepRequest, WorldEvent

# ------------------------------------------------------------------ hand-built messages

# fallback cells (every cell but '#' and '*', row-major):
#   (0,1)=0 (0,2)=1 (1,0)=2 (1,2)=3 (2,0)=4 (2,1)=5 (2,2)=6   -> n_cells = 7
TINY = ("#.T", ".*.", "O..")
RUN_ID = "exp__cond__seed1"


def run_start(grid: Sequence[str] = TINY, domain: str = "tiny") -> RunStart:
    return RunStart(RUN_ID, "exp", "cond", 1, domain, tuple(grid),
                    {"alice": "observer", "bob": "mentor"}, 300)  # fmt: skip


def event(kind: str, game: int = 11, **detail: object) -> WorldEvent:
    return WorldEvent(RUN_ID, game, kind, json.dumps(detail))


def started() -> WatchState:
    """Game 12 of 300 (game 11 on the wire), step 37: alice on cell 5 = (2,1); bob in
    state 7 + 3 (a flag bit set: aux 1), i.e. cell 3 = (1,2)."""
    s = WatchState("R")
    s.apply_liveliness("world", "world", True)
    for msg in (
        run_start(),
        GameStart(11, {"alice": 4, "bob": 1}),
        StepRequest(11, 37, {"alice": 5, "bob": 7 + 3}, ("alice", "bob")),
    ):
        assert s.apply(msg)
    return s


def test_status_grid_and_letters_on_a_tiny_grid() -> None:
    frame = render(started(), 80, 30)
    assert frame[0] == "exp__cond__seed1  game 12/300  step 37"
    # the unknown domain falls back to the grid as sent: 'O' (a start) stays visible
    assert frame[1:4] == ["#.T", ".*b", "OA."]
    assert re.fullmatch(r"A alice observer\s+\(2,1\)\s+return \+0\.00\s+payments \+0\.00",
                        frame[4])  # fmt: skip
    assert re.fullmatch(r"b bob\s+mentor\s+\(1,2\)\s+return \+0\.00\s+payments \+0\.00",
                        frame[5])  # fmt: skip


def test_game_start_positions_then_game_end_positions_and_returns() -> None:
    s = WatchState("R")
    s.apply(run_start())
    s.apply(GameStart(0, {"alice": 4, "bob": 1}))
    assert render(s, 80, 30)[0:4] == [f"{RUN_ID}  game 1/300  step 0", "#.b", ".*.", "A.."]
    end = GameEnd(0, {"alice": (4, 5, 6), "bob": (1, 1)}, {"alice": 1.0, "bob": 0.5})
    s.apply(end)
    s.apply(end)  # a duplicate is not counted twice
    s.apply(GameStart(1, {"alice": 4, "bob": 1}))
    s.apply(GameEnd(1, {"alice": (4, 0)}, {"alice": -0.25, "bob": 2.0}))
    frame = render(s, 80, 30)
    assert frame[0] == f"{RUN_ID}  game 2/300  step 1  (game over)"
    assert frame[1:4] == ["#Ab", ".*.", "O.."]  # alice's last state is cell 0 = (0,1)
    assert "return +0.75" in frame[4] and frame[4].endswith("done")  # 1.0 - 0.25
    assert "return +2.50" in frame[5]  # 0.5 + 2.0
    assert "g2   end      alice -0.25  bob +2.00" in frame


# a map whose legend matters: '~' is a warp, 'h' a lettered floor, 'S' / 'M' starts;
# cells: (0,0)=0 (0,2)=1 (0,3)=2 (1,0)=3 (1,1)=4 (1,2)=5
TINYWATCH = parse_map(
    "name: tinywatch\nroles:\n    observer\n    mentor\nlegend:\n    #  wall\n"
    "    .  floor\n    h  floor  reward=-0.1\n    G  terminal  reward=1.0\n"
    "    ~  warp  to=S\n    S  start  roles=observer\n    M  start  roles=mentor\n"
    "grid:\n    S~.G\n    h.M#\n"
)


def test_registered_legend_draws_warps_starts_and_terminals() -> None:
    """With the domain known, its legend decides: '~' is a warp (drawn '*', not a
    state), 'S' / 'M' starts and the lettered floor 'h' are drawn '.', 'G' stays."""
    domain = TINYWATCH
    s = WatchState("R", known=(domain,))
    s.apply(run_start(domain.grid, "tinywatch"))
    assert s.board is not None and s.board.exact
    assert s.board.rows == (".*.G", "...#")
    s.apply(StepRequest(0, 3, {"alice": 4, "bob": 2}, ("alice", "bob")))
    assert render(s, 80, 30)[1:3] == [".*.b", ".A.#"]
    # another grid under the same name: the fallback rule, characters as sent
    s.apply(run_start(("S~.G", "h.M."), "tinywatch"))
    assert s.board is not None and not s.board.exact and s.board.rows == ("S~.G", "h.M.")


def test_registered_domain_name_uses_the_shipped_map() -> None:
    d = load_domain("maze12")
    board = board_for("maze12", d.grid)
    assert board.exact and board.cells == tuple((int(r), int(c)) for r, c in d.cells)
    assert not board_for("maze12", ("#..", "...")).exact  # not the shipped grid


def test_shared_cell_and_contract_cell() -> None:
    s = WatchState("R")
    s.apply(run_start())
    contract = Contract(contract_id="c-1", observer="alice", mentor="bob", game=0, s=6,
                        s_m=0, price=1.5, cell=6)  # fmt: skip
    s.apply(StepRequest(0, 2, {"alice": 4, "bob": 4}, ("alice", "bob"), (contract,)))
    assert render(s, 80, 30)[1:4] == ["#.T", ".*.", "&.$"]  # both on (2,0); cell 6 = (2,2)
    s.apply(GameStart(1, {"alice": 5, "bob": 0}))  # a new game: no contract yet
    assert render(s, 80, 30)[1:4] == ["#bT", ".*.", "OA."]


def test_a_late_step_does_not_move_agents_back() -> None:
    s = started()
    s.apply(StepRequest(11, 30, {"alice": 0, "bob": 0}, ("alice", "bob")))
    frame = render(s, 80, 30)
    assert frame[0].endswith("step 37") and frame[1:4] == ["#.T", ".*b", "OA."]


EVENTS = [
    (event("offer", contract_id="c-1", observer="alice", mentor="bob", s=5, cell=5, s_m=10,
           price=2.5, probe=0),
     "g12  offer    alice -> bob  cell (2,1)  price 2.50  probe 0  [c-1]"),
    (event("reject", contract_id="c-1", reason="price_too_low"),
     "g12  reject   c-1 (price_too_low)"),
    (event("accept", contract_id="c-2", reason="accepted"), "g12  accept   c-2 (accepted)"),
    (event("contract", contract_id="c-2", observer="alice", mentor="bob", cell=6, price=3.0),
     "g12  contract alice -> bob  cell (2,2)  price 3.00  [c-2]"),
    (event("attest", contract_id="c-2", mentor="bob", t=4),
     "g12  attest   bob passed the cell at step 4  [c-2]"),
    (event("transfer", contract_id="c-2", payer="alice", payee="bob", amount=3.0),
     "g12  transfer alice -> bob  3.00  [c-2]"),
    (event("settle", contract_id="c-2", outcome="honored", paid=3.0),
     "g12  settle   honored  paid 3.00  [c-2]"),
    (event("transfer_refused", contract_id="c-9", payer="alice", reason="not_due", detail="x"),
     "g12  transfer_refused alice: not_due  [c-9]"),
    (event("bad_report", agent="alice", reason="offer.s is 3"),
     "g12  bad_report alice: offer.s is 3"),
    (event("mystery", a=1, b="x"), "g12  mystery  a=1  b=x"),
    (WorldEvent(RUN_ID, 0, "offer", "not json"), "g1   offer    not json"),
]  # fmt: skip


@pytest.mark.parametrize(("msg", "line"), EVENTS, ids=[e.kind for e, _ in EVENTS])
def test_event_lines(msg: WorldEvent, line: str) -> None:
    assert format_event(msg, Board.from_grid(TINY)) == line


def test_event_log_under_the_grid_and_payments_in_the_legend() -> None:
    s = started()
    for msg, _ in EVENTS[:7]:
        s.apply(msg)
    frame = render(s, 80, 30)
    start = frame.index("events:")
    # the RunStart line, then every event in arrival order, newest last
    assert frame[start + 1] == f"== {RUN_ID}: tiny, 2 agents, 300 games"
    assert frame[start + 2 :] == [line for _, line in EVENTS[:7]]
    assert "payments -3.00" in frame[4] and "payments +3.00" in frame[5]
    assert frame[3] == "OA$"  # the contract event marks cell 6 = (2,2) at once


def test_narrow_and_short_terminals_cut_lines_and_events_first() -> None:
    s = started()
    for msg, _ in EVENTS[:5]:
        s.apply(msg)
    narrow = render(s, 10, 30)
    # (EVENTS[3], a contract, marks cell 6 = (2,2))
    assert narrow[0] == "exp__cond_" and narrow[1:4] == ["#.T", ".*b", "OA$"]
    assert all(len(line) <= 10 for line in narrow)
    assert render(s, 1, 30)[1:4] == ["#", ".", "O"]
    # status + 3 grid rows + 3 legend lines = 7; 12 lines leave "events:" + the last 4
    short = render(s, 80, 12)
    assert len(short) == 12 and short[7] == "events:"
    assert short[8:] == [line for _, line in EVENTS[1:5]]
    assert len(render(s, 80, 6)) == 6 and "events:" not in render(s, 80, 6)
    assert render(s, 80, 2) == [render(s, 80, 30)[0], "#.T"]  # grid rows before legend


def test_waiting_and_world_liveliness() -> None:
    s = WatchState("R")
    assert render(s, 80, 5) == ["R  waiting for the world"]
    s.apply_liveliness("world", "world", False)  # a DELETE before any PUT means nothing
    assert not s.ended
    s.apply_liveliness("world", "world", True)
    assert render(s, 80, 5) == ["R  world up, waiting for the run to start"]
    s.apply_liveliness("observer", "alice", True)  # a token before the RunStart
    s.apply(run_start())
    assert s.agents["alice"].alive is True and s.agents["bob"].alive is None
    assert s.apply_liveliness("mentor", "bob", False)
    s.apply_liveliness("world", "world", False)
    assert s.ended
    frame = render(s, 80, 30)
    assert frame[0] == f"{RUN_ID}  starting: 300 games  (world gone)"
    assert frame[5].endswith("gone") and not frame[4].endswith("gone")


def test_attached_mid_run_without_run_start() -> None:
    """No RunStart: agents appear as states arrive; with --domain the grid is known."""
    s = WatchState("R")
    s.apply(StepRequest(4, 9, {"x": 3}, ("x",)))
    assert render(s, 80, 30)[0] == "R  game 5/?  step 9"
    assert re.fullmatch(r"X x\s+s=3\s+return \+0\.00\s+payments \+0\.00", render(s, 80, 30)[1])
    d = TINYWATCH
    s = WatchState("R", board=Board.from_domain(d), known=(d,))
    s.apply(StepRequest(4, 9, {"x": 5}, ("x",)))  # cell 5 = (1,2)
    assert render(s, 80, 30)[1:3] == [".*.G", "..X#"]


def test_letters() -> None:
    assert assign_letter("obs1", "observer", set()) == "O"
    assert assign_letter("obs2", "observer", {"O"}) == "B"
    assert assign_letter("mo", "mentor", {"O", "B"}) == "m"
    assert assign_letter("mm", "mentor", {"m"}) == "1"
    assert assign_letter("both", "both", set()) == "B"


def test_non_message_is_ignored() -> None:
    s = WatchState("R")
    assert not s.apply(object())
    s.note_bad()
    assert render(s, 80, 5) == ["R  waiting for the world  (1 bad messages dropped)"]


@settings(max_examples=60, deadline=None)
@given(
    grid=st.integers(1, 6).flatmap(
        lambda cols: st.lists(st.text("#*.T", min_size=cols, max_size=cols), min_size=1, max_size=6)
    ),
    states=st.lists(st.integers(0, 500), min_size=2, max_size=2),
    width=st.integers(1, 30),
    height=st.integers(1, 30),
)
def test_frame_fits_and_agents_sit_on_their_cells(
    grid: list[str], states: list[int], width: int, height: int
) -> None:
    s = WatchState("R")
    s.apply(run_start(grid))
    s.apply(StepRequest(0, 1, {"alice": states[0], "bob": states[1]}, ()))
    frame = render(s, width, height)
    assert len(frame) <= height and all(len(line) <= width for line in frame)
    # brute-force reference: enumerate the cells by hand
    cells = [(r, c) for r in range(len(grid)) for c in range(len(grid[0]))
             if grid[r][c] not in "#*"]  # fmt: skip
    full = render(s, 100, 100)
    if not cells:
        assert full[1 : 1 + len(grid)] == grid
        return
    a, b = (cells[x % len(cells)] for x in states)
    expect = [list(row) for row in grid]
    expect[a[0]][a[1]] = "A"
    expect[b[0]][b[1]] = "b" if b != a else "&"
    assert full[1 : 1 + len(grid)] == ["".join(row) for row in expect]


def test_help_lists_every_flag_and_flags_are_validated(
    capsys: pytest.CaptureFixture[str],
) -> None:
    parser = argparse.ArgumentParser(prog="ail")
    add_watch_parser(parser.add_subparsers(dest="command"))
    with pytest.raises(SystemExit):
        parser.parse_args(["watch", "--help"])
    text = capsys.readouterr().out
    for flag in ("--run", "--connect", "--listen", "--mode", "--config", "--once", "--frames",
                 "--plain", "--domain", "--fps"):  # fmt: skip
        assert flag in text, flag
    args = parser.parse_args(["watch", "--run", "R", "--connect", "tcp/127.0.0.1:7447",
                              "--frames", "3"])  # fmt: skip
    assert (args.run, args.connect, args.frames, args.once, args.plain) == (
        "R", ["tcp/127.0.0.1:7447"], 3, False, False,
    )  # fmt: skip
    for bad in (["--run", "a/b"], ["--run", "R", "--frames", "0"], ["--run", "R", "--fps", "0"]):
        with pytest.raises(SystemExit):
            parser.parse_args(["watch", *bad])
    assert "'--run'" in capsys.readouterr().err
    args = parser.parse_args(["watch", "--run", "R", "--domain", "no-such-map"])
    assert cmd_watch(args) == 2  # before any session is opened
    assert "ail watch: error: --domain:" in capsys.readouterr().err


# --------------------------------------------------------------------- real processes


def _watch_cmd() -> list[str]:
    """``ail watch`` once the lead has wired it into ``ail.cli``; the module until then."""
    from ail import cli

    if "watch" in cli.COMMANDS:
        return [*CLI, "watch"]
    return [sys.executable, "-m", "ail.watch"]


ANSI = re.compile(rb"\x1b\[[0-9;?]*[A-Za-z]")


class PtyWatch:
    """``ail watch`` with a real pseudo-terminal (100 x 40) as stdin, stdout and stderr."""

    def __init__(self, procs: ProcessGroup, args: Sequence[str], rows: int = 40) -> None:
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, 100, 0, 0))
        try:
            proc = subprocess.Popen([*_watch_cmd(), *args], stdin=slave, stdout=slave,
                                    stderr=slave, text=True)  # fmt: skip
        finally:
            os.close(slave)
        self.child = Child("watch-tty", proc, procs.logs / "watch-tty.none")
        procs.children.append(self.child)  # stopped by PID at teardown if still running
        self._buf = bytearray()
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:  # EIO: every slave end is closed (the watcher exited)
                return
            if not data:
                return
            with self._lock:
                self._buf += data

    def output(self) -> bytes:
        with self._lock:
            return bytes(self._buf)

    def wait_for(self, needle: bytes, timeout: float = 60.0) -> None:
        wait_until(lambda: needle in self.output(), timeout, f"{needle!r} on the terminal")

    def frames(self) -> list[list[str]]:
        """Every frame drawn (split at cursor-home), escapes and CRs removed."""
        out = []
        for chunk in self.output().split(b"\x1b[H")[1:]:
            text = ANSI.sub(b"", chunk).replace(b"\r", b"").decode(errors="replace")
            out.append(text.split("\n"))
        return out

    def close(self) -> None:
        """Stop it if still running (by PID), read to the end, close the master."""
        if self.master < 0:
            return
        if self.child.proc.poll() is None:
            self.child.proc.kill()
            self.child.proc.wait(5)
        self._reader.join(5)
        os.close(self.master)
        self.master = -1


@pytest.fixture
def ptys() -> Iterator[list[PtyWatch]]:
    opened: list[PtyWatch] = []
    yield opened
    for p in opened:
        p.close()


# the committed maze12 (Fig. 2a) as a private map file: the test does not move when the
# shipped map is tuned, and the watcher learns it through --domain
MAZE_GRID = (
    ".++++T+++++.",
    ".#*#*######.",
    ".*#########.",
    ".##########.",
    ".*#########.",
    ".##########M",
    ".*########*.",
    ".###########",
    ".*#......###",
    ".##.####.###",
    ".*#.##*..###",
    "O..........t",
)
MAZE_MAP = """\
name: watch12
failure: 0.15
max_steps: 150
step_reward: -0.04
roles:
    observer  expert=none
    mentor    expert=all
legend:
    #  wall
    .  floor
    +  floor     reward=-0.01
    T  terminal  reward=3.0
    t  terminal  reward=0.5
    *  warp      to=O
    O  start     roles=observer
    M  start     roles=mentor
grid:
""" + "".join(f"    {row}\n" for row in MAZE_GRID)
EXPERIMENT = """\
domain = "{map}"
games = 3
seeds = [1]
max_steps = 40

[[agents]]
name = "observer"
kind = "observer"
pricing = "bayes"
delta = 0.7

[[agents]]
name = "mentor"
kind = "mentor"

[[conditions]]
name = "side_payments"
"""


def row_patterns(rows: Sequence[str]) -> list[re.Pattern[str]]:
    """Each grid row, where any state cell may also show an agent, '&' or '$'."""
    return [
        re.compile("".join(re.escape(ch) if ch in "#*" else f"[{re.escape(ch)}Om&$]" for ch in row))
        for row in rows
    ]


@pytest.mark.slow
def test_watch_draws_a_live_distributed_run(
    procs: ProcessGroup, ptys: list[PtyWatch], tmp_path: Path
) -> None:
    mp = tmp_path / "watch12.map"
    mp.write_text(MAZE_MAP, encoding="utf-8")
    exp = write_experiment(tmp_path, "watchmini", EXPERIMENT.format(map=mp))
    run = procs.run_id("watch")
    endpoint = f"unixsock-stream/{tmp_path}/w.sock"
    # both watchers first: they retry until the world listens, and must be attached
    # before the agents join (the RunStart follows the joins)
    tty = PtyWatch(procs, ["--run", run, "--connect", endpoint, "--domain", str(mp)])
    ptys.append(tty)
    once = procs.start("watch-once", [*_watch_cmd(), "--run", run, "--connect", endpoint,
                                      "--once"], stdout=subprocess.PIPE)  # fmt: skip
    world = procs.world(exp, tmp_path / "out", run=run, endpoint=endpoint)
    tty.wait_for(b"world up, waiting for the run to start")
    wait_until(lambda: "attached" in once.stderr(), 60, "the --once watcher to attach")
    agents = [procs.agent(k, run, k, endpoint) for k in ("observer", "mentor")]

    assert world.wait() == 0, world.stderr()
    assert [a.wait() for a in agents] == [0, 0]
    assert tty.child.wait(30) == 0  # it left by itself: the world's token went
    assert once.wait(30) == 0, once.stderr()

    tty.close()  # every byte it wrote is read

    # the terminal: redrawn frames, status, the maze (starts drawn '.'), both letters
    status = re.compile(r"watchmini__side_payments__seed1  game ([1-3])/3  step (\d+)")
    shown = row_patterns([r.replace("O", ".").replace("M", ".") for r in MAZE_GRID])
    frames = tty.frames()
    games = set()
    grids = []
    for f in frames:
        m = status.match(f[0])
        if m and len(f) > 12 and all(p.fullmatch(x) for p, x in zip(shown, f[1:13], strict=False)):
            games.add(m.group(1))
            grids.append("\n".join(f[1:13]))
    assert grids, "no frame showed the maze under the status line"
    assert any("O" in g for g in grids) and any("m" in g for g in grids)
    assert "3" in games and len(games) >= 2, games
    lines = [line for f in frames for line in f]
    assert any(re.fullmatch(r"O observer observer\s+\(\d+,\d+\)\s+return [+-]\d+\.\d\d"
                            r"\s+payments [+-]\d+\.\d\d.*", x) for x in lines)  # fmt: skip
    last = frames[-1]
    assert last[0].startswith("watchmini__side_payments__seed1  game 3/3")
    assert last[0].endswith("(world gone)")
    assert tty.output().endswith(b"\x1b[?25h")  # the cursor is shown again

    # the event log against the world's own record (events.jsonl): each offer and its
    # answer, in order, cells as (row, col) enumerated by hand from MAZE_GRID
    cells = [(r, c) for r, row in enumerate(MAZE_GRID) for c, ch in enumerate(row)
             if ch not in "#*"]  # fmt: skip
    expected = []
    for e in map(json.loads, (tmp_path / "out" / "events.jsonl").read_text().splitlines()):
        g = f"g{e['game'] + 1:<3}"
        if e["type"] == "offer":
            r, c = cells[e["cell"]]
            who = f"{e['observer']} -> {e['mentor']}"
            terms = f"cell ({r},{c})  price {e['price']:.2f}  probe {e['probe']}"
            expected.append(f"{g} offer    {who}  {terms}  [{e['contract_id']}]")
        elif e["type"] in ("accept", "reject"):
            expected.append(f"{g} {e['type']:<8} {e['contract_id']} ({e['reason']})")
    assert expected, "the run made no offer: the event log was not tested"
    logged = [x for x in last[last.index("events:") + 1 :] if x.startswith(("g", "=="))]
    assert [x for x in logged if x.split()[1] in ("offer", "accept", "reject")] == expected

    # --once, not a terminal: exactly one plain frame, the grid as sent (no --domain)
    assert once.proc.stdout is not None
    text = once.proc.stdout.read()
    assert "\x1b" not in text
    frame = text.split("\n")
    assert status.fullmatch(frame[0]) and sum(bool(status.match(x)) for x in frame) == 1
    assert all(p.fullmatch(x) for p, x in zip(row_patterns(MAZE_GRID), frame[1:13], strict=True))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ends_the_watch_cleanly(
    procs: ProcessGroup, ptys: list[PtyWatch], tmp_path: Path, sig: signal.Signals
) -> None:
    """Nothing listens at the endpoint: the watcher waits; a signal ends it with 0."""
    run = procs.run_id("sig")
    tty = PtyWatch(procs, ["--run", run, "--connect", f"unixsock-stream/{tmp_path}/no.sock"])
    ptys.append(tty)
    tty.wait_for(f"{run}  waiting for the world".encode())
    tty.child.proc.send_signal(sig)
    assert tty.child.wait(15) == 0
    tty.close()
    assert tty.output().endswith(b"\x1b[?25h")


def test_frames_limit_and_plain_frames_off_a_terminal(procs: ProcessGroup, tmp_path: Path) -> None:
    run = procs.run_id("frames")
    c = procs.start("watch-frames", [*_watch_cmd(), "--run", run, "--connect",
                                     f"unixsock-stream/{tmp_path}/no.sock", "--frames", "1"],
                    stdout=subprocess.PIPE)  # fmt: skip
    assert c.wait(30) == 0, c.stderr()
    assert c.proc.stdout is not None
    assert c.proc.stdout.read() == f"{run}  waiting for the world\n\n"
