"""Conditional-independence tests on the lagged design, matching tigramite's analytic tests.

* ``parcorr``: partial correlation, Student-t p-value with ``n - 2 - |Z|`` degrees of freedom.
* ``robust_parcorr``: the same on per-node normal scores (rank/n with ties given the largest
  rank, clipped to [1e-5, 1 - 1e-5], then the normal quantile).
* ``gsquared``: G² on integer-coded data, chi² p-value with tigramite's degree-of-freedom
  adjustment for empty rows/columns per stratum.

Partial correlation depends only on the correlation matrix of the samples a test uses, so we
build that matrix once per sample set (one set without missing values; one per missingness
pattern otherwise) and each test becomes a small dense solve on a submatrix; many tests are
solved in one batched call. As in tigramite, nodes that are constant on a test's samples are
dropped (a constant X or Y gives val=0, p=1), results are cached independently of the order of
Z and of swapping X and Y, and ``dependent`` means ``p <= alpha``.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from .data import InsufficientSamplesError, LaggedSamples

__all__ = ["CITest", "SampleSet", "ParCorr", "RobustParCorr", "GSquared", "make_ci_test", "CI_TESTS"]

Test = tuple[int, int, tuple[int, ...]]
_CHUNK = 1 << 14
_THRES = 1e-5  # tigramite's clip of the uniform scores before the normal quantile
_DETERMINISTIC = 1e-12  # residual variance (in correlation units) treated as exactly zero
_PREFETCH_BATCH = 8192


@dataclass
class SampleSet:
    """Moments of one sample set: n, node correlation matrix, which nodes are constant."""

    n: int
    const: np.ndarray          # (n_nodes,) bool
    corr: np.ndarray | None    # (n_nodes, n_nodes) for the correlation-based tests
    codes: np.ndarray | None   # (n, n_nodes) int32 level codes for G²
    levels: np.ndarray | None  # (n_nodes,) number of levels for G²


class CITest:
    """Base class: caching, sample-set bookkeeping and batched evaluation.

    ``run(x, y, z)`` takes node column indices (see :class:`LaggedSamples`) and returns
    ``(val, pval)``; ``prefetch(tests)`` evaluates many uncached tests in one batch.
    A new test subclasses this and implements ``_build(rows) -> SampleSet`` (moments of one
    sample set) and ``_compute(sample_set, tests) -> [(val, pval), ...]``; the class itself can
    then be passed as ``ci_test`` to the discovery functions.
    """

    name = ""

    def __init__(self, samples: LaggedSamples):
        self.samples = samples
        self._sets: dict[bytes, SampleSet] = {}
        self._cache: dict[tuple, tuple[float, float]] = {}
        self.n_computed = 0

    # -- public --------------------------------------------------------------------------
    def run(self, x: int, y: int, z: Sequence[int]) -> tuple[float, float]:
        key, zc = self._key(x, y, z)
        hit = self._cache.get(key)
        if hit is None:
            self._evaluate([(x, y, zc)], [key])
            hit = self._cache[key]
        return hit

    def prefetch(self, tests: Iterable[tuple[int, int, Sequence[int]]]) -> None:
        """Evaluate the uncached ones among ``tests`` in batches."""
        self._fill(tests, None)

    def run_many(self, tests: Sequence[tuple[int, int, Sequence[int]]]) -> list[tuple[float, float]]:
        """``run`` for many tests, in order; the uncached ones are evaluated in batches."""
        keys: list[tuple] = []
        self._fill(tests, keys)
        return [self._cache[k] for k in keys]

    # -- internals -----------------------------------------------------------------------
    @staticmethod
    def _key(x: int, y: int, z: Sequence[int]) -> tuple[tuple, tuple[int, ...]]:
        """Cache key (order of Z and of X, Y irrelevant) and Z without repeats or X, Y."""
        zc = tuple(z)
        zs = frozenset(zc)
        if len(zs) != len(zc) or x in zs or y in zs:
            zc = tuple(dict.fromkeys(c for c in zc if c != x and c != y))
            zs = frozenset(zc)
        return (x, y, zs) if x < y else (y, x, zs), zc

    def _fill(self, tests: Iterable[tuple[int, int, Sequence[int]]], keys: list | None) -> None:
        """Evaluate the uncached tests in batches of ``_PREFETCH_BATCH`` (bounded memory for
        huge phases); append every test's cache key to ``keys`` when given."""
        todo, todo_keys, seen = [], [], set()
        for x, y, z in tests:
            key, zc = self._key(x, y, z)
            if keys is not None:
                keys.append(key)
            if key in self._cache or key in seen:
                continue
            seen.add(key)
            todo.append((x, y, zc))
            todo_keys.append(key)
            if len(todo) == _PREFETCH_BATCH:
                self._evaluate(todo, todo_keys)
                todo, todo_keys, seen = [], [], set()
        if todo:
            self._evaluate(todo, todo_keys)

    def _sample_set(self, key: bytes) -> SampleSet:
        s = self._sets.get(key)
        if s is None:
            s = self._build(self.samples.rows_for_key(key))
            self._sets[key] = s
        return s

    def _evaluate(self, tests: list[Test], keys: list[tuple]) -> None:
        groups: dict[bytes, list[int]] = {}
        for t, (x, y, z) in enumerate(tests):
            groups.setdefault(self.samples.valid_key((x, y) + z), []).append(t)
        for skey, members in groups.items():
            sset = self._sample_set(skey)
            out = self._compute(sset, [tests[t] for t in members])
            for t, res in zip(members, out):
                self._cache[keys[t]] = res
        self.n_computed += len(tests)

    def _check_dof(self, n: int, dim: int, test: Test) -> None:
        if n - dim < 1:
            x, y, z = test
            name = self.samples.node_name
            raise InsufficientSamplesError(
                f"{self.name}: test {name(x)} _|_ {name(y)} | {len(z)} conditions has "
                f"{n} samples, needs more than {dim}")

    def _build(self, rows: np.ndarray) -> SampleSet:
        raise NotImplementedError

    def _compute(self, sset: SampleSet, tests: list[Test]) -> list[tuple[float, float]]:
        raise NotImplementedError


def _corr_from_gram(gram: np.ndarray, total: np.ndarray, n: int) -> np.ndarray:
    mean = total / n
    cov = gram / n - np.outer(mean, mean)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    std[std == 0] = 1.0
    return cov / np.outer(std, std)


class ParCorr(CITest):
    """Partial correlation (tigramite ``ParCorr``, analytic significance)."""

    name = "parcorr"

    def _build(self, rows: np.ndarray) -> SampleSet:
        k = self.samples.n_nodes
        gram = np.zeros((k, k))
        total = np.zeros(k)
        for start in range(0, rows.size, _CHUNK):
            b = self.samples.block(rows[start:start + _CHUNK])
            if self.samples.has_missing:
                np.nan_to_num(b, copy=False, nan=0.0)
            gram += b.T @ b
            total += b.sum(axis=0)
        n = rows.size
        mean = total / n
        var = np.diag(gram) / n - mean * mean
        # A node is constant on these samples only if its variance is ~0; confirm exactly.
        const = np.zeros(k, dtype=bool)
        scale = np.tile(np.abs(self.samples.shift), self.samples.n_lags) ** 2 + 1.0
        for col in np.nonzero(var <= 1e-10 * scale)[0]:
            x = self.samples.column(int(col), rows)
            const[col] = not np.isnan(x).any() and x.min() == x.max()
        return SampleSet(n, const, _corr_from_gram(gram, total, n), None, None)

    def _compute(self, sset, tests):
        results: list[tuple[float, float] | None] = [None] * len(tests)
        by_dim: dict[int, list[tuple[int, list[int]]]] = {}
        for t, (x, y, z) in enumerate(tests):
            if sset.const[x] or sset.const[y]:
                results[t] = (0.0, 1.0)
                continue
            nodes = [x, y] + [c for c in z if not sset.const[c]]
            self._check_dof(sset.n, len(nodes), (x, y, z))
            by_dim.setdefault(len(nodes), []).append((t, nodes))
        for dim, items in by_dim.items():
            idx = np.array([nodes for _, nodes in items])
            vals = _partial_corr(sset.corr, idx)
            pvals = _t_pvalues(vals, sset.n - dim)
            for (t, _), v, p in zip(items, vals, pvals):
                results[t] = (float(v), float(p))
        return results


class RobustParCorr(ParCorr):
    """Partial correlation of normal scores (tigramite ``RobustParCorr``, analytic)."""

    name = "robust_parcorr"

    def __init__(self, samples: LaggedSamples):
        super().__init__(samples)
        self._sorts: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _build(self, rows: np.ndarray) -> SampleSet:
        n, k = rows.size, self.samples.n_nodes
        # The normal score of a sample depends only on its rank r: score = table[r - 1].
        u = np.linspace(1.0 / n, 1.0, n)
        u[u == 0.0] = _THRES
        u[u == 1.0] = 1.0 - _THRES
        table = special.ndtri(u)
        ranks, const = self._ranks(rows)
        gram = np.zeros((k, k))
        total = np.zeros(k)
        for start in range(0, n, _CHUNK):
            b = table[ranks[:, start:start + _CHUNK].T - 1]
            gram += b.T @ b
            total += b.sum(axis=0)
        return SampleSet(n, const, _corr_from_gram(gram, total, n), None, None)

    def _ranks(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n_nodes, n) int32 ranks of every node over the sample set, and constancy flags.

        A node's samples are its variable's series at distinct times, so one sort per variable
        suffices: the rank of a sample within the set is the number of the set's times, in
        sorted order, up to the end of its tie group (ties get the largest rank, as tigramite's
        ``np.interp`` over the sorted values; a cumulative count, no sort). Nodes with a
        missing sample here are never tested on this set.
        """
        smp = self.samples
        n, k = rows.size, smp.n_nodes
        ranks = np.ones((k, n), dtype=np.int32)  # rank 1 for nodes never used here
        const = np.zeros(k, dtype=bool)
        absent = smp.patterns[np.unique(smp.row_pattern[rows])].any(axis=0)
        t0 = smp.ref[rows]
        inside = np.zeros(smp.values.shape[0], dtype=np.int32)
        for var in range(smp.n_vars):
            position, tie_end = self._sorted(var)
            for lag in range(smp.n_lags):
                col = smp.node(var, lag)
                if absent[col]:
                    continue
                p = position[t0 - lag]
                inside[:] = 0
                inside[p] = 1
                r = np.cumsum(inside, dtype=np.int32)[tie_end[p]]
                ranks[col] = r
                const[col] = r.min() == n
        return ranks, const

    def _sorted(self, var: int) -> tuple[np.ndarray, np.ndarray]:
        """For variable ``var``'s series: each time's position in its sorted order, and for
        each position the last position of its tie group (int32; cached when missing values
        make several sample sets)."""
        cache = self._sorts if self.samples.has_missing else {}
        if var not in cache:
            x = self.samples.values[:, var]
            order = np.argsort(x)
            xs = x[order]
            change = np.append(xs[1:] != xs[:-1], True)      # NaNs: each its own group
            ends = np.nonzero(change)[0].astype(np.int32)
            tie_end = ends[np.concatenate(([0], np.cumsum(change[:-1])))]
            position = np.empty(order.size, dtype=np.int32)
            position[order] = np.arange(order.size, dtype=np.int32)
            cache[var] = (position, tie_end)
        return cache[var]


def _partial_corr(corr: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Partial correlation of nodes idx[:, 0], idx[:, 1] given idx[:, 2:], batched."""
    sub = corr[idx[:, :, None], idx[:, None, :]]
    if idx.shape[1] == 2:
        vals = sub[:, 0, 1].copy()
    else:
        szz, szxy = sub[:, 2:, 2:], sub[:, 2:, :2]
        try:
            w = np.linalg.solve(szz, szxy)
        except np.linalg.LinAlgError:  # collinear conditions: least squares, item by item
            w = np.stack([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(szz, szxy)])
        res = sub[:, :2, :2] - np.einsum("bki,bkj->bij", szxy, w)
        # X or Y (almost) a linear function of Z: 1 - R^2 below _DETERMINISTIC. Then X _|_ Y | Z
        # holds trivially and we return val = 0 (tigramite's value there is round-off noise).
        ok = (res[:, 0, 0] > _DETERMINISTIC) & (res[:, 1, 1] > _DETERMINISTIC)
        denom = np.sqrt(np.where(ok, res[:, 0, 0] * res[:, 1, 1], 1.0))
        vals = np.where(ok, res[:, 0, 1] / denom, 0.0)
    return np.clip(vals, -1.0, 1.0)


def _t_pvalues(vals: np.ndarray, dof: int) -> np.ndarray:
    """Two-sided p-value of a correlation with ``dof`` degrees of freedom (tigramite)."""
    exact = np.abs(np.abs(vals) - 1.0) <= sys.float_info.min
    with np.errstate(divide="ignore", invalid="ignore"):
        tval = vals * np.sqrt(dof / (1.0 - vals * vals))
    p = special.stdtr(dof, -np.abs(tval)) * 2  # = stats.t.sf(|t|, dof) * 2, without its overhead
    p[exact] = 0.0
    return p


class GSquared(CITest):
    """G² test for discrete data (tigramite ``Gsquared``, levels inferred per sample set)."""

    name = "gsquared"

    def _build(self, rows: np.ndarray) -> SampleSet:
        n, k = rows.size, self.samples.n_nodes
        codes = np.zeros((n, k), dtype=np.int32)
        levels = np.ones(k, dtype=np.int64)
        for col in range(k):
            x = self.samples.column(col, rows)
            if np.isnan(x).any():
                continue
            uniq, inv = np.unique(x, return_inverse=True)
            codes[:, col] = inv.reshape(-1)
            levels[col] = uniq.size
        return SampleSet(n, levels == 1, None, codes, levels)

    def _compute(self, sset, tests):
        out = []
        for x, y, z in tests:
            if sset.const[x] or sset.const[y]:
                out.append((0.0, 1.0))
                continue
            out.append(_gsquared(sset.codes, sset.levels, x, y,
                                 [c for c in z if not sset.const[c]]))
        return out


def _gsquared(codes: np.ndarray, levels: np.ndarray, x: int, y: int,
              z: list[int]) -> tuple[float, float]:
    n = codes.shape[0]
    nx, ny = int(levels[x]), int(levels[y])
    if z:
        radix = levels[z]
        if np.prod(radix.astype(float)) < 2.0 ** 62:
            mult = np.concatenate([[1], np.cumprod(radix[:-1])]).astype(np.int64)
            zcode = codes[:, z].astype(np.int64) @ mult
            _, strata = np.unique(zcode, return_inverse=True)
        else:
            _, strata = np.unique(codes[:, z], axis=0, return_inverse=True)
        strata = strata.reshape(-1)
        n_strata = int(strata.max()) + 1
    else:
        strata = np.zeros(n, dtype=np.int64)
        n_strata = 1
    flat = (strata * ny + codes[:, y]) * nx + codes[:, x]
    obs = np.bincount(flat, minlength=n_strata * ny * nx).reshape(n_strata, ny, nx).astype(float)
    rows = obs.sum(axis=2)
    cols = obs.sum(axis=1)
    tot = rows.sum(axis=1)
    expected = rows[:, :, None] * cols[:, None, :] / tot[:, None, None]
    g = 2.0 * float(np.sum(special.xlogy(obs, obs) - special.xlogy(obs, expected)))
    zero_rows = (rows == 0).sum(axis=1)
    zero_cols = (cols == 0).sum(axis=1)
    dof = int(np.sum((ny - 1 - zero_rows) * (nx - 1 - zero_cols)))
    dof = max(dof, 1)
    return g, float(stats.chi2.sf(g, dof))


CI_TESTS: dict[str, type[CITest]] = {
    "parcorr": ParCorr,
    "robust_parcorr": RobustParCorr,
    "gsquared": GSquared,
}


def make_ci_test(name: str | type[CITest], samples: LaggedSamples) -> CITest:
    """Instantiate the CI test ``name`` (a registered name or a CITest subclass)."""
    if isinstance(name, type) and issubclass(name, CITest):
        return name(samples)
    if not isinstance(name, str) or name not in CI_TESTS:
        raise ValueError(f"ci_test: expected one of {sorted(CI_TESTS)} or a CITest subclass, "
                         f"got {name!r}")
    return CI_TESTS[name](samples)
