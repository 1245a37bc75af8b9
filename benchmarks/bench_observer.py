"""Where an observer's (and a mentor's) work per game goes, each against one plain policy
evaluation of the same model, measured in the same run (issue 14).

On maze12 (``mdp.domain.load_domain("maze12")``), after ``games`` games of evidence drawn
with a seeded ``numpy.random.Generator``: the mentor's optimal-policy histories, the
observer's own ε-greedy transitions. Then, timed (median of repeats) as an observer and a
mentor do them once a game with the default settings:

- ``policy evaluation``: ``mdp.solve.policy_evaluation`` of the observer's policy on τ̂
  (the baseline: 1×);
- ``end-of-game policy iteration``: Eq. 2's ``augmented_policy_iteration`` on τ̂ and the
  mentor chain, warm-started from the previous game's policy;
- ``Dirichlet model sampling``: ``SparseDirichlet.sample_rows`` of K models' policy rows
  (``regret_models``; every variate drawn, as ``sample`` draws them);
- ``K-model regret``: ``evaluate_rows`` of the K models and ``policy_regret`` (Eq. 3);
- ``VOD``: one history absorbed into the posteriors, the Monte Carlo VOD (``vod_samples``)
  and the exact one at the start state (Alg. 1, Eqs. 7-14);
- ``KL inference``: ``kl_divergences`` and ``infer_actions_from`` (the mentor's action);
- ``mentor's Alg. 2 re-plan``: ``mentor_agent.acceptance.decide`` for one offer (two-phase
  MDP, policy iteration, rollouts).

Run: ``.venv/bin/python benchmarks/bench_observer.py [--games 20] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # runnable as a script

from mdp.domain import load_domain
from mdp.learner import ModelLearner
from mdp.model import IntArray, Transitions
from mdp.solve import evaluate_rows, policy_evaluation, solve_policy_iteration
from mentor_agent.acceptance import decide
from mentor_agent.settings import MentorSettings
from observer_agent.imitation import (
    MentorChain,
    augmented_policy_iteration,
    infer_actions_from,
    kl_divergences,
)
from observer_agent.settings import ObserverSettings
from observer_agent.vod import (
    StateValuePosteriors,
    bayesian_vod,
    bayesian_vod_exact,
    policy_regret,
)
from world_server.join import public_model

DOMAIN = "maze12"
GAMMA = 0.95
MAX_STEPS = 150
PRICE = 0.5  # the offer's price in the mentor's Alg. 2 (reward units)
BASELINE = "policy evaluation"


def timed(fn: Callable[[], object], budget: float = 0.3, max_runs: int = 200) -> float:
    """Median seconds of ``fn``: at least 3 runs, more while within ``budget`` seconds."""
    times: list[float] = []
    while len(times) < 3 or (sum(times) < budget and len(times) < max_runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def rollout(
    T: Transitions, policy: IntArray, s0: int, terminal: np.ndarray, rng: np.random.Generator
) -> tuple[IntArray, IntArray]:
    """One game of ``policy`` on the true ``T`` from ``s0``: its states and actions."""
    S = T.shape[1]
    states, actions = [s0], []
    s = s0
    for _ in range(MAX_STEPS):
        if terminal[s]:
            break
        a = int(policy[s])
        row = a * S + s
        lo, hi = T.indptr[row], T.indptr[row + 1]
        s = int(rng.choice(T.indices[lo:hi], p=T.data[lo:hi]))
        states.append(s)
        actions.append(a)
    return np.array(states, dtype=np.int64), np.array(actions, dtype=np.int64)


def measure(games: int = 20, seed: int = 0) -> dict[str, Any]:
    """Seconds of each piece of one game's work, and its ratio to one policy evaluation."""
    rng = np.random.default_rng(seed)
    domain = load_domain(DOMAIN)
    obs_role, mentor_role = domain.roles[0], domain.roles[-1]
    om = public_model(domain, obs_role, gamma=GAMMA, max_steps=MAX_STEPS)
    mm = public_model(domain, mentor_role, gamma=GAMMA, max_steps=MAX_STEPS)
    true_o, true_m = domain.mdp(obs_role), domain.mdp(mentor_role)
    settings, msettings = ObserverSettings(), MentorSettings()
    learner = ModelLearner(support=om.support, R=om.R, terminal=om.terminal, gamma=GAMMA)
    mentor = ModelLearner(
        support=mm.support, R=mm.R, terminal=mm.terminal, gamma=GAMMA,
        known=mm.known, known_rows=mm.known_rows,
    )  # fmt: skip
    mentor.replan()
    chain = MentorChain(om)
    post = StateValuePosteriors(om.n_states, settings.prior_for(om.R))
    optimal, _ = solve_policy_iteration(true_m.T, true_m.R, GAMMA)
    s0 = int(om.start_states[0])
    history: IntArray = np.zeros(1, dtype=np.int64)
    for _ in range(games):  # the evidence of ``games`` games
        history, _a = rollout(true_m.T, optimal, int(mm.start_states[0]), mm.terminal, rng)
        chain.observe(history.tolist())
        post.update_from_history(history % om.n_cells, om.R, GAMMA)
        own = np.where(rng.random(om.n_states) < 0.05, rng.integers(0, 4, om.n_states),
                       learner.policy)  # fmt: skip
        states, actions = rollout(true_o.T, own, s0, om.terminal, rng)
        learner.counts.observe_many(states[:-1], actions, states[1:])
        learner.replan()
    tau_hat = learner.mean_model()
    P_m, seen = chain.chain(), chain.seen()
    policy0, _V = augmented_policy_iteration(tau_hat, P_m, seen, om.R, GAMMA)
    pi = learner.policy
    K, d = settings.regret_models, settings.delta
    rows = pi * om.n_states + np.arange(om.n_states)
    models = learner.counts.sample_rows(rng, K, rows)
    target = (np.arange(mm.n_states) % mm.n_cells) == int(history[len(history) // 2] % mm.n_cells)

    def regret() -> None:
        values = evaluate_rows(models, om.R, GAMMA, pi, om.n_actions)
        policy_regret(post.means(), values, d)

    def vod() -> None:
        post.update_from_history(history % om.n_cells, om.R, GAMMA)
        p = post.posterior(s0)
        bayesian_vod(p, d, settings.vod_samples, rng)
        bayesian_vod_exact(p, d)

    def kl() -> None:
        infer_actions_from(kl_divergences(P_m, tau_hat), seen)

    def alg2() -> None:
        decide(
            mentor.mean_model(), mm.R, GAMMA, target, PRICE, int(mm.start_states[0]),
            horizon=MAX_STEPS, mode=msettings.acceptance, fraction=msettings.accept_fraction,
            n_rollouts=msettings.rollouts, rng=rng, policy0=mentor.policy,
        )  # fmt: skip

    pieces: dict[str, Callable[[], object]] = {
        BASELINE: lambda: policy_evaluation(tau_hat, om.R, GAMMA, pi),
        "end-of-game policy iteration (Eq. 2, warm)": lambda: augmented_policy_iteration(
            tau_hat, P_m, seen, om.R, GAMMA, policy0=policy0
        ),
        f"Dirichlet model sampling (K = {K})": lambda: learner.counts.sample_rows(rng, K, rows),
        f"K-model regret (K = {K}, Eq. 3)": regret,
        f"VOD ({settings.vod_samples} samples + exact, one history absorbed)": vod,
        "KL inference of the mentor's actions": kl,
        f"mentor's Alg. 2 re-plan ({msettings.acceptance}, {msettings.rollouts})": alg2,
    }
    seconds = {name: timed(fn) for name, fn in pieces.items()}
    base = seconds[BASELINE]
    return {
        "domain": DOMAIN,
        "states": om.n_states,
        "nonzeros": int(sp.csr_array(tau_hat).nnz),
        "games": games,
        "seed": seed,
        "seconds": seconds,
        "ratios": {name: s / base for name, s in seconds.items()},
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--games", type=int, default=20, help="games of evidence before timing")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    out = measure(args.games, args.seed)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{out['domain']}: {out['states']} states, after {out['games']} games")
    for name, s in out["seconds"].items():
        print(f"  {name:<62}{s * 1e3:>9.3f} ms {out['ratios'][name]:>8.1f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main())
