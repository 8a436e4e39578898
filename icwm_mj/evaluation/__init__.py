"""icwm_mj.evaluation: metrics of the paper (see :mod:`icwm_mj.evaluation.metrics`)."""

from icwm_mj.evaluation.metrics import (
    MetricInputError,
    MMDTest,
    RatioSummary,
    ZoneTest,
    benjamini_hochberg,
    bootstrap_ci,
    delta_variance,
    err_dyn,
    err_pos,
    interval_coverage,
    kde_density,
    kde_tv_distance,
    log_ratio_summary,
    median_heuristic_gamma,
    mmd2_unbiased,
    mmd_permutation_test,
    mse,
    normalized_error,
    policy_invariance_gap,
    rse,
    target_variance,
    zone_ratio_test,
)

__all__ = [
    "MMDTest", "MetricInputError", "RatioSummary", "ZoneTest", "benjamini_hochberg", "bootstrap_ci",
    "delta_variance", "err_dyn", "err_pos", "interval_coverage", "kde_density", "kde_tv_distance",
    "log_ratio_summary", "median_heuristic_gamma", "mmd2_unbiased", "mmd_permutation_test", "mse",
    "normalized_error", "policy_invariance_gap", "rse", "target_variance", "zone_ratio_test",
]
