"""Sweep stages: what a cell reads is in the store."""

import json

import pytest

from icwm_mj.sweep.cells import Cell, CellStore, execute_cell
from icwm_mj.sweep.stages import STAGES


def test_the_truth_cell_reads_no_cache_outside_the_store(tmp_path, monkeypatch):
    """A poisoned data/cache/ground_truth cannot reach a sweep: the truth cell never looks there."""
    from icwm_mj.discovery import truth as ground_truth
    from icwm_mj.experts import load_expert

    def poisoned(key):
        raise AssertionError("the truth cell read the ground-truth cache")

    monkeypatch.setattr(ground_truth, "_cache_path", poisoned)
    expert = load_expert("give_way", n_agents=2, obs="full").id
    cell = Cell("truth", {"env": "give_way", "obs": "full", "n_agents": 2, "n_worlds": 32, "version": 5,
                          "n_states": 64, "seed": 0, "expert_id": expert})
    res = execute_cell(cell, tmp_path, STAGES["truth"])
    assert res["status"] == "done", res.get("error")
    truth = json.loads((CellStore(tmp_path).path(cell) / "truth.json").read_text())
    assert truth["meta"]["env"] == "give_way" and truth["n_samples"] == 64
    with pytest.raises(AssertionError):             # and the cache would have been consulted otherwise
        ground_truth.ground_truth_graph("give_way", n_states=64, n_worlds=32, progress=False)
