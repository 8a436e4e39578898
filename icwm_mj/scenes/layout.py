"""Layouts as data: frozen dataclasses for arena geometry, saved to and loaded from TOML.

A layout holds only geometry and the transition rule (walls, doors, rooms, spawn regions, goals,
agent count and radius). Physics constants belong to the env classes in ``icwm_mj.envs``.
Every rectangle is axis-aligned and given by its corners ``lo = (x0, y0)`` and ``hi = (x1, y1)``.

Validation runs on construction, so a bad spec fails on load with a :class:`LayoutError` naming
the offending field (``walls[2].hi``, ``spawn[0]``, ``goals[1]`` ...).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import tomli_w
from scipy import ndimage

from icwm_mj.io import atomic_write_text
from icwm_mj.settings import SETTINGS, settings_for

TRANSITIONS = ("bounded", "wrap")
DOOR_COLORS = ("red", "blue")

# The spec language's limits (docs/layouts.md); each env's agent range and the fields it uses
# are its record's ``SceneRules`` (icwm_mj.settings), which ``icwm_mj.envs.make`` checks too.
MAX_COORD = 1000.0           # |x|, |y| of every corner and goal (m)
MIN_RADIUS, MAX_RADIUS = 1e-3, 10.0
MAX_WALLS, MAX_DOORS, MAX_ROOMS = 256, 8, 64
MAX_GRID_CELLS = 1_000_000   # free-space grid (cells of agent_radius / 4 over bounds)
SPAWN_GAP = 0.05             # start points at least 2 r + SPAWN_GAP apart (VMAS's rule)
DRAW_TRIES = 200             # rejection draws per start point before the lattice fallback
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,79}")
PART_RE = re.compile(r"[A-Za-z0-9_-]{1,40}")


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
    def grid_axes(self, resolution: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres ``xs (nx,)``, ``ys (ny,)`` of the free-space grid over ``bounds`` (default
        resolution: a quarter of the agent radius). The cell count is checked before anything is
        allocated: more than ``MAX_GRID_CELLS`` is a :class:`LayoutError`."""
        where = "agent_radius" if resolution is None else "resolution"
        res = self.agent_radius / 4 if resolution is None else resolution
        if isinstance(res, bool) or not isinstance(res, (int, float)) or not math.isfinite(res) or res <= 0:
            raise LayoutError(where, f"grid resolution must be a positive number, got {res!r}")
        (x0, y0), (x1, y1) = self.bounds.lo, self.bounds.hi
        nx, ny = math.ceil((x1 - x0) / res - 0.5), math.ceil((y1 - y0) / res - 0.5)
        if max(nx, 1) * max(ny, 1) > MAX_GRID_CELLS:
            raise LayoutError("bounds" if resolution is None else "resolution",
                              f"bounds {x1 - x0:g} x {y1 - y0:g} m at grid resolution {res:g} m "
                              f"(agent_radius / 4) need {nx * ny:.3g} cells, at most {MAX_GRID_CELLS:,} "
                              f"are allowed: use smaller bounds or a larger agent_radius")
        return np.arange(x0 + res / 2, x1, res), np.arange(y0 + res / 2, y1, res)

    def free_grid(self, resolution: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where an agent centre can be: cells of ``bounds`` clear of every wall by the radius.

        Doors count as passable (they can be opened). Returns ``(xs (nx,), ys (ny,), free (ny, nx))``
        with cell centres ``xs``, ``ys``.
        """
        xs, ys, free, _ = _components(self, resolution)
        return xs.copy(), ys.copy(), free.copy()

    def reachable_grid(self, resolution: float | None = None,
                       sources: tuple[Rect, ...] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Free cells connected to ``sources`` (default: every spawn region); same shapes as
        free_grid. Two neighbouring cells (4-neighbourhood) are connected when the whole segment
        between their centres keeps the agent radius from every wall, so a connection on the grid
        is a real path (a gap narrower than the grid resolves is conservatively closed). A source
        connects through the cells whose centres lie in it, or, when it holds none, through the
        nearest free cells an L-shaped wall-free path leads to from its centre.

        With ``transition="wrap"`` room sides are portals, which connect nothing new: the fill is
        the same.
        """
        xs, ys, free, labels = _components(self, resolution)
        keep = set()
        for s in self.spawn if sources is None else sources:
            keep |= _source_labels(self, xs, ys, free, labels, s)
        seen = np.isin(labels, sorted(keep)) & free
        return xs.copy(), ys.copy(), seen

    def wall_clearance(self, x: float, y: float) -> float:
        """Distance from point (x, y) to the nearest wall (0 inside a wall; inf with no walls)."""
        return self.clearance(_Box((x, y), (x, y)))

    def clearance(self, region: Any, doors: bool = False) -> float:
        """Smallest distance from any point of the rectangle ``region`` to a wall (and, with
        ``doors``, to a door in its initial position); 0 where they touch, inf with none."""
        best = math.inf
        obstacles: list[Any] = list(self.walls)
        if doors:
            obstacles += [_door_at_start(d) for d in self.doors]
        for w in obstacles:
            best = min(best, rect_distance(region, w))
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


class _Box(NamedTuple):
    """A bare rectangle (no rounding) for geometry queries: segments, points, door positions."""

    lo: tuple[float, float]
    hi: tuple[float, float]


def rect_distance(a: Any, b: Any) -> float:
    """Distance between two axis-aligned rectangles (0 where they touch or overlap)."""
    dx = max(b.lo[0] - a.hi[0], a.lo[0] - b.hi[0], 0.0)
    dy = max(b.lo[1] - a.hi[1], a.lo[1] - b.hi[1], 0.0)
    return math.hypot(dx, dy)


def _door_at_start(d: Door) -> _Box:
    """Where door ``d`` is at the start of an episode (slid by its length when initially open)."""
    if not d.initially_open:
        return _Box(d.lo, d.hi)
    k = 0 if d.open_axis == "x" else 1
    shift = d.hi[k] - d.lo[k]
    lo, hi = list(d.lo), list(d.hi)
    lo[k] += shift
    hi[k] += shift
    return _Box(tuple(lo), tuple(hi))


def _block(axis: np.ndarray, lo: float, hi: float, pad: int = 0) -> slice:
    """Indices of ``axis`` (sorted) within [lo, hi], widened by ``pad`` on each side."""
    i0 = max(int(np.searchsorted(axis, lo, "left")) - pad, 0)
    i1 = min(int(np.searchsorted(axis, hi, "right")) + pad, len(axis))
    return slice(i0, i1)


@functools.lru_cache(maxsize=8)
def _components(layout: Layout, resolution: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(xs, ys, free, labels)``: the free-cell grid and its connected components (labels (ny, nx),
    0 on blocked cells; cells joined by wall-free segments). Cached per layout (layouts are frozen)."""
    xs, ys = layout.grid_axes(resolution)
    ny, nx = len(ys), len(xs)
    r = layout.agent_radius - 1e-9
    free = np.ones((ny, nx), bool)
    h = np.ones((ny, max(nx - 1, 0)), bool)         # segment (xs[i], ys[j]) - (xs[i+1], ys[j])
    v = np.ones((max(ny - 1, 0), nx), bool)         # segment (xs[i], ys[j]) - (xs[i], ys[j+1])
    for w in layout.walls:                           # only the cells within reach of each wall
        bx, by = _block(xs, w.lo[0] - r, w.hi[0] + r, 1), _block(ys, w.lo[1] - r, w.hi[1] + r, 1)
        gx, gy = xs[bx][None, :], ys[by][:, None]
        ddx = np.maximum(np.maximum(w.lo[0] - gx, gx - w.hi[0]), 0.0)
        ddy = np.maximum(np.maximum(w.lo[1] - gy, gy - w.hi[1]), 0.0)
        free[by, bx] &= np.hypot(ddx, ddy) >= r
        hx = slice(bx.start, min(bx.stop, nx - 1))
        if hx.stop > hx.start:
            x0, x1 = xs[hx][None, :], xs[hx.start + 1:hx.stop + 1][None, :]
            sdx = np.maximum(np.maximum(w.lo[0] - x1, x0 - w.hi[0]), 0.0)
            h[by, hx] &= np.hypot(sdx, ddy) >= r
        vy = slice(by.start, min(by.stop, ny - 1))
        if vy.stop > vy.start:
            y0, y1 = ys[vy][:, None], ys[vy.start + 1:vy.stop + 1][:, None]
            sdy = np.maximum(np.maximum(w.lo[1] - y1, y0 - w.hi[1]), 0.0)
            v[vy, bx] &= np.hypot(ddx, sdy) >= r
    h &= free[:, :-1] & free[:, 1:]
    v &= free[:-1, :] & free[1:, :]
    # components of the cell graph: cells at even, edges at odd positions of a twice-as-fine grid,
    # labelled with 4-connectivity (odd-odd positions stay empty, so only edges join cells)
    fine = np.zeros((2 * ny - 1, 2 * nx - 1), bool)
    fine[::2, ::2], fine[::2, 1::2], fine[1::2, ::2] = free, h, v
    labels = ndimage.label(fine)[0][::2, ::2].copy()          # 0 on blocked cells (never a source)
    for arr in (xs, ys, free, labels):
        arr.setflags(write=False)
    return xs, ys, free, labels


def _source_labels(layout: Layout, xs: np.ndarray, ys: np.ndarray, free: np.ndarray, labels: np.ndarray,
                   region: Any) -> set[int]:
    """Component labels a region (or point: lo == hi) connects to (see ``reachable_grid``)."""
    bx, by = _block(xs, region.lo[0], region.hi[0]), _block(ys, region.lo[1], region.hi[1])
    if bx.stop > bx.start and by.stop > by.start:
        inside = free[by, bx]
        if inside.any():
            return set(np.unique(labels[by, bx][inside]).tolist())
    cx, cy = (region.lo[0] + region.hi[0]) / 2, (region.lo[1] + region.hi[1]) / 2
    r = layout.agent_radius - 1e-9
    out: set[int] = set()
    ix, iy = int(np.searchsorted(xs, cx)), int(np.searchsorted(ys, cy))
    for jx in (ix - 1, ix):
        for jy in (iy - 1, iy):
            if not (0 <= jx < len(xs) and 0 <= jy < len(ys) and free[jy, jx]):
                continue
            px, py = float(xs[jx]), float(ys[jy])
            for corner in ((px, cy), (cx, py)):          # the two L-shaped paths centre -> cell
                legs = (_Box((min(cx, corner[0]), min(cy, corner[1])), (max(cx, corner[0]), max(cy, corner[1]))),
                        _Box((min(px, corner[0]), min(py, corner[1])), (max(px, corner[0]), max(py, corner[1]))))
                if all(layout.clearance(leg) >= r for leg in legs):
                    out.add(int(labels[jy, jx]))
                    break
    return out


def min_separation(agent_radius: float) -> float:
    """Smallest distance between any two drawn start points (agents, random goals): 2r + 0.05,
    VMAS's spawn rule (0.25 for r = 0.1)."""
    return round(2 * agent_radius + SPAWN_GAP, 9)


def spawn_boxes(layout: Layout) -> list[Rect]:
    """The regions the env draws start points from, in draw order: one per agent (its own spawn
    region, or the shared one), then one per agent for random goals (``goal_region``)."""
    n = layout.n_agents
    boxes = list(layout.spawn) if len(layout.spawn) == n else [layout.spawn[0]] * n
    if not layout.goals and layout.goal_region is not None:
        boxes += [layout.goal_region] * n
    return boxes


def lattice(box: Any, spacing: float) -> np.ndarray:
    """(k, 2) points of a square lattice of ``spacing`` centred in ``box`` (at least one point)."""
    axes = []
    for a in (0, 1):
        w = box.hi[a] - box.lo[a]
        k = int(math.floor(w / spacing + 1e-9))
        axes.append(box.lo[a] + (w - k * spacing) / 2 + spacing * np.arange(k + 1))
    gx, gy = np.meshgrid(*axes)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def lattice_count(box: Any, spacing: float) -> int:
    """Number of points of :func:`lattice` (computed without building it)."""
    return math.prod(int(math.floor((box.hi[a] - box.lo[a]) / spacing + 1e-9)) + 1 for a in (0, 1))


def capacity_shortfall(boxes: list[Any], spacing: float) -> int | None:
    """The first box index whose lattice cannot take its point, or None when every draw fits.

    Sufficient condition of the lattice fallback of :func:`draw_separated`: a point on the lattice
    of the same box blocks one lattice point (itself); any other point blocks at most four (a
    square lattice of spacing d has at most four points within an open disc of radius d). So
    point k always finds a free lattice point of its box when
    ``count(box_k) >= 1 + same_k + 4 * near_k``, where ``near_k`` counts the earlier points of
    other boxes closer than ``spacing`` to box k (points of farther boxes block nothing in it).
    """
    for k, box in enumerate(boxes):
        same = sum(1 for b in boxes[:k] if b == box)
        near = sum(1 for b in boxes[:k] if b != box and rect_distance(b, box) < spacing)
        need = 1 + same + 4 * near
        if lattice_count(box, spacing) < need:
            return k
    return None


def draw_separated(rng: np.random.Generator, boxes: list[Any], spacing: float,
                   tries: int = DRAW_TRIES) -> np.ndarray:
    """(len(boxes), 2) points, point k uniform in ``boxes[k]``, pairwise at least ``spacing``
    apart: rejection sampling (the VMAS rule) with at most ``tries`` draws per point, then, if that
    runs out, every point again on its box's lattice (chosen at random among the free ones), which
    always succeeds for boxes that pass :func:`capacity_shortfall` (the validator checks it).
    """
    pts: list[np.ndarray] = []
    budget = tries * len(boxes)
    while len(pts) < len(boxes) and budget > 0:
        box = boxes[len(pts)]
        p = rng.uniform(box.lo, box.hi)
        budget -= 1
        if all(np.hypot(*(p - q)) >= spacing for q in pts):
            pts.append(p)
    if len(pts) == len(boxes):
        return np.array(pts).reshape(len(boxes), 2)
    chosen = np.zeros((0, 2))
    for k, box in enumerate(boxes):
        cand = lattice(box, spacing)
        if len(chosen):
            diff = cand[:, None, :] - chosen[None, :, :]
            cand = cand[(np.hypot(diff[..., 0], diff[..., 1]) >= spacing - 1e-12).all(axis=1)]
        if not len(cand):
            raise LayoutError("spawn", f"no room for start point {k} at separation {spacing:g} "
                              f"(the layout's capacity check should have refused it)")
        chosen = np.vstack([chosen, cand[rng.integers(len(cand))]])
    return chosen


def _inside(outer: Rect, inner: Any, eps: float = 1e-9) -> bool:
    return (inner.lo[0] >= outer.lo[0] - eps and inner.lo[1] >= outer.lo[1] - eps
            and inner.hi[0] <= outer.hi[0] + eps and inner.hi[1] <= outer.hi[1] + eps)


def validate(layout: Layout) -> None:
    """Prove what the env will do with ``layout``, or raise :class:`LayoutError` naming the
    first bad field. Checks, in order: names and types, number ranges (``SceneRules.agent_range``,
    ``MAX_COORD``, radius, counts), which fields the env uses, rectangles inside ``bounds``, walls
    not overlapping, the free-space grid's size (before allocating it), every spawn region and the
    goal region wholly clear of walls (and doors) by the agent radius, fixed goals clear of walls,
    room for every start point at ``min_separation`` (:func:`capacity_shortfall`, the guarantee of
    the env's bounded sampler), and each agent's goal reachable from its spawn region (flood fill
    over segments that keep the radius from every wall)."""
    # --- names, types and ranges (cheap checks first: nothing below allocates by the spec)
    if not isinstance(layout.env, str) or layout.env not in SETTINGS:
        raise LayoutError("env", f"must be one of {tuple(SETTINGS)}, got {layout.env!r}")
    rules = settings_for(layout.env).scene
    if not isinstance(layout.name, str) or not NAME_RE.fullmatch(layout.name):
        raise LayoutError("name", f"must be 1-80 characters of letters, digits and _ . + - starting with a "
                          f"letter or digit (it becomes part of file names), got {layout.name!r}")
    n = layout.n_agents
    lo_n, hi_n = rules.agent_range
    if isinstance(n, bool) or not isinstance(n, int):
        raise LayoutError("n_agents", f"expected an integer, got {n!r}")
    if not lo_n <= n <= hi_n:
        span = f"exactly {lo_n}" if lo_n == hi_n else f"{lo_n} to {hi_n}"
        raise LayoutError("n_agents",
                          f"env {layout.env!r} takes {span} agents, got {n if abs(n) < 10**9 else f'{n:.3g}'}")
    r = layout.agent_radius
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not (MIN_RADIUS <= r <= MAX_RADIUS):
        raise LayoutError("agent_radius", f"must be a number in [{MIN_RADIUS}, {MAX_RADIUS}] m, got {r!r}")
    if layout.transition not in TRANSITIONS:
        raise LayoutError("transition", f"must be one of {TRANSITIONS}, got {layout.transition!r}")
    for key, limit in (("walls", MAX_WALLS), ("doors", MAX_DOORS), ("rooms", MAX_ROOMS)):
        if len(getattr(layout, key)) > limit:
            raise LayoutError(key, f"at most {limit} entries, got {len(getattr(layout, key))}")
    named: list[tuple[str, Any]] = [("bounds", layout.bounds)]
    named += [(f"walls[{i}]", w) for i, w in enumerate(layout.walls)]
    named += [(f"doors[{i}]", d) for i, d in enumerate(layout.doors)]
    named += [(f"rooms[{i}]", x) for i, x in enumerate(layout.rooms)]
    named += [(f"spawn[{i}]", s) for i, s in enumerate(layout.spawn)]
    if layout.goal_region is not None:
        named.append(("goal_region", layout.goal_region))
    for where, rect in named:
        for end in ("lo", "hi"):
            for a, v in enumerate(getattr(rect, end)):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not abs(v) <= MAX_COORD:
                    raise LayoutError(f"{where}.{end}[{a}]", f"must be a number within +-{MAX_COORD:g} m, got {v!r}")
        if not (rect.hi[0] > rect.lo[0] and rect.hi[1] > rect.lo[1]):
            raise LayoutError(f"{where}.hi",
                              f"degenerate rectangle: hi {rect.hi} must exceed lo {rect.lo} on both axes")
        if where != "bounds" and not _inside(layout.bounds, rect):
            raise LayoutError(where, f"rectangle {rect.lo}..{rect.hi} reaches outside bounds "
                              f"{layout.bounds.lo}..{layout.bounds.hi}")
    for i, g in enumerate(layout.goals):
        if len(g) != 2 or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not abs(v) <= MAX_COORD
                              for v in g):
            raise LayoutError(f"goals[{i}]", f"must be a point [x, y] within +-{MAX_COORD:g} m, got {g!r}")
        if not layout.bounds.contains(*g):
            raise LayoutError(f"goals[{i}]", f"goal {tuple(g)} lies outside bounds")
    seen: dict[str, str] = {}
    for i, w in enumerate(layout.walls):
        label = w.name or str(i)
        if not isinstance(w.name, str) or not PART_RE.fullmatch(w.name or "x"):
            raise LayoutError(f"walls[{i}].name", f"letters, digits, _ and - only (at most 40), got {w.name!r}")
        if label in seen:
            raise LayoutError(f"walls[{i}].name", f"{label!r} is already the name of {seen[label]} "
                              f"(an unnamed wall is named by its index)")
        seen[label] = f"walls[{i}]"
    doors_seen: dict[str, int] = {}
    for i, d in enumerate(layout.doors):
        if not isinstance(d.name, str) or not PART_RE.fullmatch(d.name):
            raise LayoutError(f"doors[{i}].name", f"needs 1-40 letters, digits, _ or -, got {d.name!r}")
        if d.name in doors_seen:
            raise LayoutError(f"doors[{i}].name", f"{d.name!r} is already the name of doors[{doors_seen[d.name]}]")
        doors_seen[d.name] = i
        if d.color not in DOOR_COLORS:
            raise LayoutError(f"doors[{i}].color", f"must be one of {DOOR_COLORS}, got {d.color!r}")
        if d.open_axis not in ("x", "y"):
            raise LayoutError(f"doors[{i}].open_axis", f"must be 'x' or 'y', got {d.open_axis!r}")
        if not isinstance(d.initially_open, bool):
            raise LayoutError(f"doors[{i}].initially_open", f"expected true or false, got {d.initially_open!r}")
    # --- which fields the env uses: a field it would ignore is refused, not dropped silently
    colors = sorted(d.color for d in layout.doors)
    if rules.door_colors and colors != sorted(rules.door_colors):
        need = " and ".join(f"one {c}" for c in rules.door_colors)
        raise LayoutError("doors", f"{layout.env} needs exactly {need} door, got {colors}")
    if not rules.door_colors and layout.doors:
        who = " / ".join(e for e, s in SETTINGS.items() if s.scene.door_colors)
        raise LayoutError("doors", f"env {layout.env!r} has no doors (only {who} opens them)")
    if layout.transition not in rules.transitions:
        who = " / ".join(e for e, s in SETTINGS.items() if layout.transition in s.scene.transitions)
        raise LayoutError("transition", f"env {layout.env!r} only implements "
                          f"{', '.join(map(repr, rules.transitions))} ({layout.transition} is {who}'s)")
    if rules.goals == "none":
        if layout.goals or layout.goal_region is not None:
            raise LayoutError("goals" if layout.goals else "goal_region", f"{layout.env} has no goals (the task is "
                              f"{rules.task}): leave goals and goal_region out")
    else:
        if layout.goals and layout.goal_region is not None:
            raise LayoutError("goal_region", "give fixed goals or a goal_region, not both")
        if not layout.goals and layout.goal_region is None:
            raise LayoutError("goals", "give fixed goals or a goal_region")
        if rules.goals == "fixed" and not layout.goals:
            raise LayoutError("goal_region", f"{layout.env} uses fixed goals (one per agent), not a goal_region")
    if layout.transition == "wrap" and not layout.rooms:
        raise LayoutError("rooms", "transition 'wrap' needs at least one room")
    if not layout.spawn:
        raise LayoutError("spawn", "needs at least one spawn region")
    if len(layout.spawn) not in (1, n):
        raise LayoutError("spawn", f"needs 1 shared region or one per agent ({n}), got {len(layout.spawn)}")
    if layout.goals and len(layout.goals) != n:
        raise LayoutError("goals", f"needs one goal per agent ({n}), got {len(layout.goals)}")
    # --- geometry
    if layout.walls:                                 # pairwise overlap areas, all at once
        lo = np.array([w.lo for w in layout.walls])
        hi = np.array([w.hi for w in layout.walls])
        ext = np.maximum(np.minimum(hi[:, None], hi[None]) - np.maximum(lo[:, None], lo[None]), 0.0)
        hits = np.tril((ext[..., 0] * ext[..., 1]) > 1e-12, k=-1)
        if hits.any():
            i = int(np.flatnonzero(hits.any(axis=1))[0])
            j = int(np.flatnonzero(hits[i])[0])
            raise LayoutError(f"walls[{i}]", f"overlaps walls[{j}] ({layout.walls[j].name or j})")
    layout.grid_axes()                               # refuses an oversized grid before allocating it
    tol = r - 1e-9
    regions = [(f"spawn[{i}]", s) for i, s in enumerate(layout.spawn)]
    if layout.goal_region is not None:
        regions.append(("goal_region", layout.goal_region))
    for where, region in regions:
        if layout.clearance(region, doors=True) < tol:
            raise LayoutError(where, f"region {region.lo}..{region.hi} is not clear of the walls by the agent "
                              f"radius {r}: every point of it must be a free agent centre "
                              f"(shrink it by the radius where it meets a wall)")
    for i, g in enumerate(layout.goals):
        if layout.wall_clearance(*g) < tol:
            raise LayoutError(f"goals[{i}]", f"goal {tuple(g)} is not reachable: closer than the agent radius "
                              f"{r} to a wall")
    for i, room in enumerate(layout.rooms if layout.transition == "wrap" else ()):
        for j, w in enumerate(layout.walls):          # a portal room must be free space
            if room.overlap_area(w) > 1e-12:
                raise LayoutError(f"rooms[{i}]", f"overlaps walls[{j}] ({w.name or j}): with transition "
                                  f"'wrap' rooms are free space whose sides are portals")
    d = min_separation(r)
    boxes = spawn_boxes(layout)
    k = capacity_shortfall(boxes, d)
    if k is not None:
        where = ("spawn" if len(layout.spawn) == 1 else f"spawn[{k}]") if k < n else "goal_region"
        what = f"{n} agents" + (" and their goals" if len(boxes) > n else "")
        raise LayoutError(where, f"no guaranteed room for {what} at separation {d:g} m (2 r + {SPAWN_GAP}): "
                          f"start point {k} may find no place in {boxes[k].lo}..{boxes[k].hi}; enlarge the "
                          f"region or use fewer agents")
    xs, ys, free, labels = _components(layout, None)
    spawn_of = [layout.spawn[i if len(layout.spawn) == n else 0] for i in range(n)]
    cache: dict[Any, set[int]] = {}

    def comps(region: Any) -> set[int]:
        if region not in cache:
            cache[region] = _source_labels(layout, xs, ys, free, labels, region)
        return cache[region]

    for _i, s in enumerate(spawn_of):
        if not comps(s):
            raise LayoutError(f"spawn[{layout.spawn.index(s)}]", "no free cell of the grid reachable from this region")
    if rules.goals == "none":
        return
    for i in range(n):
        target, where = ((_Box(layout.goals[i], layout.goals[i]), f"goals[{i}]") if layout.goals
                         else (layout.goal_region, "goal_region"))
        if not comps(spawn_of[i]) & comps(target):
            raise LayoutError(where, f"agent {i}'s goal is not reachable from its spawn region "
                              f"{spawn_of[i].lo}..{spawn_of[i].hi} (walls close every path of an agent of "
                              f"radius {r})")


__all__ = ["Layout", "LayoutError", "Rect", "Wall", "Door", "validate", "TRANSITIONS",
           "min_separation", "spawn_boxes", "draw_separated", "capacity_shortfall", "rect_distance"]
