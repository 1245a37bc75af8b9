"""One model per mentor (issue 10.1) and whom to ask (``observer.ask``, issue 10.2).

Two mentors demonstrate different paths on a hand-made corridor: each mentor's chain
holds only its own transitions, and the augmented backup (Eq. 2 over every mentor's
follow action, observer_agent.imitation) follows the mentor whose path is better. Then a
small experiment with a mentor that ignores offers and one that sells: Eq. 14 alone
keeps asking the one that ignores; ``ask = "learned"`` moves to the one that sells.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from agent.brain import Agent, build_agent
from ail.config import ConfigError, parse_experiment
from ail.session import run_experiment, welcomes
from mdp.domain import load_domain
from mdp.model import stack
from observer_agent.brain import ObserverRole
from observer_agent.imitation import augmented_policy_iteration_many
from protocol.messages import GameEnd, Offer, OfferReply, Reason

N, S_, E, W = 0, 1, 2, 3  # ACTIONS = ("N", "S", "E", "W")
A = 4
GAMMA = 0.95
STEP = -0.04

CORRIDOR = """\
name: fork
description:
    A corridor with a terminal at each end; O is where everyone starts.
failure: 0.0
step_reward: -0.04
roles:
    observer  expert=none
    mentor    expert=all
legend:
    .  floor
    T  terminal  reward=1.0
    O  start     roles=all
grid:
    {row}
"""

EXPERIMENT = """
name = "t"
domain = "{domain}"
games = {games}
seeds = [1]
[[agents]]
name = "observer"
kind = "observer"
[[agents]]
name = "left"
kind = "mentor"
role = "mentor"
[[agents]]
name = "right"
kind = "mentor"
role = "mentor"
"""


def observer(tmp: Path, row: str) -> ObserverRole:
    """The observer of a welcomed agent on the corridor ``row``, that has tried every
    move of every live cell 10 times (so that τ̂ tells the actions apart)."""
    path = tmp / "fork.map"
    path.write_text(CORRIDOR.format(row=row), encoding="utf-8")
    cfg = parse_experiment(EXPERIMENT.format(domain=path, games=1))
    agent = build_agent(cfg.agents[0])
    assert isinstance(agent, Agent)
    agent.welcome(welcomes(cfg, load_domain(path), cfg.agents, "t", 1)["observer"])
    obs = agent.observer
    assert obs is not None and obs.mentors == ("left", "right")
    n = len(row)
    for s in range(1, n - 1):  # cells 0 and n-1 are the terminals
        for a, nxt in ((N, s), (S_, s), (E, s + 1), (W, s - 1)):
            agent.learner.counts.observe_many(np.full(10, s), np.full(10, a), np.full(10, nxt))
    return obs


def histories(start: int, n: int) -> dict[str, tuple[int, ...]]:
    """Left walks from ``start`` to cell 0, right to cell n-1."""
    return {"left": tuple(range(start, -1, -1)), "right": tuple(range(start, n))}


@pytest.mark.parametrize(
    ("row", "better", "step"),
    [("T...O.T", "right", E), ("T.O...T", "left", W)],  # the nearer terminal wins
)
def test_each_mentor_has_its_own_chain_and_the_better_path_is_followed(
    tmp_path: Path, row: str, better: str, step: int
) -> None:
    obs = observer(tmp_path, row)
    n, o = len(row), row.index("O")
    h = histories(o, n)
    obs.learn(GameEnd("t", 0, {**h, "observer": (o,)}, {}))
    obs.learn(GameEnd("t", 1, {"left": h["left"]}, {}))  # left seen twice, right once
    # each chain holds only its own mentor's moves (none out of a terminal)
    left = np.zeros((n, n))
    for s in range(o, 0, -1):
        left[s, s - 1] = 2.0
    right = np.zeros((n, n))
    for s in range(o, n - 1):
        right[s, s + 1] = 1.0
    assert np.array_equal(obs.chains["left"].counts().toarray(), left)
    assert np.array_equal(obs.chains["right"].counts().toarray(), right)
    assert obs.chains["left"].chain().toarray()[o, o - 1] == 1.0  # not ½ left, ½ right
    obs.replan()
    assert obs.inferred["left"][o] == W and obs.inferred["right"][o] == E
    assert obs.inferred["left"][o + 1] == -1 and obs.inferred["right"][o - 1] == -1
    # along the better mentor's path to its terminal: follow it (action A + its index),
    # executed as its inferred action; V is that deterministic path's return
    k = obs.mentors.index(better)
    path = list(h[better][:-1])
    policy = obs._aug_policy
    assert policy is not None
    assert [int(policy[s]) for s in path] == [A + k] * len(path)
    assert [int(obs.learner.policy[s]) for s in path] == [step] * len(path)
    steps = len(path)  # moves from O to the terminal
    v = sum(STEP * GAMMA**i for i in range(steps)) + GAMMA**steps * 1.0
    assert obs.learner.V[o] == pytest.approx(v, abs=1e-12)
    assert obs.metrics["follow_states"] >= len(path)


def test_augmented_backup_of_two_mentors_matches_value_iteration() -> None:
    """Eq. 2 with a max over mentors (imitation's docstring), on a 5-state line.

    States 0..4, terminals 0 (R = 0.9) and 4 (R = 1), step −0.05, γ = 0.9. Both of the
    observer's actions stay put; mentor a was seen 2→1→0, mentor b 1→2→3→4. By hand,
    from the terminals inward: V(3) = −0.05 + 0.9·1 = 0.85 (b); V(2) = −0.05 + 0.9·0.85
    = 0.715 (b; a would give −0.05 + 0.9·V(1) = 0.634); V(1) = −0.05 + 0.9·0.9 = 0.76
    (a; b would give −0.05 + 0.9·0.715 = 0.5935). Plain value iteration on the max of
    all backups must agree.
    """
    S, g = 5, 0.9
    R = np.array([0.9, -0.05, -0.05, -0.05, 1.0])
    P = np.zeros((2, S, S))
    for s in range(1, 4):
        P[0, s, s] = P[1, s, s] = 1.0
    Pa, Pb = np.zeros((S, S)), np.zeros((S, S))
    Pa[2, 1] = Pa[1, 0] = 1.0
    Pb[1, 2] = Pb[2, 3] = Pb[3, 4] = 1.0
    sa = np.array([False, True, True, False, False])
    sb = np.array([False, True, True, True, False])
    mentors = [(sp.csr_array(Pa), sa), (sp.csr_array(Pb), sb)]
    pol, V = augmented_policy_iteration_many(stack(P), mentors, R, g)
    assert pytest.approx([0.9, 0.76, 0.715, 0.85, 1.0], abs=1e-12) == V
    assert list(pol[1:4]) == [2, 3, 3]  # 2 = follow a, 3 = follow b
    ref = np.zeros(S)
    live = np.array([False, True, True, True, False])
    for _ in range(3000):
        own = np.max([P[a] @ ref for a in range(2)], axis=0)
        fa = np.where(sa, Pa @ ref, -np.inf)
        fb = np.where(sb, Pb @ ref, -np.inf)
        ref = R + g * np.where(live, np.maximum(own, np.maximum(fa, fb)), 0.0)
    assert pytest.approx(ref, abs=1e-9) == V


# ------------------------------------------------------------------ whom to ask

POCKET = """\
name: pocket
description:
    The observer starts in a pocket above a corridor the mentors walk straight along;
    neither passes it unless paid to.
failure: 0.0
step_reward: -0.04
roles:
    observer  expert=none
    mentor    expert=all
legend:
    #  wall
    .  floor
    T  terminal  reward=1.0
    O  start     roles=observer
    M  start     roles=mentor
grid:
    ##O####
    M.....T
"""

ASK = """
name = "ask"
domain = "{domain}"
games = {games}
seeds = [1]

[[agents]]
name = "observer"
kind = "observer"
[agents.observer]
delta = 0.7

[[agents]]
name = "amy"
kind = "mentor"
role = "mentor"
[agents.mentor]
responds = false

[[agents]]
name = "bob"
kind = "mentor"
role = "mentor"

[[conditions]]
name = "regret"

[[conditions]]
name = "learned"
[conditions.agents.observer]
observer.ask = "learned"
"""


def test_learned_ask_leaves_a_mentor_that_never_sells(tmp_path: Path) -> None:
    """amy ignores every offer, bob sells. Neither passes the observer's start, so Eq. 14
    ties between them every game and picks amy (names ascending): under ``regret``
    every offer goes to her. Under ``learned`` her refusal discounts her (p_sell = 1/3
    after one), the observer asks bob from game 1 on and buys his demonstrations."""
    path = tmp_path / "pocket.map"
    path.write_text(POCKET, encoding="utf-8")
    games = 6
    cfg = parse_experiment(ASK.format(domain=path, games=games))
    run_experiment(cfg, tmp_path / "out", show_progress=False)
    offers: dict[str, list[str]] = {"regret": [], "learned": []}
    answers: dict[str, dict[str, Reason]] = {"regret": {}, "learned": {}}
    mentor_of: dict[str, str] = {}
    for line in (tmp_path / "out" / "events.jsonl").read_text(encoding="utf-8").splitlines():
        rec = json.loads(line)
        e = rec["event"]
        if e["type"] == "Offer" and e["probe"] == 0:
            offers[rec["condition"]].append(e["mentor"])
        if e["type"] == "Offer":
            mentor_of[e["contract_id"]] = e["mentor"]
        if e["type"] == "Answer":
            answers[rec["condition"]][e["contract_id"]] = Reason(e["reason"])
    assert offers["regret"] == ["amy"] * games
    assert set(answers["regret"].values()) == {Reason.IGNORES_OFFERS}
    assert offers["learned"][0] == "amy"
    assert offers["learned"][1:3] == ["bob", "bob"]  # moved within a few games
    bought = [c for c, r in answers["learned"].items() if r is Reason.ACCEPTED]
    assert bought and all(mentor_of[c] == "bob" for c in bought)


def test_ask_only_restricts_offers_but_not_what_is_watched(tmp_path: Path) -> None:
    """``observer.ask_only = ["bob"]``: Eq. 14 would pick amy (the tie, names ascending),
    but she is not askable, so every offer goes to bob; amy's path is still learnt from
    (her chain holds her transitions)."""
    path = tmp_path / "pocket.map"
    path.write_text(POCKET, encoding="utf-8")
    text = ASK.format(domain=path, games=3) + (
        '\n[[conditions]]\nname = "only_bob"\n[conditions.agents.observer]\n'
        'observer.ask_only = ["bob"]\n'
    )
    run_experiment(parse_experiment(text), tmp_path / "out", show_progress=False)
    offers = [
        (rec["condition"], rec["event"]["mentor"])
        for rec in map(json.loads, (tmp_path / "out" / "events.jsonl").read_text().splitlines())
        if rec["event"]["type"] == "Offer"
    ]
    assert [m for c, m in offers if c == "only_bob"] == ["bob"] * 3
    assert [m for c, m in offers if c == "regret"] == ["amy"] * 3


def test_ask_only_names_must_be_mentors(tmp_path: Path) -> None:
    text = ASK.format(domain=tmp_path / "x.map", games=1) + (
        '\n[[conditions]]\nname = "bad"\n[conditions.agents.observer]\n'
        'observer.ask_only = ["observer", "zed"]\n'
    )
    with pytest.raises(ConfigError, match=r"conditions\[2\]\.agents\.observer\.observer\.ask_only: "
                       r"expected names of the mentors of condition 'bad' \['amy', 'bob'\] "
                       r"\(not the agent's own\), got "
                       r"\['observer', 'zed'\]"):  # fmt: skip
        parse_experiment(text)


def test_p_sell_counts_refusals_but_not_a_price_too_low_answered_by_a_probe(
    tmp_path: Path,
) -> None:
    obs = observer(tmp_path, "T...O.T")
    obs.settings = type(obs.settings)(probes=2)  # may bisect once after price_too_low
    assert obs.p_sell("left") == pytest.approx(0.5)  # Beta(1, 1)

    def reply(probe: int, accepted: bool, reason: Reason) -> OfferReply:
        o = Offer(f"c{probe}", 0, "observer", "left", 4, 4, 4, 1.0, probe)
        return OfferReply(o, accepted, reason)

    obs.game = 0
    obs._last_ceiling = 2.0
    raised = obs.offer_answered(reply(0, False, Reason.PRICE_TOO_LOW))
    assert len(raised) == 1 and raised[0].price > 1.0  # probed higher: not counted
    assert obs.p_sell("left") == pytest.approx(0.5)
    assert obs.offer_answered(reply(1, False, Reason.PRICE_TOO_LOW)) == ()  # last probe
    assert obs.p_sell("left") == pytest.approx(1 / 3)
    for reason in (Reason.IGNORES_OFFERS, Reason.TIMEOUT, Reason.DISTRUST):
        obs.offer_answered(reply(0, False, reason))
    assert obs.p_sell("left") == pytest.approx(1 / 6)
    obs.offer_answered(reply(0, True, Reason.ACCEPTED))
    assert obs.p_sell("left") == pytest.approx(2 / 7)
    assert obs.p_sell("right") == pytest.approx(0.5)


def test_warm_start_renumbers_follow_actions_when_a_mentor_is_first_seen(
    tmp_path: Path,
) -> None:
    obs = observer(tmp_path, "T...O.T")
    h = histories(4, 7)
    obs.learn(GameEnd("t", 0, {"right": h["right"]}, {}))
    obs.replan()  # only right seen: its follow is action A + 0
    old = obs._aug_policy
    assert old is not None and int(old[4]) == A
    warm = obs._warm_start(("left", "right"))  # left sorts first: right becomes A + 1
    assert warm is not None
    assert np.array_equal(warm, np.where(old == A, A + 1, old))
    obs.learn(GameEnd("t", 1, {"left": h["left"]}, {}))
    obs.replan()
    assert obs._aug_policy is not None and int(obs._aug_policy[4]) == A + 1
    assert int(obs.learner.policy[4]) == E


def test_eq14_is_evaluated_at_the_goal_offered_not_at_the_start(tmp_path: Path) -> None:
    """Black (test_goal_target's map) asks one of two white mentors for its goal, state
    29. amy's posterior mean of V_m is higher at black's start (state 1), bob's at the
    goal: the regret at the start would pick amy, the regret at the goal picks bob."""
    from test_goal_target import TINY

    path = tmp_path / "tiny.map"
    path.write_text(TINY, encoding="utf-8")
    text = """
name = "t"
domain = "{domain}"
games = 2
[[agents]]
name = "black"
kind = "observer"
[agents.observer]
target = "goal"
[[agents]]
name = "amy"
kind = "mentor"
role = "white"
[[agents]]
name = "bob"
kind = "mentor"
role = "white"
"""
    cfg = parse_experiment(text.format(domain=path))
    agent = build_agent(cfg.agents[0])
    assert isinstance(agent, Agent)
    agent.welcome(welcomes(cfg, load_domain(path), cfg.agents, "t", 1)["black"])
    obs = agent.observer
    assert obs is not None
    start, goal = 1, 29
    obs.posteriors["amy"].mu0[[start, goal]] = [5.0, 0.0]
    obs.posteriors["bob"].mu0[[start, goal]] = [0.0, 5.0]
    values = obs.observer_values(np.random.default_rng(1))
    assert obs._regret("amy", start, values) > obs._regret("bob", start, values)
    assert obs._regret("amy", goal, values) < obs._regret("bob", goal, values)
    rng = np.random.default_rng(0)
    (offer,) = obs.game_start(0, {"black": start, "amy": 3, "bob": 3}, rng)
    assert (offer.mentor, offer.s) == ("bob", goal)
