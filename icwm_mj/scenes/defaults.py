"""The default layout of each env, built from the original environments' parameters.

Sources: ``reference/environments.md`` §1 (VMAS navigation) and §2 (VMAS give_way corridor).
Walls are boxes of thickness ``WALL`` whose inner faces sit where VMAS puts its zero-thickness
line walls; walls touch at corners and never overlap.
"""

from __future__ import annotations

from collections.abc import Callable

from icwm_mj.scenes.layout import Layout, Rect, Wall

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


DEFAULTS: dict[str, Callable[..., Layout]] = {"navigation": navigation, "give_way": give_way}


def default_layout(env: str, n_agents: int | None = None) -> Layout:
    """The default layout of ``env`` (with ``n_agents`` where the env allows a choice)."""
    if env not in DEFAULTS:
        raise ValueError(f"env {env!r}: unknown (known: {', '.join(sorted(DEFAULTS))})")
    if n_agents is not None and env == "navigation":
        return DEFAULTS[env](n_agents)
    return DEFAULTS[env]()
