"""experiments.discovery's --set: discovery settings overridden for one study, bad ones refused."""

from __future__ import annotations

import pytest

from experiments import discovery


def test_set_parses_json_values_into_discovery_settings_fields():
    assert discovery.parse_overrides(["px_own_past_when_determined=1e-3", "own_past=true",
                                      "ci_test=robust_parcorr", "max_conds_px=null",
                                      "threshold_actions=[\"interact\"]"]) == {
        "px_own_past_when_determined": 1e-3, "own_past": True, "ci_test": "robust_parcorr",
        "max_conds_px": None, "threshold_actions": ("interact",)}
    with pytest.raises(ValueError, match="--set pc_alfa: not a DiscoverySettings field"):
        discovery.parse_overrides(["pc_alfa=0.2"])
    with pytest.raises(ValueError, match="expected KEY=VALUE"):
        discovery.parse_overrides(["own_past"])


def test_set_refuses_unknown_fields_and_the_committed_study(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match="pc_alfa: not a DiscoverySettings field"):
        discovery.main(["--env", "two_door", "--set", "pc_alfa=0.2", "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="results/discovery holds the env defaults"):
        discovery.main(["--env", "two_door", "--set", "own_past=true", "--out", "results/discovery"])
    assert not (tmp_path / "o").exists() and not (tmp_path / "results").exists()
