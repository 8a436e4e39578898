import pytest

from icwm_mj.sweep.profile import ProfileError, available_presets, load_profile, profile_path


@pytest.mark.parametrize("env", ["give_way", "navigation", "two_door"])
def test_every_env_has_smoke_and_paper(env):
    assert {"smoke", "paper"} <= set(available_presets(profile_path(env)))
    paper = load_profile(env, "paper")
    assert paper.sigmas == (0.01, 0.25, 0.5, 0.75, 0.99)
    assert set(paper.models) | set(paper.sigma0_models) == {"awm", "focus", "bcwm", "icwm", "icwm_matrix", "ricwm",
                                                            "ricwm_matrix", "cvae"}
    # independent replicates are the claims' unit; one member each costs what K = 5 on one dataset did
    assert paper.sigma0_models == ("focus", "bcwm") and paper.seeds == 1 and paper.replicates == 5
    assert paper.epochs == 50 and paper.epochs_by_model["cvae"] == 100
    assert len(paper.obs) == 2 and paper.algorithms == ("pcmciplus", "pc")
    smoke = load_profile(env, "smoke")
    assert smoke.epochs < paper.epochs and smoke.regimes[0].transitions > 0 and smoke.replicates == 2


def test_paper_regimes_follow_the_paper():
    assert [r.name for r in load_profile("give_way", "paper").regimes] == ["normal", "high"]
    assert [r.name for r in load_profile("give_way", "paper-high").regimes] == ["high"]
    assert [r.name for r in load_profile("navigation", "paper").regimes] == ["normal"]
    assert load_profile("navigation", "paper").agents == (2, 3, 4)


def test_overrides_and_errors(tiny_profile_file, tmp_path):
    p = load_profile("give_way", "tiny2", path=tiny_profile_file, overrides={"seeds": 3})
    assert p.sigmas == (0.5, 0.75, 0.99) and p.seeds == 3
    with pytest.raises(ProfileError, match="preset 'nope'"):
        load_profile("give_way", "nope", path=tiny_profile_file)
    with pytest.raises(ProfileError, match="unknown keys.*'sigmass'"):
        load_profile("give_way", "tiny", path=tiny_profile_file, overrides={"sigmass": [0.1]})
    with pytest.raises(ProfileError, match="obs"):
        load_profile("give_way", "tiny", path=tiny_profile_file, overrides={"obs": ["partial"]})
    with pytest.raises(ProfileError, match="model kinds"):
        load_profile("give_way", "tiny", path=tiny_profile_file, overrides={"models": ["transformer"]})
    with pytest.raises(ProfileError, match="is for env"):
        load_profile("navigation", "tiny", path=tiny_profile_file)


BAD = [  # (overrides, the key the one-line error names)
    ({"sigmas": [-0.1]}, "sigmas"), ({"sigmas": [1.5]}, "sigmas"), ({"sigmas": ["low"]}, "sigmas"),
    ({"sigmas": [float("nan")]}, "sigmas"), ({"sigmas": 0.5}, "sigmas"), ({"models": ["nope"]}, "models"),
    ({"seeds": 0}, "seeds"), ({"seeds": True}, "seeds"), ({"replicates": 1.5}, "replicates"),
    ({"lr": -1e-3}, "lr"), ({"lr": "fast"}, "lr"), ({"seed": -1}, "seed"), ({"eval_max_steps": -5}, "eval_max_steps"),
    ({"discovery_max_transitions": -1}, "discovery_max_transitions"), ({"patience": -2}, "patience"),
    ({"discovery": {"pc_alpah": 0.1}}, "discovery"), ({"discovery": {"thrust": "yes"}}, "discovery"),
    ({"model_config": {"widht": 3}}, "model_config"),
    ({"model_config_by_model": {"awm": {"gate": "nope"}}}, "model_config"),
    ({"epochs_by_model": {"cvae": 0}}, "epochs_by_model.cvae"), ({"epochs_by_model": {"gpt": 5}}, "epochs_by_model"),
    ({"regimes": {"normal": {"transitions": -1500}}}, "regimes.normal.transitions"),
    ({"regimes": {"normal": {"collect_profile": "huge"}}}, "regimes.normal.collect_profile"),
    ({"regimes": {"normal": {"transitons": 10}}}, "regimes.normal"), ({"sigmass": [0.5]}, "unknown keys"),
    ({"use_replicates": [1]}, "use_replicates"), ({"use_replicates": [-1]}, "use_replicates"),
    ({"replicates": 3, "use_replicates": [0, 0]}, "use_replicates"), ({"use_replicates": 0}, "use_replicates"),
]


@pytest.mark.parametrize("over,key", BAD, ids=[k for _, k in BAD])
def test_every_bad_value_is_refused_naming_its_key(tiny_profile_file, over, key):
    with pytest.raises(ProfileError) as err:
        load_profile("give_way", "tiny", path=tiny_profile_file, overrides=over)
    assert key in str(err.value) and "\n" not in str(err.value)


def test_integer_fields_refuse_every_non_positive_or_non_integer(tiny_profile_file):
    from hypothesis import given, settings
    from hypothesis import strategies as st

    bad = st.one_of(st.integers(max_value=0), st.booleans(), st.floats(allow_nan=True), st.text(max_size=3))

    @settings(max_examples=60, deadline=None)
    @given(field=st.sampled_from(["seeds", "replicates", "batch", "eval_episodes", "epochs", "batch_size",
                                  "truth_states"]), value=bad)
    def check(field, value):
        with pytest.raises(ProfileError, match=field):
            load_profile("give_way", "tiny", path=tiny_profile_file, overrides={field: value})

    check()
