"""Spine and cloud: a frozen world model (spine) plus a conditional normalizing flow (cloud).

The cloud is a zuko neural spline flow fitted by maximum likelihood on the spine's residuals
``r = (s_{t+1} - spine(x_t)) / σ_y`` (σ_y: the spine's training target std, so residuals are in
normalized units), conditioned on the spine's standardized x_t = (s_t, a_t). On data with an
agent hidden at times (partial observation), the cloud is fitted and summarized on the complete
rows (:func:`icwm_mj.models.targets.complete_rows`): a hidden entry's -99 has no physical residual,
and σ_y is the std over those rows (:func:`width_unit`). Sampling spine + cloud
gives a predictive distribution per transition; :func:`summarize_uncertainty` turns 1,000 draws per
transition into the paper's per-dimension cloud width, the OOD/ID width-inflation ratio per named
state dimension and the share of dimensions inflating by more than 1.5x. C-VAE is summarized from
its own latent posterior (:meth:`icwm_mj.models.cvae.CVAE.sample`) through the same function.

Width = the standard deviation of the draws in normalized units (σ_y = 1). The paper reads widths
off peak-normalized density plots; the std is the same quantity for a unimodal cloud and is
defined for every shape.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
import zuko

from icwm_mj.data import Transitions
from icwm_mj.envs.schema import MISSING
from icwm_mj.io import atomic_write_bytes, read_checkpoint, write_manifest
from icwm_mj.models.base import _PREDICT_CHUNK, WorldModel, load_model
from icwm_mj.models.errors import CheckpointError, ConfigError, DatasetError, NotFittedError
from icwm_mj.models.targets import complete_rows
from icwm_mj.models.train import TrainConfig, TrainRecord, resolve_device, run_training

CLOUD_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class FlowConfig:
    """Architecture of the cloud (a zuko NSF).

    Attributes:
        transforms: autoregressive spline transforms.
        hidden_features: hidden layers of each transform's conditioner network.
        bins: spline bins.
        passes: sequential passes of each transform's inverse (sampling): None = one per dimension
            (fully autoregressive, the cloud of the analyses); 2 = coupling, d_s / 2 times cheaper to
            sample, which the cloud surrogate of targeted ζ uses (it samples every step).
    """

    transforms: int = 3
    hidden_features: tuple[int, ...] = (64, 64)
    bins: int = 8
    passes: int | None = None

    def __post_init__(self) -> None:
        if self.transforms < 1 or self.bins < 1 or not self.hidden_features or min(self.hidden_features) < 1:
            raise ConfigError(f"FlowConfig: transforms, bins and hidden_features must be >= 1, got {self}")
        if self.passes is not None and self.passes < 1:
            raise ConfigError(f"FlowConfig: passes must be None or >= 1, got {self.passes}")
        object.__setattr__(self, "hidden_features", tuple(int(h) for h in self.hidden_features))


def _complete_rows(data: Transitions, field: str) -> np.ndarray:
    """:func:`complete_rows` of ``data``, refused by ``field`` when there is none."""
    keep = complete_rows(data)
    if not keep.any():
        raise DatasetError(f"{field}: no transition has every variable observed at t and t + 1")
    return keep


def _make_flow(d_s: int, d_in: int, cfg: FlowConfig, seed: int) -> zuko.flows.NSF:
    """Build the flow; zuko initializes from the global RNG, so do it inside a seeded fork."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return zuko.flows.NSF(d_s, d_in, bins=cfg.bins, transforms=cfg.transforms,
                              hidden_features=cfg.hidden_features, passes=cfg.passes)


class SpineCloud:
    """A frozen spine world model with a conditional flow on its residuals.

    Args:
        spine: a fitted world model (frozen: the cloud never changes it). An ensemble spine
            contributes its member mean.
        flow: cloud architecture.
        train: cloud training (epochs, lr, batch, early stopping on the validation NLL, seed, ...).
    """

    def __init__(self, spine: WorldModel, flow: FlowConfig = FlowConfig(),
                 train: TrainConfig = TrainConfig(epochs=100, patience=10)) -> None:
        if not isinstance(spine, WorldModel):
            raise TypeError(f"spine: expected a WorldModel, got {type(spine).__name__}")
        if spine.core is None:
            raise NotFittedError("spine: fit or load the world model first")
        if train.ensemble_size != 1:
            raise ConfigError("train.ensemble_size: the cloud is a single flow (use 1)")
        self.spine, self.flow_config, self.train_config = spine, flow, train
        self.flow: zuko.flows.NSF | None = None
        self.record: TrainRecord | None = None
        self.device = spine.device
        self.unit: np.ndarray | None = None    # set by fit() on data with hidden entries

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.spine.state_names

    @property
    def target_std(self) -> np.ndarray:
        """``(d_s,)`` the unit of residuals and widths: the spine's training target std, or on data
        with hidden entries the std over the complete rows (:func:`width_unit`)."""
        return self.spine.target_std if self.unit is None else self.unit

    def context(self, states: np.ndarray, actions: np.ndarray) -> torch.Tensor:
        """``(n, d_s + d_a)`` the flow's conditioning input: (s, a) standardized by the spine's statistics."""
        x = torch.as_tensor(np.concatenate([states, actions], axis=1), dtype=torch.float32, device=self.device)
        return (x - self.spine._stats["x_mean"]) / self.spine._stats["x_std"]

    def _fit_rows(self, data: Transitions, field: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Context and residuals of the complete rows of ``data``; the spine predicts every row, so
        a recurrent spine keeps its history. A variable hidden in every row has residual 0."""
        keep = _complete_rows(data, field)
        r = (data.next_states - self.spine.predict_dataset(data)) / self.target_std
        r[(data.states == MISSING) | (data.next_states == MISSING)] = 0.0
        c = self.context(data.states, data.actions)
        r = torch.as_tensor(r, dtype=torch.float32, device=self.device)
        if keep.all():
            return c, r
        rows = torch.as_tensor(np.flatnonzero(keep), device=self.device)
        return c[rows], r[rows]

    def fit(self, train: Transitions, val: Transitions) -> "SpineCloud":
        """Fit the cloud on the frozen spine's residuals on ``train``; early-stop on ``val`` NLL.
        With hidden entries, on the complete rows of each, in the unit of :func:`width_unit`."""
        cfg = self.train_config
        torch.set_num_threads(cfg.n_threads)
        d_s = self.spine.d_s
        self.unit = width_unit(train)
        self.flow = _make_flow(d_s, d_s + self.spine.d_a, self.flow_config, cfg.seed).to(self.device)
        c_tr, r_tr = self._fit_rows(train, "train")
        c_va, r_va = self._fit_rows(val, "val")
        flow = self.flow

        def batch_loss(rows: torch.Tensor) -> torch.Tensor:
            return -flow(c_tr[rows[0]]).log_prob(r_tr[rows[0]]).mean().reshape(1)

        def val_score() -> torch.Tensor:
            return -flow(c_va).log_prob(r_va).mean().reshape(1)

        gens = [torch.Generator().manual_seed(cfg.seed)]
        self.record = run_training(flow, 1, c_tr.shape[0], batch_loss, val_score, gens, cfg.epochs or 100,
                                   cfg, self.device, desc=f"cloud[{self.spine.kind}]")
        flow.eval()
        return self

    def sample(self, states: np.ndarray, actions: np.ndarray,
               history: tuple[np.ndarray, np.ndarray] | None = None, n_draws: int = 1000,
               seed: int = 0) -> np.ndarray:
        """Spine + cloud draws ``(n_draws, n, d_s)`` in physical units."""
        if self.flow is None:
            raise NotFittedError("cloud: call fit() or load() first")
        mean = self.spine.predict(states, actions, history)
        ctx = self.context(np.asarray(states, dtype=np.float64), np.asarray(actions, dtype=np.float64))
        chunk = max(1, 8 * _PREDICT_CHUNK // n_draws)
        draws = []
        with torch.no_grad(), torch.random.fork_rng(devices=[self.device] if self.device.type == "cuda" else []):
            torch.manual_seed(seed)
            for i in range(0, ctx.shape[0], chunk):
                draws.append(self.flow(ctx[i:i + chunk]).sample((n_draws,)).cpu().numpy())
        return mean[None] + np.concatenate(draws, axis=1).astype(np.float64) * self.target_std

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``path/spine/`` (the spine checkpoint), ``path/cloud.pt`` and ``path/manifest.json``."""
        if self.flow is None or self.record is None:
            raise NotFittedError("cloud: call fit() before save()")
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        self.spine.save(path / "spine")
        buf = io.BytesIO()
        torch.save({k: v.cpu() for k, v in self.flow.state_dict().items()}, buf)
        blob = buf.getvalue()
        manifest = {"schema_version": CLOUD_SCHEMA_VERSION, "flow_config": asdict(self.flow_config),
                    "train_config": asdict(self.train_config), "record": asdict(self.record),
                    "spine_kind": self.spine.kind, "cloud_sha256": hashlib.sha256(blob).hexdigest(),
                    "unit": None if self.unit is None else self.unit.tolist()}
        atomic_write_bytes(path / "cloud.pt", blob)
        write_manifest(path / "manifest.json", manifest)   # self-hashed: load refuses any edit
        return path

    @staticmethod
    def load(path: str | os.PathLike, device: str = "auto") -> "SpineCloud":
        """Load a spine-and-cloud directory written by :meth:`save`; verifies the cloud's hash."""
        path = Path(path)
        manifest, blob = read_checkpoint(path, "cloud.pt", "cloud_sha256", schema_version=CLOUD_SCHEMA_VERSION,
                                         what="spine-cloud checkpoint")
        spine = load_model(path / "spine", device)
        if spine.kind != manifest.get("spine_kind"):
            raise CheckpointError(f"spine_kind: {path / 'spine'} holds a {spine.kind!r} model, the manifest "
                                  f"says {manifest.get('spine_kind')!r}")
        try:
            train = dataclasses.replace(TrainConfig(**manifest["train_config"]), device=device)
            flow_cfg = FlowConfig(**manifest["flow_config"])
        except (KeyError, TypeError, ValueError) as err:
            raise CheckpointError(f"flow_config/train_config: {path / 'manifest.json'}: {err}") from err
        cloud = SpineCloud(spine, flow_cfg, train)
        cloud.device = resolve_device(device)
        cloud.flow = _make_flow(spine.d_s, spine.d_s + spine.d_a, cloud.flow_config, 0).to(cloud.device)
        cloud.flow.load_state_dict(torch.load(io.BytesIO(blob), map_location=cloud.device, weights_only=True))
        cloud.flow.eval()
        cloud.record = TrainRecord.from_dict(manifest["record"])
        unit = manifest.get("unit")
        if unit is not None:
            cloud.unit = np.asarray(unit, dtype=np.float64)
            if cloud.unit.shape != (spine.d_s,):
                raise CheckpointError(f"unit: expected {spine.d_s} values, got {cloud.unit.shape}")
        return cloud


class PredictiveSampler(Protocol):
    """Anything that draws predictive samples: :class:`SpineCloud` or a C-VAE."""

    state_names: tuple[str, ...]

    @property
    def target_std(self) -> np.ndarray: ...

    def sample(self, states: np.ndarray, actions: np.ndarray, history: tuple[np.ndarray, np.ndarray] | None = None,
               n_draws: int = 1000, seed: int = 0) -> np.ndarray: ...


def width_unit(data: Transitions) -> np.ndarray | None:
    """``(d_s,)`` the unit of widths on ``data`` with hidden entries: the std of s_{t+1} over the
    complete rows (:func:`complete_rows`, the rows the cloud is fitted and summarized on), 1 where a
    column is constant there; None when every row is complete (the model's own training target std
    is the unit)."""
    keep = complete_rows(data)
    if keep.all():
        return None
    std = data.next_states[keep].std(axis=0) if keep.any() else np.zeros(data.next_states.shape[1])
    return np.where(std > 1e-8, std, 1.0)


def cloud_widths(samples: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Per-transition, per-dimension width ``(n, d_s)``: std of ``samples (n_draws, n, d_s)`` / ``scale (d_s,)``."""
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim != 3 or samples.shape[0] < 2:
        raise DatasetError(f"samples: expected (n_draws >= 2, n, d_s), got {samples.shape}")
    return samples.std(axis=0, ddof=1) / np.asarray(scale, dtype=np.float64)


@dataclass(frozen=True)
class UncertaintySummary:
    """Per named state dimension: mean ID and OOD cloud width (normalized units) and their ratio.

    Attributes:
        state_names: the d_s dimension names.
        width_id, width_ood: ``(d_s,)`` mean width over the ID / OOD transitions.
        inflation: ``(d_s,)`` width_ood / width_id.
        share_inflated: fraction of dimensions with inflation > ``threshold``.
        threshold: the inflation threshold (paper: 1.5).
    """

    state_names: tuple[str, ...]
    width_id: np.ndarray
    width_ood: np.ndarray
    inflation: np.ndarray
    share_inflated: float
    threshold: float

    def rows(self) -> list[dict[str, float | str]]:
        """One dict per dimension (for tables)."""
        return [{"dim": n, "width_id": float(a), "width_ood": float(b), "inflation": float(r)}
                for n, a, b, r in zip(self.state_names, self.width_id, self.width_ood, self.inflation)]


def summarize_uncertainty(source: PredictiveSampler, id_data: Transitions, ood_data: Transitions,
                          n_draws: int = 1000, threshold: float = 1.5, seed: int = 0,
                          unit: np.ndarray | None = None) -> UncertaintySummary:
    """Width per dimension in and out of distribution, the OOD/ID inflation and the share > ``threshold``.

    ``source`` is a :class:`SpineCloud` or a C-VAE (its latent posterior). ``n_draws`` draws per transition.
    The widths average over the complete rows (:func:`complete_rows`; a recurrent model's history
    comes from all rows), in units of ``unit`` (default ``source.target_std``).
    """
    model = source.spine if isinstance(source, SpineCloud) else source
    scale = source.target_std if unit is None else unit
    widths = []
    for field, data in (("id_data", id_data), ("ood_data", ood_data)):
        keep = _complete_rows(data, field)
        states, actions, history = data.states, data.actions, model.history_for(data)
        if not keep.all():
            states, actions = states[keep], actions[keep]
            history = None if history is None else tuple(h[keep] for h in history)
        draws = source.sample(states, actions, history, n_draws=n_draws, seed=seed)
        widths.append(cloud_widths(draws, scale).mean(axis=0))
    ratio = widths[1] / np.maximum(widths[0], 1e-12)
    return UncertaintySummary(tuple(source.state_names), widths[0], widths[1], ratio,
                              float(np.mean(ratio > threshold)), threshold)
