"""The house's structure: no module reaches itself through its imports (lazy ones included).

The layer order itself is import-linter's contracts in pyproject.toml (``lint-imports`` in
``make test``); a contract cannot see a cycle inside one layer, this test does."""

from pathlib import Path

import grimp
import networkx

ROOT = Path(__file__).resolve().parents[1]


def _cycles(graph) -> list[list[str]]:
    """Strongly connected groups of more than one module (networkx, which torch depends on)."""
    g = networkx.DiGraph()
    g.add_nodes_from(graph.modules)
    g.add_edges_from((m, d) for m in graph.modules for d in graph.find_modules_directly_imported_by(m))
    return sorted(sorted(c) for c in networkx.strongly_connected_components(g) if len(c) > 1)


def test_no_import_cycle(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))
    graph = grimp.build_graph("icwm_mj", "experiments", "tools", cache_dir=None)
    assert len(graph.modules) > 100                              # the whole tree was read
    assert "icwm_mj.sweep.stages" in graph.find_modules_directly_imported_by("icwm_mj.sweep.executors")
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_one():
    class Graph:                                                 # a -> b -> c -> a, d -> a
        edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
        modules = set(edges)

        def find_modules_directly_imported_by(self, m):
            return self.edges[m]

    assert _cycles(Graph()) == [["a", "b", "c"]]
