"""icwm_mj.scenes."""
