"""The comparisons the thesis makes for a discovered model (sec. 5.1), as plain numbers.

- element errors of A_d, B_d against the true discrete model (eq 5.5, divided by the
  *discovered* element as the thesis prints it; also the conventional one, divided by
  the true element) and their means (eq 5.6);
- continuous-time eigenvalues per mode with percent error against Table 4.4;
- free-run prediction fit per state.
"""

from __future__ import annotations

import numpy as np

from rt_target.core.modes import MODES, label_modes
from rt_target.core import thesis


def element_error_pct(discovered: np.ndarray, true: np.ndarray, divide_by: str = "discovered") -> np.ndarray:
    """Eq 5.5, E = |X_dmdc - X_true| / |X_dmdc| * 100 (divide_by="discovered", as printed),
    or / |X_true| (divide_by="true", the conventional relative error). NaN where the
    divisor is exactly zero."""
    discovered = np.asarray(discovered, dtype=float)
    true = np.asarray(true, dtype=float)
    if discovered.shape != true.shape:
        raise ValueError(f"shapes differ: discovered {discovered.shape}, true {true.shape}")
    if divide_by not in ("discovered", "true"):
        raise ValueError(f"divide_by = {divide_by!r}: must be 'discovered' (eq 5.5) or 'true'")
    divisor = np.abs(discovered if divide_by == "discovered" else true)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(divisor > 0, np.abs(discovered - true) / divisor * 100.0, np.nan)


def mean_error_pct(errors: np.ndarray) -> float | None:
    """Eq 5.6: the mean of the element errors (elements with no defined error left out)."""
    defined = np.asarray(errors, dtype=float)
    defined = defined[np.isfinite(defined)]
    return float(defined.mean()) if defined.size else None


def mode_errors_pct(eigenvalues, references: dict[str, complex] | None = None) -> dict[str, float]:
    """|lambda - lambda_ref| / |lambda_ref| * 100 per mode (Tables 5.1, 5.4, 5.5)."""
    references = references or thesis.EIGENVALUES_TABLE_4_4
    labelled = label_modes(eigenvalues)
    return {m: float(abs(labelled[m] - references[m]) / abs(references[m]) * 100.0) for m in MODES}


def fit_pct(measured: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Per column: 100 (1 - ||y - y_hat|| / ||y - mean(y)||), 100 = perfect, 0 = no better
    than the mean, negative = worse (MATLAB's `compare` fit)."""
    measured = np.asarray(measured, dtype=float)
    predicted = np.asarray(predicted, dtype=float)
    spread = np.linalg.norm(measured - measured.mean(axis=0), axis=0)
    miss = np.linalg.norm(measured - predicted, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(spread > 0, 100.0 * (1.0 - miss / spread), np.nan)


def as_pair(z: complex) -> list[float]:
    return [float(np.real(z)), float(np.imag(z))]


def json_matrix(values: np.ndarray) -> list:
    """A matrix as nested lists with NaN as None, so that it is valid JSON."""
    return [[None if not np.isfinite(v) else float(v) for v in row] for row in np.atleast_2d(values)]
