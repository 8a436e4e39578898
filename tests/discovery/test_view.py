"""The discovery view: which variables discovery sees and how masks extend to derived ones."""

import numpy as np
import pytest

from icwm_mj.discovery.mask import LaggedMask, soft_mask
from icwm_mj.discovery.view import discovery_view, expand_mask, fold_thrust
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
    v = discovery_view(sim.schema, sim.action_schema, thrust=False)     # the raw view
    assert "door_red.state" in v.state_names and "agent1.vyaw" in v.state_names
    assert set(v.static) == {"door_red.x", "door_red.y", "door_blue.x", "door_blue.y"}
    # the heading enters as its angle; cos/sin are derived from it
    assert v.state_names[:6] == ("agent0.x", "agent0.y", "agent0.yaw", "agent0.vx", "agent0.vy", "agent0.vyaw")
    assert v.angles == {"agent0.yaw": ("agent0.cos", "agent0.sin"), "agent1.yaw": ("agent1.cos", "agent1.sin")}
    assert v.derived["agent1.sin"] == ("agent1.yaw",) and v.tags["agent0.yaw"] == "heading"
    assert len(v.names) == 14 + 6
    comp = discovery_view(sim.schema, sim.action_schema, heading="components", thrust=False)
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
    v = discovery_view(sim.schema, sim.action_schema, thrust=False)    # the raw view: yaw's row is its own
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


def test_physical_view_adds_world_frame_thrust_of_headed_agents_only():
    sim = make("two_door")
    v = discovery_view(sim.schema, sim.action_schema)                   # default: the physical view
    raw = discovery_view(sim.schema, sim.action_schema, thrust=False)
    assert v.thrust == {"agent0.fx": ("agent0.forward", "agent0.yaw"), "agent0.fy": ("agent0.forward", "agent0.yaw"),
                        "agent1.fx": ("agent1.forward", "agent1.yaw"), "agent1.fy": ("agent1.forward", "agent1.yaw")}
    assert len(v.names) == 14 + 6 + 4 and v.names[-4:] == ("agent0.fx", "agent0.fy", "agent1.fx", "agent1.fy")
    # the raw view is unchanged: the same states, actions and model inputs, no thrust columns
    assert raw.thrust == {} and raw.names == v.raw_names == raw.raw_names and len(raw.names) == 14 + 6
    assert v.inputs == raw.inputs == sim.schema.names + sim.action_schema.names   # models never see fx / fy
    assert v.tags["agent1.fy"] == "action" and v.sources("agent0.fx") == ("agent0.forward", "agent0.yaw")
    comp = discovery_view(sim.schema, sim.action_schema, heading="components")
    assert comp.thrust["agent0.fy"] == ("agent0.forward", "agent0.sin")
    nav = make("navigation", n_agents=2)                                  # no heading: nothing added
    assert discovery_view(nav.schema, nav.action_schema).thrust == {}


def test_thrust_columns_are_forward_times_heading():
    sim = make("two_door")
    v = discovery_view(sim.schema, sim.action_schema)
    names = sim.schema.names + sim.action_schema.names
    rng = np.random.default_rng(3)
    yaw, fwd = rng.uniform(-3, 3, 30), rng.uniform(-1, 1, 30)
    ep = np.zeros((30, len(names)))
    ep[:, names.index("agent0.cos")], ep[:, names.index("agent0.sin")] = np.cos(yaw), np.sin(yaw)
    ep[:, names.index("agent1.cos")] = 1.0
    ep[:, names.index("agent0.forward")] = fwd
    ep[:, names.index("agent1.forward")] = 0.5
    ep[-1, len(sim.schema):] = -99.0                      # the terminal frame: actions missing
    cols = v.columns(ep, names, -99.0)
    fx, fy = cols[:, v.names.index("agent0.fx")], cols[:, v.names.index("agent0.fy")]
    assert np.allclose(fx[:-1], fwd[:-1] * np.cos(yaw[:-1])) and np.allclose(fy[:-1], fwd[:-1] * np.sin(yaw[:-1]))
    assert fx[-1] == fy[-1] == -99.0
    assert np.allclose(cols[:-1, v.names.index("agent1.fx")], 0.5)
    assert np.allclose(cols[:-1, v.names.index("agent1.fy")], 0)
    # recomputed from the view's own (e.g. noisy) heading
    noisy = cols.copy()
    noisy[:, v.names.index("agent0.yaw")] += 0.1
    v.with_thrust(noisy, -99.0)
    assert np.allclose(noisy[:-1, v.names.index("agent0.fx")], fwd[:-1] * np.cos(yaw[:-1] + 0.1))


def test_thrust_rows_fold_back_into_forward_and_yaw_by_definition():
    sim = make("two_door")
    v = discovery_view(sim.schema, sim.action_schema)
    ix = {n: k for k, n in enumerate(v.names)}
    ox = {n: k for k, n in enumerate(v.state_names)}
    p = np.ones((len(v.names), len(v.state_names)))
    p[ix["agent0.fx"], ox["agent0.vx"]] = 1e-6            # what PCMCI+ finds: fx -> vx, fy -> vy
    p[ix["agent0.fy"], ox["agent0.vy"]] = 1e-5
    p[ix["agent0.forward"], ox["agent0.vx"]] = 0.3        # forward alone: explained by fx, fy
    p[ix["agent0.vyaw"], ox["agent0.yaw"]] = 1e-8
    folded = fold_thrust(_view_mask(v, p), v)
    assert folded.inputs == v.raw_names and folded.outputs == v.state_names
    fi = {n: k for k, n in enumerate(folded.inputs)}
    for src in ("agent0.forward", "agent0.yaw"):          # both sources of fx / fy get their rows
        assert folded.p_values[fi[src], ox["agent0.vx"]] == 1e-6 and folded.p_values[fi[src], ox["agent0.vy"]] == 1e-5
    assert folded.binary.sum() == 5                      # forward, yaw -> vx, vy, and vyaw -> yaw
    assert not folded.binary[fi["agent1.forward"]].any() and not folded.binary[fi["agent0.turn"]].any()
    # the model mask: forward and the heading's cos / sin (from yaw) open vx, vy; the models never see fx
    full = expand_mask(_view_mask(v, p), v)
    assert full.inputs == sim.schema.names + sim.action_schema.names and "agent0.fx" not in full.inputs
    mi, mo = {n: k for k, n in enumerate(full.inputs)}, {n: k for k, n in enumerate(full.outputs)}
    for src in ("agent0.forward", "agent0.cos", "agent0.sin"):
        assert full.p_values[mi[src], mo["agent0.vx"]] == 1e-6 and full.binary[mi[src], mo["agent0.vy"]]
    assert np.array_equal(expand_mask(folded, v).p_values, full.p_values)   # folded first or by expand_mask
    raw = discovery_view(sim.schema, sim.action_schema, thrust=False)
    rm = _view_mask(raw, p[[ix[n] for n in raw.names]])
    assert fold_thrust(rm, raw) is rm                     # the raw view has nothing to fold
    assert not expand_mask(rm, raw).binary[mi["agent0.cos"], mo["agent0.vx"]]
