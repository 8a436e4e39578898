"""icwm_mj.discovery."""
