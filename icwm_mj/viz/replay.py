"""Replays in viser: what ``python -m tools.view`` serves and records.

A :class:`Source` is what a PATH names: a layout spec (``.toml``), an exported MJCF (``.xml``), a
dataset (``.arrow`` with its manifest, :func:`icwm_mj.collect.storage.load_dataset`) or a recorded
replay (``.viser``). Its scene is always the compiled MuJoCo model (a layout is built with
:func:`icwm_mj.scenes.builder.build_model`, the lidar rig included), drawn by
:class:`icwm_mj.viz.scene3d.SceneDrawer` and posed from the named state of each step.

* :class:`ReplayServer`: a live viser server (127.0.0.1 by default) with an episode picker, a
  timeline slider, play/pause, speed and trail length, and a side panel with the state schema's
  named values of the current step, the actions taken in it and, with a world model, the model's
  prediction of that step (made from the previous step) with its per-variable error; the
  prediction is drawn as translucent agents beside the true ones.
* :func:`record_replay`: the same replay written without a browser, as a ``.viser`` recording
  and/or a self-contained HTML file (viser's scene serializer, one frame per step).
* :func:`read_recording`: decode a ``.viser`` file back into its timed messages (tests, tools).

Servers refuse a busy port instead of moving to the next one (viser's own behaviour), and print
the URL really bound.
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import math
import shutil
import socket
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from icwm_mj.envs.schema import MISSING
from icwm_mj.io import atomic_write_bytes, atomic_write_text
from icwm_mj.viz.scene3d import SceneDrawer, SceneGeometry, scene_geometry, set_camera

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
MAX_RECORDING_BYTES = 512 * 2**20
"""The largest decompressed ``.viser`` recording read (a 500-step replay is a few MB)."""
KINDS = {".toml": "layout", ".xml": "mjcf", ".arrow": "dataset", ".viser": "recording"}


class ViewError(Exception):
    """A user-facing error of the viewer (bad path, unknown kind, busy port, mismatched model)."""


@dataclass(frozen=True)
class Episode:
    """One episode: ``states (T + 1, n_state)``, ``actions (T, n_action)`` and, with a model,
    ``predictions (T, n_state)`` where ``predictions[t]`` is the model's ŝ_{t+1} from (s_t, a_t)."""

    states: np.ndarray
    actions: np.ndarray
    predictions: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.states) - 1


@dataclass
class Source:
    """A scene plus the episodes to replay on it (a layout or MJCF: one frame, its start state)."""

    kind: str
    path: Path
    title: str
    model: mujoco.MjModel
    geom: SceneGeometry
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    n_episodes: int
    _episode: Callable[[int], Episode]
    layout: Any = None
    dataset: Any = None
    world_model: Any = None
    target_std: np.ndarray | None = None
    _cache: dict[int, Episode] = field(default_factory=dict)

    def episode(self, e: int) -> Episode:
        if not 0 <= e < self.n_episodes:
            raise ViewError(f"episode {e} out of range: {self.path} has {self.n_episodes} episode(s)")
        if e not in self._cache:
            ep = self._episode(e)
            if self.world_model is not None and ep.steps > 0:
                ep = Episode(ep.states, ep.actions, predict_episode(self.world_model, ep, self.state_names,
                                                                    self.action_names))
            self._cache.clear() if len(self._cache) > 16 else None
            self._cache[e] = ep
        return self._cache[e]

    def state_at(self, e: int, t: int) -> dict[str, float]:
        return dict(zip(self.state_names, self.episode(e).states[t].tolist()))


# ---------------------------------------------------------------------------- loading
def _layout_model(layout) -> mujoco.MjModel:
    from icwm_mj.envs.registry import sim_class
    from icwm_mj.scenes.builder import build_model

    try:
        cls = sim_class(layout.env)
    except ValueError as e:
        raise ViewError(f"layout env {layout.env!r}: {e}") from None
    return build_model(layout, cls.physics(), rig=True)[0]


def _with_layout_goals(geom: SceneGeometry, layout) -> SceneGeometry:
    """Fixed goals of the layout (the model's mocap goals sit at the origin until a sim sets them)."""
    if layout is None or not layout.goals:
        return geom
    import dataclasses

    goals = tuple(dataclasses.replace(g, position=tuple(layout.goals[g.index])) if g.index < len(layout.goals) else g
                  for g in geom.goals)
    return dataclasses.replace(geom, goals=goals)


def _start_state_source(kind: str, path: Path, layout, model: mujoco.MjModel) -> Source:
    """A layout's scene with one frame: its env's start state (seed 0)."""
    from icwm_mj.envs.registry import make

    sim = make(layout.env, layout=layout, seed=0)
    states = sim.true_state()[:1].copy()
    ep = Episode(states, np.zeros((0, len(sim.action_schema))))
    geom = _with_layout_goals(scene_geometry(model), layout)
    return Source(kind, path, f"{layout.env}: {layout.name}", model, geom, sim.schema.names,
                  sim.action_schema.names, 1, lambda e: ep, layout=layout)


def load_source(path: str | Path) -> Source:
    """The :class:`Source` a PATH names; a clear :class:`ViewError` for anything it cannot show."""
    from icwm_mj.scenes.layout import Layout, LayoutError

    path = Path(path)
    if not path.exists():
        raise ViewError(f"{path}: no such file")
    if path.is_dir():
        raise ViewError(f"{path}: is a directory (give a .toml layout, .xml MJCF, .arrow dataset or .viser recording)")
    kind = KINDS.get(path.suffix.lower())
    if kind is None:
        raise ViewError(f"{path}: unknown file kind {path.suffix or '(no suffix)'!r}; the viewer reads "
                        + ", ".join(f"{k} ({v})" for k, v in KINDS.items()))
    if kind == "layout":
        try:
            layout = Layout.load(path)
        except (LayoutError, ValueError, OSError) as exc:
            raise ViewError(f"{path}: {exc}") from exc
        return _start_state_source(kind, path, layout, _layout_model(layout))
    if kind == "mjcf":
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as exc:  # mujoco raises ValueError with the parser's message
            raise ViewError(f"{path}: not a loadable MJCF scene ({exc})") from exc
        toml = path.with_suffix(".toml")            # tools.layouts writes the spec beside it
        if toml.exists():
            try:
                return _start_state_source(kind, path, Layout.load(toml), model)
            except (LayoutError, ValueError, OSError):
                pass
        geom = scene_geometry(model)
        names = tuple(n for a in geom.agents for n in (f"agent{a.index}.x", f"agent{a.index}.y"))
        ep = Episode(np.zeros((1, len(names))), np.zeros((0, 0)))
        return Source(kind, path, geom.name, model, geom, names, (), 1, lambda e: ep)
    if kind == "dataset":
        from icwm_mj.collect.storage import DatasetFileError, load_dataset

        try:
            ds = load_dataset(path)
        except DatasetFileError as exc:
            raise ViewError(str(exc)) from exc
        layout_dict = ds.manifest.get("layout")
        if layout_dict is None:
            raise ViewError(f"{path}: the manifest has no 'layout' to build the scene from")
        try:
            layout = Layout.from_dict(layout_dict)
        except (LayoutError, ValueError) as exc:
            raise ViewError(f"{path}: manifest field 'layout': {exc}") from exc

        def episode(e: int) -> Episode:
            ep = ds.episode(e)
            return Episode(ep["states"], ep["actions"])

        m = ds.manifest
        title = f"{m.get('env')} {m.get('kind', '')} {m.get('obs_mode', '')} σ={m.get('sigma')}".strip()
        return Source(kind, path, title, _layout_model(layout),
                      _with_layout_goals(scene_geometry(_layout_model(layout)), layout), ds.schema.names,
                      ds.action_schema.names, ds.n_episodes, episode, layout=layout, dataset=ds)
    try:                                                  # a .viser recording: check it decodes
        read_recording(path)
    except Exception as exc:
        raise ViewError(f"{path}: not a readable .viser recording ({exc})") from exc
    empty = mujoco.MjModel.from_xml_string("<mujoco/>")
    return Source(kind, path, path.name, empty, scene_geometry(empty), (), (), 0, lambda e: None)


def attach_model(source: Source, model_dir: str | Path) -> Source:
    """Load the world model in ``model_dir`` onto ``source`` (its variable names must match)."""
    from icwm_mj.models import load_model
    from icwm_mj.models.errors import CheckpointError

    model_dir = Path(model_dir)
    if not (model_dir / "manifest.json").exists():
        raise ViewError(f"{model_dir}: not a world-model checkpoint (no manifest.json)")
    if source.kind not in ("dataset",):
        raise ViewError(f"--model needs a dataset to predict on; {source.path} is a {source.kind}")
    try:
        wm = load_model(model_dir, device="cpu")
    except CheckpointError as exc:
        raise ViewError(f"{model_dir}: {exc}") from exc
    if tuple(wm.state_names) != tuple(source.state_names) or tuple(wm.action_names) != tuple(source.action_names):
        raise ViewError(f"{model_dir}: the model's variables ({len(wm.state_names)} states, "
                        f"{len(wm.action_names)} actions) differ from {source.path}'s")
    source.world_model = wm
    source.target_std = error_unit(wm, hidden=source.dataset.manifest.get("obs_mode") == "partial")
    source._cache.clear()
    return source


def error_unit(wm, hidden: bool) -> np.ndarray:
    """The unit of normalized errors: ``wm``'s training std of s_{t+1} over its observed entries. A
    checkpoint that predates that std counted the -99 of hidden entries in it; on data with hidden
    entries (``hidden``) its unit is inflated, and a warning says so."""
    if hidden and not getattr(wm, "target_std_observed", True):
        warnings.warn(f"{wm.kind}: this checkpoint's target std counts hidden (-99) entries (saved before "
                      "it was taken over observed entries); normalized errors on hidden agents are too "
                      "small: refit it for comparable numbers", stacklevel=2)
    return wm.target_std


def predict_episode(wm, ep: Episode, state_names, action_names) -> np.ndarray:
    """(T, n_state) the model's ŝ_{t+1} for every transition of ``ep`` (history rebuilt for R-ICWM)."""
    from icwm_mj.data import Transitions

    T = ep.steps
    data = Transitions(ep.states[:-1], ep.actions, ep.states[1:], np.zeros(T, np.int64),
                       tuple(state_names), tuple(action_names))
    return wm.predict_dataset(data)


# ---------------------------------------------------------------------------- the panel
def step_error(source: Source, ep: Episode, t: int) -> dict[str, float] | None:
    """Per-step error of the prediction of step ``t`` (made at t - 1): ``mse_std`` (mean squared
    error in units of the model's training target std, observed variables only) and
    ``agent{i}.pos`` (position error in m)."""
    if ep.predictions is None or t < 1:
        return None
    pred, true = ep.predictions[t - 1], ep.states[t]
    seen = true != MISSING
    std = source.target_std if source.target_std is not None else np.ones_like(true)
    z = ((pred - true) / (std + 1e-6))[seen]
    out = {"mse_std": float(np.mean(z ** 2)) if z.size else math.nan}
    names = source.state_names
    for a in source.geom.agents:
        try:
            ix, iy = names.index(f"agent{a.index}.x"), names.index(f"agent{a.index}.y")
        except ValueError:
            continue
        if seen[ix] and seen[iy]:
            out[f"agent{a.index}.pos"] = float(math.hypot(pred[ix] - true[ix], pred[iy] - true[iy]))
    return out


def panel_values(source: Source, e: int, t: int) -> dict[str, Any]:
    """What the side panel shows for step ``t`` of episode ``e``: ``state`` (name -> value),
    ``action`` (name -> value of a_t, empty on the last frame), ``prediction`` (name -> ŝ_t or
    None) and ``error`` (:func:`step_error`)."""
    ep = source.episode(e)
    state = dict(zip(source.state_names, ep.states[t].tolist()))
    action = dict(zip(source.action_names, ep.actions[t].tolist())) if t < ep.steps else {}
    pred = (dict(zip(source.state_names, ep.predictions[t - 1].tolist()))
            if ep.predictions is not None and t >= 1 else None)
    return {"episode": e, "step": t, "steps": ep.steps, "state": state, "action": action,
            "prediction": pred, "error": step_error(source, ep, t)}


def _fmt(v: float) -> str:
    if v == MISSING:
        return "–"
    return f"{v:+.4f}" if abs(v) < 1000 else f"{v:.4g}"


def panel_markdown(values: Mapping[str, Any]) -> str:
    lines = [f"**episode {values['episode']} · step {values['step']} / {values['steps']}**", ""]
    err = values["error"]
    if err:
        lines += ["**prediction error (this step)**", "",
                  "| | |", "|---|---|", f"| MSE (target std units) | {err['mse_std']:.4g} |"]
        lines += [f"| {k} (m) | {v:.4f} |" for k, v in err.items() if k != "mse_std"] + [""]
    pred = values["prediction"]
    if pred is not None:
        lines += ["| state | true | model | error |", "|---|---|---|---|"]
        lines += [f"| {k} | {_fmt(v)} | {_fmt(pred[k])} | {'–' if v == MISSING else f'{pred[k] - v:+.4f}'} |"
                  for k, v in values["state"].items()]
    else:
        lines += ["| state | value |", "|---|---|"] + [f"| {k} | {_fmt(v)} |" for k, v in values["state"].items()]
    if values["action"]:
        lines += ["", "| action | value |", "|---|---|"] + [f"| {k} | {_fmt(v)} |" for k, v in values["action"].items()]
    return "\n".join(lines)


def frame_label(source: Source, e: int, t: int) -> str:
    """The caption recorded with every frame (recordings carry no GUI)."""
    values = panel_values(source, e, t)
    text = f"{source.title} · episode {e} · step {t}/{values['steps']}"
    if values["error"]:
        text += f" · model MSE {values['error']['mse_std']:.3g} (std units)"
    return text


# ---------------------------------------------------------------------------- servers
def check_port_free(host: str, port: int) -> None:
    """Raise :class:`ViewError` if ``host:port`` cannot be bound (viser would silently take port + 1)."""
    if port == 0:
        return
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((host, port))
        except OSError as exc:
            raise ViewError(f"cannot listen on {host}:{port}: {exc.strerror or exc} "
                            f"(is another viewer running? pass --port N, or --port 0 for any free port)") from exc


def start_viser(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT):
    """A ``viser.ViserServer`` bound to exactly ``host:port`` (``port=0``: any free port)."""
    import viser

    check_port_free(host, port)
    with contextlib.redirect_stdout(None):          # viser prints its banner even with verbose=False
        server = viser.ViserServer(host=host, port=port, verbose=False)
    if port and server.get_port() != port:
        server.stop()
        raise ViewError(f"cannot listen on {host}:{port}: the port was taken while starting")
    server.scene.world_axes.visible = False
    return server


def url_of(host: str, port: int) -> str:
    return f"http://{'[' + host + ']' if ':' in host else host}:{port}"


class ReplayServer:
    """A live replay of ``source`` (see the module docstring); :meth:`close` stops it."""

    def __init__(self, source: Source, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 fps: float = 10.0, trail: int = 30):
        self.source, self.fps = source, fps
        self.server = start_viser(host, port)
        self.host, self.port = host, self.server.get_port()
        self.url = url_of(host, self.port)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self.shown: tuple[int, int] | None = None
        self.values: dict[str, Any] | None = None
        s = self.server
        set_camera(s, source.geom)
        self.truth = SceneDrawer(s.scene, source.geom, prefix="/truth", trail=trail)
        self.pred = (SceneDrawer(s.scene, source.geom, prefix="/model", ghost=True)
                     if source.world_model is not None else None)
        gui = s.gui
        gui.add_markdown(f"**{source.title}**  \n`{source.path}`")
        E = source.n_episodes
        self.episode = gui.add_slider("episode", 0, max(E - 1, 1), 1, 0, disabled=E <= 1)
        T = source.episode(0).steps
        self.timeline = gui.add_slider("step", 0, max(T, 1), 1, 0, disabled=T == 0)
        self.playing = gui.add_checkbox("play", False, disabled=T == 0)
        self.speed = gui.add_slider("speed (x)", 0.25, 8.0, 0.25, 1.0)
        self.trail = gui.add_slider("trail (steps)", 0, 200, 1, trail)
        self.panel = gui.add_markdown("")
        self.episode.on_update(lambda _: self._pick_episode())
        self.timeline.on_update(lambda _: self.show(int(self.episode.value), int(self.timeline.value)))
        self.trail.on_update(lambda _: self._set_trail())
        self.show(0, 0)
        self._player = threading.Thread(target=self._play, name="tools.view player", daemon=True)
        self._player.start()

    def _pick_episode(self) -> None:
        with self._lock:
            e = int(self.episode.value)
            T = self.source.episode(e).steps
            self.truth.reset_trails()
            self.timeline.max = max(T, 1)
            self.timeline.disabled = T == 0
            if int(self.timeline.value) != 0:
                self.timeline.value = 0       # fires show()
            else:
                self.show(e, 0)

    def _set_trail(self) -> None:
        with self._lock:
            self.truth.trail_len = int(self.trail.value)
            self.truth.reset_trails()

    def show(self, e: int, t: int) -> None:
        """Pose the scene and fill the panel for step ``t`` of episode ``e``."""
        with self._lock:
            ep = self.source.episode(e)
            t = min(max(int(t), 0), ep.steps)
            if self.shown is not None and (self.shown[0] != e or t != self.shown[1] + 1):
                self.truth.reset_trails()
                if self.truth.trail_len:        # rebuild the trail up to t
                    for k in range(max(0, t - self.truth.trail_len), t):
                        self.truth.update(self.source.state_at(e, k), lidar=False)
            self.truth.update(self.source.state_at(e, t))
            if self.pred is not None:
                if ep.predictions is not None and t >= 1:
                    self.pred.update(dict(zip(self.source.state_names, ep.predictions[t - 1].tolist())))
                else:
                    self.pred.update({})          # nothing predicted for the first frame: hidden
            self.values = panel_values(self.source, e, t)
            self.panel.content = panel_markdown(self.values)
            self.shown = (e, t)

    def _play(self) -> None:
        while not self._stop.is_set():
            if self.playing.value and self.shown is not None:
                with self._lock:
                    e, t = self.shown
                    T = self.source.episode(e).steps
                    nxt = t + 1 if t < T else 0
                    self.timeline.value = nxt     # fires show()
            self._stop.wait(1.0 / (self.fps * max(float(self.speed.value), 0.01)))

    def close(self) -> None:
        self._stop.set()
        self._player.join(timeout=2)
        with contextlib.redirect_stdout(None):
            self.server.stop()


class RecordingServer:
    """Serves a ``.viser`` recording with viser's prebuilt client on loopback (``?playbackPath=``)."""

    def __init__(self, recording: str | Path, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT):
        import viser

        check_port_free(host, port)
        self._dir = tempfile.TemporaryDirectory(prefix="tools-view-")
        root = Path(self._dir.name)
        shutil.copy(Path(viser.__file__).parent / "client" / "build" / "index.html", root / "index.html")
        shutil.copy(recording, root / "recording.viser")
        handler = functools.partial(_QuietHandler, directory=str(root))
        try:
            self.httpd = http.server.ThreadingHTTPServer((host, port), handler)
        except OSError as exc:
            self._dir.cleanup()
            raise ViewError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
        self.host, self.port = host, self.httpd.server_address[1]
        self.url = f"{url_of(host, self.port)}/?playbackPath={url_of(host, self.port)}/recording.viser"
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=2)
        self._dir.cleanup()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


# ---------------------------------------------------------------------------- headless recording
def recording_serializers(server, viser_out, html_out) -> dict[str, Any]:
    """One scene serializer per requested output (``viser`` and/or ``html``), started now so each
    records every later scene change and ``insert_sleep``."""
    wanted = {"viser": viser_out, "html": html_out}
    return {kind: server.get_scene_serializer() for kind, path in wanted.items() if path is not None}


def write_recordings(serializers: Mapping[str, Any], *, viser_out, html_out,
                     dark_mode: bool = False) -> dict[str, Path]:
    """Write what ``recording_serializers`` recorded, atomically: the ``.viser`` file and/or the HTML."""
    out = {}
    if "viser" in serializers:
        out["viser"] = atomic_write_bytes(viser_out, serializers["viser"].serialize())
    if "html" in serializers:
        out["html"] = atomic_write_text(html_out, serializers["html"].as_html(dark_mode=dark_mode))
    return out


def record_replay(source: Source, *, viser_out: str | Path | None = None, html_out: str | Path | None = None,
                  episode: int = 0, fps: float = 10.0, trail: int = 30, max_steps: int | None = None,
                  dark_mode: bool = False, hold_s: float = 0.0) -> dict[str, Path]:
    """Write episode ``episode`` of ``source`` as a ``.viser`` recording and/or self-contained
    HTML (one frame per step, ``1 / fps`` s apart; at most ``max_steps`` steps; the last frame
    held ``hold_s`` s more). Returns the paths."""
    if viser_out is None and html_out is None:
        raise ViewError("nothing to write: give a .viser and/or an .html path")
    ep = source.episode(episode)
    T = ep.steps if max_steps is None else min(ep.steps, max_steps)
    server = start_viser(DEFAULT_HOST, 0)
    try:
        set_camera(server, source.geom)
        truth = SceneDrawer(server.scene, source.geom, prefix="/truth", trail=trail)
        pred = (SceneDrawer(server.scene, source.geom, prefix="/model", ghost=True)
                if ep.predictions is not None else None)
        (x0, _), (_, y1) = source.geom.extent
        label = server.scene.add_label("/caption", frame_label(source, episode, 0), position=(x0, y1 + 0.05, 0.45),
                                       anchor="bottom-left")
        if pred is not None:
            pred.update({})
        truth.update(source.state_at(episode, 0))
        serializers = recording_serializers(server, viser_out, html_out)
        for t in range(1, T + 1):
            for s in serializers.values():
                s.insert_sleep(1.0 / fps)
            truth.update(source.state_at(episode, t))
            if pred is not None:
                pred.update(dict(zip(source.state_names, ep.predictions[t - 1].tolist())))
            label.text = frame_label(source, episode, t)
        for s in serializers.values():
            s.insert_sleep(1.0 / fps + max(hold_s, 0.0))
        return write_recordings(serializers, viser_out=viser_out, html_out=html_out, dark_mode=dark_mode)
    finally:
        with contextlib.redirect_stdout(None):
            server.stop()


def read_recording(path: str | Path) -> dict[str, Any]:
    """Decode a ``.viser`` file: ``{"durationSeconds", "messages": [(time, message dict)], ...}``
    (8-byte size, then zstd of an 8-byte msgpack length, the msgpack header and binary buffers)."""
    return decode_recording(Path(path).read_bytes())


def decode_recording(raw: bytes) -> dict[str, Any]:
    """:func:`read_recording` of bytes in memory."""
    import msgspec
    import zstandard

    if len(raw) < 16:
        raise ValueError("file too short")
    size = int.from_bytes(raw[:8], "little")
    if size > MAX_RECORDING_BYTES:          # checked before any buffer of that size is allocated
        raise ValueError(f"the header declares {size:,} bytes, over the {MAX_RECORDING_BYTES:,}-byte limit")
    inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=size)
    if len(inner) != size:
        raise ValueError(f"the header declares {size:,} bytes, the content has {len(inner):,}")
    n = int.from_bytes(inner[:8], "little")
    if not 0 < n <= len(inner) - 8:
        raise ValueError(f"the msgpack length {n:,} does not fit the {len(inner):,}-byte content")
    out = msgspec.msgpack.decode(inner[8:8 + n])
    if not isinstance(out, dict) or "messages" not in out:
        raise ValueError("no messages in the recording")
    return out


def recorded_positions(recording: Mapping[str, Any], name: str) -> list[tuple[float, tuple[float, ...]]]:
    """Every (time, position) a recording sets for scene node ``name``, in order."""
    return [(t, tuple(m["position"])) for t, m in recording["messages"]
            if m.get("type") == "SetPositionMessage" and m.get("name") == name]


def embedded_recording(html: str) -> bytes:
    """The ``.viser`` bytes an HTML written by :func:`record_replay` embeds."""
    import base64
    import re

    m = re.search(r'window\.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]*)"', html)
    if m is None:
        raise ValueError("no embedded viser recording in this HTML")
    return base64.b64decode(m.group(1))


def wait_forever(closer: Callable[[], None]) -> int:
    """Block until Ctrl-C (or SIGTERM), then call ``closer``; returns 0."""
    import signal

    def interrupt(*_):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)   # even where a parent ignored it
        signal.signal(signal.SIGTERM, interrupt)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        closer()
    return 0


__all__ = ["ViewError", "Episode", "Source", "load_source", "attach_model", "panel_values", "panel_markdown",
           "ReplayServer", "RecordingServer", "record_replay", "read_recording", "decode_recording",
           "recorded_positions", "embedded_recording", "check_port_free", "start_viser", "DEFAULT_HOST", "DEFAULT_PORT"]
