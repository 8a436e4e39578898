"""Training reward shaping beside the envs (icwm_mj.envs.shaping): geometry read from the layout."""

from __future__ import annotations

import numpy as np

from icwm_mj.envs import make
from icwm_mj.envs.give_way import BAY_DEPTH, bay_frame
from icwm_mj.envs.shaping import SHAPING, give_way_potential
from icwm_mj.scenes.shifts import apply_shifts
from icwm_mj.settings import SETTINGS


def test_every_default_shaping_is_known():
    assert {s.shaping for s in SETTINGS.values()} <= {"none", *SHAPING}


def test_bay_point_follows_the_layout():
    sim = make("give_way", batch=2, seed=0)
    assert bay_frame(sim.layout) == (0.0, 1.0)
    mirrored = apply_shifts(sim.layout, ["mirror"])
    assert bay_frame(mirrored)[1] == -1.0


def test_give_way_potential_is_the_detour_until_agent0_passes():
    sim = make("give_way", batch=2, seed=0)
    pos, goal = sim.positions(), sim.goals()
    bay = np.array([0.0, BAY_DEPTH])
    expect = np.linalg.norm(pos[:, 1] - goal[:, 1], axis=-1) - (
        np.linalg.norm(pos[:, 1] - bay, axis=-1) + np.linalg.norm(bay - goal[:, 1], axis=-1))
    np.testing.assert_allclose(give_way_potential(sim), expect)
    assert (give_way_potential(sim) < 0).all()
    sim.place(0, position=(1.0, 0.0))                         # agent 0 well past the bay
    assert (give_way_potential(sim) == 0).all()
