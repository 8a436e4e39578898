"""Per-env settings as data, in one place: everything an env brings to later stages.

It starts with the causal-discovery settings of the paper's table ``tab:causal_discovery_params``
(appendix "Causal Discovery Setup and Results"); other stages add their own fields here.

The paper's values for every env: ``alpha_level`` 0.005, ``pc_alpha`` 0.1, ``tau_min = tau_max = 1``,
``max_cond_parent_count`` 3 (its motivation study spells the limit out as "Py: 3, Px: 0", i.e.
``max_conds_py = 3``, ``max_conds_px = 0``), missing value -99, episodes kept apart (the paper's
"missing padding length 5"; ``pcmciplus`` pools episodes as separate datasets, the exact form of
that intent). The CI test is robust_parcorr except in two_door, where the paper runs G² on
MiniGrid's discrete state; our two_door is continuous, so its setting names the CI test chosen
by measurement (README, "Discovery") and ``discretize`` says whether it runs on the discretized view.

How determinism is handled (measured, README "Discovery"): with ``max_conds_px = 0`` the MCI
condition set of X -> Y is Y's strongest lagged parents only, so a deterministic update
(semi-implicit Euler: x' = x + dt (v (1 - drag) + k u)) never makes Y an exact function of the
conditions, and the "exact linear function -> p = 1" rule of ``ci_tests`` does not fire on true
links.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from icwm_mj.envs.schema import MISSING

__all__ = ["DiscoverySettings", "EnvSettings", "SETTINGS", "settings_for"]


@dataclass(frozen=True)
class DiscoverySettings:
    """How causal discovery runs on an env's discovery view.

    Attributes:
        ci_test: ``robust_parcorr``, ``parcorr`` or ``gsquared``.
        tau_min, tau_max: lags searched (the paper: 1, 1; only lagged links, no contemporaneous
            phase).
        pc_alpha: significance level of every CI test.
        alpha_level: threshold of the binary mask and of the soft mask's ψ = log(α / (p + ε)).
        max_conds_py: lagged parents of Y used as MCI conditions (paper: 3).
        max_conds_px: lagged parents of X used as MCI conditions (paper: 0).
        max_conds_dim: PC1's / PC's largest condition set (the paper's max_cond_parent_count).
        missing_flag: the value marking masked entries.
        discretize: run on the discretized view (cells, heading quadrant, door states, action
            signs; G² needs discrete data).
        threshold_actions: action components that act through a threshold (``interact > 0``):
            the ground truth intervenes on them by switching them across it.
        kappa, eps: the soft mask Γ = σ(log(α / (p + ε)) / κ) (paper: κ = 1).
        cell: grid cell size (m) of the discretized view's position levels.
        truth_resolution: the ground truth counts an edge in a state when a one-sd change of the
            input (or the switch of a discrete one) moves the output by at least this many sd of
            the output's one-step change; the paper's tolerance ε in std-div that sizes the
            datasets (0.1; 0.5 for two_door).
    """

    ci_test: str = "robust_parcorr"
    tau_min: int = 1
    tau_max: int = 1
    pc_alpha: float = 0.1
    alpha_level: float = 0.005
    max_conds_py: int | None = 3
    max_conds_px: int | None = 0
    max_conds_dim: int | None = 3
    missing_flag: float = MISSING
    discretize: bool = False
    threshold_actions: tuple[str, ...] = ()
    kappa: float = 1.0
    eps: float = 1e-12
    truth_resolution: float = 0.1
    cell: float = 0.3

    def __post_init__(self) -> None:
        if self.ci_test not in ("robust_parcorr", "parcorr", "gsquared"):
            raise ValueError(f"DiscoverySettings.ci_test: unknown test {self.ci_test!r}")
        if not 0 <= self.tau_min <= self.tau_max or self.tau_max < 1:
            raise ValueError(f"DiscoverySettings.tau_min/tau_max: need 0 <= tau_min <= tau_max, tau_max >= 1, "
                             f"got {self.tau_min}, {self.tau_max}")
        for name in ("pc_alpha", "alpha_level"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"DiscoverySettings.{name}: must lie in (0, 1], got {v}")
        if self.ci_test == "gsquared" and not self.discretize:
            raise ValueError("DiscoverySettings.ci_test: gsquared needs discretize=True (continuous state)")


@dataclass(frozen=True)
class EnvSettings:
    """Everything an env brings that later stages read as data.

    Attributes:
        env: env name.
        discovery: causal-discovery settings.
    """

    env: str
    discovery: DiscoverySettings = field(default_factory=DiscoverySettings)


SETTINGS: dict[str, EnvSettings] = {
    "navigation": EnvSettings("navigation", DiscoverySettings()),
    "give_way": EnvSettings("give_way", DiscoverySettings()),
    # two_door: max_conds_px unlimited (measured, README "Discovery": SHD 27 -> 21 at σ = 0.99 and
    # 203 -> 102 at σ = 0.01 on paper-size data); robust_parcorr on the continuous view (G² on the
    # discretized view: higher AUROC at σ = 0.99 but 2.5x the SHD, and PC with G² takes minutes)
    "two_door": EnvSettings("two_door", DiscoverySettings(threshold_actions=("interact",), truth_resolution=0.5,
                                                          max_conds_px=None)),
}


def settings_for(env: str) -> EnvSettings:
    """The settings record of ``env`` (a KeyError names the known envs)."""
    try:
        return SETTINGS[env]
    except KeyError:
        raise KeyError(f"env {env!r}: no settings (known: {', '.join(sorted(SETTINGS))})") from None
