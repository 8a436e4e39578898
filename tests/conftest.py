"""Shared test set-up: headless MuJoCo, one torch thread (2-core CI machine), small recorded episodes."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

torch.set_num_threads(1)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def scripted_episodes(tmp_path_factory):
    """``make(env, episodes, max_steps, batch) -> path``: a small biased-optimal dataset of ``env``
    recorded with its scripted expert (the viewer and renderer tests' input)."""
    from icwm_mj.collect import CollectSpec, collect_to
    from icwm_mj.experts import load_expert

    def make(env: str, episodes: int, max_steps: int, batch: int):
        path = tmp_path_factory.mktemp(env) / f"{env}.arrow"
        spec = CollectSpec(env, kind="biased_optimal", episodes=episodes, max_steps=max_steps, batch=batch)
        collect_to(path, spec, load_expert(env, kind="scripted"), progress=False)
        return path

    return make
