"""MAPPO training on the batched MuJoCo envs (torchrl networks, a tensor-only loop), resumable,
with a CSV log and a PNG curve.

``python -m icwm_mj.experts.train --env ENV [--agents N] [--obs MODE] [--frames F] [--out DIR] [--seed S]
[--bc-rounds K] [--critic-warmup I] ...``: the flags are the fields of :class:`TrainArgs` and of
:class:`~icwm_mj.settings.MappoConfig` (tyro; ``--help`` lists them), the MAPPO ones defaulting to
the env's preset.

The loop (:class:`Learner`) drives :class:`~icwm_mj.envs.core.Sim` directly: per step one numpy
``Sim.step`` for all B worlds, one actor forward (torchrl ``MultiAgentMLP``) and the sample
(:class:`~icwm_mj.experts.mappo.ActionHead`) written into preallocated (T, B, ...) arrays; no
TensorDict, collector or per-world Python on the step path. After ``rollout_steps`` steps the
centralised critic values every observation and next observation in two batched forwards, GAE
(gamma, lambda) runs over the T axis, and ``epochs`` passes of clipped PPO (the objective of
torchrl's ``ClipPPOLoss``: per-agent ratio, smooth-L1 critic loss times ``value_coeff``, entropy
bonus, no advantage normalisation) go over shuffled minibatches (one Adam on actor and critic,
grad-norm clip). Episodes carry over between iterations; a world that ends is reset on its own.
``benchmarks/mappo.py`` times this loop against torchrl's multi-agent MAPPO reference logic.

Every ``eval_every`` iterations pi_exp is scored on ``eval_episodes`` seeded episodes (selection
seeds); the best policy so far (success rate, then mean return) is kept as ``policy.pt``. At the
end the kept policy is scored on 100 held-out seeded episodes, and the manifest records that
score and whether it meets the env's quality bar (``EnvSettings.bar``: held-out success rate).

Warm start (``--bc-rounds K``, optional): behaviour cloning from the scripted expert, DAgger style.
Round 0 rolls the scripted expert out, rounds 1..K-1 the current actor's pi_exp, each with a
uniform random action in 30 % of the (world, step) pairs (a DAgger perturbation of whole worlds, so
the data covers recoveries; not the per-agent σ-mixture of the datasets, icwm_mj.collect.mixture);
every visited observation is labelled with the scripted action, and after each round the actor is
fitted to all data so far (:meth:`Learner.bc_fit`: squared error of pi_exp,
Bernoulli log-loss, and the scale from the remaining spread).
``--critic-warmup I`` then trains only the critic for the first I PPO iterations so that PPO
starts from a value function of the cloned policy. Frames spent in BC count in ``frames``
(and separately in ``bc_frames``).

Files in ``--out`` (default ``runs/experts/<tag>``, so a run never overwrites the shipped
checkpoint; ``--out assets/experts/<tag>`` trains or resumes the one :func:`load_expert` uses):
``config.json`` (the resolved run config, written before training starts), ``policy.pt``, ``manifest.json``,
``train_state.pt`` (actor, critic, optimiser, counters, log; resuming continues from it up to
``--frames`` in total), ``log.csv``, ``reward.png``. All are written atomically.

Rewards: the env's own reward is what is logged and evaluated. Training adds the potential-based
shaping ``SHAPING[MappoConfig.shaping]`` of :mod:`icwm_mj.envs.shaping` (default: the env's
``EnvSettings.shaping``). The curve ``reward.png`` is drawn by :func:`icwm_mj.experts.plot.plot_training`.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import tyro
from torch import nn

from icwm_mj.cli import parse, usage_error
from icwm_mj.envs import make
from icwm_mj.envs.shaping import SHAPING
from icwm_mj.experts import checkpoint_dir, checkpoint_tag
from icwm_mj.experts.mappo import (
    ActionHead,
    Dims,
    MappoExpert,
    StackedMLP,
    actor_mlp,
    build_actor,
    build_critic,
    policy_bytes,
)
from icwm_mj.experts.plot import plot_training
from icwm_mj.experts.score import evaluate_expert
from icwm_mj.io import atomic_write_bytes, atomic_write_text, sha256_file, write_manifest
from icwm_mj.settings import MappoConfig, check_args, settings_for

RUNS = Path("runs/experts")   # the default --out root: assets/experts holds the shipped checkpoints
SELECT_SEED = 10_000       # seeds of the periodic selection evaluations
FINAL_SEED = 1_000_000     # seeds of the held-out 100-episode evaluation in the manifest
FINAL_EPISODES = 100
BC_RANDOM = 0.3            # share of (world, step) pairs with a uniform random action in BC round 0
BC_CLIP = 0.995            # scripted actions are clipped to +-BC_CLIP before atanh (TanhNormal support)
CSV_FIELDS = ("iteration", "phase", "frames", "seconds", "train_return", "train_episodes", "loss_objective",
              "loss_critic", "loss_entropy", "eval_success", "eval_return", "eval_length")


class ShapedWorlds:
    """B worlds of ``sim`` as the trainer sees them: observations, the training reward (the env's
    own plus the potential-based shaping ``SHAPING[shaping]``), per-world resets of ended
    episodes, and the returns (env's own reward, mean over agents) of finished episodes."""

    def __init__(self, sim, shaping: str = "none", gamma: float = 0.99):
        if shaping != "none" and shaping not in SHAPING:
            raise ValueError(f"shaping {shaping!r}: known {', '.join(['none', *SHAPING])}")
        self.sim = sim
        self.potential, discounted = SHAPING[shaping] if shaping != "none" else (None, False)
        self.g = gamma if discounted else 1.0
        self.obs = sim.observations(sim.state()).astype(np.float32)
        self.phi = self.potential(sim) if self.potential else None
        self.running = np.zeros(sim.B)
        self.finished: list[float] = []

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step all worlds; returns (next_obs (B, n, d) before any reset, training reward (B, n),
        terminated (B,), done (B,)). ``self.obs`` becomes the next policy input (reset worlds:
        their first observation)."""
        sim = self.sim
        r = sim.step(actions)
        reward = r.reward
        self.running += reward.mean(axis=1)
        if self.potential is not None:
            phi = self.potential(sim)
            reward = reward + (self.g * phi - self.phi)[:, None]
            self.phi = phi
        next_obs = r.obs.astype(np.float32)
        done = r.terminated | r.truncated
        self.obs = next_obs
        if done.any():
            ids = np.nonzero(done)[0]
            self.finished += self.running[ids].tolist()
            self.running[ids] = 0.0
            first = sim.observations(sim.reset(ids)).astype(np.float32)
            self.obs = next_obs.copy()
            self.obs[ids] = first[ids]
            if self.potential is not None:
                self.phi[ids] = self.potential(sim)[ids]
        return next_obs, reward, np.asarray(r.terminated, bool), done

    def pop_returns(self) -> list[float]:
        out, self.finished = self.finished, []
        return out


def _gae(reward, value, next_value, terminated, done, gamma: float, lmbda: float):
    """GAE over the leading T axis: reward/value/next_value (T, B, n), terminated/done (T, B)."""
    nonterm = (~terminated).float()[..., None]
    cont = (~done).float()[..., None]
    delta = reward + gamma * next_value * nonterm - value
    adv = torch.empty_like(delta)
    last = torch.zeros_like(delta[0])
    for t in range(delta.shape[0] - 1, -1, -1):
        last = delta[t] + gamma * lmbda * cont[t] * last
        adv[t] = last
    return adv, adv + value


class Learner:
    """Actor, critic, optimiser and the rollout/update steps of MAPPO on one :class:`ShapedWorlds`."""

    def __init__(self, cfg: MappoConfig, dims: Dims, worlds: ShapedWorlds, seed: int = 0):
        self.cfg, self.dims, self.worlds = cfg, dims, worlds
        self.actor, self.critic = build_actor(cfg, dims), build_critic(cfg, dims)
        # the torchrl MultiAgentMLPs hold the parameters; StackedMLP evaluates them (same function)
        self.mlp, self.vnet = StackedMLP(actor_mlp(self.actor)), StackedMLP(self.critic.module)
        self.head = ActionHead(dims)
        # one flat buffer for every parameter and one for their gradients (the layers' tensors are
        # views; autograd accumulates into the views), so Adam, the grad-norm clip and zeroing are
        # one op each instead of one per tensor
        params = list(actor_mlp(self.actor).parameters()) + list(self.critic.module.parameters())
        self.flat = nn.Parameter(torch.cat([p.detach().reshape(-1) for p in params]))
        self.flat.grad = torch.zeros_like(self.flat)
        off = 0
        for p in params:
            k = p.numel()
            p.data = self.flat.data[off:off + k].view_as(p)
            p.grad = self.flat.grad[off:off + k].view_as(p)
            off += k
        self.params = [self.flat]
        self.optim = torch.optim.Adam(self.params, lr=cfg.lr, fused=True)
        self.gen = torch.Generator().manual_seed(seed)
        T, B, n, d = cfg.rollout_steps, worlds.sim.B, dims.n_agents, dims.obs_dim
        c, k = len(dims.continuous), len(dims.binary)
        self.buf = {"obs": np.empty((T, B, n, d), np.float32), "next_obs": np.empty((T, B, n, d), np.float32),
                    "pre": np.empty((T, B, n, c), np.float32), "bits": np.empty((T, B, n, k), np.float32),
                    "logp": np.empty((T, B, n), np.float32), "reward": np.empty((T, B, n), np.float32),
                    "terminated": np.empty((T, B), bool), "done": np.empty((T, B), bool)}

    def collect(self) -> dict[str, torch.Tensor]:
        """``rollout_steps`` steps of all worlds with stochastic actions; returns (T, B, ...) tensors."""
        buf, w = self.buf, self.worlds
        with torch.no_grad():
            for t in range(self.cfg.rollout_steps):
                obs = w.obs
                pre, bits, act, logp = self.head.sample(self.mlp(torch.from_numpy(obs)), self.gen)
                buf["obs"][t] = obs
                buf["pre"][t], buf["bits"][t], buf["logp"][t] = pre.numpy(), bits.numpy(), logp.numpy()
                next_obs, reward, term, done = w.step(act.numpy().astype(np.float64))
                buf["next_obs"][t], buf["reward"][t] = next_obs, reward
                buf["terminated"][t], buf["done"][t] = term, done
        return {k: torch.from_numpy(v) for k, v in buf.items()}

    def advantages(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        T, B, n, d = batch["obs"].shape
        with torch.no_grad():
            v = self.vnet(batch["obs"].view(T * B, n, d)).view(T, B, n)
            v_next = self.vnet(batch["next_obs"].view(T * B, n, d)).view(T, B, n)
        adv, ret = _gae(batch["reward"], v, v_next, batch["terminated"], batch["done"], self.cfg.gamma,
                        self.cfg.lmbda)
        N = T * B
        return {"obs": batch["obs"].view(N, n, d), "pre": batch["pre"].reshape(N, n, -1),
                "bits": batch["bits"].reshape(N, n, -1), "logp": batch["logp"].view(N, n),
                "adv": adv.view(N, n), "ret": ret.view(N, n)}

    @staticmethod
    def agent_major(data: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The PPO batch of :meth:`advantages` (rows first) in the layout :meth:`losses` takes:
        per-agent tensors (n, N, ...) contiguous, plus ``joint`` (N, n * obs_dim) for the critic."""
        out = {k: data[k].transpose(0, 1).contiguous() for k in ("obs", "pre", "bits", "logp", "adv", "ret")}
        out["joint"] = data["obs"].reshape(data["obs"].shape[0], -1)
        return out

    def losses(self, mb: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(objective, critic, entropy) terms of ClipPPOLoss for one agent-major minibatch
        (:meth:`agent_major`)."""
        cfg = self.cfg
        logp, ent = self.head.log_prob_entropy(self.mlp.agent_major(mb["obs"]), mb["pre"], mb["bits"], self.gen)
        ratio = (logp - mb["logp"]).exp()
        adv = mb["adv"]
        if cfg.normalize_advantage:
            adv = (adv - adv.mean()) / adv.std().clamp_min(1e-6)
        objective = -torch.min(ratio * adv, ratio.clamp(1 - cfg.clip_epsilon, 1 + cfg.clip_epsilon) * adv).mean()
        entropy = -cfg.entropy_coeff * ent.mean()
        value = self.vnet.agent_major(mb["joint"]).squeeze(-1)
        critic = cfg.value_coeff * nn.functional.smooth_l1_loss(value, mb["ret"])
        return objective, critic, entropy

    def update(self, data: dict[str, torch.Tensor], critic_only: bool = False) -> np.ndarray:
        """``epochs`` passes of minibatch PPO; returns the mean (objective, critic, entropy)."""
        cfg = self.cfg
        am = self.agent_major(data)
        N = am["joint"].shape[0]
        terms = torch.zeros(3)
        steps = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(N, generator=self.gen)
            # one gather per tensor and epoch; minibatches are then views with contiguous rows
            shuffled = {k: (v[perm] if k == "joint" else v[:, perm]) for k, v in am.items()}
            for i in range(N // cfg.minibatch):
                sl = slice(i * cfg.minibatch, (i + 1) * cfg.minibatch)
                mb = {k: (v[sl] if k == "joint" else v[:, sl]) for k, v in shuffled.items()}
                obj, crit, ent = self.losses(mb)
                total = crit if critic_only else obj + crit + ent
                self.flat.grad.zero_()
                total.backward()
                norm = float(self.flat.grad.norm())     # clip_grad_norm_ on the one flat tensor
                if norm > cfg.max_grad_norm:
                    self.flat.grad.mul_(cfg.max_grad_norm / (norm + 1e-6))
                self.optim.step()
                terms += torch.stack([obj.detach(), crit.detach(), ent.detach()])
                steps += 1
        return (terms / max(steps, 1)).numpy()

    def iterate(self, critic_only: bool = False) -> np.ndarray:
        return self.update(self.advantages(self.collect()), critic_only)

    # ------------------------------------------------------------------ behaviour cloning
    def bc_round(self, expert, data: list, use_actor: bool, steps: int) -> int:
        """Roll ``steps`` steps (the scripted expert, or with ``use_actor`` the actor's pi_exp, with a
        uniform random action in ``BC_RANDOM`` of the worlds each step), label every observation
        with the scripted action, append to ``data``; returns the frames used."""
        w, sim = self.worlds, self.worlds.sim
        rng = np.random.default_rng(int(torch.randint(0, 2**31 - 1, (1,), generator=self.gen)))
        for _ in range(steps):
            obs = w.obs
            label = expert.act(obs, sim)
            if use_actor:
                with torch.no_grad():
                    act = self.head.mode(self.mlp(torch.from_numpy(obs))).numpy().astype(np.float64)
            else:
                act = label.copy()
            rand = rng.random(sim.B) < BC_RANDOM
            act[rand] = rng.uniform(-1.0, 1.0, act[rand].shape)
            data.append((obs.copy(), label.astype(np.float32)))
            w.step(act)
        w.pop_returns()
        return steps * sim.B

    def bc_fit(self, data: list, epochs: int) -> float:
        """Fit the actor to the labelled data; returns the final mean loss. The loss is the squared
        error of pi_exp's continuous part (tanh(loc)) to the scripted action, the Bernoulli
        log-loss of the binary dims, and the Gaussian log-loss of atanh(scripted action) under
        (loc detached, scale), which sets the scale to the remaining spread (PPO's exploration
        noise at the start). A log-likelihood fit of loc itself chases saturated (+-1) targets
        (atanh -> inf) and fits the unsaturated ones worse (give_way: 0/32 vs 32/32 successes)."""
        obs = torch.from_numpy(np.concatenate([o for o, _ in data]))
        lab = torch.from_numpy(np.concatenate([a for _, a in data]))
        cont, binary = list(self.dims.continuous), list(self.dims.binary)
        y = lab[..., cont]
        pre = torch.atanh(y.clamp(-BC_CLIP, BC_CLIP))
        bits = (lab[..., binary] > 0).float()
        opt = torch.optim.Adam(self.mlp.parameters(), lr=self.cfg.lr * 4, fused=True)
        N, mbs = obs.shape[0], max(self.cfg.minibatch, 1024)
        last = float("nan")
        for _ in range(epochs):
            perm = torch.randperm(N, generator=self.gen)
            tot, cnt = 0.0, 0
            for i in range(0, N - mbs + 1, mbs):
                idx = perm[i:i + mbs]
                loc, scale, logits = self.head.params(self.mlp(obs[idx]))
                loss = (torch.tanh(loc) - y[idx]).square().sum(-1).mean()
                z = (pre[idx] - loc.detach()) / scale
                loss = loss + 0.1 * (0.5 * z * z + scale.log()).sum(-1).mean()
                if binary:
                    loss = loss + nn.functional.binary_cross_entropy_with_logits(
                        logits, bits[idx], reduction="none").sum(-1).mean()
                self.flat.grad.zero_()       # in place: the parameters' grads are views into it
                loss.backward()
                nn.utils.clip_grad_norm_(self.mlp.parameters(), self.cfg.max_grad_norm, foreach=True)
                opt.step()
                tot, cnt = tot + float(loss.detach()), cnt + 1
            last = tot / max(cnt, 1)
        return last


def _write_csv(rows: list[dict], path: Path) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    w.writerows([{"phase": "ppo", **r} for r in rows])
    atomic_write_text(path, buf.getvalue())


def env_dims(env: str, sim) -> Dims:
    return Dims(sim.n_agents, sim.obs_dim, sim.action_dim, settings_for(env).binary_actions)


def train(env: str, *, n_agents: int | None = None, obs: str = "full", frames: int = 2_000_000,
          out: Path | None = None, seed: int = 0, cfg: MappoConfig | None = None,
          final_episodes: int = FINAL_EPISODES, command: str = "", progress: bool = True) -> dict:
    """Train (or resume) MAPPO until ``frames`` frames in total; returns the manifest it wrote."""
    torch.set_num_threads(1)
    record = check_args(env)
    cfg = cfg or record.mappo
    tag = checkpoint_tag(env, n_agents, obs)
    out = Path(out) if out is not None else checkpoint_dir(env, n_agents, obs, root=RUNS)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / "train_state.pt"
    resume = None
    if state_path.exists():     # weights_only: a crafted train_state.pt in --out cannot run code on resume
        try:
            resume = torch.load(state_path, map_location="cpu", weights_only=True)
        except Exception as err:  # noqa: BLE001 - pickle refusals come as several types
            raise ValueError(f"{state_path}: not a training state this code wrote, refused "
                             f"({type(err).__name__}: {str(err).splitlines()[0][:200]})") from None
    if resume is not None:
        if resume["env"] != [env, n_agents, obs]:
            raise ValueError(f"{state_path}: was trained for {resume['env']}, not {[env, n_agents, obs]}")
        cfg = MappoConfig(**resume["config"])
    atomic_write_text(out / "config.json", json.dumps(
        {"env": env, "n_agents": n_agents, "obs": obs, "frames": frames, "seed": seed,
         "final_episodes": final_episodes, "resumed": resume is not None, "mappo": asdict(cfg)}, indent=1) + "\n")
    iteration = 0 if resume is None else resume["iteration"]
    done_frames = 0 if resume is None else resume["frames"]
    bc_frames = 0 if resume is None else resume.get("bc_frames", 0)
    torch.manual_seed(seed + iteration)
    shaping = record.shaping if cfg.shaping == "default" else cfg.shaping
    sim = make(env, n_agents=n_agents, obs=obs, batch=cfg.worlds, seed=seed + 7919 * iteration + 13 * done_frames)
    worlds = ShapedWorlds(sim, shaping, cfg.gamma)
    dims = env_dims(env, sim)
    lrn = Learner(cfg, dims, worlds, seed=seed + 104729 * iteration)
    rows: list[dict] = []
    commands = [command]
    best: tuple[float, float] | None = None
    best_at: dict = {}
    elapsed = 0.0
    if resume is not None:
        lrn.actor.load_state_dict(resume["actor"])
        lrn.critic.load_state_dict(resume["critic"])
        try:
            lrn.optim.load_state_dict(resume["optim"])
        except (ValueError, KeyError):   # a state from the earlier ClipPPOLoss trainer: fresh Adam moments
            pass
        rows, elapsed = resume["rows"], resume["seconds"]
        commands = resume.get("commands", ["(not recorded)"]) + commands
        best = tuple(resume["best"]) if resume["best"] is not None else None
        best_at = resume.get("best_at", {})
    t0 = time.time() - elapsed
    t_start, frames_start = time.time(), done_frames

    def log(msg: str) -> None:
        """A progress line: elapsed, frames done of ``frames`` (%), and the ETA at this session's rate."""
        if progress:
            rate = (done_frames - frames_start) / max(time.time() - t_start, 1e-9)
            eta = f"ETA {(frames - done_frames) / rate / 60:.1f} min" if rate > 0 else "ETA ?"
            print(f"[{tag} {time.time() - t0:7.1f}s {done_frames}/{frames} frames "
                  f"{100 * done_frames / max(frames, 1):.0f}%, {eta}] {msg}", flush=True)

    def save_state() -> None:
        blob = {"config": asdict(cfg), "env": [env, n_agents, obs], "iteration": iteration, "frames": done_frames,
                "bc_frames": bc_frames, "actor": {k: v.clone() for k, v in lrn.actor.state_dict().items()},
                "critic": {k: v.clone() for k, v in lrn.critic.state_dict().items()},
                "optim": lrn.optim.state_dict(), "rows": rows, "best": best, "best_at": best_at,
                "seconds": time.time() - t0, "commands": commands}
        buf = io.BytesIO()
        torch.save(blob, buf)
        atomic_write_bytes(state_path, buf.getvalue())
        _write_csv(rows, out / "log.csv")
        plot_training(rows, out / "reward.png", tag)

    def evaluate(row: dict) -> None:
        nonlocal best
        s = evaluate_expert(MappoExpert(env, cfg, dims, lrn.actor, tag, "training"), env, n_agents=n_agents,
                            obs=obs, episodes=cfg.eval_episodes, seed=SELECT_SEED)
        row.update(eval_success=s.success_rate, eval_return=round(s.mean_return, 5), eval_length=s.mean_length)
        key = (s.success_rate, s.mean_return)
        if best is None or key > best:
            best = key
            best_at.update(iteration=row["iteration"], phase=row["phase"], frames=row["frames"])
            atomic_write_bytes(out / "policy.pt", policy_bytes(cfg, dims, lrn.actor))

    if resume is None and cfg.bc_rounds > 0:
        expert, data = record.scripted_class()(), []
        for k in range(cfg.bc_rounds):
            n = lrn.bc_round(expert, data, use_actor=k > 0, steps=cfg.bc_steps)
            done_frames += n
            bc_frames += n
            nll = lrn.bc_fit(data, cfg.bc_epochs)
            row = {"iteration": 0, "phase": "bc", "frames": done_frames, "seconds": round(time.time() - t0, 2),
                   "train_return": "", "train_episodes": 0, "loss_objective": round(nll, 6), "loss_critic": "",
                   "loss_entropy": "", "eval_success": "", "eval_return": "", "eval_length": ""}
            evaluate(row)
            rows.append(row)
            log(f"BC round {k}: {len(data) * sim.B} samples, nll {nll:.3f}, eval success {row['eval_success']}")
        worlds.pop_returns()
        save_state()

    per_batch = cfg.worlds * cfg.rollout_steps
    while done_frames + per_batch <= frames:
        terms = lrn.iterate(critic_only=iteration < cfg.critic_warmup)
        iteration += 1
        done_frames += per_batch
        rets = worlds.pop_returns()
        row = {"iteration": iteration, "phase": "critic" if iteration <= cfg.critic_warmup else "ppo",
               "frames": done_frames, "seconds": round(time.time() - t0, 2),
               "train_return": round(float(np.mean(rets)), 5) if rets else "", "train_episodes": len(rets),
               "loss_objective": round(float(terms[0]), 6), "loss_critic": round(float(terms[1]), 6),
               "loss_entropy": round(float(terms[2]), 6), "eval_success": "", "eval_return": "", "eval_length": ""}
        last = done_frames + per_batch > frames
        if iteration % cfg.eval_every == 0 or last:
            evaluate(row)
            log(f"it {iteration} frames {done_frames} train_return {row['train_return']} "
                f"eval success {row['eval_success']} return {row['eval_return']}")
        rows.append(row)
        if iteration % cfg.eval_every == 0 or last:
            save_state()
    save_state()
    if not (out / "policy.pt").exists():
        atomic_write_bytes(out / "policy.pt", policy_bytes(cfg, dims, lrn.actor))
    digest = sha256_file(out / "policy.pt")
    manifest = {"env": env, "n_agents": sim.n_agents, "obs": obs, "tag": tag, "kind": "mappo",
                "layout_hash": sim.layout.hash, "frames": done_frames, "bc_frames": bc_frames,
                "iterations": iteration, "seed": seed, "config": asdict(cfg), "policy_sha256": digest,
                "action_head": {"continuous": list(dims.continuous), "binary": list(dims.binary)},
                "deterministic_action": "tanh(loc) of the TanhNormal (torchrl DETERMINISTIC sample); "
                                        "binary dims: +1 where the Bernoulli logit > 0, else -1",
                "selection": {"best_success": best[0] if best else None, "best_return": best[1] if best else None,
                              "episodes": cfg.eval_episodes, "seed": SELECT_SEED, **best_at},
                "training_seconds": round(time.time() - t0, 1), "command": command,
                "commands": commands}
    write_manifest(out / "manifest.json", manifest)   # self-hashed (icwm_mj.io); MappoExpert.load verifies
    score = evaluate_expert(MappoExpert.load(out), env, n_agents=n_agents, obs=obs, episodes=final_episodes,
                            seed=FINAL_SEED)
    manifest["evaluation"] = {**score.to_dict(), "seed": FINAL_SEED, "success": "see icwm_mj.experts.score"}
    manifest["bar"] = record.bar
    manifest["meets_bar"] = bool(final_episodes >= FINAL_EPISODES and score.success_rate >= record.bar)
    write_manifest(out / "manifest.json", manifest)
    return manifest


@dataclass(frozen=True)
class TrainArgs:
    """Train (or resume) a MAPPO expert; the MAPPO flags default to the env's preset
    (``EnvSettings.mappo``)."""

    env: str
    """env name"""
    agents: int | None = None
    """agent count (None: the env's default)"""
    obs: str = "full"
    """observation mode"""
    frames: int = 2_000_000
    """training frames in total (a resumed run continues up to this many)"""
    out: Path | None = None
    """run folder (None: runs/experts/<tag>; assets/experts/<tag> is the shipped expert)"""
    seed: int = 0
    """base seed"""
    final_episodes: int = FINAL_EPISODES
    """held-out episodes of the final evaluation (the quality bar needs 100)"""
    progress: bool = True
    """print progress lines"""
    mappo: Annotated[MappoConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=MappoConfig)
    """networks and PPO constants (flags without a prefix: --worlds, --lr, --bc-rounds, ...)"""


PROG = "python -m icwm_mj.experts.train"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)       # the env picks the preset the flags default to
    pre.add_argument("--env")
    env = pre.parse_known_args(argv)[0].env
    default = None
    if env is not None:
        try:
            default = TrainArgs(env=env, mappo=check_args(env).mappo)
        except ValueError as e:
            usage_error(PROG, str(e))
    a = parse(TrainArgs, argv, prog=PROG, description=__doc__.splitlines()[0], default=default)
    cfg = a.mappo
    if a.frames <= 0:
        usage_error(PROG, f"--frames must be positive, got {a.frames}")
    if cfg.worlds * cfg.rollout_steps % cfg.minibatch:
        usage_error(PROG, f"--minibatch {cfg.minibatch} must divide worlds x rollout_steps = "
                          f"{cfg.worlds * cfg.rollout_steps}")
    command = f"{PROG} " + " ".join(shlex.quote(x) for x in argv)
    try:
        m = train(a.env, n_agents=a.agents, obs=a.obs, frames=a.frames, out=a.out, seed=a.seed, cfg=cfg,
                  final_episodes=a.final_episodes, command=command, progress=a.progress)
    except ValueError as e:
        usage_error(PROG, str(e))
    ev = m["evaluation"]
    print(f"{m['tag']}: {m['frames']} frames, success rate: {ev['success_rate']:.3f}, "
          f"mean return: {ev['mean_return']:.4f}, mean episode length: {ev['mean_length']:.1f}, "
          f"meets bar {m['bar']}: {m['meets_bar']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
