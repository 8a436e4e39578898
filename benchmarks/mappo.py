"""MAPPO training throughput: frames per CPU-second of our loop vs torchrl's multi-agent MAPPO
reference logic, in the same run.

Rows (same networks, same frames per batch, same PPO epochs and minibatch size, torch at 1 thread):
  * ours: :class:`icwm_mj.experts.train.Learner` on ``navigation`` (2 agents, full) - a rollout
    of ``worlds x rollout_steps`` frames from ``Sim`` directly, GAE, ``epochs`` passes of clipped
    PPO over minibatches.
  * torchrl reference: the logic of ``sota-implementations/multiagent/mappo_ippo.py`` (torchrl
    0.15 names): ``VmasEnv("navigation")`` with ``RewardSum``, ``ProbabilisticActor`` (TanhNormal)
    and a centralised ``MultiAgentMLP`` critic, ``Collector`` with the done-expanding post-proc,
    ``ReplayBuffer(LazyTensorStorage, SamplerWithoutReplacement)``, ``ClipPPOLoss`` + GAE, Adam
    and grad-norm clipping. Needs ``vmas`` (the ``bench`` extra); skipped without it.

Both use the networks of our navigation expert (``settings_for("navigation").mappo``: actor and critic 64x2,
ReLU, share_params=False) and its batch (64 worlds x 100 steps = 6,400 frames, 8 epochs of
minibatch 800). A frame is one step of one world (torchrl's ``tensordict.numel()``). CPU time is
``time.process_time``; the two loops are timed in alternating rounds and the median is reported.

``python benchmarks/mappo.py [--quick] [--iterations K] [--rounds R]``; goal: ratio >= 3. The last
line is the JSON ``{"benchmark": "mappo", "rows": [{name, ours, baseline, ratio, unit}]}``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch


def ours(cfg):
    from icwm_mj.envs import make
    from icwm_mj.experts.train import Learner, ShapedWorlds, env_dims
    sim = make("navigation", n_agents=2, batch=cfg.worlds, seed=0)
    learner = Learner(cfg, env_dims("navigation", sim), ShapedWorlds(sim, "none", cfg.gamma), seed=0)

    def iteration() -> int:
        learner.iterate()
        return cfg.worlds * cfg.rollout_steps
    return iteration


def torchrl_reference(cfg):
    """One call = one iteration of mappo_ippo.py's loop (collect, GAE, epochs x minibatches)."""
    try:
        from torchrl.envs.libs.vmas import VmasEnv
    except ImportError:
        return None
    try:
        import vmas  # noqa: F401
    except ImportError:
        return None
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.envs import RewardSum, TransformedEnv
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    frames = cfg.worlds * cfg.rollout_steps
    env = VmasEnv(scenario="navigation", num_envs=cfg.worlds, continuous_actions=True,
                  max_steps=cfg.rollout_steps, device="cpu", seed=0, n_agents=2)
    env = TransformedEnv(env, RewardSum(in_keys=[env.reward_key], out_keys=[("agents", "episode_reward")]))
    obs_dim = env.observation_spec["agents", "observation"].shape[-1]
    act_spec = env.full_action_spec_unbatched
    actor_net = nn.Sequential(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * env.full_action_spec["agents", "action"].shape[-1],
                      n_agents=env.n_agents, centralized=False, share_params=False, depth=cfg.actor_depth,
                      num_cells=cfg.actor_cells, activation_class=nn.ReLU),
        NormalParamExtractor())
    policy = ProbabilisticActor(
        module=TensorDictModule(actor_net, in_keys=[("agents", "observation")],
                                out_keys=[("agents", "loc"), ("agents", "scale")]),
        spec=act_spec, in_keys=[("agents", "loc"), ("agents", "scale")], out_keys=[env.action_key],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": act_spec[("agents", "action")].space.low,
                             "high": act_spec[("agents", "action")].space.high},
        return_log_prob=True)
    critic = ValueOperator(
        module=MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=env.n_agents, centralized=True,
                             share_params=False, depth=cfg.critic_depth, num_cells=cfg.critic_cells,
                             activation_class=nn.ReLU),
        in_keys=[("agents", "observation")])

    def done_transform(td):   # mappo_ippo.py's DoneTransform: shared done -> per-agent done
        shape = td.get_item_shape(("next", env.reward_key))
        for k in ("done", "terminated"):
            td.set(("next", "agents", k), td.get(("next", k)).unsqueeze(-1).expand(shape))
        return td

    collector = Collector(env, policy, device="cpu", storing_device="cpu", frames_per_batch=frames,
                          total_frames=-1, postproc=done_transform, auto_register_policy_transforms=False)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(),
                                    batch_size=cfg.minibatch)
    loss = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=cfg.clip_epsilon,
                       entropy_coeff=cfg.entropy_coeff, critic_coeff=cfg.value_coeff, normalize_advantage=False)
    loss.set_keys(reward=env.reward_key, action=env.action_key, done=("agents", "done"),
                  terminated=("agents", "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=cfg.gamma, lmbda=cfg.lmbda)
    optim = torch.optim.Adam(loss.parameters(), cfg.lr)
    it = iter(collector)

    def iteration() -> int:
        td = next(it)
        with torch.no_grad():
            loss.value_estimator(td, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        buffer.extend(td.reshape(-1))
        for _ in range(cfg.epochs):
            for _ in range(frames // cfg.minibatch):
                ld = loss(buffer.sample())
                total = ld["loss_objective"] + ld["loss_critic"] + ld["loss_entropy"]
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg.max_grad_norm)
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()
        return td.numel()
    return iteration


def _rate(fn, iterations: int) -> float:
    t0, n = time.process_time(), 0
    for _ in range(iterations):
        n += fn()
    return n / (time.process_time() - t0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="1 iteration x 3 rounds (about a minute)")
    p.add_argument("--iterations", type=int, default=3, help="iterations per timed round")
    p.add_argument("--rounds", type=int, default=5)
    a = p.parse_args(argv)
    if a.quick:
        a.iterations, a.rounds = 1, 3
    torch.set_num_threads(1)
    from icwm_mj.settings import settings_for
    cfg = settings_for("navigation").mappo
    loops = {"ours": ours(cfg)}
    ref = torchrl_reference(cfg)
    if ref is not None:
        loops["torchrl"] = ref
    for fn in loops.values():     # warm-up iteration (lazy storage, first allocations)
        fn()
    rates: dict = {k: [] for k in loops}
    for _ in range(a.rounds):
        for k, fn in loops.items():
            rates[k].append(_rate(fn, a.iterations))
    med = {k: float(np.median(v)) for k, v in rates.items()}
    print(f"MAPPO training, navigation 2 agents, actor/critic {cfg.actor_cells}x{cfg.actor_depth}, "
          f"{cfg.worlds * cfg.rollout_steps} frames/batch, {cfg.epochs} epochs x minibatch {cfg.minibatch}")
    print(f"{'loop':>10} {'frames per CPU-s':>18}   rounds")
    for k, v in med.items():
        print(f"{k:>10} {v:>18,.0f}   {', '.join(f'{x:,.0f}' for x in rates[k])}")
    rows = []
    if "torchrl" in med:
        ratio = med["ours"] / med["torchrl"]
        print(f"ratio ours / torchrl reference: {ratio:.2f}x (goal >= 3)")
        rows.append({"name": "MAPPO training navigation2 vs torchrl mappo_ippo (VMAS)", "ours": med["ours"],
                     "baseline": med["torchrl"], "ratio": ratio, "unit": "frames/cpu-s"})
    else:
        print("torchrl reference skipped: vmas is not installed (pip install vmas)")
    print(json.dumps({"benchmark": "mappo", "rows": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
