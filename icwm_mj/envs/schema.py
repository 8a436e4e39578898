"""State schema: the name, tag, owner and dynamics flag of every variable an array carries.

Everything downstream (graphs, masks, metrics, plots, viewer) addresses variables by these names
(``agent0.x``, ``agent1.lidar07``, ``door_red.state``, ``agent0.ux``), never by bare indices.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from icwm_mj.settings import MISSING as MISSING  # re-exported: the paper's missing value (tigramite missing_flag)

TAGS = ("position", "velocity", "heading", "door", "goal", "lidar", "relative", "action", "reward")


@dataclass(frozen=True)
class Var:
    """One variable: its unique name, tag (one of ``TAGS``), owning agent (or None) and whether
    it changes over time within an episode (``dynamic``)."""

    name: str
    tag: str
    agent: int | None = None
    dynamic: bool = True

    def __post_init__(self) -> None:
        if self.tag not in TAGS:
            raise ValueError(f"Var {self.name!r}: tag {self.tag!r} not in {TAGS}")


@dataclass(frozen=True)
class Schema:
    """An ordered tuple of variables; column ``k`` of an array with this schema is ``vars[k]``."""

    vars: tuple[Var, ...]

    def __post_init__(self) -> None:
        names = [v.name for v in self.vars]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"Schema: duplicate variable names {sorted(dup)}")

    def __len__(self) -> int:
        return len(self.vars)

    def __iter__(self):
        return iter(self.vars)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.vars)

    def index(self, name: str) -> int:
        """Column of variable ``name``; a KeyError lists near names if absent."""
        for k, v in enumerate(self.vars):
            if v.name == name:
                return k
        raise KeyError(f"no variable {name!r} in schema (has {len(self.vars)}: {', '.join(self.names[:8])}...)")

    def indices(self, *, tag: str | None = None, agent: int | None = None,
                dynamic: bool | None = None) -> list[int]:
        """Columns whose variables match every given filter."""
        return [k for k, v in enumerate(self.vars)
                if (tag is None or v.tag == tag) and (agent is None or v.agent == agent)
                and (dynamic is None or v.dynamic == dynamic)]

    def __add__(self, other: Schema) -> Schema:
        return Schema(self.vars + other.vars)

    def to_list(self) -> list[dict[str, Any]]:
        return [{"name": v.name, "tag": v.tag, "agent": v.agent, "dynamic": v.dynamic} for v in self.vars]

    @classmethod
    def from_list(cls, items: list[dict[str, Any]]) -> Schema:
        return cls(tuple(Var(d["name"], d["tag"], d.get("agent"), bool(d.get("dynamic", True))) for d in items))


def planar_kinematics(agent: int) -> list[Var]:
    """``agent{i}.x, .y, .vx, .vy``: the position and velocity block of a planar agent."""
    return [Var(f"agent{agent}.x", "position", agent), Var(f"agent{agent}.y", "position", agent),
            Var(f"agent{agent}.vx", "velocity", agent), Var(f"agent{agent}.vy", "velocity", agent)]
