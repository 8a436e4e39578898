"""Error-density replays: a world model's grid-probe errors over the scene, one frame per σ.

Built directly on grid probes (:mod:`icwm_mj.collect.probes`) and world models trained at
several intervention levels σ (until the analyses' error-density outputs exist): for each model
the per-transition error of the paper's Eq. (err-dyn), the mean squared residual over the dynamic
(position and velocity) dimensions, each normalized by the model's training-target std
(``WorldModel.target_std``, ε = 1e-6, :func:`icwm_mj.evaluation.normalized_error`), is averaged
per probe cell (the swept agent's start cell) and, over several probe datasets (one per pinned
agent), per cell over the datasets that sample it.

A cell is *flagged* when its errors are significantly higher than those of every other cell: a
one-sided Mann–Whitney U test of the cell's transitions against all others (normal approximation;
from one ranking of all errors), Benjamini–Hochberg at q = 0.05
(:func:`icwm_mj.evaluation.benjamini_hochberg`). The a-priori interaction zone
(:func:`interaction_zone`) is outlined, and its in/out ratio r_z with a one-sided Mann–Whitney p
(:func:`icwm_mj.evaluation.zone_ratio_test`, on cell means) goes into the caption.

:func:`record_density` draws the scene (walls, closed doors), the pinned agents (magenta), the
zone (dashed cyan), one heat image per σ (a colour per cell on a log scale shared by all σ;
transparent where nothing was sampled) and gold outlines on flagged cells, and records them with σ as the
timeline (``.viser`` and/or self-contained HTML).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from icwm_mj.io import atomic_write_bytes, atomic_write_text
from icwm_mj.viz.replay import DEFAULT_HOST, ViewError, start_viser
from icwm_mj.viz.scene3d import SceneDrawer, scene_geometry, set_camera

ZONE_COLOR = (0, 200, 230)
FLAG_COLOR = (245, 190, 20)
PIN_COLOR = (230, 0, 200)
CMAP = "inferno"
Q = 0.05


@dataclass(frozen=True)
class Zone:
    """The a-priori interaction zone: a rectangle ``(lo, hi)`` or a circle ``(centre, radius)``."""

    kind: str                       # "rect" | "circle"
    a: tuple[float, float]          # lo, or the centre
    b: tuple[float, float] | float  # hi, or the radius

    def contains(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        if self.kind == "circle":
            return np.hypot(*(xy - np.asarray(self.a)).T) <= float(self.b)
        lo, hi = np.asarray(self.a), np.asarray(self.b)
        return np.all((xy >= lo) & (xy <= hi), axis=1)

    def outline(self, n: int = 64) -> np.ndarray:
        """(k, 2) closed polyline."""
        if self.kind == "circle":
            th = np.linspace(0, 2 * np.pi, n + 1)
            return np.asarray(self.a) + float(self.b) * np.c_[np.cos(th), np.sin(th)]
        (x0, y0), (x1, y1) = self.a, self.b
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])


def interaction_zone(layout, probe: dict) -> Zone:
    """The zone where the agents interact (paper, error-density appendix): navigation the pinned
    agent's lidar disc (range + radius around it), give_way the bay (its second room), two_door
    the corridor by the goal (blue) door: the door's row one cell deep on both sides."""
    if layout.env == "navigation":
        from icwm_mj.envs.navigation import LIDAR_RANGE

        return Zone("circle", tuple(probe["pin_position"]), LIDAR_RANGE + layout.agent_radius)
    if layout.env == "give_way" and len(layout.rooms) > 1:
        r = layout.rooms[1]
        return Zone("rect", r.lo, r.hi)
    if layout.env == "two_door":
        door = next(d for d in layout.doors if d.color == "blue")
        res = probe["resolution"]
        if door.open_axis == "y":
            return Zone("rect", (door.lo[0] - res, door.lo[1]), (door.hi[0] + res, door.hi[1]))
        return Zone("rect", (door.lo[0], door.lo[1] - res), (door.hi[0], door.hi[1] + res))
    (x0, y0), (x1, y1) = layout.bounds.lo, layout.bounds.hi
    return Zone("rect", (x0, y0), (x1, y1))


@dataclass(frozen=True)
class DensityMap:
    """One model's error map: ``err`` and ``flagged`` are ``(ny, nx)`` over the probe grid
    (NaN / False where nothing was sampled); ``xs``, ``ys`` the cell centres."""

    label: str
    err: np.ndarray
    flagged: np.ndarray
    xs: np.ndarray
    ys: np.ndarray
    resolution: float
    mean_err: float
    zone_ratio: float
    zone_p: float


def probe_errors(model, ds) -> tuple[np.ndarray, np.ndarray]:
    """Per-transition err over the dynamic dims ``(n,)`` and each transition's cell ``(n, 2)`` (iy, ix)."""
    from icwm_mj.evaluation import normalized_error

    if tuple(model.state_names) != tuple(ds.schema.names) or tuple(model.action_names) != tuple(ds.action_schema.names):
        raise ViewError("the model's variable names differ from the probe dataset's")
    data = ds.transitions()
    pred = model.predict_dataset(data)
    dims = [k for k, v in enumerate(ds.schema.vars) if v.tag in ("position", "velocity")]
    err = normalized_error(pred, data.next_states, model.target_std, dims)
    p = ds.manifest["probe"]
    cells = np.asarray(p["cells"], np.int64)
    return err, cells[data.episode_ids // int(p["per_cell"])]


def cell_p_values(err: np.ndarray, cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Mann–Whitney p-values that each cell's errors exceed all other cells' errors.

    ``err (n,)`` per transition, ``cell (n,)`` integer cell ids; returns (the cell ids, their p).
    One ranking of all errors serves every cell: the rest of the sample is everything else, so a
    cell's rank sum in the pooled ranking is its U statistic plus n(n+1)/2 (normal approximation
    with tie correction, no continuity correction).
    """
    ids, inverse = np.unique(cell, return_inverse=True)
    if len(ids) < 2:
        return ids, np.ones(len(ids))
    ranks = stats.rankdata(err)
    N = len(err)
    n = np.bincount(inverse).astype(float)
    u = np.bincount(inverse, weights=ranks) - n * (n + 1) / 2
    m = N - n
    _, ties = np.unique(err, return_counts=True)
    tie = (ties ** 3 - ties).sum() / (N * (N - 1))
    sd = np.sqrt(n * m / 12 * ((N + 1) - tie))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(sd > 0, (u - n * m / 2) / sd, 0.0)
    return ids, stats.norm.sf(z)


def density_map(label: str, model, probes: Sequence, layout) -> DensityMap:
    """The error map of ``model`` on the probe datasets ``probes`` (same grid; averaged per cell)."""
    p0 = probes[0].manifest["probe"]
    shape = tuple(p0["grid_shape"])
    xs, ys, _ = layout.reachable_grid(p0["resolution"])
    sums, counts = np.zeros((len(probes),) + shape), np.zeros((len(probes),) + shape)
    all_err, all_cell = [], []
    for k, ds in enumerate(probes):
        p = ds.manifest["probe"]
        if tuple(p["grid_shape"]) != shape or p["resolution"] != p0["resolution"]:
            raise ViewError("the probe datasets use different grids")
        err, cells = probe_errors(model, ds)
        np.add.at(sums[k], (cells[:, 0], cells[:, 1]), err)
        np.add.at(counts[k], (cells[:, 0], cells[:, 1]), 1)
        all_err.append(err)
        all_cell.append(cells[:, 0] * shape[1] + cells[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        per = np.where(counts > 0, sums / np.maximum(counts, 1), 0.0)
        n_sets = (counts > 0).sum(axis=0)                      # datasets that sample each cell
        err_map = np.where(n_sets > 0, per.sum(axis=0) / np.maximum(n_sets, 1), np.nan)
    err, cell = np.concatenate(all_err), np.concatenate(all_cell)
    flagged = np.zeros(shape, bool)
    ids, p_cell = cell_p_values(err, cell)
    if len(ids) > 1:
        from icwm_mj.evaluation import benjamini_hochberg

        reject, _ = benjamini_hochberg(p_cell, Q)
        flagged.flat[ids[reject]] = True
    sampled = ~np.isnan(err_map)
    iy, ix = np.nonzero(sampled)
    zone = interaction_zone(layout, p0)
    inside = zone.contains(np.c_[xs[ix], ys[iy]])
    vals = err_map[iy, ix]
    ratio, p_z = math.nan, math.nan
    if inside.any() and (~inside).any() and vals[~inside].mean() > 0:
        from icwm_mj.evaluation import zone_ratio_test

        zt = zone_ratio_test(vals[inside], vals[~inside])
        ratio, p_z = zt.ratio, zt.p_value
    return DensityMap(label, err_map, flagged, xs, ys, float(p0["resolution"]), float(np.mean(vals)) if vals.size else math.nan,
                      ratio, p_z)


def heat_image(err: np.ndarray, vmin: float, vmax: float) -> np.ndarray:
    """(ny, nx, 4) uint8 RGBA of log10(err) on ``[vmin, vmax]`` (log10 units); row 0 is the lowest y
    (viser lays image row 0 along -y); unsampled cells transparent."""
    import matplotlib

    cmap = matplotlib.colormaps[CMAP]
    with np.errstate(divide="ignore", invalid="ignore"):
        v = (np.log10(np.maximum(err, 1e-12)) - vmin) / max(vmax - vmin, 1e-9)
    rgba = (cmap(np.clip(np.nan_to_num(v), 0, 1)) * 255).astype(np.uint8)
    rgba[np.isnan(err)] = (0, 0, 0, 0)
    f = max(1, int(math.ceil(512 / max(rgba.shape[:2]))))     # crisp cells: the client filters textures
    return np.repeat(np.repeat(rgba, f, axis=0), f, axis=1)


def _dashed(points: np.ndarray, z: float, dash: float = 0.05) -> np.ndarray:
    segs = []
    for a, b in zip(points[:-1], points[1:]):
        length = float(np.hypot(*(b - a)))
        k = max(int(length / dash), 1)
        ts = np.linspace(0, 1, k + 1)
        for i in range(0, k, 2):
            segs.append([[*(a + (b - a) * ts[i]), z], [*(a + (b - a) * ts[i + 1]), z]])
    return np.asarray(segs, np.float32).reshape(-1, 2, 3)


def _cell_outlines(m: DensityMap, z: float) -> np.ndarray:
    h = m.resolution / 2 * 0.92
    segs = []
    for iy, ix in np.argwhere(m.flagged):
        x, y = m.xs[ix], m.ys[iy]
        c = [(x - h, y - h), (x + h, y - h), (x + h, y + h), (x - h, y + h), (x - h, y - h)]
        segs += [[[*c[i], z], [*c[i + 1], z]] for i in range(4)]
    return np.asarray(segs, np.float32).reshape(-1, 2, 3)


def caption(m: DensityMap) -> str:
    zone = f"r_z {m.zone_ratio:.2f} (p {m.zone_p:.2g})" if math.isfinite(m.zone_ratio) else "r_z –"
    return f"{m.label} · mean err {m.mean_err:.3g} · {zone} · {int(m.flagged.sum())} cells BH-flagged (q {Q})"


class DensityScene:
    """Everything of a density replay added to a viser scene; :meth:`show` picks the σ frame."""

    def __init__(self, server, layout, model_mjcf, maps: Sequence[DensityMap], pins: Sequence[Sequence[float]],
                 zone: Zone, title: str):
        geom = scene_geometry(model_mjcf)
        set_camera(server, geom, tilt=0.08)
        scene = server.scene
        self.drawer = SceneDrawer(scene, geom, prefix="/scene")
        self.drawer.update({})                      # no agents; doors closed, as in the probes
        for k, p in enumerate(pins):
            scene.add_icosphere(f"/pins/{k}", radius=layout.agent_radius, color=PIN_COLOR,
                                position=(float(p[0]), float(p[1]), layout.agent_radius))
        scene.add_line_segments("/zone", _dashed(zone.outline(), 0.02), colors=ZONE_COLOR, thickness=0.012)
        finite = np.concatenate([m.err[np.isfinite(m.err)] for m in maps])
        logs = np.log10(np.maximum(finite, 1e-12)) if finite.size else np.zeros(1)
        self.vmin, self.vmax = float(np.percentile(logs, 1)), float(np.percentile(logs, 99.5))
        self.images, self.flags = [], []
        for k, m in enumerate(maps):
            ny, nx = m.err.shape
            w, h = nx * m.resolution, ny * m.resolution
            cx = float(m.xs[0] - m.resolution / 2 + w / 2)
            cy = float(m.ys[0] - m.resolution / 2 + h / 2)
            self.images.append(scene.add_image(f"/heat/{k}", heat_image(m.err, self.vmin, self.vmax), w, h,
                                               format="png", position=(cx, cy, 0.004), cast_shadow=False,
                                               receive_shadow=False, visible=k == 0))
            outl = _cell_outlines(m, 0.012)
            self.flags.append(scene.add_line_segments(f"/flagged/{k}", outl, colors=FLAG_COLOR, thickness=0.008,
                                                      visible=k == 0) if len(outl) else None)
        (x0, _), (_, y1) = geom.extent
        self.maps, self.title = list(maps), title
        self.label = scene.add_label("/caption", "", position=(x0, y1 + 0.05, 0.45), anchor="bottom-left")
        self.legend = scene.add_label("/legend", f"colour: log10 err from {self.vmin:.2f} (dark) to {self.vmax:.2f} "
                                      f"(bright) · magenta: pinned agent · cyan: interaction zone · gold: BH-flagged",
                                      position=(x0, geom.extent[0][1] - 0.05, 0.0), anchor="top-left")
        self.show(0)

    def show(self, k: int) -> None:
        for i, (img, fl) in enumerate(zip(self.images, self.flags)):
            img.visible = i == k
            if fl is not None:
                fl.visible = i == k
        self.label.text = f"{self.title} · {caption(self.maps[k])}"


def load_density_inputs(probe_paths: Sequence, model_specs: Sequence[str]):
    """(layout, probe datasets, [(label, model)]) from probe ``.arrow`` paths and ``[SIGMA=]DIR``
    model specs (``SIGMA`` labels the frame; a bare DIR is labelled by its folder name)."""
    from pathlib import Path

    from icwm_mj.collect.storage import DatasetFileError, load_dataset
    from icwm_mj.models import load_model
    from icwm_mj.models.errors import CheckpointError
    from icwm_mj.scenes.layout import Layout

    if not probe_paths:
        raise ViewError("--density needs at least one probe dataset (.arrow)")
    if not model_specs:
        raise ViewError("--density needs at least one --model [SIGMA=]DIR")
    probes = []
    for p in probe_paths:
        p = Path(p)
        if p.suffix != ".arrow" or not p.exists():
            raise ViewError(f"{p}: not a probe dataset (.arrow) that exists")
        try:
            ds = load_dataset(p)
        except DatasetFileError as exc:
            raise ViewError(str(exc)) from exc
        if ds.manifest.get("kind") != "probe" or "probe" not in ds.manifest:
            raise ViewError(f"{p}: a {ds.manifest.get('kind')!r} dataset, not a grid probe (icwm_mj.collect.probes)")
        probes.append(ds)
    layout = Layout.from_dict(probes[0].manifest["layout"])
    if any(ds.manifest.get("layout_hash") != probes[0].manifest.get("layout_hash") for ds in probes):
        raise ViewError("the probe datasets come from different layouts")
    models = []
    for spec in model_specs:
        label, _, folder = spec.rpartition("=") if "=" in spec else ("", "", spec)
        folder = Path(folder)
        if not (folder / "manifest.json").exists():
            raise ViewError(f"{folder}: not a world-model checkpoint (no manifest.json)")
        try:
            model = load_model(folder, device="cpu")
        except CheckpointError as exc:
            raise ViewError(f"{folder}: {exc}") from exc
        if label:
            try:
                label = f"σ = {float(label):g}"
            except ValueError:
                pass
        models.append((f"{label or folder.name} ({model.kind})", model))
    return layout, probes, models


def build_maps(layout, probes, models) -> list[DensityMap]:
    return [density_map(label, model, probes, layout) for label, model in models]


def record_density(layout, probes, maps: Sequence[DensityMap], *, viser_out=None, html_out=None,
                   seconds_per_frame: float = 1.5, dark_mode: bool = False) -> dict:
    """Write the density replay (σ as the timeline) as ``.viser`` and/or self-contained HTML."""
    from icwm_mj.viz.replay import _layout_model

    if viser_out is None and html_out is None:
        raise ViewError("nothing to write: give a .viser and/or an .html path")
    server = start_viser(DEFAULT_HOST, 0)
    try:
        pins = [ds.manifest["probe"]["pin_position"] for ds in probes]
        zone = interaction_zone(layout, probes[0].manifest["probe"])
        title = f"{layout.env}: {layout.name} error density"
        scene = DensityScene(server, layout, _layout_model(layout), maps, pins, zone, title)
        serializers = [server.get_scene_serializer() for _ in (viser_out, html_out) if _ is not None]
        for k in range(len(maps)):
            scene.show(k)
            for s in serializers:
                s.insert_sleep(seconds_per_frame)
        out, i = {}, 0
        if viser_out is not None:
            out["viser"] = atomic_write_bytes(viser_out, serializers[i].serialize())
            i += 1
        if html_out is not None:
            out["html"] = atomic_write_text(html_out, serializers[i].as_html(dark_mode=dark_mode))
        return out
    finally:
        with contextlib.redirect_stdout(None):
            server.stop()


class DensityServer:
    """A live density replay with a σ slider; :meth:`close` stops it."""

    def __init__(self, layout, probes, maps, *, host: str = DEFAULT_HOST, port: int = 8080):
        from icwm_mj.viz.replay import _layout_model, url_of

        self.server = start_viser(host, port)
        self.port = self.server.get_port()
        self.url = url_of(host, self.port)
        pins = [ds.manifest["probe"]["pin_position"] for ds in probes]
        zone = interaction_zone(layout, probes[0].manifest["probe"])
        self.scene = DensityScene(self.server, layout, _layout_model(layout), maps, pins, zone,
                                  f"{layout.env}: {layout.name} error density")
        gui = self.server.gui
        self.slider = gui.add_slider("model / σ", 0, max(len(maps) - 1, 1), 1, 0, disabled=len(maps) <= 1)
        self.panel = gui.add_markdown("")

        def pick(_=None) -> None:
            k = int(self.slider.value)
            self.scene.show(k)
            m = maps[k]
            self.panel.content = (f"**{m.label}**\n\n| | |\n|---|---|\n| mean err | {m.mean_err:.4g} |\n"
                                  f"| r_z | {m.zone_ratio:.3g} |\n| p (Mann–Whitney) | {m.zone_p:.3g} |\n"
                                  f"| BH-flagged cells | {int(m.flagged.sum())} of {int(np.isfinite(m.err).sum())} |")

        self.slider.on_update(pick)
        pick()

    def close(self) -> None:
        with contextlib.redirect_stdout(None):
            self.server.stop()


__all__ = ["Zone", "DensityMap", "interaction_zone", "probe_errors", "density_map", "heat_image", "record_density",
           "DensityServer", "DensityScene", "load_density_inputs", "build_maps", "caption"]
