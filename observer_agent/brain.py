"""The observer part of an agent: imitate, price, offer, honor or cheat.

At the start of a game the observer picks the state each mentor would be asked to
show (its own state s, Alg. 1; with ``target = "goal"`` the goal that mentor has shown
least, ``goal_states``), picks a mentor by the policy regret at that state (Eq. 14;
with ``ask = "learned"`` discounted by how often that mentor has sold, ``p_sell``) —
or, with ``target = "relevance"``, both the state and the mentor by Eq. 15's relevance
(observer_agent.relevance), asking only where the VOD exceeds what it learns alone —
prices the demonstration by the Bayesian VOD (Eq. 7) or the policy regret (Eq. 3) and
offers p = min(VOD(s), E[pay | accept]) (Alg. 1, bisection in ``OfferBook``). At the
end of a game it updates, from its own transitions and every mentor's state history,
its Dirichlet counts, each mentor's own chain P_m and normal-gamma posteriors (Eqs.
8–13), re-plans with the augmented backup over all mentors' follow actions (Eq. 2,
observer_agent.imitation), and pays or cheats on each attested contract as its honesty
strategy says.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from mdp.chain import hitting_probability
from mdp.learner import ModelLearner, tied_actions
from mdp.model import BoolArray, FloatArray, IntArray, reachable
from mdp.solve import evaluate_rows, q_values
from observer_agent.honesty import HonestyStrategy, PaymentContext
from observer_agent.imitation import (
    MentorChain,
    augmented_policy_iteration_many,
    closest_actions,
    infer_actions_from,
    kl_divergences,
    random_action_chain,
)
from observer_agent.pricing import OfferBook
from observer_agent.relevance import most_relevant, own_voi, sample_chain
from observer_agent.settings import ObserverSettings
from observer_agent.vod import (
    StateValuePosteriors,
    bayesian_vod,
    bayesian_vod_exact,
    policy_regret,
    regret_price,
    relevance,
    select_mentor,
)
from protocol.messages import (
    GameEnd,
    Offer,
    OfferReply,
    PublicModel,
    Reason,
    Transfer,
)


def goal_states(model: PublicModel, s: int, live: BoolArray | None = None) -> IntArray:
    """The states an observer at ``s`` may ask to be shown under ``target = "goal"``.

    Alg. 1 buys a visit of the observer's own state s. Where s lies in a region the
    observer already knows (each flags agent starts in its own partition) that shows it
    nothing, and Eq. 15's relevance, P(s | π_m from s_o)·VOD(s), cannot point elsewhere:
    with the mentor's chain estimated from what was seen, it is 0 at every state the
    mentor has not been seen in yet. So the observer asks to be shown its goal: the cells
    where entering pays its best reward (from a live state, whatever flag bits it holds),
    that it can reach from its start, and whose dynamics it does not know a priori (a
    demonstration teaches nothing about rows it knows). Each comes as the state it would
    be in on entering that cell from s (``model.lift``: flag bits set as along a mentor's
    lifted path, so the mentor's
    demonstrations update exactly that state's VOD posterior). Ascending by cell; empty
    when there is no such cell.
    """
    n = model.n_cells
    n_aux = model.n_states // n
    cells = np.arange(n)
    live_aux = [a for a in range(n_aux) if not model.terminal[a * n : (a + 1) * n].all()]
    # R of entering each cell from a live state with flag bits a: R((a | bit(c))·n + c)
    best = np.max([model.R[(a | model.cell_bit) * n + cells] for a in live_aux], axis=0)
    # a cell the observer cannot reach is no goal of its (a walled-in treasure)
    if live is None:  # the states it can reach (an observer keeps them: mdp.model.reachable)
        live = reachable(model.support, model.start_states)
    best[~live.reshape(n_aux, n).any(axis=0)] = -np.inf
    known = model.known_rows.reshape(model.n_actions, n_aux, n).all(axis=(0, 1))
    if not np.isfinite(top := float(best.max())):
        return np.empty(0, dtype=np.int64)
    goal = np.flatnonzero((best >= top - 1e-12 * max(1.0, abs(top))) & ~known)
    return np.array([model.lift(s, int(c)) for c in goal], dtype=np.int64)


class ObserverRole:
    """Everything an observer decides besides its moves (which its learner makes)."""

    def __init__(
        self,
        name: str,
        model: PublicModel,
        learner: ModelLearner,
        honesty: HonestyStrategy,
        settings: ObserverSettings,
        mentors: Sequence[str],
        n_games: int,
    ) -> None:
        self.name = name
        self.model = model
        self.learner = learner
        self.honesty = honesty
        self.settings = settings
        self.mentors = tuple(mentors)
        self.n_games = n_games
        self.chains = {m: MentorChain(model) for m in mentors}
        # the prior and the bisection's tolerances in the domain's reward units (ng_scale),
        # over the states the observer can reach: a walled-in cell's reward values nothing
        self.live = reachable(model.support, model.start_states)
        R_live = model.R[self.live]
        prior, pricing = settings.prior_for(R_live), settings.pricing_config_for(R_live)
        self.posteriors = {m: StateValuePosteriors(model.n_states, prior) for m in mentors}
        self.books = {m: OfferBook(pricing) for m in mentors}
        self.paid_history: dict[str, list[bool]] = {m: [] for m in mentors}
        self._aug_policy: IntArray | None = None
        self._aug_mentors: tuple[str, ...] = ()  # whose follow actions _aug_policy indexes
        self.inferred = {m: np.full(model.n_states, -1, dtype=np.int64) for m in mentors}
        # answers per mentor (ask = "learned"): offers sold, and refused or unanswered
        self.sold = dict.fromkeys(mentors, 0)
        self.unsold = dict.fromkeys(mentors, 0)
        self.metrics: dict[str, float] = {}
        self.game = -1
        self._last_ceiling = 0.0

    # -- pricing (Alg. 1, Eqs. 3, 7, 14) -------------------------------------------

    def observer_values(self, rng: np.random.Generator) -> FloatArray:
        """V̂_o under K models sampled from the Dirichlet counts: shape (K, S) (Eq. 3)."""
        pi, m = self.learner.policy, self.model
        rows = pi * m.n_states + np.arange(m.n_states)  # P_π's rows of T (mdp.model)
        blocks = self.learner.counts.sample_rows(rng, self.settings.regret_models, rows)
        return evaluate_rows(blocks, m.R, m.gamma, pi, m.n_actions)

    def _ceiling(self, mentor: str, s: int, values: FloatArray, rng: np.random.Generator) -> float:
        post = self.posteriors[mentor].posterior(s)
        d = self.settings.delta
        if self.settings.pricing == "regret":
            return float(regret_price(post, values[:, s], d))  # Eq. 3, clamped at 0
        return bayesian_vod(post, d, self.settings.vod_samples, rng)

    def p_sell(self, mentor: str) -> float:
        """Posterior mean of the mentor selling when asked: Beta(1, 1) on sold vs. not."""
        return (1.0 + self.sold[mentor]) / (2.0 + self.sold[mentor] + self.unsold[mentor])

    def _regret(self, mentor: str, s: int, values: FloatArray) -> float:
        post = self.posteriors[mentor].posterior(s)
        return float(policy_regret(post, values[:, s], self.settings.delta))

    def _ask_score(self, mentor: str, s: int, values: FloatArray) -> float:
        """Eq. 14's score of asking ``mentor`` for ``s``: its policy regret there, with
        ``ask = "learned"`` discounted by ``p_sell`` (a negative regret divided by it)."""
        r = self._regret(mentor, s, values)
        if self.settings.ask == "learned":
            p = self.p_sell(mentor)
            r = r * p if r >= 0 else r / p
        return r

    def game_start(
        self, game: int, states: Mapping[str, int], rng: np.random.Generator
    ) -> tuple[Offer, ...]:
        self.game = game
        s = states[self.name]
        only = self.settings.ask_only
        present = [m for m in self.mentors if m in states and (not only or m in only)]
        if not present:
            self.metrics = {}
            return ()
        values = self.observer_values(rng)
        relevant: dict[str, float] = {}
        if self.settings.target == "relevance":
            mentor, target, relevant = self._most_relevant(s, present, values, rng)
        else:
            # the state each mentor would be asked to show; Eq. 14 is evaluated there
            targets = dict.fromkeys(present, s)
            if self.settings.target == "goal":
                goals = goal_states(self.model, s, self.live)
                if goals.size:  # the goal each mentor has demonstrated least (highest VOD)
                    for m in present:
                        vods = self.posteriors[m].vod_exact_all(self.settings.delta, goals)
                        targets[m] = int(goals[int(np.argmax(vods))])
            scores = {m: self._ask_score(m, targets[m], values) for m in present}
            chosen = select_mentor(scores) if len(present) > 1 else present[0]
            assert chosen is not None  # present is non-empty
            mentor, target = chosen, targets[chosen]
        regret_here = self._regret(mentor, s, values)  # the metric: at the observer's state
        s = target
        post = self.posteriors[mentor].posterior(s)
        ceiling = self._ceiling(mentor, s, values, rng)
        self.metrics = {
            "vod": bayesian_vod(post, self.settings.delta, self.settings.vod_samples, rng),
            "vod_exact": bayesian_vod_exact(post, self.settings.delta),
            "regret": regret_here,
            "ceiling": ceiling,
            "demos_at_start": float(self.posteriors[mentor].counts[s]),
            **relevant,
        }
        if relevant and relevant["relevance"] <= relevant["own_voi"]:
            return ()  # it expects to learn as much alone (the paper's §"Relevance")
        rule = self.settings.free_visits
        if rule != "pay":  # the paper's rule computes no h (and records none)
            h = self.free_visit(mentor, s, states[mentor])
            self.metrics["free_visit"] = h
            if rule == "discount":
                ceiling *= 1.0 - h
                self.metrics["ceiling"] = ceiling
            elif h >= 0.5:
                return ()
        if not self.settings.offers:
            return ()
        return self._offer(mentor, s, states[mentor], ceiling, probe=0)

    def _most_relevant(
        self, s: int, present: Sequence[str], values: FloatArray, rng: np.random.Generator
    ) -> tuple[str, int, dict[str, float]]:
        """``target = "relevance"``: the mentor and state of highest relevance (Eq. 15)
        from the observer's state s, each mentor's chain sampled from its Dirichlet
        (observer_agent.relevance); with ``ask = "learned"`` each mentor's relevance is
        weighted by ``p_sell``. Ties: names ascending. Its metrics: the relevance, the
        sampled probability of reaching the state, and what the observer expects to learn
        there alone (``own_voi``; no offer unless the relevance exceeds it: the paper asks
        "if ... the relevance is higher than the VOI of exploring its own actions"; under
        ``ask = "learned"`` the relevance weighted by ``p_sell``, what asking is expected to
        bring). Footnote 2 read as one chain drawn per mentor and decision (Thompson
        sampling: a mentor's unseen states are tried as often as they may be worth it), not
        an average over draws."""
        m = self.model
        eligible = ~m.terminal & ~m.known_rows.reshape(m.n_actions, m.n_states).all(axis=0)
        base = random_action_chain(self.learner.mean_model())
        best: tuple[float, str, int, float] = (-1.0, present[0], s, 1.0)
        for name in sorted(present):
            P = sample_chain(self.chains[name].counts(), base, self.settings.relevance_prior, rng)
            vod = self.posteriors[name].vod_exact_all(self.settings.delta)
            target, rel, reach = most_relevant(P, s, vod, m.gamma, eligible)
            if self.settings.ask == "learned":
                rel *= self.p_sell(name)
            if target >= 0 and rel > best[0]:
                best = (rel, name, target, reach)
        rel, name, target, reach = best
        own = float(own_voi(values[:, [target]], self.settings.delta)[0])
        return name, target, {"relevance": max(rel, 0.0), "reach": reach, "own_voi": own}

    def free_visit(self, mentor: str, s: int, s_m: int) -> float:
        """h: the probability that ``mentor``'s own route visits s this game anyway, by
        its estimated chain P_m (what the observer has seen it do; 0 where it has not been
        seen) from its current cell, within the game's step limit. The mentor's state is
        taken into the observer's space at its cell with s's flag bits."""
        n = self.model.n_cells
        start = (s // n) * n + s_m % n
        P_m = self.chains[mentor].chain()
        h = hitting_probability(P_m, [s], horizon=self.model.max_steps)
        return float(min(1.0, max(0.0, h[start])))

    def _offer(
        self, mentor: str, s: int, s_m: int, ceiling: float, probe: int
    ) -> tuple[Offer, ...]:
        if not math.isfinite(ceiling):  # a prior so vague its VOD overflows prices nothing
            self.metrics["ceiling_overflow"] = 1.0
            return ()
        price = self.books[mentor].propose(s, s_m, ceiling)
        if price is None:
            return ()
        self._last_ceiling = ceiling
        cid = f"{self.name}:g{self.game}-{mentor}-p{probe}"  # the world requires "<name>:"
        cell = self.model.cell_of(s)
        return (Offer(cid, self.game, self.name, mentor, s, cell, s_m, float(price), probe),)

    def offer_answered(self, reply: OfferReply) -> tuple[Offer, ...]:
        """Learn the price from one answer; after ``price_too_low``, maybe probe higher."""
        offer = reply.offer
        book = self.books.get(offer.mentor)
        if book is None:
            return ()
        if reply.accepted:
            book.record(offer.s, offer.s_m, offer.price, True)
            self.sold[offer.mentor] += 1
            return ()
        if reply.reason is not Reason.PRICE_TOO_LOW:
            self.unsold[offer.mentor] += 1
            return ()  # distrust, busy, a timeout: nothing learnt about the price
        book.record(offer.s, offer.s_m, offer.price, False)
        more: tuple[Offer, ...] = ()
        if offer.probe + 1 < self.settings.probes:
            more = self._offer(
                offer.mentor, offer.s, offer.s_m, self._last_ceiling, offer.probe + 1
            )
        if not more:  # a refusal the observer does not answer with a higher probe
            self.unsold[offer.mentor] += 1
        return more

    # -- learning at the end of a game ------------------------------------------------

    def learn(self, msg: GameEnd) -> None:
        """Imitation data and VOD posteriors from every mentor's state history."""
        m = self.model
        for mentor in self.mentors:
            h = msg.histories.get(mentor)
            if not h:
                continue
            self.chains[mentor].observe(h)
            own_path = self._lift_path(h)
            self.posteriors[mentor].update_from_history(own_path, m.R, m.gamma)

    def _lift_path(self, mentor_states: Sequence[int]) -> IntArray:
        """A mentor's path as the states the observer would have been in along it.

        It ends at the first state terminal for the observer: its game would end there,
        so what the mentor does afterwards is no sample of V_m (walking on, the lifted
        path would collect the observer's goal reward again at every step).
        """
        m = self.model
        cells = np.asarray(mentor_states, dtype=np.int64) % m.n_cells
        out = np.empty(cells.size, dtype=np.int64)
        s = m.lift(0, int(cells[0]))  # state 0 holds no flags
        out[0] = s
        for i in range(1, cells.size):
            if m.terminal[s]:
                return out[:i]
            s = m.lift(s, int(cells[i]))
            out[i] = s
        return out

    def replan(self) -> None:
        """Policy iteration with the augmented backup (Eq. 2) over every mentor seen:
        one follow action per mentor, each executed as that mentor's inferred action."""
        learner = self.learner
        active = tuple(m for m in self.mentors if self.chains[m].histories)
        if not (self.settings.imitate and active):
            learner.replan()
            return
        tau_hat = learner.mean_model()
        c = self.settings.mentor_prior
        base = random_action_chain(tau_hat) if c > 0 else None
        follows, kls = [], []
        for m in active:
            chain = self.chains[m]
            P_m = chain.chain()
            seen = chain.seen()
            # what following is worth (Eq. 2) under the prior; which action the mentor
            # took (the KL below) from what was seen
            P_follow = chain.chain(c, base) if base is not None else P_m
            follows.append((P_follow, seen))
            kl = kl_divergences(P_m, tau_hat)
            kls.append(kl)
            self.inferred[m] = infer_actions_from(kl, seen)
        policy0 = self._warm_start(active)
        policy, V = augmented_policy_iteration_many(
            tau_hat, follows, learner.R, learner.gamma, policy0=policy0
        )
        self._aug_policy, self._aug_mentors = policy, active
        A = learner.n_actions
        follow = policy >= A
        k = np.where(follow, policy - A, 0)  # whose follow action (where following)
        inferred = np.stack([self.inferred[m] for m in active])
        learner.policy = np.where(follow, inferred[k, np.arange(k.size)], policy).astype(np.int64)
        learner.V = V
        # equally good choices: among own actions where acting alone, among the actions
        # that explain the followed mentor equally well (KL ties) where following
        own = tied_actions(q_values(tau_hat, learner.R, learner.gamma, V))
        closest = np.stack([closest_actions(kl) for kl in kls])  # (K, S, A)
        choices = np.where(follow[:, None], closest[k, np.arange(k.size)], own)
        learner.set_choices(choices)
        self.metrics["follow_states"] = float(follow.sum())

    def _warm_start(self, active: tuple[str, ...]) -> IntArray | None:
        """The last augmented policy with its follow actions renumbered for ``active``
        (a mentor seen for the first time shifts the indices of those after it)."""
        old = self._aug_policy
        if old is None or active == self._aug_mentors:
            return old
        A = self.learner.n_actions
        where = {m: A + i for i, m in enumerate(active)}
        remap = np.array([where[m] for m in self._aug_mentors], dtype=np.int64)
        return np.where(old >= A, remap[np.maximum(old - A, 0)], old).astype(np.int64)

    # -- honor or cheat ---------------------------------------------------------------

    def payments(self, msg: GameEnd, rng: np.random.Generator) -> tuple[Transfer, ...]:
        due = {a.contract_id for a in msg.attested}
        out = []
        for c in msg.contracts:
            if c.observer != self.name or c.contract_id not in due:
                continue
            post = self.posteriors[c.mentor].posterior(c.s) if c.mentor in self.posteriors else None
            value = bayesian_vod_exact(post, self.settings.delta) if post else 0.0
            history = self.paid_history.setdefault(c.mentor, [])
            ctx = PaymentContext(msg.game, self.n_games, c.price, value, tuple(history))
            pay = self.honesty.will_pay(ctx, rng)
            history.append(pay)
            if pay:
                out.append(Transfer(c.contract_id, self.name, c.mentor, c.price))
        return tuple(out)

    # -- per-state maps (fig3) --------------------------------------------------------

    def state_maps(self, rng: np.random.Generator, start: int) -> dict[str, FloatArray]:
        """VOD, policy regret, relevance (Eq. 15), the inferred mentor action and the
        observer's own greedy action (its learned route, drawn on the map figure) per state;
        with no mentor to watch (a condition made every other agent an observer), the
        greedy action alone."""
        m = self.model
        action = np.array(
            [self.learner.greedy_action(s) for s in range(m.n_states)], dtype=np.float64
        )
        if not self.mentors:
            return {"action": action}
        mentor = self.mentors[0]
        post = self.posteriors[mentor]
        vod = post.vod_exact_all(self.settings.delta)
        values = self.observer_values(rng)
        means = post.means()
        regret = np.asarray(policy_regret(means, values, self.settings.delta), dtype=np.float64)
        chain = self.chains[mentor]
        P_m = chain.chain()
        reach = np.zeros(m.n_states)
        seen_any = np.flatnonzero(np.asarray(chain.counts().sum(axis=0)).ravel() > 0)
        for s in np.union1d(seen_any, [start]):
            reach[s] = hitting_probability(P_m, int(s))[start]
        return {
            "vod": vod,
            "regret": regret,
            "relevance": relevance(reach, vod),
            "mentor_reach": reach,
            "demos": np.asarray(post.counts, dtype=np.float64),
            "mentor_action": self.inferred[mentor].astype(np.float64),
            "action": action,
        }
