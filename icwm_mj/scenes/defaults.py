"""The default layout of each env, built from the original environments' parameters.

Sources: ``docs/environments.md`` (VMAS navigation, the VMAS give_way corridor, and MiniGrid
RedBlueDoors for two_door on the paper's 13 x 6 cell grid), with the original files and lines.
Walls are boxes of thickness ``WALL`` whose inner faces sit where VMAS puts its zero-thickness
line walls; walls touch at corners and never overlap.
"""

from __future__ import annotations

from collections.abc import Callable

from icwm_mj.scenes.layout import Door, Layout, Rect, Wall

WALL = 0.05  # wall thickness (m)


def navigation(n_agents: int = 2) -> Layout:
    """VMAS navigation, bounded: agent centres stay in [-1, 1]^2 (inner wall faces at +-(1 + r))."""
    r = 0.1
    e = 1.0 + r  # inner face
    o = e + WALL  # outer face
    walls = (
        Wall(name="south", lo=(-o, -o), hi=(o, -e)),
        Wall(name="north", lo=(-o, e), hi=(o, o)),
        Wall(name="west", lo=(-o, -e), hi=(-e, e)),
        Wall(name="east", lo=(e, -e), hi=(o, e)),
    )
    return Layout(
        env="navigation", name="default", bounds=Rect(lo=(-o, -o), hi=(o, o)),
        n_agents=n_agents, agent_radius=r, walls=walls,
        rooms=(Rect(lo=(-1.0, -1.0), hi=(1.0, 1.0)),),
        spawn=(Rect(lo=(-1.0, -1.0), hi=(1.0, 1.0)),),
        goal_region=Rect(lo=(-1.0, -1.0), hi=(1.0, 1.0)),
    )


def give_way(bay_width: float = 0.4, bay_depth: float = 0.48, bay_side: int = 1) -> Layout:
    """The VMAS give_way corridor: 5.0 x 0.4 with a bay_width x bay_depth bay at the centre.

    ``bay_side`` is +1 for the bay above the corridor (VMAS default), -1 for below.
    Agents (r = 0.16) spawn at x = -+2 (+-0.02 noise) with goals at x = +-2.29.
    """
    half_len, half_w, t = 2.5, 0.2, WALL
    bx = bay_width / 2
    s = bay_side
    bay_far = half_w + bay_depth

    def ys(a: float, b: float) -> tuple[float, float]:
        """A y-interval given on the bay side (positive numbers), flipped for bay_side = -1."""
        return (min(s * a, s * b), max(s * a, s * b))

    def wall(name: str, x: tuple[float, float], y: tuple[float, float]) -> Wall:
        return Wall(name=name, lo=(x[0], y[0]), hi=(x[1], y[1]))

    walls = (
        wall("floor", (-half_len - t, half_len + t), ys(-half_w - t, -half_w)),
        wall("ceiling_west", (-half_len - t, -bx), ys(half_w, half_w + t)),
        wall("ceiling_east", (bx, half_len + t), ys(half_w, half_w + t)),
        wall("bay_west", (-bx - t, -bx), ys(half_w + t, bay_far + t)),
        wall("bay_east", (bx, bx + t), ys(half_w + t, bay_far + t)),
        wall("bay_top", (-bx, bx), ys(bay_far, bay_far + t)),
        wall("cap_west", (-half_len - t, -half_len), ys(-half_w, half_w)),
        wall("cap_east", (half_len, half_len + t), ys(-half_w, half_w)),
    )
    by = ys(-half_w - t, bay_far + t)
    n = 0.02
    return Layout(
        env="give_way", name="default",
        bounds=Rect(lo=(-half_len - t, by[0]), hi=(half_len + t, by[1])),
        n_agents=2, agent_radius=0.16, walls=walls,
        rooms=(Rect(lo=(-half_len, -half_w), hi=(half_len, half_w)),
               Rect(lo=(-bx, ys(half_w, bay_far)[0]), hi=(bx, ys(half_w, bay_far)[1]))),
        spawn=(Rect(lo=(-2.0 - n, -n), hi=(-2.0 + n, n)), Rect(lo=(2.0 - n, -n), hi=(2.0 + n, n))),
        goals=((2.29, 0.0), (-2.29, 0.0)),
    )


TWO_DOOR_CELL = 0.3  # two_door grid cell (m): a one-cell doorway passes an agent of radius 0.1


def two_door(cell: float = TWO_DOOR_CELL, red_row: int = 3, blue_row: int = 2) -> Layout:
    """Three rooms in a row on the paper's 13 x 6 cell grid (cells of ``cell`` m, origin at the
    grid's lower-left corner).

    Columns 0 and 12 and rows 0 and 5 are the outer wall; columns 4 and 8 are the inner walls.
    Each room is 3 x 4 cells (left: columns 1-3, middle: 5-7, right: 9-11, rows 1-4). The red door
    is the cell (4, ``red_row``) joining left and middle, the blue door (8, ``blue_row``) joining
    middle and right; both slide along +y into the wall cell above (so rows 1-3 only). Both agents
    (radius 0.1) spawn in the left room. Walls are whole cells, as in the grid world.
    """
    for name, row in (("red_row", red_row), ("blue_row", blue_row)):
        if not 1 <= row <= 3:
            raise ValueError(f"{name}={row}: must be in 1..3 (the door slides into the cell above)")
    c = cell

    def box(c0: float, r0: float, c1: float, r1: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """Cells [c0, c1) x [r0, r1) as (lo, hi) in metres."""
        return (c0 * c, r0 * c), (c1 * c, r1 * c)

    def wall(name: str, *cells: float) -> Wall:
        lo, hi = box(*cells)
        return Wall(name=name, lo=lo, hi=hi)

    walls = (
        wall("south", 0, 0, 13, 1), wall("north", 0, 5, 13, 6),
        wall("west", 0, 1, 1, 5), wall("east", 12, 1, 13, 5),
        wall("red_below", 4, 1, 5, red_row), wall("red_above", 4, red_row + 1, 5, 5),
        wall("blue_below", 8, 1, 9, blue_row), wall("blue_above", 8, blue_row + 1, 9, 5),
    )
    walls = tuple(w for w in walls if w.hi[1] > w.lo[1])  # a door in row 1 leaves no wall below
    red_lo, red_hi = box(4, red_row, 5, red_row + 1)
    blue_lo, blue_hi = box(8, blue_row, 9, blue_row + 1)
    rooms = tuple(Rect(*box(c0, 1, c0 + 3, 5)) for c0 in (1, 5, 9))
    r = 0.1
    left = rooms[0]
    return Layout(
        env="two_door", name="default", bounds=Rect(*box(0, 0, 13, 6)),
        n_agents=2, agent_radius=r, walls=walls,
        doors=(Door(name="red", color="red", open_axis="y", lo=red_lo, hi=red_hi),
               Door(name="blue", color="blue", open_axis="y", lo=blue_lo, hi=blue_hi)),
        rooms=rooms,
        spawn=(Rect(lo=(left.lo[0] + r, left.lo[1] + r), hi=(left.hi[0] - r, left.hi[1] - r)),),
    )


DEFAULTS: dict[str, Callable[..., Layout]] = {"navigation": navigation, "give_way": give_way,
                                              "two_door": two_door}


def default_layout(env: str, n_agents: int | None = None) -> Layout:
    """The default layout of ``env`` (with ``n_agents`` where the env allows a choice)."""
    if env not in DEFAULTS:
        raise ValueError(f"env {env!r}: unknown (known: {', '.join(sorted(DEFAULTS))})")
    if n_agents is not None and env == "navigation":
        return DEFAULTS[env](n_agents)
    return DEFAULTS[env]()
