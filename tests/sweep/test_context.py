"""SweepContext on a finished tiny sweep: accessors and cached analysis cells."""

import numpy as np
import pytest

from icwm_mj.evaluation.metrics import mse
from icwm_mj.sweep import CellStore, SweepContext, build_plan, load_profile, run_plan, stages
from icwm_mj.sweep.results import build_rows, to_table


@pytest.fixture(scope="module")
def ctx(tiny_profile_file, tmp_path_factory):
    root = tmp_path_factory.mktemp("ctx")
    profile = load_profile("give_way", "tiny", path=tiny_profile_file)
    plan = build_plan(profile)
    summary = run_plan(plan, root, executor="serial", workers=1, progress=False)
    assert not summary.failed
    return SweepContext("give_way", profile, root, root / "give_way" / "tiny", plan, CellStore(root))


def test_accessors(ctx):
    models = ctx.cells("model", model="icwm")
    assert [m.tags["sigma"] for m in models] == [0.5, 0.99]
    m = models[0]
    model = ctx.model(m)
    adv = ctx.eval_set("full", "adversarial").transitions()
    assert model.predict_members(adv.states, adv.actions).shape[0] == ctx.profile.seeds
    mask = ctx.mask(m)
    assert mask.soft.shape == (len(adv.state_names) + len(adv.action_names), len(adv.state_names))
    assert ctx.truth("full").outputs == adv.state_names
    assert ctx.train_dataset("full", 0.5).manifest["sigma"] == 0.5
    fit, val = ctx.split(m)
    assert fit.n + val.n == ctx.dataset(m).n_transitions
    disc = ctx.cells("discovery", sigma=0.99)[0]
    scores = ctx.graph_scores(disc)
    assert "normalized_spectral" in scores and ctx.graph_scores(ctx.score_cell(disc)) == scores
    truth_cell = ctx.cells("truth", obs="full")[0]
    assert ctx.truth("full").meta["expert"] == truth_cell.config["expert_id"] == ctx.dataset(disc).manifest["expert_id"]
    with pytest.raises(KeyError, match="no mask"):
        ctx.mask(ctx.cells("model", model="awm")[0])


def test_score_cells_match_scoring_the_discovery_directly(ctx):
    """Splitting scoring out of discovery keeps the numbers: discover again and score in one go."""
    from icwm_mj.discovery.study import discover_dataset, graph_scores

    for disc in ctx.cells("discovery"):
        direct = discover_dataset(ctx.dataset(disc), algorithm=disc.config["algorithm"],
                                  settings=stages.discovery_settings("give_way", disc.config["settings"]))
        want = graph_scores(direct, ctx.truth(disc.tags["obs"]))
        got = ctx.graph_scores(disc)
        assert set(got) == set(want)
        for k, v in want.items():
            assert got[k] == pytest.approx(float(v), nan_ok=True), k


def test_analysis_cell_is_cached_and_lands_in_the_table(ctx):
    calls = []
    m = ctx.cells("model", model="awm", sigma=0.5)[0]

    def work(folder, config, inputs):
        calls.append(1)
        model, adv = ctx.model(m), ctx.eval_set("full", "adversarial").transitions()
        err = mse(model.predict(adv.states, adv.actions), adv.next_states)
        np.save(folder / "err.npy", np.array([err]))
        return [{"metric": "adv_mse_again", "value": err, "sigma": 0.5, "model": "awm", "note": config["what"]}]

    rows = ctx.run_cell("check", {"what": "mean", "version": 1}, {"model": m.key}, work)
    again = ctx.run_cell("check", {"what": "mean", "version": 1}, {"model": m.key}, work)
    assert rows == again and len(calls) == 1                     # the second call is served from the cell
    table_rows = build_rows(ctx.plan, ctx.store) + ctx.rows
    t = to_table(table_rows).to_pylist()
    mine = [r for r in t if r["row_kind"] == "analysis:check"]
    assert len(mine) == 2 and mine[0]["analysis"] == "check" and '"note": "mean"' in mine[0]["extra"]
    ens = [r for r in t if r["row_kind"] == "model" and r["model"] == "awm" and r["sigma"] == 0.5
           and r["member"] == -1 and r["eval_set"] == "adversarial" and r["metric"] == "mse"]
    assert ens[0]["value"] == pytest.approx(mine[0]["value"], rel=1e-5)   # same model and set (float32)

    def broken(folder, config, inputs):
        raise ValueError("no such variable 'agent9.x'")

    with pytest.raises(RuntimeError, match="agent9"):
        ctx.run_cell("broken", {}, {"model": m.key}, broken)
