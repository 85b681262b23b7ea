"""The thesis's printed figures we compare with (never tune against)."""

from __future__ import annotations

import numpy as np

# Eq 4.30, continuous linear model at trim; states [beta, p, r, phi], inputs [da, dr].
A_EQ_4_30 = np.array(
    [[-0.023, 0.342, -0.938, 0.064], [-3.77, -0.802, 0.208, 0.0], [0.98, -0.012, -0.107, 0.0], [0.0, 1.0, 0.364, 0.0]]
)
B_EQ_4_30 = np.array([[0.001, 0.019], [-5.87, 1.58], [-0.056, -0.796], [0.0, 0.0]])

# Table 4.4 (Table 5.1 prints the Dutch roll as -0.21 +- 1.436i).
EIGENVALUES_TABLE_4_4 = {
    "dutch_roll": complex(-0.21, 1.44),
    "roll": complex(-0.517, 0.0),
    "spiral": complex(0.0063, 0.0),
}
DUTCH_ROLL_TABLE_5_1 = complex(-0.21, 1.436)

# Eigenvalue errors of the discovered model, percent (Tables 5.1, 5.4, 5.5).
MODE_ERROR_PCT = {
    "clean": {"dutch_roll": 2.08, "roll": 0.82, "spiral": 28.22},
    "medium": {"dutch_roll": 1.26, "roll": 118.04, "spiral": 408.52},
    "high": {"dutch_roll": 2.57, "roll": 477.62, "spiral": 634.45},
}

# Control-phase results (Tables 5.8-5.13), by noise case and the thesis's controller ("MPC",
# or "CLAW", its classical law); a task names its counterpart (`thesis_counterpart`).
# beta_max is printed as a bound ("<= 2", "<= 5").
CONTROL_RESULTS = {
    ("clean", "MPC"): {"tau_r_s": 0.451, "beta_max_deg": 2.0, "ce_deg_s": {"dr": 82.9, "da": 60.58}, "cre_deg": {"dr": 221.18, "da": 183.50}},
    ("clean", "CLAW"): {"tau_r_s": 0.59, "beta_max_deg": 5.0, "ce_deg_s": {"dr": 74.39, "da": 73.08}, "cre_deg": {"dr": 113.79, "da": 109.67}},
    ("medium", "MPC"): {"tau_r_s": 0.457, "beta_max_deg": 2.5, "ce_deg_s": {"dr": 79.51, "da": 65.40}, "cre_deg": {"dr": 298.48, "da": 360.56}},
    ("medium", "CLAW"): {"tau_r_s": 0.592, "beta_max_deg": 5.0, "ce_deg_s": {"dr": 74.45, "da": 73.15}, "cre_deg": {"dr": 217.21, "da": 304.74}},
    ("high", "MPC"): {"tau_r_s": 0.463, "beta_max_deg": 5.0, "ce_deg_s": {"dr": 78.89, "da": 78.06}, "cre_deg": {"dr": 233.81, "da": 471.2}},
    ("high", "CLAW"): {"tau_r_s": 0.594, "beta_max_deg": 5.0, "ce_deg_s": {"dr": 74.72, "da": 73.62}, "cre_deg": {"dr": 362.03, "da": 485.65}},
}  # fmt: skip

# Table 5.9 robustness (clean): gain margin dB and delay margin s at each actuator input.
MARGINS = {
    "MPC": {"gm_db": {"da": 8.13, "dr": 8.76}, "dm_s": {"da": 0.2, "dr": 0.15}},
    "CLAW": {"gm_db": {"da": 8.13, "dr": 9.54}, "dm_s": {"da": 0.16, "dr": 0.35}},
}
