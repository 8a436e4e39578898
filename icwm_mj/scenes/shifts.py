"""The paper's seven shifted layouts, as composable transforms of :class:`Layout` specs.

Each shift maps a layout to a new, validated layout, so shifts compose (``apply_shifts(layout,
["rotated", "mirror"])``) and apply to a user's own layouts as well as to the defaults. The
building blocks are generic geometry maps (:func:`reflect`, :func:`rotate`, :func:`stretch`,
:func:`widen_bay`) and start-state or transition-rule changes (:func:`wrapped`,
:func:`anti_causal`); :data:`SHIFTS` names the paper's variants per env:

two_door
    ``stretched``: one grid column inserted in the middle room and four rows inserted in the
    first interior row (the rooms grow to 4 x 8 cells in the middle, 3 x 8 at the sides): the
    agents reach coordinates the default never has (y up to 2.6 m instead of 1.4 m).
    ``rotated``: 90 degrees counter-clockwise about the centre of ``bounds``.
    ``mirror``: reflected left-right about the centre of ``bounds`` (agents start in the right
    room; the red door is on the right of the middle room).
    ``wrapped``: ``transition = "wrap"``, geometry byte-identical (room sides become portals).
    ``anti_causal``: blue door open and red door closed at the start (the configuration the task
    order forbids), geometry identical.
give_way
    ``easy``: the bay widened five-fold along x (0.4 -> 2.0 m), everything else unchanged.
    ``mirror``: reflected about the corridor's centre line, so the bay lies below the corridor.

A shift's name is appended to ``layout.name`` (``default`` -> ``rotated`` -> ``rotated+mirror``);
an involution (``mirror``) applied twice cancels, names included, so mirror(mirror(L)) == L.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from icwm_mj.scenes.defaults import TWO_DOOR_CELL
from icwm_mj.scenes.layout import Door, Layout, LayoutError, Rect

Point = tuple[float, float]
EDGE_TOL = 1e-9


def _map(layout: Layout, fn: Callable[[float, float], Point], swap_axes: bool = False) -> dict[str, Any]:
    """Every rectangle and point of ``layout`` mapped by ``fn``; returns Layout field overrides.

    Rectangles map by their corners (the result is the corners' bounding box, which is exact for
    reflections, quarter turns and axis-wise maps). ``swap_axes`` swaps the doors' ``open_axis``.
    """
    def rect(r: Rect) -> Any:
        (x0, y0), (x1, y1) = fn(*r.lo), fn(*r.hi)
        changes: dict[str, Any] = {"lo": (min(x0, x1), min(y0, y1)), "hi": (max(x0, x1), max(y0, y1))}
        if swap_axes and isinstance(r, Door):
            changes["open_axis"] = "y" if r.open_axis == "x" else "x"
        return dataclasses.replace(r, **changes)

    return {
        "bounds": rect(layout.bounds),
        "walls": tuple(rect(w) for w in layout.walls),
        "doors": tuple(rect(d) for d in layout.doors),
        "rooms": tuple(rect(r) for r in layout.rooms),
        "spawn": tuple(rect(s) for s in layout.spawn),
        "goals": tuple(fn(*g) for g in layout.goals),
        "goal_region": None if layout.goal_region is None else rect(layout.goal_region),
    }


def _renamed(layout: Layout, shift: str, involution: bool = False) -> str:
    parts = [] if layout.name == "default" else layout.name.split("+")
    if involution and parts and parts[-1] == shift:
        parts.pop()
    else:
        parts.append(shift)
    return "+".join(parts) or "default"


# ---------------------------------------------------------------------- geometry maps
def reflect(layout: Layout, axis: str, about: float | None = None, name: str = "mirror") -> Layout:
    """Mirror the layout across the line ``axis = about`` (``axis`` "x": left-right).

    ``about`` defaults to the centre of ``bounds`` along ``axis``.
    """
    if axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
    k = 0 if axis == "x" else 1
    c = layout.bounds.center[k] if about is None else float(about)
    fn = (lambda x, y: (2 * c - x, y)) if k == 0 else (lambda x, y: (x, 2 * c - y))
    return layout.replace(name=_renamed(layout, name, involution=True), **_map(layout, fn))


def rotate(layout: Layout, quarter_turns: int = 1, name: str = "rotated") -> Layout:
    """Rotate by ``quarter_turns`` x 90 degrees counter-clockwise about the centre of ``bounds``.

    Doors swap their ``open_axis`` on odd turns (they still slide towards +axis).
    """
    cx, cy = layout.bounds.center
    out = layout
    for _ in range(quarter_turns % 4):
        out = out.replace(**_map(out, lambda x, y: (cx - (y - cy), cy + (x - cx)), swap_axes=True))
    return out.replace(name=_renamed(layout, name))


def stretch(layout: Layout, axis: str, at: float, amount: float, name: str = "stretched") -> Layout:
    """Insert ``amount`` metres of space along ``axis`` at the cut ``axis = at``.

    Everything beyond the cut moves by ``amount``; rectangles that straddle the cut (walls, rooms,
    spawn regions, bounds) grow by it. Doors keep their size, so no door may straddle the cut, and
    no rectangle edge may lie on it (that would open a gap in a wall).
    """
    if axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
    if not amount > 0:
        raise ValueError(f"amount must be > 0, got {amount!r}")
    k = 0 if axis == "x" else 1
    for where, r in _named_rects(layout):
        if abs(r.lo[k] - at) < EDGE_TOL or abs(r.hi[k] - at) < EDGE_TOL:
            raise LayoutError(where, f"an edge lies on the stretch cut {axis} = {at}")
    for i, d in enumerate(layout.doors):
        if d.lo[k] < at < d.hi[k]:
            raise LayoutError(f"doors[{i}]", f"the stretch cut {axis} = {at} crosses the door")

    def fn(x: float, y: float) -> Point:
        p = [x, y]
        if p[k] > at:
            p[k] += amount
        return (p[0], p[1])

    return layout.replace(name=_renamed(layout, name), **_map(layout, fn))


def _named_rects(layout: Layout) -> list[tuple[str, Rect]]:
    out: list[tuple[str, Rect]] = [("bounds", layout.bounds)]
    out += [(f"walls[{i}]", w) for i, w in enumerate(layout.walls)]
    out += [(f"doors[{i}]", d) for i, d in enumerate(layout.doors)]
    out += [(f"rooms[{i}]", r) for i, r in enumerate(layout.rooms)]
    out += [(f"spawn[{i}]", s) for i, s in enumerate(layout.spawn)]
    if layout.goal_region is not None:
        out.append(("goal_region", layout.goal_region))
    return out


def _cell_cut(layout: Layout, k: int, preferred: float, cell: float) -> float:
    """The cell centre nearest ``preferred`` along axis ``k`` that no door straddles and no edge
    touches (cells counted from ``bounds.lo``)."""
    lo, hi = layout.bounds.lo[k], layout.bounds.hi[k]
    n = round((hi - lo) / cell)
    centres = sorted((lo + (j + 0.5) * cell for j in range(n)), key=lambda c: abs(c - preferred))
    rects = _named_rects(layout)
    for c in centres:
        if any(d.lo[k] < c < d.hi[k] for d in layout.doors):
            continue
        if any(abs(r.lo[k] - c) < EDGE_TOL or abs(r.hi[k] - c) < EDGE_TOL for _, r in rects):
            continue
        return c
    raise LayoutError("doors", f"no cell centre along {'xy'[k]} where the layout can be stretched")


def stretched(layout: Layout, columns: int = 1, rows: int = 4, cell: float = TWO_DOOR_CELL) -> Layout:
    """The paper's Stretched Two Door: ``columns`` grid columns inserted at the cell centre
    nearest the middle of ``bounds`` (the middle room) and ``rows`` rows inserted in the first
    interior row (cells of ``cell`` m counted from ``bounds.lo``), so the rooms are larger and the
    agents reach coordinates the default layout never has. Doors, wall thickness and agents are
    unchanged."""
    out = layout
    if columns:
        at = _cell_cut(layout, 0, layout.bounds.center[0], cell)
        out = stretch(out, "x", at, columns * cell)
    if rows:
        at = _cell_cut(out, 1, out.bounds.lo[1] + 1.5 * cell, cell)
        out = stretch(out, "y", at, rows * cell)
    return out.replace(name=_renamed(layout, "stretched"))


def widen_bay(layout: Layout, factor: float = 5.0, bay: int = 1, name: str = "easy") -> Layout:
    """Widen room ``rooms[bay]`` (give_way's passing bay) ``factor``-fold along x about its centre.

    The bay scales; the walls that flank it (the thinnest wall touching its west side gives the
    thickness) move outwards with it, keeping their thickness; walls ending at the bay's x-sides (the
    corridor ceilings) are cut back to the new opening. Everything further out is unchanged.
    """
    if not factor > 0:
        raise ValueError(f"factor must be > 0, got {factor!r}")
    if not 0 <= bay < len(layout.rooms):
        raise LayoutError("rooms", f"no room {bay} to widen (layout has {len(layout.rooms)} rooms)")
    b = layout.rooms[bay]
    cx, bx = b.center[0], b.half[0]
    flank = [w.hi[0] - w.lo[0] for w in layout.walls
             if abs(w.hi[0] - b.lo[0]) < EDGE_TOL and w.lo[1] < b.hi[1] and w.hi[1] > b.lo[1]]
    t = min(flank, default=0.0)   # the bay's side wall (thinner than the corridor ceiling)
    d = (factor - 1) * bx

    def fx(x: float) -> float:
        u = x - cx
        if abs(u) <= bx + EDGE_TOL:
            return cx + factor * u
        if abs(u) <= bx + t + EDGE_TOL:
            return x + d if u > 0 else x - d
        return x

    return layout.replace(name=_renamed(layout, name), **_map(layout, lambda x, y: (fx(x), y)))


# ---------------------------------------------------------------------- rule and start-state shifts
def wrapped(layout: Layout) -> Layout:
    """Room sides become portals (``transition = "wrap"``); geometry unchanged."""
    if layout.transition == "wrap":
        raise LayoutError("transition", "layout already wraps")
    return layout.replace(name=_renamed(layout, "wrapped"), transition="wrap")


def anti_causal(layout: Layout) -> Layout:
    """Start with the blue door open and the red door closed (the state the red-then-blue order
    never produces); geometry unchanged."""
    colors = [d.color for d in layout.doors]
    if "red" not in colors or "blue" not in colors:
        raise LayoutError("doors", f"anti_causal needs a red and a blue door, got {colors}")
    doors = tuple(dataclasses.replace(d, initially_open=d.color == "blue") for d in layout.doors)
    return layout.replace(name=_renamed(layout, "anti_causal"), doors=doors)


# ---------------------------------------------------------------------- registry
PointMap = Callable[[np.ndarray], np.ndarray]


def identity_map(source: Layout) -> PointMap:
    return lambda p: np.asarray(p, dtype=np.float64)


@dataclass(frozen=True)
class Shift:
    """A named layout transform of one env.

    ``to_source(source)`` maps points of the shifted layout back to the source layout's
    coordinates (the layout-shift analysis pairs cells through it); shifts that keep coordinates
    (stretched rows, Easy's widened throat, portals, door states) use the identity, so their
    inserted cells come out novel.
    """

    name: str
    env: str
    transform: Callable[[Layout], Layout]
    description: str
    to_source: Callable[[Layout], PointMap] = identity_map

    def __call__(self, layout: Layout) -> Layout:
        if layout.env != self.env:
            raise ValueError(f"shift {self.name!r} is for env {self.env!r}, layout is {layout.env!r}")
        return self.transform(layout)


def _mirror_two_door(layout: Layout) -> Layout:
    return reflect(layout, "x")


def _unmirror_two_door(source: Layout) -> PointMap:
    c = source.bounds.center[0]
    return lambda p: np.c_[2 * c - p[:, 0], p[:, 1]]


def _mirror_give_way(layout: Layout) -> Layout:
    about = layout.rooms[0].center[1] if layout.rooms else None   # the corridor's centre line
    return reflect(layout, "y", about)


def _unmirror_give_way(source: Layout) -> PointMap:
    c = source.rooms[0].center[1]
    return lambda p: np.c_[p[:, 0], 2 * c - p[:, 1]]


def _unrotate(source: Layout) -> PointMap:
    cx, cy = source.bounds.center   # the shift turns +90 degrees about this centre; undo it
    return lambda p: np.c_[cx + (p[:, 1] - cy), cy - (p[:, 0] - cx)]


SHIFTS: dict[str, dict[str, Shift]] = {
    "two_door": {s.name: s for s in (
        Shift("stretched", "two_door", stretched, "one column and four rows more: unseen coordinates"),
        Shift("rotated", "two_door", rotate, "turned 90 degrees counter-clockwise", _unrotate),
        Shift("mirror", "two_door", _mirror_two_door, "reflected left-right", _unmirror_two_door),
        Shift("wrapped", "two_door", wrapped, "room sides are portals; geometry identical"),
        Shift("anti_causal", "two_door", anti_causal, "blue open, red closed at the start"),
    )},
    "give_way": {s.name: s for s in (
        Shift("easy", "give_way", widen_bay, "bay widened five-fold along x (0.4 -> 2.0 m)"),
        Shift("mirror", "give_way", _mirror_give_way, "bay below the corridor", _unmirror_give_way),
    )},
}


def apply_shifts(layout: Layout, names: Sequence[str]) -> Layout:
    """Apply the shifts ``names`` of ``layout.env``, left to right."""
    if isinstance(names, str):
        names = [names]
    table = SHIFTS.get(layout.env, {})
    for n in names:
        if n not in table:
            known = ", ".join(table) or "none"
            raise ValueError(f"shift {n!r}: unknown for env {layout.env!r} (known: {known})")
        layout = table[n](layout)
    return layout


__all__ = ["SHIFTS", "PointMap", "Shift", "identity_map", "apply_shifts", "reflect", "rotate", "stretch",
           "stretched", "widen_bay", "wrapped", "anti_causal"]
