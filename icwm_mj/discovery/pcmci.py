"""PCMCI+ (Runge 2020) and time-series PC, reproducing tigramite 5.2's ``run_pcmciplus`` and
``run_pcalg`` decision for decision.

The control flow below follows tigramite's order exactly (PC1 lagged-parent selection with
``max_combinations``, the MCI skeleton over contemporaneous condition subsets, the majority /
conservative collider rule over all neighbour subsets, then Meek rules R1-R3 with conflict
marking), so graphs, ``p_matrix`` and ``val_matrix`` match tigramite's. The speed comes from
the CI tests (:mod:`.ci_tests`): tests a phase will need are evaluated in batches before the
sequential logic consumes them from the cache, which changes no decision.

Result dict (tigramite's keys): ``graph`` (N, N, tau_max+1) of '-->', '<--', 'o-o', 'x-x', '';
``val_matrix`` and ``p_matrix`` (N, N, tau_max+1); ``sepsets``; ``ambiguous_triples``;
``conf_matrix`` (None). Added: ``var_names``, ``n_samples`` (samples per test without missing
values), ``ci_test``, ``pc_alpha``, ``alpha_level``, ``tau_max``, ``n_tests`` (distinct CI
tests computed), ``ci_cost`` (sample sets built, full-design builds, values read, missingness
patterns; see :mod:`.ci_tests`) and, from :func:`pcmciplus` only, ``lagged_parents``: ``{j: [(i, -tau), ...]}``, the
lagged parents PC1 (step 1) kept for each variable j, strongest first (by the smallest |statistic|
over its tests), which are the MCI conditions of the later phases (tigramite's ``_run_pc_stable``
result, before any contemporaneous step). ``graph[i, j, tau]`` describes ``x_i(t - tau) -> x_j(t)``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from copy import deepcopy
from typing import NamedTuple

import numpy as np
from tqdm.auto import tqdm

from .ci_tests import CITest, make_ci_test
from .data import DiscoveryInputError, LaggedSamples, as_episodes, check_var_names

__all__ = ["pcmciplus", "lagged_pc"]

Node = tuple[int, int]  # (variable, -lag), tigramite's convention
_VALID_TYPES = ("o-o", "o?o", "-->", "-?>", "<--", "<?-")
_PREFETCH_CAP = 512
_COLLIDER_BATCH = 8192  # collider-phase tests evaluated per batch


class MciConditions(NamedTuple):
    """What the MCI condition set of a test X -> Y is built from (tigramite's ``_run_pcalg_test``):
    Y's lagged parents (at most ``max_conds_py``) and X's shifted by the link's lag (at most
    ``max_conds_px``, or ``max_conds_px_lagged`` for a lagged link when set). ``lagged_parents``
    None (time-series PC) means no MCI conditions. ``px_own_past_when_determined``: see
    :func:`pcmciplus`."""

    lagged_parents: dict[int, list[Node]] | None
    max_conds_py: int = 0
    max_conds_px: int = 0
    max_conds_px_lagged: int | None = None
    px_own_past_when_determined: float | None = None


NO_MCI = MciConditions(None)


def _reverse_link(link: str) -> str:
    if link == "":
        return ""
    left = "<" if link[2] == ">" else link[2]
    right = ">" if link[0] == "<" else link[0]
    return left + link[1] + right


def _has_contemp_cycle(links: dict) -> bool:
    path, visited = set(), set()

    def visit(v):
        if v in visited:
            return False
        visited.add(v)
        path.add(v)
        for (i, tau), kind in links.get(v, {}).items():
            if tau == 0 and kind in ("-->", "-?>") and (i in path or visit(i)):
                return True
        path.remove(v)
        return False

    return any(visit(v) for v in links)


def _int_or_none(value, field: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{field}: expected an int or None, got {value!r}")
    if value < 0:
        raise ValueError(f"{field}: must be >= 0, got {value}")
    return int(value)


class _Engine:
    """One discovery run: the CI test, link bookkeeping and the phases of PCMCI+ / PC."""

    def __init__(self, ci: CITest, n_vars: int, progress: bool):
        self.ci = ci
        self.N = n_vars
        # no tqdm object at all without progress: creating one starts its monitor thread
        self.bar = tqdm(desc="discovery", unit=" tests", delay=1.0, mininterval=1.0,
                        leave=False) if progress else None
        self._calls = 0
        # node (var, -lag) -> column lag * N + var of the lagged design
        self._col = {(v, -lag): lag * n_vars + v
                     for lag in range(ci.samples.n_lags) for v in range(n_vars)}
        self._determined: dict[tuple, bool] = {}

    def close(self):
        if self.bar is not None:
            self.bar.update(self._calls % 256)
            self.bar.close()

    # -- CI tests on nodes ---------------------------------------------------------------
    def _spec(self, x: Node, y: Node, z: Sequence[Node]):
        col = self._col
        return col[x], col[y], [col[n] for n in z]

    def run_test(self, x: Node, y: Node, z: Sequence[Node], alpha: float):
        val, pval = self.ci.run(*self._spec(x, y, z))
        self.count(1)
        return val, pval, pval <= alpha

    def describe(self, phase: str):
        if self.bar is not None:
            self.bar.set_description(phase)

    def count(self, n: int):
        """Advance the progress bar by n tests (in steps of 256, to keep it cheap)."""
        before = self._calls
        self._calls += n
        step = self._calls // 256 - before // 256
        if step and self.bar is not None:
            self.bar.update(256 * step)

    def prefetch(self, specs):
        self.ci.prefetch(self._spec(x, y, z) for x, y, z in specs)

    # -- link assumptions ----------------------------------------------------------------
    def link_assumptions(self, link_assumptions, tau_min: int, tau_max: int,
                         remove_contemp: bool = False) -> dict:
        N = self.N
        if link_assumptions is None:
            la = {j: {} for j in range(N)}
            for j in range(N):
                for i in range(N):
                    for lag in range(tau_min, tau_max + 1):
                        if not (i == j and lag == 0):
                            la[j][(i, -lag)] = "o?o" if lag == 0 else "-?>"
        else:
            if not isinstance(link_assumptions, dict):
                raise TypeError("link_assumptions: expected a dict {j: {(i, -tau): type}}")
            la = deepcopy(link_assumptions)
            if remove_contemp:
                la = {j: {k: v for k, v in la[j].items() if k[1] != 0} for j in la}
        if set(la) != set(range(N)):
            raise DiscoveryInputError(
                f"link_assumptions: needs keys for all variables 0..{N - 1}")
        for j in range(N):
            for link in list(la[j]):
                i, tau = link
                kind = la[j][link]
                if not (isinstance(kind, str) and kind in _VALID_TYPES):
                    raise DiscoveryInputError(
                        f"link_assumptions[{j}][{link}]: type {kind!r} not in {_VALID_TYPES}")
                if not (0 <= i < N) or not (-tau_max <= tau <= -tau_min):
                    raise DiscoveryInputError(
                        f"link_assumptions[{j}][{link}]: link outside variables 0..{N - 1} "
                        f"and lags [{tau_min}, {tau_max}]")
                if tau == 0:
                    if (j, 0) in la[i]:
                        if kind != _reverse_link(la[i][(j, 0)]):
                            raise DiscoveryInputError(
                                f"link_assumptions: inconsistent links for indices {i} - {j}")
                    else:
                        la[i][(j, 0)] = _reverse_link(kind)
                else:
                    la[j][link] = "-" + kind[1] + ">"
        if _has_contemp_cycle(la):
            raise DiscoveryInputError("link_assumptions: contemporaneous cycle(s)")
        return la

    def graph_from_links(self, links: dict, tau_max: int) -> np.ndarray:
        graph = np.zeros((self.N, self.N, tau_max + 1), dtype="<U3")
        for j in range(self.N):
            for (i, tau), kind in links[j].items():
                graph[i, j, abs(tau)] = kind
        return graph

    # -- step 1: PC1 lagged-parent selection (tigramite run_pc_stable) ---------------------
    def pc1(self, link_assumptions, tau_min, tau_max, pc_alpha, max_conds_dim,
            max_combinations, own_past=False):
        N = self.N
        tau_min = max(1, tau_min)
        la = self.link_assumptions(link_assumptions, tau_min, tau_max, remove_contemp=True)
        if max_conds_dim is None:
            max_conds_dim = N * (tau_max - tau_min + 1)
        parents, val_min, pval_max, val_dict = {}, {}, {}, {}
        for j in range(N):
            parents[j] = [itau for itau, kind in la[j].items()
                          if itau != (j, 0) and kind not in ("<--", "<?-")]
            val_min[j] = {}
            pval_max[j] = {p: None for p in parents[j]}
            val_dict[j] = {p: None for p in parents[j]}
        active = set(range(N))
        self.describe("PCMCI+ step 1 (PC1)")
        for conds_dim in range(max_conds_dim + 1):
            active = {j for j in active if len(parents[j]) - 1 >= conds_dim}
            if not active:
                break
            specs = []
            for j in sorted(active):
                for par in parents[j]:
                    if la[j][par] != "-->":
                        fixed, others = self._pc1_others(parents[j], par, j, own_past)
                        specs.append((par, (j, 0), fixed + tuple(others[:conds_dim])))
            self.prefetch(specs)
            for j in sorted(active):
                nonsig = []
                for par in parents[j]:
                    fixed, others = self._pc1_others(parents[j], par, j, own_past)
                    for comb_index, z in enumerate(fixed + c for c in itertools.combinations(others, conds_dim)):
                        if comb_index >= max_combinations:
                            break
                        if la[j][par] == "-->":
                            val, pval, dependent = 1.0, 0.0, True
                        else:
                            val, pval, dependent = self.run_test(par, (j, 0), z, pc_alpha)
                        val_min[j][par] = min(np.abs(val), val_min[j].get(par, float("inf")))
                        if pval_max[j][par] is None or pval > pval_max[j][par]:
                            pval_max[j][par] = pval
                            val_dict[j][par] = val
                        if not dependent:
                            nonsig.append(par)
                            break
                for par in nonsig:
                    del val_min[j][par]
                absv = {k: np.abs(v) for k, v in val_min[j].items()}
                parents[j] = sorted(absv, key=absv.get, reverse=True)
        p_matrix = np.ones((N, N, tau_max + 1))
        val_matrix = np.zeros((N, N, tau_max + 1))
        for j in range(N):
            for (k, tau), v in pval_max[j].items():
                p_matrix[k, j, abs(tau)] = v
            for (k, tau), v in val_dict[j].items():
                val_matrix[k, j, abs(tau)] = v
        return parents, p_matrix, val_matrix

    @staticmethod
    def _pc1_others(parents: list, par, j: int, own_past: bool) -> tuple[tuple, list]:
        """PC1's conditions for testing ``par -> j``: ``(always, candidates)``. With ``own_past``
        Y's own lag-1 node, while it is still a candidate parent, is in every condition set of
        the other parents (and is not counted in the set's size)."""
        own = (j, -1)
        if own_past and par != own and own in parents:
            return (own,), [p for p in parents if p not in (par, own)]
        return (), [p for p in parents if p != par]

    # -- adjacency helpers -----------------------------------------------------------------
    @staticmethod
    def adj(graph, include_conflicts=True, sort_by=None, contemp=False) -> dict:
        N = graph.shape[0]
        out = {}
        for j in range(N):
            g = graph[:, j, :]
            ok = g != ""
            if not include_conflicts:
                ok &= (g != "x-x") & (g != "x?x")
            where = np.where(ok)
            out[j] = list(zip(where[0].tolist(), (-where[1]).tolist()))
        if sort_by is not None:
            for j in range(N):
                present = set(out[j])
                absv = {k: np.abs(sort_by[j][k]) for k in sort_by[j] if k in present}
                out[j] = sorted(absv, key=absv.get, reverse=True)
        if contemp:
            for j in range(N):
                out[j] = [a for a in out[j] if a[1] == 0]
        return out

    @staticmethod
    def remaining_pairs(graph, adjt, tau_min, tau_max, p):
        N = graph.shape[0]
        pairs = []
        for i in range(N):
            for j in range(N):
                for abstau in range(tau_min, tau_max + 1):
                    if graph[i, j, abstau] != "" and sum(
                            1 for a in adjt[j] if a != (i, -abstau)) >= p:
                        pairs.append((i, j, abstau))
        return pairs

    # -- MCI conditions and tests of the PC phases (tigramite _run_pcalg_test) --------------
    def mci_parents(self, i, abstau, j, mci: MciConditions) -> list[Node]:
        """The MCI conditions of x_i(t-abstau) -> x_j(t) beyond S: Y's lagged parents (without
        X), then X's lagged parents shifted by abstau (without those already listed)."""
        parents = mci.lagged_parents
        if parents is None:
            return []
        conds_y = parents[j][:mci.max_conds_py]
        if abstau == 0 or mci.max_conds_px_lagged is None:
            conds_x = parents[i][:mci.max_conds_px]
        else:
            conds_x = parents[i][:mci.max_conds_px_lagged]
        if mci.px_own_past_when_determined is not None and self.determined(i, conds_x, mci):
            conds_x = [(k, kt) for k, kt in conds_x if k == i]
        z = [node for node in conds_y if node != (i, -abstau)]
        z += [node for node in ((k, -abstau + kt) for k, kt in conds_x) if node not in z]
        return z

    def determined(self, i: int, conds_x: list[Node], mci: MciConditions) -> bool:
        """Whether X's lagged parents ``conds_x`` determine x_i (1 − R² of x_i(t) on them at
        most ``mci.px_own_past_when_determined``; cached per parent list)."""
        key = (i, tuple(conds_x))
        if key not in self._determined:
            frac = self.ci.residual_fraction(self._col[(i, 0)], [self._col[n] for n in conds_x]) \
                if conds_x else 1.0
            self._determined[key] = frac <= mci.px_own_past_when_determined
        return self._determined[key]

    @staticmethod
    def with_parents(S, parents: list) -> list:
        """Conditions S followed by the MCI parents not in S (tigramite's order)."""
        z = list(S)
        return z + [node for node in parents if node not in z]

    def conditions(self, i, abstau, j, S, mci: MciConditions) -> list[Node]:
        return self.with_parents(S, self.mci_parents(i, abstau, j, mci))

    def pcalg_test(self, graph, i, abstau, j, S, mci: MciConditions, alpha):
        z = self.conditions(i, abstau, j, S, mci)
        link = graph[i, j, abstau]
        if link != "" and link[1] == "-":
            return 1.0, 0.0, True
        return self.run_test((i, -abstau), (j, 0), z, alpha)

    # -- step 2: skeleton (tigramite _pcalg_skeleton) --------------------------------------
    def skeleton(self, graph, *, mci: MciConditions, contemp_mode: bool, pc_alpha: float, tau_min: int,
                 tau_max: int, max_conds_dim: int, max_combinations: float):
        """Remove links whose endpoints some condition set S (|S| = 0, 1, ...) separates;
        ``contemp_mode`` (PCMCI+) takes S among contemporaneous adjacencies only."""
        N = self.N
        graph[range(N), range(N), 0] = ""
        adjt = self.adj(graph, contemp=contemp_mode)
        val_matrix = np.zeros((N, N, tau_max + 1))
        val_min, pval_max = {}, {}
        for j in range(N):
            where = np.where(graph[:, j, :] != "")
            links = [(int(a), -int(b)) for a, b in zip(*where)]
            val_min[j] = {k: np.inf for k in links}
            pval_max[j] = {k: 0.0 for k in links}
        p_matrix = np.zeros((N, N, tau_max + 1))
        p_matrix[graph == ""] = 1.0
        sepsets = {((i, -tau), j): [] for tau in range(tau_min, tau_max + 1)
                   for i in range(N) for j in range(N)}
        p = 0
        while True:
            pairs = self.remaining_pairs(graph, adjt, tau_min, tau_max, p)
            if not pairs or p > max_conds_dim:
                break
            self.describe(f"skeleton, |S|={p}")
            conds_of = {}
            tested, specs = [], []
            for i, j, abstau in pairs:
                conds = list(itertools.combinations(
                    [(k, tk) for (k, tk) in adjt[j] if not (k == i and tk == -abstau)], p))
                conds_of[(i, j, abstau)] = conds
                if conds and graph[i, j, abstau][1] != "-":
                    tested.append((i, j, abstau))
                    specs.append(((i, -abstau), (j, 0),
                                  self.conditions(i, abstau, j, conds[0], mci)))
            # Batch the first condition set of every pair, then (speculatively, in one more
            # batch) the next ones of the pairs the first set did not separate.
            first = self.ci.run_many([self._spec(*spec) for spec in specs])
            cap = int(min(_PREFETCH_CAP, max_combinations))
            self.prefetch(
                ((i, -abstau), (j, 0), self.conditions(i, abstau, j, S, mci))
                for (i, j, abstau), (_, pval) in zip(tested, first) if pval <= pc_alpha
                for S in conds_of[(i, j, abstau)][1:1 + cap])
            for i, j, abstau in pairs:
                if graph[i, j, abstau] == "":
                    continue
                conds = conds_of[(i, j, abstau)]
                for q, S in enumerate(conds):
                    if q > max_combinations:
                        break
                    if q > cap and q % cap == 1 and graph[i, j, abstau][1] != "-":
                        self.prefetch(((i, -abstau), (j, 0), self.conditions(i, abstau, j, s, mci))
                                      for s in conds[q:q + cap])
                    val, pval, dependent = self.pcalg_test(graph, i, abstau, j, S, mci, pc_alpha)
                    key = (i, -abstau)
                    val_min[j][key] = min(np.abs(val), val_min[j].get(key))
                    pval_max[j][key] = max(pval, pval_max[j].get(key))
                    if pval >= p_matrix[i, j, abstau]:
                        p_matrix[i, j, abstau] = pval
                        val_matrix[i, j, abstau] = val
                    if not dependent:
                        if abstau == 0:
                            graph[i, j, 0] = graph[j, i, 0] = ""
                            sepsets[((i, 0), j)] = sepsets[((j, 0), i)] = list(S)
                            p_matrix[j, i, 0] = p_matrix[i, j, 0]
                        else:
                            graph[i, j, abstau] = ""
                            sepsets[((i, -abstau), j)] = list(S)
                        break
            p += 1
            adjt = self.adj(graph, sort_by=val_min, contemp=contemp_mode)
        return graph, sepsets, p_matrix, val_matrix

    # -- step 3: colliders (tigramite _pcalg_colliders) ------------------------------------
    def unshielded_triples(self, graph):
        adjt = self.adj(graph, include_conflicts=False)
        triples = []
        for j in range(self.N):
            for (k, tauk) in adjt[j]:
                if tauk == 0 and graph[k, j, 0] == "o-o":
                    for (i, taui) in adjt[k]:
                        if ((i, taui) != (j, 0) and graph[i, j, abs(taui)] == ""
                                and graph[i, k, abs(taui)] in ("o-o", "-->")):
                            triples.append(((i, taui), k, j))
        return triples

    def colliders(self, graph, sepsets, *, mci: MciConditions, contemp_mode: bool, pc_alpha: float,
                  rule: str | None, conflict_resolution: bool):
        for i, j, tau in zip(*np.where(graph != "")):
            if graph[i, j, tau][1] != "-":
                raise RuntimeError("middle mark '?' left in the graph")
        triples = self.unshielded_triples(graph)
        v_structures, ambiguous = [], []
        if rule is None or rule == "none":
            for t in triples:
                (i, tau), k, j = t
                if (k, 0) not in sepsets[((i, tau), j)]:
                    v_structures.append(t)
        else:
            def subsets(s):
                if len(s) == 0:
                    return []
                out = set()
                for card in range(len(s) + 1):
                    out.update(itertools.combinations(s, card))
                return list(out)

            adjt = self.adj(graph, contemp=contemp_mode)
            self.describe("collider phase")
            # The tests of different triples are independent (the graph is not changed until
            # all triples are decided), so they are evaluated in batches across triples.
            batch, n_batch = [], 0

            def decide(t, subs, results):
                (i, tau), k, j = t
                seps = [S for S, (_, pval) in zip(subs, results) if not pval <= pc_alpha]
                if seps:
                    fraction = np.sum([(k, 0) in S for S in seps]) / float(len(seps))
                if rule == "conservative":
                    collider = bool(seps) and fraction == 0
                    noncollider = bool(seps) and fraction == 1
                elif rule == "majority":
                    collider = bool(seps) and fraction < 0.5
                    noncollider = bool(seps) and fraction > 0.5
                else:
                    raise ValueError(f"contemp_collider_rule: unknown rule {rule!r}")
                if collider:
                    v_structures.append(t)
                    if (k, 0) in sepsets[((i, tau), j)]:
                        sepsets[((i, tau), j)].remove((k, 0))
                    if tau == 0 and (k, 0) in sepsets[((j, tau), i)]:
                        sepsets[((j, tau), i)].remove((k, 0))
                elif noncollider:
                    if (k, 0) not in sepsets[((i, tau), j)]:
                        sepsets[((i, tau), j)].append((k, 0))
                    if tau == 0 and (k, 0) not in sepsets[((j, tau), i)]:
                        sepsets[((j, tau), i)].append((k, 0))
                else:
                    ambiguous.append(t)

            def flush():
                results = self.ci.run_many([spec for *_, specs in batch for spec in specs])
                start = 0
                for t, subs, specs in batch:
                    decide(t, subs, results[start:start + len(specs)])
                    start += len(specs)
                self.count(len(results))
                batch.clear()

            for t in triples:
                (i, tau), k, j = t
                subs = subsets([(m, tm) for (m, tm) in adjt[j] if not (m == i and tau == tm)])
                if tau == 0:
                    subs += subsets([(m, tm) for (m, tm) in adjt[i] if not (m == j and tm == 0)])
                subs = list(dict.fromkeys(subs))  # dedupe (ordered) subsets, as tigramite
                # graph[i, j, |tau|] is '' for an unshielded triple, so every subset is tested
                parents = self.mci_parents(i, abs(tau), j, mci)   # once per triple
                specs = [self._spec((i, tau), (j, 0), self.with_parents(S, parents)) for S in subs]
                batch.append((t, subs, specs))
                n_batch += len(specs)
                if n_batch >= _COLLIDER_BATCH:
                    flush()
                    n_batch = 0
            flush()
        oriented = []
        for (i, tau), k, j in v_structures:
            if (k, j) not in oriented and (j, k) not in oriented:
                graph[k, j, 0] = "<--"
                graph[j, k, 0] = "-->"
                oriented.append((j, k))
            if conflict_resolution and (k, j) in oriented:
                graph[j, k, 0] = graph[k, j, 0] = "x-x"
            if tau == 0:
                if (i, k) not in oriented and (k, i) not in oriented:
                    graph[k, i, 0] = "<--"
                    graph[i, k, 0] = "-->"
                    oriented.append((i, k))
                if conflict_resolution and (k, i) in oriented:
                    graph[i, k, 0] = graph[k, i, 0] = "x-x"
        return graph, sepsets, ambiguous

    # -- step 4: orientation rules (tigramite _pcalg_rules_timeseries) ----------------------
    def rules(self, graph, ambiguous, conflict_resolution):
        N = self.N
        amb = set(ambiguous)

        def triples_r1(g):
            adjt = self.adj(g, include_conflicts=False)
            out = []
            for j in range(N):
                for (k, tauk) in adjt[j]:
                    if tauk == 0 and g[j, k, 0] == "o-o":
                        for (i, taui) in adjt[k]:
                            if ((i, taui) != (j, 0) and g[i, j, abs(taui)] == ""
                                    and g[i, k, abs(taui)] == "-->"):
                                out.append(((i, taui), k, j))
            return out

        def triples_r2(g):
            adjt = self.adj(g, include_conflicts=False, contemp=True)
            out = []
            for j in range(N):
                for (k, _) in adjt[j]:
                    if g[k, j, 0] == "-->":
                        for (i, taui) in adjt[k]:
                            if (g[i, k, 0] == "-->" and (i, taui) != (j, 0)
                                    and g[i, j, 0] == "o-o" and g[j, i, 0] == "o-o"):
                                out.append(((i, 0), k, j))
            return out

        def chains_r3(g):
            adjt = self.adj(g, include_conflicts=False, contemp=True)
            out = []
            for j in range(N):
                for (i, _) in adjt[j]:
                    if g[j, i, 0] == "o-o":
                        for (k, _) in adjt[j]:
                            for (m, _) in adjt[j]:
                                if (k != m and k != i and m != i and g[k, j, 0] == "-->"
                                        and g[m, j, 0] == "-->" and g[k, i, 0] == "o-o"
                                        and g[m, i, 0] == "o-o" and g[k, m, 0] == ""):
                                    out.append((((i, 0), k, j), ((i, 0), m, j)))
            return out

        def orient(g, a, b, oriented):
            """Orient a --> b unless already decided; mark conflicts."""
            if (b, a) not in oriented and (a, b) not in oriented:
                g[a, b, 0] = "-->"
                g[b, a, 0] = "<--"
                oriented.append((a, b))
            if conflict_resolution and (b, a) in oriented:
                g[b, a, 0] = g[a, b, 0] = "x-x"

        oriented = []
        g = np.copy(graph)
        any1 = any2 = any3 = True
        while any1 or any2 or any3:
            any1 = False
            for t in triples_r1(g):
                if t not in amb:
                    any1 = True
                    (_, _), k, j = t
                    orient(g, k, j, oriented)
            any2 = False
            for t in triples_r2(g):
                if t not in amb:
                    any2 = True
                    (i, _), _, j = t
                    orient(g, i, j, oriented)
            any3 = False
            for t1, t2 in chains_r3(g):
                if t1 not in amb and t2 not in amb:
                    any3 = True
                    (i, _), _, j = t1
                    orient(g, i, j, oriented)
        return g


def _symmetrize(p_matrix, val_matrix, links, N):
    for i in range(N):
        for j in range(N):
            kind = links[j].get((i, 0))
            if kind in ("o-o", "o?o"):
                if p_matrix[i, j, 0] >= p_matrix[j, i, 0]:
                    p_matrix[j, i, 0] = p_matrix[i, j, 0]
                    val_matrix[j, i, 0] = val_matrix[i, j, 0]
            elif kind in ("-->", "-?>"):
                p_matrix[j, i, 0] = p_matrix[i, j, 0]
                val_matrix[j, i, 0] = val_matrix[i, j, 0]


def _ci_cost(ci: CITest) -> dict:
    """What the CI tests cost to prepare: sample sets built, moment builds over every node of
    the design, (sample, node) values read for them, and the missingness patterns present."""
    return {"sample_sets": ci.n_sets, "full_builds": ci.n_full_builds,
            "cells_read": ci.cells_read, "patterns": int(len(ci.samples.patterns))}


def _check_common(tau_min, tau_max, pc_alpha, rule):
    for field, v in (("tau_min", tau_min), ("tau_max", tau_max)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{field}: expected an int, got {v!r}")
    if not 0 <= tau_min <= tau_max:
        raise ValueError(f"tau_min={tau_min}, tau_max={tau_max}: need 0 <= tau_min <= tau_max")
    if isinstance(pc_alpha, (list, tuple, np.ndarray)) or pc_alpha is None:
        raise ValueError("pc_alpha: pass one float; optimising over a list is not supported")
    if not 0.0 <= float(pc_alpha) <= 1.0:
        raise ValueError(f"pc_alpha: must lie in [0, 1], got {pc_alpha}")
    if rule not in ("majority", "conservative", "none", None):
        raise ValueError(f"contemp_collider_rule: expected 'majority', 'conservative' or "
                         f"'none', got {rule!r}")


def _prepare(data, tau_max, missing_flag, var_names, ci_test):
    episodes = as_episodes(data)
    names = check_var_names(var_names, episodes[0].shape[1])
    samples = LaggedSamples(episodes, int(tau_max), missing_flag, names)
    return samples, names, make_ci_test(ci_test, samples)


def pcmciplus(data: np.ndarray | Sequence[np.ndarray], *, tau_min: int = 0, tau_max: int = 1,
              pc_alpha: float = 0.1, alpha_level: float = 0.005, ci_test: str | type[CITest] = "parcorr",
              max_conds_dim: int | None = None, max_conds_px: int | None = None,
              max_conds_py: int | None = None, max_combinations: int = 1,
              link_assumptions: dict | None = None, missing_flag: float | None = None,
              var_names: Sequence[str] | None = None,
              contemp_collider_rule: str = "majority", conflict_resolution: bool = True,
              reset_lagged_links: bool = False, max_conds_px_lagged: int | None = None,
              own_past: bool = False, px_own_past_when_determined: float | None = None,
              progress: bool = True) -> dict:
    """PCMCI+ causal discovery, equal to tigramite's ``PCMCI.run_pcmciplus`` (with the defaults
    ``own_past=False``, ``px_own_past_when_determined=None``).

    Parameters
    ----------
    data : array (T, N), array (episodes, T, N) or sequence of arrays (T_e, N). Episodes are
        pooled without links across their boundaries (tigramite's multiple-datasets mode).
    tau_min, tau_max : lags searched; graph[i, j, tau] is x_i(t - tau) -> x_j(t).
    pc_alpha : significance level of every CI test (one float).
    alpha_level : threshold stored in the result for the downstream mask
        (:func:`icwm_mj.discovery.lagged_mask`); it does not change the graph.
    ci_test : 'parcorr', 'robust_parcorr', 'gsquared' or a :class:`CITest` subclass.
    max_conds_dim, max_combinations : PC1 limits (max_combinations applies to PC1 only); the
        skeleton's max_conds_dim defaults to N as in tigramite.
    max_conds_px, max_conds_py, max_conds_px_lagged : caps on the lagged parents of X and Y
        used as MCI conditions.
    link_assumptions : tigramite's dict {j: {(i, -tau): '-->' | '-?>' | 'o-o' | ...}}.
    missing_flag : value marking missing entries; samples missing any node of a test are
        dropped from that test.
    var_names : N names (default X0..X{N-1}).
    own_past : our extension, not in tigramite: PC1 conditions every test of a candidate
        parent X -> Y_t on Y_{t-1} as well (while Y_{t-1} is itself a candidate). An input's
        effect on a strongly autocorrelated Y (a position, which integrates its velocity) is
        invisible in the unconditional test that PC1 starts with, so PC1 drops it before any
        condition is tried; conditioning on Y's own past removes the autocorrelation first.
        With only lagged links (tau_min >= 1) any set of lagged conditions is valid, so this
        changes which conditions PC1 tries, not what the MCI step tests.
    px_own_past_when_determined : our extension, not in tigramite: where X's lagged parents
        (its MCI conditions beyond Y's) determine X, 1 − R² of X on them at most this value,
        X's conditions keep only its own past. X is then a function of its conditions, so a
        test X -> Y conditioned on them sees only noise (two_door's yaw rate, vyaw' = 0.75 vyaw
        + 0.75 turn, and its effect on the heading); X's own past still removes the
        autocorrelation that X's parents are conditioned on for. None (default): off.
    progress : show a tqdm bar on stderr when a run takes longer than a second.

    Returns
    -------
    dict with ``graph`` (N, N, tau_max+1) str, ``val_matrix``, ``p_matrix`` (N, N, tau_max+1),
    ``sepsets``, ``ambiguous_triples``, ``conf_matrix`` and run metadata (see module doc).
    """
    _check_common(tau_min, tau_max, pc_alpha, contemp_collider_rule)
    if not 0.0 <= float(alpha_level) <= 1.0:
        raise ValueError(f"alpha_level: must lie in [0, 1], got {alpha_level}")
    if isinstance(max_combinations, bool) or not isinstance(max_combinations, (int, np.integer)) \
            or max_combinations <= 0:
        raise ValueError(f"max_combinations: must be an int > 0, got {max_combinations!r}")
    max_conds_dim = _int_or_none(max_conds_dim, "max_conds_dim")
    max_conds_px = _int_or_none(max_conds_px, "max_conds_px")
    max_conds_py = _int_or_none(max_conds_py, "max_conds_py")
    max_conds_px_lagged = _int_or_none(max_conds_px_lagged, "max_conds_px_lagged")
    if px_own_past_when_determined is not None and not 0.0 <= float(px_own_past_when_determined) < 1.0:
        raise ValueError(f"px_own_past_when_determined: must lie in [0, 1) or be None, "
                         f"got {px_own_past_when_determined}")
    samples, names, ci = _prepare(data, tau_max, missing_flag, var_names, ci_test)
    N = samples.n_vars
    eng = _Engine(ci, N, progress)
    try:
        la = eng.link_assumptions(link_assumptions, tau_min, tau_max)
        lagged_parents, p_matrix, val_matrix = eng.pc1(
            link_assumptions, tau_min, tau_max, pc_alpha, max_conds_dim, max_combinations,
            own_past=bool(own_past))
        default_px = N * (tau_max - tau_min + 1)
        py = default_px if max_conds_py is None else max_conds_py
        px = default_px if max_conds_px is None else max_conds_px
        if reset_lagged_links:
            links_for_pc = deepcopy(la)
        else:
            links_for_pc = {}
            for j in range(N):
                links_for_pc[j] = {}
                for par in lagged_parents[j]:
                    if la[j][par] in ("-?>", "-->"):
                        links_for_pc[j][par] = la[j][par]
                for (i, tau), kind in la[j].items():
                    if tau == 0:
                        links_for_pc[j][(i, 0)] = kind
        skel_dim = N if max_conds_dim is None else max_conds_dim
        mci = MciConditions(lagged_parents, max_conds_py=py, max_conds_px=px,
                            max_conds_px_lagged=max_conds_px_lagged,
                            px_own_past_when_determined=px_own_past_when_determined)
        graph = eng.graph_from_links(links_for_pc, tau_max)
        graph, sepsets, skel_p, skel_val = eng.skeleton(
            graph, mci=mci, contemp_mode=True, pc_alpha=pc_alpha, tau_min=tau_min, tau_max=tau_max,
            max_conds_dim=skel_dim, max_combinations=np.inf)
        _symmetrize(skel_p, skel_val, links_for_pc, N)
        p_matrix[:, :, 0] = skel_p[:, :, 0]
        val_matrix[:, :, 0] = skel_val[:, :, 0]
        for j in range(N):
            for (i, tau), kind in links_for_pc[j].items():
                if kind not in ("<--", "<?-"):
                    p_matrix[i, j, abs(tau)] = skel_p[i, j, abs(tau)]
                    val_matrix[i, j, abs(tau)] = skel_val[i, j, abs(tau)]
        graph[graph == "o?o"] = "o-o"
        graph[graph == "-?>"] = "-->"
        graph[graph == "<?-"] = "<--"
        graph, sepsets, ambiguous = eng.colliders(
            graph, sepsets, mci=mci, contemp_mode=True, pc_alpha=pc_alpha, rule=contemp_collider_rule,
            conflict_resolution=conflict_resolution)
        graph = eng.rules(graph, ambiguous, conflict_resolution)
    finally:
        eng.close()
    return {
        "graph": graph, "p_matrix": p_matrix, "val_matrix": val_matrix, "sepsets": sepsets,
        "ambiguous_triples": ambiguous, "conf_matrix": None,
        "var_names": names, "n_samples": int(samples.ref.size), "ci_test": ci.name,
        "pc_alpha": float(pc_alpha), "alpha_level": float(alpha_level), "tau_max": int(tau_max),
        "n_tests": ci.n_computed, "lagged_parents": lagged_parents, "ci_cost": _ci_cost(ci),
    }


def lagged_pc(data: np.ndarray | Sequence[np.ndarray], *, tau_min: int = 0, tau_max: int = 1,
              pc_alpha: float = 0.01, ci_test: str | type[CITest] = "parcorr", max_conds_dim: int | None = None,
              max_combinations: int | None = None, link_assumptions: dict | None = None,
              missing_flag: float | None = None, var_names: Sequence[str] | None = None,
              contemp_collider_rule: str = "majority", conflict_resolution: bool = True,
              progress: bool = True) -> dict:
    """Time-series PC (tigramite ``run_pcalg`` with ``mode='standard'``).

    All lagged and contemporaneous adjacencies of Y serve as conditions; there is no MCI
    parent set. Same data conventions and result keys as :func:`pcmciplus`.
    """
    _check_common(tau_min, tau_max, pc_alpha, contemp_collider_rule)
    max_conds_dim = _int_or_none(max_conds_dim, "max_conds_dim")
    max_combinations = _int_or_none(max_combinations, "max_combinations")
    samples, names, ci = _prepare(data, tau_max, missing_flag, var_names, ci_test)
    N = samples.n_vars
    eng = _Engine(ci, N, progress)
    try:
        la = eng.link_assumptions(link_assumptions, tau_min, tau_max)
        dim = N * (tau_max - tau_min + 1) if max_conds_dim is None else max_conds_dim
        comb = np.inf if max_combinations is None else max_combinations
        graph = eng.graph_from_links(la, tau_max)
        graph, sepsets, p_matrix, val_matrix = eng.skeleton(
            graph, mci=NO_MCI, contemp_mode=False, pc_alpha=pc_alpha, tau_min=tau_min, tau_max=tau_max,
            max_conds_dim=dim, max_combinations=comb)
        graph[graph == "o?o"] = "o-o"
        graph[graph == "-?>"] = "-->"
        graph[graph == "<?-"] = "<--"
        graph, sepsets, ambiguous = eng.colliders(
            graph, sepsets, mci=NO_MCI, contemp_mode=False, pc_alpha=pc_alpha, rule=contemp_collider_rule,
            conflict_resolution=conflict_resolution)
        graph = eng.rules(graph, ambiguous, conflict_resolution)
        _symmetrize(p_matrix, val_matrix, la, N)
    finally:
        eng.close()
    return {
        "graph": graph, "p_matrix": p_matrix, "val_matrix": val_matrix, "sepsets": sepsets,
        "ambiguous_triples": ambiguous, "conf_matrix": None,
        "var_names": names, "n_samples": int(samples.ref.size), "ci_test": ci.name,
        "pc_alpha": float(pc_alpha), "tau_max": int(tau_max), "n_tests": ci.n_computed,
        "ci_cost": _ci_cost(ci),
    }
