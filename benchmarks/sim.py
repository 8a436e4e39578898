"""Simulator throughput: env-steps per CPU-second for 2-agent navigation at batch 1, 32, 256.

Rows, measured in the same run on the same scene:
  * ours: ``icwm_mj.envs.make("navigation")`` full step (actions validated, drag, 2 substeps,
    observations incl. 12-ray lidar, reward, termination).
  * raw: ``mujoco.batch.Batch.step(nstep=2)`` on the same compiled model with only ``ctrl``
    written: the physical limit of the scene (ratio = ours / raw, goal >= 1/3 at batch 256).
  * vmas: VMAS navigation (n_agents=2, continuous, lidar on) when ``vmas`` is installed
    (``pip install vmas``; the ``bench`` extra), torch at 1 thread (ratio = ours / vmas, goal >= 1).

CPU time is ``time.process_time`` (all threads of this process), so another tenant's load on
the machine does not count against either side; the three are timed in alternating rounds and the
median round is reported, so load drifts hit all of them. ``--quick`` runs shorter timings.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _cpu_rate(step, batch: int, seconds: float) -> float:
    """env-steps per CPU-second of ``step()`` (one call = one batch-step) over ``seconds``."""
    n, t0 = 0, time.process_time()
    while True:
        for _ in range(10):
            step()
        n += 10
        dt = time.process_time() - t0
        if dt >= seconds:
            return batch * n / dt


def interleaved(steppers: dict, batch: int, seconds: float, rounds: int) -> dict:
    """Median rate of each stepper over ``rounds`` alternating timings (so load drifts hit all)."""
    for step in steppers.values():
        for _ in range(5):
            step()
    rates: dict = {k: [] for k in steppers}
    for _ in range(rounds):
        for k, step in steppers.items():
            rates[k].append(_cpu_rate(step, batch, seconds / rounds))
    return {k: float(np.median(v)) for k, v in rates.items()}


def ours_stepper(batch: int):
    from icwm_mj.envs import make
    sim = make("navigation", n_agents=2, batch=batch, seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (64, batch, 2, 2))
    k = [0]

    def step() -> None:
        r = sim.step(actions[k[0] % 64])
        k[0] += 1
        done = r.terminated | r.truncated
        if done.any():
            sim.reset(np.nonzero(done)[0])
    return step


def raw_stepper(batch: int):
    from mujoco import batch as mjbatch

    from icwm_mj.envs import make
    sim = make("navigation", n_agents=2, batch=batch, seed=0)
    raw = mjbatch.Batch(sim.model, batch, nthread=1)
    raw.state[...] = sim.sim.state
    ctrl = raw.bind("ctrl")
    actions = np.random.default_rng(0).uniform(-1, 1, (64, batch, 4))
    k = [0]

    def step() -> None:
        ctrl[...] = actions[k[0] % 64]
        raw.step(nstep=2)
        k[0] += 1
    return step


def vmas_stepper(batch: int):
    try:
        import torch
        import vmas
    except ImportError:
        return None
    torch.set_num_threads(1)
    env = vmas.make_env("navigation", num_envs=batch, continuous_actions=True, seed=0, device="cpu",
                        n_agents=2, max_steps=500)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    actions = [[torch.rand((batch, 2), generator=gen) * 2 - 1 for _ in range(2)] for _ in range(64)]
    k = [0]

    def step() -> None:
        env.step(actions[k[0] % 64])
        k[0] += 1
    return step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short timings (< 1 minute in all)")
    args = ap.parse_args()
    seconds, rounds = (1.5, 3) if args.quick else (10.0, 7)
    rows = []
    print(f"{'batch':>6} {'ours':>12} {'raw mj_step':>12} {'ours/raw':>9} {'vmas':>12} {'ours/vmas':>10}"
          "   (env-steps per CPU-s)")
    for batch in (1, 32, 256):
        steppers = {"ours": ours_stepper(batch), "raw": raw_stepper(batch)}
        vmas_step = vmas_stepper(batch)
        if vmas_step is not None:
            steppers["vmas"] = vmas_step
        rate = interleaved(steppers, batch, seconds, rounds)
        ours, raw, vm = rate["ours"], rate["raw"], rate.get("vmas")
        vm_s = f"{vm:12.0f} {ours / vm:10.2f}" if vm else f"{'n/a':>12} {'n/a':>10}"
        print(f"{batch:6d} {ours:12.0f} {raw:12.0f} {ours / raw:9.2f} {vm_s}")
        rows.append({"name": f"navigation2 batch{batch} vs raw mj_step", "ours": ours, "baseline": raw,
                     "ratio": ours / raw, "unit": "env-steps/cpu-s"})
        if vm:
            rows.append({"name": f"navigation2 batch{batch} vs vmas", "ours": ours, "baseline": vm,
                         "ratio": ours / vm, "unit": "env-steps/cpu-s"})
    print(json.dumps({"benchmark": "sim", "rows": rows}))


if __name__ == "__main__":
    main()
