"""The discovery view: which variables discovery sees and how masks extend to derived ones."""

import numpy as np
import pytest

from icwm_mj.discovery.mask import LaggedMask, soft_mask
from icwm_mj.discovery.view import discovery_view, expand_mask
from icwm_mj.envs.registry import make
from icwm_mj.envs.schema import Schema, Var


def test_navigation_view_is_positions_velocities_and_actions():
    sim = make("navigation", n_agents=2)
    v = discovery_view(sim.schema, sim.action_schema)
    assert v.state_names == ("agent0.x", "agent0.y", "agent0.vx", "agent0.vy",
                             "agent1.x", "agent1.y", "agent1.vx", "agent1.vy")
    assert v.action_names == ("agent0.ux", "agent0.uy", "agent1.ux", "agent1.uy")
    assert v.derived["agent1.goal0.dy"] == ("agent1.y",)
    assert set(v.derived["agent0.lidar05"]) == {"agent0.x", "agent0.y", "agent1.x", "agent1.y"}
    assert len(v.derived) == 40 - 8 and v.static == ()
    assert v.inputs == sim.schema.names + sim.action_schema.names


def test_give_way_and_two_door_views():
    sim = make("give_way")
    v = discovery_view(sim.schema, sim.action_schema)
    assert v.derived == {"rel.dx": ("agent0.x", "agent1.x"), "rel.dy": ("agent0.y", "agent1.y")}
    sim = make("two_door")
    v = discovery_view(sim.schema, sim.action_schema)
    assert "door_red.state" in v.state_names and "agent1.vyaw" in v.state_names
    assert set(v.static) == {"door_red.x", "door_red.y", "door_blue.x", "door_blue.y"}
    # the heading enters as its angle; cos/sin are derived from it
    assert v.state_names[:6] == ("agent0.x", "agent0.y", "agent0.yaw", "agent0.vx", "agent0.vy", "agent0.vyaw")
    assert v.angles == {"agent0.yaw": ("agent0.cos", "agent0.sin"), "agent1.yaw": ("agent1.cos", "agent1.sin")}
    assert v.derived["agent1.sin"] == ("agent1.yaw",) and v.tags["agent0.yaw"] == "heading"
    assert len(v.names) == 14 + 6
    comp = discovery_view(sim.schema, sim.action_schema, heading="components")
    assert len(comp.names) == 16 + 6 and "agent0.cos" in comp.state_names and comp.angles == {}
    with pytest.raises(ValueError, match="heading"):
        discovery_view(sim.schema, sim.action_schema, heading="quaternion")


def test_heading_angle_column_is_unwrapped_along_the_episode():
    sim = make("two_door")
    v = discovery_view(sim.schema, sim.action_schema)
    names = sim.schema.names + sim.action_schema.names
    yaw = np.linspace(2.5, 9.0, 40)                      # turns past pi twice
    ep = np.zeros((40, len(names)))
    ep[:, names.index("agent0.cos")], ep[:, names.index("agent0.sin")] = np.cos(yaw), np.sin(yaw)
    ep[:, names.index("agent1.cos")] = 1.0
    ep[5, names.index("agent1.cos")] = ep[5, names.index("agent1.sin")] = -99.0   # agent 1 masked
    ep[:, names.index("agent0.x")] = np.arange(40)
    cols = v.columns(ep, names, -99.0)
    assert cols.shape == (40, len(v.names))
    assert np.allclose(cols[:, v.names.index("agent0.yaw")], yaw)
    a1 = cols[:, v.names.index("agent1.yaw")]
    assert a1[5] == -99.0 and np.allclose(np.delete(a1, 5), 0.0)
    assert np.array_equal(cols[:, v.names.index("agent0.x")], np.arange(40))
    assert np.array_equal(v.columns(cols, v.names, -99.0), cols)          # a view array passes through
    with pytest.raises(KeyError, match="agent0.sin"):
        v.columns(ep[:, :3], names[:3], -99.0)


def test_unknown_tag_and_missing_sources_are_named():
    bad = Schema((Var("agent0.x", "position", 0), Var("r", "reward")))
    with pytest.raises(ValueError, match="'r'.*reward"):
        discovery_view(bad, Schema((Var("agent0.ux", "action", 0),)))
    orphan = Schema((Var("agent0.x", "position", 0), Var("agent1.goal0.dy", "goal", 1)))
    with pytest.raises(ValueError, match="agent1.goal0.dy"):
        discovery_view(orphan, Schema((Var("agent0.ux", "action", 0),)))


def _view_mask(v, p):
    return LaggedMask(v.names, v.state_names, p, soft_mask(p, 0.005), p <= 0.005, 0.005, 1.0, 1e-12, 1)


def test_expanded_mask_gates_derived_inputs_by_evidence_and_outputs_by_definition():
    sim = make("give_way")
    v = discovery_view(sim.schema, sim.action_schema)
    assert v.tested == ("rel.dx", "rel.dy")
    rng = np.random.default_rng(0)
    p = rng.uniform(0.2, 1.0, (len(v.names), len(v.state_names)))
    ix = {n: k for k, n in enumerate(v.names)}
    ox = {n: k for k, n in enumerate(v.state_names)}
    p[ix["agent1.x"], ox["agent0.vx"]] = 1e-6        # agent1.x drives agent0.vx
    p[ix["agent0.ux"], ox["agent1.x"]] = 1e-5        # agent0.ux drives agent1.x
    m = _view_mask(v, p)
    evidence = np.full((2, len(v.state_names)), 0.5)
    evidence[1, ox["agent1.vy"]] = 1e-7               # rel.dy's own test finds agent1.vy
    derived = LaggedMask(v.tested, v.state_names, evidence, soft_mask(evidence, 0.005), evidence <= 0.005,
                         0.005, 1.0, 1e-12, 1)
    full = expand_mask(m, v, derived)
    assert full.inputs == sim.schema.names + sim.action_schema.names and full.outputs == sim.schema.names
    fi = {n: k for k, n in enumerate(full.inputs)}
    fo = {n: k for k, n in enumerate(full.outputs)}
    # a view entry is copied
    assert full.p_values[fi["agent1.x"], fo["agent0.vx"]] == 1e-6
    # a derived input takes its own evidence, not its sources' p = 1e-6
    assert full.p_values[fi["rel.dx"], fo["agent0.vx"]] == 0.5 and not full.binary[fi["rel.dx"]].any()
    assert full.p_values[fi["rel.dy"], fo["agent1.vy"]] == 1e-7
    assert full.gate[fi["rel.dx"]] < 0.01 < 0.99 < full.gate[fi["rel.dy"]]
    # the old rule (inherit): rel.dx = |x0 - x1| is open where agent0.x or agent1.x is a parent
    old = expand_mask(m, v, inherit=True)
    assert old.p_values[fi["rel.dx"], fo["agent0.vx"]] == 1e-6
    # derived output rel.dx has the parents of agent0.x and agent1.x
    assert full.p_values[fi["agent0.ux"], fo["rel.dx"]] == 1e-5
    assert full.p_values[fi["agent0.vx"], fo["rel.dx"]] == min(p[ix["agent0.vx"], ox["agent0.x"]],
                                                               p[ix["agent0.vx"], ox["agent1.x"]])
    assert np.allclose(full.soft, soft_mask(full.p_values, 0.005))
    assert full.gate.shape == (len(full.inputs),)
    with pytest.raises(ValueError, match="rel.dx"):
        expand_mask(m, v)


def test_static_variables_are_closed():
    sim = make("two_door")
    v = discovery_view(sim.schema, sim.action_schema)
    p = np.full((len(v.names), len(v.state_names)), 1e-9)
    m = _view_mask(v, p)
    assert v.tested == ()
    full = expand_mask(m, v)
    k = full.inputs.index("door_red.x")
    assert (full.p_values[k] == 1).all() and (full.p_values[:, full.outputs.index("door_blue.y")] == 1).all()
    assert full.binary.sum() == (len(full.inputs) - 4) * (len(full.outputs) - 4)   # all but the 4 door positions
    # cos/sin are derived from the heading angle: they carry its row and column
    yaw, cos = v.names.index("agent0.yaw"), full.inputs.index("agent0.cos")
    p[yaw] = 0.5
    p[:, v.state_names.index("agent0.yaw")] = 0.25
    full = expand_mask(LaggedMask(v.names, v.state_names, p, soft_mask(p, 0.005), p <= 0.005, 0.005, 1.0, 1e-12, 1), v)
    assert (full.p_values[cos, [full.outputs.index(o) for o in v.state_names if o in full.outputs]] == 0.5).all()
    assert full.p_values[cos, full.outputs.index("agent0.sin")] == 0.25
    assert (full.p_values[full.inputs.index("agent1.turn"), [full.outputs.index("agent0.cos"),
                                                             full.outputs.index("agent0.sin")]] == 0.25).all()


def test_discretized_two_door_view_is_minigrid_like():
    from icwm_mj.discovery.view import discretize

    sim = make("two_door")
    v = discovery_view(sim.schema, sim.action_schema)
    rng = np.random.default_rng(1)
    ep = rng.uniform(-1, 1, (50, len(v.names)))
    ep[:, v.names.index("agent0.x")] = np.linspace(0.0, 3.9, 50)
    ep[:, v.names.index("door_red.state")] = rng.integers(0, 2, 50)
    ep[7, v.names.index("agent1.vx")] = -99.0
    (d,) = discretize([ep], v, cell=0.3, threshold_actions=("interact",))
    assert d[:, v.names.index("agent0.x")].max() == 13 and d[0, v.names.index("agent0.x")] == 0  # 13 x 0.3 m
    assert set(np.unique(d[:, v.names.index("agent0.yaw")])) <= set(range(8))      # 8 directions
    assert set(np.unique(d[:, v.names.index("agent0.interact")])) == {0, 1}
    assert set(np.unique(d[:, v.names.index("agent0.turn")])) == {0, 1, 2}
    vx = d[:, v.names.index("agent1.vx")]
    assert vx[7] == -99.0 and set(np.unique(np.delete(vx, 7))) == {0, 1, 2}
    assert np.array_equal(d[:, v.names.index("door_red.state")], ep[:, v.names.index("door_red.state")])
