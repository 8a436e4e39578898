"""MAPPO networks (the paper's table), the deterministic MAPPO expert, and its checkpoint format.

Actor: decentralised, one ``MultiAgentMLP`` (centralized=False, share_params=False as the paper's
table) mapping each agent's observation to the loc and scale of a TanhNormal on [-1, 1]^d.
Critic: centralised, ``MultiAgentMLP`` (centralized=True) over all agents' observations.

pi_exp (the deterministic expert) is torchrl's deterministic sample of the TanhNormal,
``tanh(loc)``: the distribution's median (tanh is monotone), used because a TanhNormal has no
closed-form mean. Training samples from the distribution; evaluation and collection use pi_exp.

A checkpoint folder holds ``policy.pt`` (``{"config": ..., "dims": ..., "actor": state_dict}``)
and ``manifest.json`` (env, layout hash, frames, seed, evaluation score, training command,
sha256 of policy.pt).
"""

from __future__ import annotations

import io
import json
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
from icwm_mj.io import sha256_file


class CheckpointError(ValueError):
    """A checkpoint folder is missing a file, or its policy does not match its manifest."""


@dataclass(frozen=True)
class MappoConfig:
    """Networks and PPO constants. Paper-table fields first; rollout/optimisation sizes (not in
    the table) after."""

    actor_cells: int = 64
    actor_depth: int = 2
    critic_cells: int = 64
    critic_depth: int = 2
    lr: float = 5e-4
    max_grad_norm: float = 1.0
    value_coeff: float = 0.5
    clip_epsilon: float = 0.2
    gamma: float = 0.99
    lmbda: float = 0.9
    entropy_coeff: float = 0.01
    worlds: int = 64              # batched worlds per rollout
    rollout_steps: int = 100      # steps per world per iteration (frames_per_batch = worlds x steps)
    epochs: int = 8
    minibatch: int = 800
    eval_every: int = 10          # iterations between deterministic evaluations (checkpoint selection)
    eval_episodes: int = 32
    shaping: str = "default"      # training reward shaping (icwm_mj.experts.train.SHAPING)


PAPER: dict[str, MappoConfig] = {
    "navigation": MappoConfig(),
    "give_way": MappoConfig(actor_cells=16, critic_cells=16),
    "two_door": MappoConfig(actor_depth=3, critic_depth=3, max_grad_norm=0.5, gamma=0.9, lmbda=0.8,
                            entropy_coeff=0.001),
}


@dataclass(frozen=True)
class Dims:
    n_agents: int
    obs_dim: int
    action_dim: int


def action_spec(dims: Dims) -> Composite:
    """The unbatched action spec (n_agents, action_dim) in [-1, 1] under key ("agents", "action")."""
    return Composite(agents=Composite(action=Bounded(-1.0, 1.0, (dims.n_agents, dims.action_dim)),
                                      shape=(dims.n_agents,)))


def build_actor(cfg: MappoConfig, dims: Dims) -> ProbabilisticActor:
    net = nn.Sequential(
        MultiAgentMLP(n_agent_inputs=dims.obs_dim, n_agent_outputs=2 * dims.action_dim, n_agents=dims.n_agents,
                      centralized=False, share_params=False, depth=cfg.actor_depth, num_cells=cfg.actor_cells,
                      activation_class=nn.ReLU),
        NormalParamExtractor())
    module = TensorDictModule(net, in_keys=[("agents", "observation")],
                              out_keys=[("agents", "loc"), ("agents", "scale")])
    return ProbabilisticActor(module, spec=action_spec(dims), in_keys=[("agents", "loc"), ("agents", "scale")],
                              out_keys=[("agents", "action")], distribution_class=TanhNormal,
                              distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True)


def build_critic(cfg: MappoConfig, dims: Dims) -> TensorDictModule:
    net = MultiAgentMLP(n_agent_inputs=dims.obs_dim, n_agent_outputs=1, n_agents=dims.n_agents, centralized=True,
                        share_params=False, depth=cfg.critic_depth, num_cells=cfg.critic_cells,
                        activation_class=nn.ReLU)
    return TensorDictModule(net, in_keys=[("agents", "observation")], out_keys=[("agents", "state_value")])


def deterministic_actions(actor: ProbabilisticActor, obs: torch.Tensor) -> torch.Tensor:
    """pi_exp: (B, n, action_dim) = tanh(loc) for observations (B, n, obs_dim)."""
    td = TensorDict({"agents": TensorDict({"observation": obs}, batch_size=obs.shape[:2])}, batch_size=obs.shape[:1])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return actor(td).get(("agents", "action"))


def policy_bytes(cfg: MappoConfig, dims: Dims, actor: ProbabilisticActor) -> bytes:
    buf = io.BytesIO()
    torch.save({"config": asdict(cfg), "dims": asdict(dims), "actor": actor.state_dict()}, buf)
    return buf.getvalue()


class MappoExpert:
    """A trained MAPPO actor as a deterministic :class:`~icwm_mj.experts.base.Expert`."""

    def __init__(self, env: str, cfg: MappoConfig, dims: Dims, actor: ProbabilisticActor, tag: str, digest: str):
        self.env = env
        self.cfg = cfg
        self.dims = dims
        self.actor = actor.eval()
        self.id = f"mappo/{tag}@{digest[:12]}"

    @classmethod
    def load(cls, folder: str | Path) -> MappoExpert:
        """Load ``folder``/policy.pt, checking its sha256 against ``folder``/manifest.json."""
        folder = Path(folder)
        man_path, pol_path = folder / "manifest.json", folder / "policy.pt"
        for p in (man_path, pol_path):
            if not p.exists():
                raise CheckpointError(f"{p}: missing")
        manifest = json.loads(man_path.read_text())
        digest = sha256_file(pol_path)
        if manifest.get("policy_sha256") != digest:
            raise CheckpointError(f"{pol_path}: sha256 {digest[:12]} does not match manifest policy_sha256 "
                                  f"{str(manifest.get('policy_sha256'))[:12]}")
        blob = torch.load(pol_path, map_location="cpu", weights_only=True)
        cfg, dims = MappoConfig(**blob["config"]), Dims(**blob["dims"])
        actor = build_actor(cfg, dims)
        actor.load_state_dict(blob["actor"])
        return cls(manifest["env"], cfg, dims, actor, folder.name, digest)

    def act(self, obs: np.ndarray, sim: Sim) -> np.ndarray:
        """pi_exp (B, n, action_dim) in [-1, 1] from the observations alone."""
        if obs.shape[1:] != (self.dims.n_agents, self.dims.obs_dim):
            raise ValueError(f"obs: expected (B, {self.dims.n_agents}, {self.dims.obs_dim}), got {obs.shape}")
        a = deterministic_actions(self.actor, torch.as_tensor(obs, dtype=torch.float32))
        return a.numpy().astype(np.float64).clip(-1.0, 1.0)
