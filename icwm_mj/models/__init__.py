"""icwm_mj.models."""
