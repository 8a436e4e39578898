"""Graph metrics with hand-checked numbers and the paper's triangle-inequality behaviour."""

import numpy as np
import pytest

from icwm_mj.discovery import (
    auroc,
    average_precision,
    frobenius,
    graph_metrics,
    l1_shd,
    lagged_mask,
    normalized_spectral_distance,
    shd,
    spectral_distance,
    square_adjacency,
)

TRUTH = np.array([[1, 1, 0],
                  [0, 1, 1],
                  [0, 0, 1]], dtype=bool)


def test_binary_shd_and_reversal_convention():
    pred = TRUTH.copy()
    pred[0, 2] = True      # extra edge
    pred[1, 1] = False     # missing edge
    assert shd(pred, TRUTH) == 2
    rev = np.zeros((2, 2), bool)
    rev[1, 0] = True
    fwd = np.zeros((2, 2), bool)
    fwd[0, 1] = True
    assert shd(rev, fwd) == 2 and shd(rev, fwd, reversed_as_one=True) == 1
    assert shd(np.full((2, 2), 0.6), np.ones((2, 2))) == 0   # soft input thresholded at 0.5


def test_continuous_distances_hand_checked():
    pred = TRUTH.astype(float)
    pred[0, 1] = 0.25
    pred[2, 0] = 0.5
    assert l1_shd(pred, TRUTH) == pytest.approx(0.75 + 0.5)
    assert frobenius(pred, TRUTH) == pytest.approx(np.sqrt(0.75**2 + 0.5**2))


def test_spectral_hand_checked():
    swap = np.array([[0.0, 1.0], [1.0, 0.0]])          # eigenvalues +1, -1
    assert spectral_distance(np.zeros((2, 2)), swap) == pytest.approx(np.sqrt(2))
    assert normalized_spectral_distance(np.zeros((2, 2)), swap) == pytest.approx(1.0)
    d = spectral_distance(np.diag([2.0, 0.0]), np.eye(2))   # (2, 0) vs (1, 1)
    assert d == pytest.approx(np.sqrt(2))
    assert normalized_spectral_distance(np.diag([2.0, 0.0]), np.eye(2)) == \
        pytest.approx(np.sqrt(2) / (2 + np.sqrt(2)))
    assert normalized_spectral_distance(np.zeros((3, 3)), np.zeros((3, 3))) == 0.0
    with pytest.raises(ValueError, match="square"):
        spectral_distance(np.zeros((2, 3)), np.zeros((2, 3)))


def test_spectral_ignores_relabelling_shd_does_not():
    """Swapping two agents' roles is a permutation: same spectrum, different wiring."""
    a = TRUTH.astype(float)
    perm = np.eye(3)[[1, 0, 2]]
    relabelled = perm @ a @ perm.T
    assert spectral_distance(relabelled, a) == pytest.approx(0.0, abs=1e-12)
    assert shd(relabelled, a) == 4


def test_ranking_metrics_hand_checked():
    scores = np.array([[0.9, 0.8], [0.3, 0.1]])
    truth = np.array([[1, 0], [1, 0]])
    assert auroc(scores, truth) == pytest.approx(0.75)          # 3 of 4 pos/neg pairs
    assert average_precision(scores, truth) == pytest.approx((1 + 2 / 3) / 2)
    assert np.isnan(auroc(scores, np.ones((2, 2))))


def test_triangle_inequality_behaviour():
    """Disjoint perturbations (paper, "Causal Metric Stress Tests"): a structural flip of two
    entries and a soft attenuation (1 -> 0.2) of two other edges. SHD and L1 add up exactly,
    Frobenius is strictly sub-additive."""
    a1 = TRUTH.astype(float)
    small1 = a1.copy()
    small1[0, 2] = 1.0      # flips
    small1[2, 0] = 1.0
    small2 = a1.copy()
    small2[0, 1] = 0.2      # soft edges
    small2[1, 2] = 0.2
    big = small1.copy()
    big[0, 1] = big[1, 2] = 0.2
    assert (shd(small1, a1), shd(small2, a1), shd(big, a1)) == (2, 2, 4)
    assert l1_shd(small1, a1) == pytest.approx(2.0)
    assert l1_shd(small2, a1) == pytest.approx(1.6)
    assert l1_shd(big, a1) == pytest.approx(l1_shd(small1, a1) + l1_shd(small2, a1))
    f1, f2, fb = frobenius(small1, a1), frobenius(small2, a1), frobenius(big, a1)
    assert (f1, f2, fb) == pytest.approx((np.sqrt(2), np.sqrt(1.28), np.sqrt(3.28)))
    assert fb < f1 + f2


def test_graph_metrics_on_named_mask():
    p = np.ones((3, 3, 2))
    p[0, 0, 1] = 1e-9
    p[2, 0, 1] = 1e-9
    p[1, 1, 1] = 0.5
    res = {"p_matrix": p, "var_names": ["a", "b", "u"], "alpha_level": 0.005}
    mask = lagged_mask(res, inputs=["a", "b", "u"], outputs=["a", "b"])
    # truth given in another order: rows (u, a, b), columns (b, a)
    truth = np.array([[False, True], [False, True], [True, False]])
    m = graph_metrics(mask, truth, truth_inputs=["u", "a", "b"], truth_outputs=["b", "a"])
    assert m["shd"] == 1.0                              # b -> b missed
    assert m["l1_shd"] == pytest.approx(np.abs(mask.soft - [[1, 0], [0, 1], [1, 0]]).sum())
    assert m["auroc"] == pytest.approx(1.0)
    sq, nodes = square_adjacency(mask.binary, mask.inputs, mask.outputs)
    assert nodes == ["a", "b", "u"] and sq.shape == (3, 3) and sq[2, 0] == 1.0
    assert set(m) >= {"spectral", "spectral_binary", "normalized_spectral", "frobenius",
                      "frobenius_binary", "average_precision", "normalized_spectral_binary"}
    with pytest.raises(KeyError):
        graph_metrics(mask, truth, truth_inputs=["u", "a", "zz"], truth_outputs=["b", "a"])
    with pytest.raises(ValueError, match="shape"):
        graph_metrics(mask, truth[:2])
