"""Adaptive DMDc: recursive least squares with forgetting, and when its models are published."""

from pathlib import Path

import numpy as np
import pytest

from dmdc_node import adaptive
from plant_node.linearize import true_discrete_model
from rt_target.sim.engine import simulate
from rt_target.config.scenario import load_scenario

SHORT = Path(__file__).parent / "scenarios" / "short.toml"


def pairs(A, B, steps, rng):
    """Columns omega = [x; u] and x_next of a noise-free system under random inputs."""
    n, m = B.shape
    x = rng.standard_normal(n) * 0.1
    omega, x_next = [], []
    for _ in range(steps):
        u = rng.standard_normal(m) * 0.05
        nxt = A @ x + B @ u
        omega.append(np.concatenate([x, u]))
        x_next.append(nxt)
        x = nxt if np.linalg.norm(nxt) < 10 else rng.standard_normal(n) * 0.1
    return np.array(omega).T, np.array(x_next).T


def textbook_rls(omega, x_next, forgetting, P0, G0):
    """The P-form recursion (Ljung; Astrom & Wittenmark) the information form must equal."""
    P, G = P0.copy(), G0.copy()
    for phi, y in zip(omega.T, x_next.T):
        k = P @ phi / (forgetting + phi @ P @ phi)
        G = G + np.outer(y - G @ phi, k)
        P = (P - np.outer(k, phi @ P)) / forgetting
    return G


def test_information_form_equals_the_textbook_rls():
    rng = np.random.default_rng(0)
    A, B = true_discrete_model(0.1).A, true_discrete_model(0.1).B
    omega0, next0 = pairs(A, B, 50, rng)
    est = adaptive.start(omega0, omega0, next0)
    G0 = adaptive.solve(est)
    # a different system from here on, seen with noise on x_next
    omega1, next1 = pairs(A * 0.98, B * 1.1, 200, rng)
    next1 = next1 + rng.standard_normal(next1.shape) * 1e-4
    for phi, y in zip(omega1.T, next1.T):
        est = adaptive.add(est, phi, phi, y, 0.97)
    np.testing.assert_allclose(adaptive.solve(est), textbook_rls(omega1, next1, 0.97, np.linalg.inv(omega0 @ omega0.T), G0),
                               rtol=1e-6, atol=1e-9)  # fmt: skip


def test_forgetting_converges_to_the_new_model_and_no_forgetting_does_not():
    rng = np.random.default_rng(1)
    A, B = true_discrete_model(0.1).A, true_discrete_model(0.1).B
    A2, B2 = A @ np.diag([1.0, 0.95, 1.0, 1.0]), B * 1.2  # weaker roll damping, stronger surfaces
    omega0, next0 = pairs(A, B, 300, rng)
    omega1, next1 = pairs(A2, B2, 400, rng)
    results = {}
    for forgetting in (0.97, 1.0):
        est = adaptive.start(omega0, omega0, next0)
        for phi, y in zip(omega1.T, next1.T):
            est = adaptive.add(est, phi, phi, y, forgetting)
        results[forgetting] = adaptive.solve(est)
    target = np.hstack([A2, B2])
    # The old system's pairs keep a weight of 0.97^400 ~ 5e-6: the estimate is the new model.
    assert np.linalg.norm(results[0.97] - target) < 1e-4
    # Without forgetting the estimate stays a compromise between the two systems.
    assert np.linalg.norm(results[1.0] - target) > 1e-2


def test_effective_memory():
    assert adaptive.effective_memory(0.996) == 250
    assert adaptive.effective_memory(1.0) > 10**8
    with pytest.raises(ValueError, match="forgetting = 1.5"):
        adaptive.add(adaptive.start(np.ones((1, 2)), np.ones((1, 2)), np.ones((1, 2))), [1.0], [1.0], [1.0], 1.5)


@pytest.fixture(scope="module")
def adaptive_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("adaptive") / "a.toml"
    path.write_text("[dmdc]\nadaptive = true\nupdate_every_s = 0.5\n")
    scenario = load_scenario([SHORT, path])
    return scenario, simulate(scenario, "mpc")


def test_models_are_published_every_update_period_effective_one_dmdc_period_later(adaptive_run):
    scenario, result = adaptive_run
    ticks = [u.effective_tick for u in result.model_updates]
    discovery = scenario.training_end_tick  # 3000 in the short scenario
    expected = [discovery + 100] + [t + 100 for t in range(discovery + 500, scenario.total_ticks, 500)]
    assert ticks == expected
    assert [u.step for u in result.model_updates] == [(t - 100) // 100 for t in expected]
    assert all(u.report["source"] == "adaptive" for u in result.model_updates[1:])
    history = result.identification["adaptive"]["history"]
    assert [h["tick"] for h in history] == [t - 100 for t in expected[1:]]


def test_the_mpc_flies_each_model_from_its_effective_tick(adaptive_run):
    """Stop the lockstep just before and just after an update's effective tick: the MPC's
    model changes exactly there (rt_target/core/rate_transition.py semantics)."""
    from rt_target.sim.engine import Engine

    scenario, result = adaptive_run
    update = result.model_updates[3]
    run = Engine(scenario)
    before = run.advance(run.start(), update.effective_tick).checkpoint  # ticks < effective tick
    after = run.advance(before, update.effective_tick + 1).checkpoint  # the release at the effective tick
    assert before.states["mpc"].model_step == result.model_updates[2].step
    assert after.states["mpc"].model_step == update.step
    np.testing.assert_array_equal(after.states["mpc"].model.A, update.model.A)


def test_adaptive_models_converge_on_the_clean_aircraft(adaptive_run):
    """Clean data: every republished model stays as good as the batch one (the data agree)."""
    _, result = adaptive_run
    first = result.identification["mode_error_pct"]["dutch_roll"]
    last = result.identification["adaptive"]["history"][-1]["mode_error_pct"]["dutch_roll"]
    assert last < max(2 * first, 2.0)
