"""Lidar: rays from each agent's centre, cast against the other agents' spheres.

VMAS's navigation lidar senses other agents only (not walls, not goals). MuJoCo's ``rangefinder``
sensor sees every geom, walls included, so the rays are cast here, vectorised over worlds,
agents and rays; the result equals ``mujoco.mj_multiRay`` with ``flg_static=0`` from the rig's
sites (``tests/envs/test_sensors.py`` checks this against MuJoCo).
"""

from __future__ import annotations

import numpy as np


def ray_directions(n_rays: int) -> np.ndarray:
    """(n_rays, 2) unit vectors at angles 2*pi*k/n_rays from +x (VMAS's ray layout)."""
    theta = 2 * np.pi * np.arange(n_rays) / n_rays
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def lidar(positions: np.ndarray, radius: float, directions: np.ndarray, max_range: float) -> np.ndarray:
    """Distances from each agent along each ray to the first other agent, capped at max_range.

    Args:
        positions: (B, n_agents, 2) agent centres.
        radius: agent sphere radius.
        directions: (n_rays, 2) unit ray directions.
        max_range: cap (returned where nothing is hit).
    Returns:
        (B, n_agents, n_rays) distances.
    """
    B, n, _ = positions.shape
    src, dst = np.nonzero(~np.eye(n, dtype=bool))                        # pairs i != j, grouped by i
    rel = positions[:, src] - positions[:, dst]                          # (B, pairs, 2): p_i - p_j
    d2 = (rel * rel).sum(-1)
    out = np.full((B, src.size, directions.shape[0]), float(max_range))
    # a ray reaches sphere j within max_range only if j's centre is closer than max_range + r
    near = np.nonzero(d2 < (max_range + radius) ** 2)
    if near[0].size:
        rel = rel[near]                                                  # (K, 2)
        b = rel @ directions.T                                           # (K, rays)
        disc = b * b - (d2[near] - radius * radius)[:, None]
        root = np.sqrt(np.maximum(disc, 0.0))
        t = -b - root
        t = np.where(t >= 0, t, root - b)                                # inside a sphere: exit point
        t[(disc < 0) | (t < 0)] = np.inf
        out[near] = np.minimum(t, max_range)
    return out.reshape(B, n, n - 1, -1).min(axis=2)
