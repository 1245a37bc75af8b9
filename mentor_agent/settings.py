"""The mentor's settings (the ``[agents.mentor]`` table of an experiment; docs/PROTOCOL.md §4.2)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

import msgspec

from mdp.registry import UnknownNameError
from protocol.errors import InvalidValueError, field_error, param_error
from protocol.negotiation import Scalar

if TYPE_CHECKING:
    from mentor_agent.trust import TrustStrategy


class MentorSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """How a mentor answers offers (Alg. 2) and whom it trusts."""

    #: answer offers; false is the paper's control mentor (it ignores every offer)
    responds: bool = True
    #: Alg. 2 by simulated rollouts, or by the exact hitting probability of the same chain
    acceptance: Literal["rollouts", "exact"] = "rollouts"
    #: rollouts N of Alg. 2
    rollouts: Annotated[int, msgspec.Meta(ge=1, le=1_000_000)] = 100
    #: accept when at least this fraction ε of rollouts reach s (Alg. 2; 0 < ε ≤ 1)
    accept_fraction: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.5
    #: the trust strategy (`ail list trust`) that decides whom to deal with
    trust: str = "always_trust"
    #: its parameters (e.g. {g = 0.2} for forgiving_tit_for_tat)
    trust_params: dict[str, Scalar] = {}

    def __post_init__(self) -> None:
        try:  # an unknown strategy or parameter fails here, before any game
            self.make_trust()
        except (UnknownNameError, TypeError) as err:  # no such strategy, or not one
            raise field_error("trust", str(err)) from None
        except InvalidValueError as err:
            raise param_error("trust_params", err) from None

    def make_trust(self) -> TrustStrategy:
        """A fresh trust strategy built from ``trust`` and ``trust_params``."""
        from mentor_agent.trust import make

        return make(self.trust, **self.trust_params)
