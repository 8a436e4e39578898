"""discover_dataset / graph_scores / sigma_study on real collected data."""

import json

import numpy as np
import pytest

from icwm_mj.collect.datasets import CollectSpec, collect
from icwm_mj.discovery.study import Discovery, discover_dataset, graph_scores, sigma_study, spearman_table
from icwm_mj.discovery.truth import ground_truth_graph
from icwm_mj.experts import load_expert
from icwm_mj.settings import SETTINGS, DiscoverySettings, settings_for


@pytest.fixture(scope="module")
def give_way_99():
    spec = CollectSpec("give_way", "train", "full", None, 0.99, transitions=30_030, seed=0)
    return collect(spec, load_expert("give_way"), progress=False)


def test_settings_are_the_papers_table():
    for env, s in SETTINGS.items():
        d = s.discovery
        assert (d.tau_min, d.tau_max, d.pc_alpha, d.alpha_level) == (1, 1, 0.1, 0.005), env
        assert (d.max_conds_py, d.max_conds_px, d.missing_flag) == (3, None if env == "two_door" else 0, -99.0), env
        assert d.own_past == (env != "two_door"), env   # our PC1 extension, chosen by measurement
        assert (d.ci_test, d.noise) == ("parcorr", 0.01), env  # determinism handled by measurement
    paper = DiscoverySettings()                              # the class default is the paper's table
    assert (paper.ci_test, paper.noise, paper.own_past, paper.max_conds_px) == ("robust_parcorr", 0.0, False, 0)
    with pytest.raises(ValueError, match="gsquared needs discretize"):
        DiscoverySettings(ci_test="gsquared")
    with pytest.raises(KeyError, match="known"):
        settings_for("nope")


def test_discovery_on_give_way_recovers_the_physics(give_way_99):
    d = discover_dataset(give_way_99, "pcmciplus")
    assert isinstance(d, Discovery) and d.seconds > 0
    assert d.view_names == tuple(d.result["var_names"])
    assert d.mask.inputs == give_way_99.schema.names + give_way_99.action_schema.names
    assert d.mask.outputs == give_way_99.schema.names and d.mask.soft.shape == (14, 10)
    assert d.result["graph"].shape == (12, 12, 2) and (d.result["graph"][:, :, 0] == "").all()  # tau_min 1
    s = graph_scores(d, ground_truth_graph("give_way"))
    assert s["true_edges"] >= 16
    assert s["auroc"] >= 0.9 and s["shd"] <= 0.3 * s["true_edges"], s
    for i in (0, 1):   # every agent's own integrator chain is found
        assert {f"agent{i}.x", f"agent{i}.vx"} <= set(d.view_mask.parents(f"agent{i}.x"))
        assert f"agent{i}.ux" in d.view_mask.parents(f"agent{i}.vx")
    pc = discover_dataset(give_way_99, "pc")
    assert pc.algorithm == "pc" and pc.mask.soft.shape == (14, 10)
    with pytest.raises(ValueError, match="algorithm"):
        discover_dataset(give_way_99, "lingam")


def test_derived_inputs_are_gated_by_their_own_test(give_way_99):
    """rel.dx/dy = |x0 - x1|, |y0 - y1| drive nothing in the simulator: at σ = 0.99 their own test
    closes both (for PC and PCMCI+ alike); at σ = 0.5 the expert's reaction to the separation
    leaks into the velocities and the same test keeps them open (measured: p ~ 1e-40)."""
    for alg in ("pcmciplus", "pc"):
        d = discover_dataset(give_way_99, alg)
        assert d.derived_mask.inputs == ("rel.dx", "rel.dy") and d.derived_mask.outputs == d.view_mask.outputs
        gate = dict(zip(d.mask.inputs, d.mask.gate))
        assert gate["rel.dx"] < 0.5 and gate["rel.dy"] < 0.5, (alg, d.derived_mask.p_values.min(axis=1))
        assert min(gate[n] for n in d.mask.inputs if not n.startswith("rel.")) > 0.5   # everything else open
    half = collect(CollectSpec("give_way", "train", "full", None, 0.5, transitions=30_030, seed=0),
                   load_expert("give_way"), progress=False)
    d = discover_dataset(half, "pcmciplus")
    assert d.derived_mask.p_values.min() < 1e-6
    assert dict(zip(d.mask.inputs, d.mask.gate))["rel.dx"] > 0.5


def test_perfect_mask_scores_zero_error(give_way_99):
    d = discover_dataset(give_way_99, "pcmciplus")
    truth = ground_truth_graph("give_way")
    t = truth.sub("typical", d.view_mask.inputs, d.view_mask.outputs)
    p = np.where(t, 0.0, 1.0)
    from icwm_mj.discovery.study import _mask
    perfect = Discovery(d.result, d.view_names, _mask(d.view_mask.inputs, d.view_mask.outputs, p, d.settings),
                        d.mask, 0.0, "pcmciplus", d.settings, d.view)
    s = graph_scores(perfect, truth)
    assert s["shd"] == 0 and s["frobenius_binary"] == 0 and s["auroc"] == 1.0 and s["spectral_binary"] == 0
    assert graph_scores(perfect, truth, env="give_way", obs="full", n_agents=2)["shd"] == 0
    # a navigation truth has give_way's variable names (agent0.x ... agent1.vy): the setting refuses it
    nav = ground_truth_graph("navigation", n_agents=2, n_states=64, n_worlds=32)
    with pytest.raises(ValueError, match="env: the mask's is 'give_way', the truth's 'navigation'"):
        graph_scores(perfect, nav, env="give_way", obs="full", n_agents=2)


def test_terminal_frame_makes_door_states_vary():
    spec = CollectSpec("two_door", "train", "full", None, 0.0, transitions=3_000, seed=0)
    ds = collect(spec, load_expert("two_door", kind="scripted"), progress=False)
    assert ds.terminated.any()
    eps, names = ds.pcmci_episodes(terminal=True)
    blue = names.index("door_blue.state")
    # blue opens only in the step that ends an episode: without the terminal frame it is constant
    assert np.concatenate([e[:-1, blue] for e in eps]).max() == 0 and max(e[-1, blue] for e in eps) == 1
    assert all((e[-1, len(ds.schema):] == -99).all() for e in eps)
    d = discover_dataset(ds, "pcmciplus")
    assert "door_blue.state" not in d.result["dropped"]


def test_sigma_study_resumes_and_ranks(tmp_path):
    kw = dict(out=tmp_path / "runs", data_root=tmp_path / "data", obs_modes=("full",), sigmas=(0.25, 0.99),
              seeds=(0, 1), progress=False)
    rows = sigma_study("give_way", "smoke", **kw)
    assert len(rows) == 2 * 2 * 2 and {r["algorithm"] for r in rows} == {"pc", "pcmciplus"}
    assert all(r["transitions"] == 2000 and 0 <= r["auroc"] <= 1 for r in rows)
    files = sorted((tmp_path / "runs" / "runs").glob("*.json"))
    assert len(files) == 8
    first = json.loads(files[0].read_text())
    first["shd"] = 123.0   # a finished run is read back, not recomputed
    files[0].write_text(json.dumps(first))
    again = sigma_study("give_way", "smoke", **kw)
    assert 123.0 in [r["shd"] for r in again]
    first["truth_version"] -= 1   # ... unless it was made against another ground truth (or settings)
    files[0].write_text(json.dumps(first))
    third = sigma_study("give_way", "smoke", **kw)
    assert 123.0 not in [r["shd"] for r in third] and json.loads(files[0].read_text())["shd"] != 123.0
    sp = spearman_table(rows)
    assert {(r["obs"], r["algorithm"]) for r in sp} == {("full", "pc"), ("full", "pcmciplus")}
    assert all(np.isnan(r["rho"]) or -1 <= r["rho"] <= 1 for r in sp)


def test_spearman_sign():
    rows = [{"env": "e", "obs": "full", "algorithm": "pc", "sigma": s, "shd": 10 - 10 * s + k, "auroc": s}
            for s in (0.01, 0.5, 0.99) for k in (0, 0.1)]
    sp = {r["metric"]: r for r in spearman_table(rows, metrics=("shd", "auroc"))}
    assert sp["shd"]["rho"] < -0.8 and sp["shd"]["p"] < 0.05 and sp["auroc"]["rho"] > 0.8


def test_observation_noise_is_seeded_and_leaves_doors_actions_and_missing_alone():
    from icwm_mj.discovery.study import observation_noise
    from icwm_mj.discovery.view import discovery_view
    from icwm_mj.envs.registry import make

    sim = make("two_door")
    v = discovery_view(sim.schema, sim.action_schema)
    rng = np.random.default_rng(0)
    eps = [rng.uniform(-1, 1, (200, len(v.names))) for _ in range(3)]
    eps[0][5, v.names.index("agent1.x")] = -99.0
    a = observation_noise(eps, v, 0.01, seed=7, missing=-99.0)
    b = observation_noise(eps, v, 0.01, seed=7, missing=-99.0)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))                      # seeded
    assert a[0][5, v.names.index("agent1.x")] == -99.0
    for name in ("door_red.state", "agent0.forward", "agent1.interact"):       # exact
        k = v.names.index(name)
        assert all(np.array_equal(x[:, k], e[:, k]) for x, e in zip(a, eps))
    k = v.names.index("agent0.yaw")
    d = np.concatenate([x[:, k] - e[:, k] for x, e in zip(a, eps)])
    assert 0.003 < d.std() < 0.0075          # 1% of the column's sd (uniform on [-1, 1]: 0.577)
    assert not np.array_equal(eps[0], a[0]) and eps[0][5, v.names.index("agent1.x")] == -99.0  # input untouched
    with pytest.raises(ValueError, match="noise"):
        DiscoverySettings(noise=-0.1)


@pytest.fixture(scope="module")
def two_door_99():
    spec = CollectSpec("two_door", "train", "full", None, 0.99, transitions=20_000, seed=11, batch=64)
    return collect(spec, load_expert("two_door"), progress=False)


def _open(mask, name):
    return [o for o, b in zip(mask.outputs, mask.binary[mask.inputs.index(name)]) if b]


def test_physical_view_finds_thrust_and_opens_yaw_to_velocity(two_door_99):
    import dataclasses

    s = settings_for("two_door").discovery
    assert s.thrust is True                               # the physical view is the default
    phys = discover_dataset(two_door_99, "pcmciplus")
    raw = discover_dataset(two_door_99, "pcmciplus", dataclasses.replace(s, thrust=False))
    # PCMCI+ sees the world-frame force: fx -> vx and fy -> vy for both agents, not fx -> vy
    for i in (0, 1):
        assert f"agent{i}.vx" in _open(phys.run_mask, f"agent{i}.fx")
        assert f"agent{i}.vy" in _open(phys.run_mask, f"agent{i}.fy")
        assert f"agent{i}.vy" not in _open(phys.run_mask, f"agent{i}.fx")
    # folded by definition: yaw -> vx, vy and forward -> vx, vy; on the raw view yaw drives only itself
    assert set(_open(phys.view_mask, "agent0.yaw")) >= {"agent0.vx", "agent0.vy", "agent0.yaw"}
    assert set(_open(phys.view_mask, "agent0.forward")) >= {"agent0.vx", "agent0.vy"}
    assert _open(raw.view_mask, "agent0.yaw") == _open(raw.run_mask, "agent0.yaw") == ["agent0.yaw"]
    assert phys.view_mask.inputs == raw.view_mask.inputs == raw.run_mask.inputs      # scored on the raw view
    # the model mask's rows come from forward and the heading's cos / sin; no model input is a thrust column
    m = phys.mask
    assert m.inputs == two_door_99.schema.names + two_door_99.action_schema.names
    assert {"agent0.vx", "agent0.vy"} <= set(_open(m, "agent0.cos"))
    assert "agent0.vx" not in _open(raw.mask, "agent0.cos")
    # the blue door never opens in these 20,000 near-random transitions: untestable as input and output
    assert phys.untestable == raw.untestable == (("input", "door_blue.state"), ("output", "door_blue.state"))


class _Truth:
    """A two-variable truth with the interface mask_scores reads (typical / fractions / possible)."""
    meta = {}
    counts_free = None

    def __init__(self, inputs, outputs, typical):
        self.inputs, self.outputs, self.t = inputs, outputs, np.asarray(typical, float)

    def sub(self, matrix, inputs, outputs):
        return self.t.astype(bool) if matrix in ("typical", "possible") else self.t


def test_untestable_entries_leave_the_definite_scores():
    from icwm_mj.discovery.mask import LaggedMask, soft_mask
    from icwm_mj.discovery.study import mask_scores

    ins, outs = ("a", "door", "u"), ("a", "door")
    truth = _Truth(ins, outs, [[1, 0], [0, 1], [1, 0]])           # door -> door persists
    p = np.array([[1e-9, 1.0], [1.0, 1.0], [1e-9, 1.0]])          # found all but door -> door
    m = LaggedMask(ins, outs, p, soft_mask(p, 0.005), p <= 0.005, 0.005, 1.0, 1e-12, 1)
    every = mask_scores(m, truth)
    blind = mask_scores(m, truth, untestable=[("input", "door")])
    assert every["shd_definite"] == 1 and every["untestable_entries"] == 0
    assert blind["shd_definite"] == 0 and blind["untestable_entries"] == 2 and blind["untestable_edges"] == 1
    assert blind["auroc_definite"] == 1.0 and blind["shd"] == every["shd"] == 1      # typical scores unchanged
    assert mask_scores(m, truth, untestable=[("output", "door")])["untestable_entries"] == 3
    with pytest.raises(ValueError, match="role"):
        mask_scores(m, truth, untestable=[("row", "door")])


def test_mechanisms_under_the_resolution_leave_the_acting_scores():
    """An input that acts on an output in every state, but never by the resolution (two_door's
    turn -> yaw), is neither a required edge nor an absent one: found, it is no error in the
    acting scores; an input that acts in only 2 of 10 states, never by the resolution, still is
    (as one that never acts). The definite scores keep both."""
    from icwm_mj.discovery.mask import LaggedMask, soft_mask
    from icwm_mj.discovery.study import mask_scores
    from icwm_mj.discovery.truth import CausalGraph

    ins, outs = ("a", "u", "v"), ("a", "b")
    counts = np.array([[10, 0], [0, 0], [0, 0]])
    # u -> b acts in every state, under the resolution; v -> b in 2 of 10 (a rare contact, stays absent)
    acting = np.array([[10, 0], [0, 10], [0, 2]])
    valid = np.full((3, 2), 10)
    weak = CausalGraph(ins, outs, counts, valid, 10, {}, counts_any=acting)
    old = CausalGraph(ins, outs, counts, valid, 10, {})           # measured before version 6
    assert weak.sub_resolution.tolist() == [[False, False], [False, True], [False, False]]
    assert not old.sub_resolution.any()
    p = np.array([[1e-9, 1.0], [1.0, 1e-9], [1.0, 1e-9]])          # a -> a, u -> b and v -> b found
    m = LaggedMask(ins, outs, p, soft_mask(p, 0.005), p <= 0.005, 0.005, 1.0, 1e-12, 1)
    new, before = mask_scores(m, weak), mask_scores(m, old)
    assert new["shd_acting"] == 1 and new["subresolution_entries"] == 1        # only v -> b, which (mostly) never acts
    assert new["shd_definite"] == before["shd_definite"] == 2                   # definite as before
    assert new["auroc_definite"] == before["auroc_definite"] == 0.8
    assert new["auroc_acting"] == 0.875                                         # v -> b ties a -> a
    assert "shd_acting" not in before                                           # no counts_any: not scored
    assert new["shd"] == before["shd"] == 2 and new["auroc"] == before["auroc"]  # typical scores unchanged
    blind = mask_scores(m, weak, untestable=[("input", "v")])
    assert blind["shd_acting"] == 0 and blind["subresolution_entries"] == 1
