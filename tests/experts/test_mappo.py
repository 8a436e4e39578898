"""MAPPO training end to end on a tiny real budget: CSV, checkpoint, resume, deterministic pi_exp."""

import csv
import json

import numpy as np
import pytest
import torch

from icwm_mj.envs import make
from icwm_mj.experts import load_expert
from icwm_mj.experts.mappo import CheckpointError, MappoExpert
from icwm_mj.experts.train import main as train_main

TINY = ["--env", "navigation", "--agents", "2", "--worlds", "8", "--rollout-steps", "25", "--epochs", "1",
        "--minibatch", "100", "--eval-every", "2", "--eval-episodes", "2", "--final-episodes", "3",
        "--no-progress"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mappo") / "navigation-n2-full"
    assert train_main(TINY + ["--frames", "600", "--out", str(out)]) == 0
    first = (out / "log.csv").read_text()
    assert train_main(TINY + ["--frames", "1000", "--out", str(out)]) == 0     # resumes
    return out, first


def test_log_checkpoint_and_manifest(run):
    out, first = run
    for name in ("policy.pt", "manifest.json", "train_state.pt", "log.csv", "reward.png"):
        assert (out / name).stat().st_size > 0
    rows_first = list(csv.DictReader(first.splitlines()))
    assert [int(r["iteration"]) for r in rows_first] == [1, 2, 3]
    rows = list(csv.DictReader((out / "log.csv").read_text().splitlines()))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4, 5]              # continued, not restarted
    assert [int(r["frames"]) for r in rows] == [200, 400, 600, 800, 1000]
    assert rows[:3] == rows_first                                               # history kept on resume
    assert all(np.isfinite(float(r["loss_critic"])) for r in rows)
    m = json.loads((out / "manifest.json").read_text())
    assert m["frames"] == 1000 and m["iterations"] == 5 and m["env"] == "navigation"
    assert [c.split("--frames ")[1].split()[0] for c in m["commands"]] == ["600", "1000"]   # both invocations
    assert m["layout_hash"] == make("navigation", n_agents=2).layout.hash
    assert m["evaluation"]["episodes"] == 3 and m["meets_bar"] is False        # 3 episodes never meet it
    assert m["config"]["actor_cells"] == 64 and m["config"]["lr"] == 5e-4


def test_deterministic_policy(run):
    out, _ = run
    expert = load_expert("navigation", n_agents=2, kind="mappo", root=out.parent)
    assert isinstance(expert, MappoExpert) and expert.id.startswith("mappo/navigation-n2-full@")
    sim = make("navigation", n_agents=2, batch=6, seed=3)
    obs = sim.observations(sim.state())
    a, b = expert.act(obs, sim), MappoExpert.load(out).act(obs, sim)
    assert a.shape == (6, 2, 2) and np.array_equal(a, b)
    loc = expert.actor.module[0].module[0](torch.as_tensor(obs, dtype=torch.float32))[..., :2]
    np.testing.assert_allclose(a, torch.tanh(loc).detach().numpy(), atol=1e-6)  # pi_exp = tanh(loc)


def test_tampered_policy_refused(run, tmp_path):
    out, _ = run
    bad = tmp_path / "navigation-n2-full"
    bad.mkdir()
    (bad / "manifest.json").write_text((out / "manifest.json").read_text())
    (bad / "policy.pt").write_bytes((out / "policy.pt").read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="sha256"):
        MappoExpert.load(bad)


def test_resume_refuses_other_env(run):
    out, _ = run
    with pytest.raises(SystemExit):
        train_main(["--env", "navigation", "--agents", "3", "--frames", "1200", "--out", str(out), "--no-progress"])


def test_two_door_shaping_is_potential_based():
    from icwm_mj.experts.train import SHAPING, _training_env
    env = _training_env("two_door", None, "full", 4, 0, 0.9, "doors")
    sim, phi = env.sim, SHAPING["doors"][0]
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        before = phi(sim)
        td["agents", "action"] = torch.rand((4, 2, 3), generator=gen) * 2 - 1
        td = env.step(td)
        shaped = td["next", "agents", "reward"][..., 0].numpy()
        raw = sim._reward()                                     # two_door's reward is a function of the step's event
        np.testing.assert_allclose(shaped, raw + (0.9 * phi(sim) - before)[:, None], atol=1e-6)
        assert ((0.0 <= phi(sim)) & (phi(sim) <= 2.0)).all()
        td = td["next"]
    sim.set_door("red", True)                                   # red open: phi jumps by one, target moves to blue
    assert (phi(sim) > 1.0).all()
