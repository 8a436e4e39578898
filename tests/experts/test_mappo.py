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
    cfg = json.loads((out / "config.json").read_text())                          # the resolved run config
    assert cfg["mappo"] == m["config"] and cfg["mappo"]["worlds"] == 8 and cfg["frames"] == 1000
    assert cfg["resumed"] is True and cfg["n_agents"] == 2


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


@pytest.mark.parametrize("frames", ["0", "-1"])
def test_non_positive_frames_refused(frames, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        train_main(["--env", "give_way", "--frames", frames, "--out", str(tmp_path / "x"), "--no-progress"])
    assert exit_info.value.code == 2
    assert "--frames must be positive" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_two_door_shaping_is_potential_based():
    from icwm_mj.experts.train import SHAPING, ShapedWorlds
    sim = make("two_door", batch=4, seed=0)
    worlds = ShapedWorlds(sim, "doors", 0.9)
    phi = SHAPING["doors"][0]
    gen = np.random.default_rng(0)
    for _ in range(30):
        before = phi(sim)
        _, shaped, _, done = worlds.step(gen.uniform(-1, 1, (4, 2, 3)))
        raw = sim._reward()                                     # two_door's reward is a function of the step's event
        if not done.any():
            np.testing.assert_allclose(shaped, raw + (0.9 * phi(sim) - before)[:, None], atol=1e-6)
        assert ((0.0 <= phi(sim)) & (phi(sim) <= 2.0)).all()
    sim.set_door("red", True)                                   # red open: phi jumps by one, target moves to blue
    assert (phi(sim) > 1.0).all()


@pytest.mark.parametrize("centralized", [False, True])
def test_stacked_mlp_is_the_torchrl_function(centralized):
    from torch import nn
    from torchrl.modules import MultiAgentMLP

    from icwm_mj.experts.mappo import StackedMLP
    torch.manual_seed(0)
    m = MultiAgentMLP(n_agent_inputs=7, n_agent_outputs=5, n_agents=3, centralized=centralized, share_params=False,
                      depth=2, num_cells=16, activation_class=nn.ReLU)
    x = torch.randn(6, 4, 3, 7)
    a, b = m(x), StackedMLP(m)(x)
    assert a.shape == b.shape == (6, 4, 3, 5)
    torch.testing.assert_close(a, b)
    ga = torch.autograd.grad(m(x).square().sum(), list(m.parameters()))
    gb = torch.autograd.grad(StackedMLP(m)(x).square().sum(), list(m.parameters()))
    for p, q in zip(ga, gb):
        torch.testing.assert_close(p, q)


def _learner(env="navigation", worlds=8, steps=20, **over):
    from dataclasses import replace

    from icwm_mj.experts.train import Learner, ShapedWorlds, env_dims
    from icwm_mj.settings import settings_for
    cfg = replace(settings_for(env).mappo, worlds=worlds, rollout_steps=steps, minibatch=40, epochs=1, **over)
    sim = make(env, batch=worlds, seed=0)
    return Learner(cfg, env_dims(env, sim), ShapedWorlds(sim, "none", cfg.gamma), seed=0)


def test_gae_matches_torchrl():
    from torchrl.objectives.value.functional import generalized_advantage_estimate

    from icwm_mj.experts.train import _gae
    g = torch.Generator().manual_seed(1)
    T, B, n = 12, 5, 2
    r, v, v2 = (torch.randn(T, B, n, generator=g) for _ in range(3))
    term = torch.rand(T, B, generator=g) < 0.1
    done = term | (torch.rand(T, B, generator=g) < 0.1)
    adv, ret = _gae(r, v, v2, term, done, 0.99, 0.9)
    # torchrl: time on dim -2; ours (T, B, n) -> (B, n, T, 1)
    def tr(x):
        return x.permute(1, 2, 0).unsqueeze(-1)
    def trd(x):
        return x.T.unsqueeze(1).expand(B, n, T).unsqueeze(-1)
    a2, r2 = generalized_advantage_estimate(0.99, 0.9, tr(v), tr(v2), tr(r), trd(done), trd(term))
    torch.testing.assert_close(tr(adv), a2)
    torch.testing.assert_close(tr(ret), r2)


def test_ppo_loss_matches_clip_ppo_loss():
    """Our objective and critic terms equal torchrl's ClipPPOLoss on the same batch and networks."""
    from tensordict import TensorDict
    from torchrl.objectives import ClipPPOLoss
    L = _learner()
    data = L.advantages(L.collect())
    with torch.no_grad():      # perturb the actor so the ratio is not 1 everywhere
        for p in L.mlp.mlp.parameters():
            p.add_(0.05 * torch.randn_like(p))
    pre = data["pre"].clamp(-2.5, 2.5)
    N = pre.shape[0]
    jac = torch.log1p(-torch.tanh(pre) ** 2).sum(-1)
    td = TensorDict({"agents": TensorDict({
        "observation": data["obs"], "action": torch.tanh(pre), "action_log_prob": data["logp"] - jac,
        "advantage": data["adv"][..., None], "value_target": data["ret"][..., None]}, batch_size=(N, 2))},
        batch_size=(N,))
    ref = ClipPPOLoss(actor_network=L.actor, critic_network=L.critic, clip_epsilon=L.cfg.clip_epsilon,
                      entropy_coeff=L.cfg.entropy_coeff, critic_coeff=L.cfg.value_coeff, normalize_advantage=False)
    ref.set_keys(action=("agents", "action"), value=("agents", "state_value"),
                 sample_log_prob=("agents", "action_log_prob"), advantage=("agents", "advantage"),
                 value_target=("agents", "value_target"))
    out = ref(td)
    obj, crit, _ = L.losses(L.agent_major({**data, "pre": pre}))
    torch.testing.assert_close(obj, out["loss_objective"], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(crit, out["loss_critic"], rtol=1e-4, atol=1e-6)


def test_binary_head():
    from icwm_mj.experts.mappo import ActionHead, Dims
    dims = Dims(2, 5, 3, binary=(2,))
    head = ActionHead(dims)
    assert head.n_outputs == 5 and dims.continuous == (0, 1)
    out = torch.zeros(4000, 2, 5)
    out[..., 4] = torch.tensor([2.0, -1.0])                     # interact logits of agents 0 and 1
    pre, bits, act, logp = head.sample(out, torch.Generator().manual_seed(0))
    assert set(act[..., 2].unique().tolist()) == {-1.0, 1.0}     # the env receives exactly +-1
    np.testing.assert_allclose(act[..., :2], torch.tanh(pre))
    freq = (act[..., 2] > 0).float().mean(0)
    np.testing.assert_allclose(freq, torch.sigmoid(torch.tensor([2.0, -1.0])), atol=0.03)
    lp_bits = torch.distributions.Bernoulli(logits=out[..., 4]).log_prob(bits[..., 0])
    lp_cont = torch.distributions.Normal(out[..., :2], 1.0).log_prob(pre).sum(-1)   # loc 0, scale 1 at zero input
    torch.testing.assert_close(logp, lp_bits + lp_cont, rtol=1e-4, atol=1e-4)
    mode = head.mode(out)
    assert mode[0, 0, 2] == 1.0 and mode[0, 1, 2] == -1.0 and (mode[..., :2] == 0).all()
    with pytest.raises(ValueError):
        Dims(2, 5, 3, binary=(3,))


def test_two_door_expert_emits_binary_interact(tmp_path):
    out = tmp_path / "two_door-full"
    args = ["--env", "two_door", "--worlds", "4", "--rollout-steps", "10", "--epochs", "1", "--minibatch", "20",
            "--eval-every", "1", "--eval-episodes", "1", "--final-episodes", "1", "--no-progress",
            "--frames", "80", "--bc-rounds", "1", "--bc-steps", "10", "--bc-epochs", "1", "--out", str(out)]
    assert train_main(args) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["action_head"] == {"continuous": [0, 1], "binary": [2]} and m["bc_frames"] == 40
    assert m["frames"] == 80
    expert = load_expert("two_door", kind="mappo", root=tmp_path)
    sim = make("two_door", batch=5, seed=1)
    a = expert.act(sim.observations(sim.state()), sim)
    assert a.shape == (5, 2, 3) and set(np.unique(a[..., 2])) <= {-1.0, 1.0}
    rows = list(csv.DictReader((out / "log.csv").read_text().splitlines()))
    assert [r["phase"] for r in rows] == ["bc", "ppo"]


def test_log_prob_entropy_agrees_with_the_separate_methods():
    from icwm_mj.experts.mappo import ActionHead, Dims
    head = ActionHead(Dims(2, 5, 3, binary=(2,)))
    g = torch.Generator().manual_seed(3)
    out = torch.randn(50, 2, 5, generator=g)
    pre, bits, _, _ = head.sample(out, g)
    lp, ent = head.log_prob_entropy(out, pre, bits, torch.Generator().manual_seed(9))
    torch.testing.assert_close(lp, head.log_prob(out, pre, bits))
    torch.testing.assert_close(ent, head.entropy(out, torch.Generator().manual_seed(9)))


def test_flat_parameter_buffer_receives_every_gradient():
    """The trainer's parameters and grads are views into one flat buffer: a step must move the
    torchrl modules' own parameters and every grad must land in the buffer."""
    L = _learner()
    params = list(L.mlp.mlp.parameters()) + list(L.critic.module.parameters())
    before = [p.detach().clone() for p in params]
    data = L.advantages(L.collect())
    L.update(data)
    base = L.flat.data.untyped_storage().data_ptr()
    for p, b in zip(params, before):
        assert p.untyped_storage().data_ptr() == base and p.grad.untyped_storage().data_ptr() == \
            L.flat.grad.untyped_storage().data_ptr()
        assert not torch.equal(p.detach(), b)                     # every tensor was updated
    assert L.flat.grad.abs().sum() > 0
    # the torchrl actor (what checkpoints and pi_exp use) sees the trained values
    obs = data["obs"][:5]
    torch.testing.assert_close(L.mlp(obs), L.mlp.mlp(obs))


def test_a_crafted_training_state_is_refused_not_run(tmp_path, capsys):
    import pickle

    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))          # would create the marker when unpickled

    out = tmp_path / "out"
    out.mkdir()
    (out / "train_state.pt").write_bytes(pickle.dumps({"actor": Payload()}))
    with pytest.raises(SystemExit) as exit_:
        train_main(TINY + ["--frames", "600", "--out", str(out)])
    assert exit_.value.code == 2 and not marker.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a training state this code wrote, refused" in err[0]


def test_the_default_out_is_not_the_shipped_checkpoint():
    from icwm_mj.experts import ASSETS, checkpoint_dir
    from icwm_mj.experts.train import RUNS

    assert checkpoint_dir("give_way", root=RUNS) != checkpoint_dir("give_way") and ASSETS not in RUNS.parents
