"""The observer's offer (Alg. 1, line 6): p = min(VOD(s), E[pay | accept](s, s_m)).

The paper's "simple method that works in practice": take the mentor's acceptance as
deterministic in the price — it accepts p iff p ≥ θ(s, s_m) for an unknown minimum θ —
and binary-search θ from the offers accepted and rejected so far, never offering more
than the ceiling (the VOD, or the clamped policy regret under regret pricing).

Per key (s, s_m) the :class:`OfferBook` keeps a bracket lo < θ ≤ hi: lo the highest
rejected price (none yet: 0), hi the lowest accepted one (none yet: unknown).

* No history: offer the ceiling.
* Otherwise let top = min(ceiling, hi). If ceiling ≤ lo, the mentor wants more than the
  demonstration is worth: offer nothing (None). If top − lo exceeds the tolerance,
  offer the midpoint (lo + top)/2; else offer top, which is within tolerance of θ from
  above once an acceptance at hi ≤ ceiling is known.

A second offer after a rejection therefore always moves strictly upward (lo rose to the
rejected price and the next offer lies in (lo, top]), so several probes per game
(``observer.probes``, driven by the brain) climb toward the ceiling.

θ can drift: the observer learns, the mentor's plan and trust change. Evidence that
contradicts the bracket — a rejection at or above the lowest accepted price, or an
acceptance at or below the highest rejected one — resets that key's bracket to the latest
evidence alone (rejection at p → lo = p, hi unknown; acceptance at p → hi = p, lo = 0).
The full lists of accepted and rejected prices are kept for reporting. A drop of θ below
an old rejected price that is never contradicted is not detected: the book only offers
above lo, so it may keep paying up to one tolerance above the old bracket.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from observer_agent.vod import _count, _real

__all__ = ["OfferBook", "OfferHistory", "PricingConfig"]


@dataclass(frozen=True, slots=True)
class PricingConfig:
    """How the observer's :class:`OfferBook` bisects toward a mentor's price (the ceiling
    it is given, and how many offers a game makes, are the brain's: ``observer.pricing``,
    ``observer.probes``)."""

    rel_tol: float = 0.02
    """Stop bisecting once hi − lo ≤ max(abs_tol, rel_tol · top)."""

    abs_tol: float = 1e-3
    """Absolute part of the bisection tolerance (in reward units); must be > 0. Under
    ``ng_scale = "domain"`` the observer multiplies it (and ``min_offer``) by the domain's
    reward range (``ObserverSettings.pricing_config_for``)."""

    min_offer: float = 1e-6
    """Smallest payment ever offered; below it the observer offers nothing (None)."""

    def __post_init__(self) -> None:
        for name in ("rel_tol", "abs_tol", "min_offer"):
            x = _real(name, getattr(self, name))
            if x < 0.0 or (x == 0.0 and name != "rel_tol"):
                op = ">=" if name == "rel_tol" else ">"
                raise ValueError(f"{name} must be {op} 0, got {x}")
            object.__setattr__(self, name, x)

    def tolerance(self, top: float) -> float:
        """The bisection's stopping width near price ``top``."""
        return max(self.abs_tol, self.rel_tol * abs(top))


@dataclass(frozen=True, slots=True)
class OfferHistory:
    """What the book knows about one (s, s_m), for reporting."""

    highest_rejected: float | None
    """lo of the current bracket (None: no rejection since the last reset)."""
    lowest_accepted: float | None
    """hi of the current bracket (None: no acceptance since the last reset)."""
    accepted: tuple[float, ...]
    """Every accepted price, in order."""
    rejected: tuple[float, ...]
    """Every rejected price, in order."""
    resets: int
    """How often contradicting evidence reset the bracket."""


@dataclass(slots=True)
class _Entry:
    lo: float | None = None
    hi: float | None = None
    accepted: list[float] = field(default_factory=list)
    rejected: list[float] = field(default_factory=list)
    resets: int = 0


class OfferBook:
    """Per-(s, s_m) binary search of the mentor's minimum acceptable payment (Alg. 1)."""

    def __init__(self, config: PricingConfig | None = None) -> None:
        self.config = PricingConfig() if config is None else config
        self._entries: dict[tuple[int, int], _Entry] = {}

    @staticmethod
    def _key(s: int, s_m: int) -> tuple[int, int]:
        return _count("s", s, 0), _count("s_m", s_m, 0)

    def propose(self, s: int, s_m: int, ceiling: float) -> float | None:
        """The payment to offer for a demonstration from s_m through s, or None.

        ``ceiling`` is the most the observer will pay (VOD or clamped regret); the offer
        never exceeds it and is at least ``config.min_offer``.
        """
        c = _real("ceiling", ceiling)
        entry = self._entries.get(self._key(s, s_m))
        lo = None if entry is None else entry.lo
        hi = None if entry is None else entry.hi
        if lo is not None and c <= lo:
            return None
        top = c if hi is None else min(c, hi)
        floor = 0.0 if lo is None else lo
        if lo is None and hi is None:
            price = top
        elif top - floor > self.config.tolerance(top):
            price = 0.5 * (floor + top)
        else:
            price = top
        price = max(price, self.config.min_offer)
        return price if price <= top else None

    def record(self, s: int, s_m: int, price: float, accepted: bool) -> None:
        """Learn from the mentor's answer to an offer of ``price``."""
        p = _real("price", price)
        if p <= 0.0:
            raise ValueError(f"price must be > 0, got {p}")
        if not isinstance(accepted, bool):
            raise ValueError(f"accepted must be a bool, got {accepted!r}")
        entry = self._entries.setdefault(self._key(s, s_m), _Entry())
        if accepted:
            entry.accepted.append(p)
            if entry.lo is not None and p <= entry.lo:
                entry.lo, entry.hi = None, p
                entry.resets += 1
            else:
                entry.hi = p if entry.hi is None else min(entry.hi, p)
        else:
            entry.rejected.append(p)
            if entry.hi is not None and p >= entry.hi:
                entry.lo, entry.hi = p, None
                entry.resets += 1
            else:
                entry.lo = p if entry.lo is None else max(entry.lo, p)

    def history(self, s: int, s_m: int) -> OfferHistory:
        """Snapshot of one key (empty if never offered)."""
        e = self._entries.get(self._key(s, s_m), _Entry())
        return OfferHistory(e.lo, e.hi, tuple(e.accepted), tuple(e.rejected), e.resets)

    def keys(self) -> Iterator[tuple[int, int]]:
        """The (s, s_m) pairs with at least one recorded answer."""
        return iter(sorted(self._entries))

    def __len__(self) -> int:
        return len(self._entries)
