"""Content-addressed cells: the unit of work, caching and resume of a sweep.

A :class:`Cell` is one stage applied to one config and its input cells (a dataset, a ground-truth
graph, a discovery result, a trained ensemble, an evaluation, ...). Its key is the SHA-256 of
``{stage, config, inputs}`` where ``inputs`` maps each role to the *key* of the input cell, so a
key names the whole chain of configs that produced it. Its folder is
``ROOT/cells/STAGE/KEY`` and holds:

* ``config.json`` — written first (stage, config, inputs, label);
* the stage's artifacts (each written atomically by the stage);
* ``log.txt`` — everything the stage printed;
* ``done.json`` — written last, atomically and sealed (:func:`icwm_mj.io.write_manifest`):
  outputs, the size and SHA-256 of every artifact, the SHA-256 of each input cell's ``done.json``,
  seconds, versions, and a random id of this run, so that a recomputation is a new record even
  when the clock cannot tell it from the first (a coarse clock and a run of milliseconds). A cell
  counts as finished only when its ``done.json`` is intact, every artifact still has its recorded
  hash, and every input is finished and unchanged since; anything else (an edit, a flipped byte,
  an input recomputed) makes it pending, so the next run recomputes it and everything downstream.
  (Cells of schema 1, written before the seal, are checked by their artifacts' hashes only.);
* ``failed.json`` — instead of ``done.json`` when the stage raised: error and traceback.

A run killed at any moment (``kill -9`` included) leaves cells without ``done.json``; the next run
clears such a folder and runs the cell again, so nothing that looks finished is incomplete.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import sys
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from icwm_mj.io import atomic_write_text, sha256_file, write_manifest

CELL_SCHEMA = 2
RESERVED = {"config.json", "done.json", "failed.json", "log.txt"}
LOCK = ".sweep.lock"


class StoreLocked(RuntimeError):
    """Another sweep holds the store's lock."""


def canonical(obj: Any) -> str:
    """The canonical JSON text hashed into keys (sorted keys, no whitespace, floats by repr)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class Cell:
    """One unit of work.

    Attributes:
        stage: a name in :data:`icwm_mj.sweep.stages.STAGES` (or ``analysis:NAME``).
        config: JSON-serializable config of the stage; keys starting with ``_`` are planner
            hints (``_units`` for time estimates) and not part of the key.
        inputs: role -> key of the input cell.
        label: readable description (not part of the key).
        tags: grid coordinates (env, obs, sigma, regime, model, ...) used to select and tabulate
            cells (not part of the key: they are implied by config and inputs).
        cost: the planner's estimate of the cell's seconds (filled in by the planner).
    """

    stage: str
    config: dict[str, Any]
    inputs: dict[str, str] = field(default_factory=dict)
    label: str = ""
    tags: dict[str, Any] = field(default_factory=dict)
    cost: float = 0.0

    @property
    def key(self) -> str:
        config = {k: v for k, v in self.config.items() if not k.startswith("_")}   # "_x": planner hints
        return hashlib.sha256(canonical({"stage": self.stage, "config": config,
                                         "inputs": self.inputs}).encode()).hexdigest()[:24]


class CellStore:
    """The folder of cells under ``root`` (``root/cells/STAGE/KEY``)."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        self._hashes: dict[tuple, str] = {}      # (path, size, mtime_ns, inode) -> sha256: hash each file once

    def path(self, cell: Cell | tuple[str, str]) -> Path:
        stage, key = (cell.stage, cell.key) if isinstance(cell, Cell) else cell
        return self.root / "cells" / stage.replace(":", "-") / key

    def _sha256(self, p: Path) -> str:
        st = p.stat()
        sig = (str(p), st.st_size, st.st_mtime_ns, st.st_ino)
        if sig not in self._hashes:
            self._hashes[sig] = sha256_file(p)
        return self._hashes[sig]

    def done_record(self, cell: Cell | tuple[str, str]) -> dict[str, Any] | None:
        """The cell's ``done.json`` if it is finished and intact, else None: the seal, every
        artifact's size and SHA-256, and (recursively) every input cell finished with the very
        ``done.json`` this cell was computed from."""
        return self._verified(self.path(cell), set())

    def _verified(self, d: Path, seen: set) -> dict[str, Any] | None:
        from icwm_mj.io import ManifestError, verify_manifest

        try:
            rec = json.loads((d / "done.json").read_text())
            if rec.get("schema", 1) >= 2:
                rec = verify_manifest(rec, d / "done.json")
        except (OSError, json.JSONDecodeError, ManifestError):
            return None
        try:
            for name, meta in rec.get("files", {}).items():
                p = d / name
                if not p.is_file() or p.stat().st_size != meta["size"] or self._sha256(p) != meta["sha256"]:
                    return None
            for key, digest in rec.get("inputs_done", {}).items():
                found = list((self.root / "cells").glob(f"*/{key}/done.json"))
                if len(found) != 1 or key in seen or self._sha256(found[0]) != digest:
                    return None
                if self._verified(found[0].parent, seen | {key}) is None:
                    return None
        except (OSError, KeyError, TypeError):
            return None
        return rec

    @contextlib.contextmanager
    def lock(self):
        """Hold ``root/.sweep.lock`` (an exclusive ``flock``) for one sweep; a second sweep on the same
        store gets :class:`StoreLocked` naming the holder, instead of racing it cell by cell."""
        import fcntl

        self.root.mkdir(parents=True, exist_ok=True)
        fh = open(self.root / LOCK, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise StoreLocked(f"{self.root} is in use by a sweep ({holder}); wait for it, or use another "
                              "--out (--dry-run, --where, --ls and --report-only do not need the lock)") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {platform.node()} since {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}")
        fh.flush()
        try:
            yield self
        finally:
            fh.truncate(0)
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()

    def is_done(self, cell: Cell) -> bool:
        return self.done_record(cell) is not None

    def failure(self, cell: Cell) -> dict[str, Any] | None:
        try:
            return json.loads((self.path(cell) / "failed.json").read_text())
        except (OSError, json.JSONDecodeError):
            return None

    def status(self, cell: Cell) -> str:
        if self.is_done(cell):
            return "done"
        if self.failure(cell) is not None:
            return "failed"
        return "pending"


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for mod in ("numpy", "torch", "scipy", "mujoco"):
        m = sys.modules.get(mod)
        if m is not None:
            out[mod] = getattr(m, "__version__", "?")
    return out


def _artifacts(d: Path) -> dict[str, dict[str, Any]]:
    files = {}
    for p in sorted(d.rglob("*")):
        rel = p.relative_to(d).as_posix()
        if p.is_file() and rel not in RESERVED and not p.name.startswith("."):
            files[rel] = {"size": p.stat().st_size, "sha256": sha256_file(p)}
    return files


StageFn = Callable[[Cell, Path, dict[str, Path]], dict[str, Any]]


def execute_cell(cell: Cell, root: str | os.PathLike, stage_fn: StageFn,
                 node: str | None = None) -> dict[str, Any]:
    """Run ``cell`` in its folder under ``root`` unless already done; returns a status record
    ``{"key", "stage", "status": "done"|"cached"|"failed", "seconds", "error"?}``.
    ``node`` (a Ray node id) goes into ``done.json`` beside the host, to tell cluster nodes apart.

    The stage function (``icwm_mj.sweep.stages.STAGES[cell.stage]`` for a sweep's cells, passed
    in so that the store does not know the stages) gets the cell, its folder and ``{role: folder
    of the input cell}`` and returns a JSON-serializable outputs dict; it writes its artifacts into
    the folder atomically.
    Exceptions become ``failed.json`` (the sweep goes on).
    """
    store = CellStore(root)
    rec = store.done_record(cell)
    if rec is None:
        with _computing(store, cell):
            rec = store.done_record(cell)            # done by another process while this one waited
            if rec is None:
                return _execute(cell, store, stage_fn, node)
    return {"key": cell.key, "stage": cell.stage, "status": "cached", "seconds": rec.get("seconds", 0.0)}


@contextlib.contextmanager
def _computing(store: CellStore, cell: Cell):
    """Hold an exclusive ``flock`` on ``cells/.locks/KEY.lock`` while ``cell`` is computed, so two
    processes that reach the same cell (two analyses run side by side that share a probe set)
    compute it once: the second waits and finds it done, instead of deleting the first one's folder."""
    import fcntl

    path = store.root / "cells" / ".locks" / f"{cell.key}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _execute(cell: Cell, store: CellStore, stage_fn: StageFn, node: str | None) -> dict[str, Any]:
    d = store.path(cell)
    if d.exists():                       # left over from a killed or failed run: start clean
        shutil.rmtree(d)
    d.mkdir(parents=True)
    atomic_write_text(d / "config.json", json.dumps({"schema": CELL_SCHEMA, "key": cell.key, "stage": cell.stage,
                                                      "label": cell.label, "config": cell.config,
                                                      "inputs": cell.inputs, "tags": cell.tags}, indent=1))
    inputs = {role: store.path((_stage_of(store, key), key)) for role, key in cell.inputs.items()}
    t0 = time.time()
    try:
        with open(d / "log.txt", "w") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            outputs = stage_fn(cell, d, inputs)
        seconds = time.time() - t0
        done = {"schema": CELL_SCHEMA, "key": cell.key, "stage": cell.stage, "label": cell.label,
                "seconds": seconds, "outputs": outputs or {}, "files": _artifacts(d), "versions": _versions(),
                "inputs_done": {key: sha256_file(inputs[role] / "done.json") for role, key in cell.inputs.items()},
                "finished_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "host": platform.node(),
                "run_id": uuid.uuid4().hex,
                **({"node": node} if node else {}), "tags": cell.tags, "cost_units": cell.config.get("_units")}
        write_manifest(d / "done.json", done)
        return {"key": cell.key, "stage": cell.stage, "status": "done", "seconds": seconds}
    except Exception as err:  # noqa: BLE001 - a failing cell is recorded, the sweep goes on
        seconds = time.time() - t0
        atomic_write_text(d / "failed.json", json.dumps({
            "key": cell.key, "stage": cell.stage, "label": cell.label, "seconds": seconds,
            "error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc()}, indent=1))
        return {"key": cell.key, "stage": cell.stage, "status": "failed", "seconds": seconds,
                "error": f"{type(err).__name__}: {err}"}


def _stage_of(store: CellStore, key: str) -> str:
    """The stage folder holding cell ``key`` (keys are unique across stages)."""
    for d in (store.root / "cells").glob(f"*/{key}"):
        return d.parent.name
    raise FileNotFoundError(f"input cell {key} not found under {store.root / 'cells'}")
