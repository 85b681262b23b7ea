"""The bench's peers: each agrees with ours on the same problem, or says it is not installed."""

from rt_target.apps.bench import peers, report
from rt_target.apps.bench.transport import message_bytes


def test_the_dmdc_peers_find_our_model():
    got = peers.dmdc_peers(0.05)
    assert got["ours"]["max_abs_diff"] == 0.0
    assert got["numpy_lstsq"]["max_abs_diff"] < 1e-12
    assert got["pydmd"] == {"error": peers.NOT_INSTALLED} or got["pydmd"]["max_abs_diff"] < 1e-12
    assert all(got[k]["median"] > 0 for k in ("ours", "numpy_lstsq"))


def test_the_transport_floor_times_every_message_of_each_size():
    sizes = message_bytes()
    floor = peers.unix_datagram_floor(sizes, count=200, rate_hz=2000)
    for size, nbytes in sizes.items():
        assert floor[size]["bytes"] == nbytes and 0 < floor[size]["p50"] <= floor[size]["p99"] <= floor[size]["max"]


def test_the_report_shows_each_peer_beside_ours_and_a_missing_one_as_missing():
    results = {"peers": {"dmdc": {"states": 4, "snapshots": 250,
                                  "ours": {"median": 250.0, "p99": 400.0, "max": 500.0, "max_abs_diff": 0.0},
                                  "pydmd": {"error": peers.NOT_INSTALLED},
                                  "numpy_lstsq": {"median": 50.0, "p99": 80.0, "max": 90.0, "max_abs_diff": 1.5e-15}},
                         "transport_floor": {"sample": {"bytes": 101, "p50": 20.0, "p99": 40.0, "max": 90.0},
                                             "realtime": True}},
               "transport": {"sizes": {"sample": {"one_way_us": {"p50": {"median": 60.0, "min": 55.0, "max": 70.0,
                                                                         "repeats": 3},
                                                                 "p99": {"median": 90.0, "repeats": 1}}}}}}  # fmt: skip
    text = "\n".join(report._peers(results))
    assert "| numpy least squares | 50.0 | 80.0 | 1.5e-15 |" in text
    assert "| PyDMD's DMDc (full rank) | — | — | not installed" in text and "n/a" not in text
    assert "| MPC sample (101 B) | 60.0 (55.0–70.0) | 20.0 | 90.0 | 40.0 |" in text


def test_daqp_and_osqp_solve_the_mpcs_qps_as_clarabel_does():
    got = peers.qp_peers(steps=40, passes=1)
    assert (got["variables"], got["inequalities"], got["problems"]) == (20, 80, 40)
    solvers = got["solvers"]
    assert solvers["clarabel"]["max_first_move_diff"] == 0.0
    assert solvers["daqp"]["max_first_move_diff"] < 5e-4  # Clarabel's own accuracy (docs/mpc.md)
    assert solvers["osqp"] == {"error": peers.NOT_INSTALLED} or solvers["osqp"]["max_first_move_diff"] < 5e-4
    assert all(solvers[s]["median"] > 0 for s in ("clarabel", "daqp"))
