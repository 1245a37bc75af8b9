"""``ail watch``: attach to a running world over Zenoh and draw the grid live.

A monitor sees only what the world publishes for monitors (docs/PROTOCOL.md §2):
``RunStart`` / ``GameStart`` / ``GameEnd`` on ``world/game``, the ``StepRequest`` of
every step on ``world/states``, one ``WorldEvent`` per negotiation / contract / transfer
event on ``world/events``, and the liveliness tokens under ``alive/``. It never talks to
the world, so watching cannot change a run.

Pure core, thin shell (STYLE.md §1, h11): :class:`WatchState` is fed decoded messages
(:meth:`WatchState.apply`) and liveliness changes, with no Zenoh, no clock and no
terminal; :func:`render` turns it into a text frame of at most ``width`` × ``height``
characters. :func:`cmd_watch` is the shell: it subscribes, queues what arrives on the
callback threads, applies it on the main thread and redraws at most ``--fps`` times a
second (ANSI cursor-home redraw on a terminal, appended frames with ``--plain``).

States are ``aux * n_cells + cell`` in every agent's own state space (DESIGN.md §3), so an
agent's cell is ``s % n_cells`` whatever its flags; cell k is the k-th non-wall, non-warp
cell of the grid in row-major order (``mdp.domain``). The grid comes from ``RunStart``;
attached in the middle of a run (after its ``RunStart``), ``--domain`` supplies it.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import queue
import shutil
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, Final, TextIO

from mdp.domain import Domain, MapError, load_domain, parse_map
from mdp.registry import UnknownNameError
from protocol import codec, keys
from protocol.errors import InvalidValueError, ProtocolError
from protocol.messages import (
    Answer,
    Attestation,
    Contract,
    GameEnd,
    GameStart,
    Offer,
    RunStart,
    Settled,
    StepRequest,
    Transfer,
    TransferReceipt,
    WorldEvent,
)

__all__ = [
    "CONTRACT",
    "SHARED",
    "WALL",
    "WARP",
    "AgentView",
    "Board",
    "WatchState",
    "add_watch_parser",
    "assign_letter",
    "board_for",
    "cmd_watch",
    "format_event",
    "render",
]

WALL: Final = "#"
WARP: Final = "*"
SHARED: Final = "&"  # two or more agents on one cell
CONTRACT: Final = "$"  # the cell of one of this game's contracts (the mentor must pass it)
FLOOR: Final = "."
DEFAULT_FPS: Final = 20.0
MAX_EVENTS: Final = 500  # the log keeps this many lines; a frame shows what fits
_AFTER_GAME: Final = 1 << 62  # GameEnd's place on the (game, t) clock: after every step
_FALLBACK_SIZE: Final = (80, 24)

WatchMessage = RunStart | GameStart | StepRequest | GameEnd | WorldEvent
_GAME_TYPES: Final = (RunStart, GameStart, GameEnd)


# ------------------------------------------------------------------------------ board


@dataclass(frozen=True, slots=True)
class Board:
    """The map as drawn: a background character per grid cell and the state cells.

    ``cells[k]`` is the (row, col) of state cell k. ``exact`` says whether the cells come
    from the registered domain's legend (walls and warps as the map declares them) or
    from the fallback rule "every cell except ``#`` and ``*``".
    """

    rows: tuple[str, ...]
    cells: tuple[tuple[int, int], ...]
    domain: str = ""
    exact: bool = False

    @property
    def n_cells(self) -> int:
        return len(self.cells)

    def cell_of(self, s: int) -> int | None:
        """The cell index of any agent's state (``s % n_cells``), None if unplaceable."""
        if self.n_cells == 0 or s < 0:
            return None
        return s % self.n_cells

    def position(self, cell: int) -> tuple[int, int] | None:
        return self.cells[cell] if 0 <= cell < self.n_cells else None

    @staticmethod
    def from_domain(domain: Domain) -> Board:
        """Walls ``#``, warps ``*``, terminals and flags as their map symbol, start and
        lettered floor cells ``.`` (so that a start ``O`` is not mistaken for an agent)."""
        kinds = {sym.symbol: sym.kind for sym in domain.legend}
        rows = []
        for row in domain.grid:
            out = []
            for ch in row:
                kind = kinds.get(ch, "floor")
                if kind == "wall":
                    out.append(WALL)
                elif kind == "warp":
                    out.append(WARP)
                elif kind == "start" or (kind == "floor" and ch.isalnum()):
                    out.append(FLOOR)
                else:
                    out.append(ch)
            rows.append("".join(out))
        cells = tuple((int(r), int(c)) for r, c in domain.cells)
        return Board(tuple(rows), cells, domain.name, exact=True)

    @staticmethod
    def from_grid(grid: Sequence[str], domain: str = "") -> Board:
        """The fallback for a map the watcher does not know: every character as it is,
        state cells = every cell except ``#`` and ``*`` (row-major); ragged rows padded."""
        width = max((len(r) for r in grid), default=0)
        rows = tuple(r.ljust(width, " ") for r in grid)
        cells = tuple(
            (r, c)
            for r, row in enumerate(grid)
            for c, ch in enumerate(row)
            if ch not in (WALL, WARP)
        )
        return Board(rows, cells, domain, exact=False)


def board_for(domain: str, map_text: str, known: Sequence[Domain] = ()) -> Board:
    """The board of a ``RunStart``: its map text parsed (the world's own map: no second
    cell rule); a map that does not parse is drawn by the fallback rule."""
    for d in known:
        if d.to_text() == map_text:
            return Board.from_domain(d)
    try:
        return Board.from_domain(parse_map(map_text, source=f"RunStart of {domain}"))
    except MapError:
        _, _, tail = map_text.partition("\ngrid:\n")
        grid = [ln.strip() for ln in tail.splitlines() if ln.startswith("    ")]
        return Board.from_grid(grid, domain)


# ----------------------------------------------------------------------------- agents


@dataclass(slots=True)
class AgentView:
    """What the watcher knows of one agent."""

    name: str
    kind: str  # observer | mentor | both | "" (not announced: attached mid-run)
    letter: str
    state: int | None = None
    active: bool = True
    env_return: float = 0.0  # Σ of GameEnd.returns over this run's games seen
    paid: float = 0.0  # side payments made (transfer events)
    received: float = 0.0
    alive: bool | None = None  # its liveliness token: None = not seen


def assign_letter(name: str, kind: str, used: set[str]) -> str:
    """The agent's letter: the first letter of its name not yet taken, upper case for
    observers (and agents with both parts), lower case for mentors; then a digit."""
    lower = kind == "mentor"
    for ch in name:
        if ch.isalpha():
            letter = ch.lower() if lower else ch.upper()
            if letter not in used:
                return letter
    for digit in "123456789":
        if digit not in used:
            return digit
    return "?"


# ------------------------------------------------------------------------------ events


def _num(value: object) -> str:
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:.2f}"
    if isinstance(value, int):
        return str(value)
    return str(value)[:40]


def format_event(msg: WorldEvent, board: Board | None = None) -> str:
    """One log line: ``g12 Offer    alice -> bob  cell (2,0)  price 2.50  probe 0  [c-1]``
    (games counted from 1, as in the status line; cells as (row, col) when placeable)."""
    e = msg.event
    head = f"g{msg.game + 1:<3} {type(e).__name__:<8} "

    def cell(v: int) -> str:
        pos = board.position(v) if board is not None else None
        return f"({pos[0]},{pos[1]})" if pos is not None else f"#{v}"

    if isinstance(e, Offer | Contract):
        text = f"{e.observer} -> {e.mentor}  cell {cell(e.cell)}  price {_num(e.price)}"
        if isinstance(e, Offer):
            text += f"  probe {e.probe}"
        return f"{head}{text}  [{e.contract_id}]"
    if isinstance(e, Answer):
        return f"{head}{e.contract_id} ({e.reason})"
    if isinstance(e, Attestation):
        return f"{head}the mentor passed the cell at step {e.t}  [{e.contract_id}]"
    if isinstance(e, Transfer):
        return f"{head}{e.payer} -> {e.payee}  {_num(e.amount)}  [{e.contract_id}]"
    if isinstance(e, TransferReceipt):
        return f"{head}{e.payer}: {e.reason}  [{e.contract_id}]"
    if isinstance(e, Settled):
        return f"{head}{e.outcome}  paid {_num(e.paid)}  [{e.contract.contract_id}]"
    return f"{head}{e.agent} {e.what}: {e.reason[:120]}"


# ------------------------------------------------------------------------------- state


@dataclass
class WatchState:
    """Everything a frame shows, built from the world's monitor messages only (sans-I/O).

    Messages may arrive out of order across the three keys (one callback thread per
    subscriber): positions follow a (game, t) clock and a stale one is ignored; each
    game's returns are counted once.
    """

    run: str  # the key run id (``--run``)
    board: Board | None = None
    max_events: int = MAX_EVENTS
    known: tuple[Domain, ...] = ()  # domains to match a RunStart's grid against first
    run_id: str = ""  # RunStart.run_id: <experiment>__<condition>__seed<k>
    n_games: int | None = None
    game: int | None = None
    t: int | None = None
    game_over: bool = False
    agents: dict[str, AgentView] = field(default_factory=dict)
    contract_cells: set[int] = field(default_factory=set)
    events: deque[str] = field(init=False)
    world: str = "unseen"  # unseen | up | gone
    present: dict[str, bool] = field(default_factory=dict)  # agents' tokens by name
    steps_seen: int = 0
    bad: int = 0  # undecodable or malformed samples (dropped and counted)
    _clock: tuple[int, int] = (-1, -1)
    _ended_games: set[int] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.events = deque(maxlen=self.max_events)

    @property
    def ended(self) -> bool:
        """The world's token was seen and is gone: the run is over (or the world died)."""
        return self.world == "gone"

    # -- inputs ------------------------------------------------------------------------

    def apply(self, msg: object) -> bool:
        """Take one decoded monitor message into account; False if it is not one."""
        if isinstance(msg, RunStart):
            self._run_start(msg)
        elif isinstance(msg, GameStart):
            self._positions(msg.game, -1, msg.states, set(msg.states), start=True)
        elif isinstance(msg, StepRequest):
            self.steps_seen += 1
            self._positions(msg.game, msg.t, msg.states, set(msg.active))
        elif isinstance(msg, GameEnd):
            self._game_end(msg)
        elif isinstance(msg, WorldEvent):
            self._event(msg)
        else:
            return False
        return True

    def apply_liveliness(self, role: str, name: str, alive: bool) -> bool:
        """A liveliness token appeared (``alive``) or went; True if the frame changes."""
        if role == "world":
            before = self.world
            if alive:
                self.world = "up"
            elif self.world == "up":
                self.world = "gone"
            return self.world != before
        self.present[name] = alive
        agent = self.agents.get(name)
        if agent is None or agent.alive == alive:
            return False
        agent.alive = alive
        return True

    def note_bad(self) -> None:
        self.bad += 1

    # -- internals -----------------------------------------------------------------------

    def _run_start(self, msg: RunStart) -> None:
        self.board = board_for(msg.domain, msg.map_text, self.known)
        self.run_id, self.n_games = msg.run_id, msg.n_games
        self.game, self.t, self.game_over = None, None, False
        self._clock, self._ended_games = (-1, -1), set()
        self.contract_cells = set()
        self.agents = {}
        self._add_agents(msg.agents)
        self.events.append(
            f"== {msg.run_id}: {msg.domain}, {len(msg.agents)} agents, {msg.n_games} games"
        )

    def _add_agents(self, kinds: Mapping[str, str]) -> None:
        used = {a.letter for a in self.agents.values()}
        for name, kind in kinds.items():
            if name not in self.agents:
                letter = assign_letter(name, kind, used)
                used.add(letter)
                self.agents[name] = AgentView(name, kind, letter, alive=self.present.get(name))

    def _positions(
        self,
        game: int,
        t: int,
        states: Mapping[str, int],
        active: set[str],
        *,
        start: bool = False,
    ) -> bool:
        if (game, t) < self._clock:
            return False  # a late sample of an earlier step
        self._clock = (game, t)
        self._add_agents(dict.fromkeys(states, ""))
        if start or game != self.game:
            self.contract_cells = set()
        self.game, self.t, self.game_over = game, max(t, 0), False
        for name, a in self.agents.items():
            if name in states:
                a.state = int(states[name])
            a.active = name in active
        return True

    def _game_end(self, msg: GameEnd) -> None:
        if msg.game not in self._ended_games:
            self._ended_games.add(msg.game)
            self._add_agents(dict.fromkeys(msg.returns, ""))
            for name, r in msg.returns.items():
                self.agents[name].env_return += float(r)
        if (msg.game, _AFTER_GAME) < self._clock:
            return
        self._clock = (msg.game, _AFTER_GAME)
        self._add_agents(dict.fromkeys(msg.histories, ""))
        self.game, self.game_over = msg.game, True
        self.t = max((len(h) - 1 for h in msg.histories.values()), default=self.t or 0)
        for name, h in msg.histories.items():
            if h:
                self.agents[name].state = int(h[-1])
            self.agents[name].active = False
        totals = "  ".join(f"{n} {float(r):+.2f}" for n, r in msg.returns.items())
        self.events.append(f"g{msg.game + 1:<3} {'end':<8} {totals}")

    def _event(self, msg: WorldEvent) -> None:
        self.events.append(format_event(msg, self.board))
        e = msg.event
        if isinstance(e, Transfer):
            payer, payee = self.agents.get(e.payer), self.agents.get(e.payee)
            if payer is not None:
                payer.paid += e.amount
            if payee is not None:
                payee.received += e.amount
        elif isinstance(e, Contract) and msg.game == self.game and not self.game_over:
            self.contract_cells.add(e.cell)


# ------------------------------------------------------------------------------ render


def status_line(state: WatchState) -> str:
    """``fig2b__control__seed1  game 12/300  step 37`` (games from 1, steps as on the
    wire, from 0), or what the watcher is waiting for."""
    name = state.run_id or state.run
    if state.game is None:
        if state.world == "unseen":
            text = f"{name}  waiting for the world"
        elif state.run_id:
            text = f"{name}  starting: {state.n_games} games"
        else:
            text = f"{name}  world up, waiting for the run to start"
    else:
        total = "?" if state.n_games is None else str(state.n_games)
        text = f"{name}  game {state.game + 1}/{total}  step {state.t}"
        if state.game_over:
            text += "  (game over)"
    if state.world == "gone":
        text += "  (world gone)"
    if state.bad:
        text += f"  ({state.bad} bad messages dropped)"
    return text


def grid_lines(state: WatchState) -> list[str]:
    """The board with contract cells and agents overlaid (``&``: several agents)."""
    board = state.board
    if board is None:
        return []
    canvas = [list(row) for row in board.rows]

    def put(cell: int | None, ch: str) -> None:
        pos = board.position(cell) if cell is not None else None
        if pos is not None and pos[0] < len(canvas) and pos[1] < len(canvas[pos[0]]):
            canvas[pos[0]][pos[1]] = ch

    for contract_cell in state.contract_cells:
        put(contract_cell, CONTRACT)
    count: dict[int, int] = {}
    for a in state.agents.values():
        cell = board.cell_of(a.state) if a.state is not None else None
        if cell is not None:
            count[cell] = count.get(cell, 0) + 1
            put(cell, a.letter if count[cell] == 1 else SHARED)
    return ["".join(row) for row in canvas]


def legend_lines(state: WatchState) -> list[str]:
    """One line per agent (letter, name, kind, cell, cumulative return and payments),
    then the key of the symbols."""
    if not state.agents:
        return []
    width = max(len(a.name) for a in state.agents.values())
    kind_w = max(len(a.kind) for a in state.agents.values())
    lines = []
    for a in state.agents.values():
        if a.state is None:
            where = "-"
        elif state.board is not None and (cell := state.board.cell_of(a.state)) is not None:
            pos = state.board.position(cell)
            where = f"({pos[0]},{pos[1]})" if pos else f"s={a.state}"
        else:
            where = f"s={a.state}"
        line = f"{a.letter} {a.name:<{width}} {a.kind:<{kind_w}}  {where:<8}"
        line += f"  return {a.env_return:+.2f}  payments {a.received - a.paid:+.2f}"
        if not a.active and a.state is not None:
            line += "  done"
        if a.alive is False:
            line += "  gone"
        lines.append(line)
    if state.board is not None:
        lines.append(f"{WALL} wall  {WARP} warp  {CONTRACT} contract cell  {SHARED} agents share")
    return lines


def render(state: WatchState, width: int, height: int) -> list[str]:
    """A text frame of at most ``height`` lines of at most ``width`` characters: the
    status line, the grid, the legend, then as many of the latest events as fit (newest
    last). What does not fit is cut: events first, then the legend, then grid rows."""
    width, height = max(1, width), max(1, height)
    out = [status_line(state)]
    out += grid_lines(state)[: height - 1]
    out += legend_lines(state)[: height - len(out)]
    room = height - len(out)
    if room >= 2 and state.events:
        out.append("events:")
        out += list(state.events)[-(room - 1) :]
    return [line[:width] for line in out]


# ------------------------------------------------------------------------------- shell


@dataclass(frozen=True, slots=True)
class _Data:
    """A publication, as a callback thread queues it (decoded on the main thread)."""

    key: str
    payload: bytes


@dataclass(frozen=True, slots=True)
class _Token:
    """A liveliness change: a token appeared (``alive``) or went."""

    key: str
    alive: bool


class _Stop:
    """What a signal handler queues to wake the main loop."""


_STOP: Final = _Stop()
_Item = _Data | _Token | _Stop


class _Screen:
    """Frames to a text stream: cursor-home redraw on a terminal, appended otherwise."""

    def __init__(self, out: TextIO, ansi: bool) -> None:
        self.out, self.ansi = out, ansi
        self.frames = 0
        self._size = (0, 0)

    def size(self) -> tuple[int, int]:
        """(columns, lines) to draw in. On a terminal, the terminal's own size (a static
        ``COLUMNS`` / ``LINES`` in the environment would defeat resizing), one line
        short so that the last newline does not scroll; else ``shutil``'s answer."""
        cols, lines = shutil.get_terminal_size(_FALLBACK_SIZE)
        if self.ansi:
            with contextlib.suppress(OSError, ValueError):
                cols, lines = os.get_terminal_size(self.out.fileno())
            lines -= 1
        return max(1, cols), max(1, lines)

    def resized(self) -> bool:
        return self.ansi and self.size() != self._size

    def draw(self, state: WatchState, *, plain: bool = False) -> None:
        self._size = self.size()
        lines = render(state, *self._size)
        if self.ansi and not plain:
            home = "\x1b[H\x1b[2J" if self.frames == 0 else "\x1b[H"
            text = home + "".join(f"{line}\x1b[K\n" for line in lines) + "\x1b[J"
        else:
            text = "\n".join(lines) + "\n" + ("\n" if not plain else "")
        self.out.write(text)
        self.out.flush()
        self.frames += 1

    def __enter__(self) -> _Screen:
        if self.ansi:
            self.out.write("\x1b[?25l")  # hide the cursor while redrawing
            self.out.flush()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.ansi:
            with contextlib.suppress(OSError, ValueError):
                self.out.write("\x1b[?25h")
                self.out.flush()


@contextlib.contextmanager
def _signals_to(q: queue.SimpleQueue[_Item]) -> Iterator[list[str]]:
    """SIGINT / SIGTERM wake the main loop (which then closes the session and returns),
    instead of raising inside a Zenoh call; the previous handlers are restored after.
    A ``SimpleQueue``: its ``put`` is safe in a signal handler (``Queue.put`` may deadlock
    on the lock the interrupted ``get`` holds)."""
    got: list[str] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        got.append(signal.Signals(signum).name)
        q.put(_STOP)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield got
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _decoder(expected: tuple[type, ...]) -> Callable[[bytes], object]:
    return lambda data: codec.decode(data, expected)


def watch(
    args: argparse.Namespace,
    state: WatchState,
    out: TextIO,
    notices: TextIO,
) -> int:
    """Subscribe, then apply and draw until the world goes, ``--frames``, ``--once`` or
    a signal. The session is closed however this ends (ZENOH.md)."""
    import zenoh

    from protocol.zconfig import config_from_args, open_session

    run = state.run
    ansi = out.isatty() and not args.plain and not args.once
    interval = 1.0 / args.fps
    q: queue.SimpleQueue[_Item] = queue.SimpleQueue()
    decoders = {
        keys.game(run): _decoder(_GAME_TYPES),
        keys.states(run): _decoder((StepRequest,)),
        keys.events(run): _decoder((WorldEvent,)),
    }

    def on_sample(sample: zenoh.Sample) -> None:
        q.put(_Data(str(sample.key_expr), sample.payload.to_bytes()))

    def on_alive(sample: zenoh.Sample) -> None:
        q.put(_Token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    def take(item: _Item) -> bool:
        """Apply one queued item; True if the frame changes."""
        try:
            if isinstance(item, _Data):
                decode = decoders.get(item.key)
                return decode is not None and state.apply(decode(item.payload))
            if isinstance(item, _Token):
                _run, role, name = keys.parse_alive(item.key)
                was = state.world
                changed = state.apply_liveliness(role, name, item.alive)
                if was == "unseen" and state.world == "up" and not ansi:
                    print(f"ail watch: attached to the world of run {run}", file=notices,
                          flush=True)  # fmt: skip
                return changed
        except ProtocolError:
            state.note_bad()
            return True
        return False

    with (
        _signals_to(q) as stopped,
        open_session(config_from_args(args)) as session,
        _Screen(out, ansi) as screen,
    ):
        entities: list[Any] = [session.declare_subscriber(k, on_sample) for k in decoders]
        # declared last: seeing the world's token then means it routes our subscribers
        entities.append(
            session.liveliness().declare_subscriber(keys.alive_all(run), on_alive, history=True)
        )
        try:
            dirty, next_draw = not args.once, 0.0
            while not stopped:
                wait = max(0.0, next_draw - time.monotonic()) if dirty else 0.25
                try:
                    item = q.get(timeout=wait)
                    dirty |= take(item)
                    while not isinstance(item, _Stop):  # drain what is already queued
                        item = q.get_nowait()
                        dirty |= take(item)
                except queue.Empty:
                    pass
                if stopped:
                    break
                if state.ended:  # the world is gone: what was sent is in; last frame
                    with contextlib.suppress(queue.Empty):
                        while True:
                            take(q.get(timeout=0.1))
                    screen.draw(state, plain=args.once)
                    return 0 if state.steps_seen or not args.once else 1
                if args.once:
                    if state.steps_seen:
                        screen.draw(state, plain=True)
                        return 0
                    continue
                if screen.resized():
                    dirty = True
                if dirty and time.monotonic() >= next_draw:
                    screen.draw(state)
                    dirty, next_draw = False, time.monotonic() + interval
                    if args.frames is not None and screen.frames >= args.frames:
                        return 0
            return 0  # stopped by a signal: a normal way to leave a monitor
        finally:
            for e in reversed(entities):
                with contextlib.suppress(Exception):  # the session closes them anyway
                    e.undeclare()


def _positive_int(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return int(text)


def _fps(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0 < value <= 1000):
        raise argparse.ArgumentTypeError(f"expected frames per second in (0, 1000], got {text!r}")
    return value


def _run_arg(text: str) -> str:
    try:
        return keys.check_name("--run", text)
    except InvalidValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_watch_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``ail watch --run RUN --connect ENDPOINT [...]`` to the ``ail`` subcommands."""
    from protocol.zconfig import add_zenoh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "watch",
        help="attach to a running world and draw the grid live",
        description=(
            "Attach to a running world over Zenoh (read-only) and draw the grid, every "
            "agent's position, the game and step, cumulative returns and the negotiation "
            "events as they happen. `ail run` prints `run <RUN> world <ENDPOINT>` on "
            "stderr; `ail world` prints `READY <RUN> <ENDPOINT>`."
        ),
    )
    p.add_argument(
        "--run", required=True, type=_run_arg, help="the run id the world was started with"
    )
    add_zenoh_args(p)
    p.add_argument(
        "--domain",
        default=None,
        metavar="NAME|FILE",
        help="the map to draw until a RunStart announces one (when attaching mid-run)",
    )
    p.add_argument(
        "--once", action="store_true", help="print one frame after the first step, then exit"
    )
    p.add_argument(
        "--frames", type=_positive_int, default=None, metavar="N", help="exit after N frames"
    )
    p.add_argument(
        "--plain",
        action="store_true",
        help="append plain frames instead of redrawing (the default when not a terminal)",
    )
    p.add_argument(
        "--fps",
        type=_fps,
        default=DEFAULT_FPS,
        help=f"at most this many frames per second (default {DEFAULT_FPS:g})",
    )
    return p


def cmd_watch(args: argparse.Namespace) -> int:
    """``ail watch``: 0 when the world ends, after ``--frames`` / ``--once``, or on
    Ctrl-C / SIGTERM; 1 if no session could be opened (or ``--once`` saw no step before
    the world went); 2 with one precise line for a bad ``--domain`` or Zenoh flag."""
    import zenoh

    known: tuple[Domain, ...] = ()
    board: Board | None = None
    try:
        if args.domain is not None:
            d = load_domain(args.domain)
            known, board = (d,), Board.from_domain(d)
    except (MapError, UnknownNameError, FileNotFoundError, ValueError) as err:
        print(f"ail watch: error: --domain: {err}", file=sys.stderr)
        return 2
    state = WatchState(args.run, board=board, known=known)
    try:
        return watch(args, state, sys.stdout, sys.stderr)
    except InvalidValueError as err:
        print(f"ail watch: error: {err}", file=sys.stderr)
        return 2
    except zenoh.ZError as err:
        print(f"ail watch: error: cannot open a Zenoh session: {err}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # `ail watch | head`: the reader is gone, so are we
        with contextlib.suppress(OSError):  # no second error when Python flushes at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m ail.watch ...``: the same command without the rest of ``ail``."""
    parser = argparse.ArgumentParser(prog="ail")
    sub = parser.add_subparsers(dest="command", required=True)
    add_watch_parser(sub)
    args = parser.parse_args(["watch", *(sys.argv[1:] if argv is None else argv)])
    return cmd_watch(args)


if __name__ == "__main__":
    sys.exit(main())
