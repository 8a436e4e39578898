"""Offscreen rendering of recorded episodes to GIF / MP4 with ``dm_control.mujoco.Physics``.

The scene is the env's exported MJCF (the text :func:`icwm_mj.scenes.builder.export_mjcf` writes,
or an ``.xml`` it wrote) loaded into a ``dm_control`` ``Physics``; every frame is posed from the
named state of one step (agents from ``agent{i}.x/.y`` and heading ``.cos/.sin``, doors from
``door_{color}.state``, goals from the goal offsets or the layout, the same rules as the viser
viewer, :mod:`icwm_mj.viz.scene3d`) and drawn by MuJoCo's own renderer from a camera above the
arena (a narrow, nearly orthographic view), with a caption strip below it (the source's
title and the step). An agent whose position the observation mode masked (``MISSING``) is drawn
invisible. Nothing is simulated here: the pictures are the recorded states.

Rendering is headless: ``MUJOCO_GL`` defaults to ``egl`` (set it before the first import of
``dm_control.mujoco`` to choose another backend: ``osmesa`` needs libOSMesa). On the project's
CPU machine Mesa's EGL (software rasterizer) works; a 480x360 frame takes a few milliseconds.
GIF is written with Pillow (always installed with matplotlib), MP4 (H.264) with PyAV, the
``[video]`` extra.

>>> render_episode("runs/give_way/data/train.arrow", "give_way.gif", episode=0, max_steps=100)

or from a shell::

    python -m icwm_mj.viz.render runs/give_way/data/train.arrow --out give_way.mp4 --episode 3
"""

from __future__ import annotations

import argparse
import io
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")   # before dm_control.mujoco is imported anywhere

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from icwm_mj.io import atomic_write_bytes  # noqa: E402
from icwm_mj.viz.scene3d import agent_pose, door_fraction, goal_position, scene_geometry  # noqa: E402

FORMATS = (".gif", ".mp4")
CAMERA_MARGIN = 1.08
CAMERA_FOVY_DEG = 10.0
WALL_TOP = 0.4                  # m above the floor: the camera frames the walls' tops
CAPTION_PX = 34                 # two lines of 12 px text
CAPTION_BG, CAPTION_FG = (40, 40, 40), ((240, 240, 240), (200, 200, 200))
FLAGS = {"shadow": False, "reflection": False, "skybox": False}
"""Flat planar scenes: shadows and reflections only cost time (a software rasterizer is slow at them)."""


def _font(size: int = 12):
    """DejaVu Sans from matplotlib's own data (it has the Greek of ``σ``), else Pillow's default."""
    from matplotlib import font_manager
    from PIL import ImageFont

    try:
        return ImageFont.truetype(font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans")), size)
    except OSError:
        return ImageFont.load_default()


def caption_strip(lines: Sequence[str], width: int, height: int = CAPTION_PX) -> np.ndarray:
    """(height, width, 3) uint8: up to two lines of text on a dark strip."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, height), CAPTION_BG)
    draw, font = ImageDraw.Draw(img), _font()
    for k, line in enumerate(lines[:2]):
        draw.text((6, 2 + 16 * k), line, font=font, fill=CAPTION_FG[k])
    return np.asarray(img)


class RenderError(Exception):
    """A user-facing rendering error (no GL backend, bad output path, unreadable source)."""


def _physics_cls():
    try:
        from dm_control.mujoco import Physics
    except Exception as exc:  # ImportError, or a GL backend that fails while loading
        raise RenderError(f"dm_control.mujoco could not be imported with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
                          f"({exc}); try MUJOCO_GL=egl or osmesa") from exc
    return Physics


class EpisodeRenderer:
    """Draws named states of one scene into ``height x width`` frames. ``xml`` is MJCF text (an
    exported scene), ``layout`` (optional) supplies fixed goals the model leaves at the origin;
    ``elevation`` -90 looks straight down (x to the right, y up), larger values tilt the camera.
    ``caption=True`` keeps the bottom ``CAPTION_PX`` rows for ``title`` and each frame's caption."""

    def __init__(self, xml: str, *, layout: Any = None, width: int = 480, height: int = 360,
                 elevation: float = -90.0, title: str = "", caption: bool = True):
        from dm_control.mujoco import MovableCamera

        strip = CAPTION_PX if caption else 0
        if width < 16 or height - strip < 16:
            raise RenderError(f"frame size {width}x{height}: the scene needs at least 16x16 pixels"
                              + (f" above the {strip}-pixel caption" if strip else ""))
        self.physics = _physics_cls().from_xml_string(xml)
        model = self.physics.model
        # the offscreen buffer must hold the frame; it is allocated at the first render
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self.width, self.height, self.title, self.strip = width, height, title, strip
        scene_h = height - strip
        m = model.ptr
        self.geom = scene_geometry(m)
        self._layout_goals = {j: tuple(g) for j, g in enumerate(layout.goals)} if layout is not None else {}
        jnt = mujoco.mjtObj.mjOBJ_JOINT

        def qadr(name: str) -> int | None:
            j = mujoco.mj_name2id(m, jnt, name)
            return int(m.jnt_qposadr[j]) if j >= 0 else None

        self._agent_q = {a.index: (qadr(f"agent{a.index}/x"), qadr(f"agent{a.index}/y"), qadr(f"agent{a.index}/yaw"))
                         for a in self.geom.agents}
        self._agent_geoms = {a.index: [g for g in range(m.ngeom) if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                                       and int(m.geom_bodyid[g]) == m.body(f"agent{a.index}/body").id]
                             for a in self.geom.agents}
        self._agent_rgba = {i: m.geom_rgba[gs].copy() for i, gs in self._agent_geoms.items()}
        site = mujoco.mjtObj.mjOBJ_SITE
        nose = {a.index: mujoco.mj_name2id(m, site, f"agent{a.index}/nose") for a in self.geom.agents}
        self._agent_nose = {i: (s, m.site_rgba[s].copy()) for i, s in nose.items() if s >= 0}
        self._door_q = {d.name: qadr(f"door_{d.name}/slide") for d in self.geom.doors}
        self._goal_mocap = {}
        for g in self.geom.goals:
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"goal{g.index}/body")
            if b >= 0 and m.body_mocapid[b] >= 0:
                self._goal_mocap[g.index] = int(m.body_mocapid[b])
        self.camera = MovableCamera(self.physics, height=scene_h, width=width)
        (x0, y0), (x1, y1) = self.geom.extent
        half = max((y1 - y0) / 2, (x1 - x0) / 2 * scene_h / width) * CAMERA_MARGIN
        lookat = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
        # a narrow field of view from far away: nearly orthographic, so an agent at the end of a
        # long corridor is as round as one in the middle
        model.vis.global_.fovy = CAMERA_FOVY_DEG
        fovy = math.radians(CAMERA_FOVY_DEG)
        self.camera.set_pose(lookat=lookat, distance=half / math.tan(fovy / 2) + WALL_TOP, azimuth=90.0,
                             elevation=elevation)

    def pose(self, state: Mapping[str, float]) -> None:
        """Set the scene to ``state`` (names -> values) and run forward kinematics."""
        data, model = self.physics.data, self.physics.model
        for a in self.geom.agents:
            p = agent_pose(state, a.index)
            qx, qy, qyaw = self._agent_q[a.index]
            gs = self._agent_geoms[a.index]
            nose = self._agent_nose.get(a.index)
            if p is None:                              # masked by the observation mode: hidden
                model.geom_rgba[gs, 3] = 0.0
                if nose is not None:
                    model.site_rgba[nose[0], 3] = 0.0
                continue
            model.geom_rgba[gs] = self._agent_rgba[a.index]
            if nose is not None:
                model.site_rgba[nose[0]] = nose[1]
            data.qpos[qx], data.qpos[qy] = p[0], p[1]
            if qyaw is not None:
                data.qpos[qyaw] = p[2]
        for d in self.geom.doors:
            q = self._door_q[d.name]
            if q is not None:
                data.qpos[q] = door_fraction(state, d) * d.length
        for j, mocap in self._goal_mocap.items():
            pos = goal_position(state, self.geom, j)
            if j in self._layout_goals and not any(k.startswith(f"agent0.goal{j}.") for k in state):
                pos = self._layout_goals[j]
            if pos is not None:
                data.mocap_pos[mocap, :2] = pos
        self.physics.forward()

    def frame(self, state: Mapping[str, float], caption: str | None = None) -> np.ndarray:
        """(height, width, 3) uint8 picture of ``state``."""
        self.pose(state)
        scene = self.camera.render(render_flag_overrides=FLAGS)
        if not self.strip:
            return scene.copy()
        lines = [t for t in (self.title, caption) if t]
        return np.concatenate([scene, caption_strip(lines, self.width, self.strip)], axis=0)

    def close(self) -> None:
        """Free the GL context now (else at exit)."""
        self.physics.free()

    def __enter__(self) -> EpisodeRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def frames(self, states: np.ndarray, names: Sequence[str], *, captions: Sequence[str] | None = None) -> np.ndarray:
        """(T, height, width, 3) uint8: one picture per row of ``states`` (T, n_state) named by ``names``."""
        states = np.asarray(states, float)
        if states.ndim != 2 or states.shape[1] != len(names):
            raise RenderError(f"states: expected shape (T, {len(names)}), got {states.shape}")
        out = np.empty((len(states), self.height, self.width, 3), np.uint8)
        for t, row in enumerate(states):
            out[t] = self.frame(dict(zip(names, row.tolist())), captions[t] if captions is not None else None)
        return out


# ---------------------------------------------------------------------------- writers
def encode_gif(frames: np.ndarray, fps: float) -> bytes:
    """Frames (T, H, W, 3) uint8 as a looping GIF (Pillow)."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000 / fps)),
                   loop=0)
    return buf.getvalue()


def encode_mp4(frames: np.ndarray, fps: float) -> bytes:
    """Frames (T, H, W, 3) uint8 as H.264 MP4 (PyAV, the ``[video]`` extra); odd sides are cropped by one."""
    try:
        import av
    except ImportError as exc:
        raise RenderError("MP4 output needs PyAV: pip install 'icwm-mj[video]' (or write a .gif)") from exc
    from fractions import Fraction

    h, w = frames.shape[1] // 2 * 2, frames.shape[2] // 2 * 2
    buf = io.BytesIO()
    with av.open(buf, mode="w", format="mp4") as container:
        stream = container.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4",
                                      rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        for f in frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f[:h, :w]), format="rgb24")))
        container.mux(stream.encode(None))
    return buf.getvalue()


def write_video(frames: np.ndarray, out: str | Path, fps: float = 10.0) -> Path:
    """Write frames (T, H, W, 3) uint8 to ``out`` (``.gif`` or ``.mp4``, by suffix), atomically."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise RenderError(f"{out}: unknown video format {out.suffix or '(no suffix)'!r}; write one of {FORMATS}")
    if not len(frames):
        raise RenderError("no frames to write")
    if not (fps > 0 and math.isfinite(fps)):
        raise RenderError(f"fps must be positive, got {fps}")
    data = encode_gif(frames, fps) if suffix == ".gif" else encode_mp4(frames, fps)
    return atomic_write_bytes(out, data)


# ---------------------------------------------------------------------------- sources
def scene_xml(source) -> str:
    """The MJCF of a :class:`icwm_mj.viz.replay.Source`: the layout's exported scene, or the ``.xml`` itself."""
    if source.layout is not None:
        from icwm_mj.envs.registry import sim_class
        from icwm_mj.scenes.builder import build_model

        return build_model(source.layout, sim_class(source.layout.env).physics())[1]    # = export_mjcf's text
    if source.kind == "mjcf":
        return Path(source.path).read_text()
    raise RenderError(f"{source.path}: a {source.kind} has no scene to render (give a dataset, layout or MJCF)")


def render_episode(path: str | Path, out: str | Path, *, episode: int = 0, fps: float = 10.0, width: int = 480,
                   height: int = 360, max_steps: int | None = None, every: int = 1,
                   elevation: float = -90.0) -> Path:
    """Render episode ``episode`` of ``path`` (a dataset ``.arrow``, a layout ``.toml`` or an MJCF
    ``.xml``, as ``tools.view`` reads them) to ``out`` (``.gif`` / ``.mp4``): steps 0..max_steps,
    every ``every``-th one, at ``fps`` frames per second. Returns the path written."""
    from icwm_mj.viz.replay import ViewError, load_source

    if every < 1:
        raise RenderError(f"every must be >= 1, got {every}")
    if Path(out).suffix.lower() not in FORMATS:
        raise RenderError(f"{out}: unknown video format {Path(out).suffix or '(no suffix)'!r}; write one of {FORMATS}")
    try:
        source = load_source(path)
        ep = source.episode(episode)
    except ViewError as exc:
        raise RenderError(str(exc)) from exc
    T = ep.steps if max_steps is None else min(ep.steps, max_steps)
    steps = list(range(0, T + 1, every))
    captions = [f"episode {episode} · step {t}/{ep.steps}" for t in steps]
    with EpisodeRenderer(scene_xml(source), layout=source.layout, width=width, height=height,
                         elevation=elevation, title=source.title) as renderer:
        frames = renderer.frames(ep.states[steps], source.state_names, captions=captions)
    return write_video(frames, out, fps)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m icwm_mj.viz.render",
                                description="Render a recorded episode (dataset .arrow, layout .toml or MJCF .xml) "
                                            "to GIF or MP4 offscreen with dm_control (MUJOCO_GL=egl by default).")
    p.add_argument("path", help="dataset .arrow (with its manifest), layout .toml or exported MJCF .xml")
    p.add_argument("--out", required=True, help="output .gif or .mp4")
    p.add_argument("--episode", type=int, default=0)
    p.add_argument("--fps", type=float, default=10.0)
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    p.add_argument("--every", type=int, default=1, help="draw every k-th step")
    p.add_argument("--elevation", type=float, default=-90.0, help="camera elevation in degrees (-90: top-down)")
    a = p.parse_args(argv)
    try:
        out = render_episode(a.path, a.out, episode=a.episode, fps=a.fps, width=a.width, height=a.height,
                             max_steps=a.max_steps, every=a.every, elevation=a.elevation)
    except RenderError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["EpisodeRenderer", "RenderError", "render_episode", "write_video", "encode_gif", "encode_mp4",
           "caption_strip", "scene_xml", "main"]
