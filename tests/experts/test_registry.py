"""load_expert returns the requested kind and refuses bad requests clearly."""

import json

import pytest

from icwm_mj.experts import ExpertNotFoundError, checkpoint_tag, default_kind, load_expert
from icwm_mj.experts.evaluate import main as evaluate_main


def test_tags():
    assert checkpoint_tag("navigation", 3, "partial") == "navigation-n3-partial"
    assert checkpoint_tag("navigation", None, "full") == "navigation-n2-full"
    assert checkpoint_tag("give_way", None, "noisy") == "give_way-noisy"


def test_scripted_kind_and_default_without_checkpoint(tmp_path):
    e = load_expert("give_way", kind="scripted")
    assert e.id == "scripted/give_way" and e.env == "give_way"
    assert default_kind("navigation", 4, "partial", root=tmp_path) == "scripted"
    assert load_expert("navigation", n_agents=4, obs="partial", root=tmp_path).id == "scripted/navigation"


def test_default_respects_meets_bar(tmp_path):
    d = tmp_path / "navigation-n2-full"
    d.mkdir()
    (d / "manifest.json").write_text(json.dumps({"meets_bar": False}))
    assert default_kind("navigation", 2, "full", root=tmp_path) == "scripted"
    (d / "manifest.json").write_text(json.dumps({"meets_bar": True}))
    assert default_kind("navigation", 2, "full", root=tmp_path) == "mappo"


@pytest.mark.parametrize("kwargs, err, field", [
    (dict(env="nope"), ValueError, "env"),
    (dict(env="navigation", n_agents=5), ValueError, "n_agents"),
    (dict(env="give_way", obs="partial"), ValueError, "obs"),
    (dict(env="give_way", kind="best"), ValueError, "kind"),
])
def test_bad_requests(kwargs, err, field):
    env = kwargs.pop("env")
    with pytest.raises(err, match=field):
        load_expert(env, **kwargs)


def test_missing_mappo_checkpoint(tmp_path):
    with pytest.raises(ExpertNotFoundError, match="navigation-n3-full"):
        load_expert("navigation", n_agents=3, kind="mappo", root=tmp_path)


def test_evaluate_cli_prints_success_line(capsys):
    assert evaluate_main(["--env", "navigation", "--agents", "2", "--episodes", "5", "--seed", "1",
                          "--kind", "scripted", "--json"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "success rate: 1.000" in out
    assert json.loads(out[-1])["episodes"] == 5
