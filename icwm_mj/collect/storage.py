"""Datasets on disk: one Arrow IPC file of frames plus a JSON manifest beside it.

Layout of ``NAME.arrow`` (Arrow IPC file format, zstd-compressed buffers). One row per *frame*;
an episode of T_e transitions has T_e + 1 frames (s_0 .. s_{T_e}), stored contiguously, episodes
in order. Columns:

- ``episode`` int32, ``step`` int32 (0 .. T_e)
- ``state``   fixed_size_list<float64>[n_state]        state with the observation mode applied
- ``obs``     fixed_size_list<float32>[n_agents*obs_dim] policy inputs
- ``action``  fixed_size_list<float64>[n_agents*action_dim] a_t taken in s_t (NaN on the last frame)
- ``reward``  fixed_size_list<float64>[n_agents]         r_t of that transition (NaN on the last frame)
- ``terminated``, ``truncated`` bool                     flags of the transition s_t -> s_{t+1}
- ``random``  fixed_size_list<bool>[n_agents]            agent i took a sigma-random action at t

A transition cut short by the target cardinality is marked ``truncated``. Beside it, ``NAME.json``
(the manifest) holds env, layout hash, observation mode, sigma, seeds, expert id, cardinality,
the sha256 and size of the Arrow file, the state and action schemas and the producing config.
Both are written atomically (data first, manifest last), so a manifest always describes a complete
file. The manifest is self-hashed (:func:`icwm_mj.io.write_manifest`): :func:`load_dataset` refuses
an edited manifest (naming the field), then verifies the file's size and hash before reading.

In memory a :class:`Dataset` keeps flat frame arrays with episode offsets (ragged, no padding);
:meth:`Dataset.padded` gives ``(episodes, steps, vars)`` arrays padded with NaN plus lengths.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from icwm_mj.data import Transitions
from icwm_mj.envs.schema import Schema
from icwm_mj.io import ManifestError, atomic_write_bytes, read_manifest, verify_data, write_manifest

FORMAT = "icwm-mj/collect-dataset"
SCHEMA_VERSION = 1
COMPRESSION = "zstd"


class DatasetFileError(ManifestError):
    """A dataset file or manifest is missing, truncated, corrupt, edited or inconsistent; names
    the path and the offending field."""


@dataclass(frozen=True)
class Dataset:
    """Episodes of one collection run, as flat frame arrays with offsets.

    Attributes:
        states: (F, n_state) frames of all episodes (F = transitions + episodes).
        obs: (F, n_agents, obs_dim) float32 policy inputs.
        actions: (F, n_agents * action_dim) actions (NaN on each episode's last frame).
        rewards: (F, n_agents) rewards (NaN on each episode's last frame).
        terminated, truncated: (F,) bool transition flags (False on the last frame).
        random: (F, n_agents) bool, agent acted randomly (False on the last frame).
        offsets: (E + 1,) frame index where episode e starts; episode e is rows offsets[e]:offsets[e+1].
        schema, action_schema: names of the state and action columns.
        manifest: the JSON manifest (without the file hash when not yet written).
    """

    states: np.ndarray
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    random: np.ndarray
    offsets: np.ndarray
    schema: Schema
    action_schema: Schema
    manifest: dict[str, Any]

    # ------------------------------------------------------------------ shape queries
    @property
    def n_episodes(self) -> int:
        return len(self.offsets) - 1

    @property
    def lengths(self) -> np.ndarray:
        """(E,) transitions per episode."""
        return np.diff(self.offsets) - 1

    @property
    def n_transitions(self) -> int:
        return int(self.lengths.sum())

    def _action_rows(self) -> np.ndarray:
        """(n_transitions,) frame indices that carry an action (every frame but episodes' last)."""
        last = self.offsets[1:] - 1
        keep = np.ones(len(self.states), bool)
        keep[last] = False
        return np.flatnonzero(keep)

    def episode(self, e: int) -> dict[str, np.ndarray]:
        """Episode ``e``: states (T+1, n_state), obs (T+1, n, obs_dim), actions (T, d_a),
        rewards (T, n), terminated/truncated (T,), random (T, n)."""
        if not 0 <= e < self.n_episodes:
            raise IndexError(f"episode {e} out of range ({self.n_episodes} episodes)")
        a, b = int(self.offsets[e]), int(self.offsets[e + 1])
        return {"states": self.states[a:b], "obs": self.obs[a:b], "actions": self.actions[a:b - 1],
                "rewards": self.rewards[a:b - 1], "terminated": self.terminated[a:b - 1],
                "truncated": self.truncated[a:b - 1], "random": self.random[a:b - 1]}

    def padded(self) -> dict[str, np.ndarray]:
        """(episodes, steps, vars) arrays: states (E, T_max + 1, n_state), actions (E, T_max, d_a),
        rewards (E, T_max, n), random (E, T_max, n) and ``lengths`` (E,) transitions per episode.

        Float arrays are padded with NaN after each episode's end, ``random`` with False.
        """
        lengths = self.lengths
        E, T = self.n_episodes, int(lengths.max())
        out = {"states": np.full((E, T + 1, self.states.shape[1]), np.nan),
               "actions": np.full((E, T, self.actions.shape[1]), np.nan),
               "rewards": np.full((E, T, self.rewards.shape[1]), np.nan),
               "random": np.zeros((E, T, self.random.shape[1]), bool), "lengths": lengths}
        for e in range(E):
            ep, n = self.episode(e), lengths[e]
            out["states"][e, :n + 1] = ep["states"]
            out["actions"][e, :n] = ep["actions"]
            out["rewards"][e, :n] = ep["rewards"]
            out["random"][e, :n] = ep["random"]
        return out

    def first_episodes(self, max_transitions: int) -> "Dataset":
        """The leading whole episodes that hold at most ``max_transitions`` transitions (at least
        one episode); ``self`` when all of them fit. The manifest is shared, not rewritten."""
        if max_transitions < 1:
            raise ValueError(f"max_transitions: need >= 1, got {max_transitions}")
        n_ep = max(1, int(np.searchsorted(np.cumsum(self.lengths), max_transitions, side="right")))
        if n_ep >= self.n_episodes:
            return self
        off = self.offsets[: n_ep + 1]
        r = int(off[-1])
        return replace(self, states=self.states[:r], obs=self.obs[:r], actions=self.actions[:r],
                       rewards=self.rewards[:r], terminated=self.terminated[:r],
                       truncated=self.truncated[:r], random=self.random[:r], offsets=off)

    # ------------------------------------------------------------------ views for later stages
    def transitions(self) -> Transitions:
        """The world-model contract :class:`icwm_mj.data.Transitions`: rows
        (s_t, a_t, s_{t+1}, episode_id), each episode contiguous and in time order."""
        rows = self._action_rows()
        ids = np.repeat(np.arange(self.n_episodes, dtype=np.int64), self.lengths)
        return Transitions(self.states[rows], self.actions[rows], self.states[rows + 1], ids,
                           self.schema.names, self.action_schema.names)

    def pcmci_episodes(self, *, reward: bool = False, terminal: bool = False,
                       missing: float = -99.0) -> tuple[list[np.ndarray], list[str]]:
        """Per-episode (T_e, N) arrays of [s_t, a_t (, mean reward r_t)] columns, t = 0..T_e-1,
        and the N column names: the input of :func:`icwm_mj.discovery.pcmciplus` (episodes are
        pooled without links across their boundaries).

        ``terminal=True`` keeps each episode's last frame s_{T_e} (rows t = 0..T_e, shape
        (T_e + 1, N)) with its action and reward columns set to ``missing`` (no action is taken
        there): the transition into the terminal state (the door that ends a two_door episode,
        the step that reaches a goal) is then part of discovery; pass ``missing`` as the
        discovery's ``missing_flag``.
        """
        names = list(self.schema.names) + list(self.action_schema.names) + (["reward"] if reward else [])
        out = []
        for e in range(self.n_episodes):
            a, b = int(self.offsets[e]), int(self.offsets[e + 1]) - 1
            end = b + 1 if terminal else b
            cols = [self.states[a:end], self.actions[a:end]]
            if reward:
                cols.append(self.rewards[a:end].mean(axis=1, keepdims=True))
            ep = np.concatenate(cols, axis=1)
            if terminal:
                ep[-1, len(self.schema):] = missing
            out.append(ep)
        return out, names


# ---------------------------------------------------------------------- writing
def _fixed(values: np.ndarray, pa_type: pa.DataType) -> pa.FixedSizeListArray:
    flat = values.reshape(len(values), -1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel(), type=pa_type), flat.shape[1])


def to_ipc_bytes(ds: Dataset) -> bytes:
    """The Arrow IPC file bytes of ``ds`` (deterministic: same arrays, same bytes)."""
    F = len(ds.states)
    episode = np.repeat(np.arange(ds.n_episodes, dtype=np.int32), np.diff(ds.offsets))
    step = (np.arange(F) - np.repeat(ds.offsets[:-1], np.diff(ds.offsets))).astype(np.int32)
    table = pa.table({
        "episode": pa.array(episode), "step": pa.array(step),
        "state": _fixed(ds.states.astype(np.float64), pa.float64()),
        "obs": _fixed(ds.obs.astype(np.float32), pa.float32()),
        "action": _fixed(ds.actions.astype(np.float64), pa.float64()),
        "reward": _fixed(ds.rewards.astype(np.float64), pa.float64()),
        "terminated": pa.array(ds.terminated.astype(bool)),
        "truncated": pa.array(ds.truncated.astype(bool)),
        "random": _fixed(ds.random.astype(bool), pa.bool_()),
    })
    sink = pa.BufferOutputStream()
    options = pa.ipc.IpcWriteOptions(compression=COMPRESSION, use_threads=False)
    with pa.ipc.new_file(sink, table.schema, options=options) as writer:
        writer.write_table(table, max_chunksize=1 << 16)
    return sink.getvalue().to_pybytes()


def manifest_path(path: str | os.PathLike) -> Path:
    return Path(path).with_suffix(".json")


def save_dataset(ds: Dataset, path: str | os.PathLike) -> dict[str, Any]:
    """Write ``ds`` to ``path`` (``.arrow``) and its manifest to ``path`` with ``.json``, atomically.

    Returns the manifest written (``ds.manifest`` plus file name, size, sha256, counts, schemas).
    """
    path = Path(path)
    if path.suffix != ".arrow":
        raise ValueError(f"path {path}: dataset files end in .arrow")
    data = to_ipc_bytes(ds)
    manifest = dict(ds.manifest)
    manifest.update({
        "format": FORMAT, "schema_version": SCHEMA_VERSION, "file": path.name, "bytes": len(data),
        "sha256": hashlib.sha256(data).hexdigest(), "transitions": ds.n_transitions,
        "episodes": ds.n_episodes, "n_agents": int(ds.rewards.shape[1]),
        "obs_dim": int(ds.obs.shape[2]), "state_schema": ds.schema.to_list(),
        "action_schema": ds.action_schema.to_list(),
    })
    atomic_write_bytes(path, data)
    return write_manifest(manifest_path(path), manifest)   # self-hashed: any later edit is refused


# ---------------------------------------------------------------------- reading
def read_dataset_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """The manifest of dataset ``path`` (``.arrow``), verified against its self-hash (any edit
    is refused naming the field) and checked for format and version."""
    mpath = manifest_path(path)
    try:
        manifest = read_manifest(mpath, format=FORMAT, schema_version=SCHEMA_VERSION)
    except ManifestError as exc:
        raise DatasetFileError(exc.path, exc.field, exc.reason) from exc
    for key in ("bytes", "sha256", "state_schema", "action_schema", "episodes", "transitions", "n_agents", "obs_dim"):
        if key not in manifest:
            raise DatasetFileError(mpath, key, "missing from the manifest")
    return manifest


def verify_file(path: str | os.PathLike, manifest: dict[str, Any]) -> None:
    """Raise :class:`DatasetFileError` unless ``path`` has the manifest's size and sha256."""
    try:
        verify_data(path, manifest["sha256"], manifest["bytes"])
    except ManifestError as exc:
        raise DatasetFileError(exc.path, exc.field, exc.reason) from exc


def _column(table: pa.Table, name: str, width: int, path: Path) -> np.ndarray:
    if name not in table.column_names:
        raise DatasetFileError(path, name, "column missing")
    col = table.column(name).combine_chunks()
    if isinstance(col.type, pa.FixedSizeListType):
        if col.type.list_size != width:
            raise DatasetFileError(path, name, f"width {col.type.list_size}, the manifest implies {width}")
        return col.values.to_numpy(zero_copy_only=False).reshape(len(col), width)
    return col.to_numpy(zero_copy_only=False)


def load_dataset(path: str | os.PathLike) -> Dataset:
    """Read a dataset written by :func:`save_dataset`, verifying size, hash and shapes."""
    path = Path(path)
    manifest = read_dataset_manifest(path)
    verify_file(path, manifest)
    try:
        with pa.memory_map(str(path)) as source:
            table = pa.ipc.open_file(source).read_all()
    except pa.ArrowInvalid as exc:
        raise DatasetFileError(path, "file", f"not a readable Arrow IPC file ({exc})") from exc
    schema = Schema.from_list(manifest["state_schema"])
    action_schema = Schema.from_list(manifest["action_schema"])
    n, od = manifest["n_agents"], manifest["obs_dim"]
    episode = _column(table, "episode", 1, path).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    if len(episode) == 0 or not np.array_equal(episode[starts], np.arange(len(starts))):
        raise DatasetFileError(path, "episode", "episode ids are not 0, 1, 2, ... in contiguous blocks")
    offsets = np.r_[starts, len(episode)].astype(np.int64)
    ds = Dataset(
        states=_column(table, "state", len(schema), path),
        obs=_column(table, "obs", n * od, path).reshape(-1, n, od),
        actions=_column(table, "action", len(action_schema), path),
        rewards=_column(table, "reward", n, path),
        terminated=_column(table, "terminated", 1, path).astype(bool),
        truncated=_column(table, "truncated", 1, path).astype(bool),
        random=_column(table, "random", n, path).astype(bool),
        offsets=offsets, schema=schema, action_schema=action_schema, manifest=manifest)
    if ds.n_episodes != manifest["episodes"] or ds.n_transitions != manifest["transitions"]:
        raise DatasetFileError(path, "transitions", f"file holds {ds.n_episodes} episodes / {ds.n_transitions} "
                                                    f"transitions, manifest says {manifest['episodes']} / "
                                                    f"{manifest['transitions']}")
    return ds
