"""One agent's settings: who it is, and one table per part (docs/PROTOCOL.md §4.2).

An experiment file lists its agents as ``[[agents]]`` tables; each owns three sub-tables,
each the schema and the defaults of one part of the brain::

    [[agents]]
    name = "observer"
    kind = "observer"
    [agents.learner]    # mdp.learner.LearnerSettings: exploration, Dirichlet prior
    epsilon = 0.05
    [agents.observer]   # observer_agent.settings.ObserverSettings: imitation, pricing
    delta = 0.9
    [agents.mentor]     # mentor_agent.settings.MentorSettings: acceptance, trust
    responds = true

The world sends this table, as a map, in every ``Welcome.config``; an agent validates it
with :func:`agent_config` before it plays.
"""

from __future__ import annotations

from typing import Any

import msgspec

from mdp.learner import LearnerSettings
from mentor_agent.settings import MentorSettings
from observer_agent.settings import ObserverSettings
from protocol.errors import InvalidValueError, RemoteProtocolError, field_error, split_validation
from protocol.keys import check_name
from protocol.messages import Kind

__all__ = ["AgentConfig", "agent_config"]


class AgentConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """One agent of an experiment (one process, or one seat of a host, under ``ail run``)."""

    #: unique name: its seat, its random stream, its ledger account, its keys
    name: str
    #: "observer" learns and buys demonstrations, "mentor" sells them, "both" does both
    kind: Kind
    #: the domain role it plays (start cells, rewards, expertise); "" = its name
    role: str = ""
    #: whose start cells it starts from ("" = its own role's); fig2d's mentor starts where
    #: the observer does
    start_role: str = ""
    #: how it learns τ̂ and explores
    learner: LearnerSettings = LearnerSettings()
    #: its observer part (used when kind is observer or both)
    observer: ObserverSettings = ObserverSettings()
    #: its mentor part (used when kind is mentor or both)
    mentor: MentorSettings = MentorSettings()
    #: the brain class that plays it: "agent" (the shipped composite agent of
    #: agent.brain), or a plugin "module:Class" / "path/to/file.py:Class" (a subclass of
    #: agent.brain.Brain built with this table), or an entry point of the group
    #: active_imitation.brain
    brain: str = "agent"

    def __post_init__(self) -> None:
        try:  # a key chunk: the rule of every name on the wire (protocol.keys)
            check_name("name", self.name)
        except InvalidValueError as err:
            raise field_error("name", f"expected {err.expected}, got {self.name!r}") from None
        from agent.brain import brain_class  # (agent.brain imports this module)

        try:  # an unknown or broken plugin fails here, before any game
            brain_class(self.brain)
        except ValueError as err:
            raise field_error("brain", str(err)) from None

    @property
    def domain_role(self) -> str:
        return self.role or self.name

    @property
    def starts_as(self) -> str:
        return self.start_role or self.domain_role

    @property
    def observes(self) -> bool:
        return self.kind.observes

    @property
    def mentors(self) -> bool:
        return self.kind.mentors


def agent_config(table: dict[str, Any], *, path: str = "b.config") -> AgentConfig:
    """A Welcome's config map as settings; RemoteProtocolError naming the bad key."""
    try:
        return msgspec.convert(table, AgentConfig)
    except msgspec.ValidationError as err:
        text, where = split_validation(err)
        raise RemoteProtocolError(
            f"bad agent config: {text}", field=path + where, expected="an agent table"
        ) from None
