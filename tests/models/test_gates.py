"""Mask validation and shaping for the input and matrix gates."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from icwm_mj.models import MaskError, prepare_mask
from icwm_mj.models.gates import apply_gate


def test_input_gate_reduces_a_matrix_with_max_over_outputs() -> None:
    m = np.array([[0.2, 0.9], [0.0, 0.0], [0.5, 0.1]])
    np.testing.assert_allclose(prepare_mask(m, 3, 2, "input"), [0.9, 0.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(prepare_mask(m, 3, 2, "matrix"), m, rtol=1e-6)
    np.testing.assert_allclose(prepare_mask(np.array([1.0, 0.0, 0.5]), 3, 2, "matrix"),
                               [[1, 1], [0, 0], [0.5, 0.5]])
    assert prepare_mask(None, 3, 2, "matrix") is None


def test_apply_gate_shapes() -> None:
    x = torch.ones(4, 3)
    assert apply_gate(x, torch.tensor([1.0, 0.0, 0.5])).tolist()[0] == [1.0, 0.0, 0.5]
    g = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    out = apply_gate(x, g)
    assert out.shape == (4, 2, 3)
    assert out[0, 0].tolist() == [1.0, 0.0, 0.5] and out[0, 1].tolist() == [0.0, 1.0, 0.5]


@pytest.mark.parametrize("mask,match", [
    (np.ones((3, 3)), "shape"), (np.full(3, -0.1), r"\[0, 1\]"), (np.array([1, np.nan, 0]), r"\[0, 1\]"),
    (np.array(["a", "b", "c"]), "numeric"),
])
def test_bad_masks(mask, match) -> None:
    with pytest.raises(MaskError, match=match):
        prepare_mask(mask, 3, 2, "input")


def test_binary_requirement_and_gate_kind() -> None:
    with pytest.raises(MaskError, match="binary"):
        prepare_mask(np.array([1.0, 0.3, 0.0]), 3, 2, "input", require_binary=True)
    with pytest.raises(MaskError, match="gate"):
        prepare_mask(None, 3, 2, "block")


def test_hard_gates_round_at_one_half_and_keep_only_predicted_outputs() -> None:
    m = np.array([[0.2, 0.9, 1.0], [0.005, 0.005, 1.0], [0.5, 0.1, 0.0]])
    np.testing.assert_array_equal(prepare_mask(m, 3, 3, "input_hard", outputs=np.array([0, 1])), [1, 0, 1])
    np.testing.assert_array_equal(prepare_mask(m, 3, 3, "matrix_hard", outputs=np.array([0, 1])),
                                  [[0, 1], [0, 0], [1, 0]])
    np.testing.assert_allclose(prepare_mask(m, 3, 3, "input", outputs=np.array([0, 1])), [0.9, 0.005, 0.5])


def test_lagged_mask_objects_are_aligned_by_name() -> None:
    from icwm_mj.models.gates import align_mask

    class Lagged:  # the attributes a discovery LaggedMask has
        inputs = ("u", "x", "y")
        outputs = ("y", "x")
        soft = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])

    out = align_mask(Lagged(), ("x", "y", "u"), ("x", "y", "rel.dx"))
    np.testing.assert_allclose(out, [[0.4, 0.3, 0.0], [0.6, 0.5, 0.0], [0.2, 0.1, 0.0]])
    with pytest.raises(MaskError, match="lacks"):
        align_mask(Lagged(), ("x", "z"), ("x",))
