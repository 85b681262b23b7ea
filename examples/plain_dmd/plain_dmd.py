"""Plain DMD with control on instant samples, in the DMDc's place: an identifier of your own.

A task of the target (rt_target.core.task): at 10 Hz it reads the frame of the plant's
measurements since its last release and keeps the newest row, the measured state
x = [beta, p, r, phi] and deflections u = [da, dr] at its release tick. At the first
release at or after the end of training it fits

    x[k+1] = A x[k] + B u[k]      (least squares over every pair of consecutive releases)

and publishes that discrete model, acting one period later (when the MPC takes it). This is
the thesis's DMDc as the thesis states it (instant samples, no sensor alignment, no
nonlinear terms, no truncation), in 40 lines of numpy; the built-in DMDc (dmdc_node) adds
what the evidence in docs/dmdc.md asks for. Nothing else of the target knows this task:
its scenario (scenario.toml beside this file) puts it in the DMDc's place.
"""

from __future__ import annotations

import numpy as np

from dmdc_node.evaluation import mode_errors_pct
from rt_target.core.linear_model import LinearModel
from rt_target.core.signals import ModelUpdate
from rt_target.core.task import Input, entry_of

STATES, INPUTS = slice(0, 4), slice(4, 6)  # columns of a frame row: beta, p, r, phi, da, dr


class PlainDmdTask:
    inputs = {"frame": Input("frame", "trigger")}
    outputs = {"model": "model"}
    config_table = None

    def __init__(self, scenario, entry=None):
        entry = entry_of(scenario, PlainDmdTask, entry)
        self.name = entry.name
        self.period_ticks = entry.period_ticks
        self.dt_s = entry.period_ticks * scenario.tick_s
        self.fit_tick = -(-scenario.training_end_tick // self.period_ticks) * self.period_ticks

    def initial_state(self) -> dict:
        return {"rows": (), "model": None, "error": None}

    def step(self, state: dict, inputs) -> tuple[dict, dict]:
        frame, release = inputs["frame"], inputs["release"]
        if state["model"] is not None or state["error"] is not None or frame.tick > self.fit_tick:
            return state, {"model": None}
        rows = state["rows"] + ((frame.tick, np.array(frame.rows[-1], dtype=float)),)
        state = {**state, "rows": rows}
        if frame.tick < self.fit_tick:
            return state, {"model": None}
        # Pairs of consecutive releases only: a lost frame leaves a gap no pair spans.
        pairs = [(a, b) for (ta, a), (tb, b) in zip(rows, rows[1:]) if tb - ta == self.period_ticks]
        if len(pairs) < 12 or not all(np.all(np.isfinite(np.concatenate(p))) for p in pairs):
            why = f"{len(pairs)} usable pairs of samples: too few, or not finite"
            return {**state, "error": why}, {"model": None, "events": [("identification_refused", frame.tick, {"error": why})]}
        omega = np.array([np.concatenate([a[STATES], a[INPUTS]]) for a, _ in pairs])  # (m, 6): [x_k, u_k]
        target = np.array([b[STATES] for _, b in pairs])  # (m, 4): x_k+1
        theta, *_ = np.linalg.lstsq(omega, target, rcond=None)  # [A B]^T
        model = LinearModel(theta[:4].T, theta[4:].T, self.dt_s)
        residual = target - omega @ theta
        report = {"source": "plain DMD", "pairs": len(pairs), "rms_residual": np.sqrt(np.mean(residual**2, axis=0)).tolist()}
        update = ModelUpdate(release.step, release.effective_tick, model, report)
        return {**state, "model": model}, {"model": update}

    @staticmethod
    def report(state: dict) -> dict:
        """Whether it published, and its modes' errors against the thesis's Table 4.4
        eigenvalues (the built-in DMDc's figure, so the run's tables compare the two)."""
        model = state["model"]
        if model is None:
            return {"published": False, "error": state["error"] or "no model yet"}
        eigenvalues = model.continuous_eigenvalues()
        return {
            "published": True,
            "error": None,
            "mode_error_pct": mode_errors_pct(eigenvalues),
            "eigenvalues_continuous": [[float(e.real), float(e.imag)] for e in eigenvalues],
        }
