"""The known nonlinear terms of the equations of motion, as extra DMDc regressors.

Why: DMDc fits the best *linear* map over the data's amplitude. The reference it is
judged against (eq 5.3, Table 4.4) is the linearisation at trim. With the default
excitation |beta| reaches ~3.8 deg, where the cubic sideslip terms of Table 4.2 change
C_l_beta by ~14 % and C_n_beta by ~10 % (describing function, 3/4 C_b3 beta_max^2), so a
linear fit is a secant, not the tangent, whatever the sampling. Fitting the terms below
alongside [x; u] and dropping their columns from the published model leaves A and B as
the trim linearisation. Only the form of the equations (docs/model.md, section 1) is used,
not a single coefficient:
  C = C_b3 beta^3 + C_b2 beta^2 + (linear)            -> beta2, beta3
  beta_dot contains g cos(alpha) sin(phi) / V          -> sin(phi) - phi
  phi_dot = p + r tan(alpha) cos(phi)                  -> r (cos(phi) - 1)
"""

from __future__ import annotations

import numpy as np

from dmdc_node.config import NUISANCE_TERMS

BETA, P, R, PHI = 0, 1, 2, 3


def nuisance_values(term: str, rows: np.ndarray) -> np.ndarray:
    """The term evaluated on each (conditioned) row [beta, p, r, phi, da, dr]."""
    beta, r, phi = rows[:, BETA], rows[:, R], rows[:, PHI]
    if term == "beta2":
        return beta * beta
    if term == "beta3":
        return beta * beta * beta
    if term == "sin_phi":
        return np.sin(phi) - phi
    if term == "r_cos_phi":
        return r * (np.cos(phi) - 1.0)
    raise ValueError(f"nuisance term {term!r}: must be one of {', '.join(NUISANCE_TERMS)}")


LABELS = {
    "beta2": "beta^2",
    "beta3": "beta^3",
    "sin_phi": "sin(phi) - phi",
    "r_cos_phi": "r (cos(phi) - 1)",
}
