"""The 3-D view's kinematics (plant_node/flight_path.py): heading from the yaw rate and the
bank, the track from the heading and the sideslip, the attitude as a quaternion."""

import math

import numpy as np
import pytest

from plant_node.aircraft import AircraftParams
from plant_node.flight_path import FlightPath, LivePose, airframe, euler_to_quaternion


def test_a_steady_turn_closes_its_circle_at_the_radius_the_turn_rate_gives():
    params = AircraftParams()
    phi, r = math.radians(30.0), math.radians(5.0)
    turn_rate = r * math.cos(phi) / math.cos(params.alpha_rad)  # psi' with q = 0, level flight at trim
    period = 2 * math.pi / turn_rate
    n = 20_000
    path = FlightPath(params)
    out = path.update(period / n, np.zeros(n), np.full(n, r), np.full(n, phi))
    assert out["position"].shape == (n, 3) and np.allclose(out["position"][:, 2], 0.0)  # the lateral model keeps altitude
    assert np.linalg.norm(out["position"][-1]) < 1e-3 * params.airspeed_m_s * period  # back where it began
    radius = np.max(np.linalg.norm(out["position"] - out["position"].mean(axis=0), axis=1))
    assert radius == pytest.approx(params.airspeed_m_s / turn_rate, rel=1e-3)


def test_sideslip_turns_the_track_off_the_heading_and_the_arrow_off_the_nose():
    path = FlightPath()
    beta = math.radians(10.0)
    out = path.update(1.0, [beta], [0.0], [0.0])
    north, east, _ = out["position"][0]
    assert math.atan2(east, north) == pytest.approx(beta)  # heading 0, track beta
    v = out["velocity_body"][0]
    assert math.atan2(v[1], v[0]) == pytest.approx(math.atan(math.tan(beta) / math.cos(AircraftParams().alpha_rad)))


def test_the_attitude_quaternion_is_psi_then_theta_then_phi():
    assert np.allclose(euler_to_quaternion([0.4], [0.0], [0.0]), [[math.sin(0.2), 0, 0, math.cos(0.2)]])
    assert np.allclose(euler_to_quaternion([0.0], [0.0], [1.0]), [[0, 0, math.sin(0.5), math.cos(0.5)]])
    q = euler_to_quaternion([0.3, -1.0], [0.2, 0.35], [2.0, -0.5])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)


def test_the_live_pose_integrates_across_batches_by_their_ticks():
    state = np.zeros((5, 16))
    state[:, 2] = 0.1  # r
    one = LivePose(0.001)
    whole = one.update({"step": np.arange(0, 50, 10), "state": state})
    two = LivePose(0.001)
    two.update({"step": np.arange(0, 30, 10), "state": state[:3]})
    split = two.update({"step": np.arange(30, 50, 10), "state": state[3:]})
    assert np.allclose(whole["position"][-1], split["position"][-1])
    assert len(airframe()) == 4 and all(strip.shape[1] == 3 for strip in airframe())
