"""Shared synthetic transition systems for the world-model tests."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from icwm_mj.models import Transitions


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def spurious_action_system(n: int, rng: np.random.Generator, policy: str) -> Transitions:
    """p0' = 0.9 p0 + 0.5 a0, p1' = 0.8 p1 + 0.3 p0 + 0.5 a1; a2 has no effect.

    Under the expert, a2 copies a0 (a signal of the same intent); under the random policy it is
    independent. True graph: p0 -> p0, p1; p1 -> p1; a0 -> p0; a1 -> p1; a2 -> nothing.
    """
    s = rng.normal(size=(n, 2))
    a0 = 0.5 * rng.normal(size=n)
    a2 = a0 + 0.05 * rng.normal(size=n) if policy == "expert" else 0.5 * rng.normal(size=n)
    a = np.c_[a0, 0.5 * rng.normal(size=n), a2]
    nxt = np.c_[0.9 * s[:, 0] + 0.5 * a[:, 0], 0.8 * s[:, 1] + 0.3 * s[:, 0] + 0.5 * a[:, 1]]
    nxt += 0.01 * rng.normal(size=(n, 2))
    ids = np.arange(n) // 20
    return Transitions(s, a, nxt, ids, ("agent0.x", "agent0.y"), ("agent0.ux", "agent0.uy", "agent0.signal"))


SPURIOUS_ACTION_GRAPH = np.array([[1, 1], [0, 1], [1, 0], [0, 1], [0, 0]], dtype=float)


def spurious_state_system(n: int, rng: np.random.Generator, policy: str) -> Transitions:
    """p' = p + 0.5 a, g' = g: the expert steers a = 0.8 (g - p), so g predicts p' under the expert.

    g keeps its self-edge, so the input gate (graph reduced over outputs) leaves it open; only the
    matrix gate can hide g from p'. True graph: p -> p; g -> g; a -> p.
    """
    s = rng.normal(size=(n, 2))
    a = 0.8 * (s[:, 1] - s[:, 0]) + 0.05 * rng.normal(size=n) if policy == "expert" else rng.uniform(-2, 2, n)
    nxt = np.c_[s[:, 0] + 0.5 * a, s[:, 1]] + 0.01 * rng.normal(size=(n, 2))
    ids = np.arange(n) // 20
    return Transitions(s, a[:, None], nxt, ids, ("agent0.x", "goal.x"), ("agent0.ux",))


SPURIOUS_STATE_GRAPH = np.array([[1, 0], [0, 1], [1, 0]], dtype=float)


@pytest.fixture(scope="session")
def small_split() -> tuple[Transitions, Transitions]:
    """A 600/200-row train/val split of the spurious-action system (episodes of 20 steps)."""
    rng = np.random.default_rng(7)
    return spurious_action_system(600, rng, "expert"), spurious_action_system(200, rng, "expert")


@pytest.fixture(scope="session")
def spurious_action():
    """(system, true graph) of :func:`spurious_action_system`."""
    return spurious_action_system, SPURIOUS_ACTION_GRAPH


@pytest.fixture(scope="session")
def spurious_state():
    """(system, true graph) of :func:`spurious_state_system`."""
    return spurious_state_system, SPURIOUS_STATE_GRAPH
