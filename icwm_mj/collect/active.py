"""Targeted π_int (issue 29): the paper's two surrogates of the expected information gain, trained
in rounds while collecting (its appendix "Contextual Bandit Formulation of Decision-Making").

- ``disagreement`` (query by committee): π_int(s) = argmax_a (1/N) Σ_i ‖μ_i(s, a) − μ̄(s, a)‖² over
  an N-member AWM ensemble; μ_i is member i's standardized prediction of the physical outputs (the
  units of the models' training loss), so every output counts on the scale it moves per step.
- ``cloud`` (uncertainty sampling): π_int(s) = argmax_a Var_Cloud(s, a), the trace of the
  spine-and-cloud flow's predictive covariance in normalized units (σ_y = 1), estimated from
  :data:`CLOUD_DRAWS` flow draws that share one base noise across all candidates (common random
  numbers: candidates differ by the flow, not by the draw). The spine is an N-member AWM (its
  member mean; N = 1 by default). Its flow is the analyses' NSF with coupling transforms
  (:data:`CLOUD_FLOW_PASSES`): a fully autoregressive inverse takes one sequential pass
  per state dimension, which made scoring every step's candidates ≈ 100× the cost of collecting
  (give_way: 342 s of 345 s per dataset); coupling samples in two passes per transform.

Rounds: the training set's N transitions are split into ``rounds`` equal chunks of one rollout
(:class:`Rounds` watches it): the first chunk is collected with uniform ζ; once the worlds have
made the next chunk's first transition count, the surrogate is refitted from scratch on every
transition collected so far (no early stopping: ``epochs`` passes) and the next chunk is collected
with it. Episodes run on across round boundaries, so the simulator steps are a uniform dataset's
(a separate rollout per chunk would restart every world and, with give_way's 500-step episodes,
waste most of them). Every seed derives from the dataset's policy seed, and the committee trains
on the CPU with one thread, so a seed gives the same dataset.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from icwm_mj.collect.mixture import TARGETED, SigmaMixture, TargetedZeta
from icwm_mj.collect.rollout import Episodes, rollout
from icwm_mj.envs.core import Sim
from icwm_mj.experts.base import Expert

TARGETING_FIELDS = ("intervention_rounds", "intervention_candidates", "intervention_members", "intervention_epochs")
DEFAULTS = {"disagreement": (4, 16, 5, 5), "cloud": (4, 16, 1, 5)}
"""(rounds, candidates M, members N, epochs) used where a targeted spec leaves a field at 0."""
CLOUD_DRAWS = 8
CLOUD_FLOW_PASSES = 2
"""Sequential passes of the cloud surrogate's flow inverse (2: coupling; see the module docstring)."""
MINIMUM = {"intervention_rounds": 2, "intervention_candidates": 2, "intervention_members": 1, "intervention_epochs": 1}


def resolve_targeting(kind: str, rounds: int, candidates: int, members: int, epochs: int) -> tuple[int, ...]:
    """The targeting settings of ζ ``kind``: all 0 for a state-independent ζ (else a one-line
    ``ValueError`` naming the field), 0 -> :data:`DEFAULTS` for a targeted one, then checked
    (rounds >= 2: the first is uniform; M >= 2; N >= 2 for disagreement, >= 1 for cloud; epochs >= 1)."""
    values = dict(zip(TARGETING_FIELDS, (rounds, candidates, members, epochs)))
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"{name}: must be an integer >= 0, got {v!r}")
    if kind not in TARGETED:
        used = [n for n, v in values.items() if v]
        if used:
            raise ValueError(f"{used[0]}: only the targeted ζ kinds {TARGETED} use it, intervention is {kind!r}")
        return (0, 0, 0, 0)
    out = tuple(int(v) or d for v, d in zip(values.values(), DEFAULTS[kind]))
    for (name, v) in zip(TARGETING_FIELDS, out):
        low = 2 if (name == "intervention_members" and kind == "disagreement") else MINIMUM[name]
        if v < low:
            raise ValueError(f"{name}: {kind} ζ needs >= {low}, got {v}")
    return out


def round_sizes(transitions: int, rounds: int) -> list[int]:
    """Transitions per round: equal chunks, the remainder spread over the first ones."""
    if rounds > transitions:
        raise ValueError(f"intervention_rounds: {rounds} rounds cannot split {transitions} transitions")
    base, extra = divmod(transitions, rounds)
    return [base + (r < extra) for r in range(rounds)]


class Disagreement:
    """Query by committee: ``(n,)`` (1/N) Σ_i ‖μ_i − μ̄‖² of a fitted ensemble's standardized outputs."""

    def __init__(self, model: Any):
        if model.n_members < 2:
            raise ValueError(f"intervention_members: a committee needs >= 2 members, got {model.n_members}")
        self.model = model

    def __call__(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        z = self.model.predict_members_standardized(states, actions)    # (N, n, d_out)
        return ((z - z.mean(dim=0)) ** 2).sum(dim=-1).mean(dim=0).cpu().numpy().astype(np.float64)


class CloudVariance:
    """Uncertainty sampling: ``(n,)`` trace of the cloud's covariance (normalized units) from
    ``draws`` draws, the base noise shared by all rows of a call and advanced call by call."""

    def __init__(self, cloud: Any, draws: int = CLOUD_DRAWS, seed: int = 0):
        import torch

        self.cloud, self.draws = cloud, int(draws)
        self.gen = torch.Generator().manual_seed(int(seed))
        self.last_draws: torch.Tensor | None = None        # (draws, 1, d_s): the base noise of the last call

    def __call__(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        import torch

        c = self.cloud
        ctx = c.context(np.asarray(states, np.float64), np.asarray(actions, np.float64))
        n, d = ctx.shape[0], c.spine.d_s
        self.last_draws = torch.randn((self.draws, 1, d), generator=self.gen).to(ctx.device)
        with torch.no_grad():
            r = c.flow(ctx).transform.inv(self.last_draws.expand(self.draws, n, d))   # (draws, n, d_s)
        return r.var(dim=0).sum(dim=-1).cpu().numpy().astype(np.float64)


def fit_surrogate(kind: str, data: Any, n_agents: int, members: int, epochs: int, seed: int) -> Any:
    """Fit the surrogate of ``kind`` on ``data`` (:class:`icwm_mj.data.Transitions`), from scratch."""
    from icwm_mj.models import FlowConfig, ModelConfig, SpineCloud, TrainConfig, make_model

    cfg = TrainConfig(epochs=epochs, patience=None, seed=seed, ensemble_size=members, n_threads=1, device="cpu",
                      progress=False)
    val = data.subset(np.arange(min(data.n, 1024)))      # reported only: no early stopping
    model = make_model("awm", ModelConfig(n_agents=n_agents), cfg).fit(data, val)
    if kind == "disagreement":
        return Disagreement(model)
    cloud_cfg = TrainConfig(epochs=epochs, patience=None, seed=seed, n_threads=1, device="cpu", progress=False)
    flow = FlowConfig(passes=CLOUD_FLOW_PASSES)
    return CloudVariance(SpineCloud(model, flow, cloud_cfg).fit(data, val), seed=seed)


class Rounds:
    """The round schedule of a targeted ζ, as a rollout observer: it keeps every transition of the
    worlds running an episode, and once they reach the next round's start (round r of R starts at
    r·N/R transitions) refits the surrogate on all of them and hands it to ``zeta``."""

    def __init__(self, spec: Any, zeta: TargetedZeta, n_agents: int, policy_seed: int,
                 state_names: tuple[str, ...], action_names: tuple[str, ...]):
        self.spec, self.zeta, self.n_agents = spec, zeta, n_agents
        self.names = (state_names, action_names)
        R = spec.intervention_rounds
        self.starts = [sum(round_sizes(spec.transitions, R)[:r]) for r in range(R)]
        self.seeds = [int(x % 2**31) for x in np.random.SeedSequence([int(policy_seed), 29]).generate_state(R)]
        self.rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.count = 0
        self.per_round = [{"round": 1, "proposal": "uniform", "starts_at": 0, "fit_transitions": 0,
                           "fit_seconds": 0.0, "select_seconds_before": 0.0}]

    def __call__(self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray, alive: np.ndarray) -> None:
        if len(self.per_round) >= len(self.starts):
            return                                   # the last round: nothing more to fit
        self.rows.append((states[alive].copy(), actions[alive].reshape(int(alive.sum()), -1).copy(),
                          next_states[alive].copy()))
        self.count += int(alive.sum())
        if self.count >= self.starts[len(self.per_round)]:
            self.refit()

    def refit(self) -> None:
        from icwm_mj.data import Transitions

        r = len(self.per_round)
        s, a, s1 = (np.concatenate(x) for x in zip(*self.rows))
        data = Transitions(s, a, s1, np.arange(s.shape[0]), *self.names)
        t0 = time.perf_counter()
        self.zeta.surrogate = fit_surrogate(self.spec.intervention, data, self.n_agents,
                                            self.spec.intervention_members, self.spec.intervention_epochs,
                                            self.seeds[r])
        self.per_round.append({"round": r + 1, "proposal": self.spec.intervention, "starts_at": self.count,
                               "fit_transitions": data.n, "fit_seconds": time.perf_counter() - t0,
                               "select_seconds_before": self.zeta.seconds})


def collect_targeted(spec: Any, sim: Sim, expert: Expert, policy_seed: int, *, progress: bool = True,
                     desc: str = "collect") -> tuple[Episodes, SigmaMixture, dict[str, Any]]:
    """Collect ``spec`` (a training :class:`~icwm_mj.collect.datasets.CollectSpec` with a targeted
    ζ) in one rollout whose rounds refit the surrogate (:class:`Rounds`); returns the episodes, the
    behaviour and the manifest's ``intervention`` record (settings; per round: where it started in
    transitions, the transitions its surrogate was fitted on, fit and scoring seconds; ``seconds``:
    fits + scoring, the whole cost of targeting)."""
    kind = spec.intervention
    R, M, N, E = (spec.intervention_rounds, spec.intervention_candidates, spec.intervention_members,
                  spec.intervention_epochs)
    rng = np.random.default_rng(policy_seed)
    zeta = TargetedZeta(kind, M, rng)
    behaviour = SigmaMixture(expert, spec.sigma, rng, zeta)
    behaviour.id = (f"sigma-mixture({expert.id}, sigma={spec.sigma:g}, zeta={kind}(M={M}, N={N}, rounds={R}, "
                    f"epochs={E}))")
    rounds = Rounds(spec, zeta, sim.n_agents, policy_seed, sim.schema.names, sim.action_schema.names)
    eps = rollout(sim, behaviour, transitions=spec.transitions, max_steps=spec.max_steps, progress=progress,
                  desc=desc, observer=rounds)
    per = rounds.per_round
    for r, x in enumerate(per):
        end = per[r + 1]["select_seconds_before"] if r + 1 < len(per) else zeta.seconds
        x["select_seconds"] = end - x.pop("select_seconds_before")
    fit = sum(x["fit_seconds"] for x in per)
    record = {"kind": kind, "rounds": R, "candidates": M, "members": N, "epochs": E,
              "cloud_draws": CLOUD_DRAWS if kind == "cloud" else 0,
              "cloud_flow_passes": CLOUD_FLOW_PASSES if kind == "cloud" else 0,
              "rounds_run": len(per), "per_round": per,
              "fit_seconds": fit, "select_seconds": zeta.seconds, "seconds": fit + zeta.seconds}
    return eps, behaviour, record
