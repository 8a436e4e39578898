"""torchrl ``EnvBase`` over a batched :class:`~icwm_mj.envs.core.Sim` (group key ``agents``).

Keys: ``("agents", "observation")`` (B, n, obs_dim), ``("agents", "action")`` (B, n, action_dim)
in [-1, 1], ``("agents", "reward")`` (B, n, 1), root ``state`` (B, n_state) for a centralised
critic, and shared ``done``/``terminated``/``truncated`` (B, 1). ``_reset`` masks reset only the
given worlds, as torchrl collectors do after an episode ends.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from icwm_mj.envs.core import Sim


class SimTorchRLEnv(EnvBase):
    """A torchrl view of B worlds; float32 tensors on CPU."""

    _has_frame_skip = True  # else torchrl's metaclass silently wraps an env with frame_skip in FrameSkipTransform

    def __init__(self, sim: Sim):
        super().__init__(batch_size=torch.Size([sim.B]), device="cpu")
        self.sim = sim
        B, n = sim.B, sim.n_agents
        self.n_agents = n
        obs_dim, n_state = sim.obs_dim, len(sim.schema)
        self.observation_spec = Composite(
            agents=Composite(observation=Unbounded((B, n, obs_dim)), shape=(B, n)),
            state=Unbounded((B, n_state)), shape=(B,))
        self.action_spec = Composite(
            agents=Composite(action=Bounded(-1.0, 1.0, (B, n, sim.action_dim)), shape=(B, n)), shape=(B,))
        self.reward_spec = Composite(agents=Composite(reward=Unbounded((B, n, 1)), shape=(B, n)), shape=(B,))
        self.done_spec = Composite(
            done=Categorical(2, (B, 1), dtype=torch.bool),
            terminated=Categorical(2, (B, 1), dtype=torch.bool),
            truncated=Categorical(2, (B, 1), dtype=torch.bool), shape=(B,))

    def _td(self, state: np.ndarray) -> dict:
        obs = torch.as_tensor(self.sim.observations(state), dtype=torch.float32)
        return {"agents": TensorDict({"observation": obs}, batch_size=(self.sim.B, self.n_agents)),
                "state": torch.as_tensor(state, dtype=torch.float32)}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        ids = None
        if tensordict is not None and "_reset" in tensordict.keys():
            ids = tensordict.get("_reset").reshape(self.sim.B).nonzero().squeeze(-1).numpy()
        state = self.sim.reset(ids)
        z = torch.zeros((self.sim.B, 1), dtype=torch.bool)
        return TensorDict({**self._td(state), "done": z, "terminated": z.clone(), "truncated": z.clone()},
                          batch_size=self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        u = tensordict.get(("agents", "action")).detach().cpu().numpy().astype(np.float64)
        r = self.sim.step(u)
        term = torch.as_tensor(r.terminated).reshape(-1, 1)
        trunc = torch.as_tensor(r.truncated).reshape(-1, 1)
        td = self._td(r.state)
        td["agents"]["reward"] = torch.as_tensor(r.reward, dtype=torch.float32).unsqueeze(-1)
        return TensorDict({**td, "done": term | trunc, "terminated": term, "truncated": trunc},
                          batch_size=self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        self.sim.rng = np.random.default_rng(seed)
