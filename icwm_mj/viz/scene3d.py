"""The scene of a compiled MuJoCo model, drawn with viser and posed from named state values.

:func:`scene_geometry` reads everything it draws from the ``mujoco.MjModel`` itself (the names
the MJCF builder gives, ``icwm_mj.scenes.builder``): box geoms on the world body are walls, bodies
on a ``door_{name}/slide`` joint are doors (their colour names them: ``door_{color}.state`` in the
state), ``agent{i}/geom`` spheres are agents (with a heading where ``agent{i}/yaw`` exists),
``goal{i}/site`` cylinders are goals and ``agent{i}/lidar{k}/ray`` sites are lidar rays (their
z-axis in the agent frame is the ray direction, twice the half-length the range). So any layout a
user builds with ``tools.layouts --spec`` or exports as MJCF is drawn without extra code.

:class:`SceneDrawer` adds that geometry to a ``viser`` scene once and then poses it from a mapping
of state-variable names to values (``dict(zip(schema.names, state))``): agents from
``agent{i}.x/.y`` (heading from ``.cos/.sin``), doors from ``door_{color}.state`` (the opening
fraction, slid along the joint axis by the door's length), goals from the goal offsets
``agent{i}.goal{j}.dx/.dy`` (navigation) or the model's goal positions, lidar rays from
``agent{i}.lidar{k:02d}`` (distances). A value equal to ``MISSING`` hides what it would place.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import mujoco
import numpy as np

from icwm_mj.envs.schema import MISSING
from icwm_mj.scenes.builder import DOOR_COLORS

FLOOR_COLOR = (236, 236, 236)
TRAIL_COLOR_SCALE = 0.75
LIDAR_HIT = (230, 70, 50)
LIDAR_FREE = (250, 190, 170)
CAMERA_FOV_DEG = 45.0


def rgb255(rgba) -> tuple[int, int, int]:
    """An RGB(A) colour in [0, 1] as 0..255 integers."""
    return tuple(int(round(255 * float(c))) for c in list(rgba)[:3])


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: ``name``, world centre (3,), half sizes (3,), colour 0..255."""

    name: str
    center: tuple[float, float, float]
    half: tuple[float, float, float]
    color: tuple[int, int, int]
    collides: bool = True


@dataclass(frozen=True)
class DoorGeom:
    """A sliding door: its box when closed, colour name, slide axis (unit, world) and length."""

    name: str
    color_name: str
    box: Box
    axis: tuple[float, float, float]
    length: float


@dataclass(frozen=True)
class AgentGeom:
    """Agent ``index``: sphere radius, colour, centre height, heading joint, lidar rays.

    ``rays`` is ``(k, 2)`` unit directions in the agent frame, ``ray_range`` their length."""

    index: int
    radius: float
    color: tuple[int, int, int]
    z: float
    heading: bool
    rays: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ray_range: float = 0.0


@dataclass(frozen=True)
class GoalGeom:
    """Goal ``index``: disc radius, colour, opacity and position in the model (x, y)."""

    index: int
    radius: float
    color: tuple[int, int, int]
    opacity: float
    position: tuple[float, float]


@dataclass(frozen=True)
class SceneGeometry:
    """What :func:`scene_geometry` reads from a model; ``extent`` is ((x0, y0), (x1, y1))."""

    name: str
    walls: tuple[Box, ...]
    doors: tuple[DoorGeom, ...]
    agents: tuple[AgentGeom, ...]
    goals: tuple[GoalGeom, ...]
    extent: tuple[tuple[float, float], tuple[float, float]]

    @property
    def center(self) -> tuple[float, float]:
        (x0, y0), (x1, y1) = self.extent
        return ((x0 + x1) / 2, (y0 + y1) / 2)

    @property
    def size(self) -> float:
        (x0, y0), (x1, y1) = self.extent
        return max(x1 - x0, y1 - y0)


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or ""


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, float), np.asarray(q, float))
    return out


def _door_color_name(rgba) -> str:
    """The door colour (``red``/``blue``) whose RGB is nearest the geom's."""
    return min(DOOR_COLORS, key=lambda c: float(np.sum((np.array(DOOR_COLORS[c][:3]) - np.array(rgba[:3])) ** 2)))


def scene_geometry(model: mujoco.MjModel) -> SceneGeometry:
    """Walls, doors, agents, goals and lidar rays of a compiled scene (names as the builder's)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    walls, doors, agents, goals = [], [], [], []
    G, S = mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_SITE
    door_joints = {}
    for j in range(model.njnt):
        jn = _name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if jn.startswith("door_") and jn.endswith("/slide"):
            door_joints[int(model.jnt_bodyid[j])] = j
    for g in range(model.ngeom):
        name = _name(model, G, g)
        body = int(model.geom_bodyid[g])
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            box = Box(name, tuple(float(v) for v in data.geom_xpos[g]), tuple(float(v) for v in model.geom_size[g]),
                      rgb255(model.geom_rgba[g]), bool(model.geom_contype[g] or model.geom_conaffinity[g]))
            if body == 0:
                walls.append(box)
            elif body in door_joints:
                j = door_joints[body]
                axis = data.xmat[body].reshape(3, 3) @ model.jnt_axis[j]
                length = float(2 * np.abs(np.asarray(box.half)) @ np.abs(axis))
                doors.append(DoorGeom(name.split("/")[0][len("door_"):], _door_color_name(model.geom_rgba[g]),
                                      box, tuple(float(v) for v in axis), length))
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE and name.startswith("agent") and name.endswith("/geom"):
            index = int(name[len("agent"):].split("/")[0])
            yaw = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"agent{index}/yaw") >= 0
            rays, rng = [], 0.0
            for s in range(model.nsite):
                sn = _name(model, S, s)
                if sn.startswith(f"agent{index}/lidar") and sn.endswith("/ray"):
                    d = _quat_rotate(model.site_quat[s], [0, 0, 1])
                    rays.append(d[:2] / max(np.linalg.norm(d[:2]), 1e-12))
                    rng = 2 * float(model.site_size[s][1])
            agents.append(AgentGeom(index, float(model.geom_size[g][0]), rgb255(model.geom_rgba[g]),
                                    float(data.geom_xpos[g][2]), yaw, np.array(rays).reshape(-1, 2), rng))
    for s in range(model.nsite):
        sn = _name(model, S, s)
        if sn.startswith("goal") and sn.endswith("/site"):
            goals.append(GoalGeom(int(sn[len("goal"):].split("/")[0]), float(model.site_size[s][0]),
                                  rgb255(model.site_rgba[s]), float(model.site_rgba[s][3]),
                                  (float(data.site_xpos[s][0]), float(data.site_xpos[s][1]))))
    pts = [np.array([b.center[:2]]) + np.array([[-1, -1], [1, 1]]) * np.array(b.half[:2])
           for b in walls + [d.box for d in doors]]
    if pts:
        allp = np.concatenate(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        extent = ((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])))
    else:
        extent = ((-1.0, -1.0), (1.0, 1.0))
    return SceneGeometry(model.names[:model.names.index(b"\0")].decode() if model.names else "scene",
                         tuple(walls), tuple(sorted(doors, key=lambda d: d.color_name != "red")),
                         tuple(sorted(agents, key=lambda a: a.index)), tuple(sorted(goals, key=lambda g: g.index)),
                         extent)


# ---------------------------------------------------------------------------- poses from a state
def _get(state: Mapping[str, float], key: str) -> float | None:
    v = state.get(key)
    if v is None:
        return None
    v = float(v)
    return None if (not math.isfinite(v) or v == MISSING) else v


def agent_pose(state: Mapping[str, float], i: int) -> tuple[float, float, float] | None:
    """(x, y, yaw) of agent ``i`` from the state (yaw 0 without heading), None if not observed."""
    x, y = _get(state, f"agent{i}.x"), _get(state, f"agent{i}.y")
    if x is None or y is None:
        return None
    c, s = _get(state, f"agent{i}.cos"), _get(state, f"agent{i}.sin")
    return (x, y, math.atan2(s, c) if c is not None and s is not None else 0.0)


def goal_position(state: Mapping[str, float], geom: SceneGeometry, j: int) -> tuple[float, float] | None:
    """Goal ``j``: from any agent's observed offset ``agent{i}.goal{j}.dx/.dy`` (= pos_i - goal_j),
    else the model's goal position (fixed goals), else None."""
    for a in geom.agents:
        pose = agent_pose(state, a.index)
        dx, dy = _get(state, f"agent{a.index}.goal{j}.dx"), _get(state, f"agent{a.index}.goal{j}.dy")
        if pose is not None and dx is not None and dy is not None:
            return (pose[0] - dx, pose[1] - dy)
    if any(k.startswith(f"agent0.goal{j}.") for k in state):
        return None                               # the state carries this goal but masks it
    for g in geom.goals:
        if g.index == j:
            return g.position
    return None


def door_fraction(state: Mapping[str, float], door: DoorGeom) -> float:
    v = _get(state, f"door_{door.color_name}.state")
    return 0.0 if v is None else float(v)


def lidar_segments(state: Mapping[str, float], agent: AgentGeom) -> np.ndarray | None:
    """(k, 2, 3) ray segments from the agent centre to the measured distance, or None."""
    pose = agent_pose(state, agent.index)
    if pose is None or not len(agent.rays):
        return None
    d = np.array([_get(state, f"agent{agent.index}.lidar{k:02d}") for k in range(len(agent.rays))], dtype=object)
    if any(v is None for v in d):
        return None
    d = d.astype(float)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dirs = agent.rays @ np.array([[c, s], [-s, c]])
    seg = np.zeros((len(d), 2, 3))
    seg[:, 0, :2] = pose[:2]
    seg[:, 1, :2] = np.asarray(pose[:2]) + dirs * d[:, None]
    seg[:, :, 2] = agent.z
    return seg


def yaw_wxyz(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


# ---------------------------------------------------------------------------- drawing
class SceneDrawer:
    """Adds a :class:`SceneGeometry` to ``scene`` (a ``viser`` scene API) under ``prefix`` and
    poses it with :meth:`update`. ``ghost=True`` draws translucent agents only (a prediction)."""

    def __init__(self, scene, geom: SceneGeometry, *, prefix: str = "/scene", ghost: bool = False,
                 trail: int = 0, floor: bool = True, agents: bool = True):
        self.scene, self.geom, self.prefix, self.ghost = scene, geom, prefix, ghost
        self.trail_len = trail
        self._trails: dict[int, list[tuple[float, float]]] = {a.index: [] for a in geom.agents}
        self.agents, self.doors, self.goals, self.lidar, self.trails = {}, {}, {}, {}, {}
        self._parts: dict[int, list] = {}
        p = prefix
        if not ghost:
            if floor:
                (x0, y0), (x1, y1) = geom.extent
                scene.add_box(f"{p}/floor", color=FLOOR_COLOR, dimensions=(x1 - x0, y1 - y0, 0.002),
                              position=(*geom.center, -0.001), cast_shadow=False)
            for k, w in enumerate(geom.walls):
                scene.add_box(f"{p}/walls/{k:02d}", color=w.color, dimensions=tuple(2 * h for h in w.half),
                              position=w.center)
            for d in geom.doors:
                self.doors[d.name] = scene.add_box(f"{p}/doors/{d.name}", color=d.box.color,
                                                   dimensions=tuple(2 * h for h in d.box.half), position=d.box.center)
                scene.add_box(f"{p}/doors/{d.name}_gap", color=d.box.color, wireframe=True,
                              dimensions=tuple(2 * h for h in d.box.half), position=d.box.center)
            for g in geom.goals:
                self.goals[g.index] = scene.add_cylinder(
                    f"{p}/goals/{g.index}", radius=g.radius, height=0.004, color=g.color, opacity=max(g.opacity, 0.6),
                    position=(*g.position, 0.003))                   # viser's cylinder axis is z
        for a in geom.agents:
            if not agents:
                continue
            frame = scene.add_frame(f"{p}/agents/{a.index}", show_axes=False, position=(0.0, 0.0, a.z))
            parts = [scene.add_icosphere(f"{p}/agents/{a.index}/body", radius=a.radius, color=a.color,
                                         opacity=0.35 if ghost else None, subdivisions=3)]
            if a.heading:
                parts.append(scene.add_box(f"{p}/agents/{a.index}/nose", color=(25, 25, 25),
                                           opacity=0.35 if ghost else None,
                                           dimensions=(0.6 * a.radius, 0.3 * a.radius, 0.3 * a.radius),
                                           position=(0.9 * a.radius, 0.0, 0.6 * a.radius)))
            self.agents[a.index] = frame
            self._parts[a.index] = parts
            if trail and not ghost:
                self.trails[a.index] = None

    def update(self, state: Mapping[str, float], *, lidar: bool = True) -> None:
        """Pose everything from ``state`` (names -> values)."""
        p = self.prefix
        for a in self.geom.agents:
            if a.index not in self.agents:
                continue
            pose = agent_pose(state, a.index)
            frame = self.agents[a.index]
            frame.visible = pose is not None
            for part in self._parts[a.index]:       # the client does not hide a frame's children
                part.visible = pose is not None
            if pose is None:
                continue
            frame.position = (pose[0], pose[1], a.z)
            frame.wxyz = yaw_wxyz(pose[2])
            if self.ghost:
                continue
            if len(a.rays):
                seg = lidar_segments(state, a) if lidar else None
                if seg is not None:
                    d = np.linalg.norm(seg[:, 1, :2] - seg[:, 0, :2], axis=1)
                    hit = d < a.ray_range - 1e-6
                    colors = np.where(hit[:, None, None], np.array(LIDAR_HIT), np.array(LIDAR_FREE)).astype(np.uint8)
                    colors = np.broadcast_to(colors, (len(d), 2, 3)).copy()
                    self.lidar[a.index] = self.scene.add_line_segments(
                        f"{p}/lidar/{a.index}", points=seg.astype(np.float32), colors=colors, thickness=0.006)
                elif a.index in self.lidar:
                    self.lidar[a.index].visible = False
            if self.trail_len:
                tr = self._trails[a.index]
                tr.append((pose[0], pose[1]))
                del tr[:-self.trail_len]
                if len(tr) >= 2:
                    pts = np.zeros((len(tr) - 1, 2, 3), np.float32)
                    arr = np.asarray(tr)
                    pts[:, 0, :2], pts[:, 1, :2] = arr[:-1], arr[1:]
                    pts[:, :, 2] = 0.004
                    col = tuple(int(TRAIL_COLOR_SCALE * c) for c in a.color)
                    self.trails[a.index] = self.scene.add_line_segments(
                        f"{p}/trails/{a.index}", points=pts, colors=col, thickness=0.012)
        if self.ghost:
            return
        for d in self.geom.doors:
            frac = door_fraction(state, d)
            off = np.asarray(d.axis) * frac * d.length
            self.doors[d.name].position = tuple(float(v) for v in np.asarray(d.box.center) + off)
        for g in self.geom.goals:
            pos = goal_position(state, self.geom, g.index)
            self.goals[g.index].visible = pos is not None
            if pos is not None:
                self.goals[g.index].position = (pos[0], pos[1], 0.003)

    def reset_trails(self) -> None:
        for k in self._trails:
            self._trails[k].clear()
            if self.trails.get(k) is not None:
                self.trails[k].remove()
                self.trails[k] = None


def set_camera(server, geom: SceneGeometry, tilt: float = 0.25) -> None:
    """An initial camera above the scene that frames it (45° field of view), tilted by ``tilt``."""
    cx, cy = geom.center
    (x0, y0), (x1, y1) = geom.extent
    fov = math.radians(CAMERA_FOV_DEG)
    half = math.tan(fov / 2)            # fit the height and, on a 16:9 view, the width
    dist = 1.12 * max((y1 - y0) / 2 / half, (x1 - x0) / 2 / (half * 16 / 9)) + 0.3
    server.initial_camera.fov = fov
    server.initial_camera.look_at = (cx, cy, 0.0)
    server.initial_camera.position = (cx, cy - tilt * dist, dist)
    server.initial_camera.up = (0.0, 0.0, 1.0)


__all__ = ["SceneGeometry", "SceneDrawer", "scene_geometry", "agent_pose", "goal_position", "door_fraction",
           "lidar_segments", "set_camera", "rgb255"]
