"""MAPPO networks (the paper's table), the deterministic MAPPO expert, and its checkpoint format.

Actor: decentralised, one ``MultiAgentMLP`` (centralized=False, share_params=False as the paper's
table) mapping each agent's observation to the parameters of its action distribution.
Critic: centralised, ``MultiAgentMLP`` (centralized=True) over all agents' observations.

Action heads (:class:`ActionHead`): every action dimension is continuous (a TanhNormal on
[-1, 1], the loc and scale from torchrl's ``NormalParamExtractor``) except the env's binary
dimensions (``EnvSettings.binary_actions``: two_door's ``interact``), which are a Bernoulli whose outcome
b in {0, 1} is sent to the env as ``2 b - 1`` in {-1, +1}. The env's action space stays the box
[-1, 1]^d (the sigma-mixture's uniform random action is unchanged: a uniform interact is > 0,
i.e. a toggle, half of the time); the head only restricts what the policy emits to the two values
the env's rule distinguishes (``interact > 0`` toggles). MLP output layout per agent:
``[loc (c), scale (c), logits (k)]`` for c continuous and k binary dimensions.

pi_exp (the deterministic expert) is torchrl's deterministic sample of the TanhNormal,
``tanh(loc)``: the distribution's median (tanh is monotone), used because a TanhNormal has no
closed-form mean; for a binary dimension it is the Bernoulli's mode (``+1`` where logit > 0).
Training samples from the distribution; evaluation and collection use pi_exp.

A checkpoint folder holds ``policy.pt`` (``{"config": ..., "dims": ..., "actor": state_dict}``)
and ``manifest.json`` (env, layout hash, frames, seed, evaluation score, training command,
sha256 of policy.pt).
"""

from __future__ import annotations

import io
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal

from icwm_mj.envs.core import Sim
from icwm_mj.io import CheckpointError, ManifestError, read_manifest, verify_data
from icwm_mj.settings import MappoConfig


@dataclass(frozen=True)
class Dims:
    n_agents: int
    obs_dim: int
    action_dim: int
    binary: tuple[int, ...] = ()      # Bernoulli action dimensions (EnvSettings.binary_actions)

    def __post_init__(self):
        object.__setattr__(self, "binary", tuple(int(i) for i in self.binary))
        if any(not 0 <= i < self.action_dim for i in self.binary) or len(set(self.binary)) != len(self.binary):
            raise ValueError(f"binary action dims {self.binary} invalid for action_dim {self.action_dim}")

    @property
    def continuous(self) -> tuple[int, ...]:
        return tuple(i for i in range(self.action_dim) if i not in self.binary)


class ActionHead(nn.Module):
    """The action distribution over an actor MLP's raw outputs ``[loc (c), scale (c), logits (k)]``.

    Continuous dimensions: TanhNormal(loc, scale) on [-1, 1] with the scale from torchrl's
    ``NormalParamExtractor`` (biased softplus). Training stores the pre-tanh Gaussian sample
    ``pre``: the log-probability ratio of two policies at the same action is then exact (the tanh
    Jacobian cancels). Binary dimensions: Bernoulli(sigmoid(logit)), sent to the env as 2b - 1.
    """

    def __init__(self, dims: Dims):
        super().__init__()
        self.cont = list(dims.continuous)
        self.bin = list(dims.binary)
        self.action_dim = dims.action_dim
        self.extract = NormalParamExtractor()

    @property
    def n_outputs(self) -> int:
        return 2 * len(self.cont) + len(self.bin)

    def params(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        c = len(self.cont)
        loc, scale = self.extract(out[..., :2 * c])
        return loc, scale, out[..., 2 * c:]

    def _assemble(self, cont: torch.Tensor, bits: torch.Tensor) -> torch.Tensor:
        if not self.bin:
            return cont
        a = cont.new_empty((*cont.shape[:-1], self.action_dim))
        a[..., self.cont] = cont
        if self.bin:
            a[..., self.bin] = 2.0 * bits - 1.0
        return a

    def sample(self, out: torch.Tensor, generator: torch.Generator | None = None
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(pre, bits, env action, log-prob) of one sample per row."""
        loc, scale, logits = self.params(out)
        eps = torch.randn(loc.shape, generator=generator)
        pre = loc + scale * eps
        lp = (-0.5 * eps * eps - scale.log()).sum(-1) - 0.5 * np.log(2 * np.pi) * len(self.cont)
        if self.bin:
            bits = (torch.rand(logits.shape, generator=generator) < torch.sigmoid(logits)).to(out.dtype)
            lp = lp - nn.functional.binary_cross_entropy_with_logits(logits, bits, reduction="none").sum(-1)
        else:
            bits = logits      # (..., 0)
        return pre, bits, self._assemble(torch.tanh(pre), bits), lp

    def log_prob(self, out: torch.Tensor, pre: torch.Tensor, bits: torch.Tensor) -> torch.Tensor:
        """Log-density of (pre, bits) summed over action dimensions, without the tanh Jacobian
        (which does not depend on the parameters)."""
        loc, scale, logits = self.params(out)
        z = (pre - loc) / scale
        lp = (-0.5 * z * z - scale.log() - 0.5 * np.log(2 * np.pi)).sum(-1)
        if self.bin:
            lp = lp - nn.functional.binary_cross_entropy_with_logits(logits, bits, reduction="none").sum(-1)
        return lp

    def entropy(self, out: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Entropy per row: a one-sample reparameterised estimate for the TanhNormal part (what
        torchrl's ClipPPOLoss uses, since TanhNormal has no closed form), exact for Bernoulli."""
        loc, scale, logits = self.params(out)
        eps = torch.randn(loc.shape, generator=generator)
        pre = loc + scale * eps
        lp = (-0.5 * eps * eps - scale.log() - 0.5 * np.log(2 * np.pi)).sum(-1)
        jac = (2.0 * (np.log(2.0) - pre - nn.functional.softplus(-2.0 * pre))).sum(-1)   # log(1 - tanh^2)
        ent = -(lp - jac)
        if self.bin:
            p = torch.sigmoid(logits)
            ent = ent + nn.functional.binary_cross_entropy_with_logits(logits, p, reduction="none").sum(-1)
        return ent

    def log_prob_entropy(self, out: torch.Tensor, pre: torch.Tensor, bits: torch.Tensor,
                         generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`log_prob` and :meth:`entropy` from one pass over the parameters (the PPO loss)."""
        loc, scale, logits = self.params(out)
        log_scale = scale.log()
        z = (pre - loc) / scale
        half_log_2pi = 0.5 * np.log(2 * np.pi)
        lp = (-0.5 * z * z - log_scale - half_log_2pi).sum(-1)
        eps = torch.randn(loc.shape, generator=generator)
        pre_r = loc + scale * eps
        jac = 2.0 * (np.log(2.0) - pre_r - nn.functional.softplus(-2.0 * pre_r))
        ent = (0.5 * eps * eps + log_scale + half_log_2pi + jac).sum(-1)
        if self.bin:
            lp = lp - nn.functional.binary_cross_entropy_with_logits(logits, bits, reduction="none").sum(-1)
            p = torch.sigmoid(logits)
            ent = ent + nn.functional.binary_cross_entropy_with_logits(logits, p, reduction="none").sum(-1)
        return lp, ent

    def mode(self, out: torch.Tensor) -> torch.Tensor:
        """pi_exp: tanh(loc) on continuous dimensions, +-1 by the sign of the logit on binary ones."""
        loc, _, logits = self.params(out)
        return self._assemble(torch.tanh(loc), (logits > 0).to(out.dtype))


def action_spec(dims: Dims) -> Composite:
    """The unbatched action spec (n_agents, action_dim) in [-1, 1] under key ("agents", "action")."""
    return Composite(agents=Composite(action=Bounded(-1.0, 1.0, (dims.n_agents, dims.action_dim)),
                                      shape=(dims.n_agents,)))


def build_actor(cfg: MappoConfig, dims: Dims) -> TensorDictModule:
    """The actor as a torchrl module. All-continuous heads: a ``ProbabilisticActor`` with a
    TanhNormal (torchrl's own sampling, log-prob and deterministic mode apply). With binary
    dimensions: a ``TensorDictModule`` writing ``("agents", "loc"|"scale"|"logits")``; its
    distribution is :class:`ActionHead`. Either way :func:`actor_mlp` is the trained network."""
    head = ActionHead(dims)
    mlp = MultiAgentMLP(n_agent_inputs=dims.obs_dim, n_agent_outputs=head.n_outputs, n_agents=dims.n_agents,
                        centralized=False, share_params=False, depth=cfg.actor_depth, num_cells=cfg.actor_cells,
                        activation_class=nn.ReLU)
    if dims.binary:
        class _Params(nn.Module):
            def forward(self, out):
                return head.params(out)
        return TensorDictModule(nn.Sequential(mlp, _Params()), in_keys=[("agents", "observation")],
                                out_keys=[("agents", "loc"), ("agents", "scale"), ("agents", "logits")])
    module = TensorDictModule(nn.Sequential(mlp, NormalParamExtractor()), in_keys=[("agents", "observation")],
                              out_keys=[("agents", "loc"), ("agents", "scale")])
    return ProbabilisticActor(module, spec=action_spec(dims), in_keys=[("agents", "loc"), ("agents", "scale")],
                              out_keys=[("agents", "action")], distribution_class=TanhNormal,
                              distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True)


def actor_mlp(actor: TensorDictModule) -> MultiAgentMLP:
    """The actor's ``MultiAgentMLP`` (raw outputs ``[loc, scale, logits]``, see :class:`ActionHead`)."""
    seq = actor.module[0].module if isinstance(actor, ProbabilisticActor) else actor.module
    return seq[0]


def build_critic(cfg: MappoConfig, dims: Dims) -> TensorDictModule:
    net = MultiAgentMLP(n_agent_inputs=dims.obs_dim, n_agent_outputs=1, n_agents=dims.n_agents, centralized=True,
                        share_params=False, depth=cfg.critic_depth, num_cells=cfg.critic_cells,
                        activation_class=nn.ReLU)
    return TensorDictModule(net, in_keys=[("agents", "observation")], out_keys=[("agents", "state_value")])


class StackedMLP(nn.Module):
    """The function of a non-shared torchrl ``MultiAgentMLP``, evaluated on the same parameters
    (its stacked ``params``, gradients flow into them) as one batched matmul per layer instead of
    torchrl's ``vmap`` over a functional call: identical outputs, about 2.5x faster forward and
    backward at the trainer's sizes. Input (..., n_agents, d), output (..., n_agents, out)."""

    def __init__(self, mlp: MultiAgentMLP):
        super().__init__()
        if mlp.share_params:
            raise ValueError("StackedMLP covers share_params=False only")
        self.mlp = mlp
        self._layers: list = []
        for name, layer in mlp._empty_net.named_children():
            if isinstance(layer, nn.Linear):   # the Parameter objects (stable under load_state_dict)
                self._layers.append(((mlp.params[name, "weight"], mlp.params[name, "bias"]), True))
            elif isinstance(layer, (nn.ReLU, nn.Tanh, nn.ELU, nn.LeakyReLU)):
                self._layers.append((layer, False))
            else:
                raise ValueError(f"StackedMLP: unsupported layer {layer!r}")

    def agent_major(self, x: torch.Tensor) -> torch.Tensor:
        """(n, N, out) from agent-major input: (n, N, d) for a decentralised net, the joint
        (N, n * d) for a centralised one (no transposes, so no copies, forward or backward)."""
        m = self.mlp
        first = True
        h = x   # running activation (the first layer is always Linear, so x itself is never activated in place)
        for layer, linear in self._layers:
            if not linear:
                h = torch.relu_(h) if isinstance(layer, nn.ReLU) else layer(h)   # relu in place: no copy
                continue
            w, b = layer
            if first and m.centralized:          # every agent's net reads the same joint input: one mm
                h = torch.addmm(b.reshape(-1), x, w.reshape(-1, w.shape[-1]).t())
                h = h.view(-1, m.n_agents, w.shape[1]).transpose(0, 1)          # (n, N, h)
            else:
                h = torch.baddbmm(b.unsqueeze(1), x if first else h, w.transpose(1, 2))
            first = False
        return h

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, lead = self.mlp.n_agents, x.shape[:-2]
        if self.mlp.centralized:
            inp = x.reshape(-1, n * x.shape[-1])
        else:
            inp = x.reshape(-1, n, x.shape[-1]).transpose(0, 1)
        h = self.agent_major(inp)
        return h.transpose(0, 1).reshape(*lead, n, h.shape[-1])


def deterministic_actions(actor: TensorDictModule, obs: torch.Tensor, dims: Dims | None = None) -> torch.Tensor:
    """pi_exp: (B, n, action_dim) for observations (B, n, obs_dim): tanh(loc) (torchrl's
    DETERMINISTIC sample) for a ProbabilisticActor, :meth:`ActionHead.mode` with binary dims."""
    if dims is not None and dims.binary:
        with torch.no_grad():
            return ActionHead(dims).mode(actor_mlp(actor)(obs))
    td = TensorDict({"agents": TensorDict({"observation": obs}, batch_size=obs.shape[:2])}, batch_size=obs.shape[:1])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return actor(td).get(("agents", "action"))


def policy_bytes(cfg: MappoConfig, dims: Dims, actor: TensorDictModule) -> bytes:
    buf = io.BytesIO()
    state = {k: v.detach().clone() for k, v in actor.state_dict().items()}   # own storage (no flat-buffer views)
    torch.save({"config": asdict(cfg), "dims": asdict(dims), "actor": state}, buf)
    return buf.getvalue()


class MappoExpert:
    """A trained MAPPO actor as a deterministic :class:`~icwm_mj.experts.base.Expert`."""

    def __init__(self, env: str, cfg: MappoConfig, dims: Dims, actor: TensorDictModule, tag: str, digest: str):
        self.env = env
        self.cfg = cfg
        self.dims = dims
        self.actor = actor.eval()
        self.id = f"mappo/{tag}@{digest[:12]}"

    @classmethod
    def load(cls, folder: str | Path) -> MappoExpert:
        """Load ``folder``/policy.pt, checking the self-hashed ``folder``/manifest.json (any edit
        is refused, naming the field) and the policy's sha256 against it."""
        folder = Path(folder)
        man_path, pol_path = folder / "manifest.json", folder / "policy.pt"
        for p in (man_path, pol_path):
            if not p.exists():
                raise CheckpointError(f"{p}: missing")
        try:
            manifest = read_manifest(man_path)
            verify_data(pol_path, manifest.get("policy_sha256"), field="policy_sha256")
        except ManifestError as err:
            raise CheckpointError(str(err)) from err
        digest = manifest["policy_sha256"]
        blob = torch.load(pol_path, map_location="cpu", weights_only=True)
        cfg, dims = MappoConfig(**blob["config"]), Dims(**blob["dims"])
        actor = build_actor(cfg, dims)
        actor.load_state_dict(blob["actor"])
        return cls(manifest["env"], cfg, dims, actor, folder.name, digest)

    def act(self, obs: np.ndarray, sim: Sim) -> np.ndarray:
        """pi_exp (B, n, action_dim) in [-1, 1] from the observations alone."""
        if obs.shape[1:] != (self.dims.n_agents, self.dims.obs_dim):
            raise ValueError(f"obs: expected (B, {self.dims.n_agents}, {self.dims.obs_dim}), got {obs.shape}")
        a = deterministic_actions(self.actor, torch.as_tensor(obs, dtype=torch.float32), self.dims)
        return a.numpy().astype(np.float64).clip(-1.0, 1.0)
