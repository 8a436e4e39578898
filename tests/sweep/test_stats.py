"""The claims' statistics: dataset units, the paired test, the stratified Spearman."""

import numpy as np

from icwm_mj.sweep.results import Results, _row, to_table
from icwm_mj.sweep.stats import dataset_units, paired_wilcoxon, stratified_spearman


def _results(rows):
    return Results.from_table(to_table([_row(**r) for r in rows]))


def _model_rows(dataset, model, sigma, values, ratio, graph_error=0.3, replicate=0):
    """One row per member (K = len(values)) of delta_variance and persistence_ratio, plus the ensemble row."""
    base = dict(row_kind="model", env="give_way", obs="full", agents=2, regime="normal", replicate=replicate,
                sigma=sigma, model=model, eval_set="adversarial", dataset=dataset, graph_error=graph_error)
    out = []
    for k, v in enumerate(values):
        out.append({**base, "member": k, "seed": k, "metric": "delta_variance", "value": v})
        out.append({**base, "member": k, "seed": k, "metric": "persistence_ratio", "value": ratio, "linear": 2.0})
    out.append({**base, "member": -1, "seed": -1, "metric": "delta_variance", "value": 99.0})   # never a unit
    return out


def test_members_of_one_dataset_are_one_unit():
    r = _results(_model_rows("d0", "awm", 0.5, [1.0, 2.0, 3.0], 0.5) + _model_rows("d1", "awm", 0.5, [4.0], 0.7))
    units = {u["dataset"]: u for u in dataset_units(r, eval_set="adversarial")}
    assert set(units) == {"d0", "d1"}
    assert units["d0"]["value"] == 2.0 and units["d0"]["members"] == 3 and units["d0"]["ratio"] == 0.5
    assert units["d1"]["value"] == 4.0 and units["d1"]["linear_ratio"] == 2.0
    assert dataset_units(r, eval_set="random") == []


def test_paired_wilcoxon_counts_pairs_and_flags_identical_models():
    a = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    t = paired_wilcoxon(a * 0.5, a)
    assert t.n == 6 and np.isclose(t.ratio, 0.5) and t.p < 0.05 and not t.identical
    same = paired_wilcoxon(a, a)
    assert same.identical and np.isnan(same.p) and same.ratio == 1.0
    few = paired_wilcoxon(a[:4] * 0.5, a[:4])
    assert few.n == 4 and np.isnan(few.p)             # < 5 pairs: no p-value, never a verdict


def test_stratified_spearman_ignores_between_group_differences():
    rng = np.random.default_rng(0)
    x = np.tile(np.arange(5.0), 4)
    g = np.repeat(np.arange(4), 5)
    y = -x + 10.0 * g + rng.normal(0, 0.1, x.size)   # falls within every group, rises between groups
    s = stratified_spearman(x, y, list(g), n_permutations=500)
    assert s.rho < -0.9 and s.p < 0.01 and s.n == 20 and s.groups == 4
    flat = stratified_spearman(x, (x - 2.0) ** 2 + g, list(g), n_permutations=500)   # U-shaped: ρ = 0 in each
    assert abs(flat.rho) < 1e-12 and flat.p > 0.5
