"""The 10 Hz DMDc task: what one DMDc release does, whoever schedules it.

Per release (tick i*N): condition the frame's 1 kHz rows (sensor alignment), turn the
interval that just ended into one snapshot row, and keep it. At the first release at or
after the end of training the model is discovered once from the training snapshots and
published, effective one DMDc period later; a refusal publishes nothing and is kept for
the report. Sampling goes on through validation so the report can hold the validation
fit, then stops. Pure: no clocks, no IO; the state is explicit and never mutated.

Lost data: a frame that never came, or one that cannot be used (the wrong shape, a
non-finite value), is a gap. The conditioning filters restart from rest on the next frame
and the snapshots of the intervals a gap or the filters' start transient touches are
dropped; each snapshot keeps its interval number, so pairs form only between consecutive
intervals. The identification uses every pair that remains, reports how many it lost, and
refuses only when too few remain to determine the model.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dmdc_node import adaptive
from dmdc_node.conditioning import make_conditioner
from dmdc_node.dmdc import DmdcDataError
from dmdc_node.evaluation import as_pair, mode_errors_pct
from dmdc_node.identify import (Identification, consecutive_runs, fit_report, identification_report, identify,
                                residual_covariance)
from dmdc_node.instrumental import INSTRUMENT_LAG
from dmdc_node.sampling import IntervalSampler
from plant_node.linearize import trim_linearization
from rt_target.core.linear_model import LinearModel
from rt_target.core.modes import label_modes
from dmdc_node.config import DmdcConfig, parse_dmdc, rate_text
from rt_target.core.rate_transition import RateTransition
from rt_target.core.signals import MEASUREMENT_CHANNELS, DmdcFrame, ModelUpdate
from rt_target.core.task import Input, entry_of


@dataclass(frozen=True)
class DmdcState:
    next_tick: int  # the tick of the frame expected next
    filters: tuple  # conditioner state, one array per channel
    last_row: np.ndarray | None  # conditioned row of the last tick seen (start of the open interval)
    snapshots: tuple[np.ndarray, ...]  # one snapshot row per completed interval kept, in time order
    snapshot_steps: tuple[int, ...] = ()  # the interval number k of each (its x_k is at tick k*N)
    data_problem: str | None = None  # the first frame lost or refused, in words
    lost_frames: int = 0  # frames that never came (a gap before the frame that did)
    refused_frames: int = 0  # frames that came but could not be used (shape, non-finite values)
    resume_tick: int = 0  # after a gap, intervals starting before this tick are dropped (filters settling)
    discovery_tick: int | None = None  # the release at which discovery happened (or refused)
    training_count: int = 0  # snapshots used for discovery
    identification: Identification | None = None
    error: str | None = None  # why discovery refused, if it did
    sampling_done: bool = False
    recursive: adaptive.RecursiveEstimate | None = None  # adaptive only: the running sums after discovery
    adaptive_history: tuple = ()  # adaptive only: (tick, mode_error_pct, model) of each model published
    adaptive_refused: int = 0  # adaptive only: updates not published (and why, the last time)
    adaptive_note: str | None = None


class DmdcTask:
    inputs = {"frame": Input("frame", "trigger")}
    outputs = {"model": "model"}
    config_table = "dmdc"

    @staticmethod
    def parse_config(reader, entry, graph) -> DmdcConfig:
        return parse_dmdc(reader, entry.period_ticks, entry.rate_hz)

    def __init__(self, scenario, entry=None):
        entry = entry_of(scenario, DmdcTask, entry)
        self.name = entry.name
        cfg = scenario.config_of(entry.name)
        self.period_ticks = entry.period_ticks
        self.transition = RateTransition(self.period_ticks)
        self.dt_s = self.period_ticks * scenario.tick_s
        self.conditioner = make_conditioner(cfg.sensor_alignment, scenario.tick_s)
        self.settle_ticks = self.conditioner.settle_ticks()
        self.sampler = IntervalSampler(cfg.input_sampling, tuple(cfg.nuisance_terms), self.period_ticks)
        self.rank = int(cfg.rank)
        self.regression = cfg.regression
        # Extra regressors derived from the measured states carry their noise; the slopes of
        # the deflections do not (while the loop is open).
        n_terms = len(cfg.nuisance_terms)
        self.noisy_extras = (False,) * (len(self.sampler.extra_names) - n_terms) + (True,) * n_terms
        self.adaptive = bool(cfg.adaptive)
        self.forgetting = float(cfg.forgetting)
        self.update_every_s = float(cfg.update_every_s)
        self.update_every_ticks = round(cfg.update_every_s * scenario.tick_hz)
        rows = self.sampler.width
        if self.rank > rows:
            raise ValueError(
                f"[dmdc] rank = {self.rank}: Omega has {rows} rows here (4 states, 2 inputs and "
                f"{rows - 6} extra regressors: {', '.join(self.sampler.extra_names) or 'none'}); use 0..{rows}"
            )
        # Discovery at the first release at or after the end of training.
        self.discovery_tick = -(-scenario.training_end_tick // self.period_ticks) * self.period_ticks
        self.sampling_end_tick = scenario.control_start_tick
        self.training_window_s = (0.0, self.discovery_tick * scenario.tick_s)
        self.validation_window_s = (self.training_window_s[1], self.sampling_end_tick * scenario.tick_s)
        self.control_start_tick = scenario.control_start_tick
        self.validation_rows = scenario.control_start_tick // self.period_ticks  # snapshots up to the control phase
        if self.adaptive:
            self.sampling_end_tick = scenario.total_ticks  # an adaptive model keeps learning to the end
        # The truth a discovered model is scored against: the clock task's own linearisation
        # (an aircraft of one's own brings its own), and its modes in place of Table 4.4's
        # when it is not the thesis's aircraft.
        clock_cls = scenario.graph.task_class(scenario.graph.clock.name)
        jacobian = getattr(clock_cls, "linearization", trim_linearization)()
        self.true_model = jacobian.discretize(self.dt_s)
        self.jacobian_eigenvalues = jacobian.eigenvalues()
        own_modes = getattr(clock_cls, "mode_reference", "table_4_4") == "linearization"
        self.mode_references = label_modes(self.jacobian_eigenvalues) if own_modes else None
        self.method = (
            f"DMDc (eq 2.11) at {self.dt_s:g} s from the {rate_text(scenario.tick_s)} measurement rows. Alignment: "
            f"{self.conditioner.describe()}. Sampling: {self.sampler.describe()}. "
            f"Truncation rank {self.rank or 'none'}; G solved by {self.regression.replace('_', ' ')}; "
            "published A_d (4x4) and the deflection columns of B_d (4x2)."
            + (
                f" Adaptive: re-estimated from every new snapshot with forgetting {self.forgetting:g} "
                f"(recursive least squares in information form), republished every {cfg.update_every_s:g} s."
                if self.adaptive else ""
            )
        )
        self.options = {
            "input_sampling": cfg.input_sampling,
            "sensor_alignment": cfg.sensor_alignment,
            "nuisance_terms": list(cfg.nuisance_terms),
            "rank": self.rank,
            "extra_regressors": list(self.sampler.extra_names),
            "sample_period_s": self.dt_s,
            "regression": cfg.regression,
            "adaptive": self.adaptive,
            **({"forgetting": self.forgetting, "update_every_s": cfg.update_every_s} if self.adaptive else {}),
        }

    def initial_state(self) -> DmdcState:
        return DmdcState(next_tick=0, filters=(), last_row=None, snapshots=())

    # ------------------------------------------------------------ stepping

    def step(self, state: DmdcState, inputs) -> tuple[DmdcState, dict]:
        """`inputs`: the "frame" of the release tick (and its "release")."""
        frame = inputs["frame"]
        state, update = self.take_frame(state, frame)
        events = []
        if update is not None:
            events.append(("model_published", frame.tick, {"step": update.step, "effective_tick": update.effective_tick,
                                                           "mode_error_pct": update.report.get("mode_error_pct")}))
        elif frame.tick == self.discovery_tick and state.error is not None:
            events.append(("identification_refused", frame.tick, {"error": state.error}))
        return state, ({"model": update, "events": events} if events else {"model": update})

    def take_frame(self, state: DmdcState, frame: DmdcFrame) -> tuple[DmdcState, ModelUpdate | None]:
        """One frame, the DMDc's step: its snapshot, and a model when one is published."""
        if state.sampling_done:
            return state, None
        count = len(state.snapshots)
        state = self._take(state, frame)
        appended = len(state.snapshots) > count
        if frame.tick >= self.sampling_end_tick:
            state = replace(state, sampling_done=True)
        if state.discovery_tick is None and frame.tick >= self.discovery_tick:
            return self._discover(state, frame.tick)
        if state.recursive is not None and frame.tick > state.discovery_tick and appended:
            return self._adapt(state, frame.tick)
        return state, None

    def _refuse_frame(self, state: DmdcState, frame: DmdcFrame, why: str) -> DmdcState:
        """A frame that cannot be used: it counts as lost, and the next one starts afresh."""
        return replace(state, refused_frames=state.refused_frames + 1, data_problem=state.data_problem or why)

    def _take(self, state: DmdcState, frame: DmdcFrame) -> DmdcState:
        """Condition the frame's rows and add the snapshot of the interval they close."""
        rows = np.asarray(frame.rows, dtype=float)
        expected_rows = 1 if frame.tick == 0 else self.period_ticks
        if frame.tick < state.next_tick or frame.tick % self.period_ticks:
            return self._refuse_frame(state, frame, f"a frame of tick {frame.tick} when tick {state.next_tick} "
                                                    "was due: out of order or off the DMDc's releases")  # fmt: skip
        if rows.shape != (expected_rows, len(MEASUREMENT_CHANNELS)):
            return self._refuse_frame(state, frame, f"the frame of tick {frame.tick} has shape {rows.shape}, "
                                                    f"not {expected_rows} rows of {len(MEASUREMENT_CHANNELS)}")  # fmt: skip
        bad = np.argwhere(~np.isfinite(rows))
        if bad.size:
            row, col = bad[0]
            tick = frame.tick - rows.shape[0] + 1 + row
            return self._refuse_frame(state, frame, f"non-finite measurement {rows[row, col]} of "
                                                    f"'{MEASUREMENT_CHANNELS[col]}' at tick {tick}")  # fmt: skip
        lost = (frame.tick - state.next_tick) // self.period_ticks
        if lost and state.data_problem is None:
            state = replace(state, data_problem=f"the frame of tick {state.next_tick} was lost")
        resume_tick = state.resume_tick
        last_row = state.last_row
        if state.last_row is None or lost:
            filters = self.conditioner.rest_state(rows[0])
            if state.last_row is not None or lost:  # a restart after a gap: let the filters settle
                resume_tick = frame.tick - rows.shape[0] + 1 + self.settle_ticks
            last_row = None
        else:
            filters = state.filters
        filters, conditioned = self.conditioner.apply(filters, rows)
        snapshots, steps = state.snapshots, state.snapshot_steps
        interval_start = frame.tick - self.period_ticks
        if last_row is not None and interval_start >= resume_tick:
            interval = np.vstack([last_row[None, :], conditioned])
            snapshots = snapshots + (self.sampler.sample(interval),)
            steps = steps + (interval_start // self.period_ticks,)
        return replace(
            state,
            next_tick=frame.tick + self.period_ticks,
            filters=filters,
            last_row=conditioned[-1].copy(),
            snapshots=snapshots,
            snapshot_steps=steps,
            lost_frames=state.lost_frames + max(lost, 0),
            resume_tick=resume_tick,
        )

    @staticmethod
    def _gapped(steps) -> bool:
        return bool(steps) and steps[-1] - steps[0] + 1 != len(steps)

    def _discover(self, state: DmdcState, tick: int) -> tuple[DmdcState, ModelUpdate | None]:
        count = len(state.snapshots)
        steps = state.snapshot_steps if self._gapped(state.snapshot_steps) else None
        try:
            ident = identify(
                np.array(state.snapshots), self.sampler.extra_names, self.rank, self.dt_s, self.regression,
                self.noisy_extras, steps,
            )
        except DmdcDataError as exc:
            lost = f" (data lost before: {self._losses(state)})" if state.data_problem else ""
            refused = replace(state, discovery_tick=tick, training_count=count, error=f"no model published: {exc}{lost}")
            return refused, None
        state = replace(state, discovery_tick=tick, training_count=count, identification=ident)
        if self.adaptive:
            state = replace(state, recursive=self._recursive_start(np.array(state.snapshots), state.snapshot_steps))
        release = self.transition.release_at(tick)
        update = ModelUpdate(release.step, release.effective_tick, ident.model, self._report(state, validation=False))
        return state, update

    # ------------------------------------------------------------ adaptive

    def _instrument(self, rows, i: int, closed_loop: bool) -> np.ndarray:
        """The instrument of pair i (regressor row i): itself for least squares; for IV the
        noisy entries from row i - lag (the inputs too once the controller closes the loop)."""
        z = np.array(rows[i], dtype=float)
        if self.regression == "least_squares":
            return z
        noisy = np.zeros(z.size, dtype=bool)
        noisy[:4] = True
        noisy[6:] = self.noisy_extras
        if closed_loop:
            noisy[4:6] = True
            noisy[6:] = True
        z[noisy] = np.asarray(rows[i - INSTRUMENT_LAG])[noisy]
        return z

    def _pair_ok(self, steps, i: int) -> bool:
        """Rows i and i + 1 are consecutive intervals (and, for IV, row i's instrument too)."""
        lag = 0 if self.regression == "least_squares" else INSTRUMENT_LAG
        return i - lag >= 0 and steps[i + 1] - steps[i] == 1 and steps[i] - steps[i - lag] == lag

    def _recursive_start(self, rows: np.ndarray, steps) -> adaptive.RecursiveEstimate:
        """The batch's sums over the training pairs (the same pairs the discovery used)."""
        first = 0 if self.regression == "least_squares" else INSTRUMENT_LAG
        if not self._gapped(steps):
            pairs = range(first, rows.shape[0] - 1)
            omega = rows[first:-1].T
            z = np.array([self._instrument(rows, i, False) for i in pairs]).T
            return adaptive.start(omega, z, rows[first + 1 :, :4].T)
        pairs = [i for i in range(rows.shape[0] - 1) if self._pair_ok(steps, i)]
        z = np.array([self._instrument(rows, i, False) for i in pairs]).T
        return adaptive.start(rows[pairs].T, z, rows[[i + 1 for i in pairs], :4].T)

    def _adapt(self, state: DmdcState, tick: int) -> tuple[DmdcState, ModelUpdate | None]:
        """Add the pair the newest snapshot closes (none across a gap); publish at every update tick."""
        rows, steps = state.snapshots, state.snapshot_steps
        i = len(rows) - 2  # the newest row closes pair i
        if self._pair_ok(steps, i):
            closed_loop = steps[i] * self.period_ticks >= self.control_start_tick
            recursive = adaptive.add(state.recursive, rows[i], self._instrument(rows, i, closed_loop), rows[-1][:4],
                                     self.forgetting)  # fmt: skip
            state = replace(state, recursive=recursive)
        recursive = state.recursive
        if (tick - state.discovery_tick) % self.update_every_ticks:
            return state, None
        try:
            G = adaptive.solve(recursive)
            model = LinearModel(G[:, :4], G[:, 4:6], self.dt_s)
            problem = adaptive.model_problem(model)
        except DmdcDataError as exc:
            problem = str(exc)
        if problem is not None:
            return replace(state, adaptive_refused=state.adaptive_refused + 1,
                           adaptive_note=f"update at tick {tick} not published: {problem}"), None  # fmt: skip
        recent = np.array(rows[-adaptive.effective_memory(self.forgetting) :])
        errors = mode_errors_pct(model.continuous_eigenvalues(), self.mode_references)
        report = {
            "source": "adaptive",
            "tick": tick,
            "A_d": model.A.tolist(),
            "B_d": model.B.tolist(),
            "dt_s": self.dt_s,
            "eigenvalues_continuous": [as_pair(z) for z in sorted(model.continuous_eigenvalues(), key=lambda z: (z.real, z.imag))],
            "mode_error_pct": errors,
            "residual_covariance": residual_covariance(model, recent).tolist(),
            "effective_pairs": recursive.weight,
        }
        state = replace(state, adaptive_history=state.adaptive_history + ((tick, errors, model),))
        release = self.transition.release_at(tick)
        return state, ModelUpdate(release.step, release.effective_tick, model, report)

    def warm_up(self) -> dict:
        """A throwaway discovery before the real-time loop starts and memory is locked: the
        first one imports and allocates (150 ms inside the loop). On rows of the aircraft's
        linearisation driven by a fixed square-wave excitation, not on any run's data; its
        model, if it discovers one, is the node's warm-up traffic."""
        from dmdc_node.replay import frames

        tick_s = self.dt_s / self.period_ticks
        model = trim_linearization().discretize(tick_s)
        n = self.discovery_tick + 1
        hold = max(1, round(0.25 / tick_s))
        u = np.repeat(np.random.default_rng(0).uniform(-0.02, 0.02, (n // hold + 1, 2)), hold, axis=0)[:n]
        rows, x = np.empty((n, 6)), np.zeros(4)
        for k in range(n):
            rows[k, :4], rows[k, 4:] = x, u[k]
            x = model.A @ x + model.B @ u[k]
        state = self.initial_state()
        for frame in frames(rows, self.period_ticks):
            state, update = self.take_frame(state, frame)
            if update is not None:
                return {"model": update}
        return {}

    # ------------------------------------------------------------ reporting

    def report(self, state: DmdcState) -> dict | None:
        """The identification object for `rt-target sim --json`; None if the run ended
        before the discovery tick."""
        if state.discovery_tick is None:
            return None
        if state.identification is None:
            return {
                "error": state.error,
                "method": self.method,
                "options": self.options,
                "snapshots": state.training_count,
                "data": self._data_report(state),
            }
        report = self._report(state, validation=True)
        if self.adaptive:
            report["adaptive"] = {
                "forgetting": self.forgetting,
                "update_every_s": self.update_every_s,
                "dt_s": self.dt_s,
                "tick_s": self.dt_s / self.period_ticks,  # the history's ticks are the clock task's
                "published": len(state.adaptive_history),
                "refused": state.adaptive_refused,
                "note": state.adaptive_note,
                # each model whole: what an aircraft changing in flight is compared with (docs/study.md)
                "history": [{"tick": t, "mode_error_pct": e, "A_d": m.A.tolist(), "B_d": m.B.tolist()}
                            for t, e, m in state.adaptive_history],  # fmt: skip
            }
        return report

    def _losses(self, state: DmdcState) -> str:
        return (f"{state.lost_frames} frames lost, {state.refused_frames} refused; the first: "
                f"{state.data_problem}")  # fmt: skip

    def _data_report(self, state: DmdcState) -> dict:
        """What the identification had to work with, and what gaps cost it."""
        expected = max(0, self.discovery_tick // self.period_ticks - 1)
        ident = state.identification
        return {
            "lost_frames": state.lost_frames,
            "refused_frames": state.refused_frames,
            "first_problem": state.data_problem,
            "training_pairs_expected": expected,
            "training_pairs_used": None if ident is None else ident.pairs,
            "training_pairs_dropped": None if ident is None else expected - ident.pairs,
        }

    def _window(self, state: DmdcState, snapshots: np.ndarray, first_step: int, end_step: int):
        """The snapshot rows of intervals first_step .. end_step-1, as one run without a gap:
        the longest such run when data were lost (None if there are fewer than two rows)."""
        steps = np.asarray(state.snapshot_steps)
        inside = np.flatnonzero((steps >= first_step) & (steps < end_step))
        if inside.size < 2:
            return None
        runs = consecutive_runs(steps[inside])
        a, b = max(runs, key=lambda r: r[1] - r[0])
        return snapshots[inside[a] : inside[a] + (b - a)]

    def _report(self, state: DmdcState, validation: bool) -> dict:
        ident = state.identification
        snapshots = np.array(state.snapshots)
        if self._gapped(state.snapshot_steps) or state.snapshot_steps[:1] not in ((), (0,)):
            discovery_step = self.discovery_tick // self.period_ticks
            training = self._window(state, snapshots, 0, discovery_step)
            later = self._window(state, snapshots, discovery_step, self.validation_rows) if validation else None
        else:
            training = snapshots[: state.training_count]
            # Validation starts from the state at the discovery tick, the first snapshot after training.
            later = snapshots[state.training_count : self.validation_rows] if validation else None
        report = identification_report(
            ident,
            self.true_model,
            self.jacobian_eigenvalues,
            fit_report(ident.model, training, self.training_window_s),
            fit_report(ident.model, later, self.validation_window_s) if validation else None,
            self.method,
            self.options,
            self.mode_references,
        )
        # The same fit for the true linear model (eq 5.3) on the same samples: what a perfect
        # identification of the trim linearisation would score on this (nonlinear) flight.
        report["fit"]["true_model"] = {
            "training": fit_report(self.true_model, training, self.training_window_s),
            "validation": fit_report(self.true_model, later, self.validation_window_s) if validation else None,
        }
        report["discovery_tick"] = state.discovery_tick
        report["effective_tick"] = self.transition.release_at(state.discovery_tick).effective_tick
        report["data"] = self._data_report(state)
        if state.data_problem is not None and validation:
            report["validation_note"] = (f"data were lost ({self._losses(state)}): the fits are over the longest run "
                                         "of each window without a gap")  # fmt: skip
        return report
