"""The MAPPO training curve (icwm_mj.experts.plot)."""

from __future__ import annotations

from icwm_mj.experts.plot import plot_training


def test_plot_training_writes_a_png(tmp_path):
    rows = [{"frames": 100, "phase": "bc", "train_return": "", "eval_return": 0.1, "eval_success": 0.0},
            {"frames": 200, "phase": "ppo", "train_return": 0.2, "eval_return": "", "eval_success": ""},
            {"frames": 300, "phase": "ppo", "train_return": 0.3, "eval_return": 0.4, "eval_success": 0.5}]
    path = plot_training(rows, tmp_path / "reward.png", "give_way-full")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
