"""Chapter 5's printed figures the study sets beside ours, beyond `rt_target.core.thesis`:
the discovered models (eqs 5.4, 5.8, 5.9), the true discrete model (eq 5.3) and the
eigenvalues of Tables 5.1, 5.4, 5.5. Compared with, never tuned against.
"""

from __future__ import annotations

import numpy as np

from dmdc_node.evaluation import element_error_pct, mean_error_pct

# Eq 5.3: the trim linearisation, ZOH at 0.1 s, as printed (3 decimals).
A_D_TRUE = np.array([[0.991, 0.033, -0.093, 0.004], [-0.360, 0.917, 0.037, -0.001], [0.097, 0.001, 0.985, 0], [-0.016, 0.096, 0.038, 1]])
B_D_TRUE = np.array([[-0.009, 0.008], [-0.563, 0.15], [-0.005, -0.079], [-0.029, 0.006]])

# Eqs 5.4 (clean), 5.8 (medium), 5.9 (high): the thesis's discovered A_d, B_d.
DISCOVERED = {
    "clean": (
        np.array([[0.985, 0.033, -0.092, 0.006], [-0.421, 0.915, 0.034, -0.001], [0.085, -0.001, 0.985, 0], [-0.027, 0.094, 0.037, 1]]),
        np.array([[-0.011, 0.009], [-0.576, 0.159], [-0.009, -0.077], [-0.041, 0.009]]),
    ),
    "medium": (
        np.array([[0.977, 0.027, -0.111, 0.008], [-0.450, 0.896, -0.025, 0.007], [0.075, -0.008, 0.961, 0.003], [-0.029, 0.093, 0.029, 1]]),
        np.array([[-0.018, 0.007], [-0.600, 0.152], [-0.018, -0.079], [-0.042, 0.008]]),
    ),
    "high": (
        np.array([[0.951, 0.011, -0.167, 0.014], [-0.525, 0.850, -0.178, 0.026], [0.040, -0.029, 0.885, 0.011], [-0.036, 0.088, 0.008, 1.001]]),
        np.array([[-0.041, 0.002], [-0.665, 0.138], [-0.049, -0.086], [-0.050, 0.007]]),
    ),
}  # fmt: skip

# Tables 5.1, 5.4, 5.5: the discovered model's continuous eigenvalues (upper Dutch roll root).
EIGENVALUES = {
    "clean": {"dutch_roll": complex(-0.22, 1.46), "roll": complex(-0.513, 0), "spiral": complex(0.008, 0)},
    "medium": {"dutch_roll": complex(-0.21, 1.45), "roll": complex(-1.128, 0), "spiral": complex(0.032, 0)},
    "high": {"dutch_roll": complex(-0.19, 1.47), "roll": complex(-2.98, 0), "spiral": complex(0.046, 0)},
}
TRUE_EIGENVALUES = {"dutch_roll": complex(-0.21, 1.436), "roll": complex(-0.517, 0), "spiral": complex(0.0063, 0)}

# Sec. 5.1: the mean element errors the text quotes (eq 5.6), percent.
MEAN_ELEMENT_ERROR_TEXT = {
    "clean": "25 (A_d), 17 (B_d)",
    "medium": "about 50 % more than clean",
    "high": "double the medium case",
}

# Table 5.2: noise level of the measurements (eq 5.7), percent.
NOISE_LEVEL_PCT = {"medium": 7, "high": 15}


def thesis_element_errors(noise: str) -> dict:
    """Eq 5.5 on the thesis's own printed matrices (eq 5.4/5.8/5.9 against eq 5.3): its
    Figures 5.5, 5.9, 5.12 as far as 3 printed decimals allow."""
    A, B = DISCOVERED[noise]
    eA, eB = element_error_pct(A, A_D_TRUE), element_error_pct(B, B_D_TRUE)
    return {"A_d": eA, "B_d": eB, "mean_A_d": mean_error_pct(eA), "mean_B_d": mean_error_pct(eB)}
