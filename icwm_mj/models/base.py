"""The one interface of all world models: fit, predict, save, load.

A world model maps x_t = (s_t, a_t) (plus the lagged history for R-ICWM) to ŝ_{t+1}. It predicts the
*residual*: ŝ_{t+1} = s_t + Δ̂ (``ModelConfig.residual``; see :mod:`icwm_mj.models.targets`), with Δ
standardized by its training mean and std, because a step moves a position by ~1% of its spread and a
network asked for s_{t+1} must rebuild the identity to that precision. Only the *physical* outputs are
predicted; derived outputs (lidar, ``rel.*``, goal offsets) are rebuilt from the predicted positions
(:mod:`icwm_mj.models.derived`, ``ModelConfig.derived``). Errors are still measured on s_{t+1}.
Inputs are standardized with training-set statistics that live in the checkpoint. A model holds
K >= 1 ensemble members trained together (``TrainConfig.ensemble_size``); ``predict`` returns their
mean and ``predict_members`` each member's prediction.

Checkpoints are directories with ``weights.pt`` (tensors only) and ``manifest.json`` (schema
version, kind, configs, variable names, mask digest, training record and the SHA-256 of
``weights.pt``), self-hashed by :mod:`icwm_mj.io`. Both files are written atomically, the manifest
last; ``load`` refuses an edited manifest (naming the field) and verifies the weights' hash.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import math
import os
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from icwm_mj.data import Transitions, observed_std
from icwm_mj.envs.schema import MISSING
from icwm_mj.io import atomic_write_bytes, read_checkpoint, write_manifest
from icwm_mj.models.derived import DerivedOutputs
from icwm_mj.models.ensemble import member_generators
from icwm_mj.models.errors import CheckpointError, ConfigError, DatasetError, MaskError, NotFittedError
from icwm_mj.models.gates import GATE_KINDS, align_mask, prepare_mask
from icwm_mj.models.targets import observed_targets, residual_base
from icwm_mj.models.train import TrainConfig, TrainRecord, resolve_device, run_training

SCHEMA_VERSION = 2
_PREDICT_CHUNK = 8192


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of a world model (one config for all kinds; fields name the kinds they affect).

    Attributes:
        n_agents: number of agents; hidden width = ``hidden_per_agent * n_agents`` (paper: 32 per agent).
        hidden_per_agent: hidden units per agent in every MLP (encoder/decoder for C-VAE).
        n_hidden_layers: hidden layers of the MLPs (paper: 3).
        gate: ``"input"`` (paper) or ``"matrix"`` (one network per output, each seeing Γ[:, j]);
            ``"input_hard"`` / ``"matrix_hard"``: the same with Γ rounded to {0, 1} at 0.5 (p <= α), so a
            closed input is exactly zero and no first-layer weight can undo the gate.
        output_hidden: matrix gate only: hidden width of each per-output network (it predicts one
            variable, so it does not scale with n_agents).
        lag: R-ICWM history length τ (the LSTM unrolls over x_{t-τ}, ..., x_t).
        lstm_hidden: R-ICWM LSTM cell size (paper: 32).
        head_layers: R-ICWM head depth (paper: 2 linear layers).
        kl_weight: C-VAE weight of the KL term in the ELBO.
        transition_noise: C-VAE std of ε in z' = ReLU(W_z(z ⊙ C) + W_a a + b) + ε (paper: N(0, I)).
        residual: predict Δ = s_{t+1} - s_t (standardized) instead of s_{t+1} (an implementation choice
            the paper leaves open; metrics stay on s_{t+1}).
        derived: rebuild derived outputs (lidar, ``rel.*``, goal offsets) from predicted positions
            instead of predicting them (False: the network predicts every state column).
        width: hidden width of the MLPs overriding ``hidden_per_agent * n_agents`` (capacity-matched
            controls, see :func:`capacity_matched_width`); None = the paper's rule.
    """

    n_agents: int = 1
    hidden_per_agent: int = 32
    n_hidden_layers: int = 3
    gate: str = "input"
    output_hidden: int = 32
    lag: int = 1
    lstm_hidden: int = 32
    head_layers: int = 2
    kl_weight: float = 1.0
    transition_noise: float = 1.0
    residual: bool = True
    derived: bool = True
    width: int | None = None

    def __post_init__(self) -> None:
        for name in ("n_agents", "hidden_per_agent", "n_hidden_layers", "output_hidden", "lstm_hidden", "head_layers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if self.width is not None and self.width < 1:
            raise ConfigError(f"width: must be >= 1 or None, got {self.width}")
        if self.lag < 0:
            raise ConfigError(f"lag: must be >= 0, got {self.lag}")
        if self.gate not in GATE_KINDS:
            raise ConfigError(f"gate: must be one of {GATE_KINDS}, got {self.gate!r}")
        if not (self.kl_weight >= 0 and math.isfinite(self.kl_weight)):
            raise ConfigError(f"kl_weight: must be finite and >= 0, got {self.kl_weight}")
        if not (self.transition_noise >= 0 and math.isfinite(self.transition_noise)):
            raise ConfigError(f"transition_noise: must be finite and >= 0, got {self.transition_noise}")

    @property
    def hidden(self) -> int:
        """Hidden width of the MLPs."""
        return self.width if self.width is not None else self.hidden_per_agent * self.n_agents


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class WorldModel:
    """Base class: targets, standardization, batched training, prediction, checkpoints.

    Subclasses set ``kind``, ``mask_policy`` (``"none"``, ``"optional"``, ``"required"``,
    ``"binary"``) and ``default_epochs``, and implement ``_build_core``, ``_loss`` and ``_forward``
    (``_val_loss`` defaults to the deterministic form of ``_loss``: the selection score is the loss).
    """

    kind: ClassVar[str] = ""
    mask_policy: ClassVar[str] = "optional"
    default_epochs: ClassVar[int] = 50
    _registry: ClassVar[dict[str, type["WorldModel"]]] = {}

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if cls.kind:
            WorldModel._registry[cls.kind] = cls

    def __init__(self, config: ModelConfig = ModelConfig(), train: TrainConfig = TrainConfig()) -> None:
        if not isinstance(config, ModelConfig):
            raise TypeError(f"config: expected ModelConfig, got {type(config).__name__}")
        if not isinstance(train, TrainConfig):
            raise TypeError(f"train: expected TrainConfig, got {type(train).__name__}")
        self.config = config
        self.train_config = train
        self.core: nn.Module | None = None
        self.gate: np.ndarray | None = None
        self.record: TrainRecord | None = None
        self.state_names: tuple[str, ...] = ()
        self.action_names: tuple[str, ...] = ()
        self.derived: DerivedOutputs | None = None
        self.device = torch.device("cpu")
        self._stats: dict[str, torch.Tensor] = {}
        self.target_std_observed = True     # False only for a checkpoint that predates it (load)
        self._noise: torch.Generator | None = None  # C-VAE sampling during training

    # ---- subclass hooks -------------------------------------------------------------------------
    def _build_core(self, d_s: int, d_a: int, d_out: int, gate: torch.Tensor | None,
                    generators: list[torch.Generator]) -> nn.Module:
        """K member networks from ``d_s + d_a`` inputs to ``d_out`` (the physical outputs)."""
        raise NotImplementedError

    def _loss(self, x: torch.Tensor, y: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
        """Per-member training loss ``(K,)`` for member batches x ``(K, B, ...)``, y ``(K, B, d_out)``;
        ``w`` (same shape as y, 0/1) drops the target entries that are MISSING (see :meth:`_sq`)."""
        raise NotImplementedError

    @staticmethod
    def _sq(pred: torch.Tensor, y: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
        """Squared errors, zeroed where ``w`` is 0: a variable MISSING at t or t + 1 (an agent out of
        view) has no physical target, and learning the -99 jump would teach the observation mask,
        not the physics. ``w`` is None when the data has no MISSING output (the plain loss)."""
        sq = (pred - y) ** 2
        return sq if w is None else sq * w

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        """Deterministic standardized prediction ``(K, B, d_out)`` for ``x (K, B, ...)``."""
        raise NotImplementedError

    def _val_loss(self, x: torch.Tensor, y: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
        """Per-member validation loss ``(K,)`` (summed over batch rows) for ``x (K, B, ...)``."""
        return self._sq(self._forward(x), y, w).mean(dim=2).sum(dim=1)

    # ---- inputs ---------------------------------------------------------------------------------
    @property
    def n_members(self) -> int:
        return self.train_config.ensemble_size

    @property
    def d_s(self) -> int:
        return len(self.state_names)

    @property
    def d_a(self) -> int:
        return len(self.action_names)

    @property
    def outputs(self) -> np.ndarray:
        """Indices of the state columns the network predicts (the rest are rebuilt)."""
        if self.derived is None:
            raise NotFittedError(f"{self.kind}: call fit() or load() first")
        return self.derived.physical

    @property
    def n_params(self) -> int:
        """Trainable parameters of one ensemble member."""
        if self.core is None:
            raise NotFittedError(f"{self.kind}: call fit() or load() first")
        return sum(p.numel() for p in self.core.parameters()) // self.n_members

    def _raw_inputs(self, states: np.ndarray, actions: np.ndarray,
                    history: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        """``(n, d_in)`` raw inputs (R-ICWM overrides to ``(n, τ + 1, d_in)``)."""
        if history is not None:
            raise DatasetError(f"history: {self.kind} uses no history; pass history=None")
        return np.concatenate([states, actions], axis=-1)

    def _check_arrays(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.core is None:
            raise NotFittedError(f"{self.kind}: call fit() or load() first")
        states = np.asarray(states, dtype=np.float64)
        actions = np.asarray(actions, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.d_s:
            raise DatasetError(f"states: expected shape (n, {self.d_s}), got {states.shape}")
        if actions.ndim != 2 or actions.shape != (states.shape[0], self.d_a):
            raise DatasetError(f"actions: expected shape ({states.shape[0]}, {self.d_a}), got {actions.shape}")
        return states, actions

    def history_for(self, data: Transitions) -> tuple[np.ndarray, np.ndarray] | None:
        """The ``history`` argument of ``predict`` for the rows of ``data`` (None: no history used)."""
        return None

    def _standardize_x(self, raw: np.ndarray) -> torch.Tensor:
        x = torch.as_tensor(raw, dtype=torch.float32, device=self.device)
        return (x - self._stats["x_mean"]) / self._stats["x_std"]

    def _base(self, states: np.ndarray) -> np.ndarray:
        """``(n, d_out)`` what the network's output is added to: b(s_t) (residual) or 0."""
        if not self.config.residual:
            return np.zeros((states.shape[0], len(self.outputs)))
        return residual_base(states)[:, self.outputs]

    def _targets(self, states: np.ndarray, next_states: np.ndarray) -> np.ndarray:
        """``(n, d_out)`` raw training targets: Δ = s_{t+1} - b(s_t) on the physical outputs."""
        return next_states[:, self.outputs] - self._base(states)

    def _standardize_y(self, y: np.ndarray) -> torch.Tensor:
        t = torch.as_tensor(y, dtype=torch.float32, device=self.device)
        return (t - self._stats["y_mean"]) / self._stats["y_std"]

    def _decode(self, y: torch.Tensor, states: np.ndarray) -> np.ndarray:
        """Standardized outputs ``(..., n, d_out)`` -> full next states ``(..., n, d_s)`` in physical units."""
        raw = (y * self._stats["y_std"] + self._stats["y_mean"]).cpu().numpy().astype(np.float64)
        phys = raw + self._base(states)
        flat = phys.reshape(-1, *phys.shape[-2:])
        full = np.stack([self.derived.complete(states, p) for p in flat])
        return full.reshape(*phys.shape[:-1], self.d_s)

    # ---- public API -----------------------------------------------------------------------------
    def fit(self, train: Transitions, val: Transitions, mask: object | None = None) -> "WorldModel":
        """Train on ``train``, validate each epoch on ``val``; returns self.

        Args:
            train, val: transitions with the same variable names.
            mask: None, a ``(d_s + d_a,)`` input gate, a ``(d_s + d_a, d_s)`` input×output mask in
                [0, 1], or a discovery ``LaggedMask`` (its ``soft`` Γ, aligned by variable names).
        """
        for name, data in (("train", train), ("val", val)):
            if not isinstance(data, Transitions):
                raise TypeError(f"{name}: expected Transitions, got {type(data).__name__}")
        if (val.state_names, val.action_names) != (train.state_names, train.action_names):
            raise DatasetError("val: variable names differ from train's")
        d_s, d_a = len(train.state_names), len(train.action_names)
        if self.mask_policy == "none" and mask is not None:
            raise MaskError(f"mask: {self.kind} is the dense baseline and takes no mask")
        if self.mask_policy in ("required", "binary") and mask is None:
            raise MaskError(f"mask: {self.kind} needs a causal mask")
        self.state_names, self.action_names = train.state_names, train.action_names
        self.derived = DerivedOutputs(train.state_names, rebuild=self.config.derived)
        mask = align_mask(mask, train.input_names, train.state_names)
        self.gate = prepare_mask(mask, d_s + d_a, d_s, self.config.gate,
                                 require_binary=self.mask_policy == "binary", outputs=self.outputs)
        cfg = self.train_config
        torch.set_num_threads(cfg.n_threads)
        self.device = resolve_device(cfg.device)

        raw_x = self._raw_inputs(train.states, train.actions, self.history_for(train))
        flat = raw_x if raw_x.ndim == 2 else raw_x[:, -1]
        y_raw = self._targets(train.states, train.next_states)
        w_tr, w_va = observed_targets(train, self.outputs), observed_targets(val, self.outputs)
        if w_tr is not None:        # target statistics over the observed entries only
            y_raw = np.where(w_tr, y_raw, np.nan)
            with warnings.catch_warnings():    # an output hidden in every row (nav's peer goals): nan -> 0
                warnings.simplefilter("ignore", RuntimeWarning)
                y_mean, y_std = np.nan_to_num(np.nanmean(y_raw, axis=0)), np.nan_to_num(np.nanstd(y_raw, axis=0))
            y_raw = np.where(w_tr, y_raw, y_mean)
        else:
            y_mean, y_std = y_raw.mean(axis=0), y_raw.std(axis=0)
        x_std = flat.std(axis=0)
        hidden = (train.next_states == MISSING).any()
        s_std = observed_std(train.next_states, MISSING if hidden else None)   # over observed entries
        self._stats = {
            "x_mean": torch.tensor(flat.mean(axis=0), dtype=torch.float32),
            "x_std": torch.tensor(np.where(x_std > 1e-8, x_std, 1.0), dtype=torch.float32),
            "y_mean": torch.tensor(y_mean, dtype=torch.float32),
            "y_std": torch.tensor(np.where(y_std > 1e-12, y_std, 1.0), dtype=torch.float32),
            "s_std": torch.tensor(np.where(s_std > 1e-8, s_std, 1.0), dtype=torch.float32),
        }
        self._stats = {k: v.to(self.device) for k, v in self._stats.items()}
        gens = member_generators(cfg.seed, self.n_members)
        gate_t = None if self.gate is None else torch.tensor(self.gate)
        self.core = self._build_core(d_s, d_a, len(self.outputs), gate_t, gens).to(self.device)
        self._noise = torch.Generator(device=self.device).manual_seed(cfg.seed)

        x_tr = self._standardize_x(raw_x)
        y_tr = self._standardize_y(y_raw)
        x_va = self._standardize_x(self._raw_inputs(val.states, val.actions, self.history_for(val)))
        y_va = self._targets(val.states, val.next_states)
        y_va = self._standardize_y(y_va if w_va is None else np.where(w_va, y_va, self._stats["y_mean"].cpu().numpy()))
        k = self.n_members
        wt = None if w_tr is None else torch.as_tensor(w_tr, dtype=torch.float32, device=self.device)
        wv = None if w_va is None else torch.as_tensor(w_va, dtype=torch.float32, device=self.device)

        def take(t: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
            """``t[rows]`` for a (K, B) index, as one index_select (the same rows, faster on CPU)."""
            return t.index_select(0, rows.reshape(-1)).view(*rows.shape, *t.shape[1:])

        def batch_loss(rows: torch.Tensor) -> torch.Tensor:
            return self._loss(take(x_tr, rows), take(y_tr, rows), None if wt is None else take(wt, rows))

        def val_score() -> torch.Tensor:
            total = torch.zeros(k, device=self.device)
            for i in range(0, x_va.shape[0], _PREDICT_CHUNK):
                xb, yb = x_va[i:i + _PREDICT_CHUNK], y_va[i:i + _PREDICT_CHUNK]
                wb = None if wv is None else wv[i:i + _PREDICT_CHUNK].unsqueeze(0).expand(k, *yb.shape)
                total += self._val_loss(xb.unsqueeze(0).expand(k, *xb.shape), yb.unsqueeze(0).expand(k, *yb.shape),
                                        wb)
            return total / x_va.shape[0]

        epochs = cfg.epochs or self.default_epochs
        self.record = run_training(self.core, k, train.n, batch_loss, val_score, gens, epochs, cfg,
                                   self.device, desc=f"{self.kind} x{k}")
        self.record.n_params = self.n_params
        self.core.eval()
        return self

    def _chunked_forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x (n, ...)`` standardized -> ``(K, n, d_out)`` standardized, in chunks, no grad."""
        outs = []
        with torch.no_grad():
            for i in range(0, x.shape[0], _PREDICT_CHUNK):
                xb = x[i:i + _PREDICT_CHUNK]
                outs.append(self._forward(xb.unsqueeze(0).expand(self.n_members, *xb.shape)))
        return torch.cat(outs, dim=1)

    def predict_members_standardized(self, states: np.ndarray, actions: np.ndarray,
                                     history: tuple[np.ndarray, np.ndarray] | None = None) -> torch.Tensor:
        """Each member's raw output ``(K, n, d_out)`` on the physical outputs, in the training targets'
        standardized units (Δ / σ_Δ, no decode): what a committee's disagreement is measured in."""
        states, actions = self._check_arrays(states, actions)
        return self._chunked_forward(self._standardize_x(self._raw_inputs(states, actions, history)))

    def predict_members(self, states: np.ndarray, actions: np.ndarray,
                        history: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Each member's ŝ_{t+1}: ``(K, n, d_s)`` for states ``(n, d_s)``, actions ``(n, d_a)``.

        ``history`` (R-ICWM only): past states ``(n, τ, d_s)`` and actions ``(n, τ, d_a)``, oldest first.
        """
        states, actions = self._check_arrays(states, actions)
        return self._decode(self.predict_members_standardized(states, actions, history), states)

    def predict(self, states: np.ndarray, actions: np.ndarray,
                history: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """ŝ_{t+1} ``(n, d_s)``: the mean over ensemble members (derived outputs rebuilt from it)."""
        members = self.predict_members(states, actions, history)
        if self.n_members == 1:
            return members[0]
        states = np.asarray(states, dtype=np.float64)
        return self.derived.complete(states, members.mean(axis=0)[:, self.outputs])

    def predict_dataset(self, data: Transitions) -> np.ndarray:
        """ŝ_{t+1} ``(n, d_s)`` for every row of ``data`` (history rebuilt from its episodes)."""
        if (data.state_names, data.action_names) != (self.state_names, self.action_names):
            raise DatasetError("data: variable names differ from the model's")
        return self.predict(data.states, data.actions, self.history_for(data))

    def predict_dataset_members(self, data: Transitions) -> np.ndarray:
        """Each member's ŝ_{t+1} ``(K, n, d_s)`` for every row of ``data``."""
        if (data.state_names, data.action_names) != (self.state_names, self.action_names):
            raise DatasetError("data: variable names differ from the model's")
        return self.predict_members(data.states, data.actions, self.history_for(data))

    @property
    def target_std(self) -> np.ndarray:
        """``(d_s,)`` training std of s_{t+1} over its observed entries (the unit of "normalized"
        widths and errors). A checkpoint saved before 2026-12-24 counted the -99 of hidden entries in
        it: ``target_std_observed`` is False for one."""
        if self.core is None:
            raise NotFittedError(f"{self.kind}: call fit() or load() first")
        return self._stats["s_std"].cpu().numpy().astype(np.float64)

    # ---- checkpoints ----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the checkpoint directory ``path`` (created if missing); returns it."""
        if self.core is None or self.record is None:
            raise NotFittedError(f"{self.kind}: call fit() before save()")
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        tensors = {"core": {k: v.cpu() for k, v in self.core.state_dict().items()},
                   "stats": {k: v.cpu() for k, v in self._stats.items()}}
        buf = io.BytesIO()
        torch.save(tensors, buf)
        blob = buf.getvalue()
        manifest = {
            "schema_version": SCHEMA_VERSION,
            "kind": self.kind,
            "model_config": asdict(self.config),
            "train_config": asdict(self.train_config),
            "state_names": list(self.state_names),
            "action_names": list(self.action_names),
            "derived": {**self.derived.to_dict(), **self.derived.describe()},
            "mask": None if self.gate is None else {
                "shape": list(self.gate.shape), "values": self.gate.astype(float).tolist(),
                "sha256": _sha256(self.gate.tobytes())},
            "n_params": self.n_params,
            "record": asdict(self.record),
            "weights_sha256": _sha256(blob),
            "target_std_over": "observed entries",
        }
        atomic_write_bytes(path / "weights.pt", blob)
        write_manifest(path / "manifest.json", manifest)   # self-hashed: load refuses any edit
        return path

    @staticmethod
    def load(path: str | os.PathLike, device: str = "auto") -> "WorldModel":
        """Load a checkpoint written by :meth:`save` (any kind); verifies the weights' hash."""
        path = Path(path)
        manifest, blob = read_checkpoint(path, "weights.pt", "weights_sha256", schema_version=SCHEMA_VERSION)
        cls = WorldModel._registry.get(manifest.get("kind", ""))
        if cls is None:
            raise CheckpointError(f"kind: unknown model kind {manifest.get('kind')!r}")
        try:
            train_cfg = dataclasses.replace(TrainConfig(**manifest["train_config"]), device=device)
            model_cfg = ModelConfig(**manifest["model_config"])
        except (KeyError, TypeError, ValueError) as err:
            raise CheckpointError(f"model_config/train_config: {path / 'manifest.json'}: {err}") from err
        model = cls(model_cfg, train_cfg)
        model.state_names = tuple(manifest["state_names"])
        model.action_names = tuple(manifest["action_names"])
        d = manifest["derived"]
        model.derived = DerivedOutputs(model.state_names, d["agent_radius"], d["lidar_range"], d["rebuild"])
        mask = manifest["mask"]
        model.gate = None if mask is None else np.asarray(mask["values"], dtype=np.float32).reshape(mask["shape"])
        if model.gate is not None and _sha256(model.gate.tobytes()) != mask["sha256"]:
            raise CheckpointError("mask: stored gate values do not match their sha256")
        model.record = TrainRecord.from_dict(manifest["record"])
        model.target_std_observed = manifest.get("target_std_over") == "observed entries"
        model.device = resolve_device(device)
        tensors = torch.load(io.BytesIO(blob), map_location=model.device, weights_only=True)
        gens = member_generators(0, model.n_members)
        gate_t = None if model.gate is None else torch.tensor(model.gate)
        model.core = model._build_core(model.d_s, model.d_a, len(model.outputs), gate_t, gens).to(model.device)
        model.core.load_state_dict(tensors["core"])
        model.core.eval()
        model._stats = {k: v.to(model.device) for k, v in tensors["stats"].items()}
        model._noise = torch.Generator(device=model.device).manual_seed(model.train_config.seed)
        return model


def load_model(path: str | os.PathLike, device: str = "auto") -> WorldModel:
    """Load any world-model checkpoint directory."""
    return WorldModel.load(path, device)


def mlp_params(d_in: int, width: int, n_hidden_layers: int, d_out: int) -> int:
    """Parameters of one ReLU MLP ``d_in -> width (x n_hidden_layers) -> d_out`` (weights + biases)."""
    sizes = [d_in] + [width] * n_hidden_layers + [d_out]
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))


def capacity_matched_width(n_params: int, d_in: int, d_out: int, n_hidden_layers: int = 3) -> int:
    """The smallest hidden width whose dense MLP has at least ``n_params`` parameters (an AWM as
    large as, e.g., a matrix-gate model's d_out per-output networks together)."""
    width = 1
    while mlp_params(d_in, width, n_hidden_layers, d_out) < n_params:
        width += 1
    return width
