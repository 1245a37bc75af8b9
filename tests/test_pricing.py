"""Alg. 1's offer: binary search of a scripted mentor's hidden minimum payment θ."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from observer_agent.pricing import OfferBook, PricingConfig

CFG = PricingConfig(rel_tol=0.02, abs_tol=1e-3, min_offer=1e-6)


def _haggle(book: OfferBook, theta: float, ceiling: float, rounds: int) -> list[float | None]:
    """Offer/answer ``rounds`` times against a mentor accepting iff p ≥ θ (key (3, 7))."""
    offers: list[float | None] = []
    for _ in range(rounds):
        p = book.propose(3, 7, ceiling)
        offers.append(p)
        if p is not None:
            book.record(3, 7, p, p >= theta)
    return offers


def test_no_history_offers_the_ceiling() -> None:
    assert OfferBook(CFG).propose(0, 1, 2.5) == 2.5


def test_bisection_by_hand() -> None:
    book = OfferBook(CFG)
    # θ = 0.3, ceiling 1: 1 (accept) → 0.5 (accept) → 0.25 (reject) → 0.375 (accept)
    # → 0.3125 (accept) → 0.28125 (reject) → 0.296875 (reject) → 0.3046875 ...
    offers = _haggle(book, 0.3, 1.0, 8)
    assert offers == [1.0, 0.5, 0.25, 0.375, 0.3125, 0.28125, 0.296875, 0.3046875]
    h = book.history(3, 7)
    assert h.lowest_accepted == 0.3046875
    assert h.highest_rejected == 0.296875
    assert h.accepted == (1.0, 0.5, 0.375, 0.3125, 0.3046875)
    assert h.rejected == (0.25, 0.28125, 0.296875)
    # gap 0.0078 > tol = max(1e-3, 0.02·0.3047 = 0.0061): one more bisection, then stop
    assert book.propose(3, 7, 1.0) == pytest.approx(0.30078125)
    book.record(3, 7, 0.30078125, True)
    assert book.propose(3, 7, 1.0) == 0.30078125  # converged: offer hi
    assert book.propose(3, 7, 0.2) is None  # ceiling below the highest rejected price


def test_converges_from_above_within_tolerance() -> None:
    theta = 0.37
    book = OfferBook(CFG)
    offers = _haggle(book, theta, 1.0, 40)
    assert all(p is not None and p <= 1.0 for p in offers)
    final = offers[-1]
    assert final is not None
    assert theta <= final <= theta + CFG.tolerance(final)
    assert offers[-10:] == [final] * 10  # stable once converged
    # log2(1 / 0.0074) ≈ 7.1: the bracket shrinks within ~9 offers
    assert offers.index(final) <= 10


def test_theta_above_ceiling_gives_up_after_one_rejection() -> None:
    book = OfferBook(CFG)
    assert _haggle(book, 5.0, 2.0, 3) == [2.0, None, None]
    # a larger ceiling later (e.g. regret grew) reopens the search above the old rejection
    p = book.propose(3, 7, 10.0)
    assert p == pytest.approx(6.0)


def test_min_offer() -> None:
    book = OfferBook(PricingConfig(min_offer=0.01))
    assert book.propose(0, 0, 0.0) is None
    assert book.propose(0, 0, 0.005) is None
    assert book.propose(0, 0, -1.0) is None
    book.record(0, 0, 0.012, True)
    # bisection would offer 0.006 < min_offer: offer min_offer instead
    assert book.propose(0, 0, 1.0) == 0.01


def test_keys_are_independent() -> None:
    book = OfferBook(CFG)
    book.record(1, 2, 0.5, False)
    assert book.propose(2, 1, 1.0) == 1.0
    assert book.propose(1, 2, 1.0) == 0.75
    assert list(book.keys()) == [(1, 2)]
    assert len(book) == 1
    assert book.history(9, 9).accepted == ()


def test_rejection_at_or_above_accepted_price_resets_bracket() -> None:
    book = OfferBook(CFG)
    book.record(0, 0, 1.0, True)
    book.record(0, 0, 0.4, False)
    book.record(0, 0, 1.0, False)  # the mentor now wants more than it once accepted
    h = book.history(0, 0)
    assert (h.highest_rejected, h.lowest_accepted, h.resets) == (1.0, None, 1)
    assert h.rejected == (0.4, 1.0)
    assert book.propose(0, 0, 2.0) == 1.5


def test_acceptance_below_rejected_price_resets_bracket() -> None:
    book = OfferBook(CFG)
    book.record(0, 0, 0.5, False)
    book.record(0, 0, 0.9, True)
    book.record(0, 0, 0.3, True)  # cheaper than a price it refused: θ dropped
    h = book.history(0, 0)
    assert (h.highest_rejected, h.lowest_accepted, h.resets) == (None, 0.3, 1)
    assert book.propose(0, 0, 1.0) == 0.15


def test_reconverges_after_theta_rises() -> None:
    book = OfferBook(CFG)
    _haggle(book, 0.4, 1.0, 30)
    offers = _haggle(book, 0.8, 1.0, 30)
    final = offers[-1]
    assert final is not None
    assert 0.8 <= final <= 0.8 + CFG.tolerance(final)
    assert book.history(3, 7).resets >= 1


@settings(max_examples=150, deadline=None)
@given(
    theta=st.floats(1e-3, 10.0),
    ceiling=st.floats(1e-3, 10.0),
    rel_tol=st.floats(0.0, 0.1),
    abs_tol=st.floats(1e-4, 1e-2),
)
def test_search_properties(theta: float, ceiling: float, rel_tol: float, abs_tol: float) -> None:
    cfg = PricingConfig(rel_tol=rel_tol, abs_tol=abs_tol, min_offer=1e-6)
    book = OfferBook(cfg)
    last_rejected = -math.inf
    offers: list[float | None] = []
    for _ in range(60):
        p = book.propose(3, 7, ceiling)
        offers.append(p)
        if p is None:
            continue
        assert 1e-6 <= p <= ceiling
        assert p > last_rejected  # every offer lies above the highest rejected price
        accepted = p >= theta
        if not accepted:
            last_rejected = p
        book.record(3, 7, p, accepted)
    final = offers[-1]
    if theta <= ceiling:
        assert final is not None
        assert theta <= final <= theta + cfg.tolerance(final)
    else:
        assert offers[0] == ceiling
        assert offers[1:] == [None] * 59


@settings(max_examples=100, deadline=None)
@given(
    theta=st.floats(0.01, 5.0),
    ceilings=st.lists(st.floats(0.0, 6.0), min_size=1, max_size=40),
)
def test_varying_ceiling_never_exceeded(theta: float, ceilings: list[float]) -> None:
    book = OfferBook(CFG)
    for c in ceilings:
        p = book.propose(0, 0, c)
        h = book.history(0, 0)
        if p is None:
            # only when the ceiling is too small to offer, or the mentor refused ≥ ceiling
            assert c < CFG.min_offer or (h.highest_rejected is not None and c <= h.highest_rejected)
            continue
        assert CFG.min_offer <= p <= c
        book.record(0, 0, p, p >= theta)
        # a rejection is followed by a strictly higher offer (when one is made)
        if p < theta:
            q = book.propose(0, 0, c)
            assert q is None or q > p


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"rel_tol": -0.1}, "rel_tol"),
        ({"abs_tol": 0.0}, "abs_tol"),
        ({"min_offer": 0.0}, "min_offer"),
        ({"min_offer": math.inf}, "min_offer"),
    ],
)
def test_config_validation(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        PricingConfig(**kwargs)  # type: ignore[arg-type]


def test_record_and_propose_validation() -> None:
    book = OfferBook(CFG)
    with pytest.raises(ValueError, match="price"):
        book.record(0, 0, 0.0, True)
    with pytest.raises(ValueError, match="accepted"):
        book.record(0, 0, 1.0, 1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="s_m"):
        book.record(0, -1, 1.0, True)
    with pytest.raises(ValueError, match="ceiling"):
        book.propose(0, 0, math.nan)


def test_a_prior_so_vague_its_vod_overflows_makes_no_offer(tmp_path: Path) -> None:
    """Settings within their ranges (α just above 1/2, λ tiny, β huge) make the VOD, and so
    the ceiling, infinite: the observer offers nothing that game (metric
    ``ceiling_overflow``), the run completes (it crashed with "ceiling must be finite")."""
    import csv

    from ail.config import parse_experiment
    from ail.session import run_experiment

    text = """
name = "vague"
domain = "maze12"
games = 2
[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
ng_alpha = 0.5000001
ng_lambda = 1e-300
ng_beta = 1e300
[[agents]]
name = "mentor"
kind = "mentor"
"""
    out = tmp_path / "out"
    run_experiment(parse_experiment(text), out, show_progress=False)
    with (out / "metrics.csv").open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["metric"] == "ceiling_overflow"]
    assert [r["value"] for r in rows] == ["1", "1"]
    with (out / "games.csv").open(newline="") as f:
        assert {r["offers"] for r in csv.DictReader(f)} == {"0"}
