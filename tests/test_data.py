"""The transition data contract: validation, history, episode conversion."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.data import DatasetError, Transitions, observed_std


def _data(ids=(0, 0, 0, 1, 1)) -> Transitions:
    n = len(ids)
    s = np.arange(n * 2, dtype=float).reshape(n, 2)
    return Transitions(s, -s[:, :1], s + 1, np.asarray(ids), ("a.x", "a.y"), ("a.u",))


def test_history_is_edge_padded_within_each_episode() -> None:
    d = _data()
    past_s, past_a = d.history(2)
    assert past_s.shape == (5, 2, 2) and past_a.shape == (5, 2, 1)
    # row 2 (episode 0, step 2) sees rows 0, 1; row 3 starts episode 1 and sees only itself
    np.testing.assert_array_equal(past_s[2], d.states[[0, 1]])
    np.testing.assert_array_equal(past_s[3], d.states[[3, 3]])
    np.testing.assert_array_equal(past_s[4], d.states[[3, 3]])
    np.testing.assert_array_equal(past_a[1], d.actions[[0, 0]])


def test_from_episodes_flattens_in_time_order() -> None:
    states = np.arange(2 * 4 * 3, dtype=float).reshape(2, 4, 3)
    actions = np.ones((2, 3, 1))
    d = Transitions.from_episodes(states, actions, ("x", "y", "z"), ("u",))
    assert d.n == 6 and list(d.episode_ids) == [0, 0, 0, 1, 1, 1]
    np.testing.assert_array_equal(d.next_states[2], states[0, 3])
    np.testing.assert_array_equal(d.states[3], states[1, 0])
    assert d.input_names == ("x", "y", "z", "u")


@pytest.mark.parametrize("field,kwargs", [
    ("episode_ids", {"episode_ids": np.array([0, 1, 0, 1, 1])}),
    ("next_states", {"next_states": np.zeros((5, 3))}),
    ("state_names", {"state_names": ("a.x",)}),
    ("action_names", {"action_names": ("a.x",)}),
    ("states", {"states": np.full((5, 2), np.nan)}),
    ("actions", {"actions": np.zeros((4, 1))}),
])
def test_bad_fields_are_named(field, kwargs) -> None:
    base = _data()
    args = {f: getattr(base, f) for f in ("states", "actions", "next_states", "episode_ids",
                                          "state_names", "action_names")}
    args.update(kwargs)
    with pytest.raises(DatasetError, match=field):
        Transitions(**args)


def test_the_models_re_export_the_contract() -> None:
    import icwm_mj.models
    import icwm_mj.models.errors
    assert icwm_mj.models.Transitions is Transitions
    assert icwm_mj.models.DatasetError is icwm_mj.models.errors.DatasetError is DatasetError


def test_observed_std_skips_hidden_entries():
    m = -99.0
    x = np.array([[1.0, 2.0], [1.0, m], [3.0, 2.0], [m, m]])
    assert observed_std(x, m).tolist() == pytest.approx([np.std([1.0, 1.0, 3.0]), 0.0])   # dim 1: (2, 2)
    assert observed_std(x).tolist() == pytest.approx(x.std(axis=0).tolist())
    assert observed_std(np.array([[m], [m]]), m).tolist() == [0.0]                          # never observed
