"""Where to ask (``observer.target = "relevance"``, Eq. 15 with footnote 2's sampled chain).

The first-passage probability against a closed form and a dense brute force, the sampled
chain against the Dirichlet's moments, what the observer expects to learn alone against
hand values, and the rule in a run: offers go where the relevance says, and nowhere when
the VOD cannot exceed what the observer learns alone.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import scipy.sparse as sp

from agent.settings import AgentConfig
from ail.config import load_experiment
from ail.session import run_experiment
from observer_agent.relevance import most_relevant, own_voi, sample_chain
from protocol.messages import Kind


def test_first_passage_matches_the_closed_form_of_a_three_state_chain() -> None:
    """0 → 1 surely; from 1, to 2 or back to 0 with ½ each. With a = E_0[γ^T], b = E_1[γ^T]
    of reaching 2: a = γb, b = ½γ + ½γa, so a = ½γ² / (1 − ½γ²)."""
    g = 0.9
    P = sp.csr_array(np.array([[0, 1, 0], [0.5, 0, 0.5], [0, 0, 0]], dtype=float))
    vod = np.array([0.0, 0.0, 1.0])  # only state 2 is worth anything
    s, rel, p = most_relevant(P, 0, vod, g, np.ones(3, bool))
    a = 0.5 * g * g / (1 - 0.5 * g * g)
    assert s == 2 and p == pytest.approx(a, rel=1e-12) and rel == pytest.approx(a, rel=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_the_argmax_is_the_brute_force_one(seed: int) -> None:
    """Against M = (I − γP)^{-1} inverted densely: Rel(s) = M[s_o, s] / M[s, s] · VOD(s)."""
    rng = np.random.default_rng(seed)
    S, g, start = 40, 0.93, 3
    P = rng.random((S, S)) * (rng.random((S, S)) < 0.15)
    P = 0.98 * P / np.maximum(P.sum(axis=1, keepdims=True), 1e-12)
    P[7] = 0.0  # a terminal: the chain stops there
    vod = rng.random(S) * 10
    eligible = rng.random(S) < 0.7
    eligible[start] = seed % 2 == 0  # the start itself (reached surely) eligible or not
    M = np.linalg.inv(np.eye(S) - g * P)
    ref = np.where(eligible, M[start] / np.diag(M) * vod, -np.inf)
    s, rel, p = most_relevant(sp.csr_array(P), start, vod, g, eligible)
    assert s == int(np.argmax(ref))
    assert rel == pytest.approx(ref[s], rel=1e-10)
    assert p == pytest.approx(M[start, s] / M[s, s], rel=1e-10)


def test_nothing_eligible_gives_no_state() -> None:
    P = sp.csr_array(np.eye(2) * 0.5)
    assert most_relevant(P, 0, np.ones(2), 0.9, np.zeros(2, bool)) == (-1, 0.0, 0.0)


def test_the_sampled_chain_has_the_dirichlets_moments() -> None:
    """Row 0: counts (0, 3, 0), Q = (½, ½, 0), mass 1: Dir(½, 3.5, 0), mean (⅛, ⅞, 0),
    Var of the second coordinate = a·b / ((a+b)²(a+b+1)) = 3.5·0.5/(16·5). Row 1 was never
    seen: Dir(½, ½) from the prior alone, not an empty row. Row 2 (a terminal) stays empty."""
    C = sp.csr_array(np.array([[0, 3, 0], [0, 0, 0], [0, 0, 0]], dtype=float))
    Q = sp.csr_array(np.array([[0.5, 0.5, 0], [0, 0.5, 0.5], [0, 0, 0]]))
    rng = np.random.default_rng(0)
    n = 20_000  # n draws at once: n copies of the chain, block-diagonal, in one call
    eye = sp.eye_array(n, format="csr")
    big = sp.coo_array(sample_chain(sp.csr_array(sp.kron(eye, C)), sp.csr_array(sp.kron(eye, Q)),
                                    1.0, rng))  # fmt: skip
    D = np.zeros((n, 3, 3))
    D[big.row // 3, big.row % 3, big.col % 3] = big.data
    assert np.allclose(D.sum(axis=2)[:, :2], 1.0) and not D[:, 2].any()
    se = np.sqrt(3.5 * 0.5 / (16 * 5) / D.shape[0])
    assert abs(D[:, 0, 1].mean() - 7 / 8) < 5 * se
    assert D[:, 0, 1].var() == pytest.approx(3.5 * 0.5 / (16 * 5), rel=0.05)
    assert abs(D[:, 1, 2].mean() - 0.5) < 0.01
    with pytest.raises(ValueError, match="mass must be > 0"):
        sample_chain(C, Q, 0.0, rng)


def test_a_row_whose_draws_all_underflow_is_its_dirichlets_limit_not_nan() -> None:
    """Dir(α) with α -> 0 puts all its mass on one successor, drawn with probability
    α_i/Σα (here uniform over 3): 0/0 made such a row NaN. A chain without underflow is
    the plain normalised Gamma draws, the same draws as before."""
    base = sp.csr_array(np.full((3, 3), 1 / 3))
    firsts = []
    for seed in range(300):
        P = sample_chain(sp.csr_array((3, 3)), base, 1e-300, np.random.default_rng(seed))
        dense = P.toarray()
        assert np.isfinite(dense).all() and np.allclose(dense.sum(axis=1), 1.0)
        assert ((dense == 0) | (dense == 1)).all()
        firsts.append(int(np.argmax(dense[0])))
    counts = np.bincount(firsts, minlength=3)
    assert (abs(counts - 100) < 5 * np.sqrt(300 * (1 / 3) * (2 / 3))).all(), counts
    rng, again = np.random.default_rng(7), np.random.default_rng(7)
    P = sample_chain(sp.csr_array((3, 3)), base, 1.0, rng)
    g = again.gamma(np.full(9, 1 / 3)).reshape(3, 3)
    assert np.array_equal(P.toarray(), g / g.sum(axis=1, keepdims=True))


def test_own_voi_is_eq7s_statistic_on_the_observers_own_values() -> None:
    values = np.array([[1.0, 2.0, -1.0], [3.0, 2.0, 1.0]])  # K = 2 models, S = 3
    assert own_voi(values, 0.5) == pytest.approx([2.0, 0.0, 2.0])  # mean |dev| / (1 − δ)


def _offers(out: Path) -> list[dict[str, int | str | float]]:
    lines = (out / "events.jsonl").read_text(encoding="utf-8").splitlines()
    return [e["event"] for e in map(json.loads, lines) if e["event"]["type"] == "Offer"]


def test_offers_go_where_relevance_points_and_not_where_alone_is_as_good(
    tmp_path: Path,
) -> None:
    """The market with target = relevance for 2 games: every offer is for a live state
    the observer does not know (never a terminal, never the hall it knows) and its
    metrics record the relevance and what it expects alone; with a VOD prior so narrow
    (ng_beta tiny) that the VOD cannot exceed that, no offer is made at all."""
    cfg = load_experiment("market").with_overrides(games=2, seeds=(1,))

    def observers(**settings: object) -> tuple[AgentConfig, ...]:
        return tuple(
            msgspec.structs.replace(a, observer=msgspec.structs.replace(a.observer, **settings))
            if a.kind is Kind.OBSERVER else a
            for a in cfg.agents
        )  # fmt: skip

    cfg = msgspec.structs.replace(cfg, conditions=cfg.conditions[:1],  # ask_all
                                  agents=observers(target="relevance"))  # fmt: skip
    run_experiment(cfg, tmp_path / "rel", show_progress=False)
    offers = _offers(tmp_path / "rel")
    assert offers
    from mdp.domain import load_domain

    d = load_domain("market")
    for o in offers:
        assert d.partition_of("observer", int(o["s"])) != "hall", o
        assert not d.mdp("observer").terminal[int(o["s"])]
    with (tmp_path / "rel" / "metrics.csv").open(encoding="utf-8") as f:
        names = {r["metric"] for r in csv.DictReader(f)}
    assert {"relevance", "reach", "own_voi"} <= names

    narrow = observers(target="relevance", ng_beta=1e-12)
    run_experiment(msgspec.structs.replace(cfg, agents=narrow), tmp_path / "narrow",
                   show_progress=False)  # fmt: skip
    assert _offers(tmp_path / "narrow") == []


def test_the_relevance_not_the_vod_is_what_must_exceed_learning_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The paper asks "if ... the relevance is higher than the VOI of exploring its own
    actions": with every reach made tiny (relevance 1e-9 of the VOD) and what the observer
    expects alone set between that relevance and the VOD, no offer is made (the gate once
    compared the VOD, and offered)."""
    from observer_agent import brain

    real = brain.most_relevant

    def far(*args: Any, **kwargs: Any) -> tuple[int, float, float]:
        target, rel, reach = real(*args, **kwargs)
        return target, rel * 1e-9, reach * 1e-9

    cfg = load_experiment("market").with_overrides(games=2, seeds=(1,))
    agents = tuple(
        msgspec.structs.replace(a, observer=msgspec.structs.replace(a.observer,
                                                                    target="relevance"))
        if a.kind is Kind.OBSERVER else a
        for a in cfg.agents
    )  # fmt: skip
    cfg = msgspec.structs.replace(cfg, conditions=cfg.conditions[:1], agents=agents)
    monkeypatch.setattr(brain, "most_relevant", far)
    monkeypatch.setattr(brain, "own_voi", lambda values, delta: np.full(values.shape[1], 1e-6))
    run_experiment(cfg, tmp_path / "far", show_progress=False)
    with (tmp_path / "far" / "metrics.csv").open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    vods = [float(r["value"]) for r in rows if r["metric"] == "vod_exact"]
    rels = [float(r["value"]) for r in rows if r["metric"] == "relevance"]
    assert vods and min(vods) > 1e-3  # a gate on the VOD would have asked
    assert rels and max(rels) < 1e-6
    assert _offers(tmp_path / "far") == []
