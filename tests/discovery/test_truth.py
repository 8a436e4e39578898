import numpy as np

from icwm_mj.discovery.truth import CausalGraph, ground_truth_graph
from icwm_mj.viz.graphs import save_adjacency


def _free_agents(sim, rng):
    """Agents far apart, away from walls, at moderate speeds: no contacts, no lidar hits."""
    sim.reset()
    for i in range(sim.n_agents):
        sim.place(i, position=[-0.6 + 1.2 * i + rng.uniform(-0.05, 0.05), rng.uniform(-0.3, 0.3)],
                  velocity=rng.uniform(-0.2, 0.2, 2))


def _near_agents(sim, rng):
    sim.reset()
    sim.place(0, position=[0.0, 0.0], velocity=[0.0, 0.0])
    sim.place(1, position=[rng.uniform(0.22, 0.3), rng.uniform(-0.05, 0.05)], velocity=[0.0, 0.0])


def test_free_agent_graph_has_the_expected_sparsity(tmp_path):
    g = ground_truth_graph("navigation", n_worlds=16, rounds=2, sampler=_free_agents)
    # the radial clip |u| <= 1 couples an agent's two action components (where |u| > 1)
    assert {"agent0.vx", "agent0.ux"} <= set(g.parents("agent0.vx")) <= {"agent0.vx", "agent0.ux", "agent0.uy"}
    assert {"agent0.x", "agent0.vx", "agent0.ux"} <= set(g.parents("agent0.x")) \
        <= {"agent0.x", "agent0.vx", "agent0.ux", "agent0.uy"}
    assert {"agent1.vy", "agent1.uy"} <= set(g.parents("agent1.vy")) <= {"agent1.vy", "agent1.ux", "agent1.uy"}
    # offsets to goal 1 share goal 1's position: intervening on either offset moves goal 1
    assert {"agent0.x", "agent0.vx", "agent0.ux", "agent0.goal1.dx", "agent1.goal1.dx"} \
        <= set(g.parents("agent0.goal1.dx")) \
        <= {"agent0.x", "agent0.vx", "agent0.ux", "agent0.uy", "agent0.goal1.dx", "agent1.goal1.dx"}
    assert g.children("agent0.lidar03") == []                  # derived: no effect of its own
    assert g.adjacency[:, [g.outputs.index(f"agent0.lidar{k:02d}") for k in range(12)]].sum() == 0  # nothing in range
    path = g.save(tmp_path / "g.json")
    again = CausalGraph.load(path)
    assert np.array_equal(again.adjacency, g.adjacency) and again.inputs == g.inputs
    png = save_adjacency(tmp_path / "g.png", g.adjacency, g.inputs, g.outputs)
    assert png.stat().st_size > 1000


def test_lidar_depends_on_positions_when_a_peer_is_in_range():
    g = ground_truth_graph("navigation", n_worlds=16, rounds=1, sampler=_near_agents)
    parents = set(g.parents("agent0.lidar00"))   # ray along +x hits agent 1
    assert {"agent0.x", "agent1.x"} <= parents
    assert "agent0.goal0.dx" not in parents


def test_partial_observation_hides_peer_goals_from_the_graph():
    g = ground_truth_graph("navigation", obs="partial", n_worlds=8, rounds=1)
    assert g.parents("agent0.goal1.dx") == [] and g.children("agent1.goal0.dy") == []
    assert "agent0.goal0.dx" in g.parents("agent0.goal0.dx")


def test_give_way_actions_only_move_their_own_agent():
    g = ground_truth_graph("give_way", n_worlds=16, rounds=2, warmup=5)
    assert set(g.children("agent0.ux")) <= {"agent0.x", "agent0.y", "agent0.vx", "agent0.vy", "rel.dx", "rel.dy"}
    assert "agent0.vx" in g.children("agent0.ux")
    assert g.children("rel.dx") == []


# ---------------------------------------------------------------- the defined, stable truth
import pytest  # noqa: E402


@pytest.mark.parametrize("env", [pytest.param("navigation", marks=pytest.mark.slow), "give_way",
                                 pytest.param("two_door", marks=pytest.mark.slow)])
def test_typical_graph_is_the_same_for_two_seeds(env):
    a = ground_truth_graph(env, seed=0, cache=False)
    b = ground_truth_graph(env, seed=1, cache=False)
    assert a.n_samples >= 4096
    assert np.array_equal(a.typical, b.typical), [
        (a.inputs[i], a.outputs[j], a.fractions[i, j], b.fractions[i, j])
        for i, j in zip(*np.nonzero(a.typical != b.typical))]
    assert ((a.fractions >= 0) & (a.fractions <= 1)).all()
    assert (a.typical <= a.possible).all() and np.array_equal(a.adjacency, a.typical)
    # every agent's own integrator chain is typical
    for i in range(a.meta["n_agents"]):
        assert {f"agent{i}.x", f"agent{i}.vx"} <= set(a.parents(f"agent{i}.x"))
        assert f"agent{i}.vx" in a.parents(f"agent{i}.vx")


def test_heading_angle_is_measured_on_the_angle():
    from icwm_mj.envs.two_door import DRAG, DT
    g = ground_truth_graph("two_door", n_states=512, seed=0, cache=False)
    assert g.outputs[-2:] == ("agent0.yaw", "agent1.yaw")
    assert g.inputs[:len(g.outputs)] == g.outputs and g.inputs[-1] == "agent1.interact"
    i_w, i_a, o_a = g.inputs.index("agent0.vyaw"), g.inputs.index("agent0.yaw"), g.outputs.index("agent0.yaw")
    # yaw' = yaw + DT (1 - DRAG) vyaw + ...: a yaw-rate shift of delta turns the heading by 0.075 delta
    delta = g.meta["delta"]
    assert np.isclose(g.meta["mean_response"][i_w][o_a], DT * (1 - DRAG) * delta, rtol=1e-6)
    assert np.isclose(g.meta["mean_response"][i_a][o_a], delta, rtol=1e-6)   # rotating the joint
    # the angle's edges are the same for both agents (the old per-component OR gave turn -> yaw
    # 0.09 for agent 0 and 0.82 for agent 1)
    for i in (0, 1):
        assert {f"agent{i}.yaw", f"agent{i}.vyaw"} <= set(g.parents(f"agent{i}.yaw"))
        assert not {f"agent{i}.x", f"agent{i}.forward", f"agent{i}.interact", f"agent{i}.turn"} & set(
            g.parents(f"agent{i}.yaw", which="possible"))
        assert f"agent{i}.turn" in g.parents(f"agent{i}.vyaw")
    assert "agent1.yaw" not in g.parents("agent0.yaw", which="possible")
    # turn acts on the heading within the step (substeps), in every state, but by about 0.3-0.4 sd
    # of its one-step change: under two_door's tolerance of 0.5 sd, over the general 0.1
    fine = ground_truth_graph("two_door", n_states=512, seed=0, cache=False, resolution=0.1)
    assert fine.fractions[fine.inputs.index("agent0.turn"), o_a] == 1.0
    # ... so the truth keeps it apart from an input that never acts: acting (above atol) in every
    # state, by the resolution in none (sub_resolution), while interact never moves the heading at all
    for i in (0, 1):
        t, o = g.inputs.index(f"agent{i}.turn"), g.outputs.index(f"agent{i}.yaw")
        assert g.counts[t, o] == 0 and g.counts_any[t, o] == g.valid[t, o] == g.n_samples
        assert g.sub_resolution[t, o]
        k = g.inputs.index(f"agent{i}.interact")
        assert g.counts_any[k, o] == 0 and not g.sub_resolution[k, o]
    assert not (g.sub_resolution & g.possible).any()
    assert (g.counts_any >= g.counts).all()


def test_fractions_roundtrip_and_restriction(tmp_path):
    g = ground_truth_graph("give_way", n_states=256, seed=3, cache=False)
    again = CausalGraph.load(g.save(tmp_path / "g.json"))
    assert np.array_equal(again.fractions, g.fractions) and np.array_equal(again.possible, g.possible)
    assert np.array_equal(again.counts_any, g.counts_any) and np.array_equal(again.sub_resolution, g.sub_resolution)
    assert g.sub("sub_resolution", ["agent0.vx"], ["agent0.x"]).shape == (1, 1)
    sub = g.sub("typical", ["agent0.vx", "agent0.ux"], ["agent0.x", "agent0.vx"])
    assert sub.shape == (2, 2) and sub[0, 1] and sub[1, 1]
    with pytest.raises(KeyError, match="nope"):
        g.sub("typical", ["nope"], None)


def test_interact_is_switched_across_its_threshold():
    g = ground_truth_graph("two_door", n_states=512, seed=0, cache=False)
    # facing a door within reach in some sampled states: interact toggles it
    assert "door_red.state" in g.children("agent0.interact", which="possible")
    assert 0 < g.fractions[g.inputs.index("agent0.interact"), g.outputs.index("door_red.state")] < 0.5
    # a door flip persists to the next step; door positions are layout constants
    assert "door_red.state" in g.parents("door_red.state")
    assert g.parents("door_red.x", which="possible") == []


def test_ground_truth_cache_is_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("ICWM_CACHE", str(tmp_path))
    g = ground_truth_graph("give_way", n_states=256, seed=5)
    files = list((tmp_path / "ground_truth").glob("*.json"))
    assert len(files) == 1
    again = ground_truth_graph("give_way", n_states=256, seed=5)
    assert np.array_equal(again.counts, g.counts) and again.meta["seed"] == 5


def test_truth_is_stratified_by_regime(tmp_path):
    """Free-moving agents never touch anything: every edge is a free-motion edge. Agents set side by side
    at rest and overlapping touch in every sampled state: the contact couples one agent's position to the
    other's velocity, an edge typical only in the constrained regime."""
    free = ground_truth_graph("navigation", n_worlds=16, rounds=2, sampler=_free_agents)
    assert free.meta["free_share"] == 1.0
    assert np.array_equal(free.free_typical, free.typical) and not free.contact_only.any()
    def touching(sim, rng):
        sim.reset()
        sim.place(0, position=[0.0, 0.0], velocity=[0.0, 0.0])
        sim.place(1, position=[0.19, rng.uniform(-0.02, 0.02)], velocity=[0.0, 0.0])   # radii 0.1: overlapping

    near = ground_truth_graph("navigation", n_worlds=16, rounds=2, sampler=touching)
    assert near.meta["free_share"] == 0.0 and not near.free_typical.any()
    assert near.contact_only[near.inputs.index("agent0.x"), near.outputs.index("agent1.vx")]
    again = CausalGraph.load(near.save(tmp_path / "g.json"))
    assert np.array_equal(again.counts_free, near.counts_free) and np.array_equal(again.contact_only,
                                                                                  near.contact_only)
    assert (near.contact_only <= near.possible).all()
