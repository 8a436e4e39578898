"""icwm-mj: causal world models of multi-agent physics from demonstrations, on MuJoCo."""

__version__ = "0.1.0"
