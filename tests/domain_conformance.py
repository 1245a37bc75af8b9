"""Conformance checks every domain must pass: one set of assertions, taking a Domain.

``test_domains`` runs them over every registered map, ``test_generate`` over generated
ones (Gymnasium's ``env_checker`` habit: a checker, not per-file copies).
"""

from __future__ import annotations

from collections import deque

import numpy as np
import scipy.sparse as sp

from mdp.domain import ACTIONS, Domain, parse_map
from mdp.model import check_rows


def dense_row(d: Domain, role: str, s: int, a: int) -> dict[int, float]:
    idx, p = d.mdp(role).successors(s, a)
    return {int(i): float(x) for i, x in zip(idx, p, strict=True)}


def assert_round_trips_and_describes_itself(d: Domain) -> None:
    assert len(d.description) > 80, "a map's description must say why it is laid out so"
    text = d.to_text()
    again = parse_map(text)
    assert again == d and hash(again) == hash(d)
    assert again.to_text() == text  # stable
    rows, cols = d.shape
    assert all(len(r) == cols for r in d.grid) and len(d.grid) == rows


def assert_role_model_conforms(d: Domain, role: str) -> None:
    mdp = d.mdp(role)
    n = d.n_states(role)
    assert mdp.T.shape == (len(ACTIONS) * n, n) and mdp.R.shape == (n,)
    assert np.isfinite(mdp.R).all()
    check_rows(mdp.T, mdp.terminal)

    # starts: real states, not terminal, on start cells, probabilities summing to 1
    states, probs = d.starts(role)
    assert states.size >= 1 and states.shape == probs.shape
    assert np.all((states >= 0) & (states < n)) and not mdp.terminal[states].any()
    assert np.all(probs > 0) and abs(probs.sum() - 1.0) < 1e-12
    for s in states:
        r, c = d.cell_of(role, int(s))
        assert d.grid[r][c] in {x.symbol for x in d.legend if x.kind == "start"}

    # the public support contains τ's support, ≤ 5 successors, 0/1, empty for terminals
    support = d.support(role)
    assert support.shape == mdp.T.shape
    assert np.all(support.data == 1.0)
    per_row = np.diff(support.indptr)
    assert per_row.max() <= 5
    assert np.all(per_row[np.tile(mdp.terminal, len(ACTIONS))] == 0)
    tau = sp.csr_array(mdp.T, copy=True)
    tau.data[:] = 1.0
    outside = tau - tau.multiply(support)
    assert outside.count_nonzero() == 0

    # a terminal is reachable from every start (BFS over T, any action)
    S = n
    for s0 in states:
        seen, queue = {int(s0)}, deque([int(s0)])
        found = False
        while queue and not found:
            s = queue.popleft()
            found = bool(mdp.terminal[s])
            for a in range(len(ACTIONS)):
                lo, hi = mdp.T.indptr[a * S + s], mdp.T.indptr[a * S + s + 1]
                for s2 in mdp.T.indices[lo:hi]:
                    if int(s2) not in seen:
                        seen.add(int(s2))
                        queue.append(int(s2))
        assert found, f"no terminal reachable from start {d.cell_of(role, int(s0))}"

    # known rows: exactly the states of the role's expert partitions, all actions
    known = d.known_rows(role)
    assert known.shape == (len(ACTIONS) * n,) and known.dtype == np.bool_
    expected = np.array([d.partition_of(role, s) in d.expert_partitions(role) for s in range(n)])
    assert np.array_equal(known, np.tile(expected, len(ACTIONS)))


def assert_state_indexing_and_lift_agree(d: Domain, role: str) -> None:
    mdp = d.mdp(role)
    n = d.n_states(role)
    for s in range(n):
        assert d.state_of(role, d.cell_of(role, s), d.aux_of(role, s)) == s
        assert d.cells[d.project(role, s)].tolist() == list(d.cell_of(role, s))
    # the aux update is deterministic: every successor in T is the lift of its cell
    T = mdp.T.tocoo()
    for row, s2 in zip(T.row, T.col, strict=True):
        s = int(row) % n
        assert d.lift(role, s, d.project(role, int(s2))) == s2


def assert_no_failure_is_deterministic(d: Domain) -> None:
    """With failure 0 every action of a default partition has one outcome (``d`` is
    the domain with the override already applied)."""
    assert d.failure == 0.0
    for role in d.roles:
        mdp = d.mdp(role)
        n = d.n_states(role)
        own = {p.name for p in d.partitions if p.failure is not None}
        for s in range(n):
            if mdp.terminal[s] or d.partition_of(role, s) in own:
                continue
            for a in range(len(ACTIONS)):
                assert list(dense_row(d, role, s, a).values()) == [1.0]
