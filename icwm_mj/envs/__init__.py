"""icwm_mj.envs."""
