import re

import mujoco
import numpy as np

from icwm_mj.scenes.builder import Physics, boundary_limits, build_model, build_spec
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


def test_closed_arena_sides_become_joint_limits():
    limits, walls = boundary_limits(navigation(2))
    assert limits == {"x": (-1.0, 1.0), "y": (-1.0, 1.0)} and walls == {0, 1, 2, 3}
    limits, walls = boundary_limits(give_way())          # only the floor spans the corridor
    assert walls == {0} and np.isclose(limits["y"][0], -0.2 + 0.16)
    lay = navigation(2)
    open_north = lay.replace(walls=tuple(w for w in lay.walls if w.name != "north"))
    assert boundary_limits(open_north) == ({}, set())   # agents could leave: keep the boxes


def test_joint_limits_reproduce_the_box_wall_contacts():
    """Agents pushed into the walls and corners for 3000 steps: the joint-limit scene and the
    same scene with colliding boxes (and no limits) agree to round-off."""
    spec = build_spec(navigation(2), Physics(0.05))
    fast = spec.compile()
    for g in spec.geoms:
        if g.name.startswith("wall_"):
            g.contype = g.conaffinity = 1
    for j in spec.joints:
        j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
    boxes = spec.compile()
    assert fast.jnt_limited.all() and not boxes.jnt_limited.any()
    datas = [mujoco.MjData(m) for m in (fast, boxes)]
    rng = np.random.default_rng(1)
    worst, deepest = 0.0, 0.0
    for d in datas:
        d.qpos[:] = [0.8, 0.9, 0.75, -0.9]
    for t in range(3000):
        push = np.array([1, 1, 1, -1]) * (0.6 if (t // 100) % 2 == 0 else -0.6)
        u = np.clip(rng.uniform(-1, 1, 4) + push, -1, 1)
        for m, d in zip((fast, boxes), datas):
            d.qvel[:] *= 0.75
            d.ctrl[:] = u
            mujoco.mj_step(m, d, nstep=2)
        worst = max(worst, float(np.abs(datas[0].qpos - datas[1].qpos).max()))
        deepest = max(deepest, float(np.abs(datas[1].qpos).max()))
    assert deepest > 1.0          # the walls were hit (soft contacts let centres pass 1 slightly)
    assert worst < 1e-10
