"""An observer whose prior on the mentor's value is its own (``ng_mu0 = "observer"``).

The paper's prior mean of V_m(s) is 0 ("our prior on V_m(s) is 0"), and Fig. 2(d)'s
policy regret starts near 0 because of it; that needs the naive observer's own value to
be near 0 too, which step costs rule out (Eq. 3 at the first game is (0 − E_Dir[V̂_o(s)])
/ (1 − δ)). Empirical Bayes restores the intent: with no mentor history through s, the
observer's best guess of what a mentor is worth there is what it is worth itself, the
E_Dir[V̂_o(s)] of Eq. 3. So every time it evaluates its own policy (Eq. 3's second term,
at each game's start), the prior mean of every state the mentor has not been seen at is
re-centred on that value; the first demonstration at s then updates from it by Eqs.
10–13. Regret is 0 (up to rounding) until a demonstration, and Bayesian VOD (Eq. 7),
which does not depend on μ0 before data, is unchanged there.
"""

from __future__ import annotations

import numpy as np

from mdp.model import FloatArray
from observer_agent.brain import ObserverRole


class EmpiricalPriorObserver(ObserverRole):
    """:class:`ObserverRole` with μ0(s) := E_Dir[V̂_o(s)] until the mentor is seen at s."""

    def observer_values(self, rng: np.random.Generator) -> FloatArray:
        values = super().observer_values(rng)
        own = values.mean(axis=0)  # the same E_Dir[V̂_o] that policy_regret takes
        for post in self.posteriors.values():
            post.center_unvisited(own)
        return values
