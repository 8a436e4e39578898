"""icwm_mj.evaluation."""
