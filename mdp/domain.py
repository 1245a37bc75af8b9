"""Gridworld domains: the map format, its parser, the Domain object, and its dynamics.

Every role (world, observer, mentor) builds its MDP from one :class:`Domain`, so the world
that samples τ and the agents that reason about it can never disagree about geometry.
The module has three parts, in this order:

1. **The map format** — :func:`parse_map` reads the text of a ``*.map`` file (specified in
   ``docs/MAPS.md``) into a :class:`Domain`; :meth:`Domain.to_text` writes it back, and
   ``parse_map(d.to_text()) == d``. A bad map raises :class:`MapError` with the 1-based
   line and column of the problem.
2. **The Domain object** — the parsed content (a frozen dataclass with value equality)
   plus the state-space API every role uses: states, starts, partitions, expertise.
3. **The dynamics builder** — vectorised construction of τ (docs/DESIGN.md §2: an action fails
   with probability ``failure`` and is replaced by one of the three other directions
   uniformly; walls and the border stay put; warps send the agent on) and of the public
   support pattern.

State numbering, for every role: ``s = aux * n_cells + cell``, where ``cell`` indexes the
non-wall, non-warp cells in row-major order and ``aux`` is the bitmask of the role's own
flags held (always 0 in domains without flags). Rewards sit on states (the paper's R(s))
and are received on *entering* a state, also when a blocked move re-enters the same cell.
"""

from __future__ import annotations

import codecs
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cached_property, lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from mdp.model import BoolArray, FloatArray, IntArray, SparseMDP, Transitions
from mdp.registry import REGISTRY

__all__ = [
    "ACTIONS",
    "DEFAULT_FAILURE",
    "DEFAULT_MAX_STEPS",
    "DEFAULT_STEP_REWARD",
    "DELTAS",
    "N_ACTIONS",
    "Domain",
    "MapError",
    "Partition",
    "Role",
    "Symbol",
    "load_domain",
    "open_grid",
    "parse_map",
]

ACTIONS: tuple[str, ...] = ("N", "S", "E", "W")
"""Action names; action ``a`` is ``ACTIONS[a]`` (and also names a physical direction)."""
N_ACTIONS = len(ACTIONS)
DELTAS: IntArray = np.array([[-1, 0], [1, 0], [0, 1], [0, -1]], dtype=np.int64)
"""(row, col) step of each physical direction N, S, E, W; row 0 is the top row."""
DELTAS.setflags(write=False)

DEFAULT_FAILURE = 0.15  # the paper: "actions fail stochastically with probability 0.15"
DEFAULT_MAX_STEPS = 150  # the paper: "each one maximum 150 steps long"
DEFAULT_STEP_REWARD = -0.04  # the paper: "white squares have small negative reward"
IMPLICIT_PARTITION = "main"  # the one partition of a map that declares none
MAX_FLAGS = 8  # flags per role; the state space grows as 2**flags
MAX_STATES = 100_000  # cells, and cells × 2**flags of each role: a bound on memory and time
"""A map's largest state space: the size the solvers are measured at (docs/BENCHMARKS.md:
policy iteration under 1 s); an agent's models at this size hold gigabytes (a 500×500 grid
took 7.3 GB and 84 s a game), and a map file of a few megabytes could ask for more memory
than a machine has."""
MAX_STEPS_LIMIT = 1_000_000  # a game's longest horizon (a step's number travels as int64)
MAX_ABS_REWARD = 1e9  # |R| of any cell: discounted sums, VODs and prices stay far from overflow

KINDS = ("wall", "floor", "start", "terminal", "warp", "flag")
_KEYS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    # kind: (required keys, optional keys)
    "wall": (frozenset(), frozenset()),
    "floor": (frozenset(), frozenset({"reward"})),
    "start": (frozenset({"roles"}), frozenset({"weight", "reward"})),
    "terminal": (frozenset({"reward"}), frozenset()),
    "warp": (frozenset({"to"}), frozenset()),
    "flag": (frozenset({"role"}), frozenset({"reward"})),
}
_HEADER_KEYS = ("name", "description", "failure", "max_steps", "step_reward")
_SECTIONS = ("roles", "legend", "partitions", "grid", "regions")
_GRID_SECTIONS = ("grid", "regions")  # blocks of rows of cells, where '#' is a wall
_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*\Z")
_DOMAIN_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*\Z")


# ---------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------


class MapError(ValueError):
    """A map that cannot be read: where (1-based ``line`` and ``column``) and what was wrong."""

    def __init__(self, message: str, line: int, column: int, source: str = "<string>") -> None:
        super().__init__(message)
        self.message, self.line, self.column, self.source = message, line, column, source

    def __str__(self) -> str:
        return f"{self.source}:{self.line}:{self.column}: {self.message}"


CharArray = Any  # a numpy array of one-character strings (numpy.typing has no alias for it)


class _CellProblem(Exception):  # noqa: N818 (internal signal, turned into a MapError)
    """A problem found while deriving the geometry, at grid cell (row, col); the parser
    turns it into a MapError at that cell's line and column."""

    def __init__(self, cell: tuple[int, int], message: str) -> None:
        super().__init__(message)
        self.cell, self.message = cell, message


# ---------------------------------------------------------------------------------------
# Part 2: the Domain object (content first; the parser below builds it)
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Symbol:
    """One legend entry: what a grid character means.

    ``reward`` None means "the map's step_reward" (floor, start, flag); ``roles`` are the
    roles starting here (start) or the flag's owner (flag); ``to`` are warp target symbols.
    """

    symbol: str
    kind: str
    reward: float | None = None
    roles: tuple[str, ...] = ()
    weight: float = 1.0
    to: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Partition:
    """A region with its own dynamics: ``moves[a]`` is the physical direction action ``a``
    takes there (``"NSEW"`` = as labelled), ``failure`` None = the map's failure."""

    symbol: str
    name: str
    failure: float | None = None
    moves: str = "NSEW"


@dataclass(frozen=True, slots=True)
class Role:
    """A role: the partitions whose τ it knows a priori, and the reward for holding all
    of its own flags (only for roles that have flags)."""

    name: str
    expert: frozenset[str] = frozenset()
    goal: float | None = None


@dataclass(frozen=True)
class _Layout:
    """Geometry shared by all roles, derived once from the grid (not part of equality)."""

    cell_id: IntArray  # (rows, cols): state cell index, -1 for walls and warps
    cells: IntArray  # (n, 2): (row, col) of each cell
    reward: FloatArray  # (n,)
    terminal: BoolArray  # (n,)
    partition: IntArray  # (n,): index into Domain.partitions
    land: IntArray  # (4, n): cell reached by moving in physical direction d
    moves: IntArray  # (n_partitions, 4): physical direction of action a
    failure: FloatArray  # (n_partitions,)


@dataclass(frozen=True)
class _Space:
    """One role's state space: cells × bitmasks of its own flags."""

    n_cells: int
    n_aux: int
    bit: IntArray  # (n_cells,): the flag bit set on entering the cell (0 if none)
    goal: float | None


@dataclass(frozen=True)
class Domain:
    """A gridworld domain: the parsed map content, with value equality.

    Build one with :func:`parse_map`, :func:`load_domain` or :func:`open_grid` (they
    validate); derived arrays are computed lazily and cached, and are read-only.
    """

    name: str
    description: str
    failure: float
    max_steps: int
    step_reward: float
    role_specs: tuple[Role, ...]
    legend: tuple[Symbol, ...]
    partition_specs: tuple[Partition, ...]
    grid: tuple[str, ...]
    regions: tuple[str, ...] | None = None
    _memo: dict[Any, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    # --- public content ----------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.grid), len(self.grid[0])

    @property
    def roles(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.role_specs)

    @property
    def partitions(self) -> tuple[Partition, ...]:
        """The declared partitions, or the one implicit partition ``main``."""
        return self.partition_specs or (Partition(".", IMPLICIT_PARTITION),)

    def role(self, role: str) -> Role:
        for r in self.role_specs:
            if r.name == role:
                return r
        raise KeyError(f"unknown role {role!r} in domain {self.name!r}; roles: {self.roles}")

    def expert_partitions(self, role: str) -> frozenset[str]:
        """Names of the partitions where ``role`` knows τ a priori."""
        return self.role(role).expert

    def with_failure(self, failure: float) -> Domain:
        """The same map with another default failure probability (partitions that
        declare their own ``failure`` keep it)."""
        _check_probability(failure, "failure")
        return replace(self, failure=float(failure))

    # --- cells and states ----------------------------------------------------------------

    @property
    def n_cells(self) -> int:
        return int(self._layout.cells.shape[0])

    @property
    def cells(self) -> IntArray:
        """(row, col) of every cell index, shape (n_cells, 2)."""
        return self._layout.cells

    def cell_index(self, cell: tuple[int, int]) -> int:
        """The cell index of (row, col); walls, warps and outside cells are rejected."""
        r, c = cell
        rows, cols = self.shape
        if not (0 <= r < rows and 0 <= c < cols):
            raise ValueError(f"cell {cell} is outside the {rows}×{cols} grid of {self.name!r}")
        i = int(self._layout.cell_id[r, c])
        if i < 0:
            raise ValueError(
                f"cell {cell} of {self.name!r} is a {self._kind_at(r, c)}, not a state"
            )
        return i

    def n_states(self, role: str) -> int:
        space = self._space(role)
        return space.n_cells * space.n_aux

    def n_aux(self, role: str) -> int:
        """Number of auxiliary values (2**flags) of the role's states."""
        return self._space(role).n_aux

    def state_of(self, role: str, cell: tuple[int, int], aux: int = 0) -> int:
        space = self._space(role)
        if not 0 <= aux < space.n_aux:
            raise ValueError(f"aux must be in [0, {space.n_aux}) for role {role!r}, got {aux}")
        return aux * space.n_cells + self.cell_index(cell)

    def _check_state(self, role: str, s: int) -> _Space:
        space = self._space(role)
        if not 0 <= s < space.n_cells * space.n_aux:
            raise ValueError(
                f"state must be in [0, {space.n_cells * space.n_aux}) for role {role!r}, got {s}"
            )
        return space

    def project(self, role: str, s: int) -> int:
        """The cell index of state ``s`` (what another agent observes of it)."""
        return int(s) % self._check_state(role, s).n_cells

    def aux_of(self, role: str, s: int) -> int:
        return int(s) // self._check_state(role, s).n_cells

    def cell_of(self, role: str, s: int) -> tuple[int, int]:
        r, c = self._layout.cells[self.project(role, s)]
        return int(r), int(c)

    def lift(self, role: str, s: int, next_cell: int) -> int:
        """The role's state after moving from ``s`` to cell index ``next_cell``: the aux
        update is deterministic (entering an own flag cell sets its bit), so a mentor's
        observed cell path maps into the observer's own state space."""
        space = self._check_state(role, s)
        if not 0 <= next_cell < space.n_cells:
            raise ValueError(f"next_cell must be in [0, {space.n_cells}), got {next_cell}")
        aux = (int(s) // space.n_cells) | int(space.bit[next_cell])
        return aux * space.n_cells + int(next_cell)

    def partition_of(self, role: str, s: int) -> str:
        return self.partitions[int(self._layout.partition[self.project(role, s)])].name

    # --- models ------------------------------------------------------------------------

    def mdp(self, role: str) -> SparseMDP:
        """The true MDP ⟨S, A, R, τ⟩ of ``role`` (roles without flags share one object)."""
        key = ("mdp", role if self._space(role).n_aux > 1 else None)
        if key not in self._memo:
            self._memo[key] = _build_mdp(self._layout, self._space(role))
        mdp: SparseMDP = self._memo[key]
        return mdp

    def support(self, role: str) -> Transitions:
        """Candidate successors of every (s, a) from public geometry alone: for each of
        the four directions where a move would land (wall/border → stay, warp → its
        destination), plus staying. A 0/1 pattern, ≤ 5 entries a row, empty rows for
        terminals; it contains the support of τ for any failure and any partition moves."""
        key = ("support", role if self._space(role).n_aux > 1 else None)
        if key not in self._memo:
            self._memo[key] = _build_support(self._layout, self._space(role))
        support: Transitions = self._memo[key]
        return support

    def starts(self, role: str) -> tuple[IntArray, FloatArray]:
        """Start states of ``role`` and their probabilities (normalised start weights)."""
        key = ("starts", role)
        if key not in self._memo:
            space = self._space(role)
            states, probs = [], []
            for sym in self.legend:
                if sym.kind == "start" and role in sym.roles:
                    ids = self._layout.cell_id[self._chars == sym.symbol]
                    states += (space.bit[ids] * space.n_cells + ids).tolist()
                    probs += [sym.weight] * ids.size
            order = np.argsort(states, kind="stable")
            st = np.asarray(states, dtype=np.int64)[order]
            pr = np.asarray(probs, dtype=np.float64)[order]
            pr = pr / pr.sum() if pr.size else pr
            self._memo[key] = (_frozen(st), _frozen(pr))
        starts: tuple[IntArray, FloatArray] = self._memo[key]
        return starts

    def known_rows(self, role: str) -> BoolArray:
        """Which rows ``a*S + s`` of T the role knows a priori: the states of its expert
        partitions (all four actions), shape (A*S,)."""
        key = ("known", role)
        if key not in self._memo:
            names = [p.name for p in self.partitions]
            expert = np.array([n in self.expert_partitions(role) for n in names], dtype=bool)
            per_cell = expert[self._layout.partition]
            self._memo[key] = _frozen(np.tile(per_cell, self._space(role).n_aux * N_ACTIONS))
        known: BoolArray = self._memo[key]
        return known

    def to_text(self) -> str:
        """The map as ``*.map`` text; ``parse_map(d.to_text()) == d``."""
        return _render(self)

    # --- derived structures ------------------------------------------------------------

    def __getstate__(self) -> dict[str, Any]:
        """Pickle the map content only; derived arrays are rebuilt on demand."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.compare}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "_memo", {})

    @cached_property
    def _chars(self) -> CharArray:
        return np.array([list(row) for row in self.grid], dtype="<U1")

    def _kind_at(self, r: int, c: int) -> str:
        return self._symbols[self.grid[r][c]].kind

    @cached_property
    def _symbols(self) -> dict[str, Symbol]:
        return {s.symbol: s for s in self.legend}

    @cached_property
    def _partition_grid(self) -> IntArray:
        """(rows, cols) partition index of every cell (-1 where a wall sits)."""
        rows, cols = self.shape
        if self.regions is None:
            return np.zeros((rows, cols), dtype=np.int64)
        index = {p.symbol: i for i, p in enumerate(self.partitions)}
        return np.array([[index.get(ch, -1) for ch in row] for row in self.regions], np.int64)

    @cached_property
    def _layout(self) -> _Layout:
        return _build_layout(self)

    def _space(self, role: str) -> _Space:
        key = ("space", role)
        if key not in self._memo:
            spec = self.role(role)
            n = self.n_cells
            bit = np.zeros(n, dtype=np.int64)
            flags = [s.symbol for s in self.legend if s.kind == "flag" and s.roles == (role,)]
            if flags:
                # one bit per flag cell of this role, numbered in row-major order
                mask = np.isin(self._chars, flags)
                ids = self._layout.cell_id[mask]
                bit[ids] = 1 << np.arange(ids.size, dtype=np.int64)
            self._memo[key] = _Space(n, 1 << int(np.count_nonzero(bit)), _frozen(bit), spec.goal)
        space: _Space = self._memo[key]
        return space


def _frozen(a: Any) -> Any:
    a.setflags(write=False)
    return a


def _check_probability(x: float, what: str) -> None:
    if not (isinstance(x, int | float) and 0.0 <= float(x) <= 1.0):
        raise ValueError(f"{what} must be a probability in [0, 1], got {x!r}")


# ---------------------------------------------------------------------------------------
# Part 3: the dynamics builder
# ---------------------------------------------------------------------------------------

_WALL, _TERMINAL, _WARP = (KINDS.index(k) for k in ("wall", "terminal", "warp"))


def _build_layout(d: Domain) -> _Layout:
    """Cells, rewards, partitions and the landing cell of every (cell, direction).

    Raises _CellProblem for warps whose destination cannot be resolved.
    """
    rows, cols = d.shape
    chars = d._chars
    symbols = d._symbols
    kind_code = {s.symbol: KINDS.index(s.kind) for s in d.legend}
    uniq, inverse = np.unique(chars, return_inverse=True)
    kind = np.array([kind_code[str(u)] for u in uniq], dtype=np.int64)[inverse].reshape(rows, cols)
    reward_of = {
        s.symbol: (d.step_reward if s.reward is None else s.reward)
        for s in d.legend
        if s.kind not in ("wall", "warp")
    }

    is_cell = (kind != _WALL) & (kind != _WARP)
    cell_id = np.full((rows, cols), -1, dtype=np.int64)
    n = int(np.count_nonzero(is_cell))
    cell_id[is_cell] = np.arange(n, dtype=np.int64)
    cr, cc = np.nonzero(is_cell)
    cells = np.stack([cr, cc], axis=1).astype(np.int64)
    sym_reward = np.array([reward_of.get(str(u), 0.0) for u in uniq], dtype=np.float64)
    reward = sym_reward[inverse].reshape(rows, cols)[is_cell]
    terminal = kind[is_cell] == _TERMINAL
    part_grid = d._partition_grid
    partition = part_grid[is_cell]

    # Warps: each warp cell's destination cell index.
    warp_dest = np.full((rows, cols), -1, dtype=np.int64)
    for wr, wc in zip(*np.nonzero(kind == _WARP), strict=True):
        warp = symbols[chars[wr, wc]]
        candidates = np.flatnonzero(np.isin(chars[is_cell], warp.to))
        if candidates.size > 1:
            candidates = candidates[partition[candidates] == part_grid[wr, wc]]
        if candidates.size != 1:
            part = d.partitions[int(part_grid[wr, wc])].name
            raise _CellProblem(
                (int(wr), int(wc)),
                f"warp {warp.symbol!r} here needs exactly one destination among the cells "
                f"marked {','.join(warp.to)} (or exactly one of them in its own partition "
                f"{part!r}), found {candidates.size}",
            )
        warp_dest[wr, wc] = candidates[0]

    # Landing cell of each physical direction: border or wall → stay, warp → destination.
    land = np.empty((N_ACTIONS, n), dtype=np.int64)
    own = np.arange(n, dtype=np.int64)
    for dir_, (dr, dc) in enumerate(DELTAS):
        nr, nc = cr + dr, cc + dc
        inside = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
        nr, nc = np.clip(nr, 0, rows - 1), np.clip(nc, 0, cols - 1)
        k = kind[nr, nc]
        target = np.where(k == _WARP, warp_dest[nr, nc], cell_id[nr, nc])
        land[dir_] = np.where(inside & (k != _WALL), target, own)

    moves = np.array([[ACTIONS.index(m) for m in p.moves] for p in d.partitions], np.int64)
    failure = np.array(
        [d.failure if p.failure is None else p.failure for p in d.partitions], np.float64
    )
    return _Layout(
        *(_frozen(a) for a in (cell_id, cells, reward, terminal, partition, land, moves, failure))
    )


def _successor_states(layout: _Layout, space: _Space) -> tuple[IntArray, BoolArray, FloatArray]:
    """For every state s (columns) and physical direction d (rows): the successor state;
    plus the terminal flags and rewards of all states."""
    n, m = space.n_cells, space.n_aux
    aux = np.repeat(np.arange(m, dtype=np.int64), n)  # (S,)
    cell = np.tile(np.arange(n, dtype=np.int64), m)  # (S,)
    dest_cell = layout.land[:, cell]  # (4, S)
    dest = (aux[None, :] | space.bit[dest_cell]) * n + dest_cell
    terminal = layout.terminal[cell].copy()
    reward = layout.reward[cell].copy()
    if m > 1:  # holding every own flag ends the game with the role's goal reward
        full = aux == m - 1
        terminal |= full
        reward[full] = space.goal
    return dest, terminal, reward


def _build_mdp(layout: _Layout, space: _Space) -> SparseMDP:
    """τ per docs/DESIGN.md §2: in partition p, action a intends direction moves[p][a] with
    probability 1 − f_p and each of the three other directions with f_p / 3."""
    dest, terminal, reward = _successor_states(layout, space)
    S = int(dest.shape[1])
    cell = np.tile(np.arange(space.n_cells, dtype=np.int64), space.n_aux)
    part = layout.partition[cell]  # (S,)
    f = layout.failure[part]  # (S,)
    intended = layout.moves[part].T  # (A, S)
    dirs = np.arange(N_ACTIONS, dtype=np.int64)[None, :, None]  # (1, 4, 1)
    prob = np.where(dirs == intended[:, None, :], 1.0 - f, f / 3.0)  # (A, 4, S)
    rows = np.arange(N_ACTIONS, dtype=np.int64)[:, None, None] * S + np.arange(S)
    rows = np.broadcast_to(rows, prob.shape)
    cols = np.broadcast_to(dest[None, :, :], prob.shape)
    keep = (prob > 0) & ~terminal[None, None, :]
    T = sp.csr_array((prob[keep], (rows[keep], cols[keep])), shape=(N_ACTIONS * S, S))
    T.sum_duplicates()
    return SparseMDP(_freeze_csr(T), _frozen(reward), _frozen(terminal))


def _build_support(layout: _Layout, space: _Space) -> Transitions:
    dest, terminal, _ = _successor_states(layout, space)
    S = int(dest.shape[1])
    cand = np.vstack([dest, np.arange(S, dtype=np.int64)[None, :]])  # (5, S): moves + stay
    live = ~terminal
    src = np.broadcast_to(np.arange(S, dtype=np.int64), cand.shape)[:, live]
    one = sp.csr_array((np.ones(src.size), (src.ravel(), cand[:, live].ravel())), shape=(S, S))
    one.sum_duplicates()
    one.data[:] = 1.0
    return _freeze_csr(sp.csr_array(sp.vstack([one] * N_ACTIONS, format="csr")))


def _freeze_csr(T: Transitions) -> Transitions:
    T.sort_indices()
    for a in (T.data, T.indices, T.indptr):
        a.setflags(write=False)
    return T


def _unreachable_start(d: Domain, role: str) -> int | None:
    """A start state of ``role`` from which no terminal can be reached, if any (graph
    search backwards from the terminals over the public support)."""
    mdp = d.mdp(role)
    S = mdp.n_states
    G = d.support(role)[:S]  # the support is the same for every action
    reverse = sp.csr_array(G.T)
    terminals = np.flatnonzero(mdp.terminal)
    hub = sp.csr_array(  # a virtual node S with an edge to every terminal
        (np.ones(terminals.size), (np.full(terminals.size, S), terminals)), shape=(S + 1, S + 1)
    )
    graph = sp.csr_array(sp.block_diag([reverse, sp.csr_array((1, 1))], format="csr")) + hub
    reach = np.zeros(S + 1, dtype=bool)
    reach[breadth_first_order(graph, S, directed=True, return_predecessors=False)] = True
    for s in d.starts(role)[0]:
        if not reach[s]:
            return int(s)
    return None


# ---------------------------------------------------------------------------------------
# Part 1: the map format — reader (text → tokens with positions) and builder
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Tok:
    text: str
    line: int
    col: int


@dataclass
class _Entry:
    """One line of a roles / legend / partitions block."""

    head: _Tok
    words: list[_Tok]
    keys: dict[str, tuple[_Tok, _Tok]]  # key -> (key token, value token)


@dataclass
class _Raw:
    header: dict[str, tuple[_Tok, _Tok]] = field(default_factory=dict)
    sections: dict[str, _Tok] = field(default_factory=dict)
    entries: dict[str, list[_Entry]] = field(default_factory=dict)
    rows: dict[str, list[_Tok]] = field(default_factory=dict)


class _Reader:
    """Splits map text into header values, entry blocks and grid blocks, keeping the
    1-based line and column of every token for error messages."""

    def __init__(self, text: str, source: str) -> None:
        self.source = source
        self.lines = text.splitlines()
        self.raw = _Raw()

    def error(self, message: str, line: int, col: int) -> MapError:
        return MapError(message, line, col, self.source)

    def at(self, tok: _Tok, message: str) -> MapError:
        return MapError(message, tok.line, tok.col, self.source)

    def read(self) -> _Raw:
        i = 0
        while i < len(self.lines):
            text, lineno = self.lines[i], i + 1
            i += 1
            if not text.strip() or text.startswith("#"):
                continue
            if text[0].isspace():
                raise self.error(
                    "indented line outside a block: expected 'key: value' or a section "
                    f"header ({', '.join(s + ':' for s in _SECTIONS)})",
                    lineno,
                    1,
                )
            m = re.match(r"([A-Za-z_][A-Za-z0-9_]*)[ \t]*:(.*)\Z", text)
            if m is None:
                raise self.error(
                    f"expected 'key: value' or a section header, got {text.strip()!r}", lineno, 1
                )
            key = _Tok(m[1], lineno, 1)
            value_text = m[2]
            vcol = m.start(2) + 1 + (len(value_text) - len(value_text.lstrip()))
            value = _Tok(value_text.strip(), lineno, vcol)
            block: list[_Tok] = []
            comments: list[int] = []  # column-1 comments among the block's lines
            while i < len(self.lines) and (
                not self.lines[i].strip() or self.lines[i][0].isspace() or self.lines[i][0] == "#"
            ):
                line = self.lines[i]
                i += 1
                if line.startswith("#"):
                    comments.append(i)
                elif line.strip():
                    stripped = line.lstrip()
                    block.append(_Tok(stripped.rstrip(), i, len(line) - len(stripped) + 1))
            inside = [n for n in comments if block and n < block[-1].line]
            if inside and key.text in _GRID_SECTIONS:  # a row flush left would vanish silently
                raise self.error(
                    f"a line beginning with '#' at column 1 inside '{key.text}:' is a comment, "
                    "and a grid has none: indent it if it is a row (a row may begin with '#', "
                    "the wall), or move the comment out of the grid",
                    inside[0],
                    1,
                )
            self._take(key, value, block)
        return self.raw

    def _take(self, key: _Tok, value: _Tok, block: list[_Tok]) -> None:
        name = key.text
        if name not in _HEADER_KEYS and name not in _SECTIONS:
            raise self.at(
                key,
                f"unknown key {name!r}; expected one of {', '.join(_HEADER_KEYS + _SECTIONS)}",
            )
        first = self.raw.header[name][0] if name in self.raw.header else self.raw.sections.get(name)
        if first is not None:
            raise self.at(key, f"duplicate key {name!r} (first given on line {first.line})")
        if name in _SECTIONS:
            if value.text:
                raise self.at(value, f"section '{name}:' takes its entries on indented lines")
            self.raw.sections[name] = key
            if name in _GRID_SECTIONS:
                self.raw.rows[name] = block
            else:
                self.raw.entries[name] = [self._entry(name, t) for t in block]
        elif name == "description":
            lines = ([value.text] if value.text else []) + [t.text for t in block]
            self.raw.header[name] = (key, _Tok("\n".join(lines), value.line, value.col))
        else:
            if block:
                raise self.at(block[0], f"unexpected indented line after '{name}:'")
            text = _strip_comment(value.text)
            if not text:
                raise self.at(value, f"missing value for {name!r}")
            self.raw.header[name] = (key, _Tok(text, value.line, value.col))

    def _entry(self, section: str, tok: _Tok) -> _Entry:
        """``SYMBOL word key=value ...`` (legend, partitions) or ``NAME key=value ...``
        (roles); a word starting with '#' begins a comment."""
        text = tok.text
        if section == "roles":
            m = re.match(r"\S+", text)
            assert m is not None
            head = _Tok(m[0], tok.line, tok.col)
            rest_at = m.end()
        else:
            head = _Tok(text[0], tok.line, tok.col)
            if len(text) > 1 and not text[1].isspace():
                raise self.at(
                    tok,
                    f"a {section} entry starts with a one-character symbol and a space, "
                    f"got {text.split()[0]!r}",
                )
            rest_at = 1
        words: list[_Tok] = []
        keys: dict[str, tuple[_Tok, _Tok]] = {}
        for m in re.finditer(r"\S+", text[rest_at:]):
            word = _Tok(m[0], tok.line, tok.col + rest_at + m.start())
            if word.text.startswith("#"):
                break
            if "=" in word.text:
                k, v = word.text.split("=", 1)
                ktok = _Tok(k, word.line, word.col)
                vtok = _Tok(v, word.line, word.col + len(k) + 1)
                if k in keys:
                    raise self.at(ktok, f"duplicate key {k!r} in this {section} entry")
                if not v:
                    raise self.at(vtok, f"missing value after '{k}='")
                keys[k] = (ktok, vtok)
            elif keys:
                raise self.at(word, f"expected key=value, got {word.text!r}")
            else:
                words.append(word)
        return _Entry(head, words, keys)


def _split(tok: _Tok) -> list[_Tok]:
    """The parts of a comma list, each with its own column."""
    parts, col = [], tok.col
    for text in tok.text.split(","):
        parts.append(_Tok(text, tok.line, col))
        col += len(text) + 1
    return parts


def _strip_comment(text: str) -> str:
    m = re.search(r"(^|\s)#", text)
    return (text[: m.start()] if m else text).strip()


class _Builder:
    """Turns the reader's tokens into a validated Domain."""

    def __init__(self, reader: _Reader, raw: _Raw) -> None:
        self.r, self.raw = reader, raw

    # --- values ------------------------------------------------------------------------

    def number(self, tok: _Tok, what: str) -> float:
        try:
            x = float(tok.text)
        except ValueError:
            x = math.nan
        if not math.isfinite(x):
            raise self.r.at(
                tok, f"bad number for {what}: expected a finite number, got {tok.text!r}"
            )
        return x

    def probability(self, tok: _Tok, what: str) -> float:
        x = self.number(tok, what)
        if not 0.0 <= x <= 1.0:
            raise self.r.at(
                tok, f"bad number for {what}: expected a probability in [0, 1], got {x:g}"
            )
        return x

    def integer(self, tok: _Tok, what: str, limit: int) -> int:
        if not re.fullmatch(r"[0-9]+", tok.text) or not 1 <= int(tok.text) <= limit:
            raise self.r.at(
                tok,
                f"bad number for {what}: expected an integer in [1, {limit}], got {tok.text!r}",
            )
        return int(tok.text)

    def reward(self, tok: _Tok, what: str) -> float:
        x = self.number(tok, what)
        if abs(x) > MAX_ABS_REWARD:
            raise self.r.at(
                tok, f"bad number for {what}: expected |R| <= {MAX_ABS_REWARD:g}, got {x:g}"
            )
        return x

    def names(
        self, tok: _Tok, known: Sequence[str], what: str, special: Sequence[str] = ()
    ) -> tuple[str, ...]:
        """A comma list of known names; ``all`` / ``none`` when listed in ``special``."""
        if tok.text in special:
            return tuple(known) if tok.text == "all" else ()
        out: list[str] = []
        for part in _split(tok):
            if part.text not in known:
                expected = ", ".join([*known, *special])
                raise self.r.at(part, f"unknown {what} {part.text!r}; expected one of {expected}")
            if part.text in out:
                raise self.r.at(part, f"{what} {part.text!r} listed twice")
            out.append(part.text)
        return tuple(out)

    def check_keys(
        self, e: _Entry, what: str, required: Iterable[str], optional: Iterable[str]
    ) -> None:
        allowed = set(required) | set(optional)
        for k, (ktok, _) in e.keys.items():
            if k not in allowed:
                expected = ", ".join(sorted(allowed)) or "no keys"
                raise self.r.at(ktok, f"unknown key {k!r} for {what}; expected {expected}")
        for k in required:
            if k not in e.keys:
                raise self.r.at(e.head, f"{what} needs {k}=...")

    # --- sections ----------------------------------------------------------------------

    def build(self) -> Domain:
        h = self.raw.header
        if "name" not in h:
            raise self.r.error("missing key 'name' (the domain's name)", 1, 1)
        name_tok = h["name"][1]
        if not _DOMAIN_NAME_RE.match(name_tok.text):
            raise self.r.at(
                name_tok, f"bad name {name_tok.text!r}: expected letters, digits, _ . -"
            )
        for section in ("roles", "legend", "grid"):
            if section not in self.raw.sections:
                raise self.r.error(f"missing section '{section}:'", len(self.r.lines) or 1, 1)
        failure = (
            self.probability(h["failure"][1], "failure") if "failure" in h else DEFAULT_FAILURE
        )
        max_steps = (
            self.integer(h["max_steps"][1], "max_steps", MAX_STEPS_LIMIT)
            if "max_steps" in h
            else DEFAULT_MAX_STEPS
        )
        step = (
            self.reward(h["step_reward"][1], "step_reward")
            if "step_reward" in h
            else DEFAULT_STEP_REWARD
        )
        description = h["description"][1].text if "description" in h else ""

        partitions = self.partitions()
        part_names = [p.name for p in partitions] or [IMPLICIT_PARTITION]
        role_entries = self.raw.entries["roles"]
        if not role_entries:
            raise self.r.at(self.raw.sections["roles"], "section 'roles:' needs at least one role")
        role_names: list[str] = []
        for e in role_entries:
            if not _NAME_RE.match(e.head.text) or e.head.text in ("all", "none"):
                raise self.r.at(
                    e.head,
                    f"bad role name {e.head.text!r}: expected an identifier "
                    "other than all/none (roles=all means every role)",
                )
            if e.head.text in role_names:
                raise self.r.at(e.head, f"duplicate role {e.head.text!r}")
            role_names.append(e.head.text)
        legend = self.legend(role_names)
        roles = tuple(self.role(e, part_names) for e in role_entries)
        grid = self.grid("grid", {s.symbol for s in legend})
        if (cells := len(grid) * len(grid[0])) > MAX_STATES:
            raise self.r.at(
                self.raw.sections["grid"],
                f"the grid has {len(grid)}×{len(grid[0])} = {cells:,} cells, more than the "
                f"{MAX_STATES:,} states a map may have",
            )
        regions = None
        if "regions" in self.raw.sections:
            if not partitions:
                raise self.r.at(
                    self.raw.sections["regions"], "'regions:' given but no 'partitions:' declared"
                )
            regions = self.grid("regions", None, shape=(len(grid), len(grid[0])))
            self.check_regions(grid, regions, legend, partitions)
        elif len(partitions) > 1:
            raise self.r.at(
                self.raw.sections["partitions"],
                "more than one partition declared: a 'regions:' grid must say where each is",
            )
        d = Domain(
            name_tok.text,
            description,
            failure,
            max_steps,
            step,
            roles,
            legend,
            partitions,
            grid,
            regions,
        )
        self.check_semantics(d)
        return d

    def partitions(self) -> tuple[Partition, ...]:
        out: list[Partition] = []
        for e in self.raw.entries.get("partitions", []):
            if len(e.words) != 1:
                raise self.r.at(
                    e.head, "a partition entry is 'SYMBOL NAME [failure=F] [moves=NSEW]'"
                )
            name = e.words[0]
            if not _NAME_RE.match(name.text) or name.text in ("all", "none"):
                raise self.r.at(
                    name,
                    f"bad partition name {name.text!r}: expected an identifier other than all/none",
                )
            if any(p.symbol == e.head.text for p in out):
                raise self.r.at(e.head, f"duplicate partition symbol {e.head.text!r}")
            if any(p.name == name.text for p in out):
                raise self.r.at(name, f"duplicate partition name {name.text!r}")
            self.check_keys(e, "a partition", (), ("failure", "moves"))
            fail = (
                self.probability(e.keys["failure"][1], "failure") if "failure" in e.keys else None
            )
            moves = "NSEW"
            if "moves" in e.keys:
                mtok = e.keys["moves"][1]
                if sorted(mtok.text) != sorted("NSEW"):
                    raise self.r.at(
                        mtok,
                        f"moves must be a permutation of NSEW (the direction actions N, S, E, W "
                        f"take here), got {mtok.text!r}",
                    )
                moves = mtok.text
            out.append(Partition(e.head.text, name.text, fail, moves))
        return tuple(out)

    def role(self, e: _Entry, part_names: list[str]) -> Role:
        if e.words:
            raise self.r.at(e.words[0], "a role entry is 'NAME [expert=...] [goal=R]'")
        self.check_keys(e, "a role", (), ("expert", "goal"))
        expert = frozenset(
            self.names(e.keys["expert"][1], part_names, "partition", ("all", "none"))
            if "expert" in e.keys
            else ()
        )
        goal = self.reward(e.keys["goal"][1], "goal") if "goal" in e.keys else None
        return Role(e.head.text, expert, goal)

    def legend(self, role_names: list[str]) -> tuple[Symbol, ...]:
        out: list[Symbol] = []
        entries = self.raw.entries["legend"]
        if not entries:
            raise self.r.at(
                self.raw.sections["legend"], "section 'legend:' needs at least one symbol"
            )
        for e in entries:
            sym = e.head.text
            if sym == ",":
                raise self.r.at(e.head, "',' cannot be a symbol (it separates lists)")
            if any(s.symbol == sym for s in out):
                raise self.r.at(e.head, f"duplicate symbol {sym!r} in the legend")
            if len(e.words) != 1 or e.words[0].text not in KINDS:
                got = e.words[0] if e.words else e.head
                raise self.r.at(
                    got, f"expected the symbol's kind after {sym!r}: one of {', '.join(KINDS)}"
                )
            kind = e.words[0].text
            self.check_keys(e, f"a {kind}", *_KEYS[kind])
            k = e.keys
            reward = self.reward(k["reward"][1], "reward") if "reward" in k else None
            weight = 1.0
            if "weight" in k:
                weight = self.number(k["weight"][1], "weight")
                if weight <= 0:
                    raise self.r.at(
                        k["weight"][1], f"bad number for weight: expected > 0, got {weight:g}"
                    )
            roles: tuple[str, ...] = ()
            if "roles" in k:
                roles = self.names(k["roles"][1], role_names, "role", ("all",))
            if "role" in k:
                roles = self.names(k["role"][1], role_names, "role")
                if len(roles) != 1:
                    raise self.r.at(k["role"][1], "a flag belongs to exactly one role")
            to = tuple(t.text for t in _split(k["to"][1])) if "to" in k else ()
            out.append(Symbol(sym, kind, reward, roles, weight, to))
        by_symbol = {s.symbol: s for s in out}
        for e in entries:  # warp targets must be cells an agent can stand on
            if "to" in e.keys:
                for part in _split(e.keys["to"][1]):
                    t = by_symbol.get(part.text)
                    if t is None:
                        raise self.r.at(
                            part, f"warp to unknown marker {part.text!r}: not a legend symbol"
                        )
                    if t.kind in ("wall", "warp"):
                        raise self.r.at(
                            part,
                            f"warp to {part.text!r}, a {t.kind}: the destination must be a "
                            "cell an agent can stand on",
                        )
        return tuple(out)

    def entry_keys(self, section: str, head: str) -> dict[str, tuple[_Tok, _Tok]]:
        return next(e for e in self.raw.entries[section] if e.head.text == head).keys

    def grid(
        self, section: str, symbols: set[str] | None, shape: tuple[int, int] | None = None
    ) -> tuple[str, ...]:
        rows = self.raw.rows[section]
        if not rows:
            raise self.r.at(
                self.raw.sections[section], f"section '{section}:' needs at least one row"
            )
        width = len(rows[0].text) if shape is None else shape[1]
        for i, row in enumerate(rows):
            if len(row.text) != width:
                col = row.col + min(len(row.text), width)
                raise self.r.error(
                    f"ragged row: {section} row {i + 1} has {len(row.text)} cells, "
                    f"expected {width}",
                    row.line,
                    col,
                )
            if symbols is not None and not set(row.text) <= symbols:
                j = next(j for j, ch in enumerate(row.text) if ch not in symbols)
                raise self.r.error(
                    f"unknown symbol {row.text[j]!r} in the grid; the legend has "
                    f"{''.join(sorted(symbols))}",
                    row.line,
                    row.col + j,
                )
        if shape is not None and len(rows) != shape[0]:
            at = rows[min(len(rows), shape[0] + 1) - 1]  # the first extra row, or the last
            raise self.r.at(
                at, f"{section} has {len(rows)} rows, expected {shape[0]} (as the grid)"
            )
        return tuple(r.text for r in rows)

    def check_regions(
        self,
        grid: tuple[str, ...],
        regions: tuple[str, ...],
        legend: tuple[Symbol, ...],
        partitions: tuple[Partition, ...],
    ) -> None:
        walls = {s.symbol for s in legend if s.kind == "wall"}
        known = {p.symbol for p in partitions}
        for i, (g, reg) in enumerate(zip(grid, regions, strict=True)):
            for j, (gc, rc) in enumerate(zip(g, reg, strict=True)):
                if rc not in known and gc not in walls:
                    tok = self.raw.rows["regions"][i]
                    raise self.r.error(
                        f"unknown partition symbol {rc!r} in the regions; expected one of "
                        f"{''.join(sorted(known))} (any character is accepted on a wall)",
                        tok.line,
                        tok.col + j,
                    )

    def check_semantics(self, d: Domain) -> None:
        """Checks on the whole domain: flags and goals, warps, starts, reachability."""
        role_tok = {e.head.text: e for e in self.raw.entries["roles"]}
        used = set("".join(d.grid))
        for s in d.legend:
            if s.kind == "warp":
                tok = self.entry_keys("legend", s.symbol)["to"][1]
                missing = [t for t in s.to if t not in used]
                if missing:
                    raise self.r.at(
                        tok,
                        f"warp to unknown marker {missing[0]!r}: it does not appear in the grid",
                    )
        for role in d.role_specs:
            e = role_tok[role.name]
            flags = sum(
                row.count(s.symbol)
                for s in d.legend
                if s.kind == "flag" and s.roles == (role.name,)
                for row in d.grid
            )
            if (states := len(d.grid) * len(d.grid[0]) << flags) > MAX_STATES:
                raise self.r.at(
                    e.head,
                    f"role {role.name!r} has {states:,} states (cells × 2^{flags} flags), more "
                    f"than the {MAX_STATES:,} a map may have",
                )
            if flags and role.goal is None:
                raise self.r.at(
                    e.head,
                    f"role {role.name!r} has {flags} flags and needs goal=... (the reward "
                    "for holding all of them)",
                )
            if not flags and role.goal is not None:
                raise self.r.at(
                    e.keys["goal"][0],
                    f"goal= given but role {role.name!r} has no flags in the grid",
                )
            if flags > MAX_FLAGS:
                raise self.r.at(
                    e.head,
                    f"role {role.name!r} has {flags} flags; at most {MAX_FLAGS} are supported",
                )
            starts = [s.symbol for s in d.legend if s.kind == "start" and role.name in s.roles]
            if not any(sym in used for sym in starts):
                raise self.r.at(
                    e.head,
                    f"missing start for role {role.name!r}: no start cell in the grid lists it",
                )
        try:
            d._layout  # noqa: B018 (builds and validates the warps)
            for name in d.roles:
                bad = _unreachable_start(d, name)
                if bad is not None:
                    raise _CellProblem(
                        d.cell_of(name, bad),
                        f"no terminal reachable from this start of role {name!r}",
                    )
        except _CellProblem as p:
            r, c = p.cell
            row = self.raw.rows["grid"][r]
            raise self.r.error(p.message, row.line, row.col + c) from None


def parse_map(text: str, *, source: str = "<string>") -> Domain:
    """Read the text of a ``*.map`` file (format: docs/MAPS.md) into a validated Domain.

    Raises :class:`MapError` (a ValueError) with the line and column of the first problem.
    """
    reader = _Reader(text, source)
    return _Builder(reader, reader.read()).build()


# ---------------------------------------------------------------------------------------
# Writer
# ---------------------------------------------------------------------------------------


def _num(x: float) -> str:
    return repr(float(x))


def _render(d: Domain) -> str:
    out = [f"name: {d.name}"]
    if d.description:
        out.append("description:")
        out += [f"    {line}" for line in d.description.split("\n")]
    out += [
        f"failure: {_num(d.failure)}",
        f"max_steps: {d.max_steps}",
        f"step_reward: {_num(d.step_reward)}",
        "",
        "roles:",
    ]
    all_parts = frozenset(p.name for p in d.partitions)
    width = max(len(r.name) for r in d.role_specs)
    for r in d.role_specs:
        if r.expert == all_parts:
            expert = "all"
        elif not r.expert:
            expert = "none"
        else:
            expert = ",".join(p.name for p in d.partitions if p.name in r.expert)
        goal = "" if r.goal is None else f"  goal={_num(r.goal)}"
        out.append(f"    {r.name:<{width}}  expert={expert}{goal}".rstrip())
    out += ["", "legend:"]
    for s in d.legend:
        keys: list[str] = []
        if s.kind == "start":
            keys.append("roles=" + ",".join(s.roles))
            if s.weight != 1.0:
                keys.append(f"weight={_num(s.weight)}")
        if s.kind == "flag":
            keys.append(f"role={s.roles[0]}")
        if s.kind == "warp":
            keys.append("to=" + ",".join(s.to))
        if s.reward is not None:
            keys.append(f"reward={_num(s.reward)}")
        out.append(f"    {s.symbol}  {s.kind:<8}  {'  '.join(keys)}".rstrip())
    if d.partition_specs:
        out += ["", "partitions:"]
        width = max(len(p.name) for p in d.partition_specs)
        for p in d.partition_specs:
            keys = [] if p.failure is None else [f"failure={_num(p.failure)}"]
            if p.moves != "NSEW":
                keys.append(f"moves={p.moves}")
            out.append(f"    {p.symbol}  {p.name:<{width}}  {'  '.join(keys)}".rstrip())
    out += ["", "grid:"] + [f"    {row}" for row in d.grid]
    if d.regions is not None:
        out += ["", "regions:"] + [f"    {row}" for row in d.regions]
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------------------
# Loading and the registry
# ---------------------------------------------------------------------------------------


@lru_cache(maxsize=64)
def _load_resource(name: str, failure: float | None) -> Domain:
    """A shipped map, parsed once per failure override (Domains are immutable)."""
    if failure is not None:
        return _load_resource(name, None).with_failure(failure)
    item = resources.files("mdp.domains").joinpath(f"{name}.map")
    return parse_map(item.read_text(encoding="utf-8"), source=f"mdp/domains/{name}.map")


def read_map(path: Path) -> str:
    """A map file's text: UTF-8, a byte-order mark at its start ignored (Windows editors
    write one); a file that is not UTF-8 is a :class:`MapError` at its first bad byte, not
    a traceback."""
    data = path.read_bytes()
    data = data.removeprefix(codecs.BOM_UTF8)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        before = data[: err.start]
        line, col = before.count(b"\n") + 1, err.start - (before.rfind(b"\n") + 1) + 1
        raise MapError(f"not UTF-8 text: byte 0x{data[err.start]:02x}", line, col,
                       str(path)) from None  # fmt: skip


def load_domain(name_or_path: str | Path, *, failure: float | None = None) -> Domain:
    """A shipped domain by registered name, or any ``*.map`` file by path.

    ``failure`` overrides the map's default failure probability (partitions that declare
    their own keep it). Shipped domains are parsed once and cached (they are immutable).
    """
    if failure is not None:
        _check_probability(failure, "failure")
    if isinstance(name_or_path, Path) or str(name_or_path).endswith(".map"):
        path = Path(name_or_path)
        if not path.is_file():
            raise FileNotFoundError(f"no map file at {path}")
        domain = parse_map(read_map(path), source=str(path))
        return domain if failure is None else domain.with_failure(failure)
    loader: _Loader = REGISTRY.get("domain", str(name_or_path))
    return loader(failure=failure)


def open_grid(
    rows: int,
    cols: int | None = None,
    *,
    failure: float = DEFAULT_FAILURE,
    step_reward: float = DEFAULT_STEP_REWARD,
    goal_reward: float = 1.0,
    max_steps: int = DEFAULT_MAX_STEPS,
    roles: Sequence[str] = ("observer", "mentor"),
) -> Domain:
    """An obstacle-free rows×cols grid (square if ``cols`` is None): one terminal at the
    top right, every role starting at the lower left. For benchmarks at any size."""
    cols = rows if cols is None else cols
    if rows < 1 or cols < 1 or rows * cols < 2:
        raise ValueError(f"open_grid needs at least 2 cells, got {rows}×{cols}")
    _check_probability(failure, "failure")
    grid = ["." * cols for _ in range(rows)]
    grid[0] = grid[0][:-1] + "T"
    grid[-1] = "S" + grid[-1][1:]
    text = "\n".join(
        [
            f"name: open{rows}x{cols}",
            f"description: Open {rows}x{cols} grid, goal at top right, start at lower left.",
            f"failure: {_num(failure)}",
            f"max_steps: {max_steps}",
            f"step_reward: {_num(step_reward)}",
            "roles:",
            *[f"    {r}" for r in roles],
            "legend:",
            "    .  floor",
            "    S  start  roles=all",
            f"    T  terminal  reward={_num(goal_reward)}",
            "grid:",
            *[f"    {row}" for row in grid],
        ]
    )
    return parse_map(text, source=f"open_grid({rows}, {cols})")


def _summary(text: str, source: str) -> str:
    """The first sentence of a map's description (syntax-only read: no validation)."""
    try:
        header = _Reader(text, source).read().header
    except MapError as e:
        return f"(unreadable map: {e})"
    description = header["description"][1].text if "description" in header else ""
    first = re.split(r"(?<=\.)\s+(?=[A-Z])", " ".join(description.split()), maxsplit=1)
    return first[0]


@dataclass(frozen=True)
class _Loader:
    """Registry entry of a shipped map: calling it returns the (cached) Domain."""

    name: str

    def __call__(self, *, failure: float | None = None) -> Domain:
        return _load_resource(self.name, failure)


def _discover() -> None:
    """Register every ``*.map`` file of the mdp.domains package folder by its stem."""
    for item in sorted(resources.files("mdp.domains").iterdir(), key=lambda p: p.name):
        if item.name.endswith(".map"):
            name = item.name[: -len(".map")]
            summary = _summary(item.read_text(encoding="utf-8"), f"mdp/domains/{item.name}")
            REGISTRY.add("domain", name, _Loader(name), summary, file=item.name)


_discover()
