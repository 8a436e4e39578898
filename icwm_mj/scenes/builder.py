"""MJCF scenes from layouts: the templates in ``assets/mjcf/`` composed with ``mujoco.MjSpec``.

Every agent is ``agent{i}/body`` with slide joints ``agent{i}/x``, ``agent{i}/y`` (qpos are world
coordinates) and motors ``agent{i}/fx``, ``agent{i}/fy``; with ``Physics.heading`` also a hinge
``agent{i}/yaw`` and a torque motor ``agent{i}/tau`` (template ``agent_yaw``). Goals are mocap
bodies ``goal{i}/body`` (their position is simulator state), built only for layouts with goals or
a goal region; walls are static boxes ``wall_{name}/geom``; doors are bodies ``door_{name}/body``
on a slide joint ``door_{name}/slide`` along their ``open_axis`` (qpos 0 = closed); lidar rays
are sites ``agent{i}/lidar{k:02d}/ray`` whose z-axis is the ray direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco

from icwm_mj.io import atomic_write_text
from icwm_mj.scenes.layout import Layout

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


def build_spec(layout: Layout, physics: Physics) -> mujoco.MjSpec:
    """Compose the scene of ``layout`` (walls, agents, goals, lidar rigs) as an ``MjSpec``."""
    spec = template("arena")
    spec.modelname = f"{layout.env}_{layout.name}".replace("+", "_")
    spec.option.timestep = physics.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{physics.integrator.upper()}")
    world = spec.worldbody
    for i, w in enumerate(layout.walls):
        (cx, cy), (hx, hy) = w.center, w.half
        wall = template("wall")
        wall.geom("geom").size = [hx, hy, WALL_HEIGHT / 2]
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
        body = agent.body("body")
        for k in range(physics.lidar_rays):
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


def build_model(layout: Layout, physics: Physics) -> tuple[mujoco.MjModel, str]:
    """Compile the scene; returns the model and its MJCF text."""
    spec = build_spec(layout, physics)
    model = spec.compile()
    return model, spec.to_xml()


def export_mjcf(layout: Layout, physics: Physics, path: str | Path) -> Path:
    """Write the scene's MJCF to ``path`` (atomically)."""
    return atomic_write_text(path, build_model(layout, physics)[1])
