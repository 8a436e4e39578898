"""Error-density replays: a world model's grid-probe errors over the scene, one frame per σ.

The maps are the analyses' own (:mod:`icwm_mj.evaluation.error_density`): per probe dataset (one
per pinned agent) :func:`~icwm_mj.evaluation.error_density.error_map` gives each cell's err of the
paper's Eq. (err-dyn) (squared residual on the dynamic dims over their training-target std), the
a-priori interaction zone and the per-cell MMD permutation tests with BH-FDR flags; the datasets
are merged per cell for drawing (:func:`~icwm_mj.evaluation.error_density.merged_cells`: mean err,
flagged by any) and summarized as the paper's table does
(:func:`~icwm_mj.evaluation.error_density.summarize_maps`: global err, r_z and its p).

Two sources of maps: computed here from world-model checkpoints and the probe datasets
(:func:`maps_from_models`, ``tools.view --density PROBES --model SIGMA=DIR``), or read from the
analyses' map cells (``maps.npz`` of :mod:`icwm_mj.analyses.maps`; ``--maps SIGMA=FOLDER``).

:func:`record_density` draws the scene (walls, closed doors), the pinned agents (magenta), the
zone's outline (dashed cyan), one heat image per σ (a colour per cell on a log scale shared by all
σ; transparent where nothing was sampled) and gold outlines on flagged cells, and records them
with σ as the timeline (``.viser`` and/or self-contained HTML); :class:`DensityServer` serves the
same with a σ slider.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from icwm_mj.envs.schema import MISSING
from icwm_mj.viz.replay import (
    DEFAULT_HOST,
    ViewError,
    error_unit,
    recording_serializers,
    start_viser,
    write_recordings,
)
from icwm_mj.viz.scene3d import SceneDrawer, scene_geometry, set_camera

ZONE_COLOR = (0, 200, 230)
FLAG_COLOR = (245, 190, 20)
PIN_COLOR = (230, 0, 200)
CMAP = "inferno"
Q = 0.05
N_PERMUTATIONS = 200


@dataclass(frozen=True)
class DensityMap:
    """One model's map, merged over the probe datasets: ``centres (m, 2)`` of the sampled cells,
    their ``err (m,)``, ``flagged (m,)`` and ``zone (m,)``; ``summary`` as
    :func:`~icwm_mj.evaluation.error_density.summarize_maps` (``err``, ``r_z``, ``p_zone``, ...)."""

    label: str
    centres: np.ndarray
    err: np.ndarray
    flagged: np.ndarray
    zone: np.ndarray
    resolution: float
    pins: tuple[tuple[float, float], ...]
    summary: dict = field(default_factory=dict)

    @property
    def mean_err(self) -> float:
        return float(self.summary.get("err", np.nanmean(self.err)))

    def grid(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The cells as an image: ``(ny, nx)`` err (NaN unsampled), ``(ny, nx)`` flags, and the
        centre (x, y) of cell (0, 0)."""
        r = self.resolution
        x0, y0 = self.centres.min(axis=0)
        ix = np.rint((self.centres[:, 0] - x0) / r).astype(int)
        iy = np.rint((self.centres[:, 1] - y0) / r).astype(int)
        err = np.full((iy.max() + 1, ix.max() + 1), np.nan)
        flags = np.zeros(err.shape, bool)
        err[iy, ix] = self.err
        flags[iy, ix] = self.flagged
        return err, flags, float(x0), float(y0)


def merge_maps(label: str, maps: Sequence, seed: int = 0) -> DensityMap:
    r"""A :class:`DensityMap` of ``ErrorMap``\ s (one per probe dataset)."""
    from icwm_mj.evaluation import error_density as ed

    centres, err, flagged = ed.merged_cells(maps)
    zone_keys = {(round(float(c[0]), 6), round(float(c[1]), 6)) for m in maps for c in m.grid.centres[m.zone]}
    zone = np.array([(round(float(c[0]), 6), round(float(c[1]), 6)) in zone_keys for c in centres], bool)
    pins = tuple((float(m.grid.pin_position[0]), float(m.grid.pin_position[1])) for m in maps)
    return DensityMap(label, centres, err, flagged, zone, float(maps[0].grid.resolution), pins,
                      ed.summarize_maps(maps, seed))


def maps_from_models(probes: Sequence, models: Sequence, *, flag: bool = True, q: float = Q,
                     n_permutations: int = N_PERMUTATIONS) -> list[DensityMap]:
    """One :class:`DensityMap` per ``(label, model)`` on the probe datasets ``probes``; σ_d of the
    normalization is the model's training-target std over observed entries (``WorldModel.target_std``),
    and on a probe with hidden agents only observed entries are scored, as in the analyses."""
    from icwm_mj.evaluation import error_density as ed
    from icwm_mj.scenes.layout import Layout

    out = []
    for label, model in models:
        maps = []
        for k, ds in enumerate(probes):
            if tuple(model.state_names) != tuple(ds.schema.names) or \
                    tuple(model.action_names) != tuple(ds.action_schema.names):
                raise ViewError(f"{label}: the model's variable names differ from the probe dataset's")
            tr = ds.transitions()
            hidden = bool((tr.states == MISSING).any() or (tr.next_states == MISSING).any())
            maps.append(ed.error_map(model.predict_dataset(tr), tr.next_states, error_unit(model, hidden), ds.schema,
                                     ed.ProbeGrid.from_manifest(ds.manifest), Layout.from_dict(ds.manifest["layout"]),
                                     flag=flag, q=q, n_permutations=n_permutations, seed=k,
                                     **({"missing": MISSING, "states": tr.states} if hidden else {})))
        out.append(merge_maps(label, maps))
    return out


def maps_from_analyses(specs: Sequence[str]) -> list[DensityMap]:
    """Maps read from the analyses' map cells: ``[SIGMA=]FOLDER`` holding ``maps.npz``."""
    from icwm_mj.evaluation import error_density as ed

    out = []
    for spec in specs:
        label, folder = _split_spec(spec)
        if not (folder / ed.MAPS_FILE).exists():
            raise ViewError(f"{folder}: no {ed.MAPS_FILE} (not an error-map cell of the analyses)")
        maps = ed.load_maps(folder).get("model")
        if not maps:
            raise ViewError(f"{folder}/maps.npz: holds no model maps")
        out.append(merge_maps(label or folder.name, maps))
    return out


def _split_spec(spec: str) -> tuple[str, Path]:
    label, _, folder = spec.rpartition("=") if "=" in spec else ("", "", spec)
    if label:
        try:
            label = f"σ = {float(label):g}"
        except ValueError:
            pass
    return label, Path(folder)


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


def _dashed(segments: np.ndarray, z: float, dash: float = 0.04) -> np.ndarray:
    """(k, 2, 3) dashes along 2-D segments ``(n, 2, 2)`` at height ``z``."""
    out = []
    for a, b in np.asarray(segments, float).reshape(-1, 2, 2):
        k = max(int(np.hypot(*(b - a)) / dash), 1)
        ts = np.linspace(0, 1, k + 1)
        out += [[[*(a + (b - a) * ts[i]), z], [*(a + (b - a) * ts[i + 1]), z]] for i in range(0, k, 2)]
    return np.asarray(out, np.float32).reshape(-1, 2, 3)


def zone_outline(centres: np.ndarray, zone: np.ndarray, resolution: float) -> np.ndarray:
    """(n, 2, 2) the boundary of the union of the zone's cells (edges no two zone cells share)."""
    h = resolution / 2
    keys = {(int(round(x / h)), int(round(y / h))) for x, y in np.asarray(centres)[zone]}
    segs = []
    for kx, ky in keys:
        x, y = kx * h, ky * h
        for (dx, dy), seg in (((2, 0), [(x + h, y - h), (x + h, y + h)]), ((-2, 0), [(x - h, y - h), (x - h, y + h)]),
                              ((0, 2), [(x - h, y + h), (x + h, y + h)]), ((0, -2), [(x - h, y - h), (x + h, y - h)])):
            if (kx + dx, ky + dy) not in keys:
                segs.append(seg)
    return np.asarray(segs, float).reshape(-1, 2, 2)


def _cell_outlines(m: DensityMap, z: float) -> np.ndarray:
    h = m.resolution / 2 * 0.8
    segs = []
    for x, y in m.centres[m.flagged]:
        c = [(x - h, y - h), (x + h, y - h), (x + h, y + h), (x - h, y + h), (x - h, y - h)]
        segs += [[[*c[i], z], [*c[i + 1], z]] for i in range(4)]
    return np.asarray(segs, np.float32).reshape(-1, 2, 3)


def caption(m: DensityMap) -> str:
    s = m.summary
    rz = s.get("r_z", math.nan)
    zone = f"r_z {rz:.2f} (p {s.get('p_zone', math.nan):.2g})" if math.isfinite(rz) else "r_z –"
    return (f"{m.label} · mean err {m.mean_err:.3g} · {zone} · {int(m.flagged.sum())} of {len(m.err)} cells "
            f"BH-flagged (q {Q})")


class DensityScene:
    """Everything of a density replay added to a viser scene; :meth:`show` picks the σ frame."""

    def __init__(self, server, layout, maps: Sequence[DensityMap], title: str):
        from icwm_mj.viz.replay import _layout_model, _with_layout_goals

        if not maps:
            raise ViewError("no error maps to draw")
        geom = _with_layout_goals(scene_geometry(_layout_model(layout)), layout)   # fixed goals (give_way)
        set_camera(server, geom, tilt=0.08)
        scene = server.scene
        self.drawer = SceneDrawer(scene, geom, prefix="/scene", agents=False)
        self.drawer.update({})                      # doors closed, as in the probes
        for k, p in enumerate(maps[0].pins):
            scene.add_icosphere(f"/pins/{k}", radius=layout.agent_radius, color=PIN_COLOR,
                                position=(float(p[0]), float(p[1]), layout.agent_radius))
        outline = zone_outline(maps[0].centres, maps[0].zone, maps[0].resolution)
        if len(outline):
            scene.add_line_segments("/zone", _dashed(outline, 0.02), colors=ZONE_COLOR, thickness=0.012)
        finite = np.concatenate([m.err[np.isfinite(m.err)] for m in maps])
        logs = np.log10(np.maximum(finite, 1e-12)) if finite.size else np.zeros(1)
        self.vmin, self.vmax = float(np.percentile(logs, 1)), float(np.percentile(logs, 99.5))
        self.images, self.flags = [], []
        for k, m in enumerate(maps):
            err, _, x0, y0 = m.grid()
            ny, nx = err.shape
            w, h = nx * m.resolution, ny * m.resolution
            center = (x0 - m.resolution / 2 + w / 2, y0 - m.resolution / 2 + h / 2, 0.004)
            self.images.append(scene.add_image(f"/heat/{k}", heat_image(err, self.vmin, self.vmax), w, h,
                                               format="png", position=center, cast_shadow=False,
                                               receive_shadow=False, visible=k == 0))
            outl = _cell_outlines(m, 0.012)
            self.flags.append(scene.add_line_segments(f"/flagged/{k}", outl, colors=FLAG_COLOR,
                                                      thickness=0.06 * m.resolution,
                                                      visible=k == 0) if len(outl) else None)
        (x0, y0), (_, y1) = geom.extent
        self.maps, self.title = list(maps), title
        self.label = scene.add_label("/caption", "", position=(x0, y1 + 0.05, 0.45), anchor="bottom-left")
        self.legend = scene.add_label("/legend", f"colour: log10 err from {self.vmin:.2f} (dark) to {self.vmax:.2f} "
                                      f"(bright) · magenta: pinned agent · cyan: interaction zone · gold: BH-flagged",
                                      position=(x0, y0 - 0.05, 0.0), anchor="top-left")
        self.show(0)

    def show(self, k: int) -> None:
        for i, (img, fl) in enumerate(zip(self.images, self.flags)):
            img.visible = i == k
            if fl is not None:
                fl.visible = i == k
        self.label.text = f"{self.title} · {caption(self.maps[k])}"


def load_probes(probe_paths: Sequence) -> tuple[object, list]:
    """(layout, probe datasets) from probe ``.arrow`` paths, checked to be probes of one layout."""
    from icwm_mj.collect.storage import DatasetFileError, load_dataset
    from icwm_mj.scenes.layout import Layout

    if not probe_paths:
        raise ViewError("--density needs at least one probe dataset (.arrow)")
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
    if any(ds.manifest.get("layout_hash") != probes[0].manifest.get("layout_hash") for ds in probes):
        raise ViewError("the probe datasets come from different layouts")
    return Layout.from_dict(probes[0].manifest["layout"]), probes


def load_models(model_specs: Sequence[str]) -> list:
    """``[(label, model)]`` from ``[SIGMA=]DIR`` specs (a bare DIR is labelled by its folder name)."""
    from icwm_mj.models import load_model
    from icwm_mj.models.errors import CheckpointError

    if not model_specs:
        raise ViewError("--density needs at least one --model [SIGMA=]DIR or --maps [SIGMA=]FOLDER")
    models = []
    for spec in model_specs:
        label, folder = _split_spec(spec)
        if not (folder / "manifest.json").exists():
            raise ViewError(f"{folder}: not a world-model checkpoint (no manifest.json)")
        try:
            model = load_model(folder, device="cpu")
        except CheckpointError as exc:
            raise ViewError(f"{folder}: {exc}") from exc
        models.append((f"{label or folder.name} ({model.kind})", model))
    return models


def record_density(layout, maps: Sequence[DensityMap], *, viser_out=None, html_out=None,
                   seconds_per_frame: float = 1.5, dark_mode: bool = False) -> dict:
    """Write the density replay (σ as the timeline) as ``.viser`` and/or self-contained HTML."""
    if viser_out is None and html_out is None:
        raise ViewError("nothing to write: give a .viser and/or an .html path")
    server = start_viser(DEFAULT_HOST, 0)
    try:
        scene = DensityScene(server, layout, maps, f"{layout.env}: {layout.name} error density")
        serializers = recording_serializers(server, viser_out, html_out)
        for k in range(len(maps)):
            scene.show(k)
            for s in serializers.values():
                s.insert_sleep(seconds_per_frame)
        return write_recordings(serializers, viser_out=viser_out, html_out=html_out, dark_mode=dark_mode)
    finally:
        with contextlib.redirect_stdout(None):
            server.stop()


class DensityServer:
    """A live density replay with a σ slider; :meth:`close` stops it."""

    def __init__(self, layout, maps: Sequence[DensityMap], *, host: str = DEFAULT_HOST, port: int = 8080):
        from icwm_mj.viz.replay import url_of

        self.server = start_viser(host, port)
        self.port = self.server.get_port()
        self.url = url_of(host, self.port)
        self.scene = DensityScene(self.server, layout, maps, f"{layout.env}: {layout.name} error density")
        gui = self.server.gui
        self.slider = gui.add_slider("model / σ", 0, max(len(maps) - 1, 1), 1, 0, disabled=len(maps) <= 1)
        self.panel = gui.add_markdown("")

        def pick(_=None) -> None:
            k = int(self.slider.value)
            self.scene.show(k)
            m = maps[k]
            rows = [("mean err", m.mean_err), ("r_z", m.summary.get("r_z", math.nan)),
                    ("p (zone, Mann–Whitney)", m.summary.get("p_zone", math.nan)),
                    ("BH-flagged cells", f"{int(m.flagged.sum())} of {len(m.err)}")]
            self.panel.content = f"**{m.label}**\n\n| | |\n|---|---|\n" + "\n".join(
                f"| {k} | {v if isinstance(v, str) else f'{v:.4g}'} |" for k, v in rows)

        self.slider.on_update(pick)
        pick()

    def close(self) -> None:
        with contextlib.redirect_stdout(None):
            self.server.stop()


__all__ = ["DensityMap", "merge_maps", "maps_from_models", "maps_from_analyses", "heat_image", "zone_outline",
           "record_density", "DensityServer", "DensityScene", "load_probes", "load_models", "caption"]
