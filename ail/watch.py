"""``ail watch``: attach to a running world over Zenoh and show it live (``rich``) or as lines.

A monitor sees only what the world publishes for monitors (``protocol.keys``):
``RunStart`` / ``GameStart`` / ``GameEnd`` on ``world/game``, every step's ``StepRequest``
on ``world/states``, one ``WorldEvent`` per negotiation, contract and payment event on
``world/events``, and the liveliness tokens under ``alive/``. It never talks to the
world, so watching cannot change a run, and the world never waits for it.

Pure core, thin shell (h11's ``Connection``): :class:`WatchState` is fed decoded messages
and liveliness changes (no Zenoh, no clock, no terminal) and returns the log lines each
one produces; :class:`Frame` renders it as a ``rich`` renderable that fits the console
it is drawn on; :func:`run_lines` and the log lines are the plain mode. :func:`watch` is
the shell: it subscribes, queues what the callback threads receive, decodes and applies
it on the main thread (a bad sample is counted and dropped), and redraws at most
``--speed`` times a second. Every message is applied (returns need every step), but only
the latest state is drawn: the watcher drops frames, never falls behind.

What the watcher shows, and the conventions it keeps:

- The board is the world's own map: ``RunStart.map_text`` parsed by
  :func:`mdp.domain.parse_map`, so cells, warps and rewards follow the project's one
  rule. A watcher attached mid-run waits for the next ``RunStart`` (one per condition
  and seed) and says so.
- Each agent is drawn with a glyph the map does not use (a letter of its name when one
  is free) in its own colour, so it never reads as a map symbol (the map's ``O`` start
  stays a start); the key lists every symbol on the grid and every partition.
- Games are numbered from 0, as on the wire, in ``games.csv``, ``events.jsonl`` and in the
  observers' contract ids (``observer-g0-mentor-p0``).
- ``Σr`` is an agent's undiscounted sum of rewards so far in the current game, counted
  from its states and the map's rewards (``R`` of the start state, then of every state
  entered): monitors are not told γ. ``return`` is the world's own discounted return,
  from each ``GameEnd``, summed over the games of this run seen so far.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import queue
import select
import signal
import sys
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, Final, TextIO

import numpy as np
import numpy.typing as npt
from rich.columns import Columns
from rich.console import Console, ConsoleOptions, Group, RenderResult
from rich.segment import Segment
from rich.table import Table
from rich.text import Text

from mdp.domain import Domain, MapError, Symbol, parse_map
from protocol import codec, keys
from protocol.errors import InvalidValueError, ProtocolError
from protocol.messages import (
    Answer,
    Attestation,
    BadMessage,
    Contract,
    GameEnd,
    GameStart,
    Message,
    Offer,
    RunStart,
    Settled,
    StepRequest,
    Transfer,
    TransferReceipt,
    WorldEvent,
)

__all__ = [
    "DEFAULT_SPEED",
    "DEFAULT_WAIT",
    "AgentView",
    "Frame",
    "Pacer",
    "WatchState",
    "add_watch_parser",
    "assign_glyphs",
    "board_text",
    "cmd_watch",
    "format_event",
    "map_key",
    "nothing_answers",
    "plain_lines",
    "run_lines",
]

DEFAULT_SPEED: Final = 10.0  # frames per second
DEFAULT_WAIT: Final = 10.0  # seconds for the world's token before saying nothing answers
MAX_LOG: Final = 500  # the live view keeps this many log lines; a frame shows what fits
MAX_BAD_LOGGED: Final = 3  # bad samples logged one by one; the rest only counted
_AFTER_GAME: Final = 1 << 62  # GameEnd's place on the (game, t) clock: after every step
_GLYPH_POOL: Final = "123456789@%&=~^?!"  # after the letters of an agent's name
_SHARED_POOL: Final = "&%@=~^?!+"  # for a cell with several agents
_AGENT_COLOURS: Final = (
    "bright_red", "bright_cyan", "bright_yellow", "bright_green", "bright_magenta",
    "bright_blue", "orange1", "white",
)  # fmt: skip
_PARTITION_BACKGROUNDS: Final = (
    "grey19", "navy_blue", "dark_green", "dark_red", "purple4", "deep_sky_blue4", "orange4",
    "grey35",
)  # fmt: skip
CONTRACT_STYLE: Final = "underline bold"
COLUMN_NOTE: Final = "Σr: this game, undiscounted (γ is not sent); return: the world's, discounted"

FloatArray = npt.NDArray[np.float64]


# ------------------------------------------------------------------------ the map


def _money(x: float) -> str:
    return f"{x:+.2f}"


def _symbol_text(sym: Symbol, d: Domain) -> str:
    """What one legend symbol means, in words (its reward where it has one)."""
    reward = d.step_reward if sym.reward is None else sym.reward
    if sym.kind == "wall":
        return "wall"
    if sym.kind == "warp":
        return "warp to " + ",".join(sym.to)
    if sym.kind == "terminal":
        return f"terminal {_money(reward)}"
    if sym.kind == "start":
        weight = f" (weight {sym.weight:g})" if sym.weight != 1.0 else ""
        own = f" {_money(reward)}" if reward != d.step_reward else ""
        return f"start of {','.join(sym.roles)}{weight}{own}"
    if sym.kind == "flag":
        goal = d.role(sym.roles[0]).goal
        return f"flag of {sym.roles[0]} {_money(reward)} (all: {_money(goal or 0.0)})"
    return f"floor {_money(reward)}"


_SYMBOL_STYLES: Final = {
    "wall": "bright_black",
    "warp": "magenta",
    "start": "cyan",
    "flag": "bold yellow",
}


def _symbol_style(sym: Symbol, d: Domain) -> str:
    """Terminals green or red by the sign of their reward, floors dim unless they pay."""
    if sym.kind in _SYMBOL_STYLES:
        return _SYMBOL_STYLES[sym.kind]
    reward = d.step_reward if sym.reward is None else sym.reward
    if sym.kind == "terminal":
        return "bold green" if reward > 0 else "bold red"
    return "green" if reward > d.step_reward else "dim"


@dataclass(frozen=True, slots=True)
class KeyEntry:
    """One line of the map's key: a symbol, what it means, how it is drawn."""

    symbol: str
    text: str
    style: str
    swatch: bool = False  # a partition: drawn as its background, not as its symbol


def partition_styles(d: Domain) -> dict[str, str]:
    """A background per partition symbol, for maps with two or more partitions."""
    if len(d.partitions) < 2:
        return {}
    return {
        p.symbol: "on " + _PARTITION_BACKGROUNDS[i % len(_PARTITION_BACKGROUNDS)]
        for i, p in enumerate(d.partitions)
    }


def map_key(d: Domain) -> tuple[KeyEntry, ...]:
    """Every symbol on this map's grid (legend order), then every partition in its
    regions, each with its dynamics, drawn as a swatch of its background (partition
    symbols live in the ``regions:`` grid and may repeat grid symbols)."""
    used = set("".join(d.grid))
    out = [
        KeyEntry(s.symbol, _symbol_text(s, d), _symbol_style(s, d))
        for s in d.legend
        if s.symbol in used
    ]
    backgrounds = partition_styles(d)
    if backgrounds and d.regions is not None:
        walls = {s.symbol for s in d.legend if s.kind == "wall"}
        in_use = {
            rc
            for g, reg in zip(d.grid, d.regions, strict=True)
            for gc, rc in zip(g, reg, strict=True)
            if gc not in walls
        }
        for p in d.partitions:
            if p.symbol in in_use:
                failure = d.failure if p.failure is None else p.failure
                moves = f", NSEW->{p.moves}" if p.moves != "NSEW" else ""
                text = f"region {p.name}: failure {failure:g}{moves}"
                out.append(KeyEntry(p.symbol, text, backgrounds[p.symbol], swatch=True))
    return tuple(out)


# ----------------------------------------------------------------------------- agents


def assign_glyphs(kinds: Mapping[str, str], reserved: Iterable[str]) -> dict[str, str]:
    """One glyph per agent, never a symbol of the map (``reserved``) nor another agent's:
    a letter of its name (upper case first for an observer or an agent with both parts,
    lower case first for a mentor), else a digit or a sign."""
    used = set(reserved)
    out = {}
    for name, kind in kinds.items():
        letters = [ch for ch in name if ch.isalpha()]
        first = str.lower if kind == "mentor" else str.upper
        other = str.upper if kind == "mentor" else str.lower
        candidates = [f(ch) for ch in letters for f in (first, other)] + list(_GLYPH_POOL)
        glyph = next((c for c in candidates if c not in used), "?")
        used.add(glyph)
        out[name] = glyph
    return out


@dataclass(slots=True)
class AgentView:
    """What the watcher knows of one agent in the current run."""

    name: str
    kind: str
    role: str
    glyph: str
    colour: str
    rewards: FloatArray | None = None  # R of the agent's role, by its state
    state: int | None = None
    active: bool = True
    game_sum: float | None = None  # Σr of this game, None if some step was missed
    counted_t: int | None = None  # the last step whose state is in game_sum
    moving: bool = True  # it was active at counted_t (so the next state is an entry)
    run_return: float = 0.0  # Σ of GameEnd.returns over this run's games seen
    paid: float = 0.0  # accepted side payments made (Transfer events)
    received: float = 0.0
    alive: bool | None = None  # its liveliness token: None = not seen

    @property
    def style(self) -> str:
        return f"bold black on {self.colour}"

    def reward(self, s: int) -> float | None:
        if self.rewards is None or not 0 <= s < self.rewards.shape[0]:
            return None
        return float(self.rewards[s])


# ------------------------------------------------------------------------------ events


def _cell(d: Domain | None, role: str, s_or_cell: int, *, is_cell: bool) -> str:
    """``(row, col)`` of a cell (or of a state of ``role``), ``#k`` if no map says."""
    if d is not None:
        try:
            r, c = d.cells[s_or_cell] if is_cell else d.cell_of(role, s_or_cell)
            return f"({int(r)},{int(c)})"
        except (IndexError, KeyError, ValueError):
            pass
    return f"#{s_or_cell}" if is_cell else f"s={s_or_cell}"


def _printable(text: str) -> str:
    """``text`` with every non-printable character escaped (``\\n``, ``\\x1b``): an agent's
    words never start a line of their own or move a terminal's cursor."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def format_event(msg: WorldEvent, d: Domain | None = None) -> str:
    """One log line, ``g0   offer     observer -> mentor at (0,5) for 2.29 [id]``:
    the game (from 0), what happened, its terms, the contract id last."""
    e = msg.event

    def line(what: str, text: str, cid: str = "") -> str:
        tail = f" [{cid}]" if cid else ""
        return _printable(f"g{msg.game:<3} {what:<9} {text}{tail}")

    if isinstance(e, Offer | Contract):
        where = _cell(d, "", e.cell, is_cell=True)
        terms = f"{e.observer} -> {e.mentor} at {where} for {e.price:.2f}"
        return line("offer" if isinstance(e, Offer) else "contract", terms, e.contract_id)
    if isinstance(e, Answer):
        verdict = "accepted" if e.accepted else f"rejected ({e.reason})"
        return line("answer", verdict, e.contract_id)
    if isinstance(e, Attestation):
        return line("attested", f"the mentor passed the cell at step {e.t}", e.contract_id)
    if isinstance(e, Transfer):
        return line("transfer", f"{e.payer} -> {e.payee}  {e.amount:.2f}", e.contract_id)
    if isinstance(e, TransferReceipt):
        return line("refused", f"transfer of {e.payer}: {e.reason}", e.contract_id)
    if isinstance(e, Settled):
        text = f"{e.outcome.upper()}  paid {e.paid:.2f}"
        return line("settled", text, e.contract.contract_id)
    assert isinstance(e, BadMessage)  # the last member of the Event union
    return line("dropped", f"{e.what} of {e.agent}: {e.reason}"[:200])


# ------------------------------------------------------------------------------- state


@dataclass
class WatchState:
    """Everything a frame or a plain line shows, from the world's monitor messages only.

    Messages arrive on three keys (one callback thread per subscriber), so their order
    across keys is not guaranteed: positions follow a (game, t) clock and a stale one is
    ignored; each game's returns are counted once; messages of another run than the
    current ``RunStart``'s are ignored. ``every`` > 0 adds a line of positions every
    that many steps (the plain mode's ``--every``).
    """

    run: str  # the key run id (``--run``)
    every: int = 0
    max_log: int = MAX_LOG
    world: str = "unseen"  # unseen | up | gone
    _said_farewell: bool = False  # the "world gone" line is out (farewell)
    start: RunStart | None = None
    domain: Domain | None = None
    map_error: str = ""
    agents: dict[str, AgentView] = field(default_factory=dict)
    shared_glyph: str = "&"
    run_id: str = ""  # the run the latest messages belong to
    game: int | None = None
    t: int | None = None
    game_over: bool = False
    games_seen: int = 0  # GameEnds of this run
    contracts: dict[int, set[int]] = field(default_factory=dict)  # game -> contract cells
    log: deque[str] = field(init=False)
    present: dict[str, bool] = field(default_factory=dict)  # agents' tokens by name
    bad: int = 0  # undecodable samples and unusable maps (dropped and counted)
    _clock: tuple[int, int] = (-1, -1)
    _ended: set[int] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.log = deque(maxlen=self.max_log)

    @property
    def ended(self) -> bool:
        """The world's token was seen and is gone: the run is over (or the world died)."""
        return self.world == "gone"

    @property
    def mid_run(self) -> bool:
        """Messages of a run arrived, but not its RunStart: no map to draw yet."""
        return self.start is None and bool(self.run_id)

    # -- inputs ------------------------------------------------------------------------

    def apply(self, msg: Message) -> list[str]:
        """Take one decoded monitor message into account; the log lines it adds."""
        if isinstance(msg, RunStart):
            return self._note(self._run_start(msg))
        if not isinstance(msg, GameStart | StepRequest | GameEnd | WorldEvent):
            return []
        if self.start is not None and msg.run_id != self.start.run_id:
            return []  # a late message of the previous (condition, seed)
        self.run_id = msg.run_id
        if isinstance(msg, GameStart):
            lines = self._positions(msg.game, -1, msg.states, set(msg.states))
        elif isinstance(msg, StepRequest):
            lines = self._positions(msg.game, msg.t, msg.states, set(msg.active))
        elif isinstance(msg, GameEnd):
            lines = self._game_end(msg)
        else:
            lines = self._event(msg)
        return self._note(lines)

    def apply_liveliness(self, role: str, name: str, alive: bool) -> list[str]:
        """A liveliness token appeared (``alive``) or went; the log lines it adds."""
        if role == "world":
            if alive and self.world != "up":
                self.world = "up"
                return self._note([f"world up: run {self.run}"])
            if not alive and self.world == "up":
                self.world = "gone"  # its line comes from farewell(), after what was sent
            return []
        self.present[name] = alive
        agent = self.agents.get(name)
        if agent is not None:
            agent.alive = alive
        return []

    def farewell(self) -> list[str]:
        """The line that says the world is gone, once it is: said after the messages it
        sent before its token went, which may arrive after the token's end (another
        subscriber: a run's last settlement came after "world gone" under load)."""
        if self.world != "gone" or self._said_farewell:
            return []
        self._said_farewell = True
        return self._note(
            [f"world gone: the world of run {self.run} left (the run is over or it stopped)"]
        )

    def note_bad(self, key: str, err: ProtocolError) -> list[str]:
        """A sample that did not decode: counted and dropped; the first few are logged
        (a flood of garbage must not flood the log)."""
        self.bad += 1
        if self.bad > MAX_BAD_LOGGED:
            return []
        more = "; further ones are only counted" if self.bad == MAX_BAD_LOGGED else ""
        return self._note([f"dropped a bad message on {key}: {err}"[:300] + more])

    # -- internals -----------------------------------------------------------------------

    def _note(self, lines: list[str]) -> list[str]:
        self.log.extend(lines)
        return lines

    def _run_start(self, msg: RunStart) -> list[str]:
        self.start, self.run_id = msg, msg.run_id
        self.game, self.t, self.game_over, self.games_seen = None, None, False, 0
        self._clock, self._ended, self.contracts = (-1, -1), set(), {}
        try:
            self.domain, self.map_error = parse_map(msg.map_text, source="RunStart.map_text"), ""
        except MapError as err:
            self.domain, self.map_error = None, str(err)
            self.bad += 1
        symbols = {s.symbol for s in self.domain.legend} if self.domain else set()
        glyphs = assign_glyphs({a: str(k) for a, k in msg.agents.items()}, symbols)
        self.agents = {}
        for i, (name, kind) in enumerate(msg.agents.items()):
            role = msg.roles.get(name, "")
            self.agents[name] = AgentView(
                name, str(kind), role, glyphs[name], _AGENT_COLOURS[i % len(_AGENT_COLOURS)],
                rewards=self._rewards(role), alive=self.present.get(name),
            )  # fmt: skip
        taken = symbols | set(glyphs.values())
        self.shared_glyph = next((c for c in _SHARED_POOL if c not in taken), "?")
        size = "x".join(map(str, self.domain.shape)) if self.domain else "?"
        return [
            f"== run {msg.run_id}: experiment {msg.experiment}, condition {msg.condition}, "
            f"seed {msg.seed}; domain {msg.domain} {size}; {_games(msg.n_games)}"
        ]

    def _rewards(self, role: str) -> FloatArray | None:
        if self.domain is None:
            return None
        try:
            return self.domain.mdp(role).R
        except KeyError:  # a role the map does not have: positions only
            return None

    def where(self, a: AgentView) -> str:
        """An agent's cell as ``(row, col)``, ``-`` before its first state."""
        if a.state is None:
            return "-"
        return _cell(self.domain, a.role, a.state, is_cell=False)

    def cell_index(self, a: AgentView) -> int | None:
        if a.state is None or self.domain is None:
            return None
        try:
            return self.domain.project(a.role, a.state)
        except (KeyError, ValueError):
            return None

    def _positions(
        self, game: int, t: int, states: Mapping[str, int], active: set[str]
    ) -> list[str]:
        if (game, t) < self._clock:
            return []  # a late sample of an earlier step
        self._clock = (game, t)
        lines = []
        if game != self.game:
            self.contracts = {g: c for g, c in self.contracts.items() if g >= game}
            for a in self.agents.values():
                a.game_sum, a.counted_t = None, None
        self.game, self.t, self.game_over = game, max(t, 0), False
        for name, s in states.items():
            if (view := self.agents.get(name)) is not None:
                self._count(view, t, int(s), name in active)
        if t < 0:
            where = "  ".join(f"{a.name} {self.where(a)}" for a in self.agents.values())
            lines.append(f"g{game:<3} {'start':<9} {where}".rstrip())
        elif self.every and t > 0 and t % self.every == 0:
            lines.append(self.step_line())
        return lines

    def _count(self, a: AgentView, t: int, s: int, active: bool) -> None:
        """Σr: the start state's reward at GameStart (t = -1 here), then the reward of
        each state entered by a move (a state one step after one where it was active)."""
        a.state = s
        if t < 0:
            a.game_sum, a.counted_t, a.moving = a.reward(s), 0, True
            return
        if a.counted_t is None or a.game_sum is None:
            a.active = active
            return  # attached mid-game: this game's sum is unknown
        if t == a.counted_t + 1 and a.moving:
            r = a.reward(s)
            a.game_sum = None if r is None else a.game_sum + r
        elif t != a.counted_t and t != a.counted_t + 1:
            a.game_sum = None  # a step was missed
        a.counted_t, a.moving, a.active = t, active, active

    def step_line(self) -> str:
        """``g0   t=10      observer (2,1) sum -0.40  mentor (3,2) sum -0.40`` (ASCII: plain
        mode output may go to any file)."""
        parts = [f"{a.name} {self.where(a)} sum {_sum(a)}" for a in self.agents.values()]
        return f"g{self.game:<3} {f't={self.t}':<9} " + "  ".join(parts)

    def _game_end(self, msg: GameEnd) -> list[str]:
        first = msg.game not in self._ended
        if first:
            self._ended.add(msg.game)
            self.games_seen += 1
        for name, r in msg.returns.items():
            if (view := self.agents.get(name)) is not None and first:
                view.run_return += float(r)
        if (msg.game, _AFTER_GAME) < self._clock:
            return []
        self._clock = (msg.game, _AFTER_GAME)
        self.game, self.game_over = msg.game, True
        self.t = max((len(h) - 1 for h in msg.histories.values()), default=self.t or 0)
        for name, h in msg.histories.items():
            a = self.agents.get(name)
            if a is None or not h:
                continue
            a.state, a.active = int(h[-1]), False
            rewards = [a.reward(int(s)) for s in h]
            a.game_sum = None if None in rewards else sum(r for r in rewards if r is not None)
        if not first:
            return []
        parts = []
        for name, r in msg.returns.items():
            a = self.agents.get(name)
            more = f" at {self.where(a)}" if a is not None else ""
            parts.append(f"{name} {_money(float(r))}{more}")
        return [f"g{msg.game:<3} {'end':<9} {self.t} steps  " + "  ".join(parts)]

    def _event(self, msg: WorldEvent) -> list[str]:
        e = msg.event
        if isinstance(e, Transfer):
            payer, payee = self.agents.get(e.payer), self.agents.get(e.payee)
            if payer is not None:
                payer.paid += e.amount
            if payee is not None:
                payee.received += e.amount
        elif isinstance(e, Contract) and msg.game >= (self.game or 0):
            self.contracts.setdefault(msg.game, set()).add(e.cell)
        return [format_event(msg, self.domain)]


def _games(n: int) -> str:
    """``3 games (0-2)``: games are numbered from 0, as on the wire and in every file."""
    if n == 1:
        return "1 game (0)"
    return f"{n} games (0-{n - 1})" if n else "0 games"


def _sum(a: AgentView) -> str:
    return "?" if a.game_sum is None else _money(a.game_sum)


# ---------------------------------------------------------------------------- plain


def _pack(items: Sequence[str], width: int, indent: str) -> list[str]:
    """``items`` two spaces apart, as many to a line of ``width`` as fit."""
    lines: list[str] = []
    for item in items:
        if lines and len(lines[-1]) + 2 + len(item) <= width:
            lines[-1] += "  " + item
        else:
            lines.append(indent + item)
    return lines


def run_lines(state: WatchState, width: int = 80) -> list[str]:
    """The plain mode's picture of a run, printed once after its banner: the map as
    sent (its regions beside it), its key, and every agent with its glyph, kind and
    role, in lines of at most ``width`` where the map allows."""
    d = state.domain
    if d is None:
        return [f"   (the map does not parse: {state.map_error})"] if state.map_error else []
    regions = d.regions if d.regions is not None and len(d.partitions) > 1 else None
    out = [f"   {row}" + (f"   {regions[i]}" if regions else "") for i, row in enumerate(d.grid)]
    key = [f"{k.symbol} {k.text}" for k in map_key(d)]
    agents = [f"{a.glyph} {a.name} ({a.kind}, role {a.role})" for a in state.agents.values()]
    return [*out, *_pack(key, width, "   "), *_pack(agents, width, "   agents: ")]


def plain_lines(state: WatchState, msg: Message) -> list[str]:
    """What the plain mode prints for one message: its log lines, and a run's picture
    after the run's banner."""
    lines = state.apply(msg)
    if isinstance(msg, RunStart):
        lines += run_lines(state)
    return lines


# ------------------------------------------------------------------------------ frame


def _header(state: WatchState, paused: bool, keys_hint: bool) -> list[Text]:
    """The run (from its RunStart: drawn once, not per game), where it stands now, and
    what the watcher waits for, if it waits."""
    s = state.start
    top = Text(no_wrap=True, overflow="ellipsis")
    top.append("ail watch ", style="bold")
    if s is None:
        top.append(f"run {state.run}")
    else:
        size = "x".join(map(str, state.domain.shape)) if state.domain else "?"
        top.append(s.run_id, style="bold")
        top.append(f" · {s.domain} {size} · {_games(s.n_games)}")
    parts: list[tuple[str, str]] = []  # (text, style), joined by " · "
    note = ""
    if state.world == "unseen" and not state.run_id:
        parts.append(("waiting for the world", ""))
        note = f"(its liveliness token {keys.alive(state.run, 'world', 'world')})"
    elif s is None:
        parts.append(("world up", ""))
        note = (
            "attached mid-run: the map comes with the next RunStart (the world sends one "
            "per condition and seed)"
            if state.mid_run
            else "waiting for the run to start"
        )
    if state.game is not None:
        parts.append((f"game {state.game} · step {state.t}", ""))
        if state.game_over:
            parts.append(("game over", ""))
    elif s is not None:
        parts.append(("starting", ""))
    if state.ended:
        parts.append(("world gone", "bold red"))
    if state.bad:
        parts.append((f"{state.bad} bad messages dropped", "yellow"))
    now = Text(no_wrap=True, overflow="ellipsis")
    for i, (text, style) in enumerate(parts):
        now.append(" · " if i else "")
        now.append(text, style=style)
    if paused:
        now.append("  PAUSED (the run goes on)", style="reverse bold")
    if keys_hint:
        now.append("  space " + ("resume" if paused else "pause") + ", q quit", style="dim")
    return [top, now, *([Text(note, style="dim")] if note else [])]


def board_text(state: WatchState) -> Text | None:
    """The grid with the agents overlaid (their glyph and colour; ``shared_glyph`` for
    several on one cell), the current game's contract cells underlined (the mentor must
    pass them), partitions as backgrounds."""
    d = state.domain
    if d is None:
        return None
    styles = {s.symbol: _symbol_style(s, d) for s in d.legend}
    backgrounds = partition_styles(d)
    contract_cells = state.contracts.get(state.game, set()) if state.game is not None else set()
    on_cell: dict[int, list[AgentView]] = {}
    for a in state.agents.values():
        k = state.cell_index(a)
        if k is not None:
            on_cell.setdefault(k, []).append(a)
    text = Text(no_wrap=True, overflow="crop")
    cell_id = {(int(r), int(c)): k for k, (r, c) in enumerate(d.cells)}
    for r, row in enumerate(d.grid):
        if r:
            text.append("\n")
        for c, ch in enumerate(row):
            bg = backgrounds.get(d.regions[r][c], "") if d.regions is not None else ""
            k = cell_id.get((r, c))
            here = on_cell.get(k, []) if k is not None else []
            if len(here) == 1:
                text.append(here[0].glyph, style=here[0].style)
            elif here:
                text.append(state.shared_glyph, style="bold black on white")
            else:
                under = f" {CONTRACT_STYLE}" if k in contract_cells else ""
                text.append(ch, style=f"{styles.get(ch, '')} {bg}{under}".strip())
    return text


def _key(d: Domain, shared_glyph: str) -> tuple[list[Text], Text]:
    """The map's key (an entry per symbol or partition), and the board's own marks."""
    out = []
    for k in map_key(d):
        t = Text()
        if k.swatch:
            t.append("  ", style=k.style)
        t.append(k.symbol, style="" if k.swatch else k.style)
        t.append(f" {k.text}")
        out.append(t)
    marks = Text()
    marks.append(shared_glyph, style="bold black on white")
    marks.append(" agents sharing a cell, ")
    marks.append("underlined", style=CONTRACT_STYLE)
    marks.append(" a contract's cell")
    return out, marks


def _agents(state: WatchState) -> Table | None:
    if not state.agents:
        return None
    table = Table(box=None, pad_edge=False, padding=(0, 1), header_style="bold")
    for name in ("", "agent", "kind", "role", "at", "Σr"):
        table.add_column(name, no_wrap=True, overflow="ellipsis", max_width=14)
    table.add_column(f"return ({state.games_seen} games)", justify="right", no_wrap=True)
    table.add_column("payments", justify="right", no_wrap=True)
    table.add_column("", no_wrap=True)
    for a in state.agents.values():
        status = "gone" if a.alive is False else ("done" if not a.active else "")
        table.add_row(
            Text(a.glyph, style=a.style), a.name, a.kind, a.role, state.where(a), _sum(a),
            _money(a.run_return), _money(a.received - a.paid), status,
        )  # fmt: skip
    return table


@dataclass(frozen=True, slots=True)
class Frame:
    """One screen of the live view, fitted to the console it is rendered on: header,
    board and key (side by side when they fit), agents, then the newest log lines in
    whatever height is left (a board taller than the console is cut at the bottom)."""

    state: WatchState
    paused: bool = False
    keys_hint: bool = False

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        width, height = options.max_width, options.height or options.max_height
        parts: list[Any] = list(_header(self.state, self.paused, self.keys_hint))
        board, d = board_text(self.state), self.state.domain
        if board is not None and d is not None:
            entries, marks = _key(d, self.state.shared_glyph)
            key = Group(Columns(entries, padding=(0, 3)), marks)
            widest = max((t.cell_len for t in (*entries, marks)), default=0)
            if d.shape[1] + 3 + widest <= width:
                grid = Table.grid(padding=(0, 3))
                grid.add_column(no_wrap=True)
                grid.add_column()
                grid.add_row(board, key)
                parts.append(grid)
            else:
                parts += [board, key]
        elif self.state.map_error:
            parts.append(Text(f"the map does not parse: {self.state.map_error}", style="red"))
        agents = _agents(self.state)
        if agents is not None:
            parts += [agents, Text(COLUMN_NOTE, style="dim", no_wrap=True, overflow="ellipsis")]
        lines = console.render_lines(Group(*parts), options.update(height=None), pad=False)
        lines = lines[:height]
        for line in lines:
            yield from line
            yield Segment.line()
        room = height - len(lines) - 1
        if room > 0 and self.state.log:
            yield Text("log", style="bold underline")
            for entry in list(self.state.log)[-room:]:
                yield Text(entry, no_wrap=True, overflow="ellipsis")


# ------------------------------------------------------------------------------ shell


class Pacer:
    """At most ``fps`` draws a second, on the caller's clock (sans-I/O)."""

    def __init__(self, fps: float) -> None:
        self.interval = 1.0 / fps
        self.next = -math.inf

    def due(self, now: float) -> bool:
        return now >= self.next

    def wait(self, now: float) -> float:
        """Seconds until the next draw is due (0 if it is)."""
        return max(0.0, self.next - now)

    def drew(self, now: float) -> None:
        self.next = now + self.interval


def nothing_answers(args: argparse.Namespace, run: str, waited: float) -> str:
    """The message for a watcher that saw no world token: what it tried, what to do."""
    mode = args.mode or "peer"
    tried = [f"{mode} mode"]
    if args.connect:
        tried.append("connecting to " + ", ".join(args.connect))
    else:
        tried.append("connecting nowhere (no --connect)")
    if args.listen:
        tried.append("listening on " + ", ".join(args.listen))
    if args.config:
        tried.append(f"config {args.config}")
    tried.append("multicast scouting " + ("on" if args.multicast else "off"))
    endpoint = args.connect[0] if args.connect else "tcp/127.0.0.1:7447"
    return "\n".join(
        [
            f"ail watch: nothing answered within {waited:g} s: no world token at "
            f"{keys.alive(run, 'world', 'world')}",
            f"  tried: {', '.join(tried)}",
            "  no world listens there, or it runs under another run id. Start one with",
            f"    ail world EXPERIMENT --run {run} --listen {endpoint}",
            "  or run a whole experiment, which prints the run id and endpoint to watch:",
            "    ail run EXPERIMENT      (stderr: run <RUN> world <ENDPOINT>)",
            "  or wait longer: --wait SECONDS (0 waits for ever)",
        ]
    )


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


@dataclass(frozen=True, slots=True)
class _Key:
    """A key pressed on the terminal."""

    char: str


class _Stop:
    """What a signal handler queues to wake the main loop."""


_STOP: Final = _Stop()
_Item = _Data | _Token | _Key | _Stop


@contextlib.contextmanager
def _signals_to(q: queue.SimpleQueue[_Item]) -> Iterator[None]:
    """SIGINT / SIGTERM stop the main loop (which then closes the session and returns),
    instead of raising inside a Zenoh call; the previous handlers are restored after.
    A ``SimpleQueue``: its ``put`` is safe in a signal handler."""

    def handler(signum: int, frame: FrameType | None) -> None:
        q.put(_STOP)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def _keys_to(q: queue.SimpleQueue[_Item], stream: TextIO, enabled: bool) -> Iterator[bool]:
    """Single keys from a terminal on stdin (cbreak mode, restored after), queued by a
    thread; yields whether keys are read at all."""
    try:
        fd = stream.fileno()
        enabled = enabled and os.isatty(fd)
    except (OSError, ValueError):
        enabled = False
    if not enabled:
        yield False
        return
    saved = termios.tcgetattr(fd)
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                data = os.read(fd, 32)
                if not data:
                    return
                for ch in data.decode(errors="replace"):
                    q.put(_Key(ch))

    tty.setcbreak(fd)
    reader = threading.Thread(target=read, name="watch-keys", daemon=True)
    reader.start()
    try:
        yield True
    finally:
        stop.set()
        reader.join(1.0)
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def _decoder(expected: tuple[type[Message], ...]) -> Callable[[bytes], Message]:
    return lambda data: codec.decode(data, expected)


class _Output:
    """Where the watch goes: a ``rich.live`` view on a terminal, lines otherwise."""

    def __init__(self, out: TextIO, plain: bool, keys_hint: bool) -> None:
        self.plain = plain
        self.out = out
        self.keys_hint = keys_hint
        self.console = Console(file=out, highlight=False)
        self.live: Any = None

    def __enter__(self) -> _Output:
        if not self.plain:
            from rich.live import Live

            self.live = Live(console=self.console, auto_refresh=False, redirect_stdout=False,
                             redirect_stderr=False, vertical_overflow="crop")  # fmt: skip
            self.live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.live is not None:
            self.live.__exit__(None, None, None)

    def lines(self, lines: Sequence[str]) -> None:
        if self.plain and lines:
            self.out.write("".join(f"{line}\n" for line in lines))
            self.out.flush()

    def draw(self, state: WatchState, paused: bool) -> None:
        if self.live is not None:
            self.live.update(Frame(state, paused, self.keys_hint), refresh=True)


def watch(args: argparse.Namespace, out: TextIO, stdin: TextIO) -> int:
    """Subscribe, then apply and draw until the world goes, ``q`` or a signal; 1 if no
    world token was seen within ``--wait`` seconds. The session is closed however this
    ends (docs/ZENOH.md)."""
    import zenoh

    from protocol.zconfig import config_from_args, open_session

    run = args.run
    plain = args.plain or not out.isatty()
    state = WatchState(run, every=(args.every or 0) if plain else 0)
    pacer = Pacer(args.speed)
    q: queue.SimpleQueue[_Item] = queue.SimpleQueue()
    decoders = {
        keys.game(run): _decoder((RunStart, GameStart, GameEnd)),
        keys.states(run): _decoder((StepRequest,)),
        keys.events(run): _decoder((WorldEvent,)),
    }

    def on_sample(sample: zenoh.Sample) -> None:
        q.put(_Data(str(sample.key_expr), sample.payload.to_bytes()))

    def on_alive(sample: zenoh.Sample) -> None:
        q.put(_Token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    paused = False

    def take(item: _Item, output: _Output) -> bool:
        """Apply one queued item; True if the frame changes."""
        nonlocal paused
        if isinstance(item, _Key):
            if item.char == " ":
                paused = not paused
                return True
            if item.char in "qQ":
                q.put(_STOP)
            return False
        try:
            if isinstance(item, _Data):
                decode = decoders.get(item.key)
                if decode is None:
                    return False
                msg = decode(item.payload)
                output.lines(plain_lines(state, msg) if plain else state.apply(msg))
                return True
            if isinstance(item, _Token):
                _run, role, name = keys.parse_alive(item.key)
                output.lines(state.apply_liveliness(role, name, item.alive))
                return True
        except ProtocolError as err:
            output.lines(state.note_bad(item.key if isinstance(item, _Data | _Token) else "", err))
            return True
        return False

    with (
        _signals_to(q),
        open_session(config_from_args(args)) as session,
        _keys_to(q, stdin, enabled=not plain) as reading_keys,
        _Output(out, plain, reading_keys) as output,
    ):
        entities: list[Any] = [session.declare_subscriber(k, on_sample) for k in decoders]
        # declared last: seeing the world's token then means it routes our subscribers
        entities.append(
            session.liveliness().declare_subscriber(keys.alive_all(run), on_alive, history=True)
        )
        t0 = time.monotonic()
        size = output.console.size
        try:
            dirty, stop, drawn_paused, forced = True, False, False, False
            while not stop:
                now = time.monotonic()
                try:
                    item = q.get(timeout=pacer.wait(now) if dirty and not paused else 0.25)
                    while not (stop := isinstance(item, _Stop)):  # and what is queued
                        dirty |= take(item, output)
                        item = q.get_nowait()
                except queue.Empty:
                    pass
                if stop:
                    break
                if state.ended:  # the world is gone: what was sent is in; last frame
                    with contextlib.suppress(queue.Empty):
                        while True:
                            take(q.get(timeout=0.1), output)
                    output.lines(state.farewell())
                    output.draw(state, paused=False)
                    return 0
                if state.world == "unseen" and args.wait and time.monotonic() - t0 > args.wait:
                    output.draw(state, paused)
                    raise _NothingAnswers(nothing_answers(args, run, args.wait))
                if output.console.size != size:
                    size, forced = output.console.size, True
                now = time.monotonic()
                # paused: the frame stays as it was, except to say so, or for a resize
                want = (dirty and not paused) or paused != drawn_paused or forced
                if want and not plain and pacer.due(now):
                    output.draw(state, paused)
                    pacer.drew(now)
                    dirty, drawn_paused, forced = False, paused, False
            return 0  # stopped by a signal or q: a normal way to leave a monitor
        finally:
            for e in reversed(entities):
                with contextlib.suppress(Exception):  # the session closes them anyway
                    e.undeclare()


class _NothingAnswers(Exception):  # noqa: N818 (a way out of the loop, not an error of ours)
    """No world token within ``--wait``: the message to print."""


def _number(low: float, high: float, what: str, *, zero: bool = False) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and (low < value <= high or (zero and value == 0))):
            zero_ok = " or 0" if zero else ""
            raise argparse.ArgumentTypeError(
                f"expected {what} in ({low:g}, {high:g}]{zero_ok}, got {text!r}"
            )
        return value

    parse.__name__ = what
    return parse


def _run_arg(text: str) -> str:
    try:
        return keys.check_name("--run", text)
    except InvalidValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_watch_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``ail watch --run RUN --connect ENDPOINT [...]`` to the ``ail`` subcommands."""
    from ail.cli import positive_int  # (ail.cli calls this)
    from protocol.zconfig import add_zenoh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "watch",
        help="attach to a running world and show it live",
        description=(
            "Attach to a running world over Zenoh (read-only) and show the board (the "
            "world's own map), every agent, the game and step, running returns, payments "
            "and the negotiation events as they happen. On a terminal: a live view (space "
            "pauses, q quits); otherwise, or with --plain: plain lines. `ail run` prints "
            "`run <RUN> world <ENDPOINT>` on stderr; `ail world` prints "
            "`READY <RUN> <ENDPOINT>`. Exits 0 when the world's token goes."
        ),
    )
    p.add_argument(
        "--run", required=True, type=_run_arg, help="the run id the world was started with"
    )
    add_zenoh_args(p)
    p.add_argument(
        "--speed",
        type=_number(0.0, 1000.0, "frames per second"),
        default=DEFAULT_SPEED,
        metavar="FPS",
        help=f"redraw at most FPS times a second (default {DEFAULT_SPEED:g}); the world does "
        "not wait: states in between are skipped, never queued",
    )
    p.add_argument(
        "--plain",
        action="store_true",
        help="plain lines, no terminal control (the default when stdout is not a terminal)",
    )
    p.add_argument(
        "--every",
        type=positive_int,
        default=None,
        metavar="N",
        help="plain mode: also a line of every agent's cell and running sum every N steps",
    )
    p.add_argument(
        "--wait",
        type=_number(0.0, 86400.0, "seconds", zero=True),
        default=DEFAULT_WAIT,
        metavar="SECONDS",
        help=f"how long to wait for the world's token before giving up (default "
        f"{DEFAULT_WAIT:g}; 0 waits for ever)",
    )
    return p


def cmd_watch(args: argparse.Namespace) -> int:
    """``ail watch``: 0 when the world's token goes, or on q, Ctrl-C or SIGTERM; 1 if no
    world answered within ``--wait`` or no session could be opened; 2 for a bad Zenoh
    flag (one precise line)."""
    import zenoh

    try:
        return watch(args, sys.stdout, sys.stdin)
    except _NothingAnswers as err:
        print(err, file=sys.stderr)
        return 1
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
