"""The analyses' cached grid probes and error maps, shared by error-density, layout-shift and structure.

``probe_cell`` collects the grid probes of one (obs, layout) once; ``map_cell`` computes the per-cell
errors of a model cell, and of persistence and the linear fit, on those probes and stores them with
:func:`icwm_mj.evaluation.error_density.save_maps` (read back by ``load_maps`` there).
"""

from __future__ import annotations

from pathlib import Path

from icwm_mj.analyses.common import (
    VERSION,
    analysis_cell,
    analysis_settings,
    hidden_entries,
    missing_of,
    run_cached,
    shifted_layout,
)
from icwm_mj.evaluation import error_density as ed
from icwm_mj.evaluation.error_density import load_maps


def probe_cell(ctx, obs: str, agents: int, shift: str | None = None):
    """The cached grid probes of (obs, layout) as an analysis cell; returns the Cell."""
    s = analysis_settings(ctx)
    config = {"env": ctx.env, "obs": obs, "agents": agents, "shift": shift, "per_cell": s["per_cell"],
              "coarsen": s["coarsen"], "seed": ctx.profile.seed, "version": VERSION}

    def work(folder: Path, config: dict, ins: dict) -> list:
        from icwm_mj.collect import collect_probes

        lay = shifted_layout(config["env"], config["agents"], config["shift"])
        collect_probes(config["env"], folder, obs=config["obs"], n_agents=config["agents"],
                       per_cell=config["per_cell"], coarsen=config["coarsen"], seed=config["seed"], layout=lay,
                       progress=False)
        return []

    run_cached(ctx, "probes", config, {}, work, label=f"probes {ctx.env}/{obs}/{shift or 'default'}")
    return analysis_cell("probes", config, {})


def map_cell(ctx, model, probes, flag: bool):
    """Per-cell errors of ``model`` (a model cell) and of persistence and the linear fit on the
    probes (an analysis cell), cached; returns the Cell (its folder holds ``maps.npz``)."""
    s = analysis_settings(ctx)
    config = {"flag": bool(flag), "n_permutations": s["n_permutations"], "q": s["q"],
              "val_fraction": model.config["val_fraction"], "version": VERSION, **hidden_entries(model)}
    inputs = {"model": model.key, "probes": probes.key, "train": model.inputs["train"]}

    def work(folder: Path, config: dict, ins: dict) -> list:
        import torch

        from icwm_mj.collect import load_dataset
        from icwm_mj.data import observed_std
        from icwm_mj.evaluation.baselines import Ridge, persistence
        from icwm_mj.scenes.layout import Layout
        from icwm_mj.sweep import stages

        torch.set_num_threads(1)
        net = stages.load_cell_model(ins["model"])
        fit, _ = stages.split_train_val(stages.load_cell_dataset(ins["train"]).transitions(), config["val_fraction"])
        missing = missing_of(config)
        sigma = observed_std(fit.next_states, missing)
        ridge = Ridge().fit(fit)
        maps: dict[str, list[ed.ErrorMap]] = {}
        for k, path in enumerate(sorted(Path(ins["probes"]).glob("probe-pin*.arrow"))):
            ds = load_dataset(path)
            grid = ed.ProbeGrid.from_manifest(ds.manifest)
            lay = Layout.from_dict(ds.manifest["layout"])
            tr = ds.transitions()
            preds = {"model": net.predict_dataset(tr), "persistence": persistence(tr.states),
                     "linear": ridge.predict_dataset(tr)}
            for who, pred in preds.items():
                maps.setdefault(who, []).append(ed.error_map(pred, tr.next_states, sigma, ds.schema, grid, lay,
                                                             flag=config["flag"] and who == "model", q=config["q"],
                                                             n_permutations=config["n_permutations"], seed=k,
                                                             missing=missing, states=tr.states))
        ed.save_maps(folder / ed.MAPS_FILE, sigma, maps)
        return []

    run_cached(ctx, "error-map", config, inputs, work, label=f"maps {model.label} on "
                                                       f"{probes.config.get('shift') or 'default'}")
    return analysis_cell("error-map", config, inputs)


def maps_for(ctx, model, shift: str | None, flag: bool) -> dict[str, list[ed.ErrorMap]]:
    """The maps of ``model`` on the probes of layout ``shift`` (None: the default), computed once."""
    probes = probe_cell(ctx, model.tags["obs"], model.tags["agents"], shift)
    return load_maps(ctx.store.path(map_cell(ctx, model, probes, flag)))

