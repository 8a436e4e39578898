"""The report's claim tests on small hand-made tables: each states its unit and n, reads no trend
among models that lose to persistence, and can come out either way."""

import numpy as np

from icwm_mj.sweep.report import claim_c3, claim_c4, claim_c5
from icwm_mj.sweep.results import Results, _row, to_table

SIGMAS = (0.01, 0.25, 0.5, 0.75, 0.99)


def _table(error, ratio, models=("awm", "icwm"), replicates=5, graph=lambda s, r: 0.5 - 0.3 * s, linear=1.5,
           agent_counts=(2,)):
    """Model rows over agents x σ x replicates x models (K = 1): ``error(σ, rep, model)``, ``ratio(σ, model)``."""
    rows = []
    for agents, rep in ((a, r) for a in agent_counts for r in range(replicates)):
        for s in SIGMAS:
            ds = f"d{agents}-{rep}-{s}"
            for alg in ("pcmciplus", "pc"):
                for metric in ("normalized_spectral", "normalized_spectral_definite", "normalized_spectral_possible"):
                    rows.append(_row(row_kind="discovery", obs="full", agents=agents, regime="normal", replicate=rep,
                                     sigma=s, mask=alg, metric=metric, value=graph(s, rep), dataset=ds))
            for m in models:
                base = dict(row_kind="model", obs="full", agents=agents, regime="normal", replicate=rep, sigma=s,
                            model=m, eval_set="adversarial", dataset=ds, member=0, seed=0, graph_error=graph(s, rep))
                rows.append(_row(**base, metric="delta_variance", value=error(s, rep, m)))
                rows.append(_row(**base, metric="persistence_ratio", value=ratio(s, m), linear=linear))
    return Results.from_table(to_table(rows))


def test_c4_reads_a_trend_only_among_models_that_beat_persistence():
    falling = lambda s, rep, m: (1.0 - 0.9 * s) * (0.5 if m == "icwm" else 1.0) * (1 + 0.01 * rep)  # noqa: E731
    good = claim_c4(_table(falling, lambda s, m: 0.5, replicates=6), ["awm", "icwm"])
    assert good["parts"] == {"a": "agree", "b": "agree"}, good["text"]
    assert "n = 60 datasets × models in 2 groups" in good["text"] and "| icwm | 0.5 | 0.0312 | 6 |" in good["text"]
    # five datasets cannot make a two-sided signed-rank test significant (smallest p = 1/16): no verdict
    five = claim_c4(_table(falling, lambda s, m: 0.5, replicates=5), ["awm", "icwm"])
    assert five["parts"]["b"] == "inconclusive" and "| icwm | 0.5 | 0.0625 | 5 |" in five["text"]
    # the same errors, but every model loses to s' = s: nothing is read
    lost = claim_c4(_table(falling, lambda s, m: 3.0), ["awm", "icwm"])
    assert lost["parts"] == {"a": "out of reach", "b": "out of reach"} and lost["verdict"] == "out of reach"
    # below persistence but above the linear fit of the same data (0.5 vs 0.2): not read either
    linear = claim_c4(_table(falling, lambda s, m: 0.5, replicates=6, linear=0.2), ["awm", "icwm"])
    assert linear["parts"] == {"a": "out of reach", "b": "out of reach"}, linear["text"]
    assert "2 of 2 groups are out of reach" in lost["text"]
    # two agent counts: one row per (agents, model), each labelled, and the groups counted per count
    two = claim_c4(_table(falling, lambda s, m: 3.0, agent_counts=(2, 3)), ["awm", "icwm"])
    assert "| obs | regime | agents | model |" in two["text"] and "4 of 4 groups are out of reach" in two["text"]
    assert "| full | normal | 3 | icwm |" in two["text"] and "(obs, regime, agents, model) group" in two["text"]
    assert "| obs | regime | model |" in lost["text"]
    rising = claim_c4(_table(lambda s, rep, m: 1.0 + s + 0.01 * rep, lambda s, m: 0.5), ["awm", "icwm"])
    assert rising["parts"]["a"] == "disagree"


def test_c3_per_algorithm_and_c5_within_sigma_over_replicates():
    c3 = claim_c3(_table(lambda s, rep, m: 1.0, lambda s, m: 0.5))
    assert c3["per_algorithm"] == {"pc": "agree", "pcmciplus": "agree"} and c3["tests"]["pc/typical"]["n"] == 25
    flat = claim_c3(_table(lambda s, rep, m: 1.0, lambda s, m: 0.5, graph=lambda s, r: 0.3 + 0.01 * ((r * 7) % 5)))
    assert flat["verdict"] == "inconclusive"
    # error follows the graph error within each σ cell (across replicates): the association survives σ
    c5 = claim_c5(_table(lambda s, rep, m: 1.0 + rep, lambda s, m: 0.5, graph=lambda s, r: 0.5 - 0.3 * s + 0.01 * r))
    assert c5["verdict"] == "disagree", c5["text"]
    assert "| all |" in c5["text"] and "50 / 10" in c5["text"]       # 50 units in 10 (σ, model) cells
    out = claim_c5(_table(lambda s, rep, m: 1.0 + rep, lambda s, m: 2.0))
    assert out["verdict"] == "out of reach"
    assert np.isfinite(c3["tests"]["pcmciplus/definite"]["rho"])


def test_numbers_have_one_format_per_table_column():
    from icwm_mj.sweep.report import fmt, uniform_tables

    # significant digits, positional from 1e-4: 9.99e-4 no longer prints beside "0.001" for 1.28e-3
    assert [fmt(x) for x in (9.99e-4, 1.28e-3, 38000.0, 0.5, -0.9612)] == ["0.000999", "0.00128", "38000", "0.5",
                                                                           "-0.961"]
    assert fmt(None) == fmt(float("nan")) == "–" and fmt(5e-5) == "5.00e-05"
    md = "text 0.5\n| a | p | n |\n|---|---|---|\n| x | 0.031 | 6 |\n| y | 5.00e-05 | 7 |\n| z | **0.2** | 8 |"
    out = uniform_tables(md).splitlines()
    assert out[0] == "text 0.5" and out[1:3] == md.splitlines()[1:3]
    assert [r.split("|")[2].strip() for r in out[3:]] == ["3.10e-02", "5.00e-05", "**2.00e-01**"]
    assert [r.split("|")[3].strip() for r in out[3:]] == ["6", "7", "8"]     # integers and text untouched
