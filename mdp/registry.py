"""The one registry of named things: domains, strategies, brains, experiments.

Every named thing a user can ask for by string (a domain map, an honesty or trust
strategy, a shipped experiment) is registered here under a *kind*. Things register
themselves where they are defined (a class decorator, or discovery of data files), and
the registry imports the module that defines a kind the first time that kind is asked
for, so nothing is listed by hand in a second place.

Plugins come in three ways, all resolved here so that ``ail sim``, ``ail run`` and
hand-started agent processes find the same thing:

- ``"module:Name"`` (a dotted module on ``sys.path``) or ``"/path/to/file.py:Name"``:
  imported the first time it is asked for, and registered under that very string;
- an installed package's entry point in the group ``active_imitation.<kind>``;
- a prefix a provider declares (``"axelrod:TitForTat"``: :meth:`Registry.prefix`), whose
  factory builds the entry from what follows the colon.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

# kind -> modules whose import registers every entry of that kind
_PROVIDERS: dict[str, tuple[str, ...]] = {
    "domain": ("mdp.domain",),
    "honesty": ("observer_agent.honesty",),
    "trust": ("mentor_agent.trust",),
    "experiment": ("ail.experiments",),
    "brain": ("agent.brain",),
}
ENTRY_POINT_GROUP = "active_imitation.{kind}"


class UnknownNameError(KeyError):
    """A name that is not registered under its kind; lists the known ones."""

    def __init__(self, kind: str, name: str, known: list[str]) -> None:
        super().__init__(name)
        self.kind, self.name, self.known = kind, name, known

    def __str__(self) -> str:
        return f"unknown {self.kind} {self.name!r}; known: {', '.join(self.known) or '(none)'}"


class PluginError(UnknownNameError):
    """A ``module:Name`` plugin that cannot be imported or lacks the name; says why."""

    def __init__(self, kind: str, name: str, why: str) -> None:
        super().__init__(kind, name, [])
        self.why = why

    def __str__(self) -> str:
        return f"{self.kind} plugin {self.name!r}: {self.why}"


@dataclass(frozen=True, slots=True)
class Entry:
    """One registered thing with a one-line description and free-form metadata."""

    kind: str
    name: str
    obj: Any
    description: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def parameters(self) -> str:
        """A class's keyword-only constructor parameters, ``k: int = 3, ...``: what its
        ``*_params`` table may set (one definition: the constructor's signature)."""
        if not isinstance(self.obj, type):
            return ""
        try:
            sig = inspect.signature(self.obj)
        except (TypeError, ValueError):
            return ""
        return ", ".join(
            p.name
            + ("" if p.annotation is p.empty else f": {_annotation(p.annotation)}")
            + ("" if p.default is p.empty else f" = {p.default!r}")
            for p in sig.parameters.values()
            if p.kind is p.KEYWORD_ONLY
        )


class Registry:
    """Named entries per kind, with lazy discovery of the modules that provide them."""

    def __init__(self, providers: dict[str, tuple[str, ...]] | None = None) -> None:
        self._entries: dict[str, dict[str, Entry]] = {}
        self._providers = dict(_PROVIDERS if providers is None else providers)
        self._loaded: set[str] = set()
        self._prefixes: dict[tuple[str, str], Callable[[str], Any]] = {}
        self._allowed: frozenset[str] | None = None  # None: any plugin (allow_only)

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

    def prefix(self, kind: str, prefix: str, factory: Callable[[str], Any]) -> None:
        """``"<prefix>:<rest>"`` of ``kind`` is ``factory(rest)`` (e.g. axelrod's players)."""
        self._prefixes[kind, prefix] = factory

    def allow_only(self, plugins: Iterable[str]) -> None:
        """From now on load no ``module:Name`` or ``file.py:Name`` but ``plugins`` (a file
        by its absolute path): what an agent process does, whose settings come from the
        world's Welcome, so that no message makes it import a module or run a file its
        own operator did not name (``ail run`` names its experiment's). Registered names,
        installed entry points and prefixes (``axelrod:``) stay allowed."""
        self._allowed = frozenset(_absolute(p) for p in plugins)

    def _load(self, kind: str) -> None:
        if kind in self._loaded:
            return
        self._loaded.add(kind)
        for module in self._providers.get(kind, ()):
            importlib.import_module(module)
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP.format(kind=kind)):
            if ep.name not in self._entries.get(kind, {}):
                self.add(kind, ep.name, ep.load(), _doc_line(ep.load()), plugin=ep.value)

    def entry(self, kind: str, name: str) -> Entry:
        self._load(kind)
        entries = self._entries.get(kind, {})
        if name not in entries:
            if ":" not in name:
                raise UnknownNameError(kind, name, sorted(entries))
            obj = self._plugin(kind, name)
            return self.add(kind, name, obj, _doc_line(obj), plugin=name)
        return entries[name]

    def _plugin(self, kind: str, name: str) -> Any:
        where, _, attr = name.rpartition(":")
        factory = self._prefixes.get((kind, where))
        if factory is not None:
            return factory(attr)
        if not where or not attr:
            raise PluginError(kind, name, "expected module:Name or path/to/file.py:Name")
        if self._allowed is not None and _absolute(name) not in self._allowed:
            raise PluginError(kind, name, "not a plugin this process was allowed to load "
                              "(start it with --plugin NAME)")  # fmt: skip
        try:
            if where.endswith(".py"):
                path = Path(where)
                if not path.is_file():
                    raise PluginError(kind, name, f"no such file {where!r}")
                digest = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:16]
                module_name = f"_ail_plugin_{digest}"
                module = sys.modules.get(module_name)
                if module is None:
                    spec = importlib.util.spec_from_file_location(module_name, path)
                    assert spec is not None and spec.loader is not None
                    module = importlib.util.module_from_spec(spec)
                    sys.modules[module_name] = module
                    spec.loader.exec_module(module)
            else:
                module = importlib.import_module(where)
        except PluginError:
            raise
        except Exception as err:  # an import error, or the plugin module's own failure
            raise PluginError(kind, name, f"cannot import {where!r}: {err}") from err
        if not hasattr(module, attr):
            raise PluginError(kind, name, f"{where!r} has no {attr!r}")
        return getattr(module, attr)

    def get(self, kind: str, name: str) -> Any:
        return self.entry(kind, name).obj

    def names(self, kind: str) -> list[str]:
        self._load(kind)
        return sorted(self._entries.get(kind, {}))

    def entries(self, kind: str) -> Iterator[Entry]:
        for name in self.names(kind):
            yield self._entries[kind][name]


def _absolute(spec: str) -> str:
    """A file plugin by its absolute path (``x.py:Name`` relative to the working folder),
    so that the same file is the same plugin however it was named."""
    where, _, attr = spec.rpartition(":")
    return f"{Path(where).resolve()}:{attr}" if where.endswith(".py") else spec


def _annotation(a: object) -> str:
    """A parameter's annotation as written: a string (postponed annotations) as it is, a
    class or typing form as its name."""
    return a if isinstance(a, str) else inspect.formatannotation(a)


def _doc_line(obj: object) -> str:
    return (getattr(obj, "__doc__", None) or "").strip().split("\n")[0]


REGISTRY = Registry()
