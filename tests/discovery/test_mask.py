"""Soft mask Γ = σ(log(α/(p+ε))/κ) with hand-checked numbers, and the named lagged mask."""

import numpy as np
import pytest

from icwm_mj.discovery import graph_adjacency, lagged_mask, pcmciplus, soft_mask


def test_soft_mask_hand_checked():
    # κ = 1: Γ = α / (α + p + ε)
    p = np.array([0.0, 0.005, 0.05, 1.0])
    g = soft_mask(p, alpha=0.005, kappa=1.0, eps=1e-12)
    np.testing.assert_allclose(g, [0.005 / (0.005 + 1e-12), 0.5, 0.005 / 0.055, 0.005 / 1.005],
                               rtol=1e-9)
    # κ = 0.5: Γ = r² / (1 + r²), r = α / (p + ε)
    r = 0.005 / (0.05 + 1e-12)
    assert soft_mask(np.array(0.05), 0.005, kappa=0.5) == pytest.approx(r**2 / (1 + r**2))
    # κ -> 0 approaches the binary shutter p < α
    sharp = soft_mask(np.array([0.004, 0.006]), 0.005, kappa=1e-3)
    assert sharp[0] > 1 - 1e-6 and sharp[1] < 1e-6


@pytest.mark.parametrize("bad", [dict(alpha=0.0), dict(kappa=0.0), dict(eps=0.0)])
def test_soft_mask_rejects_bad_parameters(bad):
    kw = dict(alpha=0.05, kappa=1.0, eps=1e-12) | bad
    with pytest.raises(ValueError):
        soft_mask(np.array([0.1]), **kw)
    with pytest.raises(ValueError, match="p_values"):
        soft_mask(np.array([1.5]), alpha=0.05)


def _fake_result():
    """3 variables a, b, u (an action); p-values at lag 1 set by hand."""
    p = np.ones((3, 3, 2))
    p[:, :, 0] = 0.0          # contemporaneous entries must be ignored
    p[0, 0, 1] = 1e-6         # a(t) -> a(t+1)
    p[2, 0, 1] = 0.004        # u(t) -> a(t+1)
    p[2, 1, 1] = 0.02         # u(t) -> b(t+1), not significant at 0.005
    graph = np.full((3, 3, 2), "", dtype="<U3")
    graph[0, 0, 1] = graph[2, 0, 1] = graph[2, 1, 1] = "-->"
    return {"p_matrix": p, "graph": graph, "var_names": ["a", "b", "u"], "alpha_level": 0.005}


def test_lagged_mask_by_name():
    m = lagged_mask(_fake_result(), inputs=["a", "b", "u"], outputs=["a", "b"], kappa=1.0)
    assert m.inputs == ("a", "b", "u") and m.outputs == ("a", "b") and m.alpha == 0.005
    np.testing.assert_array_equal(m.binary, [[True, False], [False, False], [True, False]])
    assert m.soft[2, 1] == pytest.approx(0.005 / (0.005 + 0.02 + 1e-12))
    np.testing.assert_allclose(m.gate, m.soft.max(axis=1))
    assert m.binary_gate.tolist() == [True, False, True]
    assert m.parents("a") == ["a", "u"] and m.parents("b") == []
    with pytest.raises(ValueError):
        m.soft[0, 0] = 1.0    # read-only
    reordered = lagged_mask(_fake_result(), inputs=["u", "a"], outputs=["b"], alpha=0.05)
    np.testing.assert_array_equal(reordered.binary, [[True], [False]])
    adj = graph_adjacency(_fake_result(), inputs=["a", "b", "u"], outputs=["a", "b"])
    np.testing.assert_array_equal(adj, [[True, False], [False, False], [True, True]])


def test_lagged_mask_errors():
    with pytest.raises(KeyError, match="zz"):
        lagged_mask(_fake_result(), inputs=["a", "zz"])
    with pytest.raises(ValueError, match="lag"):
        lagged_mask(_fake_result(), lag=0)


def test_state_action_pipeline_recovers_action_effect():
    """s(t+1) = 0.8 s(t) + 0.5 a(t) + noise with random actions: the lag-1 mask finds
    s->s and a->s, and nothing into the action."""
    rng = np.random.default_rng(0)
    episodes = []
    for _ in range(20):
        a = rng.uniform(-1, 1, 100)
        s = np.zeros(100)
        for t in range(1, 100):
            s[t] = 0.8 * s[t - 1] + 0.5 * a[t - 1] + 0.1 * rng.normal()
        episodes.append(np.column_stack([s, a]))
    res = pcmciplus(episodes, var_names=["s", "a"], progress=False)
    m = lagged_mask(res, inputs=["s", "a"], outputs=["s"])
    assert m.binary[:, 0].tolist() == [True, True] and m.soft.min() > 0.99
    into_action = lagged_mask(res, inputs=["s", "a"], outputs=["a"])
    assert not into_action.binary.any()
