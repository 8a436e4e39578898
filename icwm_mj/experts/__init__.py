"""icwm_mj.experts."""
