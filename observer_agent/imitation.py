"""Implicit imitation (Price & Boutilier): learning from mentors' states alone.

The observer sees mentors' state histories, never their actions. From them it builds,
for each mentor m, the mentor's Markov chain P_m(s'|s) (maximum likelihood over every
observed transition of that mentor, in the observer's own state space; one
:class:`MentorChain` per mentor, never a pool of several), plans with the augmented
backup of Eq. 2 — policy iteration over A ∪ {follow-m : m a mentor}, where follow-m
exists only at states mentor m was seen leaving — and, where following m is best,
executes m's inferred action â_m(s) = argmin_a KL(P_m(·|s) ‖ τ̂(·|s, a)).

With several mentors this is the extension the paper leaves to future work: the
backup takes the best of the observer's own actions and of every mentor's follow
action,

    V(s) = R(s) + γ · max{ max_a Σ_s' τ̂(s'|s, a) V(s'),  max_m Σ_s' P_m(s'|s) V(s') },

the inner max over m running over the mentors seen leaving s. With one mentor it is
Eq. 2 itself. Ties go to the lowest action index: own actions before any follow, and
among mentors to the first in the order given (the observer passes them sorted by name).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from mdp.model import FloatArray, IntArray, Transitions
from mdp.solve import solve_policy_iteration
from protocol.messages import PublicModel

KL_FLOOR = 1e-12  # τ̂ probability assumed for a successor τ̂ deems impossible


class MentorChain:
    """Counts of observed mentor transitions, lifted into the observer's state space."""

    def __init__(self, model: PublicModel) -> None:
        self.model = model
        self.n_states = model.n_states
        self._rows: list[IntArray] = []
        self._cols: list[IntArray] = []
        self._counts: Transitions = sp.csr_array((self.n_states, self.n_states))
        self._dirty = False
        self.histories = 0

    def observe(self, mentor_states: Sequence[int]) -> None:
        """Add one mentor history (the mentor's own state indices, any role).

        A mentor transition between cells c → c' says, for every flag combination the
        observer could hold, that (c, aux) leads to lift((c, aux), c'): flags do not
        change how the grid moves, only the observer's rewards.
        """
        m = self.model
        cells = np.asarray(mentor_states, dtype=np.int64) % m.n_cells
        if cells.size < 2:
            return
        src, dst = cells[:-1], cells[1:]
        n_aux = m.n_states // m.n_cells
        rows, cols = [], []
        for aux in range(n_aux):
            s = aux * m.n_cells + src
            new_aux = aux | m.cell_bit[dst]
            rows.append(s)
            cols.append(new_aux * m.n_cells + dst)
        r, c = np.concatenate(rows), np.concatenate(cols)
        live = ~m.terminal[r]
        self._rows.append(r[live])
        self._cols.append(c[live])
        self._dirty = True
        self.histories += 1

    def counts(self) -> Transitions:
        if self._dirty:
            r = np.concatenate(self._rows)
            c = np.concatenate(self._cols)
            new = sp.csr_array((np.ones(r.size), (r, c)), shape=(self.n_states, self.n_states))
            self._counts = sp.csr_array(self._counts + new)
            self._rows, self._cols = [], []
            self._dirty = False
        return self._counts

    def seen(self) -> np.ndarray:
        """States where the mentor was observed leaving (where follow-mentor exists)."""
        return np.asarray(self.counts().sum(axis=1)).ravel() > 0

    def chain(self, prior: float = 0.0, base: Transitions | None = None) -> Transitions:
        """P_m(s'|s): the ML estimate, or its Dirichlet posterior mean under a prior.

        With ``prior`` = c > 0 and ``base`` = Q (an (S, S) chain), a state the mentor
        was seen leaving n times gets P_m(·|s) = (counts(s, ·) + c·Q(·|s)) / (n + c):
        the mentor model of implicit imitation with a prior (Price & Boutilier), so one
        demonstration makes following the mentor only as good as that much evidence
        says. Rows of unseen states stay empty (follow does not exist there).
        """
        if prior < 0:
            raise ValueError(f"prior must be >= 0, got {prior}")
        C = self.counts()
        tot: FloatArray = np.asarray(C.sum(axis=1), dtype=np.float64).ravel()
        if prior > 0:
            if base is None or base.shape != C.shape:
                raise ValueError(f"a prior needs a base chain of shape {C.shape}")
            seen = (tot > 0).astype(np.float64)
            C = sp.csr_array(C + sp.diags_array(prior * seen) @ base)
            tot = tot + prior * seen
        inv = np.divide(1.0, tot, out=np.zeros_like(tot), where=tot > 0)
        return sp.csr_array(sp.diags_array(inv) @ C)


def random_action_chain(tau_hat: Transitions) -> Transitions:
    """Q(s'|s) = mean over a of τ̂(s'|s, a): a mentor of unknown policy under τ̂."""
    S = tau_hat.shape[1]
    A = tau_hat.shape[0] // S
    Q = sp.csr_array((S, S))
    for a in range(A):
        Q = sp.csr_array(Q + tau_hat[a * S : (a + 1) * S])
    return sp.csr_array(Q / A)


def kl_divergences(P_m: Transitions, tau_hat: Transitions) -> FloatArray:
    """KL(P_m(·|s) ‖ τ̂(·|s,a)) for every action and state, shape (A, S).

    KL is summed over the support of P_m only, where it is defined; a successor τ̂ deems
    impossible costs log(1/KL_FLOOR), so an action that cannot explain the mentor loses.
    Rows the mentor never left are all zero.
    """
    S = P_m.shape[0]
    A = tau_hat.shape[0] // S
    coo = sp.coo_array(P_m)
    r, c, p = coo.row, coo.col, coo.data
    kl = np.zeros((A, S))
    if p.size == 0:  # a mentor never seen to move (scipy's fancy index of none is no array)
        return kl
    entropy = np.zeros(S)
    np.add.at(entropy, r, p * np.log(p))
    for a in range(A):
        q = np.asarray(tau_hat[a * S + r, c]).ravel()
        np.add.at(kl[a], r, -p * np.log(np.maximum(q, KL_FLOOR)))
        kl[a] += entropy
    return kl


def infer_actions(P_m: Transitions, tau_hat: Transitions, seen: np.ndarray) -> IntArray:
    """â(s) = argmin_a KL(P_m(·|s) ‖ τ̂(·|s,a)) for every state (−1 where unseen)."""
    return infer_actions_from(kl_divergences(P_m, tau_hat), seen)


def infer_actions_from(kl: FloatArray, seen: np.ndarray) -> IntArray:
    """The argmin over actions of precomputed KL divergences (−1 where unseen)."""
    best: IntArray = np.argmin(kl, axis=0).astype(np.int64)
    best[~seen] = -1
    return best


def closest_actions(kl: FloatArray, tol: float = 1e-9) -> np.ndarray:
    """(S, A) mask of the actions whose KL is within ``tol`` of the smallest (ties)."""
    best = kl.min(axis=0)
    return np.asarray((kl <= best + tol * np.maximum(1.0, np.abs(best))).T, dtype=bool)


def augmented_policy_iteration(
    tau_hat: Transitions,
    P_m: Transitions,
    seen: np.ndarray,
    R: FloatArray,
    gamma: float,
    policy0: IntArray | None = None,
) -> tuple[IntArray, FloatArray]:
    """Eq. 2 as policy iteration over A ∪ {follow}: action index A is follow-mentor.

    Where the mentor was never seen, the follow row copies action 0's row; ties break
    toward the lowest index, so follow is never chosen there.
    """
    return augmented_policy_iteration_many(tau_hat, [(P_m, seen)], R, gamma, policy0=policy0)


def augmented_policy_iteration_many(
    tau_hat: Transitions,
    mentors: Sequence[tuple[Transitions, np.ndarray]],
    R: FloatArray,
    gamma: float,
    policy0: IntArray | None = None,
) -> tuple[IntArray, FloatArray]:
    """Eq. 2 with several mentors (module docstring): action index A + k follows the
    k-th mentor of ``mentors``, each given as (P_m, seen_m).

    Where mentor k was never seen, its follow row copies action 0's row; ties break
    toward the lowest index, so that follow is never chosen there.
    """
    S = tau_hat.shape[1]
    blocks = [tau_hat]
    for P_m, seen in mentors:
        follow = sp.csr_array(P_m)
        if not np.all(seen):
            fill = sp.csr_array(sp.diags_array((~seen).astype(np.float64)) @ tau_hat[:S])
            follow = sp.csr_array(follow + fill)
        blocks.append(follow)
    T_aug = sp.csr_array(sp.vstack(blocks, format="csr"))
    return solve_policy_iteration(T_aug, R, gamma, policy0=policy0)
