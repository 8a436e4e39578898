"""icwm_mj.sweep."""
