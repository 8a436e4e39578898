import numpy as np

from icwm_mj.envs.ground_truth import CausalGraph, ground_truth_graph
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
