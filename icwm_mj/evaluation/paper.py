"""The paper's reference numbers, in one place: what the report (:mod:`icwm_mj.sweep.report`), its
figures (:mod:`icwm_mj.viz.sweep`) and the analyses (:mod:`icwm_mj.analyses`) set our numbers beside.

Values are as printed in ``reference/paper.tex`` (table and section named beside each); the claims
C3–C6 they belong to are described in ``docs/claims.md``.
"""

from __future__ import annotations

PAPER = {   # the paper's stated numbers for Fig. 3 and the claims (main text Q(i)-(iii), app. structure-correlation)
    "c3_rho": -0.75,          # Spearman(σ, graph structural error), pooled over every env
    "c4_rho": -0.48,          # Spearman(σ, OOD error of the world model)
    "fig3d_rho": 0.62,        # pooled within-cell Spearman(graph error, adversarial error), main text
    "c5_before": 0.59,        # within-cell ρ(graph error, adversarial error), graph-using models
    "c5_awm": 0.69,           # the same for AWM (the placebo: it never sees the graph)
    "c5_after": -0.01,        # after conditioning on σ
}
PAPER_ED_GIVE_WAY = {   # tab:ed-all, give_way: (obs, regime) -> model -> sigma -> (e, r_z)
    ("full", "normal"): {"icwm": {0.99: (28.37, 48.96), 0.5: (13.55, 0.06), 0.01: (19.93, 0.29)},
                         "ricwm": {0.99: (93.88, 1.57), 0.5: (8.88, 1.79), 0.01: (26.56, 0.79)},
                         "awm": {0.99: (32.77, 81.97), 0.5: (10.06, 0.18), 0.01: (21.09, 0.19)},
                         "cvae": {0.99: (17.16, 2.46), 0.5: (11.73, 1.09), 0.01: (29.24, 0.91)}},
    ("full", "high"): {"icwm": {0.99: (60.66, 29.16), 0.5: (21.40, 0.36), 0.01: (22.20, 0.24)},
                       "ricwm": {0.99: (79.88, 1.56), 0.5: (8.08, 2.21), 0.01: (24.12, 0.80)},
                       "awm": {0.99: (56.98, 22.21), 0.5: (11.30, 0.66), 0.01: (18.77, 0.16)},
                       "cvae": {0.99: (7.89, 24.19), 0.5: (11.12, 1.47), 0.01: (28.61, 0.98)}},
    ("noisy", "normal"): {"icwm": {0.99: (9.28, 0.87), 0.5: (10.50, 0.07), 0.01: (19.59, 0.67)},
                          "ricwm": {0.99: (66.37, 1.31), 0.5: (10.41, 1.03), 0.01: (20.12, 0.80)},
                          "awm": {0.99: (9.09, 0.77), 0.5: (10.89, 0.10), 0.01: (20.34, 0.97)},
                          "cvae": {0.99: (24.13, 0.88), 0.5: (11.75, 1.71), 0.01: (22.41, 0.88)}},
    ("noisy", "high"): {"icwm": {0.99: (7.67, 1.74), 0.5: (11.03, 0.34), 0.01: (22.61, 0.74)},
                        "ricwm": {0.99: (77.58, 1.21), 0.5: (11.56, 0.89), 0.01: (20.90, 0.75)},
                        "awm": {0.99: (7.86, 2.17), 0.5: (10.99, 0.20), 0.01: (19.95, 0.65)},
                        "cvae": {0.99: (17.89, 1.27), 0.5: (11.49, 1.74), 0.01: (22.92, 0.88)}},
}
PAPER_SHIFT_GIVE_WAY = {   # tab:shift-all at interv. 0.01: (shift, obs, regime) -> model -> (rho_dyn, rho_pos)
    ("mirror", "full", "normal"): {"icwm": (1.1, 1.0), "ricwm": (1.0, 1.0), "awm": (1.1, 1.0), "cvae": (1.0, 1.0)},
    ("mirror", "full", "high"): {"icwm": (1.2, 0.9), "ricwm": (0.9, 0.8), "awm": (1.3, 1.2), "cvae": (1.0, 1.0)},
    ("mirror", "noisy", "normal"): {"icwm": (1.0, 1.0), "ricwm": (1.0, 1.0), "awm": (1.0, 1.0), "cvae": (1.0, 1.0)},
    ("mirror", "noisy", "high"): {"icwm": (1.1, 1.3), "ricwm": (1.0, 1.0), "awm": (1.0, 0.7), "cvae": (1.0, 1.0)},
    ("easy", "full", "normal"): {"icwm": (0.2, 3.1), "ricwm": (0.3, 4.6), "awm": (0.2, 2.4), "cvae": (0.4, 2.7)},
    ("easy", "full", "high"): {"icwm": (0.2, 3.4), "ricwm": (0.3, 4.9), "awm": (0.7, 2.1), "cvae": (0.4, 2.9)},
    ("easy", "noisy", "normal"): {"icwm": (0.3, 2.9), "ricwm": (0.3, 2.9), "awm": (0.3, 2.9), "cvae": (0.4, 2.6)},
    ("easy", "noisy", "high"): {"icwm": (0.4, 2.7), "ricwm": (0.3, 2.9), "awm": (0.3, 2.9), "cvae": (0.4, 2.6)},
}
PAPER_SHIFT_RANGES = {   # the paper's stated ranges at interv. 0.01 (Discussion of tab:shift-all)
    ("give_way", "mirror"): {"rho_dyn": (0.9, 1.3), "rho_pos": (0.7, 1.3)},
    ("give_way", "easy"): {"rho_dyn": (0.0, 0.7), "rho_pos": (2.1, 4.9)},
    ("two_door", "wrapped"): {"rho_dyn": (1.0, 1.1), "rho_pos": (1.1, 1.2)},
    ("two_door", "anti_causal"): {"rho_dyn": (2.4, 6.4), "rho_pos": (0.3, 1.7)},
    ("two_door", "rotated"): {"rho_dyn": (1.4, 3.6), "rho_pos": (1.4, 5.6)},
    ("two_door", "mirror"): {"rho_dyn": (0.6, 4.2), "rho_pos": (1.0, 3.0)},
    ("two_door", "stretched"): {"rho_dyn": (0.9, 2.4), "rho_pos": (1.7, 3.1)},
}

__all__ = ["PAPER", "PAPER_ED_GIVE_WAY", "PAPER_SHIFT_GIVE_WAY", "PAPER_SHIFT_RANGES"]
