"""Slices of a sweep: a paper grid too long for one sitting runs in parts.

Each ``experiments.run --agents 3 --obs full`` (``--regime``, ``--replicate``...) writes its outputs
to ``OUT/ENV/PROFILE/slices/NAME/`` with a ``slice.json`` saying which (agents, obs, regime) blocks
of the grid it holds (and which of their replicates, for a block cut by ``--replicate``), at which
commit, when and how long it ran; ``experiments.assemble`` reads them back (:func:`read_slices`) to
build the whole-grid report.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

SLICE_FILE = "slice.json"
FILTERS = ("agents", "obs", "regime", "replicate")


class AssembleError(ValueError):
    """A folder that is not a slice, or slices that do not belong together (names the field)."""


def slice_name(filters: dict[str, list | None]) -> str | None:
    """``agents=3,obs=full`` from the CLI filters (None where nothing is restricted)."""
    parts = [f"{k}={'+'.join(map(str, v))}" for k, v in filters.items() if v]
    return ",".join(parts) or None


def slice_overrides(agents: list | None, obs: list | None, regime: list | None,
                    replicate: list | None = None) -> dict[str, list]:
    """The profile overrides of the CLI's slice filters (``--agents / --obs / --regime / --replicate``)."""
    return {k: v for k, v in (("agents", agents), ("obs", obs), ("use_regimes", regime),
                              ("use_replicates", replicate)) if v}


def slice_dir(root: Path, env: str, profile: str, agents: list | None, obs: list | None,
              regime: list | None, replicate: list | None = None) -> Path:
    """Where a run's outputs (and its analyses') go: ``OUT/ENV/PROFILE``, or
    ``OUT/ENV/PROFILE/slices/NAME`` for a slice, which keeps them apart from the other slices'."""
    name = slice_name({"agents": agents, "obs": obs, "regime": regime,
                       "replicate": sorted(replicate) if replicate else None})
    return Path(root) / env / profile / ("slices/" + name if name else "")


def _blocks(p) -> list[list]:
    return [[a, o, g.name] for a in p.agents for o in p.obs for g in p.regimes]


def write_slice_record(out_dir: Path, *, plan, store, runs: list[dict], command: str, whole) -> Path:
    """``out_dir/slice.json``: the slice's (agents, obs, regime) blocks and their replicates, those of
    the ``whole`` profile it is cut from, its cells done, wall time, the commit that wrote it and
    those its invocations ran at."""
    from icwm_mj.io import atomic_write_text
    from icwm_mj.sweep.report import _git_commit, stage_times

    p = plan.profile
    times = stage_times(plan, store)
    rec = {"env": p.env, "profile": p.name, "slice": out_dir.name,
           "blocks": _blocks(p), "replicates": list(p.replicate_ids), "grid": _blocks(whole),
           "grid_replicates": whole.replicates, "models": list(p.models),
           "cells": sum(t["cells"] for t in times.values()), "done": sum(t["done"] for t in times.values()),
           "core_minutes": round(sum(t["seconds"] for t in times.values()) / 60, 1),
           "wall_minutes": round(sum(x.get("wall_seconds", 0.0) for x in runs) / 60, 1),
           "commit": _git_commit(), "run_commits": [x.get("commit") or "unrecorded" for x in runs],
           "written_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "command": command}
    return atomic_write_text(out_dir / SLICE_FILE, json.dumps(rec, indent=1))


def held_replicates(rec: dict[str, Any]) -> frozenset[int] | None:
    """The replicates of its blocks a slice holds; None: all of the grid's (a slice.json written
    before ``--replicate`` existed, or one that holds them all)."""
    reps, grid = rec.get("replicates"), rec.get("grid_replicates")
    if reps is None or (grid is not None and set(reps) == set(range(grid))):
        return None
    return frozenset(reps)


def _reps(reps: frozenset[int] | None) -> str:
    return "all replicates" if reps is None else "replicate" + ("s " if len(reps) > 1 else " ") + \
        ", ".join(map(str, sorted(reps)))


def read_slices(folders: list[Path], env: str) -> list[tuple[Path, dict[str, Any]]]:
    """Each folder's ``slice.json``, checked: one env and profile, no replicate of a grid block held
    twice."""
    out, seen = [], {}
    for d in map(Path, folders):
        f = d / SLICE_FILE
        if not f.is_file() or not (d / "results.parquet").is_file():
            raise AssembleError(f"--slices: {d} is not a slice folder (needs {SLICE_FILE} and results.parquet)")
        rec = json.loads(f.read_text())
        if rec["env"] != env:
            raise AssembleError(f"--slices: {d} is env {rec['env']!r}, not {env!r}")
        for k in ("profile", "grid"):
            if out and rec[k] != out[0][1][k]:
                raise AssembleError(f"--slices: {d} has {k} {rec[k]!r}, {out[0][0]} has {out[0][1][k]!r}")
        reps = held_replicates(rec)
        for b in map(tuple, rec["blocks"]):
            for other, other_reps in seen.get(b, []):
                if reps is None or other_reps is None or reps & other_reps:
                    both = _reps(reps if other_reps is None else other_reps if reps is None else reps & other_reps)
                    raise AssembleError(f"--slices: block agents={b[0]} obs={b[1]} regime={b[2]} ({both}) is in "
                                        f"both {other} and {d}")
            seen.setdefault(b, []).append((d, reps))
        out.append((d, rec))
    if not out:
        raise AssembleError("--slices: no slice folders given")
    return out


def coverage(slices: list[tuple[Path, dict[str, Any]]]) -> tuple[list[tuple], list[tuple]]:
    """``(held, missing)``: ``(block, replicates)`` pairs of the grid the slices hold and do not
    (``replicates`` None: all of the block's); a block cut by ``--replicate`` may be in both."""
    grid = [tuple(b) for b in slices[0][1]["grid"]]
    n_reps = next((rec["grid_replicates"] for _, rec in slices if "grid_replicates" in rec), None)
    held: list[tuple] = []
    have: dict[tuple, set[int] | None] = {}
    for _, rec in slices:
        reps = held_replicates(rec)
        for b in map(tuple, rec["blocks"]):
            held.append((b, reps))
            have[b] = None if reps is None or have.get(b, set()) is None else have.get(b, set()) | reps
    missing = []
    for b in grid:
        if b not in have:
            missing.append((b, None))
        elif have[b] is not None and n_reps is not None and len(have[b]) < n_reps:
            missing.append((b, frozenset(range(n_reps)) - have[b]))
    return held, missing


def describe_block(block: tuple, reps: frozenset[int] | None) -> str:
    """``3 agents/full/normal``, with ``(replicates 1, 2)`` when only some of its replicates are meant."""
    a, o, g = block
    return f"{a} agents/{o}/{g}" + ("" if reps is None else f" ({_reps(reps)})")
