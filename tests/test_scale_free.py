"""Scale-free pricing (issue 12.5): rewards ×c give prices ×c and the same decisions.

maze12 is rewritten with every reward (the step reward and the legend's) multiplied by
c = 1, 3, 10 and played by a short fig2b (observer + selfish mentor, δ = 0.7, side
payments only). With ``ng_scale = "domain"`` the normal-gamma prior is in units of the
reward range, so the runs must agree game by game: the same trajectories (start, end,
steps), the same offers accepted and honored, every VOD, price, payment, return and
balance ×c. With the fixed prior (``ng_scale = "fixed"``) the VOD before any
demonstration is the same at every scale, so the scaled domain prices its first
demonstrations too low and the decisions differ. The endowment is money in reward
units, so it is scaled with c too.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from ail.config import parse_experiment
from ail.session import run_experiment
from mdp.domain import load_domain, parse_map
from observer_agent.settings import ObserverSettings
from observer_agent.vod import NormalGamma

MAZE12 = Path(__file__).resolve().parents[1] / "mdp" / "domains" / "maze12.map"
GAMES = 20
SEEDS = (1, 2)
SCALES = (1.0, 3.0, 10.0)
# money and value columns / fields: ×c; every other column must be identical
MONEY = {"env_return", "paid", "received", "net", "cum_net", "balance", "price", "amount"}
VALUE_METRICS = {"vod", "vod_exact", "regret", "ceiling"}
VALUE_MAPS = {"vod", "regret", "relevance"}

EXPERIMENT = """
name = "scale"
domain = "{map}"
games = {games}
seeds = {seeds}
endowment = {endowment!r}
record_games = [{last}]

[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
pricing = "bayes"
delta = 0.7
ng_scale = "{ng_scale}"
{extra}

[[agents]]
name = "mentor"
kind = "mentor"

[[conditions]]
name = "side_payments"
"""


def scaled_map(c: float) -> str:
    """maze12's text with the step reward and every legend reward ×c."""
    text = MAZE12.read_text(encoding="utf-8")

    def times(m: re.Match[str]) -> str:
        return f"{m.group(1)}{float(m.group(2)) * c!r}"

    text = re.sub(r"(step_reward:\s*)(-?[0-9.]+)", times, text)
    return re.sub(r"(reward=)(-?[0-9.]+)", times, text)


def run(
    tmp: Path,
    c: float,
    ng_scale: str,
    *,
    games: int = GAMES,
    seeds: tuple[int, ...] = SEEDS,
    extra: str = "",
    tag: str = "",
) -> Path:
    """The short fig2b on maze12 ×c; the results folder."""
    map_path = tmp / f"maze12_x{c:g}.map"
    map_path.write_text(scaled_map(c), encoding="utf-8")
    cfg = parse_experiment(
        EXPERIMENT.format(
            map=map_path,
            games=games,
            seeds=list(seeds),
            endowment=1000.0 * c,
            last=games - 1,
            ng_scale=ng_scale,
            extra=extra,
        )
    )
    out = tmp / f"{ng_scale}{tag}_x{c:g}"
    run_experiment(cfg, out, show_progress=False)
    return out


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def events(out: Path) -> list[dict[str, Any]]:
    with (out / "events.jsonl").open(encoding="utf-8") as f:
        return [json.loads(line) for line in f]


def assert_scaled(base: Any, other: Any, c: float, money: bool, where: str) -> None:
    """``other`` is ``base`` with every money value ×c and everything else equal."""
    if isinstance(base, dict):
        assert isinstance(other, dict) and base.keys() == other.keys(), where
        for k in base:
            assert_scaled(base[k], other[k], c, money or k in MONEY, f"{where}.{k}")
    elif money and isinstance(base, int | float) and not isinstance(base, bool):
        assert other == pytest.approx(c * base, rel=1e-9, abs=1e-12 * c), where
    else:
        assert other == base, where


@pytest.fixture(scope="module")
def domain_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[float, Path]:
    tmp = tmp_path_factory.mktemp("scale_free")
    return {c: run(tmp, c, "domain") for c in SCALES}


def test_scaled_maps_scale_every_reward() -> None:
    R1 = load_domain(MAZE12).mdp("observer").R
    for c in SCALES:
        R = parse_map(scaled_map(c)).mdp("observer").R
        assert np.allclose(R, c * R1, rtol=1e-15, atol=0.0)


@pytest.mark.parametrize("c", SCALES[1:])
def test_domain_scale_gives_the_same_games_and_prices_times_c(
    domain_runs: dict[float, Path], c: float
) -> None:
    base, other = domain_runs[1.0], domain_runs[c]
    g1, gc = rows(base / "games.csv"), rows(other / "games.csv")
    assert len(g1) == len(gc) == 2 * GAMES * len(SEEDS)
    for r1, rc in zip(g1, gc, strict=True):
        where = f"x{c:g} {r1['seed']}/{r1['game']}/{r1['agent']}"
        for k in r1:  # trajectories (start, end, steps), offers, acceptances: identical
            if k in MONEY:
                assert float(rc[k]) == pytest.approx(c * float(r1[k]), rel=1e-9, abs=1e-9 * c), (
                    f"{where} {k}"
                )
            else:
                assert rc[k] == r1[k], f"{where} {k}"
    e1, ec = events(base), events(other)
    assert len(e1) == len(ec)
    for i, (a, b) in enumerate(zip(e1, ec, strict=True)):
        assert_scaled(a, b, c, False, f"event {i}")
    m1, mc = rows(base / "metrics.csv"), rows(other / "metrics.csv")
    assert len(m1) == len(mc)
    for a, b in zip(m1, mc, strict=True):
        assert (a["seed"], a["game"], a["metric"]) == (b["seed"], b["game"], b["metric"])
        k = c if a["metric"] in VALUE_METRICS else 1.0
        assert float(b["value"]) == pytest.approx(k * float(a["value"]), rel=1e-9, abs=1e-9 * k)
    s1, sc = rows(base / "states.csv"), rows(other / "states.csv")
    assert s1 and len(s1) == len(sc)
    for a, b in zip(s1, sc, strict=True):  # long rows: one per state and map
        for k in a:
            if k == "value" and a["map"] in VALUE_MAPS:
                assert float(b[k]) == pytest.approx(c * float(a[k]), rel=1e-9, abs=1e-9 * c), a
            else:
                assert b[k] == a[k], (k, a)


def test_prior_for_scales_mu0_and_beta_only() -> None:
    R = load_domain(MAZE12).mdp("observer").R
    u = float(R.max() - R.min())
    assert u == pytest.approx(3.04)
    d = ObserverSettings(ng_mu0=-0.25, ng_lambda=2.0, ng_alpha=3.0, ng_beta=0.5)
    assert d.ng_scale == "domain"  # the default
    s = msgspec.structs.replace(d, ng_scale="fixed")
    assert s.prior_for(R) == s.prior  # absolute units
    assert d.prior_for(R) == NormalGamma(-0.25 * u, 2.0, 3.0, 0.5 * u * u)
    cfg, cfg_d = s.pricing_config_for(R), d.pricing_config_for(R)
    assert cfg == s.pricing_config
    assert (cfg_d.abs_tol, cfg_d.min_offer) == (cfg.abs_tol * u, cfg.min_offer * u)
    assert cfg_d.rel_tol == cfg.rel_tol
    flat = np.zeros_like(R)  # no reward range: u = 1
    assert d.prior_for(flat) == s.prior
    assert d.reward_scale(3.0 * R) == pytest.approx(3.0 * u, rel=1e-15)


def test_empirical_prior_is_scale_free_too(tmp_path: Path) -> None:
    """ng_mu0 = "observer" re-centres μ0 on the observer's own (scaled) values."""
    line = 'ng_mu0 = "observer"'
    base, big = (
        run(tmp_path, c, "domain", games=4, seeds=(1,), extra=line, tag="_own") for c in (1.0, 3.0)
    )
    for a, b in zip(rows(base / "metrics.csv"), rows(big / "metrics.csv"), strict=True):
        k = 3.0 if a["metric"] in VALUE_METRICS else 1.0
        assert a["metric"] == b["metric"]
        assert float(b["value"]) == pytest.approx(k * float(a["value"]), rel=1e-9, abs=1e-9 * k)
    assert rows(base / "games.csv")[0]["accepted"] == "1"
    for a, b in zip(rows(base / "games.csv"), rows(big / "games.csv"), strict=True):
        assert (a["end_state"], a["steps"], a["accepted"]) == (
            b["end_state"],
            b["steps"],
            b["accepted"],
        )


def test_domain_scale_buys_demonstrations_at_every_scale(domain_runs: dict[float, Path]) -> None:
    for c, out in domain_runs.items():
        obs = [r for r in rows(out / "games.csv") if r["agent"] == "observer"]
        for seed in SEEDS:
            accepted = sum(int(r["accepted"]) for r in obs if r["seed"] == str(seed))
            assert accepted >= 1, f"x{c:g} seed {seed}: no offer accepted"


def test_fixed_prior_is_not_scale_free(tmp_path: Path) -> None:
    """The paper's absolute prior: at ×10 the first offers (the prior's VOD, the same at
    every scale) are below the mentor's price, so the decisions of ×1 are not reproduced."""
    games = 6
    base_out = run(tmp_path, 1.0, "fixed", games=games, seeds=(1,))
    big_out = run(tmp_path, 10.0, "fixed", games=games, seeds=(1,))

    def accepted(out: Path) -> list[str]:
        return [r["accepted"] for r in rows(out / "games.csv") if r["agent"] == "observer"]

    def first_price(out: Path) -> float:
        return float(
            next(e["event"]["price"] for e in events(out) if e["event"]["type"] == "Offer")
        )

    assert "1" in accepted(base_out)  # ×1 buys a demonstration
    assert accepted(big_out) != accepted(base_out)  # ×10 does not reproduce its decisions
    # the first offer is the prior's VOD, in absolute units: the same at every scale
    assert first_price(big_out) == pytest.approx(first_price(base_out), rel=1e-9)


WALLED_IN = """
name: walled{tag}
failure: 0.15
max_steps: 40
step_reward: -0.05
roles:
    observer expert=none
    mentor   expert=all
legend:
    #  wall
    .  floor
    G  terminal  reward=5.0
    O  start     roles=observer
    A  start     roles=mentor
    u  floor     reward={u}
grid:
    O..#..G
    .#.#.##
    ...A.#u
"""


def test_a_cell_nobody_can_reach_changes_no_price(tmp_path: Path) -> None:
    """u is the reward range over the states the observer can reach: a walled-in cell
    worth 100 (here beside the goal, behind walls) leaves every game, price and payment
    as they are with that cell plain floor (a review saw every price ×19.8)."""
    outs = []
    for tag, u in (("plain", -0.05), ("rich", 100.0)):
        map_path = tmp_path / f"walled_{tag}.map"
        map_path.write_text(WALLED_IN.format(tag=tag, u=u), encoding="utf-8")
        cfg = parse_experiment(EXPERIMENT.format(map=map_path, games=4, seeds=[1],
                                                 endowment=1000.0, last=3,
                                                 ng_scale="domain", extra=""))  # fmt: skip
        run_experiment(cfg, tmp_path / tag, show_progress=False)
        outs.append(tmp_path / tag)
    plain, rich = outs
    assert [e for e in events(plain) if e["event"]["type"] == "Offer"]  # prices were made
    assert rows(rich / "games.csv") == rows(plain / "games.csv")
    assert [e["event"] for e in events(rich)] == [e["event"] for e in events(plain)]
