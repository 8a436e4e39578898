"""MAPPO training with torchrl on the batched MuJoCo envs, resumable, with a CSV log and a PNG curve.

``python -m icwm_mj.experts.train --env ENV [--agents N] [--obs MODE] [--frames F] [--out DIR] [--seed S]``

Per iteration: a ``torchrl.collectors.Collector`` gathers ``worlds x rollout_steps`` frames from
B batched worlds (stochastic TanhNormal actions), GAE(gamma, lambda) on the centralised critic,
then ``epochs`` passes of ClipPPO over shuffled minibatches (Adam, lr 5e-4, grad-norm clip).
Every ``eval_every`` iterations pi_exp (tanh(loc)) is scored on ``eval_episodes`` seeded episodes
(selection seeds); the best policy so far (success rate, then mean return) is kept as
``policy.pt``. At the end the kept policy is scored on 100 held-out seeded episodes, and the
manifest records that score and whether it meets the issue's bar.

Files in ``--out`` (default ``assets/experts/<tag>``): ``policy.pt``, ``manifest.json``,
``train_state.pt`` (actor, critic, optimiser, counters, log; resuming continues from it up to
``--frames`` in total), ``log.csv``, ``reward.png``. All are written atomically.

Rewards: the env's own reward is what is logged and evaluated. Training adds potential-based
shaping ``F = g * phi(s') - phi(s)`` (to every agent) where ``MappoConfig.shaping`` names one of
``SHAPING`` (default: the env's entry in ``DEFAULT_SHAPING``):

- ``doors`` (two_door, whose own reward is sparse): ``phi = red_open + 1 - d / 3``, ``d`` the
  distance of the nearer agent to the interaction point of the next door (red while red is
  closed, then blue), phi in [0, 2], ``g = gamma``. phi of a terminal state is not zeroed (the
  shaped return then favours ending in high-potential states, i.e. success).
- ``bay`` (give_way): ``phi = d1 - D1`` with ``d1`` agent 1's straight distance to its goal and
  ``D1`` its distance via the bay (``|p1 - bay| + |bay - g1|``) until agent 0 has passed the bay,
  ``d1`` afterwards (so phi = 0 then); ``g = 1``, the same undiscounted difference form as the
  env's own goal-distance reward, which it turns into progress along the yield route.
- ``none``: navigation (its reward is already a dense goal-distance difference).
"""

from __future__ import annotations

import argparse
import csv
import io
import shlex
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from icwm_mj.envs import make
from icwm_mj.experts import checkpoint_dir, checkpoint_tag
from icwm_mj.experts.mappo import (PAPER, Dims, MappoConfig, MappoExpert, build_actor, build_critic,
                                   policy_bytes)
from icwm_mj.experts.score import evaluate_expert
from icwm_mj.io import atomic_write_bytes, atomic_write_text, sha256_file, write_manifest

BARS: dict[str, float] = {"navigation": 0.95, "give_way": 0.90, "two_door": 0.90}
SELECT_SEED = 10_000       # seeds of the periodic selection evaluations
FINAL_SEED = 1_000_000     # seeds of the held-out 100-episode evaluation in the manifest
FINAL_EPISODES = 100
CSV_FIELDS = ("iteration", "frames", "seconds", "train_return", "train_episodes", "loss_objective",
              "loss_critic", "loss_entropy", "eval_success", "eval_return", "eval_length")


def _give_way_potential(sim) -> np.ndarray:
    """(B,) phi = d1 - D1 (see the module docstring)."""
    bay_room = sim.layout.rooms[1]
    side = 1.0 if bay_room.lo[1] > 0 else -1.0
    bay = np.array([0.5 * (bay_room.lo[0] + bay_room.hi[0]), side * 0.45])
    pos, goal = sim.positions(), sim.goals()
    heading0 = np.sign(goal[:, 0, 0] - sim.layout.spawn[0].lo[0])
    passed = heading0 * (pos[:, 0, 0] - bay[0]) > 0.4
    d1 = np.linalg.norm(pos[:, 1] - goal[:, 1], axis=-1)
    via = np.linalg.norm(pos[:, 1] - bay, axis=-1) + np.linalg.norm(bay - goal[:, 1], axis=-1)
    return np.where(passed, 0.0, d1 - via)


def _two_door_potential(sim) -> np.ndarray:
    """(B,) phi = red_open + 1 - d / 3 (see the module docstring)."""
    red_open = sim.door_open[:, 0].astype(float)
    fronts = []
    for door in sim.doors:
        lo, hi = np.asarray(door.lo), np.asarray(door.hi)
        fronts.append(np.array([lo[0] - 0.15, 0.5 * (lo[1] + hi[1])]))
    target = np.where(red_open[:, None] > 0, fronts[1], fronts[0])                    # (B, 2)
    d = np.linalg.norm(sim.positions() - target[:, None, :], axis=-1).min(axis=1)
    return red_open + 1.0 - np.minimum(d, 3.0) / 3.0


SHAPING = {"doors": (_two_door_potential, True), "bay": (_give_way_potential, False)}   # name: (phi, discounted)
DEFAULT_SHAPING = {"navigation": "none", "give_way": "bay", "two_door": "doors"}


def _training_env(env: str, n_agents: int | None, obs: str, batch: int, seed: int, gamma: float,
                  shaping: str = "none"):
    """The torchrl env used for training: records episode returns of the env's own reward
    (mean over agents) and adds the potential-based shaping ``SHAPING[shaping]`` unless "none"."""
    if shaping != "none" and shaping not in SHAPING:
        raise ValueError(f"shaping {shaping!r}: known {', '.join(['none', *SHAPING])}")
    potential, discounted = SHAPING[shaping] if shaping != "none" else (None, False)
    g = gamma if discounted else 1.0
    from icwm_mj.envs.torchrl import SimTorchRLEnv

    class TrainingEnv(SimTorchRLEnv):
        def __init__(self, sim):
            super().__init__(sim)
            self.potential = potential
            self.phi = self.potential(sim) if self.potential else None
            self.running = np.zeros(sim.B)
            self.finished: list[float] = []

        def _reset(self, tensordict=None, **kwargs):
            out = super()._reset(tensordict, **kwargs)
            if self.potential is not None:
                self.phi = self.potential(self.sim)
            return out

        def _step(self, tensordict):
            out = super()._step(tensordict)
            reward = out["agents"]["reward"]
            self.running += reward.mean(dim=(1, 2)).numpy()
            done = out["done"].squeeze(-1).numpy()
            self.finished += self.running[done].tolist()
            self.running[done] = 0.0
            if self.potential is not None:
                phi = self.potential(self.sim)
                shaped = torch.as_tensor(g * phi - self.phi, dtype=torch.float32)
                out["agents"]["reward"] = reward + shaped[:, None, None]
                self.phi = phi
            return out

        def pop_returns(self) -> list[float]:
            out, self.finished = self.finished, []
            return out

    return TrainingEnv(make(env, n_agents=n_agents, obs=obs, batch=batch, seed=seed))


def _expand_done(td) -> None:
    """Shared (B, T, 1) done/terminated -> per-agent (B, T, n, 1), as GAE needs (stack.md §3)."""
    shape = td.get_item_shape(("next", "agents", "reward"))
    for k in ("done", "terminated"):
        td.set(("next", "agents", k), td.get(("next", k)).unsqueeze(-1).expand(shape))


def _plot(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    f = [r["frames"] for r in rows if r["train_return"] != ""]
    ax[0].plot(f, [r["train_return"] for r in rows if r["train_return"] != ""], label="train (stochastic)")
    ev = [r for r in rows if r["eval_return"] != ""]
    ax[0].plot([r["frames"] for r in ev], [r["eval_return"] for r in ev], "o-", label="eval (pi_exp)")
    ax[0].set(xlabel="frames", ylabel="episode return (mean over agents)", title=title)
    ax[0].legend()
    ax[1].plot([r["frames"] for r in ev], [r["eval_success"] for r in ev], "o-")
    ax[1].set(xlabel="frames", ylabel="eval success rate", ylim=(-0.02, 1.02), title="success (pi_exp)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _write_csv(rows: list[dict], path: Path) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def train(env: str, *, n_agents: int | None = None, obs: str = "full", frames: int = 2_000_000,
          out: Path | None = None, seed: int = 0, cfg: MappoConfig | None = None,
          final_episodes: int = FINAL_EPISODES, command: str = "", progress: bool = True) -> dict:
    """Train (or resume) MAPPO until ``frames`` frames in total; returns the manifest it wrote."""
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.set_num_threads(1)
    if env not in PAPER:
        raise ValueError(f"env {env!r}: no MAPPO configuration (known: {', '.join(sorted(PAPER))})")
    cfg = cfg or PAPER[env]
    tag = checkpoint_tag(env, n_agents, obs)
    out = Path(out) if out is not None else checkpoint_dir(env, n_agents, obs)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / "train_state.pt"
    resume = torch.load(state_path, map_location="cpu", weights_only=False) if state_path.exists() else None
    if resume is not None:
        cfg = MappoConfig(**resume["config"])
        if resume["env"] != [env, n_agents, obs]:
            raise ValueError(f"{state_path}: was trained for {resume['env']}, not {[env, n_agents, obs]}")
    torch.manual_seed(seed if resume is None else seed + resume["iteration"])

    iteration = 0 if resume is None else resume["iteration"]
    done_frames = 0 if resume is None else resume["frames"]
    base = _training_env(env, n_agents, obs, cfg.worlds, seed + 7919 * iteration, cfg.gamma,
                         DEFAULT_SHAPING[env] if cfg.shaping == "default" else cfg.shaping)
    sim = base.sim
    dims = Dims(sim.n_agents, sim.obs_dim, sim.action_dim)
    actor, critic = build_actor(cfg, dims), build_critic(cfg, dims)
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=cfg.clip_epsilon,
                       entropy_coeff=cfg.entropy_coeff, critic_coeff=cfg.value_coeff, normalize_advantage=False)
    loss.set_keys(reward=("agents", "reward"), action=("agents", "action"), value=("agents", "state_value"),
                  done=("agents", "done"), terminated=("agents", "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=cfg.gamma, lmbda=cfg.lmbda)
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.lr)
    rows: list[dict] = []
    commands = [command]
    best: tuple[float, float] | None = None
    elapsed = 0.0
    if resume is not None:
        actor.load_state_dict(resume["actor"])
        critic.load_state_dict(resume["critic"])
        optim.load_state_dict(resume["optim"])
        rows, elapsed = resume["rows"], resume["seconds"]
        commands = resume.get("commands", ["(not recorded)"]) + commands
        best = tuple(resume["best"]) if resume["best"] is not None else None

    per_batch = cfg.worlds * cfg.rollout_steps
    remaining = max(0, frames - done_frames)
    buffer = ReplayBuffer(storage=LazyTensorStorage(per_batch), sampler=SamplerWithoutReplacement(),
                          batch_size=cfg.minibatch)
    bar = tqdm(total=frames, initial=done_frames, unit="fr", disable=not progress, desc=tag, dynamic_ncols=True)
    t0 = time.time() - elapsed

    def save_state() -> None:
        blob = {"config": asdict(cfg), "env": [env, n_agents, obs], "iteration": iteration, "frames": done_frames,
                "actor": actor.state_dict(), "critic": critic.state_dict(), "optim": optim.state_dict(),
                "rows": rows, "best": best, "seconds": time.time() - t0, "commands": commands}
        buf = io.BytesIO()
        torch.save(blob, buf)
        atomic_write_bytes(state_path, buf.getvalue())
        _write_csv(rows, out / "log.csv")
        _plot(rows, out / "reward.png", tag)

    if remaining >= per_batch:
        collector = Collector(base, actor, frames_per_batch=per_batch, total_frames=remaining // per_batch * per_batch,
                              device="cpu", storing_device="cpu", auto_register_policy_transforms=False)
        for td in collector:
            _expand_done(td)
            with torch.no_grad():
                loss.value_estimator(td, params=loss.critic_network_params,
                                     target_params=loss.target_critic_network_params)
            buffer.extend(td.reshape(-1))
            terms = []
            for _ in range(cfg.epochs):
                for _ in range(per_batch // cfg.minibatch):
                    ld = loss(buffer.sample())
                    total = ld["loss_objective"] + ld["loss_critic"] + ld["loss_entropy"]
                    optim.zero_grad()
                    total.backward()
                    torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg.max_grad_norm)
                    optim.step()
                    terms.append([float(ld[k].detach()) for k in ("loss_objective", "loss_critic", "loss_entropy")])
            collector.update_policy_weights_()
            iteration += 1
            done_frames += per_batch
            rets = base.pop_returns()
            m = np.mean(terms, axis=0)
            row = {"iteration": iteration, "frames": done_frames, "seconds": round(time.time() - t0, 2),
                   "train_return": round(float(np.mean(rets)), 5) if rets else "", "train_episodes": len(rets),
                   "loss_objective": round(m[0], 6), "loss_critic": round(m[1], 6), "loss_entropy": round(m[2], 6),
                   "eval_success": "", "eval_return": "", "eval_length": ""}
            last = done_frames + per_batch > frames
            if iteration % cfg.eval_every == 0 or last:
                s = evaluate_expert(MappoExpert(env, cfg, dims, actor, tag, "training"), env, n_agents=n_agents,
                                    obs=obs, episodes=cfg.eval_episodes, seed=SELECT_SEED)
                row.update(eval_success=s.success_rate, eval_return=round(s.mean_return, 5),
                           eval_length=s.mean_length)
                key = (s.success_rate, s.mean_return)
                if best is None or key > best:
                    best = key
                    atomic_write_bytes(out / "policy.pt", policy_bytes(cfg, dims, actor))
            rows.append(row)
            bar.update(per_batch)
            bar.set_postfix(ret=row["train_return"], succ=row["eval_success"] if row["eval_success"] != "" else "-")
            if iteration % cfg.eval_every == 0 or last:
                save_state()
        collector.shutdown()
    bar.close()
    save_state()
    if not (out / "policy.pt").exists():
        atomic_write_bytes(out / "policy.pt", policy_bytes(cfg, dims, actor))
    digest = sha256_file(out / "policy.pt")
    manifest = {"env": env, "n_agents": sim.n_agents, "obs": obs, "tag": tag, "kind": "mappo",
                "layout_hash": sim.layout.hash, "frames": done_frames, "iterations": iteration, "seed": seed,
                "config": asdict(cfg), "policy_sha256": digest,
                "deterministic_action": "tanh(loc) of the TanhNormal (torchrl DETERMINISTIC sample)",
                "selection": {"best_success": best[0] if best else None, "best_return": best[1] if best else None,
                              "episodes": cfg.eval_episodes, "seed": SELECT_SEED},
                "training_seconds": round(time.time() - t0, 1), "command": command,
                "commands": commands}
    write_manifest(out / "manifest.json", manifest)   # self-hashed (icwm_mj.io); MappoExpert.load verifies
    score = evaluate_expert(MappoExpert.load(out), env, n_agents=n_agents, obs=obs, episodes=final_episodes,
                            seed=FINAL_SEED)
    manifest["evaluation"] = {**score.to_dict(), "seed": FINAL_SEED, "success": "see icwm_mj.experts.score"}
    manifest["bar"] = BARS[env]
    manifest["meets_bar"] = bool(final_episodes >= FINAL_EPISODES and score.success_rate >= BARS[env])
    write_manifest(out / "manifest.json", manifest)
    return manifest


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m icwm_mj.experts.train", description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True)
    p.add_argument("--agents", type=int, default=None)
    p.add_argument("--obs", default="full")
    p.add_argument("--frames", type=int, default=2_000_000)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--worlds", type=int, default=None, help="batched worlds per rollout (default: config)")
    p.add_argument("--rollout-steps", type=int, default=None)
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--minibatch", type=int, default=None)
    p.add_argument("--eval-every", type=int, default=None)
    p.add_argument("--eval-episodes", type=int, default=None)
    p.add_argument("--final-episodes", type=int, default=FINAL_EPISODES)
    p.add_argument("--shaping", default=None, help="training shaping: default (the env's), none, doors, bay")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.env not in PAPER:
        p.error(f"env {a.env!r}: no MAPPO configuration (known: {', '.join(sorted(PAPER))})")
    over = {k: v for k, v in dict(worlds=a.worlds, rollout_steps=a.rollout_steps, epochs=a.epochs,
                                  minibatch=a.minibatch, eval_every=a.eval_every,
                                  eval_episodes=a.eval_episodes, shaping=a.shaping).items() if v is not None}
    cfg = replace(PAPER[a.env], **over)
    if cfg.worlds * cfg.rollout_steps % cfg.minibatch:
        p.error(f"--minibatch {cfg.minibatch} must divide worlds x rollout_steps = {cfg.worlds * cfg.rollout_steps}")
    command = "python -m icwm_mj.experts.train " + " ".join(shlex.quote(x) for x in (argv if argv is not None else sys.argv[1:]))
    try:
        m = train(a.env, n_agents=a.agents, obs=a.obs, frames=a.frames, out=a.out, seed=a.seed, cfg=cfg,
                  final_episodes=a.final_episodes, command=command, progress=not a.no_progress)
    except ValueError as e:
        p.error(str(e))
    ev = m["evaluation"]
    print(f"{m['tag']}: {m['frames']} frames, success rate: {ev['success_rate']:.3f}, "
          f"mean return: {ev['mean_return']:.4f}, mean episode length: {ev['mean_length']:.1f}, "
          f"meets bar {m['bar']}: {m['meets_bar']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
