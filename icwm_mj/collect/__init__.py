"""icwm_mj.collect."""
