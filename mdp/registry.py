"""The one registry of named things: domains, strategies, experiments.

Every named thing a user can ask for by string (a domain map, an honesty or trust
strategy, a shipped experiment) is registered here under a *kind*. Things register
themselves where they are defined (a class decorator, or discovery of data files), and
the registry imports the module that defines a kind the first time that kind is asked
for, so nothing is listed by hand in a second place.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, TypeVar

T = TypeVar("T")

# kind -> modules whose import registers every entry of that kind
_PROVIDERS: dict[str, tuple[str, ...]] = {
    "domain": ("mdp.domain",),
    "honesty": ("observer_agent.honesty",),
    "trust": ("mentor_agent.trust",),
    "experiment": ("ail.experiments",),
}


class UnknownNameError(KeyError):
    """A name that is not registered under its kind; lists the known ones."""

    def __init__(self, kind: str, name: str, known: list[str]) -> None:
        super().__init__(name)
        self.kind, self.name, self.known = kind, name, known

    def __str__(self) -> str:
        return f"unknown {self.kind} {self.name!r}; known: {', '.join(self.known) or '(none)'}"


@dataclass(frozen=True, slots=True)
class Entry:
    """One registered thing with a one-line description and free-form metadata."""

    kind: str
    name: str
    obj: Any
    description: str = ""
    meta: dict[str, Any] = field(default_factory=dict)


class Registry:
    """Named entries per kind, with lazy discovery of the modules that provide them."""

    def __init__(self, providers: dict[str, tuple[str, ...]] | None = None) -> None:
        self._entries: dict[str, dict[str, Entry]] = {}
        self._providers = dict(_PROVIDERS if providers is None else providers)
        self._loaded: set[str] = set()

    def add(self, kind: str, name: str, obj: Any, description: str = "", **meta: Any) -> Entry:
        """Register ``obj``; a second registration of the same name is a bug and raises."""
        entries = self._entries.setdefault(kind, {})
        if name in entries and entries[name].obj is not obj:
            raise ValueError(f"{kind} {name!r} is registered twice")
        entry = Entry(kind, name, obj, description, dict(meta))
        entries[name] = entry
        return entry

    def register(
        self, kind: str, name: str, description: str = "", **meta: Any
    ) -> Callable[[T], T]:
        """Class/function decorator form of :meth:`add`."""

        def deco(obj: T) -> T:
            self.add(
                kind, name, obj, description or (obj.__doc__ or "").strip().split("\n")[0], **meta
            )
            return obj

        return deco

    def _load(self, kind: str) -> None:
        if kind in self._loaded:
            return
        self._loaded.add(kind)
        for module in self._providers.get(kind, ()):
            importlib.import_module(module)

    def entry(self, kind: str, name: str) -> Entry:
        self._load(kind)
        entries = self._entries.get(kind, {})
        if name not in entries:
            raise UnknownNameError(kind, name, sorted(entries))
        return entries[name]

    def get(self, kind: str, name: str) -> Any:
        return self.entry(kind, name).obj

    def names(self, kind: str) -> list[str]:
        self._load(kind)
        return sorted(self._entries.get(kind, {}))

    def entries(self, kind: str) -> Iterator[Entry]:
        for name in self.names(kind):
            yield self._entries[kind][name]


REGISTRY = Registry()
