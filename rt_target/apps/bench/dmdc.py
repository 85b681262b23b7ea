"""DMDc discovery time against the number of snapshots and of states, and the cost of
the DMDc task's own discovery step on the default scenario.

The grid fits dmdc_node's core `Dmdc` (the rank check on unit-RMS rows, the economy SVD
of Omega = [X; U], G = X' V S^-1 U*) to synthetic data from random stable systems of n
states and 2 inputs driven by white noise. The task's discovery step is the one the
real-time run pays at 25 s: the default scenario's plant is simulated to the end of
training, its 1 kHz measurements replayed through a `DmdcTask` frame by frame (as
lockstep and the real-time node hand them over), and the step that receives the frame
of the discovery tick is timed, again and again, from the same state (the task is pure).
"""

from __future__ import annotations

import numpy as np

from dmdc_node.dmdc import Dmdc
from dmdc_node.replay import frames
from dmdc_node.task import DmdcTask
from rt_target.apps.bench import BenchError
from rt_target.apps.bench.timing import call_stats_us, series_fits, spread_of, time_calls
from rt_target.sim.engine import simulate
from rt_target.config.scenario import load_scenario

STATES = (4, 8, 16, 32)
SNAPSHOTS = (100, 300, 1000, 3000, 10_000)
N_INPUTS = 2


def random_stable_system(n: int, n_inputs: int, rng: np.random.Generator, radius: float = 0.95):
    """(A, B): A random with spectral radius `radius`, B random."""
    A = rng.standard_normal((n, n))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, n_inputs))


def synthetic_snapshots(n: int, m: int, seed: int = 0, n_inputs: int = N_INPUTS) -> tuple[np.ndarray, np.ndarray]:
    """X (n, m) from x+ = A x + B u with white-noise inputs U (n_inputs, m - 1)."""
    rng = np.random.default_rng(seed)
    A, B = random_stable_system(n, n_inputs, rng)
    U = rng.standard_normal((n_inputs, m - 1))
    X = np.empty((n, m))
    X[:, 0] = rng.standard_normal(n)
    for k in range(m - 1):
        X[:, k + 1] = A @ X[:, k] + B @ U[:, k]
    return X, U


def time_fit(n: int, m: int, budget_s: float) -> dict:
    X, U = synthetic_snapshots(n, m, seed=n * 100_003 + m)
    Dmdc().fit(X, U)  # first call outside the clock
    return call_stats_us(time_calls(lambda: Dmdc().fit(X, U), budget_s, min_calls=3))


def discovery_setup(scenario=None):
    """(task, state just before the discovery frame, that frame, ordinary frame pair) on
    the default scenario's own flight up to the discovery tick."""
    scenario = scenario or load_scenario()
    task = DmdcTask(scenario)
    end_tick = task.discovery_tick + 1
    trace = simulate(scenario, "classic", end_tick=end_tick).trace  # open loop until 50 s: the controller plays no part
    state = task.initial_state()
    ordinary = None
    for frame in frames(trace.measurement, task.period_ticks, trace.phase):
        if frame.tick == task.discovery_tick:
            return task, state, frame, ordinary
        if frame.tick == task.discovery_tick - task.period_ticks:
            ordinary = (state, frame)  # the last sampling-only step before discovery
        state, _ = task.take_frame(state, frame)
    raise BenchError(f"dmdc benchmark: no frame at the discovery tick {task.discovery_tick}")


def time_discovery(budget_s: float, setup=None) -> dict:
    """Per-call times of the discovery step and of an ordinary (sampling-only) step."""
    task, state, frame, (ordinary_state, ordinary_frame) = setup or discovery_setup()
    refused, update = task.take_frame(state, frame)
    if update is None:
        raise BenchError(f"dmdc benchmark: the DMDc task published no model at the discovery tick ({refused.error})")
    discovery = call_stats_us(time_calls(lambda: task.take_frame(state, frame), budget_s, min_calls=3))
    ordinary = call_stats_us(time_calls(lambda: task.take_frame(ordinary_state, ordinary_frame), budget_s / 2, min_calls=20))
    return {"discovery_us": discovery, "ordinary_step_us": ordinary, "snapshots": update.report["snapshots"],
            "regressors": 6 + len(task.sampler.extra_names), "discovery_tick": task.discovery_tick}  # fmt: skip


def run(repeats: int, budget_s: float, states=STATES, snapshots=SNAPSHOTS, progress=None) -> dict:
    cells = [(n, m) for n in states for m in snapshots]
    results: dict[tuple[int, int], list[dict]] = {cell: [] for cell in cells}
    if progress:
        progress("dmdc: simulating the default scenario to the discovery tick")
    setup = discovery_setup()
    task_repeats = []
    for r in range(repeats):
        for n, m in cells:
            if progress:
                progress(f"dmdc repeat {r + 1}/{repeats}: n={n} snapshots={m}")
            results[n, m].append(time_fit(n, m, budget_s))
        task_repeats.append(time_discovery(4 * budget_s, setup))
    summaries = [
        {"states": n, "inputs": N_INPUTS, "snapshots": m,
         "fit_us": {stat: spread_of(reps, stat) for stat in ("median", "p99")}}
        for (n, m), reps in results.items()
    ]  # fmt: skip
    median = {(c["states"], c["snapshots"]): c["fit_us"]["median"]["median"] for c in summaries}
    first = task_repeats[0]
    return {
        "data": "random stable systems (spectral radius 0.95), white-noise inputs, no truncation",
        "states": list(states),
        "snapshots": list(snapshots),
        "cells": summaries,
        "exponents": {
            "vs_snapshots": {str(n): series_fits(snapshots, [median[n, m] for m in snapshots]) for n in states},
            "vs_states": {str(m): series_fits(states, [median[n, m] for n in states]) for m in snapshots},
        },
        "task_discovery": {
            "scenario": "thesis-default",
            "snapshots": first["snapshots"],
            "regressors": first["regressors"],
            "discovery_tick": first["discovery_tick"],
            "discovery_us": {stat: spread_of(task_repeats, "discovery_us", stat) for stat in ("median", "p99")},
            "ordinary_step_us": {stat: spread_of(task_repeats, "ordinary_step_us", stat) for stat in ("median", "p99")},
        },
    }
