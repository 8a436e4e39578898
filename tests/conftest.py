"""Shared test set-up: headless MuJoCo, one torch thread (2-core CI machine)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

torch.set_num_threads(1)
