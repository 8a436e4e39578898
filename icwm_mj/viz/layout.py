"""Top views of layouts (matplotlib, Agg): walls, doors, rooms, spawn regions, goals, agents.

Works for every env's layout (navigation, give_way, two_door, shifted or user-made). Pass
``state`` as a mapping from state-variable names to values (``dict(zip(sim.schema.names,
sim.true_state()[0]))``) to draw the agents (``agent{i}.x/.y``, heading from ``.cos/.sin``) and
the doors' opening (``door_{color}.state``).
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle, FancyArrowPatch, Rectangle  # noqa: E402

from icwm_mj.io import atomic_write_bytes  # noqa: E402
from icwm_mj.scenes.builder import AGENT_COLORS, DOOR_COLORS  # noqa: E402
from icwm_mj.scenes.layout import Door, Layout, Rect  # noqa: E402

ROOM_FACE = (0.97, 0.95, 0.90)
WALL_FACE = (0.30, 0.30, 0.33)
SPAWN_EDGE = (0.15, 0.55, 0.25)


def _rect(r: Rect, dx: float = 0.0, dy: float = 0.0, **kw) -> Rectangle:
    return Rectangle((r.lo[0] + dx, r.lo[1] + dy), r.hi[0] - r.lo[0], r.hi[1] - r.lo[1], **kw)


def _door_offset(d: Door, frac: float) -> tuple[float, float]:
    length = (d.hi[0] - d.lo[0]) if d.open_axis == "x" else (d.hi[1] - d.lo[1])
    return (frac * length, 0.0) if d.open_axis == "x" else (0.0, frac * length)


def plot_layout(layout: Layout, ax: plt.Axes | None = None, state: Mapping[str, float] | None = None,
                title: str | None = None) -> plt.Axes:
    """Draw ``layout`` from above on ``ax`` (a new figure if None) and return the axes."""
    if ax is None:
        w, h = layout.bounds.hi[0] - layout.bounds.lo[0], layout.bounds.hi[1] - layout.bounds.lo[1]
        scale = 7.0 / max(w, h)
        _, ax = plt.subplots(figsize=(max(w * scale, 2.5) + 0.4, max(h * scale, 1.6) + 0.7))
    wrap = layout.transition == "wrap"
    for r in layout.rooms:
        ax.add_patch(_rect(r, facecolor=ROOM_FACE, edgecolor=(0.55, 0.35, 0.75) if wrap else "none",
                           linestyle="--", linewidth=1.5 if wrap else 0, zorder=0))
        if wrap:  # portal arrows across each room
            (cx, cy), (hx, hy) = r.center, r.half
            for a, b in (((cx - 0.8 * hx, cy), (cx + 0.8 * hx, cy)), ((cx, cy - 0.8 * hy), (cx, cy + 0.8 * hy))):
                ax.add_patch(FancyArrowPatch(a, b, arrowstyle="<->", mutation_scale=10, color=(0.55, 0.35, 0.75),
                                             alpha=0.5, linewidth=1, zorder=1))
    if layout.goal_region is not None:
        ax.add_patch(_rect(layout.goal_region, fill=False, edgecolor=(0.6, 0.6, 0.6), linestyle=":",
                           linewidth=1.2, zorder=1))
    for w in layout.walls:
        ax.add_patch(_rect(w, facecolor=WALL_FACE, edgecolor="none", zorder=2))
    for d in layout.doors:
        color = DOOR_COLORS[d.color]
        frac = float(d.initially_open)
        if state is not None and f"door_{d.color}.state" in state:
            frac = float(state[f"door_{d.color}.state"])
        ax.add_patch(_rect(d, fill=False, edgecolor=color, linestyle="--", linewidth=1.0, zorder=3))
        ax.add_patch(_rect(d, *_door_offset(d, frac), facecolor=color, alpha=0.4 if frac > 0.5 else 1.0,
                           edgecolor=color, hatch="//" if frac > 0.5 else None, zorder=4))
    for i, s in enumerate(layout.spawn):
        ax.add_patch(_rect(s, fill=False, edgecolor=SPAWN_EDGE, linestyle="--", linewidth=1.2, zorder=5))
        label = "spawn" if len(layout.spawn) == 1 else f"spawn {i}"
        ax.annotate(label, (s.lo[0], s.hi[1]), fontsize=7, color=SPAWN_EDGE, va="bottom", zorder=5)
    for i, (gx, gy) in enumerate(layout.goals):
        ax.plot(gx, gy, marker="X", markersize=9, color=AGENT_COLORS[i % len(AGENT_COLORS)][:3],
                markeredgecolor="k", markeredgewidth=0.5, linestyle="none", zorder=6)
    if state is not None:
        r = layout.agent_radius
        for i in range(layout.n_agents):
            if f"agent{i}.x" not in state:
                continue
            x, y = float(state[f"agent{i}.x"]), float(state[f"agent{i}.y"])
            color = AGENT_COLORS[i % len(AGENT_COLORS)][:3]
            ax.add_patch(Circle((x, y), r, facecolor=color, edgecolor="k", linewidth=0.6, zorder=7))
            if f"agent{i}.cos" in state:
                c, s_ = float(state[f"agent{i}.cos"]), float(state[f"agent{i}.sin"])
                ax.plot([x, x + 1.4 * r * c], [y, y + 1.4 * r * s_], color="k", linewidth=1.5, zorder=8)
    (x0, y0), (x1, y1) = layout.bounds.lo, layout.bounds.hi
    pad = 0.03 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(title if title is not None else f"{layout.env}: {layout.name}"
                 + ("  (wrap)" if wrap else ""), fontsize=9)
    return ax


def save_layout(layout: Layout, path: str | os.PathLike, state: Mapping[str, float] | None = None,
                dpi: int = 100) -> Path:
    """Write the top view of ``layout`` as a PNG to ``path`` (atomically)."""
    ax = plot_layout(layout, state=state)
    fig = ax.figure
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


__all__ = ["plot_layout", "save_layout"]
