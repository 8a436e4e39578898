"""The sigma-mixture: per-agent random rate equals sigma, agents independent, actions correct."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from icwm_mj.collect.mixture import FixedActionOverride, SigmaMixture, UniformRandom
from icwm_mj.envs import make


def _draw(sim, mix, expert, steps):
    flags, acts, exps = [], [], []
    obs = sim.observations(sim.state())
    for _ in range(steps):
        a, r = mix(obs, sim)
        flags.append(r)
        acts.append(a)
        exps.append(expert.act(obs, sim))
    return np.stack(flags), np.stack(acts), np.stack(exps)


@pytest.mark.parametrize("sigma", [0.01, 0.25, 0.5, 0.75, 0.99])
def test_random_rate_matches_sigma_per_agent_and_agents_independent(sigma, expert):
    sim = make("navigation", n_agents=4, batch=50, seed=1)
    ex = expert("navigation")
    mix = SigmaMixture(ex, sigma, np.random.default_rng(7))
    flags, acts, exps = _draw(sim, mix, ex, 100)                 # 5,000 coin flips per agent
    n = flags.shape[0] * flags.shape[1]
    for i in range(4):
        k = int(flags[..., i].sum())
        assert stats.binomtest(k, n, sigma).pvalue > 1e-3, (i, k / n, sigma)
        assert abs(k / n - sigma) < 4 * np.sqrt(sigma * (1 - sigma) / n)
    if 0.05 < sigma < 0.95:                                     # chi-square needs both outcomes
        for i in range(4):
            for j in range(i + 1, 4):
                table = np.histogram2d(flags[..., i].ravel(), flags[..., j].ravel(), bins=2)[0]
                assert stats.chi2_contingency(table).pvalue > 1e-3, (i, j, table)
    # expert action exactly where not random; uniform on [-1, 1] (mean 0, var 1/3) where random
    assert np.array_equal(acts[~flags], exps[~flags])
    rnd = acts[flags]
    if len(rnd) > 1000:
        assert abs(rnd.mean()) < 0.03 and abs(rnd.var() - 1 / 3) < 0.02
        assert stats.kstest(rnd[:, 0], stats.uniform(-1, 2).cdf).pvalue > 1e-3


def test_sigma_zero_is_the_expert_and_one_is_uniform(expert):
    sim = make("give_way", batch=8, seed=0)
    ex = expert("give_way")
    f0, a0, e0 = _draw(sim, SigmaMixture(ex, 0.0, np.random.default_rng(0)), ex, 20)
    assert not f0.any() and np.array_equal(a0, e0)
    f1, a1, _ = _draw(sim, SigmaMixture(ex, 1.0, np.random.default_rng(0)), ex, 20)
    assert f1.all() and np.abs(a1).max() <= 1.0 and a1.std() > 0.5


def test_same_generator_seed_gives_same_draws(expert):
    sim = make("navigation", batch=4, seed=0)
    ex = expert("navigation")
    a = _draw(sim, SigmaMixture(ex, 0.5, np.random.default_rng(3)), ex, 10)
    b = _draw(sim, SigmaMixture(ex, 0.5, np.random.default_rng(3)), ex, 10)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_fixed_override_and_bad_inputs(expert):
    sim = make("navigation", n_agents=3, batch=4, seed=0)
    mix = FixedActionOverride(UniformRandom(np.random.default_rng(0)), (0,), (0.6, 0.8))
    a, r = mix(sim.observations(sim.state()), sim)
    assert np.allclose(a[:, 0], [0.6, 0.8]) and not r[:, 0].any() and r[:, 1:].all()
    with pytest.raises(ValueError, match="sigma"):
        SigmaMixture(expert("navigation"), 1.5, np.random.default_rng(0))
    with pytest.raises(TypeError, match="Generator"):
        SigmaMixture(expert("navigation"), 0.5, 0)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        FixedActionOverride(mix, (0,), (2.0, 0.0))


def test_one_sigma_per_world_as_the_ground_truth_samples(expert):
    """σ per world: world 0 (σ = 0) is always the expert, world 1 (σ = 1) always random, world 2
    (σ = 0.5) random in about half of its 2 x 400 agent-steps; the scalar mixture's stream is kept."""
    sim = make("give_way", batch=3, seed=2)
    ex = expert("give_way")
    mix = SigmaMixture(ex, [0.0, 1.0, 0.5], np.random.default_rng(3))
    flags, acts, exps = _draw(sim, mix, ex, 400)
    assert not flags[:, 0].any() and flags[:, 1].all()
    assert 0.45 < flags[:, 2].mean() < 0.55
    np.testing.assert_array_equal(acts[:, 0], exps[:, 0])
    assert "per-world(0,1,0.5)" in mix.id
    with pytest.raises(ValueError, match="sigma: per-world"):
        SigmaMixture(ex, [0.5, 1.5], np.random.default_rng(0))
    with pytest.raises(ValueError, match="2 per-world values for 3 worlds"):
        SigmaMixture(ex, [0.5, 0.5], np.random.default_rng(0))(sim.observations(sim.state()), sim)
