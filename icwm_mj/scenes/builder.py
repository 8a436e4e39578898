"""MJCF scenes from layouts: the templates in ``assets/mjcf/`` composed with ``mujoco.MjSpec``.

Every agent is ``agent{i}/body`` with slide joints ``agent{i}/x``, ``agent{i}/y`` (qpos are world
coordinates) and motors ``agent{i}/fx``, ``agent{i}/fy``; with ``Physics.heading`` also a hinge
``agent{i}/yaw`` and a torque motor ``agent{i}/tau`` (template ``agent_yaw``). Goals are mocap
bodies ``goal{i}/body`` (their position is simulator state), built only for layouts with goals or
a goal region; walls are static boxes ``wall_{name}/geom``; doors are bodies ``door_{name}/body``
on a slide joint ``door_{name}/slide`` along their ``open_axis`` (qpos 0 = closed); lidar rays
are sites ``agent{i}/lidar{k:02d}/ray`` whose z-axis is the ray direction (a visual rig: the
simulator computes the lidar itself, so it compiles its model with ``rig=False``).

A wall that closes a whole side of a bounded arena (flush with ``bounds``, covering every place an
agent can reach along that side) is enforced as a joint limit on the agents' slide joints, and its
box stays as a non-colliding visual. For a frictionless sphere this is the same constraint as the
box contact (the same soft-constraint parameters; trajectories agree to 1e-14, see
``tests/scenes/test_builder.py``) and skips the sphere-box collision tests of every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from icwm_mj.io import atomic_write_text
from icwm_mj.scenes.layout import Layout, LayoutError

ASSETS = Path(__file__).resolve().parents[2] / "assets" / "mjcf"
WALL_HEIGHT = 0.4
AGENT_COLORS = ((0.20, 0.40, 0.90, 1), (0.20, 0.75, 0.35, 1), (0.90, 0.55, 0.15, 1), (0.60, 0.30, 0.80, 1))
DOOR_COLORS = {"red": (0.85, 0.15, 0.15, 1), "blue": (0.15, 0.30, 0.90, 1)}


@dataclass(frozen=True)
class Physics:
    """Simulator constants an env passes to the builder.

    Attributes:
        timestep: MuJoCo substep (s); one env step is ``substeps`` of these.
        integrator: MuJoCo integrator name (``Euler`` reproduces VMAS's semi-implicit Euler).
        force_limit: motor ctrlrange (N) on each axis.
        agent_mass: mass of each agent (kg).
        lidar_rays: rays per agent (0 for none), evenly spaced from +x counter-clockwise.
        lidar_range: ray length (m).
        heading: agents get a yaw hinge and a torque motor (template ``agent_yaw``).
        torque_limit: the torque motor's ctrlrange (N m), with ``heading``.
    """

    timestep: float
    integrator: str = "Euler"
    force_limit: float = 1.0
    agent_mass: float = 1.0
    lidar_rays: int = 0
    lidar_range: float = 0.35
    heading: bool = False
    torque_limit: float = 0.0


def template(name: str) -> mujoco.MjSpec:
    """A fresh spec of ``assets/mjcf/{name}.xml``."""
    return mujoco.MjSpec.from_file(str(ASSETS / f"{name}.xml"))


def boundary_limits(layout: Layout) -> tuple[dict[str, tuple[float, float]], set[int]]:
    """Joint ranges of an agent centre implied by the walls that close whole sides of the arena.

    Returns ``({"x": (lo, hi), "y": (lo, hi)}, indices of those walls)``; empty when the layout
    wraps or its reachable space touches ``bounds`` (an open side). A wall qualifies for a side
    when it is flush with ``bounds`` there and spans the reachable centres along that side
    widened by the agent radius, so an agent can only ever touch its inner face.
    """
    if layout.transition != "bounded":
        return {}, set()
    xs, ys, reach = layout.reachable_grid()
    if not reach.any() or reach[0].any() or reach[-1].any() or reach[:, 0].any() or reach[:, -1].any():
        return {}, set()
    res2 = (xs[1] - xs[0]) / 2 if xs.size > 1 else 0.0
    cols, rows = np.nonzero(reach.any(axis=0))[0], np.nonzero(reach.any(axis=1))[0]
    span = {"x": (xs[cols[0]] - res2, xs[cols[-1]] + res2), "y": (ys[rows[0]] - res2, ys[rows[-1]] + res2)}
    r, eps = layout.agent_radius, 1e-9
    limits = {"x": [-np.inf, np.inf], "y": [-np.inf, np.inf]}
    used = set()
    for k, w in enumerate(layout.walls):
        for axis, a, other in (("x", 0, "y"), ("y", 1, "x")):
            b = 1 - a
            covers = w.lo[b] <= span[other][0] - r + eps and w.hi[b] >= span[other][1] + r - eps
            if not covers:
                continue
            if w.lo[a] <= layout.bounds.lo[a] + eps:          # closes the low side of this axis
                limits[axis][0] = max(limits[axis][0], w.hi[a] + r)
                used.add(k)
            elif w.hi[a] >= layout.bounds.hi[a] - eps:        # closes the high side
                limits[axis][1] = min(limits[axis][1], w.lo[a] - r)
                used.add(k)
    return {axis: (float(lo), float(hi)) for axis, (lo, hi) in limits.items()
            if np.isfinite(lo) or np.isfinite(hi)}, used


def build_spec(layout: Layout, physics: Physics, *, rig: bool = True) -> mujoco.MjSpec:
    """Compose the scene of ``layout`` (walls, agents, goals, lidar rigs) as an ``MjSpec``.

    ``rig=False`` leaves out the lidar rigs' visual sites (the simulator's stepping model).
    """
    spec = template("arena")
    spec.modelname = f"{layout.env}_{layout.name}".replace("+", "_")
    spec.option.timestep = physics.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{physics.integrator.upper()}")
    world = spec.worldbody
    limits, boundary = boundary_limits(layout)
    for i, w in enumerate(layout.walls):
        (cx, cy), (hx, hy) = w.center, w.half
        wall = template("wall")
        wall.geom("geom").size = [hx, hy, WALL_HEIGHT / 2]
        if i in boundary:
            wall.geom("geom").contype = wall.geom("geom").conaffinity = 0
        spec.attach(wall, prefix=f"wall_{w.name or i}/", frame=world.add_frame(pos=[cx, cy, WALL_HEIGHT / 2]))
    for d in layout.doors:
        (cx, cy), (hx, hy) = d.center, d.half
        door = template("door")
        door.joint("slide").axis = [1, 0, 0] if d.open_axis == "x" else [0, 1, 0]
        door.geom("geom").size = [hx, hy, WALL_HEIGHT / 2]
        door.geom("geom").rgba = DOOR_COLORS[d.color]
        spec.attach(door, prefix=f"door_{d.name}/", frame=world.add_frame(pos=[cx, cy, WALL_HEIGHT / 2]))
    r = layout.agent_radius
    with_goals = bool(layout.goals) or layout.goal_region is not None
    for i in range(layout.n_agents):
        agent = template("agent_yaw" if physics.heading else "agent")
        geom = agent.geom("geom")
        geom.size = [r, 0, 0]
        geom.mass = physics.agent_mass
        geom.rgba = AGENT_COLORS[i % len(AGENT_COLORS)]
        if physics.heading:
            agent.site("nose").pos = [0.9 * r, 0, 0.6 * r]
        for act in agent.actuators:
            limit = physics.torque_limit if act.name == "tau" else physics.force_limit
            act.ctrlrange = [-limit, limit]
        for axis, (lo, hi) in limits.items():
            joint = agent.joint(axis)
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.range = [max(lo, -1e10), min(hi, 1e10)]
        body = agent.body("body")
        for k in range(physics.lidar_rays if rig else 0):
            theta = 2 * math.pi * k / physics.lidar_rays
            ray = template("lidar")
            ray.site("ray").size = [0.003, physics.lidar_range / 2, 0]
            ray.site("ray").pos = [0, 0, physics.lidar_range / 2]
            frame = body.add_frame(zaxis=[math.cos(theta), math.sin(theta), 0])
            agent.attach(ray, prefix=f"lidar{k:02d}/", frame=frame)
        spec.attach(agent, prefix=f"agent{i}/", frame=world.add_frame(pos=[0, 0, r]))
        if not with_goals:
            continue
        goal = template("goal")
        goal.site("site").rgba = AGENT_COLORS[i % len(AGENT_COLORS)][:3] + (0.45,)
        spec.attach(goal, prefix=f"goal{i}/", frame=world.add_frame(pos=[0, 0, 0.002]))
    return spec


def build_model(layout: Layout, physics: Physics, *, rig: bool = True) -> tuple[mujoco.MjModel, str]:
    """Compile the scene; returns the model and its MJCF text."""
    spec = build_spec(layout, physics, rig=rig)
    try:
        model = spec.compile()
    except ValueError as exc:   # validate() should make this unreachable; never MuJoCo's words alone
        raise LayoutError("<mjcf>", f"MuJoCo could not compile the scene of layout {layout.name!r}: {exc}") from exc
    return model, spec.to_xml()


def export_mjcf(layout: Layout, physics: Physics, path: str | Path) -> Path:
    """Write the scene's MJCF to ``path`` (atomically)."""
    return atomic_write_text(path, build_model(layout, physics)[1])
