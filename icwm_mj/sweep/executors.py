"""Run a :class:`Plan`'s cells: in this process, on a local process pool, or as Ray core tasks.

One scheduler for all three: a cell is submitted once every input cell is done; finished cells
(``done.json`` present and intact) are skipped, so re-running a killed sweep resumes it. A cell
that fails is recorded (``failed.json``) and the cells that need it are skipped; the sweep goes
on and :class:`RunSummary` lists both. With a time budget, a cell starts only while its estimate
ends within it, and the cells left are listed for the next run. Workers run one torch / BLAS thread each
(``OMP_NUM_THREADS=1``, ``torch.set_num_threads(1)``), which is also what makes results
bit-identical across executors.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from icwm_mj.sweep.cells import Cell, CellStore, execute_cell
from icwm_mj.sweep.plan import Plan, estimate
from icwm_mj.sweep.stages import STAGE_ORDER, STAGES

EXECUTORS = ("local", "ray", "serial")
# which ready cell goes first: evaluations and graph scores (cheap, they turn a model or a mask into
# results), then the cheap data / discovery / baseline cells of every regime, then the expensive
# models, each in plan order
PRIORITY = {"evaluate": 0, "score": 0, "dataset": 1, "truth": 1, "discovery": 1, "baseline": 1, "model": 2}


@dataclass
class RunSummary:
    """What a run did: per-status counts, seconds per stage, failures and skipped cells."""

    ran: list[dict[str, Any]] = field(default_factory=list)
    cached: int = 0
    failed: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    deferred: list[str] = field(default_factory=list)   # left for the next run by the time budget
    wall_seconds: float = 0.0

    def text(self) -> str:
        lines = [f"ran {len(self.ran)} cells ({len(self.failed)} failed), {self.cached} already done, "
                 f"{len(self.skipped)} skipped (an input failed); wall {self.wall_seconds:.0f} s"]
        if self.deferred:
            lines.append(f"time budget reached: {len(self.deferred)} cells left for the next run "
                         "(the same command resumes)")
        for f in self.failed:
            lines.append(f"  FAILED {f['stage']} {f['key']}: {f.get('error')}")
        return "\n".join(lines)


def _init_worker() -> None:
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)


def _run(cell: Cell, root: str) -> dict[str, Any]:
    return execute_cell(cell, root, STAGES[cell.stage])


def _ray_run(cell: Cell, root: str) -> dict[str, Any]:  # executed inside a Ray worker
    import ray

    _init_worker()
    return execute_cell(cell, root, STAGES[cell.stage], node=ray.get_runtime_context().get_node_id())


class _Serial:
    def __init__(self, root: str) -> None:
        self.root = root
        self.queue: list[tuple[Cell, Any]] = []

    def submit(self, cell: Cell) -> Any:
        h = object()
        self.queue.append((cell, h))
        return h

    def wait_any(self, handles: set) -> list[tuple[Any, dict]]:
        cell, h = self.queue.pop(0)
        return [(h, execute_cell(cell, self.root, STAGES[cell.stage]))]

    def close(self) -> None:
        pass


class _Pool:
    def __init__(self, root: str, workers: int) -> None:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        self.root = root
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                        initializer=_init_worker)

    def submit(self, cell: Cell) -> Any:
        return self.pool.submit(_run, cell, self.root)

    def wait_any(self, handles: set) -> list[tuple[Any, dict]]:
        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        out = []
        for f in done:
            try:
                out.append((f, f.result()))
            except Exception as err:  # noqa: BLE001 - a worker that died (e.g. out of memory)
                out.append((f, {"status": "failed", "error": f"worker died: {type(err).__name__}: {err}",
                                "seconds": 0.0}))
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Ray:
    def __init__(self, root: str, workers: int, address: str | None) -> None:
        try:
            import ray
        except ImportError as err:
            raise RuntimeError("executor 'ray' needs Ray: pip install -e '.[ray]'") from err
        self.ray = ray
        self.root = root
        self.started = not ray.is_initialized()
        if self.started:
            from icwm_mj.sweep.stages import DEVICE_ENV

            env = {"env_vars": {"OMP_NUM_THREADS": "1",              # and --device, to every node's workers
                                **({DEVICE_ENV: os.environ[DEVICE_ENV]} if os.environ.get(DEVICE_ENV) else {})}}
            if address:
                ray.init(address=address, runtime_env=env, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, runtime_env=env, log_to_driver=False)
        self.remote = ray.remote(num_cpus=1, max_retries=0)(_ray_run)

    def submit(self, cell: Cell) -> Any:
        return self.remote.remote(cell, self.root)

    def wait_any(self, handles: set) -> list[tuple[Any, dict]]:
        ready, _ = self.ray.wait(list(handles), num_returns=1)
        out = []
        for r in ready:
            try:
                out.append((r, self.ray.get(r)))
            except Exception as err:  # noqa: BLE001 - a task whose worker died
                out.append((r, {"status": "failed", "error": f"ray task died: {type(err).__name__}: {err}",
                                "seconds": 0.0}))
        return out

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


def run_plan(plan: Plan, root: str | os.PathLike, *, executor: str = "local", workers: int = 2,
             address: str | None = None, progress: bool = True, rates: dict[str, float] | None = None,
             stages: tuple[str, ...] | None = None, budget: float | None = None) -> RunSummary:
    """Run every unfinished cell of ``plan`` under ``root``; returns the :class:`RunSummary`.

    Args:
        executor: ``local`` (process pool; in-process when ``workers`` is 1), ``ray`` or ``serial``.
        workers: parallel cells (local pool size; Ray CPUs when it starts a local instance).
        address: Ray cluster address (``ray start --head`` prints it); None starts a local instance.
        rates: measured seconds per unit for the ETA (see :func:`icwm_mj.sweep.plan.measured_rates`).
        stages: run only cells of these stages (and nothing that needs others).
        budget: wall seconds this run may take: a cell starts only while its estimate (scaled by its
            stage's measured speed so far, as the ETA) says it ends within the budget; the cells left
            are listed in ``RunSummary.deferred`` and the next run resumes them.
    """
    if budget is not None and not budget > 0:
        raise ValueError(f"budget: must be > 0 seconds, got {budget}")
    if executor not in EXECUTORS:
        raise ValueError(f"executor: must be one of {EXECUTORS}, got {executor!r}")
    root = str(Path(root).resolve())
    store = CellStore(root)
    summary = RunSummary()
    t0 = time.time()
    done = set()
    todo: list[Cell] = []
    for c in plan.cells:
        if store.is_done(c):
            done.add(c.key)
        elif stages is None or c.stage in stages:
            todo.append(c)
    summary.cached = len(done)
    if not todo:
        summary.wall_seconds = time.time() - t0
        return summary
    if executor == "ray":
        backend: Any = _Ray(root, workers, address)
    elif executor == "serial" or workers <= 1:
        backend = _Serial(root)
    else:
        backend = _Pool(root, workers)
    rates = rates or {}
    est = {c.key: estimate(c, rates) for c in todo}
    total = Counter(c.stage for c in todo)
    finished: Counter = Counter()
    waiting = {c.key: c for c in todo}
    order = {c.key: i for i, c in enumerate(plan.cells)}          # plan order: depth first per dataset
    failed: set[str] = set()
    running: dict[Any, Cell] = {}
    spent_est: Counter = Counter()     # per stage: estimated and real seconds of the cells done so far
    spent_real: Counter = Counter()
    prior = {s: 3 * sum(est[c.key] for c in todo if c.stage == s) / max(1, total[s]) for s in total}
    shown: list[float] = []
    import sys

    bar = tqdm(total=len(todo), desc=f"sweep {plan.profile.env}/{plan.profile.name}", unit="cell",
               disable=not progress, dynamic_ncols=True,
               mininterval=0.5 if sys.stderr.isatty() else 60.0)     # a log file gets a line a minute

    def postfix() -> None:
        bar.set_postfix_str(" ".join(f"{s} {finished[s]}/{total[s]}" for s in STAGE_ORDER if total[s])
                            + f" | ETA≈{eta() / 60:.0f} min")

    def scales() -> dict[str, float]:
        """Per stage, real/estimated seconds of its cells done so far, shrunk toward 1 by three
        cells' worth (one fast cell does not swing it)."""
        return {s: (spent_real[s] + prior[s]) / (spent_est[s] + prior[s]) if prior[s] > 0 else 1.0 for s in total}

    def eta() -> float:
        """Seconds left: each stage's estimates scaled by :func:`scales`, smoothed across updates
        (an exponential average, weight 0.3 on the newest)."""
        scale = scales()
        left = sum(est[c.key] * scale[c.stage] for c in [*waiting.values(), *running.values()])
        left /= max(1, workers)
        shown.append(left if not shown else 0.7 * shown[-1] + 0.3 * left)
        return shown[-1]

    try:
        while waiting or running:
            # skip cells whose inputs failed; submit the ready ones
            for key, c in list(waiting.items()):
                if any(k in failed for k in c.inputs.values()):
                    failed.add(key)
                    summary.skipped.append(f"{c.stage} {key} ({c.label})")
                    del waiting[key]
                    bar.update(1)
                    finished[c.stage] += 1
            ready = [c for c in waiting.values() if all(k in done for k in c.inputs.values())]
            ready.sort(key=lambda c: (PRIORITY.get(c.stage, 1), order[c.key]))
            slots = 1 if isinstance(backend, _Serial) else max(1, workers)
            if budget is not None:   # only the cells estimated to end within the budget
                scale, now = scales(), time.time() - t0
                over = [c for c in ready if now + est[c.key] * scale[c.stage] > budget]
                ready = [c for c in ready if c not in over]
                if over and not ready and not running and not summary.ran:
                    ready = over[:1]   # a run's first cell always starts: every run makes progress
            for c in ready[:max(0, slots - len(running))]:
                running[backend.submit(c)] = c
                del waiting[c.key]
            postfix()
            if not running:
                if waiting and budget is not None and over:   # the budget is spent: leave the rest
                    summary.deferred = [f"{c.stage} {key} ({c.label})" for key, c in waiting.items()]
                    break
                if waiting:  # inputs neither done nor planned in this run (e.g. stages filter)
                    for key, c in waiting.items():
                        summary.skipped.append(f"{c.stage} {key} ({c.label}): inputs not available")
                    break
                continue
            for handle, res in backend.wait_any(set(running)):
                c = running.pop(handle)
                res = {"key": c.key, "stage": c.stage, "label": c.label, **res}
                finished[c.stage] += 1
                bar.update(1)
                if res["status"] in ("done", "cached"):
                    done.add(c.key)
                    if res["status"] == "done":
                        summary.ran.append(res)
                    if res["status"] == "done":
                        spent_est[c.stage] += est[c.key]
                        spent_real[c.stage] += res.get("seconds", 0.0)
                else:
                    failed.add(c.key)
                    summary.failed.append(res)
                    summary.ran.append(res)
    finally:
        bar.close()
        backend.close()
    summary.wall_seconds = time.time() - t0
    return summary
