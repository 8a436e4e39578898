"""Conditional-independence tests on the lagged design, matching tigramite's analytic tests.

* ``parcorr``: partial correlation, Student-t p-value with ``n - 2 - |Z|`` degrees of freedom.
* ``robust_parcorr``: the same on per-node normal scores (rank/n with ties given the largest
  rank, clipped to [1e-5, 1 - 1e-5], then the normal quantile).
* ``gsquared``: G² on integer-coded data, chi² p-value with tigramite's degree-of-freedom
  adjustment for empty rows/columns per stratum.

Partial correlation depends only on the correlation matrix of the samples a test uses, so we
build that matrix once per sample set and each test becomes a small dense solve on a submatrix;
many tests are solved in one batched call. Without missing values there is one sample set, built
once over every node. With missing values a test keeps the samples where all its nodes are
observed (tigramite's per-test removal), so values missing at random give nearly one sample set
per distinct node set; each is then built only on the nodes its tests use, and ParCorr's is
*downdated* from one pooled Gram matrix: sums of products over the kept rows = the pooled sums
(missing entries counting 0) minus the sums over the rows this set drops, which only touches the
few dropped rows (exact for sums of products; the means come from the sums the same way), or
sums its kept rows directly when it drops most. RobustParCorr's normal scores depend on which
rows are kept (tigramite ranks each test's array after dropping its missing samples), so its
sets are ranked anew from their kept rows, again only on the nodes needed. ``cells_read``
counts the (sample, node) values read to build moments, the cost unit; ``n_full_builds``
counts moment builds over every node of the design (one pass of n x n_nodes values).

As in tigramite, nodes that are constant on a test's samples are dropped (a constant X or Y
gives val=0, p=1), results are cached independently of the order of Z and of swapping X and Y,
and ``dependent`` means ``p <= alpha``.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from .data import InsufficientSamplesError, LaggedSamples

__all__ = ["CITest", "SampleSet", "Selection", "ParCorr", "RobustParCorr", "GSquared", "make_ci_test", "CI_TESTS"]

Test = tuple[int, int, tuple[int, ...]]
_CHUNK = 1 << 14
_THRES = 1e-5  # tigramite's clip of the uniform scores before the normal quantile
_DETERMINISTIC = 1e-12  # residual variance (in correlation units) treated as exactly zero
_PREFETCH_BATCH = 8192
# With more missingness patterns than this (values missing at random), sample sets are named by
# their node set, whose dropped rows are the union of each node's missing rows (no pass over
# the patterns per test); with fewer (whole blocks missing together) by the patterns they keep,
# so that node sets with the same samples share one set.
_PATTERN_KEYS_MAX = 64


class Selection:
    """The reference rows of one sample set, named by the missingness patterns it keeps
    (``bytes``, :meth:`LaggedSamples.valid_key`) or by its node set (``frozenset``); the
    kept and dropped rows are computed when first asked for."""

    def __init__(self, samples: LaggedSamples, key: bytes | frozenset):
        self.samples, self.key = samples, key
        self._keep: np.ndarray | None = None
        self._drop: np.ndarray | None = None

    def keep(self) -> np.ndarray:
        """(n_ref,) bool mask of the kept rows."""
        if self._keep is None:
            if isinstance(self.key, frozenset):
                self._keep = self.samples.kept_mask(sorted(self.key))
            else:
                self._keep = self.samples.keep_for_key(self.key)
        return self._keep

    def rows(self) -> np.ndarray:
        """Indices of the kept rows."""
        if not self.samples.has_missing:
            return np.arange(self.samples.ref.size)
        return np.flatnonzero(self.keep())

    def drop(self) -> np.ndarray:
        """Indices of the dropped rows."""
        if self._drop is None:
            if not self.samples.has_missing:
                self._drop = np.zeros(0, dtype=np.int64)
            elif isinstance(self.key, frozenset) and self._keep is None:
                self._drop = self.samples.dropped_rows(sorted(self.key))
            else:
                self._drop = np.flatnonzero(~self.keep())
        return self._drop

    @property
    def n(self) -> int:
        if isinstance(self.key, frozenset) or not self.samples.has_missing:
            return int(self.samples.ref.size - self.drop().size)
        return int(np.count_nonzero(self.keep()))


@dataclass
class SampleSet:
    """Moments of one sample set: n, node correlation matrix, which nodes are constant."""

    n: int
    const: np.ndarray          # (n_nodes,) bool
    corr: np.ndarray | None    # (n_nodes, n_nodes) for the correlation-based tests
    codes: np.ndarray | None   # (n, n_nodes) int32 level codes for G²
    levels: np.ndarray | None  # (n_nodes,) number of levels for G²
    # The nodes held, in order, when the set covers only some of them (None: all n_nodes, and
    # every field above is indexed by node); then every field is indexed by position in
    # ``nodes`` and ``local`` maps a node to its position (-1: not held).
    nodes: np.ndarray | None = None
    local: np.ndarray | None = None

    def covers(self, needed: Sequence[int]) -> bool:
        return self.local is None or bool((self.local[list(needed)] >= 0).all())


class CITest:
    """Base class: caching, sample-set bookkeeping and batched evaluation.

    ``run(x, y, z)`` takes node column indices (see :class:`LaggedSamples`) and returns
    ``(val, pval)``; ``prefetch(tests)`` evaluates many uncached tests in one batch.
    A new test subclasses this and implements ``_build(rows) -> SampleSet`` (moments of one
    sample set) and ``_compute(sample_set, tests) -> [(val, pval), ...]``; the class itself can
    then be passed as ``ci_test`` to the discovery functions. A test that can build a set on
    some nodes only overrides ``_build_nodes(selection, nodes)`` as well (a
    :class:`Selection` names the rows), returning a set with ``nodes`` (and ``local``) filled;
    ``_compute`` then sees the tests in positions of ``nodes``. ``_compute_many`` may batch
    the tests of several sets together.
    """

    name = ""

    def __init__(self, samples: LaggedSamples):
        self.samples = samples
        self._sets: dict[bytes, SampleSet] = {}
        self._cache: dict[tuple, tuple[float, float]] = {}
        self.n_computed = 0
        self.n_sets = 0         # sample sets built (a set built again on more nodes counts again)
        self.n_full_builds = 0  # moment builds over every node of the design
        self.cells_read = 0     # (sample, node) values read to build moments: the cost unit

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

    def residual_fraction(self, x: int, z: Sequence[int]) -> float:
        """1 − R² of node ``x`` regressed linearly on nodes ``z``, in the units this test
        correlates (values, or normal scores), over the samples where all of them are observed:
        how much of ``x`` a test conditioned on ``z`` has left to see. 1.0 for an empty ``z``;
        0.0 for an ``x`` constant there. Only the correlation-based tests have it."""
        raise NotImplementedError(f"{self.name or type(self).__name__}: no residual_fraction "
                                  "(a partial-correlation test has one)")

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

    def _sample_set(self, key: bytes | frozenset, tests: list[Test]) -> SampleSet:
        """The sample set named by ``key``, holding at least the nodes of ``tests``. With
        missing values the first build holds only those nodes; a later group of tests on the
        same set that needs more gets it rebuilt on every node (so at most two builds)."""
        ckey = key
        if isinstance(key, bytes) and len(key) > 16:
            ckey = hashlib.blake2b(key, digest_size=16).digest()
        s = self._sets.get(ckey)
        needed = {c for x, y, z in tests for c in (x, y, *z)}
        if s is not None and s.covers(needed):
            return s
        if s is None and self.samples.has_missing:
            nodes = np.array(sorted(needed), dtype=np.int64)
        else:
            nodes = np.arange(self.samples.n_nodes)
        s = self._build_nodes(Selection(self.samples, key), nodes)
        self.n_sets += 1
        self._sets[ckey] = s
        return s

    def _build_nodes(self, sel: Selection, nodes: np.ndarray) -> SampleSet:
        """Moments of the sample set ``sel`` on (at least) ``nodes``; by default on all nodes."""
        rows = sel.rows()
        self.n_full_builds += 1
        self.cells_read += rows.size * self.samples.n_nodes
        return self._build(rows)

    def _set_key(self, nodes: tuple[int, ...]) -> bytes | frozenset:
        """The name of the sample set of a test on ``nodes`` (see ``_PATTERN_KEYS_MAX``)."""
        smp = self.samples
        if smp.has_missing and len(smp.patterns) > _PATTERN_KEYS_MAX:
            return frozenset(nodes)
        return smp.valid_key(nodes)

    def _evaluate(self, tests: list[Test], keys: list[tuple]) -> None:
        groups: dict[bytes | frozenset, list[int]] = {}
        for t, (x, y, z) in enumerate(tests):
            groups.setdefault(self._set_key((x, y) + z), []).append(t)
        work = []
        for gkey, members in groups.items():
            group = [tests[t] for t in members]
            sset = self._sample_set(gkey, group)
            if sset.local is not None:
                loc = sset.local.tolist()
                group = [(loc[x], loc[y], tuple(loc[c] for c in z)) for x, y, z in group]
            work.append((sset, group))
        outs = self._compute_many(work)
        for members, out in zip(groups.values(), outs):
            for t, res in zip(members, out):
                self._cache[keys[t]] = res
        self.n_computed += len(tests)

    def _compute_many(self, work: list[tuple[SampleSet, list[Test]]]) -> list[list[tuple[float, float]]]:
        """``_compute`` for the tests of several sets: one result list per (set, tests)."""
        return [self._compute(sset, tests) for sset, tests in work]

    def _check_dof(self, n: int, dim: int, test: Test, sset: SampleSet | None = None) -> None:
        if n - dim < 1:
            x, y, z = test
            if sset is not None and sset.nodes is not None:
                x, y = int(sset.nodes[x]), int(sset.nodes[y])
            name = self.samples.node_name
            raise InsufficientSamplesError(
                f"{self.name}: test {name(x)} _|_ {name(y)} | {len(z)} conditions has "
                f"{n} samples, needs more than {dim}")

    def _build(self, rows: np.ndarray) -> SampleSet:
        raise NotImplementedError

    def _compute(self, sset: SampleSet, tests: list[Test]) -> list[tuple[float, float]]:
        raise NotImplementedError


def _held(nodes: np.ndarray, n_nodes: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(nodes, local) for a set on ``nodes``; (None, None) when that is every node in order."""
    if nodes.size == n_nodes:
        return None, None
    local = np.full(n_nodes, -1, dtype=np.int64)
    local[nodes] = np.arange(nodes.size)
    return nodes, local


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
        const = self._constant(gram, total, n, np.arange(k), lambda: rows)
        return SampleSet(n, const, _corr_from_gram(gram, total, n), None, None)

    def _constant(self, gram, total, n, nodes, rows) -> np.ndarray:
        """Which of ``nodes`` are constant on the set: variance ~0, then confirmed exactly on
        the set's rows (``rows()`` gives them)."""
        mean = total / n
        var = gram.diagonal() / n - mean * mean
        const = np.zeros(nodes.size, dtype=bool)
        if getattr(self, "_scale", None) is None:
            self._scale = 1e-10 * (np.tile(np.abs(self.samples.shift), self.samples.n_lags) ** 2 + 1.0)
        suspects = np.flatnonzero(var <= self._scale[nodes])
        if suspects.size:
            r = rows()
            for c in suspects:
                x = self.samples.column(int(nodes[c]), r)
                const[c] = not np.isnan(x).any() and x.min() == x.max()
        return const

    def _build_nodes(self, sel, nodes):
        smp = self.samples
        if not smp.has_missing:
            return super()._build_nodes(sel, nodes)
        n, drop = sel.n, sel.drop()
        if drop.size < n:
            # downdate: pooled sums (missing entries count 0) minus those of the dropped rows
            gz, tz = self._pooled()
            g_drop, t_drop = _moments(smp, drop, nodes, zero_missing=True)
            gram = gz[nodes[:, None], nodes[None, :]] - g_drop
            total = tz[nodes] - t_drop
            self.cells_read += drop.size * nodes.size
        else:
            gram, total = _moments(smp, sel.rows(), nodes)
            self.cells_read += n * nodes.size
        const = self._constant(gram, total, n, nodes, sel.rows)
        held, local = _held(nodes, smp.n_nodes)
        return SampleSet(n, const, _corr_from_gram(gram, total, n), None, None, held, local)

    def _pooled(self) -> tuple[np.ndarray, np.ndarray]:
        """Sums of products and sums of every node over all reference rows, missing entries
        counting 0 (one pass over the design, the only full build with missing values)."""
        if getattr(self, "_pooled_sums", None) is None:
            rows = np.arange(self.samples.ref.size)
            k = self.samples.n_nodes
            gram, total = np.zeros((k, k)), np.zeros(k)
            for start in range(0, rows.size, _CHUNK):
                b = self.samples.block(rows[start:start + _CHUNK])
                np.nan_to_num(b, copy=False, nan=0.0)
                gram += b.T @ b
                total += b.sum(axis=0)
            self._pooled_sums = gram, total
            self.n_full_builds += 1
            self.cells_read += rows.size * k
        return self._pooled_sums

    def residual_fraction(self, x: int, z: Sequence[int]) -> float:
        z = [c for c in dict.fromkeys(z) if c != x]
        if not z:
            return 1.0
        sset = self._sample_set(self._set_key((x, *z)), [(x, x, tuple(z))])
        loc = (lambda c: c) if sset.local is None else (lambda c: int(sset.local[c]))
        if sset.const[loc(x)]:
            return 0.0
        zi = [loc(c) for c in z if not sset.const[loc(c)]]
        if not zi:
            return 1.0
        r = sset.corr[loc(x), zi]
        w = np.linalg.lstsq(sset.corr[np.ix_(zi, zi)], r, rcond=None)[0]
        return float(np.clip(1.0 - r @ w, 0.0, 1.0))

    def _compute(self, sset, tests):
        return self._compute_many([(sset, tests)])[0]

    def _compute_many(self, work):
        """Tests of many sets solved together, one batched solve per condition-set size."""
        results: list[list] = [[None] * len(tests) for _, tests in work]
        by_dim: dict[int, dict[int, list[tuple[int, list[int]]]]] = {}
        for s, (sset, tests) in enumerate(work):
            const = sset.const.tolist()
            for t, (x, y, z) in enumerate(tests):
                if const[x] or const[y]:
                    results[s][t] = (0.0, 1.0)
                    continue
                nodes = [x, y] + [c for c in z if not const[c]]
                self._check_dof(sset.n, len(nodes), (x, y, z), sset)
                by_dim.setdefault(len(nodes), {}).setdefault(s, []).append((t, nodes))
        for dim, per_set in by_dim.items():
            subs, dof, where = [], [], []
            for s, items in per_set.items():
                idx = np.array([nodes for _, nodes in items])
                corr = work[s][0].corr
                subs.append(corr[idx[:, :, None], idx[:, None, :]])
                dof.append(np.full(len(items), work[s][0].n - dim))
                where += [(s, t) for t, _ in items]
            vals = _partial_corr(np.concatenate(subs) if len(subs) > 1 else subs[0])
            pvals = _t_pvalues(vals, np.concatenate(dof) if len(dof) > 1 else dof[0])
            for (s, t), v, p in zip(where, vals.tolist(), pvals.tolist()):
                results[s][t] = (v, p)
        return results


class RobustParCorr(ParCorr):
    """Partial correlation of normal scores (tigramite ``RobustParCorr``, analytic)."""

    name = "robust_parcorr"

    def __init__(self, samples: LaggedSamples):
        super().__init__(samples)
        self._sorts: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        self._tables: dict[int, np.ndarray] = {}

    def _build(self, rows: np.ndarray) -> SampleSet:
        ranks, const = self._ranks(rows)
        return self._from_ranks(ranks, const, None)

    def _build_nodes(self, sel, nodes):
        smp = self.samples
        if not smp.has_missing or nodes.size == smp.n_nodes:
            return CITest._build_nodes(self, sel, nodes)  # every node: ParCorr's would downdate
        # the scores depend on which rows are kept, so no downdate: rank the kept rows of
        # the needed nodes only (one cumulative count per node over its variable's sort)
        rows = sel.rows()
        t0 = smp.ref[rows]
        ranks = np.empty((nodes.size, rows.size), dtype=np.int32)
        for c, col in enumerate(nodes.tolist()):
            ranks[c] = self._rank(col, t0)
        self.cells_read += rows.size * nodes.size
        return self._from_ranks(ranks, ranks.min(axis=1) == rows.size, nodes)

    def _from_ranks(self, ranks: np.ndarray, const: np.ndarray,
                    nodes: np.ndarray | None) -> SampleSet:
        """Set of normal scores from ranks (len(nodes), n): the score of a sample depends only
        on its rank r, score = table[r - 1]."""
        k, n = ranks.shape
        table = self._table(n)
        gram = np.zeros((k, k))
        total = np.zeros(k)
        for start in range(0, n, _CHUNK):
            b = np.take(table, ranks[:, start:start + _CHUNK])
            gram += b @ b.T
            total += b.sum(axis=1)
        held, local = (None, None) if nodes is None else _held(nodes, self.samples.n_nodes)
        return SampleSet(n, const, _corr_from_gram(gram, total, n), None, None, held, local)

    def _table(self, n: int) -> np.ndarray:
        """Normal score of rank r (1..n) at index r, tigramite's transform: u = r / n, clipped
        to [1e-5, 1 - 1e-5], then the normal quantile (computed for the lower half and
        mirrored, Φ⁻¹(1 - u) = -Φ⁻¹(u); index 0 unused). Kept for a few recent n."""
        table = self._tables.get(n)
        if table is None:
            u = np.linspace(1.0 / n, 1.0, n)
            u[u == 0.0] = _THRES
            u[u == 1.0] = 1.0 - _THRES
            table = np.empty(n + 1)
            table[0] = 0.0
            half = n // 2
            table[1:half + 1] = special.ndtri(u[:half])
            table[half + 1:n] = -table[n - half - 1:0:-1]   # rank r > n/2 mirrors rank n - r
            table[n] = special.ndtri(u[n - 1])
            if len(self._tables) >= 64:
                self._tables.clear()
            self._tables[n] = table
        return table

    def _rank(self, col: int, t0: np.ndarray) -> np.ndarray:
        """(n,) int32 ranks of node ``col`` over the samples at reference times ``t0`` (all
        observed there), ties given the largest rank: the number of these samples up to the
        end of its tie group in its variable's sorted order (a cumulative count, no sort)."""
        lag, var = divmod(col, self.samples.n_vars)
        position, tie_end = self._sorted(var)
        p = np.take(position, t0 - lag)
        inside = np.zeros(position.size, dtype=bool)
        inside[p] = True
        count = np.cumsum(inside, dtype=np.int32)
        return np.take(count, p if tie_end is None else np.take(tie_end, p))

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
        for col in range(k):
            if not absent[col]:
                ranks[col] = r = self._rank(col, t0)
                const[col] = r.min() == n
        return ranks, const

    def _sorted(self, var: int) -> tuple[np.ndarray, np.ndarray]:
        """For variable ``var``'s series: each time's position in its sorted order, and for
        each position the last position of its tie group (int32; None when there are no
        ties; cached when missing values make several sample sets)."""
        cache = self._sorts if self.samples.has_missing else {}
        if var not in cache:
            x = self.samples.values[:, var]
            order = np.argsort(x)
            xs = x[order]
            change = np.append(xs[1:] != xs[:-1], True)      # NaNs: each its own group
            ends = np.nonzero(change)[0].astype(np.int32)
            tie_end = ends[np.concatenate(([0], np.cumsum(change[:-1])))]
            if change.all():
                tie_end = None
            position = np.empty(order.size, dtype=np.int32)
            position[order] = np.arange(order.size, dtype=np.int32)
            cache[var] = (position, tie_end)
        return cache[var]


def _moments(smp: LaggedSamples, rows: np.ndarray, nodes: np.ndarray,
             zero_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Sums of products and sums of ``nodes`` (shifted) over ``rows``, in chunks; missing
    entries count 0 with ``zero_missing``."""
    if rows.size <= _CHUNK:
        b = smp.gather(rows, nodes, zero_missing)
        return b.T @ b, b.sum(axis=0)
    k = nodes.size
    gram, total = np.zeros((k, k)), np.zeros(k)
    for start in range(0, rows.size, _CHUNK):
        b = smp.gather(rows[start:start + _CHUNK], nodes, zero_missing)
        gram += b.T @ b
        total += b.sum(axis=0)
    return gram, total


def _partial_corr(sub: np.ndarray) -> np.ndarray:
    """Partial correlation of nodes 0 and 1 given nodes 2.. from correlation submatrices
    (batch, dim, dim), batched."""
    if sub.shape[1] == 2:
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


def _t_pvalues(vals: np.ndarray, dof: int | np.ndarray) -> np.ndarray:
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

    def _build(self, rows: np.ndarray, nodes: np.ndarray | None = None) -> SampleSet:
        k = self.samples.n_nodes
        cols = np.arange(k) if nodes is None else nodes
        n = rows.size
        codes = np.zeros((n, cols.size), dtype=np.int32)
        levels = np.ones(cols.size, dtype=np.int64)
        for c, col in enumerate(cols.tolist()):
            x = self.samples.column(col, rows)
            if np.isnan(x).any():
                continue
            uniq, inv = np.unique(x, return_inverse=True)
            codes[:, c] = inv.reshape(-1)
            levels[c] = uniq.size
        held, local = (None, None) if nodes is None else _held(nodes, k)
        return SampleSet(n, levels == 1, None, codes, levels, held, local)

    def _build_nodes(self, sel, nodes):
        if not self.samples.has_missing:
            return super()._build_nodes(sel, nodes)
        rows = sel.rows()
        self.cells_read += rows.size * nodes.size
        if nodes.size == self.samples.n_nodes:
            self.n_full_builds += 1
        return self._build(rows, nodes)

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
