"""Layouts as data: frozen dataclasses for arena geometry, saved to and loaded from TOML.

A layout holds only geometry and the transition rule (walls, doors, rooms, spawn regions, goals,
agent count and radius). Physics constants belong to the env classes in ``icwm_mj.envs``.
Every rectangle is axis-aligned and given by its corners ``lo = (x0, y0)`` and ``hi = (x1, y1)``.

Validation runs on construction, so a bad spec fails on load with a :class:`LayoutError` naming
the offending field (``walls[2].hi``, ``spawn[0]``, ``goals[1]`` ...).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import tomllib
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from icwm_mj.io import atomic_write_text

TRANSITIONS = ("bounded", "wrap")
DOOR_COLORS = ("red", "blue")


class LayoutError(ValueError):
    """A layout spec is malformed; ``field`` names the offending entry."""

    def __init__(self, field_name: str, message: str):
        self.field = field_name
        super().__init__(f"layout field {field_name!r}: {message}")


def _num(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise LayoutError(where, f"expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise LayoutError(where, f"expected a finite number, got {value!r}")
    return float(value)


def _point(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise LayoutError(where, f"expected a pair [x, y], got {value!r}")
    return (_num(value[0], f"{where}[0]"), _num(value[1], f"{where}[1]"))


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle ``[lo.x, hi.x] x [lo.y, hi.y]``."""

    lo: tuple[float, float]
    hi: tuple[float, float]

    def __post_init__(self) -> None:
        # clean numbers: geometry built by arithmetic (0.2 + 0.48) round-trips through TOML/MJCF
        object.__setattr__(self, "lo", tuple(_clean(v) for v in self.lo))
        object.__setattr__(self, "hi", tuple(_clean(v) for v in self.hi))

    @property
    def center(self) -> tuple[float, float]:
        return ((self.lo[0] + self.hi[0]) / 2, (self.lo[1] + self.hi[1]) / 2)

    @property
    def half(self) -> tuple[float, float]:
        return ((self.hi[0] - self.lo[0]) / 2, (self.hi[1] - self.lo[1]) / 2)

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True if (x, y) lies inside the rectangle shrunk by ``margin``."""
        return (self.lo[0] + margin <= x <= self.hi[0] - margin
                and self.lo[1] + margin <= y <= self.hi[1] - margin)

    def overlap_area(self, other: Rect) -> float:
        w = min(self.hi[0], other.hi[0]) - max(self.lo[0], other.lo[0])
        h = min(self.hi[1], other.hi[1]) - max(self.lo[1], other.lo[1])
        return max(w, 0.0) * max(h, 0.0)


@dataclass(frozen=True)
class Wall(Rect):
    """A static box wall (a MuJoCo box geom on the world body)."""

    name: str = ""


@dataclass(frozen=True)
class Door(Rect):
    """A door: a physical sliding body that blocks its gap while closed.

    ``open_axis`` is the axis it slides along to open (``"x"`` or ``"y"``), by its own length.
    """

    name: str = ""
    color: str = "red"
    open_axis: str = "y"
    initially_open: bool = False


@dataclass(frozen=True)
class Layout:
    """The geometry of one scene and its transition rule.

    Attributes:
        env: the env this layout is for (``navigation``, ``give_way``, ``two_door``).
        name: a label (``default``, ``easy``, ``mirror+rotated`` ...).
        bounds: the outer extent of the arena, walls included (used for the free-space grid).
        n_agents: number of agents.
        agent_radius: radius of every agent's sphere/cylinder.
        walls: static walls; they may touch but must not overlap.
        doors: sliding doors (two_door).
        rooms: rooms, free-space rectangles; with ``transition="wrap"`` their sides are portals.
        spawn: spawn regions for agent centres: one shared by all agents, or one per agent.
        goals: fixed goal points, one per agent; empty means goals are drawn from ``goal_region``.
        goal_region: where random goals are drawn from (navigation).
        transition: ``bounded`` (walls block) or ``wrap`` (room sides are portals).
    """

    env: str
    name: str
    bounds: Rect
    n_agents: int
    agent_radius: float
    walls: tuple[Wall, ...] = ()
    doors: tuple[Door, ...] = ()
    rooms: tuple[Rect, ...] = ()
    spawn: tuple[Rect, ...] = ()
    goals: tuple[tuple[float, float], ...] = ()
    goal_region: Rect | None = None
    transition: str = "bounded"

    def __post_init__(self) -> None:
        object.__setattr__(self, "goals", tuple(tuple(_clean(v) for v in g) for g in self.goals))
        validate(self)

    # --- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A plain dict (TOML-ready) of the layout."""
        def rect(r: Rect) -> dict[str, Any]:
            d = {f.name: getattr(r, f.name) for f in dataclasses.fields(r)}
            d["lo"], d["hi"] = list(r.lo), list(r.hi)
            return d

        out: dict[str, Any] = {
            "env": self.env, "name": self.name, "n_agents": self.n_agents,
            "agent_radius": self.agent_radius, "transition": self.transition,
            "bounds": rect(self.bounds),
            "walls": [rect(w) for w in self.walls],
            "doors": [rect(d) for d in self.doors],
            "rooms": [rect(r) for r in self.rooms],
            "spawn": [rect(s) for s in self.spawn],
            "goals": [list(g) for g in self.goals],
        }
        if self.goal_region is not None:
            out["goal_region"] = rect(self.goal_region)
        return out

    def to_toml(self) -> str:
        return tomli_w.dumps(_clean(self.to_dict()))

    @property
    def hash(self) -> str:
        """Content hash (sha256 of the canonical TOML, first 16 hex digits)."""
        return hashlib.sha256(self.to_toml().encode()).hexdigest()[:16]

    def save(self, path: str | os.PathLike) -> Path:
        """Write the layout as TOML, atomically."""
        return atomic_write_text(path, self.to_toml())

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Layout:
        """Build a layout from a plain dict, validating keys and types (errors name the field)."""
        if not isinstance(data, dict):
            raise LayoutError("<root>", "expected a table")
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                raise LayoutError(key, f"unknown key (known: {', '.join(sorted(known))})")
        for key in ("env", "name", "bounds", "n_agents", "agent_radius"):
            if key not in data:
                raise LayoutError(key, "missing required key")
        for key in ("env", "name", "transition"):
            if key in data and not isinstance(data[key], str):
                raise LayoutError(key, f"expected a string, got {data[key]!r}")
        n_agents = data["n_agents"]
        if isinstance(n_agents, bool) or not isinstance(n_agents, int):
            raise LayoutError("n_agents", f"expected an integer, got {n_agents!r}")

        def items(key: str) -> list[Any]:
            value = data.get(key, [])
            if not isinstance(value, list):
                raise LayoutError(key, f"expected a list, got {type(value).__name__}")
            return value

        return cls(
            env=data["env"], name=data["name"],
            bounds=_rect_from(Rect, data["bounds"], "bounds"),
            n_agents=n_agents,
            agent_radius=_num(data["agent_radius"], "agent_radius"),
            walls=tuple(_rect_from(Wall, w, f"walls[{i}]") for i, w in enumerate(items("walls"))),
            doors=tuple(_rect_from(Door, d, f"doors[{i}]") for i, d in enumerate(items("doors"))),
            rooms=tuple(_rect_from(Rect, r, f"rooms[{i}]") for i, r in enumerate(items("rooms"))),
            spawn=tuple(_rect_from(Rect, s, f"spawn[{i}]") for i, s in enumerate(items("spawn"))),
            goals=tuple(_point(g, f"goals[{i}]") for i, g in enumerate(items("goals"))),
            goal_region=(_rect_from(Rect, data["goal_region"], "goal_region")
                         if "goal_region" in data else None),
            transition=data.get("transition", "bounded"),
        )

    @classmethod
    def from_toml(cls, text: str) -> Layout:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise LayoutError("<toml>", f"not valid TOML: {exc}") from exc
        return cls.from_dict(data)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Layout:
        return cls.from_toml(Path(path).read_text())

    def replace(self, **changes: Any) -> Layout:
        """A copy with fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # --- geometry queries ----------------------------------------------------------------
    def free_grid(self, resolution: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where an agent centre can be: cells of ``bounds`` clear of every wall by the radius.

        Doors count as passable (they can be opened). Returns ``(xs (nx,), ys (ny,), free (ny, nx))``
        with cell centres ``xs``, ``ys``.
        """
        res = resolution or self.agent_radius / 4
        (x0, y0), (x1, y1) = self.bounds.lo, self.bounds.hi
        xs = np.arange(x0 + res / 2, x1, res)
        ys = np.arange(y0 + res / 2, y1, res)
        gx, gy = np.meshgrid(xs, ys)
        free = np.ones(gx.shape, bool)
        r = self.agent_radius - 1e-9
        for w in self.walls:
            # distance from the cell centre to the wall rectangle
            dx = np.maximum(np.maximum(w.lo[0] - gx, gx - w.hi[0]), 0.0)
            dy = np.maximum(np.maximum(w.lo[1] - gy, gy - w.hi[1]), 0.0)
            free &= np.hypot(dx, dy) >= r
        return xs, ys, free

    def reachable_grid(self, resolution: float | None = None,
                       sources: tuple[Rect, ...] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Free cells connected (4-neighbour flood fill) to ``sources`` (default: every spawn
        region); same shapes as free_grid. The fill starts from the free cells whose centres lie
        in a source, or, for a source smaller than a cell, from the cell holding its centre.

        With ``transition="wrap"`` room sides are portals, which connect nothing new: the fill is
        the same.
        """
        xs, ys, free = self.free_grid(resolution)
        seen = np.zeros_like(free)
        gx, gy = np.meshgrid(xs, ys)
        for s in self.spawn if sources is None else sources:
            inside = (gx >= s.lo[0]) & (gx <= s.hi[0]) & (gy >= s.lo[1]) & (gy <= s.hi[1])
            if not inside.any():
                inside[np.argmin(abs(ys - s.center[1])), np.argmin(abs(xs - s.center[0]))] = True
            seen |= inside & free
        queue: deque[tuple[int, int]] = deque(zip(*np.nonzero(seen)))
        while queue:
            iy, ix = queue.popleft()
            for jy, jx in ((iy + 1, ix), (iy - 1, ix), (iy, ix + 1), (iy, ix - 1)):
                if 0 <= jy < len(ys) and 0 <= jx < len(xs) and free[jy, jx] and not seen[jy, jx]:
                    seen[jy, jx] = True
                    queue.append((jy, jx))
        return xs, ys, seen

    def wall_clearance(self, x: float, y: float) -> float:
        """Distance from point (x, y) to the nearest wall (0 inside a wall; inf with no walls)."""
        best = math.inf
        for w in self.walls:
            dx = max(w.lo[0] - x, x - w.hi[0], 0.0)
            dy = max(w.lo[1] - y, y - w.hi[1], 0.0)
            best = min(best, math.hypot(dx, dy))
        return best


def _rect_from(kind: type[Rect], data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise LayoutError(where, f"expected a table with lo and hi, got {data!r}")
    names = {f.name for f in dataclasses.fields(kind)}
    for key in data:
        if key not in names:
            raise LayoutError(f"{where}.{key}", f"unknown key (known: {', '.join(sorted(names))})")
    for key in ("lo", "hi"):
        if key not in data:
            raise LayoutError(f"{where}.{key}", "missing required key")
    kwargs: dict[str, Any] = {"lo": _point(data["lo"], f"{where}.lo"), "hi": _point(data["hi"], f"{where}.hi")}
    for f in dataclasses.fields(kind):
        if f.name in ("lo", "hi") or f.name not in data:
            continue
        value, default = data[f.name], f.default
        if type(value) is not type(default):
            raise LayoutError(f"{where}.{f.name}",
                              f"expected {type(default).__name__}, got {type(value).__name__} {value!r}")
        kwargs[f.name] = value
    return kind(**kwargs)


def _clean(value: Any) -> Any:
    """Round floats to 9 decimals so TOML/MJCF carry clean numbers (no 0.30000000000000004)."""
    if isinstance(value, float):
        return round(value, 9) + 0.0
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def validate(layout: Layout) -> None:
    """Check a layout's geometry; raise :class:`LayoutError` naming the first bad field."""
    if not layout.env:
        raise LayoutError("env", "must be a non-empty string")
    if layout.n_agents < 1:
        raise LayoutError("n_agents", f"must be >= 1, got {layout.n_agents}")
    if not layout.agent_radius > 0:
        raise LayoutError("agent_radius", f"must be > 0, got {layout.agent_radius}")
    if layout.transition not in TRANSITIONS:
        raise LayoutError("transition", f"must be one of {TRANSITIONS}, got {layout.transition!r}")
    named = [("bounds", layout.bounds)]
    named += [(f"walls[{i}]", w) for i, w in enumerate(layout.walls)]
    named += [(f"doors[{i}]", d) for i, d in enumerate(layout.doors)]
    named += [(f"rooms[{i}]", r) for i, r in enumerate(layout.rooms)]
    named += [(f"spawn[{i}]", s) for i, s in enumerate(layout.spawn)]
    if layout.goal_region is not None:
        named.append(("goal_region", layout.goal_region))
    for where, r in named:
        if not (r.hi[0] > r.lo[0] and r.hi[1] > r.lo[1]):
            raise LayoutError(f"{where}.hi", f"degenerate rectangle: hi {r.hi} must exceed lo {r.lo} on both axes")
    for i, a in enumerate(layout.walls):
        for j in range(i):
            if a.overlap_area(layout.walls[j]) > 1e-12:
                raise LayoutError(f"walls[{i}]", f"overlaps walls[{j}] ({layout.walls[j].name or j})")
    for i, d in enumerate(layout.doors):
        if d.color not in DOOR_COLORS:
            raise LayoutError(f"doors[{i}].color", f"must be one of {DOOR_COLORS}, got {d.color!r}")
        if d.open_axis not in ("x", "y"):
            raise LayoutError(f"doors[{i}].open_axis", f"must be 'x' or 'y', got {d.open_axis!r}")
    if layout.transition == "wrap" and not layout.rooms:
        raise LayoutError("rooms", "transition 'wrap' needs at least one room")
    if len(layout.spawn) not in (1, layout.n_agents):
        raise LayoutError("spawn", f"needs 1 shared region or one per agent ({layout.n_agents}), got {len(layout.spawn)}")
    if layout.goals and len(layout.goals) != layout.n_agents:
        raise LayoutError("goals", f"needs one goal per agent ({layout.n_agents}), got {len(layout.goals)}")
    if not layout.goals and layout.goal_region is None and layout.env != "two_door":
        raise LayoutError("goals", "give fixed goals or a goal_region")
    r = layout.agent_radius
    for i, s in enumerate(layout.spawn):
        cx, cy = s.center
        if not layout.bounds.contains(cx, cy):
            raise LayoutError(f"spawn[{i}]", "centre lies outside bounds")
        if layout.wall_clearance(cx, cy) < r - 1e-9:
            raise LayoutError(f"spawn[{i}]", f"centre {s.center} lies inside a wall (clearance < radius {r})")
    if not layout.spawn:
        raise LayoutError("spawn", "needs at least one spawn region")
    xs, ys, reach = layout.reachable_grid()
    if not reach.any():
        raise LayoutError("spawn", "no free cell inside any spawn region")
    res = (xs[1] - xs[0]) if len(xs) > 1 else r
    for i, (gx, gy) in enumerate(layout.goals):
        if len(layout.spawn) > 1:  # agent i must reach its own goal from its own spawn region
            _, _, reach = layout.reachable_grid(sources=(layout.spawn[i],))
        ix, iy = int(np.argmin(abs(xs - gx))), int(np.argmin(abs(ys - gy)))
        near = reach[max(iy - 1, 0):iy + 2, max(ix - 1, 0):ix + 2]
        if not layout.bounds.contains(gx, gy) or not near.any() or layout.wall_clearance(gx, gy) < r - res:
            raise LayoutError(f"goals[{i}]", f"goal {(gx, gy)} is not reachable from the spawn regions")


__all__ = ["Layout", "LayoutError", "Rect", "Wall", "Door", "validate", "TRANSITIONS"]
