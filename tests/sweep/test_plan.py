"""The plan's keys: the ground truth keys on its expert and feeds the score cells only."""

import json

from icwm_mj.sweep import CellStore, build_plan, execute_cell, load_profile
from icwm_mj.sweep.cells import Cell
from icwm_mj.sweep.stages import STAGES

PINNED = {("give_way", 2, "full"): "mappo/give_way-full@d02e82b587b0"}
DOWNSTREAM = ("dataset", "baseline", "discovery", "model", "evaluate")


def _keys(plan, stage):
    return sorted(c.key for c in plan.select(stage))


def _plan(tiny_profile_file, experts=PINNED, **overrides):
    return build_plan(load_profile("give_way", "tiny", path=tiny_profile_file, overrides=overrides),
                      experts=dict(experts))


def test_truth_keys_on_the_expert(tiny_profile_file):
    a = _plan(tiny_profile_file)
    b = _plan(tiny_profile_file, experts={("give_way", 2, "full"): "scripted/give_way"})
    (ta,), (tb,) = a.select("truth"), b.select("truth")
    assert ta.config["expert_id"] == "mappo/give_way-full@d02e82b587b0"
    assert tb.config["expert_id"] == "scripted/give_way" and ta.key != tb.key
    # the datasets use the same pinned expert as the truth
    assert {c.config["expert_id"] for c in a.select("dataset")} == {ta.config["expert_id"]}


def test_discovery_and_models_do_not_depend_on_the_truth(tiny_profile_file):
    a = _plan(tiny_profile_file)
    b = _plan(tiny_profile_file, truth_states=128, truth_worlds=64)      # another ground truth
    assert _keys(a, "truth") != _keys(b, "truth")
    for stage in DOWNSTREAM:
        assert _keys(a, stage) == _keys(b, stage), stage
    assert set(_keys(a, "score")).isdisjoint(_keys(b, "score"))           # only the scores re-key
    truth = a.select("truth")[0].key
    for c in a.cells:
        assert (truth in c.inputs.values()) == (c.stage == "score"), c.stage
    for s in a.select("score"):                                           # one score cell per discovery cell
        assert a[s.inputs["discovery"]].stage == "discovery" and s.tags == a[s.inputs["discovery"]].tags
    assert len(a.select("score")) == len(a.select("discovery"))


def test_truth_cell_samples_with_its_pinned_expert(tmp_path, monkeypatch):
    monkeypatch.setenv("ICWM_CACHE", str(tmp_path / "cache"))
    config = {"env": "give_way", "obs": "full", "n_agents": 2, "n_worlds": 16, "n_states": 16, "seed": 0}
    scripted = Cell("truth", {**config, "expert_id": "scripted/give_way"})
    res = execute_cell(scripted, tmp_path, STAGES["truth"])
    assert res["status"] == "done", res.get("error")
    truth = json.loads((CellStore(tmp_path).path(scripted) / "truth.json").read_text())
    assert truth["meta"]["expert"] == "scripted/give_way"                 # not the default (MAPPO) expert
    stale = Cell("truth", {**config, "expert_id": "mappo/give_way-full@000000000000"})
    res = execute_cell(stale, tmp_path, STAGES["truth"])
    assert res["status"] == "failed" and "planned with" in res["error"]



def test_physical_view_keys_only_two_door_discovery_cells_apart(tiny_profile_file):
    from icwm_mj.sweep.plan import discovery_key

    assert discovery_key("two_door", {}) == {"view": "physical"}       # fx, fy change its masks
    assert discovery_key("two_door", {"thrust": False}) == {}          # the raw view: the old key
    # the own-past rule, on by a profile here, is in the key however it is turned on (an env
    # default that turned it on would not be among the profile's overrides)
    assert discovery_key("two_door", {"px_own_past_when_determined": 1e-3}) == \
        {"view": "physical", "px_own_past_when_determined": 1e-3}
    assert discovery_key("give_way", {}) == discovery_key("navigation", {}) == {}   # no heading, rule off
    assert all("view" not in c.config for c in _plan(tiny_profile_file).select("discovery"))


def test_targeted_datasets_are_priced_at_their_own_rate():
    """give_way's `active` preset: a targeted-ζ training set has its own rate key and default rate
    (surrogate refits and scoring), so the dry run does not price it as a uniform one."""
    from icwm_mj.collect.mixture import TARGETED
    from icwm_mj.sweep.plan import DEFAULT_RATES, TARGETED_DATASET_RATES, estimate, rate_key

    assert set(TARGETED_DATASET_RATES) == set(TARGETED)          # every targeted kind has a rate

    plan = build_plan(load_profile("give_way", "active"), experts=dict(PINNED))
    train = [c for c in plan.select("dataset") if c.tags.get("kind") == "train"]
    by_zeta = {c.config["spec"].get("intervention", "uniform"): c for c in train}
    assert {"uniform", "held", "ou", "disagreement", "cloud"} <= set(by_zeta)
    keys = {z: rate_key(c) for z, c in by_zeta.items()}
    assert keys["uniform"] == keys["held"] == keys["ou"] == "dataset:give_way:train"
    assert keys["cloud"] == "dataset:give_way:train:cloud" and keys["disagreement"].endswith(":disagreement")
    n = by_zeta["cloud"].config["_units"]
    assert estimate(by_zeta["cloud"], {}) == TARGETED_DATASET_RATES["cloud"] * n
    assert estimate(by_zeta["uniform"], {}) == DEFAULT_RATES["dataset"]["give_way"] * n
    assert estimate(by_zeta["cloud"], {"dataset:give_way:train:cloud": 0.5}) == 0.5 * n     # a measured rate wins


def test_a_block_is_priced_at_its_own_agents_rate_before_the_pooled_one(tmp_path):
    """Navigation's paper grid: a 2-agent / partial model cell takes the rate measured on its own
    block, else on 2 agents under the other observation, else the rate pooled over every block
    (what the 3- and 4-agent slices alone measure), and write_rates keeps all three levels."""
    from icwm_mj.sweep.plan import estimate, is_measured, measured_rates, rate_keys, write_rates

    plan = build_plan(load_profile("navigation", "paper"), experts={})
    by_block = {(c.tags["agents"], c.tags["obs"]): c for c in plan.select("model") if c.tags["model"] == "awm"}
    two_partial, two_full, three_full = by_block[(2, "partial")], by_block[(2, "full")], by_block[(3, "full")]
    assert rate_keys(two_partial) == ("model:awm@navigation/2/partial", "model:awm@navigation/2", "model:awm")
    n = two_partial.config["_units"]
    pooled = {"model:awm": 1e-5}
    assert estimate(two_partial, pooled) == 1e-5 * n and is_measured(two_partial, pooled)
    assert not is_measured(two_partial, {"model:icwm": 1e-5})
    agents = {**pooled, "model:awm@navigation/2": 4e-6}
    assert estimate(two_partial, agents) == 4e-6 * n
    own = {**agents, "model:awm@navigation/2/partial": 3e-6}
    assert estimate(two_partial, own) == 3e-6 * n

    # measured on 2/full (100 s) and 3/full (300 s) cells: 2/partial takes 2/full's rate, not the mean
    store = CellStore(tmp_path)
    for cell, seconds in ((two_full, 100.0), (three_full, 300.0)):
        store.path(cell).mkdir(parents=True)
        (store.path(cell) / "config.json").write_text(json.dumps(
            {"stage": cell.stage, "config": cell.config, "inputs": {}, "tags": cell.tags}))
        (store.path(cell) / "done.json").write_text(json.dumps({"seconds": seconds}))
    rates = measured_rates([tmp_path])
    u2, u3 = two_full.config["_units"], three_full.config["_units"]
    assert rates["model:awm@navigation/2"] == 100.0 / u2
    assert rates["model:awm"] == 400.0 / (u2 + u3)
    assert estimate(two_partial, rates) == 100.0 / u2 * n
    assert "model:awm@navigation/2/partial" not in rates
    written = json.loads(write_rates(plan, store, tmp_path).read_text())["rates"]
    assert {"model:awm", "model:awm@navigation/2", "model:awm@navigation/2/full",
            "model:awm@navigation/3", "model:awm@navigation/3/full"} == set(written)
    assert written["model:awm@navigation/2/full"]["seconds"] == 100.0


def test_replicate_slices_hold_the_whole_plans_cells_under_the_same_keys(tiny_profile_file):
    """``--replicate 1`` plans exactly replicate 1's cells of the whole grid, keyed as there, plus the
    block's shared truth and evaluation sets; the two replicate slices cover the whole plan."""
    whole = _plan(tiny_profile_file, replicates=2)
    parts = [_plan(tiny_profile_file, replicates=2, use_replicates=[r]) for r in (0, 1)]
    shared = {c.key for c in whole.cells if "replicate" not in c.tags}       # truth, evaluation sets
    assert len(shared) == 3
    for r, part in zip((0, 1), parts):
        own = {c.key for c in part.cells} - shared
        assert own == {c.key for c in whole.cells if c.tags.get("replicate") == r}
        assert {c.tags.get("replicate") for c in part.cells} == {None, r}
    assert {c.key for p in parts for c in p.cells} == {c.key for c in whole.cells}
    assert len(whole.select("model")) == 2 * len(parts[1].select("model")) == 8
