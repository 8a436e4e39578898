"""The stage functions a cell runs: ``STAGES[stage](cell, folder, inputs) -> outputs``.

Each reads its inputs from the folders of its input cells (``inputs[role]``), writes its artifacts
into ``folder`` atomically, and returns a small JSON-able outputs dict that lands in ``done.json``.

=============  =====================================  ==========================================
stage          inputs                                  artifacts
=============  =====================================  ==========================================
``dataset``    —                                       ``data.arrow`` + ``data.json`` (collect)
``truth``      —                                       ``truth.json`` (ground-truth graph)
``discovery``  ``data``                                ``mask.npz``, ``view_mask.npz``, ``untestable.json``
                                                       (``run_mask.npz``: thrust rows, physical view)
``score``      ``discovery``, ``truth``                ``scores.json`` (graph metrics)
``model``      ``train``, ``mask`` (masked kinds)      ``model/`` checkpoint (K-member ensemble)
``baseline``   ``train``, one per evaluation set       ``rows.json`` (persistence, linear)
``evaluate``   ``model``, one per evaluation set       ``rows.json`` (one row per member x set)
=============  =====================================  ==========================================

The ground truth enters only the ``score`` cells: discovery, model and evaluate cells do not
depend on it, so a new ground truth (another expert, more states) re-scores the graphs and
re-trains nothing. The ``truth`` and ``dataset`` cells key on the expert that samples their
states (``expert_id``, pinned by the planner) and refuse to run with another.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from icwm_mj.io import atomic_write_bytes, atomic_write_text
from icwm_mj.sweep.cells import Cell

EVAL_SETS = ("adversarial", "biased_optimal", "random")


# ---------------------------------------------------------------------- loading helpers
def load_cell_dataset(folder: Path):
    from icwm_mj.collect import load_dataset

    return load_dataset(Path(folder) / "data.arrow")


def load_cell_truth(folder: Path):
    from icwm_mj.discovery.truth import CausalGraph

    return CausalGraph.load(Path(folder) / "truth.json")


def truth_adjacency(truth) -> np.ndarray:
    """The graph models are scored against: ``typical`` where the ground truth has it, else ``adjacency``."""
    typical = getattr(truth, "typical", None)
    return np.asarray(typical if typical is not None else truth.adjacency, dtype=bool)


def load_cell_mask(folder: Path, name: str = "mask.npz"):
    """The :class:`icwm_mj.discovery.LaggedMask` stored by a discovery cell: ``mask.npz`` (the
    world-model mask over the full inputs) or ``view_mask.npz`` (the mask over the discovery view,
    the one graphs are scored on)."""
    from icwm_mj.discovery import LaggedMask

    z = np.load(Path(folder) / name, allow_pickle=False)
    meta = json.loads(str(z["meta"]))
    return LaggedMask(inputs=tuple(meta["inputs"]), outputs=tuple(meta["outputs"]), p_values=z["p_values"],
                      soft=z["soft"], binary=z["binary"], alpha=meta["alpha"], kappa=meta["kappa"],
                      eps=meta["eps"], lag=meta["lag"])


def load_cell_model(folder: Path, device: str = "cpu"):
    from icwm_mj.models import load_model

    return load_model(Path(folder) / "model", device=device)


def split_train_val(tr, val_fraction: float):
    """Last ``val_fraction`` of the episodes (at least one) as validation, the rest for training."""
    ids = np.unique(tr.episode_ids)
    n_val = max(1, int(round(val_fraction * len(ids)))) if len(ids) > 1 else 0
    if n_val == 0:                         # one long episode: split its rows in time instead
        cut = int((1 - val_fraction) * tr.n)
        return tr.subset(np.arange(cut)), tr.subset(np.arange(cut, tr.n))
    cut = ids[len(ids) - n_val]
    return tr.subset(np.nonzero(tr.episode_ids < cut)[0]), tr.subset(np.nonzero(tr.episode_ids >= cut)[0])


def save_cell_mask(path: Path, mask) -> None:
    """Write a :class:`icwm_mj.discovery.LaggedMask` as ``.npz`` (read by :func:`load_cell_mask`)."""
    import io

    meta = {"inputs": list(mask.inputs), "outputs": list(mask.outputs), "alpha": mask.alpha, "kappa": mask.kappa,
            "eps": mask.eps, "lag": mask.lag}
    buf = io.BytesIO()
    np.savez(buf, p_values=np.asarray(mask.p_values), soft=np.asarray(mask.soft), binary=np.asarray(mask.binary),
             meta=np.asarray(json.dumps(meta)))
    atomic_write_bytes(path, buf.getvalue())


def load_pinned_expert(env: str, n_agents: int, obs: str, expert_id: str):
    """The expert ``expert_id`` the planner pinned (``scripted/...`` or ``mappo/...``); raises if the
    setting's checkpoint now loads as another expert."""
    from icwm_mj.experts import load_expert

    kind = expert_id.split("/")[0]
    expert = load_expert(env, n_agents=n_agents, obs=obs, kind=kind)
    if expert.id != expert_id:
        raise RuntimeError(f"expert: planned with {expert_id!r}, loaded {expert.id!r} (its checkpoint "
                           f"changed); re-plan with --refresh-experts")
    return expert


# ---------------------------------------------------------------------- stages
def stage_dataset(cell: Cell, folder: Path, inputs: dict[str, Path]) -> dict[str, Any]:
    from icwm_mj.collect import CollectSpec, collect_to

    c = cell.config
    spec = CollectSpec(**c["spec"])
    expert = load_pinned_expert(spec.env, spec.n_agents, spec.obs, c["expert_id"])
    ds = collect_to(folder / "data.arrow", spec, expert, progress=False)
    out = {"transitions": int(ds.n_transitions), "episodes": int(ds.n_episodes),
           "sha256": ds.manifest.get("sha256") or ds.manifest.get("data_sha256")}
    if "intervention_seconds" in ds.manifest:      # a targeted ζ: its committee fits + candidate scoring
        out["intervention_seconds"] = float(ds.manifest["intervention_seconds"])
    return out


def stage_truth(cell: Cell, folder: Path, inputs: dict[str, Path]) -> dict[str, Any]:
    from icwm_mj.discovery.truth import ground_truth_graph

    c = cell.config
    # the states are drawn by the expert the datasets use (pinned in the config, so in the key)
    expert = load_pinned_expert(c["env"], c["n_agents"], c["obs"], c["expert_id"])
    # the cell is the cache (keyed and hashed): no read of data/cache/ground_truth, which nothing verifies
    g = ground_truth_graph(c["env"], obs=c["obs"], n_agents=c["n_agents"], n_states=c["n_states"],
                           n_worlds=c["n_worlds"], seed=c["seed"], expert=expert, cache=False)
    if g.meta.get("expert") != c["expert_id"]:
        raise RuntimeError(f"ground truth: sampled with expert {g.meta.get('expert')!r}, planned {c['expert_id']!r}")
    g.save(folder / "truth.json")
    adj = truth_adjacency(g)
    return {"edges": int(adj.sum()), "n_samples": int(g.n_samples), "expert": c["expert_id"]}


def discovery_settings(env: str, overrides: dict[str, Any]):
    """The env's :class:`icwm_mj.settings.DiscoverySettings` with the profile's overrides."""
    from icwm_mj.settings import settings_for

    base = settings_for(env).discovery
    over = {k: (tuple(v) if isinstance(v, list) else v) for k, v in (overrides or {}).items()}
    return dataclasses.replace(base, **over)


def stage_discovery(cell: Cell, folder: Path, inputs: dict[str, Path]) -> dict[str, Any]:
    c = cell.config
    ds = load_cell_dataset(inputs["data"])
    if c.get("max_transitions"):
        ds = ds.first_episodes(int(c["max_transitions"]))
    from icwm_mj.discovery.study import discover_dataset

    settings = discovery_settings(ds.manifest["env"], c.get("settings") or {})
    disc = discover_dataset(ds, algorithm=c["algorithm"], settings=settings)
    save_cell_mask(folder / "mask.npz", disc.mask)
    save_cell_mask(folder / "view_mask.npz", disc.view_mask)
    if disc.run_mask is not None and disc.run_mask.inputs != disc.view_mask.inputs:
        save_cell_mask(folder / "run_mask.npz", disc.run_mask)      # thrust rows before folding
    atomic_write_text(folder / "untestable.json", json.dumps([list(u) for u in disc.untestable]))
    return {"discovery_seconds": disc.seconds, "settings": dataclasses.asdict(settings),
            "edges": int(np.asarray(disc.mask.binary).sum())}


def stage_score(cell: Cell, folder: Path, inputs: dict[str, Path]) -> dict[str, Any]:
    """Graph metrics of a discovery cell's view mask against a ground truth (``scores.json``)."""
    from icwm_mj.discovery.study import mask_scores

    view_mask = load_cell_mask(inputs["discovery"], "view_mask.npz")
    truth = load_cell_truth(inputs["truth"])
    data_key = json.loads((inputs["discovery"] / "config.json").read_text())["inputs"]["data"]
    spec = json.loads((inputs["discovery"].parents[1] / "dataset" / data_key / "config.json").read_text())
    spec = spec["config"]["spec"]       # the setting of the data the mask was discovered on
    blind = inputs["discovery"] / "untestable.json"     # absent in a cell made before it was written
    untestable = [tuple(u) for u in json.loads(blind.read_text())] if blind.exists() else []
    scores = mask_scores(view_mask, truth, matrix=cell.config["matrix"], env=spec["env"], obs=spec["obs"],
                         n_agents=spec["n_agents"], untestable=untestable)
    scores = {k: (float(v) if isinstance(v, (int, float, np.floating, np.integer)) else v) for k, v in scores.items()}
    atomic_write_text(folder / "scores.json", json.dumps(scores, indent=1, default=float))
    return {"graph_error": scores.get("normalized_spectral"), "shd": scores.get("shd")}


DEVICE_ENV = "ICWM_DEVICE"
"""Environment variable naming where model cells train (``experiments.run --device``), overriding
the cell's ``train_config.device`` without entering its key: the same computation, up to the
rounding of another device; the cell's outputs record the device used."""


def stage_model(cell: Cell, folder: Path, inputs: dict[str, Path]) -> dict[str, Any]:
    import os

    import torch

    from icwm_mj.models import ModelConfig, TrainConfig, make_model
    from icwm_mj.models.train import resolve_device

    torch.set_num_threads(1)
    c = cell.config
    tr = load_cell_dataset(inputs["train"]).transitions()
    fit, val = split_train_val(tr, c["val_fraction"])
    mask = None
    if "mask" in inputs:
        m = load_cell_mask(inputs["mask"])
        names = tr.state_names + tr.action_names
        if tuple(m.inputs) != tuple(names) or tuple(m.outputs) != tuple(tr.state_names):
            raise RuntimeError("mask: variable names differ from the dataset's")
        mask = np.asarray(m.binary, dtype=float) if c["mask_kind"] == "binary" else np.asarray(m.soft, dtype=float)
    device = os.environ.get(DEVICE_ENV)
    train = TrainConfig(**{**c["train_config"], **({"device": device} if device else {})})
    model = make_model(c["kind"], ModelConfig(**c["model_config"]), train)
    model.fit(fit, val, mask=mask)
    model.save(folder / "model")
    rec = model.record
    return {"epochs_run": rec.epochs_run, "train_seconds": rec.seconds, "best_epoch": list(rec.best_epoch),
            "n_train": int(fit.n), "n_val": int(val.n), "device": str(resolve_device(train.device))}


def _error_row(pred: np.ndarray, target: np.ndarray, states: np.ndarray) -> dict[str, float]:
    """MSE, target variance and Δ_variance over entries observed at t and t+1 (MISSING excluded and
    counted: the same entries for every model and baseline of a set)."""
    from icwm_mj.envs.schema import MISSING
    from icwm_mj.evaluation.metrics import mse, observed, target_variance

    m, v = mse(pred, target, MISSING, states), target_variance(target, MISSING)
    return {"mse": m, "target_var": v, "delta_variance": m / v if v > 0 else float("nan"),
            "excluded": int((~observed(pred, target, MISSING, states)).sum())}


def coverage_rows(train, test, eval_set: str) -> list[dict[str, Any]]:
    """How far the evaluation states lie from the training states: the distance from each evaluation
    state to its nearest training state, over the physical state columns observed everywhere in both
    (positions, velocities, headings, doors), each standardized by its training sd."""
    from icwm_mj.envs.schema import MISSING
    from icwm_mj.evaluation.metrics import nearest_training_distance
    from icwm_mj.models.derived import DerivedOutputs

    phys = DerivedOutputs(tuple(train.state_names)).physical
    cols = [k for k in phys if not (train.states[:, k] == MISSING).any() and not (test.states[:, k] == MISSING).any()]
    mu, sd = train.states[:, cols].mean(axis=0), train.states[:, cols].std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    d = nearest_training_distance((train.states[:, cols] - mu) / sd, (test.states[:, cols] - mu) / sd)
    return [{"eval_set": eval_set, "baseline": "coverage", "n": int(test.n), "median": float(np.median(d)),
             "p90": float(np.quantile(d, 0.9)), "columns": [train.state_names[k] for k in cols]}]


def stage_evaluate(cell: Cell, folder: Path, inputs: dict[str, Path]) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    model = load_cell_model(inputs["model"])
    seed0 = model.train_config.seed
    rows = []
    for name in EVAL_SETS:
        if name not in inputs:
            continue
        test = load_cell_dataset(inputs[name]).transitions()
        members = model.predict_members(test.states, test.actions, model.history_for(test))
        for k in range(members.shape[0]):
            rows.append({"eval_set": name, "member": k, "seed": seed0 + k, "n": int(test.n),
                         **_error_row(members[k], test.next_states, test.states)})
        rows.append({"eval_set": name, "member": -1, "seed": -1, "n": int(test.n),
                     **_error_row(members.mean(axis=0), test.next_states, test.states)})
    atomic_write_text(folder / "rows.json", json.dumps(rows, indent=1))
    return {"rows": len(rows)}


def stage_baseline(cell: Cell, folder: Path, inputs: dict[str, Path]) -> dict[str, Any]:
    tr = load_cell_dataset(inputs["train"]).transitions()
    from icwm_mj.evaluation.baselines import Ridge, persistence

    ridge = Ridge().fit(tr)
    rows = []
    for name in EVAL_SETS:
        if name not in inputs:
            continue
        test = load_cell_dataset(inputs[name]).transitions()
        for bname, pred in (("persistence", persistence(test.states)), ("linear", ridge.predict_dataset(test))):
            rows.append({"eval_set": name, "baseline": bname, "n": int(test.n),
                         **_error_row(pred, test.next_states, test.states)})
        rows += coverage_rows(tr, test, name)
    atomic_write_text(folder / "rows.json", json.dumps(rows, indent=1))
    return {"rows": len(rows), "linear": "icwm_mj.evaluation.baselines.Ridge"}


STAGES = {"dataset": stage_dataset, "truth": stage_truth, "discovery": stage_discovery, "score": stage_score,
          "model": stage_model, "baseline": stage_baseline, "evaluate": stage_evaluate}
STAGE_ORDER = ("dataset", "truth", "discovery", "score", "baseline", "model", "evaluate")
