"""PC-stable for i.i.d. samples (the FOCUS baseline's graph), equal to tigramite's
``PCMCI.run_pcalg_non_timeseries_data``: the time-series PC with tau_max = 0."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .ci_tests import CITest
from .pcmci import lagged_pc

__all__ = ["pc_stable"]


def pc_stable(data: np.ndarray | Sequence[np.ndarray], *, alpha: float = 0.1,
              ci_test: str | type[CITest] = "parcorr", max_cond_dim: int | None = None,
              missing_flag: float | None = None, var_names: Sequence[str] | None = None,
              contemp_collider_rule: str = "majority", conflict_resolution: bool = True,
              progress: bool = True) -> dict:
    """PC-stable skeleton, majority collider rule and Meek rules on i.i.d. rows.

    Parameters
    ----------
    data : samples (T, N), or a sequence of (T_e, N) blocks that are pooled.
    alpha : significance level of every CI test (dependent iff p <= alpha).
    ci_test : 'parcorr', 'robust_parcorr', 'gsquared' or a :class:`CITest` subclass.
    max_cond_dim : largest conditioning set (default N).

    Returns
    -------
    tigramite's dict: ``graph`` (N, N, 1) of '-->', '<--', 'o-o', 'x-x', ''; ``p_matrix`` and
    ``val_matrix`` (N, N, 1), symmetric; ``sepsets`` {(i, j): [k, ...]};
    ``ambiguous_triples`` [(i, k, j)]; plus ``var_names``, ``n_samples``, ``n_tests``.
    """
    res = lagged_pc(data, tau_min=0, tau_max=0, pc_alpha=alpha, ci_test=ci_test,
                    max_conds_dim=max_cond_dim, max_combinations=None,
                    missing_flag=missing_flag, var_names=var_names,
                    contemp_collider_rule=contemp_collider_rule,
                    conflict_resolution=conflict_resolution, progress=progress)
    res["sepsets"] = {(key[0][0], key[1]): [c[0] for c in conds]
                      for key, conds in res["sepsets"].items()}
    res["ambiguous_triples"] = [(t[0][0], t[1], t[2]) for t in res["ambiguous_triples"]]
    res["alpha"] = res.pop("pc_alpha")
    return res
