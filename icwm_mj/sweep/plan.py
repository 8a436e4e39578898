"""From a :class:`SweepProfile` to the list of cells of one env's sweep, and their time estimates.

For every (agents, obs): the ground-truth graph and the three evaluation sets; for every sample
regime, replicate and σ: the training dataset, its persistence/linear baselines, one discovery
cell per algorithm and its ``score`` cell (the graph metrics against the ground truth), and for
every model kind trained at that σ one K-member ensemble and its evaluation. FOCUS and BC-WM
(``sigma0_models``) train at σ = 0 only.

The truth and dataset cells key on the pinned expert's id; the ground truth is an input of the
score cells only, so discovery, model and evaluate keys do not depend on it.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from icwm_mj.collect.datasets import EVAL_SIGMA
from icwm_mj.collect.mixture import TARGETED
from icwm_mj.sweep.cells import Cell, CellStore
from icwm_mj.sweep.profile import MODEL_VARIANTS, SweepProfile
from icwm_mj.sweep.stages import STAGE_ORDER

MASKED_BINARY = ("focus", "bcwm")


@dataclass
class Plan:
    """The cells of a sweep in dependency order (inputs before the cells that use them)."""

    profile: SweepProfile
    cells: list[Cell] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._by_key: dict[str, Cell] = {c.key: c for c in self.cells}

    def add(self, cell: Cell) -> str:
        if cell.key not in self._by_key:
            self.cells.append(cell)
            self._by_key[cell.key] = cell
        return cell.key

    def __getitem__(self, key: str) -> Cell:
        return self._by_key[key]

    def __contains__(self, key: str) -> bool:
        return key in self._by_key

    def select(self, stage: str | None = None, **tags: Any) -> list[Cell]:
        """Cells of ``stage`` whose tags match every ``tags`` item (e.g. ``obs="full", sigma=0.5``)."""
        return [c for c in self.cells if (stage is None or c.stage == stage)
                and all(c.tags.get(k) == v for k, v in tags.items())]

    def counts(self) -> dict[str, int]:
        c = Counter(cell.stage for cell in self.cells)
        return {s: c[s] for s in STAGE_ORDER if c[s]}


def _expert_id(env: str, agents: int, obs: str, cache: dict) -> str:
    key = (env, agents, obs)
    if key not in cache:
        from icwm_mj.experts import load_expert

        cache[key] = load_expert(env, n_agents=agents, obs=obs).id
    return cache[key]


def _spec_dict(**kw: Any) -> dict[str, Any]:
    from icwm_mj.collect import CollectSpec

    return CollectSpec(**kw).to_dict()     # ζ fields only when not uniform: the keys of uniform data stay


def discovery_key(env: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """What a discovery cell's key holds beyond the profile's overrides: the env defaults that
    changed its masks since its first keys, so a cell made before is not reused after.
    ``{"view": "physical"}`` where the env's discovery runs on the physical view (thrust columns:
    an agent with a heading and a ``forward`` action, under the profile's settings), and
    ``{"px_own_past_when_determined": ε}`` where PCMCI+ keeps only X's own past when its parents
    determine it (off in every env unless a profile turns it on); ``{}`` otherwise, so the keys
    of every other cell stay as they were."""
    from icwm_mj.settings import settings_for
    from icwm_mj.sweep.stages import discovery_settings

    s = discovery_settings(env, overrides)
    cls = settings_for(env).sim_class()
    headed = bool(cls.physics().heading) and "forward" in cls.action_labels
    key: dict[str, Any] = {"view": "physical"} if headed and s.thrust else {}
    if s.px_own_past_when_determined is not None:
        key["px_own_past_when_determined"] = s.px_own_past_when_determined
    return key


def model_kinds_at(profile: SweepProfile, sigma: float) -> list[str]:
    kinds = list(profile.models) if sigma in profile.sigmas else []
    if sigma == 0.0:
        kinds += [k for k in profile.sigma0_models if k not in kinds]
    return kinds


def read_expert_pins(path: Path) -> dict[tuple[str, int, str], str]:
    """``OUT/ENV/PROFILE/experts.json`` (``"env|agents|obs": expert id``, written by a sweep's first
    run) as :func:`build_plan`'s ``experts``; empty when there is no file."""
    if not Path(path).exists():
        return {}
    pins = json.loads(Path(path).read_text())
    return {(k.split("|")[0], int(k.split("|")[1]), k.split("|")[2]): v for k, v in pins.items()}


def build_plan(profile: SweepProfile, experts: dict | None = None) -> Plan:
    """All cells of ``profile``'s sweep.

    ``experts`` maps (env, agents, obs) to the expert id to collect with; missing entries are filled
    in (in place) with the setting's current default expert, so a caller can pin them across runs.
    """
    from icwm_mj.collect import PROFILES
    from icwm_mj.models import ModelConfig, TrainConfig

    p = profile
    env = p.env
    plan = Plan(p)
    experts = {} if experts is None else experts
    sigmas = sorted(set(p.sigmas) | ({0.0} if p.sigma0_models else set()))
    shared = {}
    for agents in p.agents:
        for obs in p.obs:
            base = {"env": env, "obs": obs, "agents": agents}
            expert = _expert_id(env, agents, obs, experts)
            truth = plan.add(Cell("truth", {"env": env, "obs": obs, "n_agents": agents, "n_worlds": p.truth_worlds,
                                            "version": 5,
                                            "n_states": p.truth_states, "seed": p.seed, "expert_id": expert,
                                            "_units": p.truth_states},
                                  label=f"truth {env}/{obs}/n{agents}", tags=dict(base)))
            evals = {}
            shared[(agents, obs)] = (base, expert, truth, evals)
            for kind in p.eval_sets:
                spec = _spec_dict(env=env, kind=kind, obs=obs, n_agents=agents, sigma=EVAL_SIGMA[kind],
                                  episodes=p.eval_episodes, max_steps=p.eval_max_steps or None, seed=p.seed,
                                  batch=min(p.eval_batch, p.eval_episodes))
                units = p.eval_episodes * (p.eval_max_steps or 500)
                evals[kind] = plan.add(Cell("dataset", {"spec": spec, "expert_id": expert, "_units": units},
                                            label=f"eval {kind} {env}/{obs}/n{agents}",
                                            tags={**base, "kind": kind, "sigma": EVAL_SIGMA[kind]}))
    for regime in p.regimes:            # regime outermost: a partial sweep has whole regimes
        for agents in p.agents:
            for obs in p.obs:
                base, expert, truth, evals = shared[(agents, obs)]
                n = regime.transitions or PROFILES[regime.collect_profile].train_transitions(env, agents, obs)
                for rep in p.replicate_ids:
                    for sigma in sigmas:
                        tags = {**base, "regime": regime.name, "replicate": rep, "sigma": sigma,
                                "transitions": n}
                        spec = _spec_dict(env=env, kind="train", obs=obs, n_agents=agents, sigma=sigma,
                                          transitions=n, seed=p.seed + rep, batch=p.batch,
                                          intervention=regime.intervention,
                                          intervention_steps=regime.intervention_steps,
                                          intervention_rounds=regime.intervention_rounds,
                                          intervention_candidates=regime.intervention_candidates,
                                          intervention_members=regime.intervention_members,
                                          intervention_epochs=regime.intervention_epochs)
                        data = plan.add(Cell("dataset", {"spec": spec, "expert_id": expert, "_units": n},
                                             label=f"data {env}/{obs}/n{agents}/{regime.name}/r{rep}/σ={sigma}",
                                             tags={**tags, "kind": "train"}))
                        bcfg = {"version": 2, "_units": n, **({"loss": "observed entries"} if obs == "partial" else {})}
                        plan.add(Cell("baseline", bcfg, {"train": data, **evals},
                                      label=f"baselines {env}/{obs}/{regime.name}/r{rep}/σ={sigma}", tags=tags))
                        masks = {}
                        view_key = discovery_key(env, p.discovery)
                        n_disc = min(n, p.discovery_max_transitions) if p.discovery_max_transitions else n
                        for alg in p.algorithms:
                            masks[alg] = plan.add(Cell(
                                "discovery", {"algorithm": alg, "settings": dict(p.discovery), "version": 2,
                                              "max_transitions": p.discovery_max_transitions, "_units": n_disc,
                                              **view_key},
                                {"data": data},
                                label=f"{alg} {env}/{obs}/{regime.name}/r{rep}/σ={sigma}",
                                tags={**tags, "algorithm": alg}))
                            plan.add(Cell("score", {"matrix": "typical", "version": 2, "_units": 1},
                                          {"discovery": masks[alg], "truth": truth},
                                          label=f"score {alg} {env}/{obs}/{regime.name}/r{rep}/σ={sigma}",
                                          tags={**tags, "algorithm": alg}))
                        for kind in model_kinds_at(p, sigma):
                            base_kind, fixed = MODEL_VARIANTS.get(kind, (kind, {}))
                            mcfg = {"n_agents": agents, **p.model_config, **p.model_config_by_model.get(kind, {}),
                                    **fixed}
                            epochs = p.epochs_by_model.get(kind, p.epochs)
                            tcfg = dataclasses.asdict(TrainConfig(
                                epochs=epochs, lr=p.lr, batch_size=p.batch_size, patience=p.patience or None,
                                seed=p.seed, ensemble_size=p.seeds, n_threads=1, device="cpu", progress=False))
                            inputs = {"train": data}
                            mask_kind = None
                            if kind != "awm":
                                inputs["mask"] = masks[p.model_mask]
                                mask_kind = "binary" if kind in MASKED_BINARY else "soft"
                            mtags = {**tags, "model": kind, "mask": p.model_mask if mask_kind else "none"}
                            cfg = {"kind": base_kind, "model_config": dataclasses.asdict(ModelConfig(**mcfg)),
                                   "train_config": tcfg, "mask_kind": mask_kind, "val_fraction": p.val_fraction,
                                   "_units": n * epochs * p.seeds}
                            if obs == "partial":    # hidden values: the loss skips MISSING targets
                                cfg["loss"] = "observed entries"     # (models.targets.observed_targets)
                            model = plan.add(Cell("model", cfg, inputs,
                                                  label=f"{kind} x{p.seeds} {env}/{obs}/{regime.name}/r{rep}/σ={sigma}",
                                                  tags=mtags))
                            plan.add(Cell("evaluate", {"version": 2, "_units": len(evals)}, {"model": model, **evals},
                                          label=f"eval {kind} {env}/{obs}/{regime.name}/r{rep}/σ={sigma}",
                                          tags=mtags))
    return plan


# ---------------------------------------------------------------------- cost estimates
DEFAULT_RATES = {   # seconds per unit, used until a run has measured its own (2-core machine, niced)
    # dataset: seconds per transition at batch 64 (measured: give_way 0.44 ms, navigation MAPPO 0.93 ms,
    # two_door scripted 0.34 ms)
    "dataset": {"give_way": 4.4e-4, "navigation": 9.5e-4, "two_door": 3.5e-4}, "truth": 2e-3, "discovery": 2e-4,
    "score": 0.5, "baseline": 3e-6, "evaluate": 1.0,
    # model: seconds per (training row x epoch x member), K = 5 batched, batch 128, measured on give_way 30k
    "model": {"awm": 8e-6, "focus": 8e-6, "bcwm": 8e-6, "icwm": 8e-6, "ricwm": 1.2e-5, "cvae": 1.2e-5,
              "icwm_matrix": 3e-5, "ricwm_matrix": 4e-5},
}
TARGETED_DATASET_RATES = {"disagreement": 6.3e-4, "cloud": 6.0e-3}
"""Seconds per transition of a targeted-ζ training set (surrogate refits and candidate scoring
included): medians of give_way's 15 datasets each at 30,030 transitions, M = 16, the `active`
preset's rounds, 2 contended cores (uniform ζ measured 1.7e-4 beside them)."""


def rate_key(cell: Cell) -> str:
    if cell.stage == "model":
        return f"model:{cell.tags.get('model', cell.config['kind'])}"
    if cell.stage == "discovery":
        return f"discovery:{cell.config['algorithm']}:{cell.tags.get('env')}"
    if cell.stage == "dataset":
        zeta = _targeted(cell)
        return f"dataset:{cell.tags.get('env')}:{cell.tags.get('kind')}" + (f":{zeta}" if zeta else "")
    return cell.stage


def rate_keys(cell: Cell) -> tuple[str, ...]:
    """The keys a cell's measured rate is pooled under, most specific first: its :func:`rate_key`
    within its own agents and observation (``@env/agents/obs``, any regime), within its agents
    (``@env/agents``), then over everything measured.

    :func:`estimate` takes the first that has been measured: a row costs differently with the agents'
    count (the state's width, and early stopping, which ends a big dataset's fits in fewer epochs),
    so navigation's 2-agent models cost 2-3x less per unit than the 3- and 4-agent ones."""
    key, t = rate_key(cell), cell.tags
    if all(k in t for k in ("env", "agents", "obs")):
        return f"{key}@{t['env']}/{t['agents']}/{t['obs']}", f"{key}@{t['env']}/{t['agents']}", key
    return (key,)


def _targeted(cell: Cell) -> str | None:
    """The targeted ζ kind a dataset cell collects with (None: another stage, or uniform, held or
    OU ζ, which cost alike)."""
    zeta = cell.config.get("spec", {}).get("intervention") if cell.stage == "dataset" else None
    return zeta if zeta in TARGETED else None


def measured_rates(roots: Iterable[Path]) -> dict[str, float]:
    """Seconds per unit by each of :func:`rate_keys`, from every ``done.json`` under each root's ``cells/``,
    or from a root's ``rates.json`` (what a sweep's outputs folder keeps, e.g. ``results/give_way``).

    Raises ValueError naming a root that has neither, so a mistyped ``--rates-from`` is not ignored.
    """
    sums: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for root in roots:
        root = Path(root)
        if (root / "rates.json").is_file() and not (root / "cells").is_dir():
            for k, v in json.loads((root / "rates.json").read_text())["rates"].items():
                s = sums[k]
                s[0] += float(v["seconds"])
                s[1] += float(v["units"])
            continue
        if not (root / "cells").is_dir():
            raise ValueError(f"--rates-from {root}: neither a cell store (no cells/) nor a sweep's outputs "
                             "(no rates.json)")
        for done in root.glob("cells/*/*/done.json"):
            try:
                rec = json.loads(done.read_text())
                cfg = json.loads((done.parent / "config.json").read_text())
            except (OSError, json.JSONDecodeError):
                continue
            _add(sums, Cell(cfg["stage"], cfg["config"], cfg["inputs"], tags=cfg.get("tags", {})), rec)
    return {k: v[0] / v[1] for k, v in sums.items() if v[1] > 0}


def _add(sums: dict[str, list[float]], cell: Cell, rec: dict) -> None:
    units = cell.config.get("_units")
    if units:
        for key in rate_keys(cell):
            s = sums[key]
            s[0] += float(rec.get("seconds", 0.0))
            s[1] += float(units)


def write_rates(plan: Plan, store: CellStore, out_dir: Path) -> Path:
    """``out_dir/rates.json``: the measured seconds and units per :func:`rate_keys` of ``plan``'s
    finished cells, so a committed results folder can feed another machine's ``--rates-from``."""
    from icwm_mj.io import atomic_write_text

    sums: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for c in plan.cells:
        rec = store.done_record(c)
        if rec is not None:
            _add(sums, c, rec)
    body = {"rates": {k: {"seconds": round(v[0], 3), "units": v[1], "seconds_per_unit": v[0] / v[1]}
                      for k, v in sorted(sums.items()) if v[1] > 0}}
    return atomic_write_text(Path(out_dir) / "rates.json", json.dumps(body, indent=1))


def is_measured(cell: Cell, rates: dict[str, float]) -> bool:
    """Whether :func:`estimate` prices ``cell`` at a measured rate (else a default one)."""
    return any(k in rates for k in rate_keys(cell))


def estimate(cell: Cell, rates: dict[str, float]) -> float:
    """Core-seconds ``cell`` should take: its units at the most specific measured rate
    (:func:`rate_keys`), else at :data:`DEFAULT_RATES`."""
    units = float(cell.config.get("_units") or 1)
    for k in rate_keys(cell):
        if k in rates:
            return rates[k] * units
    base, zeta = DEFAULT_RATES[cell.stage], _targeted(cell)
    if zeta:
        base = TARGETED_DATASET_RATES[zeta]
    elif isinstance(base, dict):
        base = base.get(cell.tags.get("model", cell.config["kind"]) if cell.stage == "model" else cell.tags.get("env"),
                        1e-3)
    return base * units


def stage_costs(cells: Iterable[Cell], rates: dict[str, float]) -> dict[str, dict[str, Any]]:
    """Per stage of ``cells`` (in :data:`STAGE_ORDER`): how many, their estimated core-seconds, and
    whether a measured rate priced them (else :data:`DEFAULT_RATES`)."""
    out: dict[str, dict[str, Any]] = {}
    for c in cells:
        s = out.setdefault(c.stage, {"cells": 0, "core_seconds": 0.0, "measured": True})
        s["cells"] += 1
        s["core_seconds"] += estimate(c, rates)
        s["measured"] &= is_measured(c, rates)
    return {st: out[st] for st in STAGE_ORDER if st in out}


def describe(plan: Plan, store: CellStore, rates: dict[str, float], workers: int) -> tuple[str, dict]:
    """The dry-run text: per stage total / done / failed / pending cells and the estimated seconds left."""
    rows, left_total = [], 0.0
    info: dict[str, Any] = {"stages": {}}
    for stage in STAGE_ORDER:
        cells = [c for c in plan.cells if c.stage == stage]
        if not cells:
            continue
        st = Counter(store.status(c) for c in cells)
        left = sum(estimate(c, rates) for c in cells if st and store.status(c) != "done")
        left_total += left
        measured = any(is_measured(c, rates) for c in cells)
        rows.append(f"  {stage:10s} {len(cells):5d} cells  done {st['done']:5d}  failed {st['failed']:4d}  "
                    f"pending {st['pending']:5d}  est. left {left / 60:8.1f} core-min"
                    f" ({'measured' if measured else 'default'} rate)")
        info["stages"][stage] = {"cells": len(cells), **st, "core_seconds_left": left}
    wall = left_total / max(1, workers)
    info.update(core_seconds_left=left_total, wall_seconds_left=wall, workers=workers)
    text = "\n".join(rows + [f"  total: {left_total / 60:.1f} core-minutes left; ~{wall / 60:.1f} min wall "
                             f"with {workers} worker(s) (perfect packing; the critical path may be longer)"])
    return text, info
