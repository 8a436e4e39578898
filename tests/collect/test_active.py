"""Targeted π_int (issue 29): disagreement and cloud-variance ζ collected in rounds; determinism,
the recorded rounds and cost, the argmax among the candidates, and unchanged uniform identities."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from icwm_mj.collect.active import CloudVariance, Disagreement, fit_surrogate, resolve_targeting
from icwm_mj.collect.datasets import CollectSpec, collect
from icwm_mj.collect.mixture import SigmaMixture, TargetedZeta
from icwm_mj.envs import make

TINY = dict(transitions=240, batch=4, max_steps=30, seed=5, intervention_rounds=3, intervention_candidates=4,
            intervention_epochs=1)


@pytest.fixture(scope="module")
def uniform_data(expert):
    spec = CollectSpec("give_way", "train", sigma=0.9, transitions=400, batch=8, max_steps=50, seed=2)
    return collect(spec, expert("give_way"), progress=False).transitions()


@pytest.mark.parametrize("kind", ["disagreement", "cloud"])
def test_targeted_collection_is_reproducible_and_records_its_rounds(kind, expert):
    members = 3 if kind == "disagreement" else 1
    spec = CollectSpec("give_way", "train", sigma=0.75, intervention=kind, intervention_members=members, **TINY)
    a = collect(spec, expert("give_way"), progress=False)
    b = collect(spec, expert("give_way"), progress=False)
    assert a.n_transitions == 240
    for f in ("states", "actions", "random", "offsets"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
    rec = a.manifest["intervention"]
    assert (rec["kind"], rec["rounds"], rec["candidates"], rec["members"], rec["epochs"]) == (kind, 3, 4, members, 1)
    per = rec["per_round"]
    assert [r["proposal"] for r in per] == ["uniform", kind, kind] and rec["rounds_run"] == 3
    assert [r["starts_at"] >= s for r, s in zip(per, (0, 80, 160))] == [True] * 3
    assert per[0]["fit_transitions"] == 0 and 80 <= per[1]["fit_transitions"] < per[2]["fit_transitions"]
    assert per[0]["select_seconds"] == 0 and per[1]["fit_seconds"] > 0 and per[1]["select_seconds"] > 0
    assert a.manifest["intervention_seconds"] == pytest.approx(rec["fit_seconds"] + rec["select_seconds"])
    assert f"zeta={kind}(M=4, N={members}, rounds=3, epochs=1)" in a.manifest["behaviour"]
    assert a.manifest["config"]["spec"]["intervention_rounds"] == 3
    # the random rate is still sigma's (last frames carry no action); a different seed gives other data
    acted = np.ones(len(a.random), bool)
    acted[a.offsets[1:] - 1] = False
    assert 0.6 < a.random[acted].mean() < 0.9
    other = collect(CollectSpec("give_way", "train", sigma=0.75, intervention=kind, intervention_members=members,
                                **{**TINY, "seed": 6}), expert("give_way"), progress=False)
    assert not np.array_equal(other.actions, a.actions, equal_nan=True)


def _direct_disagreement(model, states, actions):
    """(1/N) Σ_i ‖(μ_i − μ̄) / σ_Δ‖² from the public per-member predictions (physical outputs)."""
    members = model.predict_members(states, actions)[:, :, model.outputs]
    y_std = model._stats["y_std"].cpu().numpy().astype(np.float64)
    return (((members - members.mean(axis=0)) / y_std) ** 2).sum(axis=-1).mean(axis=0)


@pytest.mark.parametrize("kind", ["disagreement", "cloud"])
def test_chosen_actions_are_the_argmax_of_the_surrogate_among_the_candidates(kind, expert, uniform_data):
    torch.manual_seed(0)
    members = 4 if kind == "disagreement" else 1
    surrogate = fit_surrogate(kind, uniform_data, 2, members, 2, seed=3)
    assert isinstance(surrogate, Disagreement if kind == "disagreement" else CloudVariance)
    sim = make("give_way", batch=6, seed=11)
    ex = expert("give_way")
    mix = SigmaMixture(ex, 0.6, np.random.default_rng(4), TargetedZeta(kind, 5, np.random.default_rng(9), surrogate))
    state = sim.state()
    for _ in range(3):                           # a few steps so that some worlds mix random and expert agents
        obs = sim.observations(state)
        actions, coin = mix(obs, sim, state=state)
        worlds, cand, joint, scores = mix.zeta.last
        assert cand.shape == (len(worlds), 5, 2, 2) and np.all(np.abs(cand) <= 1)
        assert set(worlds) == set(np.flatnonzero(coin.any(axis=1)))
        exp = ex.act(obs, sim)
        np.testing.assert_array_equal(actions[~coin], exp[~coin])            # the expert where not random
        keep = np.repeat(~coin[worlds][:, None], 5, axis=1)                  # (W, M, n): non-random agents
        np.testing.assert_array_equal(joint[keep], np.repeat(exp[worlds][:, None], 5, axis=1)[keep])
        s_rep = np.repeat(state[worlds], 5, axis=0)
        flat = joint.reshape(len(worlds) * 5, 4)
        if kind == "disagreement":
            direct = _direct_disagreement(surrogate.model, s_rep, flat).reshape(-1, 5)
            np.testing.assert_allclose(scores, direct, rtol=1e-3, atol=1e-6)
        else:                                    # the same base draws, one candidate at a time
            ctx, draws = surrogate.cloud.context(s_rep, flat), surrogate.last_draws
            direct = np.empty(ctx.shape[0])
            with torch.no_grad():
                for i in range(ctx.shape[0]):
                    direct[i] = float(surrogate.cloud.flow(ctx[i:i + 1]).transform.inv(draws).var(dim=0).sum())
            direct = direct.reshape(-1, 5)
            np.testing.assert_allclose(scores, direct, rtol=1e-4, atol=1e-7)
        best = direct.argmax(axis=1)
        chosen = cand[np.arange(len(worlds)), best]                           # (W, n, a)
        rand = coin[worlds]
        np.testing.assert_array_equal(actions[worlds][rand], chosen[rand])
        state = sim.step(actions).state


def test_cloud_variance_ranks_like_many_draws(uniform_data):
    """8 shared base draws rank candidates like 512 other draws of the cloud (the spearman is ~0.8
    on this barely trained cloud, whose variances span only ~10%)."""
    from scipy import stats

    surrogate = fit_surrogate("cloud", uniform_data, 2, 1, 3, seed=1)
    rng = np.random.default_rng(0)
    rows = rng.choice(uniform_data.n, 40, replace=False)
    s, a = uniform_data.states[rows], rng.uniform(-1, 1, (40, 4))
    many = CloudVariance(surrogate.cloud, draws=512, seed=99)(s, a)
    assert stats.spearmanr(surrogate(s, a), many).statistic > 0.6
    draws = surrogate.cloud.sample(s[:5], a[:5], n_draws=512, seed=0)     # the same quantity as SpineCloud's draws
    plain = (((draws - draws.mean(axis=0)) / surrogate.cloud.target_std) ** 2).mean(axis=0).sum(axis=-1)
    np.testing.assert_allclose(plain, many[:5], rtol=0.25)


def test_cloud_surrogate_samples_in_two_passes_per_transform(uniform_data):
    """The surrogate's flow is coupling (2 sequential passes per transform): 3 transforms x 2 = 6
    conditioner calls per inverse, against 3 x d_s = 30 for the analyses' autoregressive cloud."""
    from icwm_mj.models import FlowConfig, SpineCloud, TrainConfig

    surrogate = fit_surrogate("cloud", uniform_data, 2, 1, 1, seed=1)
    auto = SpineCloud(surrogate.cloud.spine, FlowConfig(), TrainConfig(epochs=1, progress=False)).fit(
        uniform_data, uniform_data.subset(np.arange(256)))
    s, a = uniform_data.states[:16], uniform_data.actions[:16]

    def conditioner_calls(cloud) -> int:
        calls = []
        hooks = [m.register_forward_hook(lambda *_: calls.append(1))
                 for t in cloud.flow.transform.transforms for m in [getattr(t, "hyper", None)] if m is not None]
        CloudVariance(cloud, draws=4)(s, a)
        for h in hooks:
            h.remove()
        return len(calls)

    assert surrogate.cloud.flow_config.passes == 2
    assert conditioner_calls(surrogate.cloud) == 3 * 2
    assert conditioner_calls(auto) == 3 * uniform_data.states.shape[1]


def test_uniform_and_persistent_specs_keep_their_identity():
    spec = CollectSpec("give_way", "train", sigma=0.5, transitions=480, seed=1, batch=8)
    assert spec.to_dict() == {"env": "give_way", "kind": "train", "obs": "full", "n_agents": None, "sigma": 0.5,
                              "transitions": 480, "episodes": None, "max_steps": None, "seed": 1, "batch": 8}
    assert spec.zeta_tag == "" and spec.stem == "train-sigma0.50"
    held = CollectSpec("give_way", "train", sigma=0.5, transitions=480, intervention="held", intervention_steps=5)
    assert set(held.to_dict()) == set(spec.to_dict()) | {"intervention", "intervention_steps"}
    assert held.zeta_tag == "/held5"
    d = CollectSpec("give_way", "train", sigma=0.5, transitions=480, intervention="disagreement")
    assert (d.intervention_rounds, d.intervention_candidates, d.intervention_members, d.intervention_epochs) == \
        (4, 16, 5, 5)                                                         # the defaults, resolved into the key
    assert d.to_dict()["intervention_members"] == 5 and d.stem == "train-sigma0.50-disagreement-r4m16n5e5"
    assert CollectSpec("give_way", "train", sigma=0.5, transitions=480, intervention="cloud").intervention_members == 1


@pytest.mark.parametrize("kw, field", [
    ({"intervention": "held", "intervention_steps": 5, "intervention_rounds": 3}, "intervention_rounds"),
    ({"intervention_candidates": 4}, "intervention_candidates"),
    ({"intervention": "disagreement", "intervention_rounds": 1}, "intervention_rounds"),
    ({"intervention": "disagreement", "intervention_candidates": 1}, "intervention_candidates"),
    ({"intervention": "disagreement", "intervention_members": 1}, "intervention_members"),
    ({"intervention": "cloud", "intervention_epochs": -1}, "intervention_epochs"),
    ({"intervention": "cloud", "intervention_steps": 3}, "intervention_steps"),
    ({"intervention": "disagreement", "intervention_rounds": 500}, "intervention_rounds"),
])
def test_bad_targeting_settings_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field) as err:
        CollectSpec("give_way", "train", sigma=0.5, transitions=480, **kw)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="intervention"):
        CollectSpec("give_way", "random", sigma=0.9, episodes=2, intervention="cloud")
    with pytest.raises(ValueError, match="intervention_members"):
        resolve_targeting("disagreement", 0, 0, 1, 0)


def test_profile_regimes_take_the_targeting_keys(tmp_path):
    from icwm_mj.sweep.profile import ProfileError, load_profile

    text = ('env = "give_way"\nsigmas = [0.5]\nobs = ["full"]\nagents = [2]\n[regimes.normal]\ntransitions = 480\n'
            '[regimes.qbc]\ntransitions = 480\nintervention = "disagreement"\nintervention_rounds = 3\n'
            '[profiles.p]\n[profiles.bad.regimes.qbc]\nintervention_members = 1\n')
    path = tmp_path / "p.toml"
    path.write_text(text)
    p = load_profile("give_way", "p", path=path)
    assert p.regime("qbc").intervention_rounds == 3
    from icwm_mj.sweep.plan import build_plan

    specs = {c.tags["regime"]: c.config["spec"] for c in build_plan(p, {("give_way", 2, "full"): "x/y"}).cells
             if c.stage == "dataset" and c.config["spec"]["kind"] == "train"}
    assert "intervention" not in specs["normal"] and "intervention_rounds" not in specs["normal"]
    assert (specs["qbc"]["intervention_rounds"], specs["qbc"]["intervention_members"]) == (3, 5)
    with pytest.raises(ProfileError, match="regimes.qbc: intervention_members"):
        load_profile("give_way", "bad", path=path)
