"""The per-env settings record (icwm_mj.settings): one record per env, the one argument check."""

from __future__ import annotations

import dataclasses

import pytest

from icwm_mj.settings import (
    SETTINGS,
    EnvSettings,
    MappoConfig,
    SceneRules,
    check_args,
    env_names,
    settings_for,
)


@pytest.mark.parametrize("env", env_names())
def test_every_record_names_classes_that_exist(env):
    s = settings_for(env)
    assert s.env == env
    assert s.sim_class().name == env
    assert s.sim_class().obs_modes == s.obs_modes
    assert s.scripted_class()().env == env
    assert s.scripted_class().__module__ == "icwm_mj.experts.scripted"
    lo, hi = s.scene.agent_range
    assert all(lo <= n <= hi for n in s.agent_counts) and s.default_agents == s.agent_counts[0]


def test_values_are_the_papers():
    """The values that lived in separate tables before the record (one per module), unchanged."""
    assert {e: s.agent_counts for e, s in SETTINGS.items()} == {
        "navigation": (2, 3, 4), "give_way": (2,), "two_door": (2,)}
    assert {e: s.scene.agent_range for e, s in SETTINGS.items()} == {
        "navigation": (2, 16), "give_way": (2, 2), "two_door": (2, 2)}
    assert {e: s.bar for e, s in SETTINGS.items()} == {"navigation": 0.95, "give_way": 0.90, "two_door": 0.90}
    assert {e: s.shaping for e, s in SETTINGS.items()} == {"navigation": "none", "give_way": "bay",
                                                          "two_door": "doors"}
    assert {e: s.probe_per_cell for e, s in SETTINGS.items()} == {"navigation": 100, "give_way": 100,
                                                                 "two_door": 200}
    assert SETTINGS["give_way"].mappo == MappoConfig(actor_cells=16, critic_cells=16)
    assert SETTINGS["two_door"].mappo == MappoConfig(actor_depth=3, critic_depth=3, max_grad_norm=0.5, gamma=0.9,
                                                     lmbda=0.8, entropy_coeff=0.001)
    assert SETTINGS["navigation"].mappo == MappoConfig()
    assert SETTINGS["two_door"].binary_actions == (2,) and not SETTINGS["give_way"].binary_actions
    assert sum(len(s.cardinality) for s in SETTINGS.values()) == 6


@pytest.mark.parametrize("kwargs, field, text", [
    (dict(env="soccer"), "env", "unknown (known: give_way, navigation, two_door)"),
    (dict(env="give_way", obs="partial"), "obs", "env 'give_way' supports ('full', 'noisy')"),
    (dict(env="navigation", n_agents=5), "n_agents", "n_agents=5: env 'navigation' supports (2, 3, 4)"),
    (dict(env="navigation", n_agents=17, any_count=True), "n_agents", "supports 2 to 16 agents"),
    (dict(env="navigation", n_agents=True, any_count=True), "n_agents", "n_agents=True"),
])
def test_check_args_names_the_field(kwargs, field, text):
    with pytest.raises(ValueError) as info:
        check_args(**kwargs)
    assert str(info.value).startswith(field) and text in str(info.value)


def test_check_args_accepts_and_returns_the_record():
    assert check_args("navigation", "partial", 4) is SETTINGS["navigation"]
    assert check_args("navigation", n_agents=9, any_count=True) is SETTINGS["navigation"]
    with pytest.raises(KeyError, match="known"):
        settings_for("soccer")


def test_records_refuse_inconsistent_values():
    with pytest.raises(ValueError, match="agent_counts"):
        EnvSettings("x", sim="m:C", scripted="m:C", obs_modes=("full",), agent_counts=(3,), scene=SceneRules())
    with pytest.raises(ValueError, match="obs_modes"):
        EnvSettings("x", sim="m:C", scripted="m:C", obs_modes=("noisy",), agent_counts=(2,), scene=SceneRules())
    with pytest.raises(ValueError, match="goals"):
        SceneRules(goals="some")


def test_mappo_config_is_shared_with_the_experts():
    from icwm_mj.experts import mappo
    assert mappo.MappoConfig is MappoConfig
    assert dataclasses.fields(MappoConfig)[0].name == "actor_cells"
