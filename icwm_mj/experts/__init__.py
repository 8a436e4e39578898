"""Experts: scripted (greedy) rules and MAPPO policies, and the registry that loads them.

>>> expert = load_expert("navigation", n_agents=2)          # MAPPO if it meets the bar, else scripted
>>> actions = expert.act(obs, sim)                           # (B, n, action_dim) in [-1, 1]

Checkpoints live in ``assets/experts/<tag>/`` with ``tag = checkpoint_tag(env, n_agents, obs)``
(e.g. ``navigation-n2-full``, ``give_way-noisy``): ``policy.pt`` and ``manifest.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

from icwm_mj.experts.base import Expert
from icwm_mj.settings import check_args, settings_for

ASSETS = Path(__file__).resolve().parents[2] / "assets" / "experts"
KINDS = ("default", "scripted", "mappo")


class ExpertNotFoundError(LookupError):
    """No expert of the requested kind exists for this env / agent count / observation mode."""


def checkpoint_tag(env: str, n_agents: int | None = None, obs: str = "full") -> str:
    """The folder name of an env's checkpoint: ``<env>[-n<N>]-<obs>`` (``-n`` only where the env
    allows a choice of agent count)."""
    counts = settings_for(env).agent_counts
    n = counts[0] if n_agents is None else n_agents
    return f"{env}-n{n}-{obs}" if len(counts) > 1 else f"{env}-{obs}"


def checkpoint_dir(env: str, n_agents: int | None = None, obs: str = "full", root: Path | None = None) -> Path:
    return (ASSETS if root is None else Path(root)) / checkpoint_tag(env, n_agents, obs)


def checkpoint_manifest(env: str, n_agents: int | None = None, obs: str = "full",
                        root: Path | None = None) -> dict | None:
    """The MAPPO checkpoint's manifest as stored (unverified: :meth:`MappoExpert.load` verifies it),
    or None when there is none."""
    path = checkpoint_dir(env, n_agents, obs, root) / "manifest.json"
    return json.loads(path.read_text()) if path.exists() else None


def _check(env: str, n_agents: int | None, obs: str, kind: str) -> None:
    check_args(env, obs, n_agents)
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r}: must be one of {KINDS}")


def default_kind(env: str, n_agents: int | None = None, obs: str = "full", root: Path | None = None) -> str:
    """``mappo`` where a checkpoint exists whose manifest says it meets its env's quality bar
    (``meets_bar``: its held-out success rate reached the env's bar), else ``scripted``."""
    _check(env, n_agents, obs, "default")
    manifest = checkpoint_manifest(env, n_agents, obs, root)
    return "mappo" if manifest is not None and manifest.get("meets_bar", False) else "scripted"


def load_expert(env: str, *, n_agents: int | None = None, obs: str = "full", kind: str = "default",
                root: Path | None = None) -> Expert:
    """The expert of ``env`` (``kind`` in default / scripted / mappo; ``root`` overrides the
    checkpoint folder, default ``assets/experts``)."""
    _check(env, n_agents, obs, kind)
    if kind == "default":
        kind = default_kind(env, n_agents, obs, root)
    if kind == "scripted":
        return settings_for(env).scripted_class()()
    path = checkpoint_dir(env, n_agents, obs, root)
    if not (path / "manifest.json").exists():
        raise ExpertNotFoundError(f"no MAPPO checkpoint for {checkpoint_tag(env, n_agents, obs)} in {path.parent}")
    from icwm_mj.experts.mappo import MappoExpert
    return MappoExpert.load(path)


__all__ = ["Expert", "ExpertNotFoundError", "KINDS", "load_expert", "default_kind", "checkpoint_tag",
           "checkpoint_dir", "checkpoint_manifest"]
