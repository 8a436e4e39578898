"""The training loop shared by every world model: batched members, Adam, progress, early stopping.

All K ensemble members train in the same loop. Member ``k`` shuffles the training rows with its own
generator, so its mini-batches are the ones it would see if it trained alone; the loss is the sum of
the members' losses, and because their parameters are disjoint slices of the stacked tensors (and
Adam is elementwise), each member gets exactly its own gradient step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import torch
from tqdm.auto import tqdm

from icwm_mj.models.errors import ConfigError


@dataclass(frozen=True)
class TrainConfig:
    """How a world model is trained.

    Attributes:
        epochs: passes over the training set; None = the model's paper default (50, C-VAE 100).
        lr: Adam learning rate (paper: 1e-3).
        batch_size: rows per mini-batch and member (paper's motivation study: 128).
        patience: early stopping on the validation loss: stop once no member improved for this many
            epochs; each member's best epoch is restored and recorded. None = run all epochs and keep
            the last weights (the paper's fixed budget, nothing restored).
        seed: member k is seeded with ``seed + k`` (initialization and shuffling).
        ensemble_size: K members trained together in one batched pass.
        n_threads: torch intra-op threads set at the start of ``fit``.
        device: ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda"``.
        progress: show a tqdm bar over epochs.
    """

    epochs: int | None = None
    lr: float = 1e-3
    batch_size: int = 128
    patience: int | None = 10
    seed: int = 0
    ensemble_size: int = 1
    n_threads: int = 1
    device: str = "auto"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.epochs is not None and self.epochs < 1:
            raise ConfigError(f"epochs: must be >= 1 or None, got {self.epochs}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ConfigError(f"lr: must be a positive finite number, got {self.lr}")
        if self.batch_size < 1:
            raise ConfigError(f"batch_size: must be >= 1, got {self.batch_size}")
        if self.patience is not None and self.patience < 1:
            raise ConfigError(f"patience: must be >= 1 or None, got {self.patience}")
        if self.ensemble_size < 1:
            raise ConfigError(f"ensemble_size: must be >= 1, got {self.ensemble_size}")
        if self.n_threads < 1:
            raise ConfigError(f"n_threads: must be >= 1, got {self.n_threads}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ConfigError(f"device: must be 'auto', 'cpu' or 'cuda', got {self.device!r}")


@dataclass
class TrainRecord:
    """What happened during training (stored in the checkpoint manifest).

    ``train_loss[e][k]`` / ``val_score[e][k]``: epoch e, member k (validation score: the training loss
    evaluated on the validation set, i.e. the standardized residual MSE over the predicted outputs
    for world models (the deterministic ELBO for the C-VAE); the NLL for clouds). ``best_epoch[k]``:
    the epoch (0-based) whose weights member k keeps. ``n_params``: trainable parameters per member.
    """

    epochs_run: int = 0
    train_loss: list[list[float]] = field(default_factory=list)
    val_score: list[list[float]] = field(default_factory=list)
    best_epoch: list[int] = field(default_factory=list)
    stopped_early: bool = False
    seconds: float = 0.0
    n_params: int = 0

    @classmethod
    def from_dict(cls, d: dict) -> "TrainRecord":
        return cls(**d)


def resolve_device(name: str) -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device: 'cuda' requested but no CUDA device is available")
    return torch.device(name)


class FusedAdam:
    """Adam exactly as ``torch.optim.Adam(params, lr, fused=True)`` computes it: the same aten kernel
    (``torch._fused_adam_``) on the same state (zero moments, float32 step counts on the parameters'
    device, betas 0.9 / 0.999, eps 1e-8), called directly on one list of parameters.

    ``Optimizer.step`` spends about 0.5 ms per step in per-parameter Python (state lookup, grouping
    by device and dtype, hooks) for a world model's ~20 tensors: a sixth of a C-VAE training step on
    one CPU thread. This keeps the kernel and drops that. All parameters share one device and dtype
    (a world model's do); one without a gradient is left as it is, as Adam leaves it.
    """

    def __init__(self, params, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        self.params = [p for p in params if p.requires_grad]
        if len({(p.device, p.dtype) for p in self.params}) > 1:
            raise ValueError("FusedAdam: parameters of one device and dtype only")
        self.lr, (self.beta1, self.beta2), self.eps = float(lr), betas, eps
        self.exp_avg = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]
        self.steps = [torch.zeros((), dtype=torch.float32, device=p.device) for p in self.params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        live = [i for i, p in enumerate(self.params) if p.grad is not None]
        if not live:
            return
        params, exp_avg, exp_avg_sq, steps = ([xs[i] for i in live] for xs in
                                              (self.params, self.exp_avg, self.exp_avg_sq, self.steps))
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(params, [p.grad for p in params], exp_avg, exp_avg_sq, [], steps,
                           amsgrad=False, lr=self.lr, beta1=self.beta1, beta2=self.beta2, weight_decay=0.0,
                           eps=self.eps, maximize=False, grad_scale=None, found_inf=None)


def run_training(module: torch.nn.Module, members: int, n_train: int,
                 batch_loss: Callable[[torch.Tensor], torch.Tensor],
                 val_score: Callable[[], torch.Tensor], generators: Sequence[torch.Generator],
                 epochs: int, config: TrainConfig, device: torch.device, desc: str) -> TrainRecord:
    """Train ``module`` (parameters stacked over ``members`` along dim 0) and return the record.

    Args:
        batch_loss: rows ``(K, B)`` (one index row per member) -> per-member losses ``(K,)``.
        val_score: -> per-member validation score ``(K,)``, lower is better (run without grad).
        generators: per-member shuffling generators (CPU).
    """
    # fused Adam: one kernel over all stacked parameters, called without Optimizer.step's Python
    opt = FusedAdam(module.parameters(), lr=config.lr)
    record = TrainRecord()
    best = torch.full((members,), float("inf"))
    best_epoch = torch.zeros(members, dtype=torch.long)
    snapshot = {n: p.detach().clone() for n, p in module.named_parameters()} if config.patience else None
    start = time.perf_counter()
    bar = tqdm(range(epochs), desc=desc, disable=not config.progress, leave=False)
    for epoch in bar:
        module.train()
        perms = torch.stack([torch.randperm(n_train, generator=g) for g in generators]).to(device)
        total = torch.zeros(members, device=device)
        for i in range(0, n_train, config.batch_size):
            rows = perms[:, i:i + config.batch_size]
            loss = batch_loss(rows)
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
            total += loss.detach() * rows.shape[1]
        module.eval()
        with torch.no_grad():
            val = val_score().detach().cpu()
        train_loss = (total / n_train).cpu()
        record.train_loss.append(train_loss.tolist())
        record.val_score.append(val.tolist())
        improved = val < best
        best = torch.where(improved, val, best)
        best_epoch = torch.where(improved, torch.tensor(epoch), best_epoch)
        if snapshot is not None and bool(improved.any()):
            keep = improved.to(device)
            for n, p in module.named_parameters():
                view, cur = snapshot[n].view(members, -1), p.detach().view(members, -1)
                view[keep] = cur[keep]
        record.epochs_run = epoch + 1
        bar.set_postfix(train=f"{train_loss.mean():.4g}", val=f"{val.mean():.4g}")
        if config.patience is not None and int((epoch - best_epoch).min()) >= config.patience:
            record.stopped_early = epoch + 1 < epochs
            break
    if snapshot is not None:
        with torch.no_grad():
            for n, p in module.named_parameters():
                p.copy_(snapshot[n])
        record.best_epoch = best_epoch.tolist()
    else:
        record.best_epoch = [record.epochs_run - 1] * members
    record.seconds = time.perf_counter() - start
    return record
