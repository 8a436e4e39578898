import re

import mujoco
import numpy as np

from icwm_mj.scenes.builder import Physics, build_model
from icwm_mj.scenes.defaults import give_way, navigation


def test_navigation_scene_structure():
    model, xml = build_model(navigation(3), Physics(0.05, lidar_rays=12))
    assert (model.nq, model.nv, model.nu, model.nmocap) == (6, 6, 6, 3)
    assert model.opt.timestep == 0.05 and model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    rays = [model.site(i).name for i in range(model.nsite) if "lidar" in model.site(i).name]
    assert len(rays) == 36 and "agent2/lidar11/ray" in rays
    assert model.geom("agent1/geom").size[0] == 0.1
    assert np.isclose(model.body_mass[model.body("agent0/body").id], 1.0)
    assert not re.search(r"\d\.\d{10,}", xml), "MJCF carries float noise"
    again = mujoco.MjModel.from_xml_string(xml)
    assert again.nq == model.nq and again.ngeom == model.ngeom


def test_walls_match_the_layout():
    lay = give_way()
    model, _ = build_model(lay, Physics(0.01, force_limit=1.1))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for w in lay.walls:
        g = model.geom(f"wall_{w.name}/geom")
        assert np.allclose(data.geom_xpos[g.id][:2], w.center)
        assert np.allclose(g.size[:2], w.half)
    assert np.allclose(model.actuator_ctrlrange[:, 1], 1.1)


def test_lidar_rays_point_every_30_degrees():
    model, _ = build_model(navigation(2), Physics(0.05, lidar_rays=12))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for k in (0, 3, 7):
        z = data.site_xmat[model.site(f"agent0/lidar{k:02d}/ray").id].reshape(3, 3)[:, 2]
        assert np.allclose(z[:2], [np.cos(k * np.pi / 6), np.sin(k * np.pi / 6)], atol=1e-12)
