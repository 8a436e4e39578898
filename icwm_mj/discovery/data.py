"""Input validation and the lagged sample design shared by every CI test.

A *node* is a (variable, lag) pair meaning ``x[var]_{t-lag}``; it is stored as the column index
``lag * n_vars + var`` of the lagged design. The design has one row per *reference time* t.
Exactly as tigramite's ``DataFrame.construct_array`` with ``cut_off='2xtau_max'``, the
reference times of an episode of length T_e are ``[max_lag, T_e)`` with ``max_lag = 2 * tau_max``,
so no sample reaches across an episode boundary and, without missing values, every test uses
the same ``sum_e (T_e - 2 tau_max)`` samples. A sample is dropped from a test when any node of
that test is missing at it (tigramite's per-test removal with
``remove_missing_upto_maxlag=False``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "DiscoveryInputError",
    "ConstantColumnError",
    "InsufficientSamplesError",
    "LaggedSamples",
    "as_episodes",
    "check_var_names",
]


class DiscoveryInputError(ValueError):
    """Data or arguments handed to causal discovery are unusable."""


class ConstantColumnError(DiscoveryInputError):
    """A variable never changes, so no conditional-independence test can use it."""


class InsufficientSamplesError(DiscoveryInputError):
    """Too few samples for a test's conditioning set (degrees of freedom < 1)."""


def as_episodes(data: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    """Normalise ``data`` to a list of float64 arrays of shape (T_e, N).

    Accepts one array (T, N), a 3-D array (episodes, T, N) or a sequence of (T_e, N) arrays.
    """
    if isinstance(data, np.ndarray):
        if data.ndim == 2:
            episodes = [data]
        elif data.ndim == 3:
            episodes = list(data)
        else:
            raise DiscoveryInputError(
                f"data: expected shape (T, N) or (episodes, T, N), got {data.shape}")
    elif isinstance(data, Sequence) and not isinstance(data, (str, bytes)):
        episodes = list(data)
        if not episodes:
            raise DiscoveryInputError("data: the sequence of episodes is empty")
    else:
        raise TypeError(f"data: expected a numpy array or a sequence of arrays, got {type(data)!r}")
    out = []
    for e, ep in enumerate(episodes):
        arr = np.asarray(ep)
        if arr.ndim != 2:
            raise DiscoveryInputError(f"data[{e}]: expected shape (T_e, N), got {arr.shape}")
        if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
            raise TypeError(f"data[{e}]: expected numeric values, got dtype {arr.dtype}")
        out.append(np.asarray(arr, dtype=np.float64))
    n_vars = out[0].shape[1]
    for e, arr in enumerate(out):
        if arr.shape[1] != n_vars:
            raise DiscoveryInputError(
                f"data[{e}]: has {arr.shape[1]} variables, episode 0 has {n_vars}")
    if n_vars < 2:
        raise DiscoveryInputError(f"data: need at least 2 variables, got {n_vars}")
    return out


def check_var_names(var_names: Sequence[str] | None, n_vars: int) -> list[str]:
    """Return validated variable names (default ``X0..X{N-1}``)."""
    if var_names is None:
        return [f"X{i}" for i in range(n_vars)]
    if isinstance(var_names, str) or not isinstance(var_names, Sequence):
        raise TypeError("var_names: expected a sequence of strings")
    names = list(var_names)
    if len(names) != n_vars:
        raise DiscoveryInputError(
            f"var_names: {len(names)} names for data with {n_vars} variables")
    if not all(isinstance(n, str) for n in names):
        raise TypeError("var_names: every name must be a str")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise DiscoveryInputError(f"var_names: duplicate names {dup}")
    return names


class LaggedSamples:
    """Pooled episodes with their reference times and per-node missingness.

    Parameters
    ----------
    episodes : list of float arrays (T_e, N)
    tau_max : maximum lag of the analysis; nodes reach back to lag ``2 * tau_max``.
    missing_flag : value marking a missing entry, or None.
    var_names : names of the N variables (used in error messages).
    """

    def __init__(self, episodes: list[np.ndarray], tau_max: int, missing_flag: float | None,
                 var_names: list[str]):
        self.n_vars = episodes[0].shape[1]
        self.tau_max = tau_max
        self.max_lag = 2 * tau_max
        self.n_lags = self.max_lag + 1
        self.n_nodes = self.n_vars * self.n_lags
        self.var_names = var_names
        values = np.concatenate(episodes, axis=0)
        if np.isnan(values).any():
            col = int(np.where(np.isnan(values).any(axis=0))[0][0])
            raise DiscoveryInputError(
                f"data: NaN in variable {var_names[col]!r}; encode missing values with "
                "missing_flag instead")
        if np.isinf(values).any():
            col = int(np.where(np.isinf(values).any(axis=0))[0][0])
            raise DiscoveryInputError(f"data: infinite value in variable {var_names[col]!r}")
        self.has_missing = False
        if missing_flag is not None:
            flagged = values == missing_flag
            if flagged.any():
                self.has_missing = True
                values[flagged] = np.nan
        for col in range(self.n_vars):
            v = values[:, col]
            v = v[~np.isnan(v)] if self.has_missing else v
            if v.size == 0:
                raise ConstantColumnError(f"variable {var_names[col]!r} is missing everywhere")
            if v.min() == v.max():
                raise ConstantColumnError(
                    f"variable {var_names[col]!r} is constant ({v[0]!r}); drop it before discovery")
        self.values = values
        # Per-column mean of the observed values: rows are shifted by it before Gram sums so
        # that the one-pass moments stay accurate for data with large offsets.
        self.shift = np.nanmean(values, axis=0) if self.has_missing else values.mean(axis=0)
        refs = []
        offset = 0
        for ep in episodes:
            t_e = ep.shape[0]
            if t_e > self.max_lag:
                refs.append(np.arange(offset + self.max_lag, offset + t_e))
            offset += t_e
        self.ref = np.concatenate(refs) if refs else np.zeros(0, dtype=np.int64)
        if self.ref.size < 3:
            raise InsufficientSamplesError(
                f"data: only {self.ref.size} usable samples with tau_max={tau_max} "
                f"(each episode loses its first {self.max_lag} steps)")
        self._find_patterns()

    def node(self, var: int, lag: int) -> int:
        """Column index of node ``x[var]_{t-lag}``."""
        return lag * self.n_vars + var

    def node_name(self, col: int) -> str:
        lag, var = divmod(col, self.n_vars)
        return f"{self.var_names[var]}(t-{lag})" if lag else f"{self.var_names[var]}(t)"

    def block(self, rows: np.ndarray) -> np.ndarray:
        """Lagged design rows minus the column shift, shape (len(rows), n_nodes); ``rows``
        index ``self.ref``."""
        t = self.ref[rows]
        out = np.empty((t.size, self.n_nodes))
        n = self.n_vars
        contiguous = t.size > 0 and t[-1] - t[0] == t.size - 1
        for lag in range(self.n_lags):
            if contiguous:  # one run of consecutive times: slices instead of fancy indexing
                out[:, lag * n:(lag + 1) * n] = self.values[t[0] - lag:t[-1] + 1 - lag]
            else:
                out[:, lag * n:(lag + 1) * n] = self.values[t - lag]
        out -= np.tile(self.shift, self.n_lags)
        return out

    def gather(self, rows: np.ndarray, cols: np.ndarray, zero_missing: bool = False) -> np.ndarray:
        """Values of the nodes ``cols`` at reference rows ``rows`` minus their column shift,
        shape (len(rows), len(cols)); NaN where missing (0 with ``zero_missing``)."""
        attr = "_series0" if zero_missing else "_series"
        series = getattr(self, attr, None)
        if series is None:   # (N, T) shifted series, one per variable
            series = np.ascontiguousarray((self.values - self.shift).T)
            if zero_missing:
                series[np.isnan(series)] = 0.0
            setattr(self, attr, series)
        t = self.ref.take(rows)
        out = np.empty((len(cols), t.size))
        for c, col in enumerate(np.asarray(cols).tolist()):
            lag, var = divmod(col, self.n_vars)
            series[var].take(t - lag, out=out[c])
        return out.T

    def missing_rows(self, col: int) -> np.ndarray:
        """Sorted reference rows at which node ``col`` is missing (cached per node)."""
        cache = self.__dict__.setdefault("_missing_rows", {})
        rows = cache.get(col)
        if rows is None:
            lag, var = divmod(col, self.n_vars)
            rows = cache[col] = np.flatnonzero(np.isnan(self.values[self.ref - lag, var]))
        return rows

    def dropped_rows(self, nodes: Sequence[int]) -> np.ndarray:
        """Sorted reference rows at which any of ``nodes`` is missing: those a test on these
        nodes drops (the union of each node's missing rows)."""
        parts = [self.missing_rows(int(c)) for c in nodes]
        if len(parts) == 1:
            return parts[0]
        if sum(p.size for p in parts) * 16 < self.ref.size:   # few: sort them
            rows = np.sort(np.concatenate(parts))
            return rows[np.append(True, rows[1:] != rows[:-1])]
        mask = np.zeros(self.ref.size, dtype=bool)
        for p in parts:
            mask[p] = True
        return np.flatnonzero(mask)

    def kept_mask(self, nodes: Sequence[int]) -> np.ndarray:
        """(n_ref,) bool: the reference rows at which all of ``nodes`` are observed."""
        keep = np.ones(self.ref.size, dtype=bool)
        for c in nodes:
            keep[self.missing_rows(int(c))] = False
        return keep

    def column(self, col: int, rows: np.ndarray) -> np.ndarray:
        """Values of one node at the given reference rows, shape (len(rows),)."""
        lag, var = divmod(col, self.n_vars)
        return self.values[self.ref[rows] - lag, var]

    def _find_patterns(self) -> None:
        """Group reference rows by which nodes are missing there (one pattern when none are)."""
        n_ref = self.ref.size
        if not self.has_missing:
            self.patterns = np.zeros((1, self.n_nodes), dtype=bool)
            self.row_pattern = np.zeros(n_ref, dtype=np.int64)
            return
        # one code per time for its missing variables, then one per reference row for the
        # codes of its lags: 1-D uniques instead of a row-wise unique over every node
        miss_var = np.isnan(self.values)
        per_time = _row_codes(miss_var)
        pattern = np.zeros(n_ref, dtype=np.int64)
        for lag in range(self.n_lags):
            pattern = _compress(pattern * (per_time.max() + 1) + per_time[self.ref - lag])
        t = self.ref[np.unique(pattern, return_index=True)[1]]        # a row of each pattern
        self.patterns = np.concatenate([miss_var[t - lag] for lag in range(self.n_lags)], axis=1)
        self.row_pattern = pattern

    def valid_key(self, nodes: Sequence[int]) -> bytes:
        """Key of the sample set of a test on ``nodes``: which missingness patterns it keeps."""
        if not self.has_missing:
            return b""
        keep = ~self.patterns[:, list(nodes)].any(axis=1)
        return np.packbits(keep).tobytes()

    def keep_for_key(self, key: bytes) -> np.ndarray:
        """(n_ref,) bool: which reference rows the sample set named by ``key`` keeps."""
        if not self.has_missing:
            return np.ones(self.ref.size, dtype=bool)
        keep = np.unpackbits(np.frombuffer(key, dtype=np.uint8), count=len(self.patterns))
        return keep.astype(bool)[self.row_pattern]

    def rows_for_key(self, key: bytes) -> np.ndarray:
        """Reference-row indices of the sample set named by ``key``."""
        if not self.has_missing:
            return np.arange(self.ref.size)
        return np.flatnonzero(self.keep_for_key(key))


def _compress(code: np.ndarray) -> np.ndarray:
    """Codes renumbered 0..k-1 in sorted order (so that combining two stays within int64)."""
    return np.unique(code, return_inverse=True)[1].reshape(-1)


def _row_codes(m: np.ndarray) -> np.ndarray:
    """(T,) int64 codes of the rows of a bool matrix (T, N): equal rows, equal codes."""
    words = np.packbits(m, axis=1)
    words = np.ascontiguousarray(np.pad(words, ((0, 0), (0, -words.shape[1] % 8)))).view(np.uint64)
    code = np.zeros(m.shape[0], dtype=np.int64)
    for w in range(words.shape[1]):
        word = _compress(words[:, w])
        code = _compress(code * (word.max() + 1) + word)
    return code
