"""icwm_mj.viz."""
