"""Domains: registry-wide conformance, the map parser's errors, and hand-computed dynamics.

The conformance part is parametrised over ``REGISTRY.names("domain")``: a new ``*.map``
file in mdp/domains is checked without touching this file.
"""

from __future__ import annotations

import pickle
import re
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from domain_conformance import (
    assert_no_failure_is_deterministic,
    assert_role_model_conforms,
    assert_round_trips_and_describes_itself,
    assert_state_indexing_and_lift_agree,
    dense_row,
)
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mdp.chain import hitting_probability
from mdp.domain import (
    ACTIONS,
    DELTAS,
    MapError,
    load_domain,
    open_grid,
    parse_map,
)
from mdp.model import check_rows
from mdp.registry import REGISTRY, UnknownNameError
from mdp.solve import solve_policy_iteration

N, S_, E, W = range(4)  # action indices (S_ to keep S free for the state count)
NAMES = REGISTRY.names("domain")
ROLE_CASES = [(name, role) for name in NAMES for role in load_domain(name).roles]
DOCS = Path(__file__).resolve().parents[1] / "docs" / "MAPS.md"


# ---------------------------------------------------------------------------------------
# Registry-wide conformance
# ---------------------------------------------------------------------------------------


def test_the_five_paper_domains_are_registered() -> None:
    assert {"maze12", "open10", "maze16", "machine_shop", "flags"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_domain_parses_round_trips_and_describes_itself(name: str) -> None:
    d = load_domain(name)
    assert d.name == name
    assert_round_trips_and_describes_itself(d)
    assert REGISTRY.entry("domain", name).description


@pytest.mark.parametrize(("name", "role"), ROLE_CASES)
def test_role_model_conforms(name: str, role: str) -> None:
    assert_role_model_conforms(load_domain(name), role)


@pytest.mark.parametrize(("name", "role"), ROLE_CASES)
def test_state_indexing_and_lift_agree_with_the_model(name: str, role: str) -> None:
    assert_state_indexing_and_lift_agree(load_domain(name), role)


@pytest.mark.parametrize("name", NAMES)
def test_failure_override_makes_default_partitions_deterministic(name: str) -> None:
    d = load_domain(name, failure=0.0)
    assert d == load_domain(name).with_failure(0.0) and load_domain(name).failure != 0.0
    assert_no_failure_is_deterministic(d)


# ---------------------------------------------------------------------------------------
# Hand-computed dynamics
# ---------------------------------------------------------------------------------------

CORRIDOR = """\
name: corridor
roles:
    me
legend:
    .  floor
    S  start     roles=me
    T  terminal  reward=1.0
grid:
    S.T
"""


def test_corridor_transitions_by_hand() -> None:
    d = parse_map(CORRIDOR)
    # cells: 0 = (0,0) start, 1 = (0,1), 2 = (0,2) terminal; N and S hit the border
    assert dense_row(d, "me", 1, E) == pytest.approx({2: 0.85, 1: 0.10, 0: 0.05})
    assert dense_row(d, "me", 1, W) == pytest.approx({0: 0.85, 1: 0.10, 2: 0.05})
    assert dense_row(d, "me", 1, N) == pytest.approx({1: 0.90, 0: 0.05, 2: 0.05})
    assert dense_row(d, "me", 0, W) == pytest.approx({0: 0.95, 1: 0.05})
    assert dense_row(d, "me", 2, E) == {}  # terminal: empty rows
    np.testing.assert_array_equal(d.mdp("me").R, [-0.04, -0.04, 1.0])
    np.testing.assert_array_equal(d.mdp("me").terminal, [False, False, True])
    sup = d.support("me").toarray()
    np.testing.assert_array_equal(sup[1], [1, 1, 1])
    np.testing.assert_array_equal(sup[0], [1, 1, 0])
    np.testing.assert_array_equal(sup[2], [0, 0, 0])
    assert d.starts("me")[0].tolist() == [0]


def test_failure_override_changes_the_split() -> None:
    d = parse_map(CORRIDOR).with_failure(0.3)
    assert dense_row(d, "me", 1, E) == pytest.approx({2: 0.7, 1: 0.2, 0: 0.1})


def test_warp_lands_on_its_destination() -> None:
    d = parse_map(
        CORRIDOR.replace("    S.T\n", "    S.*\n    ..T\n").replace(
            "legend:\n", "legend:\n    *  warp  to=S\n"
        )
    )
    # cells: 0 (0,0) S, 1 (0,1), 2 (1,0), 3 (1,1), 4 (1,2) T; the warp (0,2) is no state
    assert d.n_cells == 5
    assert dense_row(d, "me", 1, E) == pytest.approx({0: 0.90, 1: 0.05, 3: 0.05})
    assert d.support("me")[[1]].indices.tolist() == [0, 1, 3]
    with pytest.raises(ValueError, match="warp"):
        d.cell_index((0, 2))


PARTITIONED = """\
name: two
roles:
    me  expert=lower
legend:
    #  wall
    .  floor
    *  warp      to=A,B
    A  start     roles=me
    B  floor
    T  terminal  reward=1.0
partitions:
    a  upper
    b  lower
grid:
    A..T
    *##*
    B...
regions:
    aaaa
    aaab
    bbbb
"""


def test_warp_destination_is_resolved_in_the_warps_own_partition() -> None:
    d = parse_map(PARTITIONED)
    a, b = d.cell_index((0, 0)), d.cell_index((2, 0))
    # from (2,3) N enters the warp (1,3) of partition lower -> B; from B, N enters the
    # warp (1,0) of partition upper -> A
    assert dense_row(d, "me", d.cell_index((2, 3)), N)[b] == pytest.approx(0.85)
    assert dense_row(d, "me", b, N)[a] == pytest.approx(0.85)
    assert d.partition_of("me", b) == "lower" and d.partition_of("me", a) == "upper"
    assert d.known_rows("me")[b] and not d.known_rows("me")[a]


def test_partition_permutation_and_own_failure() -> None:
    text = CORRIDOR.replace(
        "grid:", "partitions:\n    p  mirror  failure=0.3  moves=SNWE\ngrid:"
    ).replace("roles:\n    me\n", "roles:\n    me  expert=all\n")
    d = parse_map(text)
    # in 'mirror' the action labelled E moves west, W moves east, N south, S north
    assert dense_row(d, "me", 1, E) == pytest.approx({0: 0.7, 1: 0.2, 2: 0.1})
    assert dense_row(d, "me", 1, W) == pytest.approx({2: 0.7, 1: 0.2, 0: 0.1})
    # the partition's own failure survives a loader override
    assert dense_row(d.with_failure(0.0), "me", 1, W) == pytest.approx({2: 0.7, 1: 0.2, 0: 0.1})
    assert d.expert_partitions("me") == frozenset({"mirror"})
    assert d.known_rows("me").all()


FLAGGED = """\
name: flagged
step_reward: -0.01
roles:
    r  goal=2.0
    q
legend:
    .  floor
    S  start     roles=all
    f  flag      role=r
    T  terminal  reward=0.5
grid:
    f.S.fT
"""


def test_flag_bits_by_hand() -> None:
    d = parse_map(FLAGGED)
    # cells 0..5 along the row; r's flags: (0,0) is bit 1, (0,4) is bit 2; s = mask*6 + cell
    assert d.n_states("r") == 24 and d.n_states("q") == 6
    assert dense_row(d, "r", 1, W) == pytest.approx({6: 0.85, 1: 0.10, 2: 0.05})
    # holding bit 1 at (0,3), E picks up the second flag: state (cell 4, mask 3) = 22
    assert dense_row(d, "r", 9, E) == pytest.approx({22: 0.85, 9: 0.10, 8: 0.05})
    terminal = d.mdp("r").terminal  # T in every mask, and every state holding both flags
    assert np.flatnonzero(terminal).tolist() == [5, 11, 17, 18, 19, 20, 21, 22, 23]
    R = d.mdp("r").R
    assert R[22] == 2.0 and R[6] == -0.01 and R[11] == 0.5
    assert d.lift("r", 1, 0) == 6 and d.lift("r", 9, 4) == 22 and d.lift("r", 6, 1) == 7
    # for q the flags are plain floor
    assert dense_row(d, "q", 1, W) == pytest.approx({0: 0.85, 1: 0.10, 2: 0.05})
    assert d.starts("r")[0].tolist() == [2] and d.starts("q")[0].tolist() == [2]
    assert d.mdp("q") is not d.mdp("r")


def test_flags_domain_transitions_by_hand() -> None:
    d = load_domain("flags")
    n = d.n_cells
    # black's flags in row-major order: (3,14) is bit 1, (6,0) is bit 2. From (6,1) in
    # the west (failure 0.15, moves=WENS: action N moves west) into the flag at (6,0):
    s = d.state_of("black", (6, 1))
    row = dense_row(d, "black", s, N)
    assert row == pytest.approx(
        {
            d.state_of("black", (6, 0), 2): 0.85,
            d.state_of("black", (6, 2)): 0.15 / 3,
            s: 2 * 0.15 / 3,  # north is a wall, south the border
        }
    )
    # holding the east flag already, the same move ends the game with the goal reward
    s1 = d.state_of("black", (6, 1), 1)
    done = d.state_of("black", (6, 0), 3)
    assert dense_row(d, "black", s1, N)[done] == pytest.approx(0.85)
    assert d.mdp("black").terminal[done] and d.mdp("black").R[done] == 2.0
    assert done == 3 * n + d.cell_index((6, 0))
    # white does not collect black's flag
    sw = d.state_of("white", (6, 1))
    assert dense_row(d, "white", sw, N)[d.state_of("white", (6, 0))] == pytest.approx(0.85)
    # the east bridge moves at random (failure 0.75: each direction 1/4); north and south
    # are warps back to Black's start (6,5)
    bridge = d.state_of("black", (3, 10), 2)
    for a in (N, S_, E, W):
        assert dense_row(d, "black", bridge, a) == pytest.approx(
            {
                d.state_of("black", (6, 5), 2): 0.5,
                d.state_of("black", (3, 11), 2): 0.25,
                d.state_of("black", (3, 9), 2): 0.25,
            }
        )
    # the east ledge is deterministic (moves=SNWE: W moves east, N south into a warp)
    ledge = d.state_of("black", (0, 9))
    assert dense_row(d, "black", ledge, W) == pytest.approx({d.state_of("black", (0, 10)): 1.0})
    assert dense_row(d, "black", ledge, N) == pytest.approx({d.state_of("black", (6, 5)): 1.0})
    assert d.mdp("black").R[ledge] == pytest.approx(-0.04)
    assert d.expert_partitions("black") == {"west", "wbridge", "wledge", "hall"}
    assert d.expert_partitions("white") == {"east", "ebridge", "eledge", "hall"}
    assert d.partition_of("white", d.state_of("white", (3, 9))) == "hall"
    assert d.partition_of("white", d.state_of("white", (3, 14))) == "east"


def test_machine_shop_start_weights_and_expertise() -> None:
    d = load_domain("machine_shop")
    # each agent starts on the machines the other one knows (the map's start weights)
    expected = {"alpha": ([(7, 1), (10, 1)], [0.4, 0.6]), "beta": ([(1, 1), (4, 1)], [0.6, 0.4])}
    for role, (cells, weights) in expected.items():
        states, probs = d.starts(role)
        assert [d.cell_of(role, int(s)) for s in states] == cells
        np.testing.assert_allclose(probs, weights)
    s = d.state_of("alpha", (7, 5))
    assert d.partition_of("alpha", s) == "m3"
    known = d.known_rows("alpha")
    assert not known[s] and known[d.state_of("alpha", (1, 5))]
    # a mistake above machine 3 sends back to machine 3's start (not machine 2's)
    mistakes = dense_row(d, "alpha", s, N)  # m3 moves=SWNE: N moves south, into '*'
    assert mistakes[d.state_of("alpha", (7, 1))] == pytest.approx(0.95 + 0.05 / 3)


def test_maze12_is_laid_out_as_the_paper_says() -> None:
    d = load_domain("maze12")
    assert d.shape == (12, 12)
    (o,), _ = d.starts("observer")
    (m,), _ = d.starts("mentor")
    assert d.cell_of("observer", int(o)) == (11, 0)  # lower left
    assert d.cell_of("mentor", int(m)) == (5, 11)  # midway at right
    R, term = d.mdp("observer").R, d.mdp("observer").terminal
    top = [d.cell_of("observer", int(s)) for s in np.flatnonzero(term)]
    assert sorted(top) == [(0, 5), (11, 7)]  # high at the top, low at the bottom right
    assert R[d.state_of("observer", (0, 5))] > R[d.state_of("observer", (11, 7))] > 0
    # every warp goes back to the observer's start
    for r, row in enumerate(d.grid):
        for c, ch in enumerate(row):
            if ch == "*":
                for dr, dc in DELTAS:
                    src = (r - int(dr), c - int(dc))
                    if 0 <= src[0] < 12 and 0 <= src[1] < 12 and d.grid[src[0]][src[1]] in ".+":
                        s = d.state_of("observer", src)
                        a = [tuple(x) for x in DELTAS.tolist()].index((int(dr), int(dc)))
                        assert dense_row(d, "observer", s, a).get(int(o), 0) >= 0.85


def test_maze12_mentor_shows_the_left_route_by_accident_only_rarely() -> None:
    """Fig. 2(b)'s control needs a mentor that practically never warps to O on its own.

    On its route north from M (5, 11) the only way into a warp is the dead end (7, 11)
    two cells below. Stays are self-loops, so at each of M, (6, 11), (7, 11) the first move
    off is the 0.05 slip (south, south, west) rather than the 0.85 move north with chance
    0.05 / 0.9 = 1/18: one straight pass is (1/18)^3 ≈ 1.7e-4, and retries after going
    back north add a little (a geometric factor below 1.5).
    """
    d = load_domain("maze12")
    m = d.mdp("mentor")
    (o,), _ = d.starts("observer")
    (ms,), _ = d.starts("mentor")
    policy, _ = solve_policy_iteration(m.T, m.R, 0.95)
    S = m.R.shape[0]
    assert [ACTIONS[policy[d.state_of("mentor", (r, 11))]] for r in (5, 6, 7)] == ["N"] * 3
    chain = sp.csr_array(m.T[policy * S + np.arange(S)])
    p = hitting_probability(chain, int(o))[int(ms)]
    assert (1 / 18) ** 3 <= p <= 1.5 * (1 / 18) ** 3
    # the dead end a paid mentor walks into on purpose (south, south, west)
    assert d.grid[7][10] == "*" and d.grid[6][10] == "#" and d.grid[8][11] == "#"


# ---------------------------------------------------------------------------------------
# Parser errors: kind, line and column
# ---------------------------------------------------------------------------------------

BASE = """\
name: tiny
failure: 0.15
roles:
    observer  expert=none
    mentor    expert=all
legend:
    #  wall
    .  floor
    T  terminal  reward=1.0
    *  warp      to=O
    O  start     roles=observer
    M  start     roles=mentor
grid:
    O.#M
    .*..
    ...T
"""


def edit(line: int, new: str | None) -> str:
    """BASE with (1-based) ``line`` replaced (None: deleted, str with \\n: expanded)."""
    lines = BASE.splitlines()
    if new is None:
        del lines[line - 1]
    else:
        lines[line - 1] = new
    return "\n".join(lines) + "\n"


ERRORS = [
    # (name, text, line, column, message fragment)
    ("unknown symbol", edit(15, "    .*?."), 15, 7, "unknown symbol '?'"),
    ("ragged short", edit(15, "    .*."), 15, 8, "ragged row"),
    ("ragged long", edit(15, "    .*..."), 15, 9, "ragged row"),
    ("missing start", edit(14, "    O.#."), 5, 5, "missing start for role 'mentor'"),
    ("warp to unknown", edit(10, "    *  warp      to=X"), 10, 21, "unknown marker 'X'"),
    ("warp 2nd target", edit(10, "    *  warp      to=O,X"), 10, 23, "unknown marker 'X'"),
    ("warp to a wall", edit(10, "    *  warp      to=#"), 10, 21, "a wall"),
    (
        "warp marker absent",
        edit(10, "    *  warp      to=Z\n    Z  floor"),
        10,
        21,
        "does not appear in the grid",
    ),
    ("no terminal", edit(15, "    .*.#"), 14, 8, "no terminal reachable"),
    ("bad number", edit(9, "    T  terminal  reward=abc"), 9, 25, "bad number for reward"),
    ("nan", edit(9, "    T  terminal  reward=nan"), 9, 25, "bad number for reward"),
    ("bad probability", edit(2, "failure: 1.5"), 2, 10, "probability"),
    ("bad max_steps", edit(2, "max_steps: 1.5"), 2, 12, "an integer in [1, 1000000]"),
    ("huge max_steps", edit(2, "max_steps: 99999999999999999999999"), 2, 12, "in [1, 1000000]"),
    ("huge reward", edit(9, "    T  terminal  reward=1e308"), 9, 25, "|R| <= 1e+09"),
    ("huge step reward", edit(2, "step_reward: -2e9"), 2, 14, "|R| <= 1e+09"),
    ("unknown header key", edit(2, "colour: red"), 2, 1, "unknown key 'colour'"),
    ("duplicate key", edit(2, "failure: 0.15\nfailure: 0.2"), 3, 1, "duplicate key 'failure'"),
    (
        "unknown legend key",
        edit(9, "    T  terminal  reward=1.0  colour=red"),
        9,
        30,
        "unknown key 'colour'",
    ),
    ("duplicate legend key", edit(9, "    T  terminal  reward=1 reward=2"), 9, 27, "duplicate"),
    ("duplicate symbol", edit(8, "    #  floor"), 8, 5, "duplicate symbol '#'"),
    ("unknown kind", edit(8, "    .  flor"), 8, 8, "kind"),
    ("missing reward", edit(9, "    T  terminal"), 9, 5, "needs reward="),
    ("unknown start role", edit(12, "    M  start     roles=mentr"), 12, 24, "unknown role"),
    ("unknown partition", edit(5, "    mentor    expert=west"), 5, 22, "unknown partition"),
    ("duplicate role", edit(5, "    observer"), 5, 5, "duplicate role"),
    ("indented block", edit(2, "  failure: 0.15"), 2, 3, "unexpected indented line"),
    ("missing value", edit(2, "failure:"), 2, 9, "missing value"),
    ("not key value", edit(2, "failure 0.15"), 2, 1, "expected 'key: value'"),
    ("missing grid", "\n".join(BASE.splitlines()[:12]) + "\n", 12, 1, "missing section 'grid:'"),
    ("missing name", edit(1, "# no name"), 1, 1, "missing key 'name'"),
    ("multi-char symbol", edit(8, "    ..  floor"), 8, 5, "one-character symbol"),
    ("section value", edit(6, "legend: yes"), 6, 9, "indented lines"),
    ("role named all", edit(5, "    all    expert=all"), 5, 5, "other than all/none"),
    ("role named none", edit(4, "    none"), 4, 5, "other than all/none"),
    # a row flush left is a comment, which a grid cannot have: refused, not dropped
    ("grid row flush left", edit(15, "#.*.."), 15, 1, "inside 'grid:' is a comment"),
]


@pytest.mark.parametrize(
    ("text", "line", "column", "fragment"),
    [e[1:] for e in ERRORS],
    ids=[e[0] for e in ERRORS],
)
def test_map_errors_point_at_the_problem(text: str, line: int, column: int, fragment: str) -> None:
    with pytest.raises(MapError) as info:
        parse_map(text, source="tiny.map")
    err = info.value
    assert (err.line, err.column) == (line, column), str(err)
    assert fragment in err.message
    assert str(err) == f"tiny.map:{line}:{column}: {err.message}"
    assert isinstance(err, ValueError)


def test_base_map_is_valid() -> None:
    d = parse_map(BASE)
    assert d.roles == ("observer", "mentor") and d.n_cells == 10


def test_comments_at_column_1_inside_entry_blocks_and_after_a_grid_are_comments() -> None:
    """MAPS.md: a line beginning with '#' at column 1 is a comment, between the lines of
    roles, legend and partitions too, and after a grid's last row (from a review on
    unseen maps: one inside legend ended the block, "indented line outside a block")."""
    lines = BASE.splitlines()
    lines.insert(4, "# the mentor knows every partition")  # between the two roles
    lines.insert(9, "#   the terminal:")  # inside the legend
    text = "\n".join(lines) + "\n# the end\n"
    assert text != BASE
    a, b = parse_map(text), parse_map(BASE)
    assert (a.roles, a.grid, a.legend) == (b.roles, b.grid, b.legend)
    for role in a.roles:
        assert np.array_equal(a.known_rows(role), b.known_rows(role))


PARTITION_ERRORS = [
    ("moves=NSEE", PARTITIONED.replace("a  upper", "a  upper  moves=NSEE"), 12, 21, "permutation"),
    ("region symbol", PARTITIONED.replace("    aaab\n", "    caab\n"), 20, 5, "unknown partition"),
    ("regions rows", PARTITIONED.replace("    bbbb\n", ""), 20, 5, "rows, expected 3"),
    (
        "no regions",
        PARTITIONED[: PARTITIONED.index("regions:")],
        11,
        1,
        "'regions:' grid must say",
    ),
    ("ambiguous warp", PARTITIONED.replace("    bbbb\n", "    abbb\n"), 16, 5, "exactly one"),
    ("dup partition", PARTITIONED.replace("b  lower", "a  lower"), 13, 5, "duplicate partition"),
]


@pytest.mark.parametrize(
    ("text", "line", "column", "fragment"),
    [e[1:] for e in PARTITION_ERRORS],
    ids=[e[0] for e in PARTITION_ERRORS],
)
def test_partition_errors(text: str, line: int, column: int, fragment: str) -> None:
    with pytest.raises(MapError) as info:
        parse_map(text)
    assert (info.value.line, info.value.column) == (line, column), str(info.value)
    assert fragment in info.value.message


def test_flag_errors() -> None:
    with pytest.raises(MapError, match="needs goal") as info:
        parse_map(FLAGGED.replace("    r  goal=2.0\n", "    r\n"))
    assert (info.value.line, info.value.column) == (4, 5)
    with pytest.raises(MapError, match="has no flags") as info:
        parse_map(FLAGGED.replace("    q\n", "    q  goal=1\n"))
    assert (info.value.line, info.value.column) == (5, 8)


# ---------------------------------------------------------------------------------------
# Loading, open grids, documentation, performance
# ---------------------------------------------------------------------------------------


def test_load_by_path_and_unknown_name(tmp_path: Path) -> None:
    path = tmp_path / "corridor.map"
    path.write_text(CORRIDOR)
    assert load_domain(path) == parse_map(CORRIDOR)
    assert load_domain(str(path), failure=0.3).failure == 0.3
    with pytest.raises(UnknownNameError, match="maze12"):
        load_domain("no_such_domain")
    with pytest.raises(ValueError, match="probability"):
        load_domain("maze12", failure=1.5)
    with pytest.raises(MapError) as info:
        load_domain(_write(tmp_path / "bad.map", edit(15, "    .*?.")))
    assert info.value.source.endswith("bad.map")


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_models_are_read_only_and_cached() -> None:
    d = load_domain("maze12")
    assert load_domain("maze12") is d
    assert d.mdp("observer") is d.mdp("mentor")  # no flags: one shared MDP
    with pytest.raises(ValueError):
        d.mdp("observer").T.data[0] = 0.5
    with pytest.raises(ValueError):
        d.mdp("observer").R[0] = 0.5


def test_pickle_keeps_content_and_drops_caches() -> None:
    d = load_domain("flags")
    d.mdp("black")
    again = pickle.loads(pickle.dumps(d))
    assert again == d and "_layout" not in again.__dict__
    assert (again.mdp("black").T != d.mdp("black").T).count_nonzero() == 0


def test_open_grid_by_hand() -> None:
    d = open_grid(3, 5)
    assert d.shape == (3, 5) and d.n_states("observer") == 15
    (s,), _ = d.starts("observer")
    assert d.cell_of("observer", int(s)) == (2, 0)
    assert np.flatnonzero(d.mdp("mentor").terminal).tolist() == [d.cell_index((0, 4))]
    assert parse_map(d.to_text()) == d
    with pytest.raises(ValueError, match="at least 2 cells"):
        open_grid(1)


def test_open_grid_100_builds_fast() -> None:
    t0 = time.perf_counter()
    d = open_grid(100)
    mdp = d.mdp("observer")
    d.support("observer")
    elapsed = time.perf_counter() - t0
    assert mdp.n_states == 10_000 and mdp.T.nnz <= 4 * 4 * 10_000
    check_rows(mdp.T, mdp.terminal)
    assert elapsed < 1.0, f"100x100 open grid took {elapsed:.2f} s"


def test_the_documented_example_parses() -> None:
    text = DOCS.read_text()
    block = re.search(r"## An example\n\n```\n(.*?)```", text, re.S)
    assert block is not None
    d = parse_map(block.group(1))
    # (0,3) M, action E enters the warp (0,4) and lands on O (0,0)
    s = d.state_of("mentor", (0, 3))
    assert dense_row(d, "mentor", s, E)[d.state_of("mentor", (0, 0))] == pytest.approx(0.85)
    assert d.mdp("mentor").R[d.state_of("mentor", (0, 2))] == 0.1


# ---------------------------------------------------------------------------------------
# Property test: τ against a plain reference implementation of docs/DESIGN.md §2
# ---------------------------------------------------------------------------------------


def reference_tau(
    grid: list[str], moves: list[str], fails: list[float], split: int
) -> dict[tuple[int, int, int], float]:
    """τ(s'|s,a) by the rules, one cell at a time: partition = column < split."""
    rows, cols = len(grid), len(grid[0])
    cells = [(r, c) for r in range(rows) for c in range(cols) if grid[r][c] not in "#*"]
    index = {cell: i for i, cell in enumerate(cells)}
    start = next(cell for cell in cells if grid[cell[0]][cell[1]] == "S")
    out: dict[tuple[int, int, int], float] = {}
    for (r, c), s in index.items():
        if grid[r][c] == "T":
            continue
        p = 0 if c < split else 1
        for a in range(4):
            intended = "NSEW".index(moves[p][a])
            for d, (dr, dc) in enumerate([(-1, 0), (1, 0), (0, 1), (0, -1)]):
                prob = 1 - fails[p] if d == intended else fails[p] / 3
                nr, nc = r + dr, c + dc
                if not (0 <= nr < rows and 0 <= nc < cols) or grid[nr][nc] == "#":
                    target = (r, c)
                elif grid[nr][nc] == "*":
                    target = start
                else:
                    target = (nr, nc)
                key = (a, s, index[target])
                out[key] = out.get(key, 0.0) + prob
    return {k: v for k, v in out.items() if v > 0}


@st.composite
def random_maps(draw: st.DrawFn) -> tuple[str, list[str], list[str], list[float], int]:
    rows, cols = draw(st.integers(1, 4)), draw(st.integers(2, 5))
    body = draw(st.lists(st.sampled_from("...#*T"), min_size=rows * cols, max_size=rows * cols))
    pos = draw(st.integers(0, rows * cols - 1))
    body[pos] = "S"
    grid = ["".join(body[r * cols : (r + 1) * cols]) for r in range(rows)]
    perms = st.permutations("NSEW").map("".join)
    moves = [draw(perms), draw(perms)]
    fails = [draw(st.sampled_from([0.0, 0.15, 0.3, 1.0])) for _ in range(2)]
    split = draw(st.integers(0, cols))
    regions = ["".join("a" if c < split else "b" for c in range(cols)) for _ in range(rows)]
    text = "\n".join(
        [
            "name: random",
            "roles:",
            "    me  expert=left",
            "legend:",
            "    .  floor",
            "    #  wall",
            "    *  warp  to=S",
            "    S  start  roles=me",
            "    T  terminal  reward=1",
            "partitions:",
            f"    a  left   failure={fails[0]}  moves={moves[0]}",
            f"    b  right  failure={fails[1]}  moves={moves[1]}",
            "grid:",
            *[f"    {g}" for g in grid],
            "regions:",
            *[f"    {g}" for g in regions],
        ]
    )
    return text, grid, moves, fails, split


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(random_maps())
def test_transitions_match_a_reference_implementation(
    case: tuple[str, list[str], list[str], list[float], int],
) -> None:
    text, grid, moves, fails, split = case
    try:
        d = parse_map(text)
    except MapError as e:
        assume("no terminal reachable" not in e.message)
        raise
    mdp = d.mdp("me")
    S = mdp.n_states
    T = mdp.T.tocoo()
    got = {
        (int(r) // S, int(r) % S, int(c)): float(v)
        for r, c, v in zip(T.row, T.col, T.data, strict=True)
    }
    want = reference_tau(grid, moves, fails, split)
    assert got.keys() == want.keys()
    for k, v in want.items():
        assert got[k] == pytest.approx(v, abs=1e-12)
    assert parse_map(d.to_text()) == d


def test_a_map_file_that_is_not_utf8_is_a_map_error(tmp_path: Path) -> None:
    """Not a traceback: the file, the line and column of the first bad byte."""
    path = tmp_path / "bin.map"
    path.write_bytes(b"name: x\n\xff\xfe\n")
    with pytest.raises(MapError) as info:
        load_domain(path)
    assert (info.value.line, info.value.column) == (2, 1)
    assert "not UTF-8" in info.value.message and str(path) in str(info.value)


def test_a_map_file_with_a_byte_order_mark_reads_as_without_it(tmp_path: Path) -> None:
    """Windows editors start a UTF-8 file with U+FEFF; it was the map's first 'key'."""
    plain, marked = tmp_path / "plain.map", tmp_path / "marked.map"
    plain.write_text(BASE, encoding="utf-8")
    marked.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    assert load_domain(marked) == load_domain(plain)


def test_a_map_beyond_the_state_bound_is_refused_before_it_is_built() -> None:
    """A 2,000×2,000 grid (a 4 MB file) took 12.5 s and 4.7 GB to load, then 16 GB and no
    game in 5 minutes (a new user's review): a grid of more cells than MAX_STATES, or a
    role whose cells × 2^flags are more, is a MapError at its line."""
    from mdp.domain import MAX_STATES

    wide = FLAGGED.replace("    f.S.fT\n", "    S" + "." * (MAX_STATES - 1) + "T\n")
    with pytest.raises(MapError, match=r"the grid has 1×100001 = 100,001 cells, more than "
                       r"the 100,000 states") as info:  # fmt: skip
        parse_map(wide.replace("f  flag      role=r\n", "").replace("r  goal=2.0", "r"))
    assert (info.value.line, info.value.column) == (10, 1)  # the grid: section
    # 6 cells × 2^flags: 8 flags of r on a 2,000-cell row is 512,000 states
    row = "S" + "f" * 8 + "." * (2_000 - 10) + "T"
    with pytest.raises(MapError, match=r"role 'r' has 512,000 states \(cells × 2\^8 flags\)"):
        parse_map(FLAGGED.replace("    f.S.fT\n", f"    {row}\n"))
    assert parse_map(FLAGGED.replace("    f.S.fT\n", f"    {row[:300]}T\n")).n_states("r") > 0
