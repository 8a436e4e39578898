"""Causal discovery on collected datasets, its scores against the ground truth, and the σ study.

* :func:`discover_dataset` runs PCMCI+ or PC with the env's settings (``icwm_mj.settings``)
  on a dataset's discovery view (``icwm_mj.discovery.view``) and returns a :class:`Discovery`:
  the tigramite-style result over the view, and the world-model mask over the full model inputs
  (state + action names) x outputs (state names), derived inputs/outputs gated from their
  definitions.
* :func:`graph_scores` scores a discovery against the ground truth's ``typical`` adjacency on the
  discovery view (derived columns are never scored).
* :func:`sigma_study` is the paper's σ study (claim C3): σ x observation modes x {PC, PCMCI+} x
  seeds, one row of metrics per run, resumable (each finished run is a file).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from icwm_mj.collect.storage import Dataset
from icwm_mj.settings import DiscoverySettings, check_args, settings_for

from .mask import LaggedMask, lagged_mask
from .metrics import graph_metrics
from .pcmci import lagged_pc, pcmciplus
from .view import DiscoveryView, discovery_view, expand_mask, fold_thrust

__all__ = ["Discovery", "ALGORITHMS", "STUDY_SIGMAS", "METRICS", "discover_dataset", "discover_episodes",
           "derived_input_mask", "untestable_variables", "mask_scores", "graph_scores", "observation_noise",
           "sigma_study", "spearman_table"]

ALGORITHMS = ("pcmciplus", "pc")
STUDY_SIGMAS = (0.01, 0.25, 0.5, 0.75, 0.99)
METRICS = ("shd", "frobenius_binary", "frobenius", "spectral_binary", "spectral",
           "normalized_spectral_binary", "normalized_spectral", "auroc", "average_precision")


@dataclass(frozen=True)
class Discovery:
    """One discovery run.

    Attributes:
        result: tigramite-style dict (``graph``, ``p_matrix``, ``val_matrix``, ...) over
            ``view_names`` (columns constant in the data are left out of the run and listed in
            ``result['dropped']``).
        view_names: the discovery variables (view states then actions).
        view_mask: mask over the raw view's inputs (view states + actions, ``view.raw_names``)
            x view states, what graphs are scored on: thrust rows folded into forward and the
            heading (:func:`icwm_mj.discovery.view.fold_thrust`); a dropped (constant) variable
            has p = 1.
        mask: the world-model mask over the full inputs (state names + action names) x outputs
            (state names): ``mask.soft`` / ``mask.gate`` are what a model uses.
        seconds: wall time of the discovery call (and of the derived inputs' tests).
        algorithm: ``pcmciplus`` or ``pc``.
        settings: the discovery settings used.
        view: the discovery view.
        derived_mask: the evidence for the tested derived inputs (:func:`derived_input_mask`),
            over ``view.tested`` x view states.
        run_mask: the mask over every discovery variable (``view.names``, thrust columns among
            them) x view states, before folding; equal to ``view_mask`` in the raw view.
        untestable: view variables the data cannot test, as ``(role, name)`` pairs: ``input``
            when its value at the steps that have a successor never varies (two_door's blue
            door: it opens only in the step that ends the episode), ``output`` when its value at
            the steps that have a predecessor never varies (:func:`untestable_variables`).
    """

    result: dict
    view_names: tuple[str, ...]
    view_mask: LaggedMask
    mask: LaggedMask
    seconds: float
    algorithm: str
    settings: DiscoverySettings
    view: DiscoveryView
    derived_mask: LaggedMask | None = None
    run_mask: LaggedMask | None = None
    untestable: tuple[tuple[str, str], ...] = ()


def _run(algorithm: str, episodes: list[np.ndarray], names: list[str], s: DiscoverySettings) -> dict:
    if algorithm == "pcmciplus":
        return pcmciplus(episodes, tau_min=s.tau_min, tau_max=s.tau_max, pc_alpha=s.pc_alpha,
                         alpha_level=s.alpha_level, ci_test=s.ci_test, max_conds_dim=s.max_conds_dim,
                         max_conds_py=s.max_conds_py, max_conds_px=s.max_conds_px,
                         missing_flag=s.missing_flag, own_past=s.own_past,
                         px_own_past_when_determined=s.px_own_past_when_determined, var_names=names,
                         progress=False)
    if algorithm == "pc":
        res = lagged_pc(episodes, tau_min=s.tau_min, tau_max=s.tau_max, pc_alpha=s.pc_alpha,
                        ci_test=s.ci_test, max_conds_dim=s.max_conds_dim, missing_flag=s.missing_flag,
                        var_names=names, progress=False)
        res["alpha_level"] = s.alpha_level
        return res
    raise ValueError(f"algorithm: expected one of {ALGORITHMS}, got {algorithm!r}")


def discover_episodes(episodes: Sequence[np.ndarray], names: Sequence[str], view: DiscoveryView, *,
                      algorithm: str = "pcmciplus", settings: DiscoverySettings) -> Discovery:
    """:func:`discover_dataset` on per-episode arrays whose columns are ``names`` (the view's
    variables or, for a heading angle, its cos/sin pair; missing entries equal
    ``settings.missing_flag``)."""
    eps = [view.columns(e, names, settings.missing_flag) for e in episodes]
    if settings.noise and not settings.discretize:
        eps = observation_noise(eps, view, settings.noise, settings.noise_seed, settings.missing_flag)
        if view.thrust:      # the thrust an observer computes from the (noisy) heading it sees
            eps = [view.with_thrust(e, settings.missing_flag) for e in eps]
    untestable = untestable_variables(eps, view, settings.missing_flag)
    if settings.discretize:
        from .view import discretize
        eps = discretize(eps, view, cell=settings.cell, threshold_actions=settings.threshold_actions,
                         missing=settings.missing_flag)
    keep = _varying_columns(eps, settings.missing_flag)
    run_names = [view.names[k] for k in keep]
    t0 = time.perf_counter()
    res = _run(algorithm, [e[:, keep] for e in eps], run_names, settings)
    res["dropped"] = [n for n in view.names if n not in run_names]
    states = set(view.state_names)
    ins = list(run_names)
    outs = [n for n in run_names if n in states]
    sub = lagged_mask(res, inputs=ins, outputs=outs, alpha=settings.alpha_level, kappa=settings.kappa,
                      eps=settings.eps, lag=1)
    # back onto the whole view, p = 1 for dropped (constant) variables
    vin, vout = list(view.names), list(view.state_names)
    p = np.ones((len(vin), len(vout)))
    p[np.ix_([vin.index(n) for n in ins], [vout.index(n) for n in outs])] = sub.p_values
    run_mask = _mask(vin, vout, p, settings)
    view_mask = fold_thrust(run_mask, view)
    derived = derived_input_mask(episodes, names, view, view_mask, settings, view_episodes=eps)
    seconds = time.perf_counter() - t0
    return Discovery(result=res, view_names=tuple(view.names), view_mask=view_mask,
                     mask=expand_mask(view_mask, view, derived), seconds=seconds, algorithm=algorithm,
                     settings=settings, view=view, derived_mask=derived, run_mask=run_mask,
                     untestable=untestable)


def untestable_variables(episodes: Sequence[np.ndarray], view: DiscoveryView,
                         missing: float) -> tuple[tuple[str, str], ...]:
    """The raw view's variables the lag-1 data cannot test, as ``(role, name)``: ``("input", n)``
    when n's observed values at the steps with a successor (every row but an episode's last) are
    all equal, ``("output", s)`` when a view state's observed values at the steps with a
    predecessor (every row but the first) are. An entry of such a row / column is neither found
    nor missed by any test; :func:`mask_scores` leaves it out of the definite scores (``untestable``).
    ``episodes``: view columns (``view.names`` order)."""
    def constant(rows: list[np.ndarray]) -> bool:
        v = np.concatenate(rows) if rows else np.zeros(0)
        v = v[v != missing]
        return not v.size or v.min() == v.max()

    out = []
    for k, n in enumerate(view.names):
        if n in view.thrust:
            continue
        if constant([e[:-1, k] for e in episodes]):
            out.append(("input", n))
        if n in view.state_names and constant([e[1:, k] for e in episodes]):
            out.append(("output", n))
    return tuple(out)


def _varying_columns(episodes: Sequence[np.ndarray], missing: float) -> list[int]:
    """Indices of the columns whose observed values are not all equal (a constant one breaks a CI test)."""
    flat = np.concatenate(list(episodes), axis=0)
    keep = []
    for k in range(flat.shape[1]):
        v = flat[flat[:, k] != missing, k]
        if v.size and v.min() != v.max():
            keep.append(k)
    return keep


def derived_input_mask(episodes: Sequence[np.ndarray], names: Sequence[str], view: DiscoveryView,
                       view_mask: LaggedMask, settings: DiscoverySettings, *,
                       view_episodes: Sequence[np.ndarray] | None = None) -> LaggedMask:
    """Evidence for each tested derived input d (``view.tested``: goal offsets, lidar, relative
    separations) and each view output o: the CI test of ``d(t-1) _|_ o(t) | V(t-1)``, V every
    view variable (physical state and actions, d's sources among them), with the env's CI test
    (a rank-based partial correlation where discovery runs G² on a discretized view). d is open
    for o only if it tells o's next value something the whole physical state and action do not:
    the Markov property of the simulator, which never reads d. Conditioning on V rather than on
    o's discovered parents keeps a parent that discovery missed from leaking through d, and makes
    the evidence the same for PC and PCMCI+ on one dataset (measured, navigation n = 3 at
    σ = 0.99: conditioning on Pa(o) closed 4 / 0 of the 54 derived inputs for PCMCI+ / PC, on V
    7 / 7).

    The conditions are the view's columns as discovery saw them (``view_episodes``, with its
    observation noise; default: recomputed without noise), and d is rebuilt from those same
    columns by its definition (:class:`icwm_mj.models.derived.DerivedOutputs`: ``|x0 - x1|``, the
    offset shifted with its position, the lidar at the noisy positions). Taken as recorded, d
    would carry the noiseless positions and so predict every position's next value beyond its
    noisy past (measured: give_way σ = 0.99, ``rel.dx -> agent0.x`` at p = 0). A d that is
    constant gets p = 1. Returns a mask over ``view.tested`` x ``view_mask.outputs``.
    """
    from icwm_mj.models.derived import DerivedOutputs

    from .ci_tests import make_ci_test
    from .data import LaggedSamples

    tested = list(view.tested)
    outs = list(view_mask.outputs)
    p = np.ones((len(tested), len(outs)))
    if not tested:
        return _mask(tested, outs, p, settings)
    miss = settings.missing_flag
    pos = {n: k for k, n in enumerate(names)}
    if view_episodes is None or settings.discretize:
        view_episodes = [view.columns(e, names, miss) for e in episodes]
    rebuild = DerivedOutputs(tuple(view.all_state))
    state_cols = [pos[n] for n in view.all_state]
    phys = [(c, view.names.index(n)) for c, n in enumerate(rebuild.physical_names) if n in view.names]
    eps = []
    for v, e in zip(view_episodes, episodes):
        v, raw = np.asarray(v, float), np.asarray(e, float)[:, state_cols]
        now = raw[:, rebuild.physical].copy()
        for c, j in phys:
            now[:, c] = np.where(v[:, j] == miss, now[:, c], v[:, j])
        full = rebuild.complete(raw, now)
        eps.append(np.concatenate([v, full[:, [view.all_state.index(d) for d in tested]]], axis=1))
    cols = list(view.names) + tested
    keep = _varying_columns(eps, miss)
    kept = [cols[k] for k in keep]
    samples = LaggedSamples([e[:, keep] for e in eps], 1, miss, kept)
    test = make_ci_test("robust_parcorr" if settings.ci_test == "gsquared" else settings.ci_test, samples)
    ix = {n: k for k, n in enumerate(kept)}
    jobs, where = [], []
    for a, d in enumerate(tested):
        if d not in ix:
            continue
        sources = view.sources(d)          # first among the conditions, then the rest of the view
        z = [samples.node(ix[q], 1) for q in (*sources, *(q for q in view.names if q not in sources)) if q in ix]
        for b, o in enumerate(outs):
            if o not in ix:
                continue
            jobs.append((samples.node(ix[d], 1), samples.node(ix[o], 0), z))
            where.append((a, b))
    for (a, b), (_val, pv) in zip(where, test.run_many(jobs)):
        p[a, b] = min(1.0, max(0.0, float(pv)))
    return _mask(tested, outs, p, settings)


NOISY_TAGS = ("position", "velocity", "heading", "controller")


def observation_noise(episodes: Sequence[np.ndarray], view: DiscoveryView, level: float, seed: int,
                      missing: float) -> list[np.ndarray]:
    """Copies of view-column ``episodes`` with N(0, (level · sd)²) added to every continuous
    state column (tags :data:`NOISY_TAGS`; sd over its observed entries), ``missing`` entries
    kept. Door states and actions stay exact."""
    rng = np.random.default_rng(seed)
    cols = [k for k, n in enumerate(view.names) if n in view.state_names and view.tags.get(n) in NOISY_TAGS]
    flat = np.concatenate(list(episodes), axis=0)
    sd = np.array([flat[flat[:, k] != missing, k].std() if (flat[:, k] != missing).any() else 0.0 for k in cols])
    out = []
    for e in episodes:
        e = np.array(e, dtype=np.float64)
        block = e[:, cols]
        e[:, cols] = np.where(block != missing, block + rng.standard_normal(block.shape) * sd * level, block)
        out.append(e)
    return out


def _mask(inputs: Sequence[str], outputs: Sequence[str], p: np.ndarray, s: DiscoverySettings) -> LaggedMask:
    return LaggedMask.from_p_values(inputs, outputs, p, s.alpha_level, s.kappa, s.eps, lag=1)


def discover_dataset(dataset: Dataset, algorithm: str = "pcmciplus",
                     settings: DiscoverySettings | None = None) -> Discovery:
    """Run ``algorithm`` (``pcmciplus`` or ``pc``) on ``dataset``'s discovery view with the env's
    discovery settings (or ``settings``). Each episode keeps its terminal frame (its action
    columns missing), so transitions into terminal states are seen."""
    env = dataset.manifest.get("env")
    if settings is None:
        if env is None:
            raise ValueError("dataset.manifest: no 'env' field; pass settings explicitly")
        settings = settings_for(env).discovery
    view = discovery_view(dataset.schema, dataset.action_schema, heading=settings.heading, thrust=settings.thrust)
    episodes, names = dataset.pcmci_episodes(terminal=True, missing=settings.missing_flag)
    return discover_episodes(episodes, names, view, algorithm=algorithm, settings=settings)


def graph_scores(discovery: Discovery, truth: Any, *, matrix: str = "typical", **setting: Any) -> dict[str, float]:
    """:func:`mask_scores` of ``discovery``'s view mask (the raw discovery view is what graphs are
    scored on), its untestable variables left out of the definite scores; ``setting`` (env=,
    obs=, n_agents=) is checked against the truth's."""
    return mask_scores(discovery.view_mask, truth, matrix=matrix, untestable=discovery.untestable, **setting)


def check_setting(truth: Any, **setting: Any) -> None:
    """Refuse to score against a truth measured for another env / observation mode / agent count:
    their variable names can coincide (give_way and 2-agent navigation share agent0.x ... agent1.vy)."""
    meta = getattr(truth, "meta", None) or {}
    bad = [f"{k}: the mask's is {v!r}, the truth's {meta[k]!r}" for k, v in setting.items()
           if v is not None and k in meta and meta[k] != v]
    if bad:
        raise ValueError("truth: measured for another setting (" + "; ".join(bad) + ")")


def mask_scores(m: LaggedMask, truth: Any, *, matrix: str = "typical",
                untestable: Sequence[Sequence[str]] = (), **setting: Any) -> dict[str, float]:
    """SHD, spectral and Frobenius distances (binary and soft), normalized spectral distance,
    AUROC and AP of the mask ``m`` (over the discovery view) against ``truth``'s ``matrix``
    (default ``typical``); plus ``true_edges`` and ``found_edges``, and (for a
    :class:`~icwm_mj.discovery.truth.CausalGraph` truth) ``shd_definite``, ``auroc_definite``,
    ``average_precision_definite``: the same scores without the ``atypical_entries`` (edges that
    act in some, but under half, of the states; ``normalized_spectral_definite`` takes the truth's
    value at those entries); ``shd_acting``, ``auroc_acting``, ``average_precision_acting`` (for a
    truth of version >= 6): the definite scores with the truth's ``sub_resolution`` entries left out
    too (``subresolution_entries``: mechanisms that act in at least half of the states but never
    by the resolution, e.g. two_door's ``turn -> yaw``, so that an absent edge is scored only where
    the input (almost) never acts) and, for ``matrix="typical"``, ``*_possible``: the same against the
    ``possible`` graph; ``*_stratified``: against the free-motion edges, with the edges typical only
    under contact or at a wall or joint limit left out). ``untestable``: ``(role, name)`` pairs
    (:func:`untestable_variables`) whose rows (``input``) / columns (``output``) the data cannot
    test: left out of the definite scores too, counted in ``untestable_entries`` (and the truth's
    edges among them in ``untestable_edges``)."""
    check_setting(truth, **setting)      # env=, obs=, n_agents= of the data the mask came from
    true = truth.sub(matrix, m.inputs, m.outputs) if hasattr(truth, "sub") else np.asarray(truth)
    out = graph_metrics(m, true)
    out["true_edges"] = float(np.asarray(true, bool).sum())
    out["found_edges"] = float(m.binary.sum())
    if hasattr(truth, "sub"):
        # "definite" scores leave out the entries that act in some but under half of the states
        # (contacts, walls, door toggles): neither a found nor a missed edge there is an error
        frac = truth.sub("fractions", m.inputs, m.outputs)
        keep = ~((frac > 0) & ~np.asarray(true, bool))
        out["atypical_entries"] = float((~keep).sum())
        blind = np.zeros_like(keep)
        for role, name in untestable:
            if role == "input" and name in m.inputs:
                blind[m.inputs.index(name)] = True
            elif role == "output" and name in m.outputs:
                blind[:, m.outputs.index(name)] = True
            elif role not in ("input", "output"):
                raise ValueError(f"untestable: role must be 'input' or 'output', got {role!r}")
        out["untestable_entries"] = float(blind.sum())
        out["untestable_edges"] = float((blind & np.asarray(true, bool)).sum())
        keep &= ~blind
        definite = _entry_scores(true, m, keep)
        out["shd_definite"] = definite[0]
        # the spectral metric needs the whole matrix: the left-out entries take the truth's value
        # (typical = no edge there), so whatever the mask says there is no error
        left = ~keep
        neutral = graph_metrics(np.where(left, np.asarray(true, float), m.soft), true,
                                inputs=m.inputs, outputs=m.outputs)
        out["normalized_spectral_definite"] = neutral["normalized_spectral"]
        if getattr(truth, "counts_free", None) is not None:
            # stratified by regime: free motion's edges are required, those typical only where something
            # touches (walls, contacts, joint limits) are optional (the truth's value is used there)
            req = np.asarray(truth.sub("free_typical", m.inputs, m.outputs), bool)
            opt = np.asarray(truth.sub("contact_only", m.inputs, m.outputs), bool)
            sm = graph_metrics(np.where(opt, req.astype(float), m.soft), req, inputs=m.inputs, outputs=m.outputs)
            out.update(normalized_spectral_stratified=sm["normalized_spectral"],
                       shd_stratified=float((req != m.binary)[~opt].sum()), contact_only_entries=float(opt.sum()))
        if matrix == "typical":          # the three readings of the truth side by side
            poss = truth.sub("possible", m.inputs, m.outputs)
            pm = graph_metrics(m, poss)
            out.update(normalized_spectral_possible=pm["normalized_spectral"], shd_possible=pm["shd"],
                       auroc_possible=pm["auroc"], true_edges_possible=float(np.asarray(poss, bool).sum()))
        out["auroc_definite"], out["average_precision_definite"] = definite[1:]
        if getattr(truth, "counts_any", None) is not None:
            # "acting": a mechanism under the resolution acts (the simulator shows it) without being
            # required, so finding it is no error either (two_door's turn -> yaw: the torque turns the
            # heading within the step in every state, by 0.3-0.45 sd of its one-step change)
            weak = np.asarray(truth.sub("sub_resolution", m.inputs, m.outputs), bool) & keep
            out["subresolution_entries"] = float(weak.sum())
            acting = _entry_scores(true, m, keep & ~weak)
            out["shd_acting"], out["auroc_acting"], out["average_precision_acting"] = acting
    return out


def _entry_scores(true: Any, m: LaggedMask, where: np.ndarray) -> tuple[float, float, float]:
    """SHD, AUROC and average precision of ``m`` against ``true`` on the entries ``where`` only."""
    from .metrics import auroc, average_precision

    t, b, sft = np.asarray(true, bool)[where], m.binary[where], m.soft[where]
    return (float((t != b).sum()), auroc(sft[None, :], t[None, :].astype(float)),
            average_precision(sft[None, :], t[None, :].astype(float)))


# ---------------------------------------------------------------------- the σ study
def _row_path(out: Path, obs: str, sigma: float, seed: int, algorithm: str) -> Path:
    return out / "runs" / f"{obs}-sigma{sigma:.2f}-seed{seed}-{algorithm}.json"


def sigma_study(env: str, profile: str = "smoke", *, out: str | Path | None = None,
                data_root: str | Path | None = None, obs_modes: Sequence[str] | None = None,
                sigmas: Sequence[float] = STUDY_SIGMAS, seeds: Sequence[int] = (0, 1, 2, 3, 4),
                algorithms: Sequence[str] = ALGORITHMS, n_agents: int | None = None,
                settings: DiscoverySettings | None = None, progress: bool = True,
                keep_data: bool = True) -> list[dict[str, Any]]:
    """The σ study of ``env``: for each observation mode, σ and seed, collect D_σ at the
    ``profile``'s cardinality (``icwm_mj.collect.datasets``), run each algorithm, score it on
    the discovery view against the ground truth of that observation mode. Returns one row per
    run (env, obs, sigma, seed, algorithm, seconds, transitions and the :func:`graph_scores`).

    Rows are written to ``out/runs/*.json`` as they finish and reused on a rerun (resume) when
    they were made with the same settings and ground-truth version; datasets go to ``data_root``
    (default ``data/discovery/ENV/PROFILE``).
    """
    from tqdm.auto import tqdm

    from icwm_mj.collect.datasets import PROFILES, CollectSpec, collect, collect_to
    from icwm_mj.discovery.truth import VERSION, ground_truth_graph
    from icwm_mj.experts import load_expert

    prof = PROFILES[profile]
    record = check_args(env, n_agents=n_agents)
    n = n_agents if n_agents is not None else record.default_agents
    modes = tuple(obs_modes) if obs_modes is not None else record.obs_modes
    out = Path(out) if out is not None else None
    root = Path(data_root) if data_root is not None else Path("data/discovery") / env / profile
    s = settings if settings is not None else record.discovery
    made_with = json.loads(json.dumps({"settings": dataclasses.asdict(s), "truth_version": VERSION}))

    def stored(path: Path) -> dict[str, Any] | None:
        row = json.loads(path.read_text()) if path.exists() else None
        return row if row is not None and all(row.get(k) == v for k, v in made_with.items()) else None

    rows: list[dict[str, Any]] = []
    # seeds outermost: an interrupted study still covers every σ and observation mode
    cells = [(o, sg, sd) for sd in seeds for o in modes for sg in sigmas]
    bar = tqdm(total=len(cells) * len(algorithms), desc=f"sigma study {env}/{profile}", disable=not progress)
    truths, experts = {}, {}
    for obs, sigma, seed in cells:
        paths = {a: _row_path(out, obs, sigma, seed, a) for a in algorithms} if out is not None else {}
        done = {a: stored(paths[a]) for a in paths}
        todo = [a for a in algorithms if done.get(a) is None]
        for a in algorithms:
            if a not in todo:
                rows.append(done[a])
                bar.update()
        if not todo:
            continue
        if obs not in truths:
            experts[obs] = load_expert(env, n_agents=n_agents, obs=obs)
            truths[obs] = ground_truth_graph(env, obs=obs, n_agents=n_agents, expert=experts[obs], progress=progress)
        count = prof.train_transitions(env, n, obs)
        spec = CollectSpec(env, "train", obs, n_agents, sigma, transitions=count, seed=seed, batch=prof.batch)
        if keep_data:
            ds = collect_to(root / obs / f"seed{seed}" / f"{spec.stem}.arrow", spec, experts[obs], progress=False)
        else:
            ds = collect(spec, experts[obs], progress=False)
        for a in todo:
            d = discover_dataset(ds, a, s)
            row = {"env": env, "n_agents": n, "obs": obs, "sigma": float(sigma), "seed": int(seed),
                   "algorithm": a, "profile": profile, "transitions": int(ds.n_transitions),
                   "episodes": int(ds.n_episodes), "expert": ds.manifest.get("expert_id"),
                   "seconds": d.seconds, "dropped": d.result["dropped"],
                   "untestable": [f"{role}:{name}" for role, name in d.untestable],
                   **made_with, **graph_scores(d, truths[obs], env=env, obs=obs, n_agents=n)}
            if out is not None:
                from icwm_mj.io import atomic_write_text
                atomic_write_text(paths[a], json.dumps(row, indent=1, default=float))
            rows.append(row)
            bar.update()
    bar.close()
    return rows


def _exact_spearman_p(x: np.ndarray, y: np.ndarray, rho: float) -> float:
    """Two-sided p of Spearman's rho over every pairing of x with y (n <= 8: at most 40,320)."""
    from itertools import permutations

    from scipy.stats import rankdata

    rx, ry = rankdata(x), rankdata(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    perms = np.array(list(permutations(range(len(ry)))))
    null = (ry[perms] @ rx) / (np.linalg.norm(rx) * np.linalg.norm(ry))
    return float(np.mean(np.abs(null) >= abs(rho) - 1e-12))


def spearman_table(rows: Sequence[dict[str, Any]], metrics: Sequence[str] = METRICS) -> list[dict[str, Any]]:
    """Spearman(σ, metric) with its two-sided p-value per env x obs x algorithm x metric, over
    every run (all seeds); the p-value is exact (all pairings) for up to 8 runs."""
    from scipy.stats import spearmanr

    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["env"], r["obs"], r["algorithm"]), []).append(r)
    out = []
    for (env, obs, alg), rs in sorted(groups.items()):
        sig = np.array([r["sigma"] for r in rs])
        for m in metrics:
            v = np.array([r[m] for r in rs], dtype=float)
            ok = np.isfinite(v)
            if ok.sum() < 3 or np.unique(sig[ok]).size < 2 or np.unique(v[ok]).size < 2:
                rho, p = float("nan"), float("nan")
            else:
                res = spearmanr(sig[ok], v[ok])
                rho, p = float(res.statistic), float(res.pvalue)
                if ok.sum() <= 8:   # few runs: the t approximation is off (p -> 0 at |rho| = 1); exact
                    p = _exact_spearman_p(sig[ok], v[ok], rho)
            out.append({"env": env, "obs": obs, "algorithm": alg, "metric": m, "rho": rho, "p": p,
                        "n": int(ok.sum()), "n_sigma": int(np.unique(sig[ok]).size)})
    return out
