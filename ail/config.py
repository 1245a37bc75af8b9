"""Experiment files: msgspec Structs that are the TOML schema, its defaults and its documentation.

An experiment names a domain, its agents (``agent.settings.AgentConfig``: each an
observer, a mentor or both, with its ``learner``, ``observer`` and ``mentor`` tables), the
conditions to compare (each a set of per-agent overrides, e.g. ``control`` makes the
mentor ignore offers) and the seeds. :func:`load_experiment` accepts a shipped name or a
path; everything is validated before the first game, every condition included, and a bad
file gets one error naming the key path, what was expected and what was found.
"""

from __future__ import annotations

import codecs
import re
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Final, TypeVar

import msgspec

from agent.settings import AgentConfig
from mdp.domain import MAX_STEPS_LIMIT
from protocol.acl import NOT_AGENT_NAMES
from protocol.errors import UNSET, field_error, split_validation, value_at
from protocol.messages import Kind

if TYPE_CHECKING:
    from mdp.domain import Domain

T = TypeVar("T")

INTERNAL_KEYS: Final = frozenset({"ablation"})  # set by the loader, not written in a file
NAME_PATTERN = r"^[A-Za-z0-9_][A-Za-z0-9_.+-]*$"  # an experiment's or ablation's: a folder name
MAX_CONFIG_NAME_LENGTH = 100  # a folder name; run ids <name>__<condition>__seed<k> fit 255 bytes
ConfigName = Annotated[str, msgspec.Meta(pattern=NAME_PATTERN, max_length=MAX_CONFIG_NAME_LENGTH)]
MAX_GAMES = 1_000_000  # games per (condition, seed)
MAX_SEEDS = 1_000_000  # seeds one --seeds may name
MAX_SEED = 2**63 - 1  # a master seed (an int64 on the wire)
MAX_ENDOWMENT = 1e12  # a float64 balance this large still keeps rewards to ~1e-4

__all__ = [
    "MAX_GAMES",
    "MAX_SEED",
    "AgentConfig",
    "ConditionConfig",
    "ConfigError",
    "ExperimentConfig",
    "convert",
    "dump_experiment",
    "format_seeds",
    "load_experiment",
    "parse_experiment",
    "parse_seeds",
    "resolve",
    "to_table",
]


class ConfigError(ValueError):
    """A config value of the wrong type or range, or an unknown key, with its dotted path."""

    def __init__(self, path: str, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message


def _describe(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def convert(data: object, cls: type[T], path: str) -> T:
    """``cls`` from parsed TOML ``data``; ConfigError naming the key, expected and got."""
    try:
        out: T = msgspec.convert(data, cls)
    except msgspec.ValidationError as err:
        text, where = split_validation(err)
        where = _name_keys(data, cls, where)
        got = value_at(data, where)
        where_dotted = path + where
        if text.startswith("Object contains unknown field"):
            keys = [k for k in _keys(_type_at(cls, where)) if k not in INTERNAL_KEYS]
            known = f"; expected one of {', '.join(keys)}" if keys else ""
            raise ConfigError(
                where_dotted + "." + text.split("`")[1], "unknown key" + known
            ) from None
        if text.startswith("Object missing required field"):
            name = text.split("`")[1]
            t = _type_at(cls, f"{where}.{name}")
            choices = _choices(t)
            what = f" ({_kind_name(t)})" if t is not None else ""
            what = f" (one of {', '.join(choices)})" if choices else what
            raise ConfigError(f"{where_dotted}.{name}", f"missing required key{what}") from None
        # msgspec's own sentences start capitalized; a strategy's or plugin's message may
        # start with a name (RefuseEveryOther: ...), kept as written
        lower = text.split(" ", 1)[0] in ("Expected", "Invalid", "Object")
        message = (text[0].lower() + text[1:] if lower else text or "invalid value").replace(
            "`", ""
        )
        message = message.replace(" | null", " (or the key left out)")  # TOML has no null
        message = message.replace("expected object", "expected a table")
        message = message.replace("expected array", "expected a list")
        if message.startswith("expected") and got is not UNSET:  # the value, not its type
            message = message.split(", got ")[0] + f", got {_describe(got)}"
        elif message.startswith("invalid") and (choices := _choices(_type_at(cls, where))):
            message = f"expected one of {', '.join(choices)}, got {_describe(got)}"
        raise ConfigError(where_dotted, message) from None
    return out


def _type_at(cls: type, where: str) -> msgspec.inspect.Type | None:
    """The schema type of the value at ``where`` (``.agents[0].kind``) below ``cls``."""
    i = msgspec.inspect
    t: i.Type | None = i.type_info(cls)
    for name, _index in re.findall(r"\.(\w+)|\[(\d+)\]", where):
        if isinstance(t, i.UnionType):  # X | None: the X
            t = next((x for x in t.types if not isinstance(x, i.NoneType)), None)
        if name and isinstance(t, i.StructType):
            t = next((f.type for f in t.fields if f.encode_name == name), None)
        elif name and isinstance(t, i.DictType):
            t = t.value_type
        elif not name and isinstance(t, i.VarTupleType | i.ListType):
            t = t.item_type
        else:
            return None
    return t


def _keys(t: msgspec.inspect.Type | None) -> list[str]:
    """The keys a table of schema type ``t`` may have (none if it is not a Struct)."""
    return [f.encode_name for f in t.fields] if isinstance(t, msgspec.inspect.StructType) else []


def _name_keys(data: object, cls: type, where: str) -> str:
    """``where`` with each ``[...]`` (msgspec's placeholder for a dict's key) replaced by
    the key whose value fails the dict's value type: ``.agents[...]`` -> ``.agents.mentor``."""
    while "[...]" in where:
        head, _, tail = where.partition("[...]")
        t, table = _type_at(cls, head), value_at(data, head)
        if not (isinstance(t, msgspec.inspect.DictType) and isinstance(table, dict)):
            return where
        bad = next((k for k, v in table.items() if not _fits(v, t.value_type)), None)
        if bad is None:
            return where
        where = f"{head}.{bad}{tail}"
    return where


def _fits(value: object, t: msgspec.inspect.Type) -> bool:
    """Whether ``value`` has the plain shape of ``t`` (a table, a list, a string, ...)."""
    i = msgspec.inspect
    shapes: dict[type, type | tuple[type, ...]] = {
        i.DictType: dict, i.StructType: dict, i.ListType: list, i.VarTupleType: list,
        i.StrType: str, i.BoolType: bool, i.IntType: int, i.FloatType: (int, float),
    }  # fmt: skip
    shape = shapes.get(type(t))
    return shape is None or isinstance(value, shape)


def _choices(t: msgspec.inspect.Type | None) -> list[str]:
    """What a value of an enum, literal or union-with-either type may be, for a message."""
    i = msgspec.inspect
    if isinstance(t, i.EnumType):
        return [repr(m.value) for m in t.cls]
    if isinstance(t, i.LiteralType):
        return [repr(v) for v in t.values]
    if isinstance(t, i.UnionType):
        out: list[str] = []
        for x in t.types:
            out += _choices(x) or ([] if isinstance(x, i.NoneType) else [_kind_name(x)])
        return out
    return []


def _kind_name(t: msgspec.inspect.Type) -> str:
    i = msgspec.inspect
    names = {i.FloatType: "a number", i.IntType: "an integer", i.StrType: "a string",
             i.BoolType: "true or false", i.StructType: "a table", i.DictType: "a table",
             i.VarTupleType: "a list", i.ListType: "a list"}  # fmt: skip
    return names.get(type(t), type(t).__name__)


def to_table(obj: object) -> Any:
    """A Struct (tree) as plain TOML-ready values (None dropped: TOML has no null)."""
    return _drop_none(msgspec.to_builtins(obj))


def _drop_none(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _drop_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list | tuple):
        return [_drop_none(x) for x in v]
    return v


def _overridden(agent: AgentConfig, over: Mapping[str, Any], where: str) -> AgentConfig:
    """``agent`` under a condition's or an ablation's partial table ``over`` (at
    ``where``), validated like the file; a table cannot rename its agent (a seat, an
    account and a random stream are the agent's name, the same in every condition)."""
    if "name" in over:
        raise ConfigError(f"{where}.name", f"an override cannot rename its agent: expected "
                          f"no name key, got {over['name']!r}")  # fmt: skip
    return convert(_merge(to_table(agent), over), AgentConfig, where)


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` on top, sub-tables merged key by key; except a strategy's
    parameters (``honesty_params``, ``trust_params``), which belong to the strategy: a
    table of them replaces the base's, and naming another strategy without them resets
    them (the base's were another strategy's)."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) and not k.endswith(PARAMS):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
        if (params := k + PARAMS) in out and params not in over and v != base.get(k):
            out[params] = {}
    return out


PARAMS = "_params"  # the suffix of a strategy's parameter table


def _distinct(table: str, key: str, values: Sequence[str]) -> None:
    """Each of ``values`` (``table[i].key``) once: the first repeat is named where it is."""
    for i, v in enumerate(values):
        if v in values[:i]:
            raise field_error(f"{table}[{i}].{key}", f"{v!r} is also {table}"
                              f"[{values.index(v)}].{key}: expected distinct {key}s")  # fmt: skip


class ConditionConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """One arm of the comparison: per-agent overrides of the agents' settings."""

    #: the condition's name in games.csv (e.g. side_payments, control)
    name: ConfigName
    #: what this condition tests
    description: str = ""
    #: agent name -> a partial agent table, e.g. {mentor = {responds = false}}
    agents: dict[str, dict[str, Any]] = {}


class AblationConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A named departure from the paper's method, run and reported beside it (never in
    its place): other agent settings for every condition, another map, or another
    horizon."""

    #: its name (``ail sim EXPERIMENT@NAME``; results/<experiment>@<name>; RESULTS.md rows)
    name: ConfigName
    #: what it changes against the paper's method, and why (required: a row says so)
    description: Annotated[str, msgspec.Meta(min_length=1)]
    #: another map (a registered domain or a .map file relative to the experiment file)
    domain: str | None = None
    #: another number of games per (condition, seed) (a longer or shorter horizon)
    games: Annotated[int, msgspec.Meta(ge=1, le=MAX_GAMES)] | None = None
    #: agent name -> a partial agent table applied to every condition, under the
    #: condition's own overrides, e.g. {observer = {observer = {ng_mu0 = "observer"}}}
    agents: dict[str, dict[str, Any]] = {}


_AGENT_PATH: Final = re.compile(r"^experiment\.agents\[(\d+)\]\.?(.*)$")


def _ablation_error(
    err: ConfigError, i: int, ab: AblationConfig, out: ExperimentConfig
) -> ConfigError:
    """An error of the ablated experiment at what the ablation wrote: an agent it
    overrides (its own table), else its map (the base experiment resolves)."""
    m = _AGENT_PATH.match(err.path)
    if m is not None and (name := out.agents[int(m[1])].name) in ab.agents:
        rest = f".{m[2]}" if m[2] else ""
        return ConfigError(f"experiment.ablations[{i}].agents.{name}{rest}", err.message)
    if not ab.domain:
        return err
    message = err.message if err.path == "experiment.domain" else (
        f"{ab.domain!r} does not fit the experiment: {err.path}: {err.message}"
    )  # fmt: skip
    return ConfigError(f"experiment.ablations[{i}].domain", message)


class ExperimentConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """An experiment: a domain, agents, conditions, seeds and game counts."""

    #: the experiment's name (its default results folder ``results/<name>``, the summary)
    name: ConfigName
    #: a registered domain name, or a .map file (relative to the experiment file)
    domain: str
    #: games per (condition, seed)
    games: Annotated[int, msgspec.Meta(ge=1, le=MAX_GAMES)]
    #: the agents (at least one)
    agents: Annotated[tuple[AgentConfig, ...], msgspec.Meta(min_length=1)]
    #: the conditions compared (default: one, "default", with no overrides)
    conditions: Annotated[tuple[ConditionConfig, ...], msgspec.Meta(min_length=1)] = (
        ConditionConfig(name="default"),
    )
    #: what the experiment reproduces
    description: str = ""
    #: master seeds; each derives the seed of the world and of every agent
    seeds: tuple[Annotated[int, msgspec.Meta(ge=0, le=MAX_SEED)], ...] = (1,)
    #: step limit per game; unset = the map's own ``max_steps:`` (the paper: 150)
    max_steps: Annotated[int, msgspec.Meta(ge=1, le=MAX_STEPS_LIMIT)] | None = None
    #: within-game discount γ (the paper gives none; docs/DESIGN.md: 0.95)
    gamma: Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)] = 0.95
    #: probability that an action fails to one of the other three directions; unset =
    #: the map's own ``failure:``
    failure: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] | None = None
    #: opening balance of every agent's ledger account
    endowment: Annotated[float, msgspec.Meta(ge=0.0, le=MAX_ENDOWMENT)] = 1000.0
    #: per-state data to write (fig3's maps, the learned route of the map figure) after
    #: these games (0-based; -1 = the last game, whatever ``games`` is)
    record_games: tuple[Annotated[int, msgspec.Meta(ge=-1)], ...] = ()
    #: whose per-state data ``states.csv`` keeps (default: every agent that reports some)
    record_agent: str = ""
    #: named departures from the paper's method, each run on its own (``NAME@ABLATION``)
    ablations: tuple[AblationConfig, ...] = ()
    #: the ablation this configuration is (set by :meth:`ablated`; "" = the paper's method)
    ablation: str = ""

    def __post_init__(self) -> None:
        names = [a.name for a in self.agents]
        _distinct("agents", "name", names)
        if not self.seeds:
            raise field_error("seeds", "at least one seed is required")
        if len(set(self.seeds)) != len(self.seeds):
            raise field_error("seeds", f"expected distinct seeds, got {list(self.seeds)}")
        _distinct("conditions", "name", [c.name for c in self.conditions])
        _distinct("ablations", "name", [a.name for a in self.ablations])
        overrides: tuple[tuple[str, Sequence[ConditionConfig | AblationConfig]], ...] = (
            ("conditions", self.conditions),
            ("ablations", self.ablations),
        )
        for table, entries in overrides:
            for i, entry in enumerate(entries):
                for agent in entry.agents:
                    if agent not in names:
                        raise field_error(f"{table}[{i}].agents.{agent}",
                                          f"no agent {agent!r} in the experiment: "
                                          f"expected one of {names}")  # fmt: skip

    @property
    def seats(self) -> dict[str, Kind]:
        """Each agent's seat: the kind of process that can host it in every condition (a
        mentor process if any condition makes it a mentor, an observer process if any
        makes it an observer, either if it is of kind both throughout); the loader refuses
        an agent that is an observer in one condition and a mentor in another."""
        kinds: dict[str, set[Kind]] = {a.name: {a.kind} for a in self.agents}
        for cond in self.conditions:
            for a in self.agents_for(cond):
                kinds[a.name].add(a.kind)
        return {name: next((k for k in (Kind.MENTOR, Kind.OBSERVER) if k in ks), Kind.BOTH)
                for name, ks in kinds.items()}  # fmt: skip

    def unreached_records(self) -> list[int]:
        """The games of ``record_games`` past the last game (none are recorded)."""
        return [g for g in self.record_games if g >= self.games]

    def records(self, game: int) -> bool:
        """Whether per-state data is written after ``game`` (``record_games``, -1 the last)."""
        return game in self.record_games or (game == self.games - 1 and -1 in self.record_games)

    @property
    def label(self) -> str:
        """``name``, or ``name@ablation`` for an ablation (its default results folder)."""
        return f"{self.name}@{self.ablation}" if self.ablation else self.name

    def ablated(self, name: str) -> ExperimentConfig:
        """This experiment under its ablation ``name``: the ablation's agent settings
        under every condition's own overrides, its map; validated like the file."""
        if self.ablation:  # EXPERIMENT@A@B: ablations do not stack (a combination is its own)
            raise ConfigError(
                "ablation", f"{self.label}@{name}: one ablation at a time; an experiment may "
                "define a combination as its own [[ablations]] entry (e.g. a+b)",
            )  # fmt: skip
        try:
            i, ab = next((i, a) for i, a in enumerate(self.ablations) if a.name == name)
        except StopIteration:
            have = ", ".join(a.name for a in self.ablations) or "none"
            raise ConfigError(
                "ablation", f"experiment {self.name!r} has no ablation {name!r}; have: {have}"
            ) from None
        agents = tuple(
            _overridden(a, ab.agents[a.name], f"experiment.ablations[{i}].agents.{a.name}")
            if a.name in ab.agents else a
            for a in self.agents
        )  # fmt: skip
        out = msgspec.structs.replace(
            self,
            agents=agents,
            domain=ab.domain or self.domain,
            ablations=(),
            ablation=name,
            games=ab.games or self.games,
        )
        _check_kinds(out, lambda a: f"experiment.ablations[{i}].agents.{a}"
                     if "kind" in ab.agents.get(a, {}) else None)  # fmt: skip
        if ab.games:
            _check_records(out, f"experiment.ablations[{i}].games")
        try:  # its map and its agents' roles are checked with the file, not when it is run
            resolve(out)
        except ConfigError as err:
            raise _ablation_error(err, i, ab, out) from None
        return out

    def agents_for(self, condition: ConditionConfig) -> tuple[AgentConfig, ...]:
        """The agents with this condition's overrides applied (validated like the file)."""
        ci = self.conditions.index(condition)
        out = []
        for a in self.agents:
            over = condition.agents.get(a.name)
            if not over:
                out.append(a)
                continue
            out.append(_overridden(a, over, f"experiment.conditions[{ci}].agents.{a.name}"))
        mentors = sorted(a.name for a in out if a.kind.mentors)
        for i, a in enumerate(out):  # another agent that mentors: nobody asks itself
            unknown = [m for m in a.observer.ask_only if m not in mentors or m == a.name]
            if unknown:  # named where the list was written: the condition's, or the agent's
                over = condition.agents.get(a.name, {}).get("observer", {})
                where = (f"experiment.conditions[{ci}].agents.{a.name}" if "ask_only" in over
                         else f"experiment.agents[{i}]")  # fmt: skip
                raise ConfigError(
                    f"{where}.observer.ask_only",
                    f"expected names of the mentors of condition {condition.name!r} "
                    f"{mentors} (not the agent's own), got {unknown}",
                )
        return tuple(out)

    def plugins(self) -> tuple[str, ...]:
        """Every ``module:Name`` / ``file.py:Name`` its agents name as a brain or strategy,
        in any condition (``ail run`` allows its agent processes these, and no others)."""
        named = {
            name
            for cond in self.conditions
            for a in self.agents_for(cond)
            for name in (a.brain, a.observer.honesty, a.mentor.trust)
            if ":" in name
        }
        return tuple(sorted(named))

    def condition(self, name: str) -> ConditionConfig:
        for c in self.conditions:
            if c.name == name:
                return c
        raise KeyError(f"no condition {name!r}; have {[c.name for c in self.conditions]}")

    def with_overrides(
        self, *, seeds: tuple[int, ...] | None = None, games: int | None = None
    ) -> ExperimentConfig:
        changes: dict[str, Any] = {}
        if seeds is not None:
            changes["seeds"] = seeds
        if games is not None:
            changes["games"] = games
        return msgspec.structs.replace(self, **changes) if changes else self


def _check_records(cfg: ExperimentConfig, where: str) -> None:
    """A recorded game the experiment never reaches is a typo in its file."""
    if late := cfg.unreached_records():
        raise ConfigError(where, f"expected games in [-1, {cfg.games}) (games = {cfg.games}), "
                          f"got {late}")  # fmt: skip


def _check_kinds(cfg: ExperimentConfig, set_at: Callable[[str], str | None]) -> None:
    """Every condition's overrides now, not at their turn; and one pure kind per agent
    over all conditions (no one process can host an agent as an observer in one and a
    mentor in another). ``set_at(agent)``: where an ablation set its kind, if it did."""
    first: dict[str, tuple[Kind, str]] = {}  # agent -> a pure kind it has, and where
    for ci, cond in enumerate(cfg.conditions):
        for i, a in enumerate(cfg.agents_for(cond)):
            if a.kind is Kind.BOTH:
                continue
            where = (f"experiment.conditions[{ci}].agents.{a.name}"
                     if "kind" in cond.agents.get(a.name, {})
                     else set_at(a.name) or f"experiment.agents[{i}]")  # fmt: skip
            seen = first.setdefault(a.name, (a.kind, where))
            if seen[0] is not a.kind:
                raise ConfigError(f"{where}.kind", f"expected {seen[0]} or both, as at "
                                  f"{seen[1]}: one process serves an agent in every "
                                  f"condition, got {a.kind}")  # fmt: skip


def parse_experiment(
    text: str, *, source: str = "<string>", base: Path | None = None
) -> ExperimentConfig:
    """An experiment from TOML text, every condition validated; a relative .map path is
    resolved against ``base`` (the experiment file's folder)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        hint = (" (a map file: name it as an experiment's `domain`, or draw it with "
                "`ail plot --map`)" if source.endswith(".map") else "")  # fmt: skip
        raise ConfigError(source, f"not valid TOML{hint}: {err}") from err
    if base is not None:
        tables = [data, *(a for a in data.get("ablations", ()) if isinstance(a, dict))]
        for table in tables:
            domain = table.get("domain")
            if isinstance(domain, str) and domain.endswith(".map"):
                p = Path(domain)
                table["domain"] = str(p if p.is_absolute() else (base / p).resolve())
    if base is not None:
        _anchor_plugins(data, base)
    cfg = convert(data, ExperimentConfig, "experiment")
    for i, a in enumerate(cfg.agents):
        if a.name in NOT_AGENT_NAMES:
            raise ConfigError(
                f"experiment.agents[{i}].name",
                f"expected a name other than {list(NOT_AGENT_NAMES)}, got {a.name!r}",
            )
    _check_records(cfg, "experiment.record_games")
    _check_kinds(cfg, lambda a: None)
    for ab in cfg.ablations:
        cfg.ablated(ab.name)
    return cfg


PLUGIN_KEYS = frozenset({"honesty", "trust", "brain"})  # settings that may name a plugin


def _plugin_refs(table: Any) -> Iterator[tuple[dict[str, Any], str, str]]:
    """Every strategy a table names by file (``path.py:Class``), in agents and overrides:
    the table holding it, its key and its file's path."""
    if isinstance(table, list):
        for item in table:
            yield from _plugin_refs(item)
    if not isinstance(table, dict):
        return
    for key, value in table.items():
        if key in PLUGIN_KEYS and isinstance(value, str) and ".py:" in value:
            yield table, key, value.rpartition(":")[0]
        else:
            yield from _plugin_refs(value)


def _anchor_plugins(table: Any, base: Path) -> None:
    """A plugin named by a relative file (``strategies.py:Mine``) is read beside the
    experiment file, as a map is: the path is made absolute, in agents and overrides."""
    for holder, key, path in list(_plugin_refs(table)):
        if not Path(path).is_absolute():
            holder[key] = f"{(base / path).resolve()}:{holder[key].rpartition(':')[2]}"


def resolve(cfg: ExperimentConfig) -> Domain:
    """The experiment's map, with every agent of every condition checked against it: its
    role and start role exist there. Everything a run needs is validated here, before any
    game (and before a results folder is touched)."""
    from mdp.domain import MapError, load_domain
    from mdp.registry import UnknownNameError

    if Path(cfg.domain).is_dir():
        raise ConfigError("experiment.domain", f"{cfg.domain} is a folder: expected a "
                          "registered domain (ail list) or a .map file")  # fmt: skip
    try:
        domain = load_domain(cfg.domain, failure=cfg.failure)
    except (FileNotFoundError, UnknownNameError, MapError) as err:
        raise ConfigError("experiment.domain", str(err).strip('"')) from None
    roles = ", ".join(domain.roles)
    for ci, cond in enumerate(cfg.conditions):
        for i, a in enumerate(cfg.agents_for(cond)):
            where = (
                f"experiment.conditions[{ci}].agents.{a.name}"
                if cond.agents.get(a.name)
                else f"experiment.agents[{i}]"
            )
            for field, role, unset in (("role", a.domain_role, not a.role),
                                       ("start_role", a.starts_as, not a.start_role)):  # fmt: skip
                if role not in domain.roles:
                    why = (
                        " (the agent's name: role is not set)" if unset and field == "role" else ""
                    )
                    raise ConfigError(
                        f"{where}.{field}",
                        f"no role {role!r} in domain {domain.name!r}{why}; roles: {roles}",
                    )
    names = [a.name for a in cfg.agents]
    if cfg.record_agent and cfg.record_agent not in names:
        raise ConfigError(
            "experiment.record_agent", f"expected one of {names}, got {cfg.record_agent!r}"
        )
    return domain


def load_experiment(name_or_path: str | Path) -> ExperimentConfig:
    """A shipped experiment by name (``fig2b`` ...) or a TOML file path; ``X@ABLATION``
    is experiment X under its ablation ABLATION."""
    from mdp.registry import REGISTRY

    text = str(name_or_path)
    if "@" in text and not Path(text).exists():
        base, _, ablation = text.rpartition("@")
        return load_experiment(base).ablated(ablation)
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            why = "a folder, not an experiment file" if p.is_dir() else "no such experiment file"
            raise ConfigError(str(p), why)
        try:
            # a byte-order mark at its start ignored (Windows editors write one)
            text = p.read_bytes().removeprefix(codecs.BOM_UTF8).decode("utf-8")
        except UnicodeDecodeError as err:
            raise ConfigError(str(p), f"not UTF-8 text (byte {err.start})") from None
        cfg = parse_experiment(text, source=str(p), base=p.resolve().parent)
        if cfg.name in REGISTRY.names("experiment"):  # its claims and rows are the shipped one's
            folder = REGISTRY.entry("experiment", cfg.name).meta.get("folder")
            if folder is None or p.resolve() != (Path(folder) / "experiment.toml").resolve():
                raise ConfigError(
                    "experiment.name", f"{cfg.name!r} is a shipped experiment's name (its "
                    "claims, figures and report rows would be taken for yours): name yours "
                    "otherwise",
                )  # fmt: skip
        return cfg
    entry = REGISTRY.entry("experiment", str(name_or_path))
    return parse_experiment(
        entry.obj, source=f"experiment {name_or_path}", base=entry.meta.get("folder")
    )


def dump_experiment(cfg: ExperimentConfig) -> str:
    """The resolved experiment as TOML (written to ``config.toml`` of every run). A map
    file's digest follows as a comment, and each strategy file's, so that ``--resume``
    refuses a folder whose map or strategy was edited since (the folder would hold games
    of two experiments)."""
    import hashlib

    import tomli_w

    table = to_table(cfg)
    text = tomli_w.dumps(table)
    files = [("map", cfg.domain)] if cfg.domain.endswith(".map") else []
    files += [("plugin", path) for path in sorted({p for _, _, p in _plugin_refs(table)})]
    for what, path in files:
        try:
            digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        except OSError:  # no such file: resolve() (or the plugin's import) says so, precisely
            continue
        text += f"# {what} {Path(path).name if what == 'map' else path} sha256 {digest}\n"
    return text


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds``: ``N`` means seeds 1..N; ``a,b,c`` lists them; ``a-b`` is a range.
    :func:`format_seeds` writes any tuple of seeds so that this reads it back exactly."""
    text = text.strip()
    form = "N (seeds 1..N), a,b,c or a-b"
    if not re.fullmatch(r"[0-9]+(-[0-9]+|(,[0-9]+)+)?", text.replace(" ", "")):
        raise ConfigError("--seeds", f"expected {form} (digits 0-9), got {text!r}")
    try:
        if "," in text:
            seeds = tuple(int(x) for x in text.split(","))
        elif "-" in text[1:]:
            lo, hi = (int(x) for x in text.split("-", 1))
            if lo > hi:
                raise ConfigError("--seeds", f"expected a range a-b with a <= b, got {text!r}")
            if hi - lo >= MAX_SEEDS:
                raise ConfigError("--seeds", f"expected at most {MAX_SEEDS} seeds, got {text!r}")
            seeds = tuple(range(lo, hi + 1))
        else:
            n = int(text)
            if not 1 <= n <= MAX_SEEDS:
                raise ConfigError("--seeds", f"expected N in [1, {MAX_SEEDS}], got {text!r}")
            seeds = tuple(range(1, n + 1))
    except ConfigError:
        raise
    except ValueError:
        raise ConfigError("--seeds", f"expected {form}, got {text!r}") from None
    if not seeds or any(not 0 <= s <= MAX_SEED for s in seeds):
        raise ConfigError("--seeds", f"expected seeds in [0, 2**63 - 1], got {text!r}")
    if len(set(seeds)) != len(seeds):
        raise ConfigError("--seeds", f"expected distinct seeds, got {text!r}")
    return seeds


def format_seeds(seeds: tuple[int, ...]) -> str:
    """``--seeds`` text that :func:`parse_seeds` reads back as exactly ``seeds`` (a lone
    seed k is ``k-k``: a bare ``k`` would mean seeds 1..k)."""
    if not seeds:
        raise ValueError("no seeds")
    return f"{seeds[0]}-{seeds[0]}" if len(seeds) == 1 else ",".join(map(str, seeds))
