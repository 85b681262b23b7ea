"""From a sequence of snapshot rows to a published model and its identification report.

Offline and pure: the DMDc task calls it once at the discovery tick, the ablation study
calls it on recorded data. Only A and the deflection columns of B are published; the
columns of any extra regressor (input slopes, nonlinear terms) are fitted and dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmdc_node.dmdc import Dmdc, DmdcDataError
from dmdc_node.instrumental import InstrumentalDmdc
from dmdc_node.evaluation import (
    as_pair,
    element_error_pct,
    fit_pct,
    json_matrix,
    mean_error_pct,
    mode_errors_pct,
)
from rt_target.core.modes import MODES, label_modes
from dmdc_node.sampling import INPUT_NAMES, STATE_NAMES
from rt_target.core import thesis
from rt_target.core.linear_model import LinearModel

N_STATES, N_INPUTS = len(STATE_NAMES), len(INPUT_NAMES)


@dataclass(frozen=True)
class Identification:
    model: LinearModel  # discrete, the published A_d, B_d
    extra_coefficients: np.ndarray  # (4, q) the dropped columns of G
    singular_values: np.ndarray
    rank_used: int
    pairs: int
    residual_cov: np.ndarray | None = None  # (4, 4) of x_k+1 - A_d x_k - B_d u_k over the training pairs


def consecutive_runs(steps) -> list[tuple[int, int]]:
    """(start, stop) index ranges of the runs of consecutive interval numbers in `steps`."""
    steps = np.asarray(steps)
    if steps.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(steps) != 1) + 1
    starts = np.concatenate([[0], breaks])
    stops = np.concatenate([breaks, [steps.size]])
    return [(int(a), int(b)) for a, b in zip(starts, stops)]


def identify(
    snapshots: np.ndarray,
    extra_names: tuple[str, ...],
    rank: int,
    dt_s: float,
    regression: str = "least_squares",
    noisy_extras: tuple[bool, ...] | None = None,
    steps=None,
) -> Identification:
    """Fit DMDc to snapshot rows [x_k, u_k, extra_k] (one row per sample, in time order).

    regression "instrumental_variables" solves G by `InstrumentalDmdc`; `noisy_extras` says
    which extra regressors derive from the measured states (lagged as instruments; the
    deflections, measured without noise in open loop, instrument themselves). `steps`: the
    interval number of each row, when data were lost in between: only rows of consecutive
    intervals form pairs (None: every row follows the one before).

    Raises DmdcDataError when the data cannot identify a model, including a discovered
    A_d with an eigenvalue on the negative real axis: no continuous-time system sampled
    every dt_s produces one, so such a model does not describe the aircraft.
    """
    snapshots = np.asarray(snapshots, dtype=float)
    if snapshots.ndim != 2 or snapshots.shape[0] < 2:
        count = snapshots.shape[0] if snapshots.ndim == 2 else 0
        raise DmdcDataError(f"too few snapshots: {count}; DMDc needs at least two to form one pair")
    runs = consecutive_runs(steps) if steps is not None else [(0, snapshots.shape[0])]
    names = (STATE_NAMES, INPUT_NAMES + tuple(extra_names))
    lagged = (False,) * N_INPUTS + tuple(noisy_extras if noisy_extras is not None else (True,) * len(extra_names))
    if regression not in ("least_squares", "instrumental_variables"):
        raise ValueError(f"regression = {regression!r}: must be 'least_squares' or 'instrumental_variables'")
    if len(runs) == 1:
        X = snapshots[:, :N_STATES].T
        U = snapshots[:-1, N_STATES:].T
        if regression == "least_squares":
            dmdc = Dmdc(rank, *names).fit(X, U)
        else:
            dmdc = InstrumentalDmdc(rank, *names, lagged_inputs=lagged).fit(X, U)
        pairs = X.shape[1] - 1
    else:  # pairs within each run of consecutive intervals; none across a gap
        segments = [(snapshots[a:b - 1, :N_STATES].T, snapshots[a:b - 1, N_STATES:].T, snapshots[a + 1:b, :N_STATES].T)
                    for a, b in runs if b - a >= 2]  # fmt: skip
        if not segments:
            raise DmdcDataError("no two consecutive snapshots: every pair was touched by a gap in the data")
        if regression == "least_squares":
            X, U, X_next = (np.hstack(parts) for parts in zip(*segments))
            dmdc = Dmdc(rank, *names).fit(X, U, X_next)
        else:
            dmdc = InstrumentalDmdc(rank, *names, lagged_inputs=lagged).fit_segments(segments)
        pairs = sum(seg[0].shape[1] for seg in segments)
    A, B = dmdc.A, dmdc.B
    lam = np.linalg.eigvals(A)
    negative = [z for z in lam if abs(z.imag) <= 1e-12 and z.real <= 0]
    if negative:
        raise DmdcDataError(
            f"the discovered A_d has eigenvalue {negative[0].real:.4g} on the negative real axis: no continuous-time "
            f"system sampled every {dt_s} s has one, so the snapshots do not describe the aircraft"
        )
    model = LinearModel(A, B[:, :N_INPUTS], dt_s)
    return Identification(
        model, B[:, N_INPUTS:], dmdc.singular_values, dmdc.rank_used, pairs,
        residual_covariance(model, snapshots, runs),
    )  # fmt: skip


def residual_covariance(model: LinearModel, snapshots: np.ndarray, runs=None) -> np.ndarray:
    """Covariance of the published model's one-step residuals on snapshot rows: what it
    leaves unexplained per sample (model error, dropped regressors and noise alike); with
    `runs` (consecutive_runs), over the pairs within each run."""
    parts = []
    for a, b in runs or [(0, len(snapshots))]:
        x = snapshots[a:b, :N_STATES]
        u = snapshots[a:b - 1, N_STATES : N_STATES + N_INPUTS]
        parts.append(x[1:] - x[:-1] @ model.A.T - u @ model.B.T)
    residuals = parts[0] if len(parts) == 1 else np.vstack(parts)
    return np.atleast_2d(np.cov(residuals.T))


def free_run(model: LinearModel, snapshots: np.ndarray) -> np.ndarray:
    """Predicted states (m-1, 4) for samples 1..m-1, from sample 0's state and the samples'
    published inputs u_0..u_{m-2} only (no re-initialisation)."""
    x = snapshots[0, :N_STATES].copy()
    inputs = snapshots[:-1, N_STATES : N_STATES + N_INPUTS]
    out = np.empty((inputs.shape[0], N_STATES))
    for k, u in enumerate(inputs):
        x = model.A @ x + model.B @ u
        out[k] = x
    return out


def fit_report(model: LinearModel, snapshots: np.ndarray | None, window_s: tuple[float, float]) -> dict | None:
    """Fit % per state of the free-run prediction against the conditioned samples."""
    if snapshots is None or len(snapshots) < 2:
        return None
    predicted = free_run(model, snapshots)
    fits = fit_pct(snapshots[1:, :N_STATES], predicted)
    return {
        "window_s": [float(window_s[0]), float(window_s[1])],
        "samples": int(len(snapshots)),
        "fit_pct": {name: (None if not np.isfinite(f) else float(f)) for name, f in zip(STATE_NAMES, fits)},
    }


def identification_report(
    ident: Identification,
    true_model: LinearModel,
    plant_jacobian_eigenvalues: np.ndarray,
    training: dict | None,
    validation: dict | None,
    method: str,
    options: dict,
    mode_references: dict[str, complex] | None = None,
) -> dict:
    """The JSON-ready identification object (`rt-target sim --json`, ModelUpdate.report).
    `mode_references`: what `mode_error_pct` is against (None: Table 4.4)."""
    model = ident.model
    lam_c = model.continuous_eigenvalues()
    labelled = label_modes(lam_c)
    jacobian_modes = label_modes(plant_jacobian_eigenvalues)
    errors = {}
    for name, ours, theirs in (("A_d", model.A, true_model.A), ("B_d", model.B, true_model.B)):
        errors[name] = element_error_pct(ours, theirs, "discovered")
        errors[name + "_conventional"] = element_error_pct(ours, theirs, "true")
    ordered = sorted(lam_c, key=lambda z: (z.real, z.imag))
    return {
        "A_d": model.A.tolist(),
        "B_d": model.B.tolist(),
        "dt_s": model.dt_s,
        "states": list(STATE_NAMES),
        "inputs": list(INPUT_NAMES),
        "eigenvalues_continuous": [as_pair(z) for z in ordered],
        "modes": {
            m: {
                "eigenvalue": as_pair(labelled[m]),
                "table_4_4": as_pair(thesis.EIGENVALUES_TABLE_4_4[m]),
                "plant_jacobian": as_pair(jacobian_modes[m]),
            }
            for m in MODES
        },
        "mode_error_pct": mode_errors_pct(lam_c, mode_references),
        "mode_error_reference": "table_4_4" if mode_references is None else "plant_linearization",
        "mode_error_vs_plant_jacobian_pct": mode_errors_pct(lam_c, jacobian_modes),
        "element_error_pct": {
            "reference": "the plant's trim Jacobian, ZOH-discretised at dt_s (eq 5.3)",
            "definition": "eq 5.5 as printed: |X_dmdc - X_true| / |X_dmdc| * 100; 'conventional': / |X_true|",
            "A_d": json_matrix(errors["A_d"]),
            "B_d": json_matrix(errors["B_d"]),
            "mean_A_d": mean_error_pct(errors["A_d"]),
            "mean_B_d": mean_error_pct(errors["B_d"]),
            "conventional": {
                "A_d": json_matrix(errors["A_d_conventional"]),
                "B_d": json_matrix(errors["B_d_conventional"]),
                "mean_A_d": mean_error_pct(errors["A_d_conventional"]),
                "mean_B_d": mean_error_pct(errors["B_d_conventional"]),
            },
        },
        "fit": {
            "definition": "free-run prediction from the window's first sample with its published inputs, "
            "fit % = 100 (1 - |y - y_hat| / |y - mean y|) per state, against the conditioned samples",
            "training": training,
            "validation": validation,
        },
        "method": method,
        "options": options,
        "snapshots": ident.pairs,
        "rank_used": ident.rank_used,
        "singular_values": [float(s) for s in ident.singular_values],
        "residual_covariance": None if ident.residual_cov is None else ident.residual_cov.tolist(),
        "dropped_regressors": {
            name: [float(v) for v in column]
            for name, column in zip(options.get("extra_regressors", ()), ident.extra_coefficients.T)
        },
    }
