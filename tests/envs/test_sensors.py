import mujoco
import numpy as np

from icwm_mj.envs import make
from icwm_mj.scenes.builder import build_model


def test_lidar_equals_mujoco_rays_against_other_agents():
    """Our vectorised lidar = mujoco.mj_ray from the agent centre along each rig site's z-axis,
    with flg_static=0 (walls skipped)."""
    sim = make("navigation", n_agents=4, batch=1, seed=0)
    m, _ = build_model(sim.layout, sim.physics())   # the scene with its lidar rig sites
    assert m.nq == sim.model.nq and sim.model.nsite < m.nsite
    data = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    checked_hits = 0
    for _ in range(25):
        pos = rng.uniform(-0.5, 0.5, (4, 2))
        for i in range(4):
            sim.place(i, position=pos[i], velocity=[0, 0])
        data.qpos[:] = sim.qpos[0]
        mujoco.mj_forward(m, data)
        state = sim.true_state()[0].reshape(4, -1)[:, -12:]
        for i in range(4):
            body = m.body(f"agent{i}/body").id
            for k in range(12):
                site = m.site(f"agent{i}/lidar{k:02d}/ray").id
                geomid = np.zeros(1, np.int32)
                d = mujoco.mj_ray(m, data, data.xpos[body], data.site_xmat[site].reshape(3, 3)[:, 2],
                                  None, 0, body, geomid)
                expect = 0.35 if d < 0 else min(d, 0.35)
                assert abs(state[i, k] - expect) < 1e-9
                checked_hits += d >= 0 and d < 0.35
    assert checked_hits > 20
