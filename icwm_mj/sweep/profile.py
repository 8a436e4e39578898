"""The experiment grid as data: one TOML file per env (``experiments/profiles/ENV.toml``).

A profile file holds the paper's grid at its top level and named presets under ``[profiles.NAME]``
(``smoke``, ``paper``, ``paper-high``) whose keys override the top-level ones (tables merge key by
key). :func:`load_profile` resolves one preset into a frozen :class:`SweepProfile`; a user edits
the file, not the code. Every field is documented on :class:`SweepProfile`; unknown keys are an
error that names them.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

PROFILE_DIR = Path(__file__).resolve().parents[2] / "experiments" / "profiles"
MODEL_VARIANTS = {"icwm_matrix": ("icwm", {"gate": "matrix"}), "ricwm_matrix": ("ricwm", {"gate": "matrix"})}
"""Sweep model names that are a kind with a fixed ModelConfig: the per-output matrix gate (the paper's
method section, ŝ = Φ(x ⊙ C)) beside the vector gate of its appendix (``icwm`` / ``ricwm``)."""
MODEL_KINDS = ("awm", "focus", "bcwm", "icwm", "ricwm", "cvae", *MODEL_VARIANTS)
ALGORITHMS = ("pcmciplus", "pc")


class ProfileError(ValueError):
    """A profile file or preset that cannot be used; the message names the field."""


@dataclass(frozen=True)
class Regime:
    """A collection regime: ``transitions`` per training dataset, or the paper's cardinality table of
    ``icwm_mj.collect.PROFILES[collect_profile]`` when ``transitions`` is 0; and the mixture's
    random-action process ζ (``intervention`` = ``uniform`` (the paper), ``held`` or ``ou``, with
    its time scale ``intervention_steps``; see :class:`icwm_mj.collect.mixture.Zeta`), or a targeted
    π_int (``disagreement``, ``cloud``) with its ``intervention_rounds``, ``_candidates`` (M),
    ``_members`` (N) and ``_epochs`` (0: the defaults of :mod:`icwm_mj.collect.active`)."""

    name: str
    transitions: int = 0
    collect_profile: str = "paper"
    intervention: str = "uniform"
    intervention_steps: float = 0
    intervention_rounds: int = 0
    intervention_candidates: int = 0
    intervention_members: int = 0
    intervention_epochs: int = 0


@dataclass(frozen=True)
class SweepProfile:
    """One resolved preset of an env's grid.

    Attributes:
        env: env name.
        name: preset name (``smoke``, ``paper``, ``paper-high``, ...).
        sigmas: training interventional strengths of the σ sweep.
        obs: observation modes.
        agents: agent counts (navigation 2/3/4; others their one count).
        regimes: sample regimes (``normal``/``high``), each a :class:`Regime`.
        models: world-model kinds trained on every σ of the sweep (``icwm_matrix`` /
            ``ricwm_matrix``: ICWM / R-ICWM with the matrix gate, :data:`MODEL_VARIANTS`).
        sigma0_models: kinds trained at σ = 0 only (FOCUS and BC-WM in the paper).
        seeds: ensemble members K per (dataset, model, mask) cell; member k has seed ``seed + k``.
        seed: base seed of datasets, ground truth and models.
        replicates: independent training datasets per (obs, agents, regime, σ) (different
            collection seeds); > 1 gives the within-σ-cell variation the C5 test needs.
        use_replicates: the replicates this run holds (a slice's ``--replicate``), each in
            ``range(replicates)``; () holds all of them. Replicate r's cells have the same keys
            whichever slice runs them.
        batch: worlds stepped together when collecting training data.
        eval_episodes: episodes of each of the three evaluation sets.
        eval_max_steps: cut evaluation episodes at this many steps (0: the env's limit).
        eval_batch: worlds stepped together when collecting evaluation sets.
        truth_states, truth_worlds: ground-truth graph: sampled states, worlds stepped together.
        algorithms: discovery algorithms run on every training dataset (Fig. 3A has both).
        model_mask: the algorithm whose soft mask the masked models receive (paper: PCMCI+).
        discovery: settings passed to the discovery stage (None keys: the env's defaults).
        discovery_max_transitions: discovery runs on the first episodes holding at most this many
            transitions of the dataset (0: all of it).
        epochs, lr, batch_size, patience, val_fraction: training settings (TrainConfig);
            ``epochs_by_model`` overrides epochs per kind (paper: C-VAE 100).
        model_config: extra ModelConfig fields for every kind; ``model_config_by_model`` per kind.
        eval_sets: evaluation sets scored (subset of biased_optimal, random, adversarial).
    """

    env: str
    name: str
    sigmas: tuple[float, ...]
    obs: tuple[str, ...]
    agents: tuple[int, ...]
    regimes: tuple[Regime, ...]
    models: tuple[str, ...] = ("awm", "icwm", "ricwm", "cvae")
    sigma0_models: tuple[str, ...] = ("focus", "bcwm")
    seeds: int = 5
    seed: int = 0
    replicates: int = 1
    use_replicates: tuple[int, ...] = ()
    batch: int = 64
    eval_episodes: int = 50
    eval_max_steps: int = 0
    eval_batch: int = 50
    truth_states: int = 4096
    truth_worlds: int = 256
    algorithms: tuple[str, ...] = ALGORITHMS
    model_mask: str = "pcmciplus"
    discovery: dict[str, Any] = field(default_factory=dict)
    discovery_max_transitions: int = 0
    epochs: int = 50
    epochs_by_model: dict[str, int] = field(default_factory=lambda: {"cvae": 100})
    lr: float = 1e-3
    batch_size: int = 256
    patience: int = 0
    val_fraction: float = 0.2
    model_config: dict[str, Any] = field(default_factory=dict)
    model_config_by_model: dict[str, dict[str, Any]] = field(default_factory=dict)
    eval_sets: tuple[str, ...] = ("adversarial", "biased_optimal", "random")

    @property
    def replicate_ids(self) -> tuple[int, ...]:
        """The replicates this run holds, in order: ``use_replicates``, or all of them."""
        return tuple(sorted(self.use_replicates)) if self.use_replicates else tuple(range(self.replicates))

    def __post_init__(self) -> None:
        from icwm_mj.settings import check_args

        try:
            check_args(self.env)
        except ValueError as e:
            raise ProfileError(f"env: {e}") from None
        for name, kw in (("obs", "obs"), ("agents", "n_agents")):
            values = getattr(self, name)
            if not values:
                raise ProfileError(f"{name}: empty")
            for v in values:
                try:
                    check_args(self.env, **{kw: v})
                except ValueError as e:
                    raise ProfileError(f"{name}: {e}") from None
        if not self.sigmas or any(not _number(s) or not 0 <= s <= 1 for s in self.sigmas):
            raise ProfileError(f"sigmas: need numbers in [0, 1], got {list(self.sigmas)}")
        for name in ("models", "sigma0_models"):
            bad = [m for m in getattr(self, name) if m not in MODEL_KINDS]
            if bad:
                raise ProfileError(f"{name}: unknown model kinds {bad} (known: {MODEL_KINDS})")
        bad = [a for a in self.algorithms if a not in ALGORITHMS]
        if bad or not self.algorithms:
            raise ProfileError(f"algorithms: {bad or 'empty'} (known: {ALGORITHMS})")
        if self.model_mask not in self.algorithms:
            raise ProfileError(f"model_mask: {self.model_mask!r} is not among algorithms {self.algorithms}")
        for name in ("seeds", "replicates", "batch", "eval_episodes", "eval_batch", "truth_worlds",
                     "truth_states", "epochs", "batch_size"):
            if not _integer(getattr(self, name)) or getattr(self, name) < 1:
                raise ProfileError(f"{name}: must be a positive integer, got {getattr(self, name)!r}")
        bad = [r for r in self.use_replicates if not _integer(r) or not 0 <= r < self.replicates]
        if bad or len(set(self.use_replicates)) < len(self.use_replicates):
            raise ProfileError(f"use_replicates: need distinct integers in 0..{self.replicates - 1} "
                               f"(replicates = {self.replicates}), got {list(self.use_replicates)}")
        for name in ("seed", "eval_max_steps", "discovery_max_transitions", "patience"):
            if not _integer(getattr(self, name)) or getattr(self, name) < 0:
                raise ProfileError(f"{name}: must be an integer >= 0, got {getattr(self, name)!r}")
        if not _number(self.lr) or not self.lr > 0:
            raise ProfileError(f"lr: must be a positive number, got {self.lr!r}")
        for kind, epochs in self.epochs_by_model.items():
            if kind not in MODEL_KINDS or not _integer(epochs) or epochs < 1:
                raise ProfileError(f"epochs_by_model.{kind}: needs a known model kind and a positive integer, "
                                   f"got {epochs!r} (kinds: {MODEL_KINDS})")
        _check_fields("discovery", self.discovery, "icwm_mj.settings", "DiscoverySettings")
        _check_fields("model_config", self.model_config, "icwm_mj.models", "ModelConfig")
        for kind, cfg in self.model_config_by_model.items():
            if kind not in MODEL_KINDS:
                raise ProfileError(f"model_config_by_model.{kind}: unknown model kind (known: {MODEL_KINDS})")
            _check_fields(f"model_config_by_model.{kind}", cfg, "icwm_mj.models", "ModelConfig")
        from icwm_mj.models import ModelConfig
        from icwm_mj.sweep.stages import discovery_settings

        kinds = ("awm", *self.model_config_by_model)

        def model_configs() -> list:
            return [ModelConfig(n_agents=a, **{**self.model_config, **self.model_config_by_model.get(k, {})})
                    for a in self.agents for k in kinds]

        for key, build in (("discovery", lambda: discovery_settings(self.env, self.discovery)),
                           ("model_config", model_configs)):
            try:                        # the values too: what a cell would build, built once here
                build()
            except (TypeError, ValueError) as err:
                raise ProfileError(f"{key}: {err}") from None
        from icwm_mj.collect import PROFILES

        for r in self.regimes:
            if not _integer(r.transitions) or r.transitions < 0:
                raise ProfileError(f"regimes.{r.name}.transitions: must be an integer >= 0 (0: the paper's "
                                   f"cardinality), got {r.transitions!r}")
            if r.collect_profile not in PROFILES:
                raise ProfileError(f"regimes.{r.name}.collect_profile: {r.collect_profile!r} is not one of "
                                   f"{sorted(PROFILES)}")
            from icwm_mj.collect.active import resolve_targeting
            from icwm_mj.collect.mixture import check_zeta

            try:
                check_zeta(r.intervention, r.intervention_steps)
                resolve_targeting(r.intervention, r.intervention_rounds, r.intervention_candidates,
                                  r.intervention_members, r.intervention_epochs)
            except ValueError as err:
                raise ProfileError(f"regimes.{r.name}: {err}") from None
        if not self.regimes:
            raise ProfileError("regimes: at least one sample regime is needed")
        bad = [e for e in self.eval_sets if e not in ("adversarial", "biased_optimal", "random")]
        if bad:
            raise ProfileError(f"eval_sets: unknown sets {bad}")
        if not 0 < self.val_fraction < 1:
            raise ProfileError(f"val_fraction: must lie in (0, 1), got {self.val_fraction}")

    def regime(self, name: str) -> Regime:
        for r in self.regimes:
            if r.name == name:
                return r
        raise KeyError(f"regime {name!r} not in profile {self.name!r}")

    def to_dict(self) -> dict[str, Any]:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "regimes":
                v = [dataclasses.asdict(r) for r in v]
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out


def _integer(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)          # `seeds = true` is not K = 1


def _number(v: Any) -> bool:
    import math

    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_fields(key: str, table: Any, module: str, cls: str) -> None:
    """``table``'s keys are fields of the dataclass ``module.cls`` (a typo fails here, not in a cell)."""
    import importlib

    if not isinstance(table, dict):
        raise ProfileError(f"{key}: must be a table, got {table!r}")
    known = {f.name for f in fields(getattr(importlib.import_module(module), cls))}
    bad = sorted(set(table) - known)
    if bad:
        raise ProfileError(f"{key}: unknown keys {bad} (fields of {cls}: {sorted(known)})")


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def profile_path(env: str) -> Path:
    return PROFILE_DIR / f"{env}.toml"


def available_presets(path: str | Path) -> list[str]:
    return sorted(tomllib.loads(Path(path).read_text()).get("profiles", {}))


def load_profile(env: str, preset: str = "paper", *, path: str | Path | None = None,
                 overrides: dict[str, Any] | None = None) -> SweepProfile:
    """Resolve preset ``preset`` of ``env``'s profile file (default ``experiments/profiles/ENV.toml``).

    ``overrides`` (e.g. from the CLI: ``{"agents": [2], "obs": ["full"]}``) apply last.
    """
    path = Path(path) if path is not None else profile_path(env)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError as err:
        raise ProfileError(f"profile file: {path} does not exist") from err
    except tomllib.TOMLDecodeError as err:
        raise ProfileError(f"profile file: {path} is not valid TOML: {err}") from err
    presets = raw.pop("profiles", {})
    if preset not in presets:
        raise ProfileError(f"profile: preset {preset!r} not in {path} (has {sorted(presets)})")
    data = _merge(raw, presets[preset])
    data = _merge(data, overrides or {})
    file_env = data.pop("env", env)
    if file_env != env:
        raise ProfileError(f"env: {path} is for env {file_env!r}, not {env!r}")
    regimes_raw = data.pop("regimes", None)
    use = data.pop("use_regimes", None)
    if not isinstance(regimes_raw, dict) or not regimes_raw:
        raise ProfileError(f"regimes: {path} needs a [regimes.NAME] table per sample regime")
    names = list(use) if use is not None else list(regimes_raw)
    unknown = [n for n in names if n not in regimes_raw]
    if unknown:
        raise ProfileError(f"use_regimes: {unknown} not among [regimes] {sorted(regimes_raw)}")
    regimes = []
    for n in names:
        r = regimes_raw[n]
        extra = set(r) - ({f.name for f in fields(Regime)} - {"name"}) if isinstance(r, dict) else set()
        if extra:
            raise ProfileError(f"regimes.{n}: unknown keys {sorted(extra)}")
        if not isinstance(r, dict):
            raise ProfileError(f"regimes.{n}: must be a table, got {r!r}")
        regimes.append(Regime(n, **r))
    known = {f.name for f in fields(SweepProfile)} - {"env", "name", "regimes"}
    extra = set(data) - known
    if extra:
        raise ProfileError(f"{path} [{preset}]: unknown keys {sorted(extra)} (known: {sorted(known)})")
    for k in ("sigmas", "obs", "agents", "models", "sigma0_models", "algorithms", "eval_sets", "use_replicates"):
        if k in data:
            if not isinstance(data[k], (list, tuple)):
                raise ProfileError(f"{k}: must be a list, got {data[k]!r}")
            data[k] = tuple(data[k])
    if "sigmas" in data:
        data["sigmas"] = tuple(float(s) if _number(s) else s for s in data["sigmas"])
    try:
        return SweepProfile(env=env, name=preset, regimes=tuple(regimes), **data)
    except TypeError as err:        # a wrong type the checks above did not name (e.g. a list of tables)
        raise ProfileError(f"{path} [{preset}]: {err}") from None
