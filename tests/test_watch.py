"""``ail watch``: the pure part (WatchState, Frame, plain lines) on hand-built messages,
and the real command under a pseudo-terminal and on a pipe against real processes.

Expected text is worked out by hand from the maps written here: a state's cell is the
k-th non-wall, non-warp cell in row-major order (docs/MAPS.md), rewards are the legend's
(received on entering a cell, the start cell's at the start), agents are drawn with
their glyph over the map, games are numbered from 0.

The real tests start every process through the ``procs`` fixture (no fork; this
process opens no Zenoh session), wait on text appearing with deadlines (never a fixed
sleep), read the terminal through a small VT emulator (:class:`Screen`) so that what
is asserted is what a person would see, and leave no process behind.
"""

from __future__ import annotations

import argparse
import codecs
import csv
import fcntl
import io
import json
import os
import pty
import re
import signal
import struct
import subprocess
import termios
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import pytest
from conftest import CLI, Child, ProcessGroup, wait_until, write_experiment
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

from ail.watch import (
    Frame,
    Pacer,
    WatchState,
    add_watch_parser,
    assign_glyphs,
    board_text,
    format_event,
    map_key,
    nothing_answers,
    plain_lines,
    run_lines,
)
from mdp.domain import parse_map
from protocol.errors import RemoteProtocolError
from protocol.messages import (
    Answer,
    Attestation,
    BadMessage,
    Contract,
    GameEnd,
    GameStart,
    Kind,
    Offer,
    Reason,
    RunStart,
    Settled,
    StepRequest,
    Transfer,
    TransferReceipt,
    WorldEvent,
)
from protocol.negotiation import State

# ------------------------------------------------------------------ hand-built messages

# cells (row-major, walls and warps skipped): (0,0)=0 O  (0,1)=1 .  (0,3)=2 T
#                                            (1,0)=3 +  (1,1)=4 .  (1,2)=5 .  (1,3)=6 M
# rewards: '.' and the starts -0.1 (step_reward), '+' +0.5, 'T' +2.0
TINY = """\
name: tiny
step_reward: -0.1
roles:
    observer
    mentor
legend:
    #  wall
    .  floor
    +  floor     reward=0.5
    T  terminal  reward=2.0
    ~  warp      to=O
    O  start     roles=observer
    M  start     roles=mentor
grid:
    O.~T
    +..M
"""
RID = "exp__cond__seed1"
CID = "obs-g0-mo-p0"


def run_start(map_text: str = TINY, run_id: str = RID) -> RunStart:
    """Agents ``obs`` (glyph 'o': 'O' is the map's start) and ``mo`` (glyph 'm')."""
    return RunStart(run_id, "exp", "cond", 1, "tiny", map_text,
                    {"obs": Kind.OBSERVER, "mo": Kind.MENTOR},
                    {"obs": "observer", "mo": "mentor"}, 3)  # fmt: skip


def step(
    t: int, obs: int, mo: int, active: Sequence[str] = ("obs", "mo"), game: int = 0
) -> StepRequest:
    return StepRequest(RID, game, t, {"obs": obs, "mo": mo}, tuple(active))


def ev(event: Any, game: int = 0, run_id: str = RID) -> WorldEvent:
    return WorldEvent(run_id, game, event)


OFFER = Offer(CID, 0, "obs", "mo", s=5, cell=5, s_m=6, price=1.25, probe=0)
CONTRACT = Contract.of(OFFER)


def playing(every: int = 0) -> WatchState:
    """Game 0, step 2: obs went O -> '+' (1,0) -> '.' (1,1); mo went M -> T (0,3) at
    step 1 and stopped there (no longer active)."""
    s = WatchState("R", every=every)
    s.apply_liveliness("world", "world", True)
    s.apply(run_start())
    s.apply(GameStart(RID, 0, {"obs": 0, "mo": 6}))
    s.apply(step(0, 0, 6))
    s.apply(step(1, 3, 2, active=("obs",)))
    s.apply(step(2, 4, 2, active=("obs",)))
    return s


def frame_text(state: WatchState, width: int = 80, height: int = 30, **kw: Any) -> list[str]:
    """The frame as a terminal of that size shows it (trailing blanks dropped)."""
    console = Console(width=width, height=height, record=True, file=io.StringIO(),
                      force_terminal=True, color_system="truecolor")  # fmt: skip
    console.print(Frame(state, **kw))
    return [line.rstrip() for line in console.export_text().split("\n")][:-1]


def test_board_agents_and_running_sums_on_a_tiny_map() -> None:
    s = playing()
    frame = frame_text(s)
    assert frame[0] == "ail watch exp__cond__seed1 · tiny 2x4 · 3 games (0-2)"
    assert frame[1] == "game 0 · step 2"
    assert frame[2].startswith("O.~m   ") and frame[3].startswith("+o.M   ")  # by hand
    text = "\n".join(frame)
    key = (". floor -0.10", "+ floor +0.50", "T terminal +2.00", "~ warp to O",
           "O start of observer", "M start of mentor", "& agents sharing a cell")  # fmt: skip
    for entry in key:
        assert entry in text, entry
    assert "# wall" not in text  # no wall on this grid: not in its key
    rows = {line.split()[1]: line.split() for line in frame if re.match(r"[om]  ", line)}
    # Σr: obs -0.1 (start) +0.5 ('+') -0.1 ('.') = +0.30; mo -0.1 + 2.0 = +1.90, then done
    assert rows["obs"] == ["o", "obs", "observer", "observer", "(1,1)", "+0.30", "+0.00", "+0.00"]
    assert rows["mo"] == ["m", "mo", "mentor", "mentor", "(0,3)", "+1.90", "+0.00", "+0.00", "done"]
    assert any(line.startswith("Σr: this game, undiscounted (γ is not sent)") for line in frame)


def test_agents_are_drawn_in_their_own_colours_and_contract_cells_underlined() -> None:
    s = playing()
    s.apply(ev(OFFER))
    s.apply(ev(CONTRACT))
    board = board_text(s)
    assert board is not None and board.plain == "O.~m\n+o.M"
    console = Console()

    def style(row: int, col: int) -> Any:
        return board.get_style_at_offset(console, row * 5 + col)

    o, m, contract, floor = style(1, 1), style(0, 3), style(1, 2), style(0, 1)
    assert o.bgcolor is not None and m.bgcolor is not None and o.bgcolor != m.bgcolor
    assert floor.bgcolor is None and not floor.underline
    assert contract.underline  # (1,2) is cell 5, the contract's cell
    s.apply(GameEnd(RID, 0, {"obs": (0, 3, 4), "mo": (6, 2)}, {"obs": 0.2, "mo": 1.9}))
    assert style_at(s, 1, 2).underline  # until the game is settled
    s.apply(ev(Contract.of(Offer("c1", 1, "obs", "mo", 4, 4, 6, 1.0)), game=1))  # ahead
    s.apply(GameStart(RID, 1, {"obs": 0, "mo": 6}))
    assert not style_at(s, 1, 2).underline  # a new game: the old contract's cell is plain
    assert style_at(s, 1, 1).underline  # the contract of game 1 that came before its start


def test_only_symbols_are_coloured_in_the_key() -> None:
    """A key entry colours its symbol as the board does, and leaves its words plain."""
    console = Console(width=80, height=30, file=io.StringIO(), force_terminal=True)
    segments = [seg for line in console.render_lines(Frame(playing())) for seg in line]
    styles = {seg.text: seg.style for seg in segments if seg.text.strip()}
    assert styles["T"] is not None and styles["T"].color is not None  # terminal: coloured
    words = next(seg for seg in segments if "terminal +2.00" in seg.text)
    assert words.style is None or (words.style.color is None and words.style.bgcolor is None)


def style_at(s: WatchState, row: int, col: int) -> Any:
    board = board_text(s)
    assert board is not None
    return board.get_style_at_offset(Console(), row * (len(board.plain.split("\n")[0]) + 1) + col)


def test_game_end_returns_sums_and_one_line_per_game() -> None:
    s = playing()
    # obs: (1,1) -> (1,2) -> M (1,3) -> T (0,3); the last step is only in the histories
    end = GameEnd(RID, 0, {"obs": (0, 3, 4, 5, 6, 2), "mo": (6, 2)}, {"obs": 1.5, "mo": 1.8})
    assert s.apply(end) == ["g0   end       5 steps  obs +1.50 at (0,3)  mo +1.80 at (0,3)"]
    assert s.apply(end) == []  # a duplicate is not counted twice
    frame = frame_text(s)
    assert frame[1] == "game 0 · step 5 · game over"
    assert frame[2].startswith("O.~&   ")  # both on T: the shared glyph
    row = next(x for x in frame if x.startswith("o  obs"))
    assert row.split()[4:] == ["(0,3)", "+2.10", "+1.50", "+0.00", "done"]
    s.apply(GameStart(RID, 1, {"obs": 0, "mo": 6}))
    s.apply(GameEnd(RID, 1, {"obs": (0, 1), "mo": (6,)}, {"obs": -0.5, "mo": -0.1}))
    row = next(x for x in frame_text(s) if x.startswith("o  obs"))
    assert row.split()[5:8] == ["-0.20", "+1.00", "+0.00"]  # Σr -0.1-0.1; 1.5 - 0.5
    assert "return (2 games)" in "\n".join(frame_text(s))


def test_every_event_as_one_line_and_payments() -> None:
    s = playing()
    events = (
        OFFER,
        Answer(CID, False, Reason.PRICE_TOO_LOW),
        CONTRACT,
        Attestation(CID, 3),
        Transfer(CID, "obs", "mo", 1.25),
        TransferReceipt(CID, "obs", False, "not_due"),
        Settled(CONTRACT, State.HONORED, 1.25),
        BadMessage("obs", "offer", "duplicate contract_id"),
    )
    lines = [s.apply(ev(e))[0] for e in events]
    assert lines == [
        "g0   offer     obs -> mo at (1,2) for 1.25 [obs-g0-mo-p0]",
        "g0   answer    rejected (price_too_low) [obs-g0-mo-p0]",
        "g0   contract  obs -> mo at (1,2) for 1.25 [obs-g0-mo-p0]",
        "g0   attested  the mentor passed the cell at step 3 [obs-g0-mo-p0]",
        "g0   transfer  obs -> mo  1.25 [obs-g0-mo-p0]",
        "g0   refused   transfer of obs: not_due [obs-g0-mo-p0]",
        "g0   settled   HONORED  paid 1.25 [obs-g0-mo-p0]",
        "g0   dropped   offer of obs: duplicate contract_id",
    ]
    assert format_event(ev(Answer(CID, True, Reason.ACCEPTED), game=12)) == (
        "g12  answer    accepted [obs-g0-mo-p0]"
    )
    assert format_event(ev(OFFER)) == "g0   offer     obs -> mo at #5 for 1.25 [obs-g0-mo-p0]"
    rows = {x.split()[1]: x.split() for x in frame_text(s) if re.match(r"[om]  ", x)}
    assert rows["obs"][7] == "-1.25" and rows["mo"][7] == "+1.25"  # payments
    log = frame_text(s, height=60)
    assert log[log.index("log") + 1 :][-8:] == lines


def test_attached_mid_run_waits_for_the_next_run_start() -> None:
    s = WatchState("R")
    s.apply_liveliness("world", "world", True)
    assert s.apply(step(7, 4, 2, game=5)) == []
    frame = frame_text(s)
    assert frame == [
        "ail watch run R",
        "world up · game 5 · step 7",
        "attached mid-run: the map comes with the next RunStart (the world sends one per",
        "condition and seed)",
        "log",
        "world up: run R",
    ]
    s.apply(ev(OFFER, game=5))  # logged, cells by index: no map yet
    assert s.log[-1] == "g5   offer     obs -> mo at #5 for 1.25 [obs-g0-mo-p0]"
    s.apply(run_start())
    frame = frame_text(s)
    assert frame[1] == "starting" and frame[2].startswith("O.~T")  # no state yet: no agent


def test_stale_late_and_missed_messages() -> None:
    s = playing()
    assert s.apply(ev(OFFER, run_id="exp__cond__seed0")) == []  # the previous run's
    assert s.apply(step(1, 0, 6)) == []  # a late step: positions stay at step 2
    assert s.t == 2 and s.agents["obs"].state == 4
    s.apply(step(4, 5, 2, active=("obs",)))  # step 3 missed: Σr unknown for this game
    row = next(x for x in frame_text(s) if x.startswith("o  obs"))
    assert row.split()[4:6] == ["(1,2)", "?"]
    s.apply(GameStart(RID, 1, {"obs": 0, "mo": 6}))
    row = next(x for x in frame_text(s) if x.startswith("o  obs"))
    assert row.split()[4:6] == ["(0,0)", "-0.10"]  # counted again from the start


def test_a_map_that_does_not_parse_is_said_and_counted() -> None:
    s = WatchState("R")
    s.apply(run_start(map_text="name: broken\n"))
    assert s.bad == 1 and s.domain is None
    s.apply(GameStart(RID, 0, {"obs": 0, "mo": 6}))
    text = "\n".join(frame_text(s, width=120))
    assert "the map does not parse: RunStart.map_text:" in text
    assert "1 bad messages dropped" in text
    assert re.search(r"^O\s+obs\s+observer\s+observer\s+s=0\s+\?", text, re.M)  # no map: 'O'
    assert text.split("\n")[1] == "game 0 · step 0 · 1 bad messages dropped"  # the world is up


def test_bad_messages_are_logged_then_only_counted() -> None:
    s = WatchState("R")
    err = RemoteProtocolError("malformed envelope", expected="object", got="int")
    logged = [s.note_bad("ail/R/world/states", err) for _ in range(5)]
    assert [len(x) for x in logged] == [1, 1, 1, 0, 0] and s.bad == 5
    assert logged[0][0].startswith("dropped a bad message on ail/R/world/states: malformed")
    assert logged[2][0].endswith("; further ones are only counted")
    assert "5 bad messages dropped" in frame_text(s)[1]


def test_world_token_up_and_gone() -> None:
    s = WatchState("R")
    assert s.apply_liveliness("world", "world", False) == []  # never seen: not "gone"
    assert frame_text(s)[1:3] == ["waiting for the world",
                                  "(its liveliness token ail/R/alive/world/world)"]  # fmt: skip
    assert s.apply_liveliness("world", "world", True) == ["world up: run R"]
    s.apply(run_start())
    s.apply_liveliness("mentor", "mo", False)
    assert s.agents["mo"].alive is False
    # said once what the world sent before its token went is in (farewell), not at once:
    # its last messages may come after the token's end
    assert s.apply_liveliness("world", "world", False) == []
    assert s.farewell() == ["world gone: the world of run R left (the run is over or it stopped)"]
    assert s.farewell() == []
    assert s.ended and "· world gone" in frame_text(s)[1]
    assert next(x for x in frame_text(s) if x.startswith("m  mo")).endswith("gone")


def test_plain_mode_prints_the_run_once_then_lines() -> None:
    s = WatchState("R", every=2)
    assert plain_lines(s, run_start()) == [
        "== run exp__cond__seed1: experiment exp, condition cond, seed 1; domain tiny 2x4; "
        "3 games (0-2)",
        "   O.~T",
        "   +..M",
        "   . floor -0.10  + floor +0.50  T terminal +2.00  ~ warp to O",
        "   O start of observer  M start of mentor",
        "   agents: o obs (observer, role observer)  m mo (mentor, role mentor)",
    ]
    assert plain_lines(s, GameStart(RID, 0, {"obs": 0, "mo": 6})) == [
        "g0   start     obs (0,0)  mo (1,3)"
    ]
    assert plain_lines(s, step(1, 3, 2, active=("obs",))) == []
    assert plain_lines(s, step(2, 4, 2, active=("obs",))) == [
        "g0   t=2       obs (1,1) sum +0.30  mo (0,3) sum +1.90"
    ]
    assert all(line.isascii() for line in s.log)


# a map with flags and two partitions (regions), to check the key
PARTS = """\
name: parts
step_reward: -0.1
roles:
    walker  expert=all  goal=1.0
legend:
    #  wall
    .  floor
    f  flag      role=walker
    S  start     roles=walker  weight=2
    G  terminal  reward=0.5
partitions:
    a  left
    b  right  failure=0.3  moves=SNEW
grid:
    S.#f
    ..G.
regions:
    aa#b
    aabb
"""


def test_the_key_names_every_symbol_and_partition_of_the_map() -> None:
    d = parse_map(PARTS)
    assert [(k.symbol, k.text, k.swatch) for k in map_key(d)] == [
        ("#", "wall", False),
        (".", "floor -0.10", False),
        ("f", "flag of walker -0.10 (all: +1.00)", False),
        ("S", "start of walker (weight 2)", False),
        ("G", "terminal +0.50", False),
        ("a", "region left: failure 0.15", True),
        ("b", "region right: failure 0.3, NSEW->SNEW", True),
    ]
    s = WatchState("R")
    s.apply(RunStart(RID, "exp", "cond", 1, "parts", PARTS, {"w": Kind.BOTH}, {"w": "walker"}, 1))
    assert run_lines(s)[:2] == ["   S.#f   aa#b", "   ..G.   aabb"]  # regions beside
    assert style_at(s, 0, 0).bgcolor != style_at(s, 0, 3).bgcolor  # left and right
    assert "  a region left: failure 0.15" in "\n".join(frame_text(s))  # swatch, symbol


def test_glyphs_avoid_map_symbols_and_each_other() -> None:
    assert assign_glyphs({"obs": "observer", "mo": "mentor"}, "#.+T~OM") == {"obs": "o", "mo": "m"}
    assert assign_glyphs({"black": "both", "white": "both"}, "#.:bwBW*&") == {
        "black": "L", "white": "H",
    }  # fmt: skip
    assert assign_glyphs({"ab": "mentor", "ba": "mentor"}, "") == {"ab": "a", "ba": "b"}


@settings(max_examples=60, deadline=None)
@given(
    names=st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,5}", fullmatch=True), min_size=1,
                   max_size=12, unique=True),
    reserved=st.sets(st.characters(min_codepoint=33, max_codepoint=126), max_size=40),
)  # fmt: skip
def test_glyphs_are_distinct_and_never_a_map_symbol(names: list[str], reserved: set[str]) -> None:
    glyphs = assign_glyphs(dict.fromkeys(names, "observer"), reserved)
    assert len(set(glyphs.values())) == len(names)
    assert not set(glyphs.values()) & reserved


CELLS = [(0, 0), (0, 1), (0, 3), (1, 0), (1, 1), (1, 2), (1, 3)]  # by hand, from TINY


@settings(max_examples=60, deadline=None)
@given(obs=st.integers(0, 6), mo=st.integers(0, 6), width=st.integers(20, 140),
       height=st.integers(4, 60), log=st.integers(0, 40))  # fmt: skip
def test_a_frame_fits_its_console_and_agents_sit_on_their_cells(
    obs: int, mo: int, width: int, height: int, log: int
) -> None:
    s = WatchState("R")
    s.apply_liveliness("world", "world", True)
    s.apply(run_start())
    s.apply(step(0, obs, mo))
    for i in range(log):
        s.apply(ev(Attestation(f"c{i}-" + "x" * i, i)))
    frame = frame_text(s, width, height)
    assert len(frame) <= height and all(len(line) <= width for line in frame)
    board = board_text(s)
    assert board is not None
    expect = [list(row) for row in ("O.~T", "+..M")]
    (ro, co), (rm, cm) = CELLS[obs], CELLS[mo]
    expect[ro][co] = "o"
    expect[rm][cm] = "m" if obs != mo else "&"
    assert board.plain == "\n".join("".join(r) for r in expect)


def test_pacing_draws_at_most_fps_frames_a_second() -> None:
    p = Pacer(4.0)
    assert p.due(100.0)
    p.drew(100.0)
    assert not p.due(100.1) and p.wait(100.1) == pytest.approx(0.15)
    assert p.due(100.25) and p.wait(100.3) == 0.0
    p, drawn = Pacer(4.0), 0
    for ms in range(10_000):  # 1000 states a second for 10 s: 40 frames, not 10,000
        if p.due(ms / 1000):
            p.drew(ms / 1000)
            drawn += 1
    assert drawn == 40


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ail")
    add_watch_parser(p.add_subparsers(dest="command"))
    return p


def test_help_lists_every_flag_and_flags_are_validated(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        parser().parse_args(["watch", "--help"])
    text = capsys.readouterr().out
    for flag in ("--run", "--connect", "--listen", "--mode", "--config", "--multicast",
                 "--speed", "--plain", "--every", "--wait"):  # fmt: skip
        assert flag in text, flag
    assert "--domain" not in text and "--fps" not in text
    args = parser().parse_args(["watch", "--run", "R", "--connect", "tcp/127.0.0.1:7447"])
    assert (args.run, args.connect, args.speed, args.plain, args.every, args.wait) == (
        "R", ["tcp/127.0.0.1:7447"], 10.0, False, None, 10.0,
    )  # fmt: skip
    assert parser().parse_args(["watch", "--run", "R", "--wait", "0"]).wait == 0.0
    for bad in (["--run", "a/b"], ["--run", "R", "--speed", "0"], ["--run", "R", "--wait", "-1"],
                ["--run", "R", "--every", "0"], ["--run", "R", "--speed", "nan"]):  # fmt: skip
        with pytest.raises(SystemExit):
            parser().parse_args(["watch", *bad])
    assert "'--run'" in capsys.readouterr().err


def test_nothing_answers_says_what_was_tried_and_how_to_start_a_world() -> None:
    args = parser().parse_args(["watch", "--run", "R", "--connect", "tcp/10.0.0.9:7447"])
    assert nothing_answers(args, "R", 10.0).split("\n") == [
        "ail watch: nothing answered within 10 s: no world token at ail/R/alive/world/world",
        "  tried: peer mode, connecting to tcp/10.0.0.9:7447, multicast scouting off",
        "  no world listens there, or it runs under another run id. Start one with",
        "    ail world EXPERIMENT --run R --listen tcp/10.0.0.9:7447",
        "  or run a whole experiment, which prints the run id and endpoint to watch:",
        "    ail run EXPERIMENT      (stderr: run <RUN> world <ENDPOINT>)",
        "  or wait longer: --wait SECONDS (0 waits for ever)",
    ]
    args = parser().parse_args(["watch", "--run", "R", "--mode", "client"])
    assert "tried: client mode, connecting nowhere (no --connect)" in nothing_answers(args, "R", 2)


# ------------------------------------------------------------------- real processes

WATCH = [*CLI, "watch"]
CSI = re.compile(r"\x1b\[([?0-9;]*)([A-Za-z])")
OTHER_ESCAPE = re.compile(r"\x1b(\][^\x07]*\x07|[()][0-9A-Za-z]|[=>78])")


class Screen:
    """The few VT100 controls ``rich.live`` writes (cursor up and down, erase, colours)
    played onto an unbounded canvas, as a terminal of ``width`` columns would show them;
    a line longer than that wraps, and ``wraps`` counts it (the live view never should:
    it is drawn to the terminal's width)."""

    def __init__(self, width: int) -> None:
        self.width = width
        self.rows: list[list[str]] = [[]]
        self.wrapped: set[int] = set()  # rows continued on the next one
        self.r = self.c = self.wraps = 0
        self._pending = ""
        self._utf8 = codecs.getincrementaldecoder("utf-8")(errors="replace")

    def feed(self, data: bytes) -> None:
        text = self._pending + self._utf8.decode(data)
        self._pending = ""
        i = 0
        while i < len(text):
            ch = text[i]
            if ch == "\x1b":
                m = CSI.match(text, i) or OTHER_ESCAPE.match(text, i)
                if m is None:
                    if len(text) - i < 16:  # an escape cut by the read: finish it later
                        self._pending = text[i:]
                        return
                    i += 1
                    continue
                if m.re is CSI:
                    self._csi(m.group(1), m.group(2))
                i = m.end()
                continue
            if ch == "\r":
                self.c = 0
            elif ch == "\n":
                self._move(1)
            elif ch >= " ":
                self._put(ch)
            i += 1

    def _move(self, down: int) -> None:
        self.r = max(0, self.r + down)
        while len(self.rows) <= self.r:
            self.rows.append([])

    def _put(self, ch: str) -> None:
        if self.c >= self.width:
            self.wraps += 1
            self.wrapped.add(self.r)
            self._move(1)
            self.c = 0
        row = self.rows[self.r]
        row.extend(" " * (self.c + 1 - len(row)))
        row[self.c] = ch
        self.c += 1

    def _csi(self, params: str, cmd: str) -> None:
        n = int(params) if params.isdigit() else 0
        row = self.rows[self.r]
        if cmd == "A":
            self._move(-max(n, 1))
        elif cmd == "B":
            self._move(max(n, 1))
        elif cmd == "C":
            self.c = min(self.width, self.c + max(n, 1))
        elif cmd == "D":
            self.c = max(0, self.c - max(n, 1))
        elif cmd == "K":
            if n == 2:
                row.clear()
            elif n == 0:
                del row[self.c :]
            else:
                row[: self.c] = [" "] * min(self.c, len(row))
        elif cmd == "J" and n in (0, 2):
            del row[self.c :]
            del self.rows[self.r + 1 :]
        elif cmd == "G":
            self.c = max(0, n - 1)

    def lines(self) -> list[str]:
        return ["".join(row).rstrip() for row in self.rows]

    def unwrapped(self) -> list[str]:
        """The lines as written: a wrapped row joined with its continuation."""
        out: list[str] = []
        for i, row in enumerate(self.rows):
            text = "".join(row)
            if i - 1 in self.wrapped and out:
                out[-1] += text
            else:
                out.append(text)
        return [x.rstrip() for x in out]

    def text(self) -> str:
        return "\n".join(self.lines())


class PtyWatch:
    """``ail watch`` with a real pseudo-terminal (80 x ``rows``) as stdin, stdout, stderr."""

    def __init__(self, procs: ProcessGroup, args: Sequence[str], rows: int = 40) -> None:
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, 80, 0, 0))
        env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES", "NO_COLOR")}
        env["TERM"] = "xterm-256color"
        try:
            proc = subprocess.Popen([*WATCH, *args], stdin=slave, stdout=slave, stderr=slave,
                                    text=True, env=env)  # fmt: skip
        finally:
            os.close(slave)
        self.child = Child("watch-tty", proc, procs.logs / "watch-tty.none")
        procs.children.append(self.child)  # stopped by PID at teardown if still running
        self.screen = Screen(80)
        self.raw = bytearray()
        self._canonical = True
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
                self.raw += data
                self.screen.feed(data)

    def text(self) -> str:
        with self._lock:
            return self.screen.text()

    def wait_for(self, needle: str, timeout: float = 60.0) -> None:
        try:
            wait_until(lambda: needle in self.text(), timeout, f"{needle!r} on the terminal")
        except AssertionError:
            raise AssertionError(f"{needle!r} never showed; the screen:\n{self.text()}") from None

    def press(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def canonical(self) -> bool:
        """Whether the terminal is in line mode (the watcher restored it), as it was
        when the master was closed."""
        if self.master >= 0:
            self._canonical = bool(termios.tcgetattr(self.master)[3] & termios.ICANON)
        return self._canonical

    def close(self) -> None:
        """Stop it if still running (by PID), read to the end, close the master."""
        if self.master < 0:
            return
        if self.child.proc.poll() is None:
            self.child.proc.kill()
            self.child.proc.wait(5)
        self._reader.join(5)
        self.canonical()
        os.close(self.master)
        self.master = -1


@pytest.fixture
def ptys() -> Iterator[list[PtyWatch]]:
    opened: list[PtyWatch] = []
    yield opened
    for p in opened:
        p.close()


class PipeWatch:
    """``ail watch`` with its stdout on a pipe (so: plain mode), read by a thread."""

    def __init__(self, procs: ProcessGroup, args: Sequence[str]) -> None:
        self.child = procs.start("watch-pipe", [*WATCH, *args], stdout=subprocess.PIPE)
        assert self.child.proc.stdout is not None
        self._out: IO[str] = self.child.proc.stdout
        self._lines: list[str] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self._out:
            with self._lock:
                self._lines.append(line.rstrip("\n"))

    def lines(self) -> list[str]:
        with self._lock:
            return list(self._lines)

    def wait_for(self, needle: str, timeout: float = 60.0) -> None:
        wait_until(lambda: any(needle in x for x in self.lines()), timeout, f"{needle!r} on stdout")

    def finish(self) -> list[str]:
        self._reader.join(10)
        return self.lines()


# the committed maze12 (Fig. 2a) as a private map file: the test does not move when the
# shipped map is tuned; the watchers learn it from the world's RunStart only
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
[agents.observer]
pricing = "bayes"
delta = 0.7

[[agents]]
name = "mentor"
kind = "mentor"

[[conditions]]
name = "side_payments"
"""
CELLS12 = [(r, c) for r, row in enumerate(MAZE_GRID) for c, ch in enumerate(row) if ch not in "#*"]


def expected_event_lines(out: Path) -> list[str]:
    """The world's own record (events.jsonl) as the watcher's lines, by hand."""
    lines = []
    for rec in map(json.loads, (out / "events.jsonl").read_text().splitlines()):
        g, e = f"g{rec['game']:<3}", rec["event"]
        kind = e["type"]
        if kind in ("Offer", "Contract"):
            r, c = CELLS12[e["cell"]]
            what = "offer" if kind == "Offer" else "contract"
            lines.append(f"{g} {what:<9} {e['observer']} -> {e['mentor']} at ({r},{c}) "
                         f"for {e['price']:.2f} [{e['contract_id']}]")  # fmt: skip
        elif kind == "Answer":
            verdict = "accepted" if e["accepted"] else f"rejected ({e['reason']})"
            lines.append(f"{g} answer    {verdict} [{e['contract_id']}]")
        elif kind == "Attestation":
            lines.append(f"{g} attested  the mentor passed the cell at step {e['t']} "
                         f"[{e['contract_id']}]")  # fmt: skip
        elif kind == "Transfer":
            lines.append(f"{g} transfer  {e['payer']} -> {e['payee']}  {e['amount']:.2f} "
                         f"[{e['contract_id']}]")  # fmt: skip
        elif kind == "Settled":
            lines.append(f"{g} settled   {e['outcome'].upper()}  paid {e['paid']:.2f} "
                         f"[{e['contract']['contract_id']}]")  # fmt: skip
        else:
            raise AssertionError(f"an event this run should not have: {e}")
    return lines


EVENT_KINDS = ("offer", "answer", "contract", "attested", "transfer", "refused", "settled",
               "dropped")  # fmt: skip


def event_lines(lines: Sequence[str]) -> list[str]:
    return [x for x in lines if re.match(r"g\d+ +(\w+)", x) and x.split()[1] in EVENT_KINDS]


@pytest.mark.slow
def test_watch_shows_a_live_distributed_run_on_a_terminal_and_on_a_pipe(
    procs: ProcessGroup, ptys: list[PtyWatch], tmp_path: Path
) -> None:
    mp = tmp_path / "watch12.map"
    mp.write_text(MAZE_MAP, encoding="utf-8")
    exp = write_experiment(tmp_path, "watchmini", EXPERIMENT.format(map=mp))
    run = procs.run_id("watch")
    endpoint = f"unixsock-stream/{tmp_path}/w.sock"
    # both watchers first (they retry until the world listens) and attached before the
    # agents join: the run's RunStart follows the joins
    tty = PtyWatch(procs, ["--run", run, "--connect", endpoint, "--wait", "120", "--speed", "20"])
    ptys.append(tty)
    pipe = PipeWatch(procs, ["--run", run, "--connect", endpoint, "--wait", "120"])
    out = tmp_path / "out"
    world = procs.world(exp, out, run=run, endpoint=endpoint)
    tty.wait_for(f"world up: run {run}")
    pipe.wait_for(f"world up: run {run}")
    agents = [procs.agent(k, run, k, endpoint) for k in ("observer", "mentor")]

    assert world.wait() == 0, world.stderr()
    assert [a.wait() for a in agents] == [0, 0]
    assert tty.child.wait(30) == 0  # both left by themselves: the world's token went
    assert pipe.child.wait(30) == 0, pipe.child.stderr()
    tty.close()  # every byte it wrote is read

    # the terminal, as a person sees it at the end: the banner once, the board, the
    # key, both agents with their returns, the last game's events, the notice below
    screen = tty.screen.lines()
    shown = "\n".join(screen)
    assert tty.screen.wraps == 0 and all(len(x) <= 80 for x in screen)
    rid = "watchmini__side_payments__seed1"
    banner = f"ail watch {rid} · watch12 12x12 · 3 games (0-2)"
    assert screen.count(banner) == 1, shown
    assert re.search(r"^game 2 · step \d+ · game over · world gone", shown, re.M), shown
    board = "\n".join(x[:12] for x in screen[screen.index(banner) + 2 :][:12])
    cell = {"#": "#", "*": r"\*"}  # an agent ('o', 'm', both: '&') only on a state cell
    assert re.fullmatch("\n".join("".join(cell.get(ch, f"[{re.escape(ch)}om&]") for ch in row)
                                  for row in MAZE_GRID), board), board  # fmt: skip
    assert sorted(ch for ch in board if ch in "om&") in (["m", "o"], ["&"]), board
    key = ("# wall", ". floor -0.04", "+ floor -0.01", "T terminal +3.00", "t terminal +0.50",
           "* warp to O", "O start of observer", "M start of mentor")  # fmt: skip
    for entry in key:
        assert entry in shown, entry
    games = read_games(out)
    paid = sum(e["event"]["amount"] for e in map(json.loads, (out / "events.jsonl").open())
               if e["event"]["type"] == "Transfer")  # fmt: skip
    for name, glyph, payments in (("observer", "o", -paid), ("mentor", "m", paid)):
        row = next(x.split() for x in screen if x.startswith(f"{glyph}  {name} "))
        assert row[:4] == [glyph, name, name, name] and re.fullmatch(r"\(\d+,\d+\)", row[4])
        assert re.fullmatch(r"[+-]\d+\.\d\d", row[5])  # Σr of the last game
        assert row[6:] == [f"{sum(games[name]):+.2f}", f"{payments:+.2f}", "gone"], row
    expected = expected_event_lines(out)
    assert any(x.split()[1] == "offer" for x in expected), "the run made no offer"
    last_game = [x for x in expected if x.startswith("g2 ")]
    assert last_game and all(x in screen for x in last_game), shown
    gone = f"world gone: the world of run {run} left (the run is over or it stopped)"
    fitted = gone if len(gone) <= 80 else gone[:79] + "…"  # a long run id: cut to the width
    assert screen[-2:] == [fitted, ""]  # the last line of the last frame; the cursor below
    assert tty.raw.endswith(b"\x1b[?25h")  # the cursor is shown again
    assert tty.canonical()  # the terminal is back in line mode
    # during the run: frames with the agents on the board and a running Σr
    stripped = CSI.sub("", tty.raw.decode(errors="replace"))
    assert re.search(r"game [012] · step [1-9]\d* ", stripped)

    # the pipe: plain lines, no ANSI, the run once, every event in the world's order,
    # one line per game with the world's returns
    lines = pipe.finish()
    assert not any("\x1b" in x for x in lines)
    assert lines[0] == f"world up: run {run}"
    assert [x for x in lines if x.startswith("== ")] == [
        f"== run {rid}: experiment watchmini, condition side_payments, seed 1; domain watch12 "
        "12x12; 3 games (0-2)"
    ]
    assert [x[3:] for x in lines[2:14]] == list(MAZE_GRID)
    assert event_lines(lines) == expected
    ends = [x for x in lines if re.match(r"g\d +end ", x)]
    assert [x.split()[0] for x in ends] == ["g0", "g1", "g2"]
    for g, line in enumerate(ends):
        for name in ("observer", "mentor"):
            assert f" {name} {games[name][g]:+.2f} at (" in line, (line, games)
    assert lines[-1] == gone


def read_games(out: Path) -> dict[str, list[float]]:
    """Each agent's env_return per game, in game order (games.csv)."""
    with (out / "games.csv").open(encoding="utf-8", newline="") as f:
        rows = sorted(csv.DictReader(f), key=lambda r: int(r["game"]))
    result: dict[str, list[float]] = {}
    for r in rows:
        result.setdefault(r["agent"], []).append(float(r["env_return"]))
    return result


def test_nothing_answering_is_said_on_the_terminal_and_off_it(
    procs: ProcessGroup, ptys: list[PtyWatch], tmp_path: Path
) -> None:
    run = procs.run_id("nobody")
    endpoint = f"unixsock-stream/{tmp_path}/nobody.sock"
    tty = PtyWatch(procs, ["--run", run, "--connect", endpoint, "--wait", "2"])
    ptys.append(tty)
    pipe = PipeWatch(procs, ["--run", run, "--connect", endpoint, "--wait", "2"])
    tty.wait_for("waiting for the world")
    assert tty.child.wait(30) == 1
    assert pipe.child.wait(30) == 1
    tty.close()
    message = [
        f"ail watch: nothing answered within 2 s: no world token at ail/{run}/alive/world/world",
        f"  tried: peer mode, connecting to {endpoint}, multicast scouting off",
    ]
    screen = tty.screen.unwrapped()  # the paths are long: the terminal wraps them
    assert screen[-8:-6] == message, "\n".join(screen)
    assert f"    ail world EXPERIMENT --run {run} --listen {endpoint}" in screen
    assert screen[1] == "waiting for the world  space pause, q quit"  # the last frame
    assert tty.canonical()
    assert pipe.finish() == []  # nothing happened: no line on stdout
    assert pipe.child.stderr().split("\n")[:2] == message


def test_space_pauses_and_resumes_and_q_quits(
    procs: ProcessGroup, ptys: list[PtyWatch], tmp_path: Path
) -> None:
    run = procs.run_id("keys")
    tty = PtyWatch(procs, ["--run", run, "--connect", f"unixsock-stream/{tmp_path}/k.sock",
                           "--wait", "0"])  # fmt: skip
    ptys.append(tty)
    tty.wait_for("waiting for the world  space pause, q quit")
    tty.press(b" ")
    tty.wait_for("waiting for the world  PAUSED (the run goes on)  space resume, q quit")
    tty.press(b" ")
    wait_until(lambda: "PAUSED" not in tty.text(), 30, "the watcher to resume")
    tty.press(b"q")
    assert tty.child.wait(30) == 0
    tty.close()
    assert tty.raw.endswith(b"\x1b[?25h") and tty.canonical()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ends_the_watch_cleanly(
    procs: ProcessGroup, ptys: list[PtyWatch], tmp_path: Path, sig: signal.Signals
) -> None:
    run = procs.run_id("sig")
    tty = PtyWatch(procs, ["--run", run, "--connect", f"unixsock-stream/{tmp_path}/no.sock",
                           "--wait", "0"])  # fmt: skip
    ptys.append(tty)
    tty.wait_for("waiting for the world")
    tty.child.proc.send_signal(sig)
    assert tty.child.wait(15) == 0
    tty.close()
    assert tty.raw.endswith(b"\x1b[?25h") and tty.canonical()


# a world stand-in: the world's token, then one phase of publications each time the
# test creates the file ``<dir>/<phase>`` (it does once the watcher printed the previous
# phase's line: samples on different keys reach a subscriber on different threads, so
# only this keeps their order), then it drops its token
FAKE_WORLD = """
import sys, time
from pathlib import Path
import zenoh
from protocol import codec, keys
from protocol.messages import *
run, endpoint, folder, map_text = sys.argv[1:5]
rid = "exp__cond__seed1"
conf = zenoh.Config()
conf.insert_json5("listen/endpoints", f'["{endpoint}"]')
conf.insert_json5("scouting/multicast/enabled", "false")
phases = [
    [(keys.states(run), b"garbage")],
    [(keys.game(run), RunStart(rid, "exp", "cond", 1, "tiny", map_text,
      {"obs": Kind.OBSERVER, "mo": Kind.MENTOR}, {"obs": "observer", "mo": "mentor"}, 1))],
    [(keys.game(run), GameStart(rid, 0, {"obs": 0, "mo": 6}))],
    [(keys.states(run), StepRequest(rid, 0, 0, {"obs": 0, "mo": 6}, ("obs", "mo"))),
     (keys.states(run), StepRequest(rid, 0, 1, {"obs": 3, "mo": 2}, ("obs",)))],
    [(keys.events(run), WorldEvent(rid, 0, Offer("obs-g0-mo-p0", 0, "obs", "mo", 5, 5, 6,
      1.25, 0)))],
    [(keys.game(run), GameEnd(rid, 0, {"obs": (0, 3, 4), "mo": (6, 2)},
      {"obs": 0.25, "mo": 1.9}))],
]
with zenoh.open(conf) as s:
    token = s.liveliness().declare_token(keys.alive(run, "world", "world"))
    for i, phase in enumerate([*phases, []]):
        while not (Path(folder) / str(i)).exists():
            time.sleep(0.02)
        for key, msg in phase:
            s.put(key, msg if isinstance(msg, bytes) else codec.encode(msg))
    token.undeclare()
"""


def test_plain_lines_of_a_stand_in_world_with_a_bad_sample(
    procs: ProcessGroup, tmp_path: Path
) -> None:
    run = procs.run_id("fake")
    endpoint = f"unixsock-stream/{tmp_path}/f.sock"
    world = procs.start("fake-world", [CLI[0], "-c", FAKE_WORLD, run, endpoint, str(tmp_path),
                                       TINY])  # fmt: skip
    pipe = PipeWatch(procs, ["--run", run, "--connect", endpoint, "--every", "1"])
    pipe.wait_for(f"world up: run {run}")
    # what each phase prints, by hand from TINY (obs: O -> '+', mo: M -> T)
    phases = [
        [f"dropped a bad message on ail/{run}/world/states: malformed envelope: expected "
         "object, got 'int'"],
        ["== run exp__cond__seed1: experiment exp, condition cond, seed 1; domain tiny 2x4; "
         "1 game (0)",
         "   O.~T",
         "   +..M",
         "   . floor -0.10  + floor +0.50  T terminal +2.00  ~ warp to O",
         "   O start of observer  M start of mentor",
         "   agents: o obs (observer, role observer)  m mo (mentor, role mentor)"],
        ["g0   start     obs (0,0)  mo (1,3)"],
        ["g0   t=1       obs (1,0) sum +0.40  mo (0,3) sum +1.90"],
        ["g0   offer     obs -> mo at (1,2) for 1.25 [obs-g0-mo-p0]"],
        ["g0   end       2 steps  obs +0.25 at (1,1)  mo +1.90 at (0,3)"],
        [f"world gone: the world of run {run} left (the run is over or it stopped)"],
    ]  # fmt: skip
    for i, lines in enumerate(phases):
        (tmp_path / str(i)).touch()
        pipe.wait_for(lines[-1])
    assert pipe.child.wait(30) == 0, pipe.child.stderr()
    assert world.wait(30) == 0, world.stderr()
    assert pipe.finish() == [f"world up: run {run}", *(x for p in phases for x in p)]


def test_an_agents_words_cannot_forge_a_log_line() -> None:
    """Control characters in any text of an event are shown escaped: a newline or a
    terminal escape cannot start a line of its own (a fake ``transfer``) or erase one."""
    forged = "x\ng0   transfer  mentor -> observer  500.00\x1b[1A\x1b[2K"
    line = format_event(ev(BadMessage("obs", "offer", forged)))
    assert "\n" not in line and "\x1b" not in line and line.isprintable()
    assert line.endswith("\\x1b[1A\\x1b[2K")  # still there to read, as text
