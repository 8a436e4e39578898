"""icwm_mj.sweep: the experiment grid as data, content-addressed cells, executors, the results table.

    from icwm_mj.sweep import load_profile, build_plan, run_plan, CellStore
    profile = load_profile("give_way", "smoke")          # experiments/profiles/give_way.toml
    plan = build_plan(profile)                           # every cell, in dependency order
    summary = run_plan(plan, "runs", executor="local", workers=2)   # resumable

The command is ``python -m experiments.run`` (see its docstring); analyses get a
:class:`SweepContext` (:mod:`icwm_mj.sweep.context`).
"""

from icwm_mj.sweep.cells import Cell, CellStore, execute_cell
from icwm_mj.sweep.context import SweepContext
from icwm_mj.sweep.executors import EXECUTORS, RunSummary, run_plan
from icwm_mj.sweep.plan import Plan, build_plan, describe, estimate, measured_rates
from icwm_mj.sweep.profile import ProfileError, Regime, SweepProfile, load_profile
from icwm_mj.sweep.results import COLUMNS, Results, build_rows, write_results

__all__ = ["Cell", "CellStore", "execute_cell", "SweepContext", "EXECUTORS", "RunSummary", "run_plan", "Plan",
           "build_plan", "describe", "estimate", "measured_rates", "ProfileError", "Regime", "SweepProfile",
           "load_profile", "COLUMNS", "Results", "build_rows", "write_results"]
