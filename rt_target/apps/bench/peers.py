"""Peers of our pieces, measured in the same run as ours on the same inputs: what the
pieces would cost done another way, and whether they agree.

- DMDc fit: dmdc_node's `Dmdc`, PyDMD's `DMDc` (full rank) and numpy's least squares of
  X' on [X; U], on the same snapshots (a 4-state, 2-input system, 250 snapshots: the
  default scenario's 25 s of training at 10 Hz); the largest difference of A and B.
- Transport floor: a raw AF_UNIX datagram socket between two processes, the same message
  bytes at the same rate as the zenoh figure, the receiver blocking on recv.
- The MPC's QP: Clarabel (as the MPC calls it), DAQP (warm-started from the previous
  step's working set, as the MPC calls it) and OSQP (at tolerances of 1e-9) on the
  QPs of a clean default flight's control phase, each QP solved by each from the same data.

Peers the runtime does not use (PyDMD, OSQP) are in the `bench` extra
(pip install 'rt-target[bench]'); a peer not installed is reported as such, not skipped
silently.
"""

from __future__ import annotations

import multiprocessing
import os
import socket
import struct
import time

import numpy as np

from dmdc_node.dmdc import Dmdc
from rt_target.apps.bench.dmdc import synthetic_snapshots
from rt_target.apps.bench.timing import call_stats_us, time_calls

NOT_INSTALLED = "not installed (pip install 'rt-target[bench]')"


def _pydmd_fit(X, U):
    from pydmd import DMDc

    model = DMDc(svd_rank=-1, svd_rank_omega=-1)
    model.fit(X, U)
    basis = model.basis
    return basis @ model.operator.as_numpy_array @ basis.conj().T, model.B


def _lstsq_fit(X, U):
    n = X.shape[0]
    omega = np.vstack([X[:, :-1], U])
    G = np.linalg.lstsq(omega.T, X[:, 1:].T, rcond=None)[0].T
    return G[:, :n], G[:, n:]


def _ours(X, U):
    fitted = Dmdc().fit(X, U)
    return fitted.A, fitted.B


def dmdc_peers(budget_s: float, n: int = 4, m: int = 250) -> dict:
    """Each fit's call time (us: median, p99, max) and its largest difference from ours."""
    X, U = synthetic_snapshots(n, m, seed=7)
    A, B = _ours(X, U)
    out = {"states": n, "snapshots": m}
    for name, fit in (("ours", _ours), ("pydmd", _pydmd_fit), ("numpy_lstsq", _lstsq_fit)):
        try:
            A_peer, B_peer = fit(X, U)
        except ImportError:
            out[name] = {"error": NOT_INSTALLED}
            continue
        out[name] = {**call_stats_us(time_calls(lambda: fit(X, U), budget_s, min_calls=5)),
                     "max_abs_diff": float(max(np.abs(A_peer - A).max(), np.abs(B_peer - B).max()))}  # fmt: skip
    return out


def _pin_fifo(cpu: int, priority: int) -> None:
    try:
        os.sched_setaffinity(0, {cpu})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        pass  # unprivileged: the floor is then measured at normal priority, and says so


def _datagram_sender(sock: socket.socket, sizes: dict, count: int, period_ns: int) -> None:
    _pin_fifo(1, 80)  # as the transport benchmark's sender: the plant's CPU and priority
    next_ns = time.monotonic_ns() + 50_000_000
    for size, nbytes in sizes.items():
        pad = b"\0" * max(0, nbytes - 8)
        for _ in range(count):
            while time.monotonic_ns() < next_ns:
                time.sleep(max(0.0, (next_ns - time.monotonic_ns() - 100_000) / 1e9))
            sock.send(struct.pack("<q", time.monotonic_ns()) + pad)
            next_ns += period_ns
    sock.send(b"")


def unix_datagram_floor(sizes: dict[str, int], count: int = 2000, rate_hz: float = 1000.0) -> dict:
    """One-way latency (us) of an AF_UNIX datagram between two processes, per message size."""
    receiver, sender = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    child = multiprocessing.get_context("fork").Process(
        target=_datagram_sender, args=(sender, sizes, count, int(1e9 / rate_hz)), daemon=True)  # fmt: skip
    privileged = os.geteuid() == 0
    child.start()
    _pin_fifo(0, 70)  # the MPC's CPU and priority
    out = {}
    try:
        for size in sizes:
            delays = np.empty(count)
            for i in range(count):
                data = receiver.recv(65536)
                delays[i] = (time.monotonic_ns() - struct.unpack_from("<q", data)[0]) / 1e3
            out[size] = {"bytes": sizes[size], "p50": float(np.median(delays)), "p99": float(np.percentile(delays, 99)),
                         "max": float(delays.max())}  # fmt: skip
        receiver.recv(65536)
    finally:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            os.sched_setaffinity(0, range(os.cpu_count() or 1))
        except (OSError, AttributeError):
            pass
        child.join(5)
        receiver.close()
        sender.close()
    out["realtime"] = privileged
    return out


def flight_qps(steps: int = 200) -> tuple[object, list]:
    """The MPC's QP (set up for DAQP too) and (f, b) of the first `steps` QPs a clean default
    flight's controller solves (the control phase's), taken from its own solve calls."""
    from dataclasses import replace

    from mpc_node.task import MpcTask
    from rt_target.config.scenario import load_scenario
    from rt_target.sim.engine import simulate

    scenario = load_scenario()
    task = MpcTask(scenario.with_config("mpc", replace(scenario.config_of("mpc"), solver="daqp")))
    problems, qps = [], []
    build = task.build_controller

    def building(model):
        controller = build(model)
        qp, solve = controller.qp, controller.qp.solve

        def recording(f, b, warm_start=None):
            if qp is qps[0] and len(problems) < steps:  # the first model's QP: one H for every problem
                problems.append((np.array(f, dtype=float), np.array(b, dtype=float)))
            return solve(f, b, warm_start)

        qp.solve = recording
        qps.append(qp)
        return controller

    task.build_controller = building
    simulate(task.scenario, "mpc", tasks={"mpc": task})
    return qps[0], problems


def _osqp_solve(qp):
    import osqp
    from scipy import sparse

    solver = osqp.OSQP()
    rows = qp.A.shape[0]
    solver.setup(P=sparse.csc_matrix(np.triu(qp.H)), q=np.zeros(qp.n_moves), A=sparse.csc_matrix(qp.A),
                 l=np.full(rows, -np.inf), u=np.ones(rows), eps_abs=1e-9, eps_rel=1e-9, max_iter=100_000,
                 polishing=False, verbose=False)  # fmt: skip

    def solve(f, b, _warm):
        solver.update(q=f, u=b)
        return np.asarray(solver.solve(raise_error=False).x, float), None

    return solve


def qp_peers(steps: int = 200, passes: int = 3) -> dict:
    """Each solver's CPU time per solve (us: median and p99 over every solve of every pass)
    on the flight's QPs, and its largest first-move and relative objective difference from
    Clarabel's answers."""
    qp, problems = flight_qps(steps)

    def clarabel(f, b, _warm):
        return qp.solve_clarabel(f, b).du, None

    def daqp(f, b, warm):
        solution = qp.solve_daqp(f, b, warm)
        return solution.du, (solution.active_set if solution.daqp_failure is None else None)

    solvers = {"clarabel": clarabel, "daqp": daqp}
    try:
        solvers["osqp"] = _osqp_solve(qp)
    except ImportError:
        pass
    answers = {}
    out = {"variables": qp.n_moves, "inequalities": qp.A.shape[0], "problems": len(problems), "solvers": {}}
    for name, solve in solvers.items():
        times = []
        for _ in range(passes):
            warm, answers[name] = None, []
            for f, b in problems:
                t0 = time.thread_time_ns()
                du, warm = solve(f, b, warm)
                times.append(time.thread_time_ns() - t0)
                answers[name].append(du)
        out["solvers"][name] = call_stats_us(times)
    reference = answers["clarabel"]
    for name in solvers:
        first = max(float(np.abs(s[:2] - r[:2]).max()) for s, r in zip(answers[name], reference))
        rel = max(abs(_objective(qp, s, f) - _objective(qp, r, f)) / max(1e-12, abs(_objective(qp, r, f)))
                  for s, r, (f, _) in zip(answers[name], reference, problems))  # fmt: skip
        out["solvers"][name].update(max_first_move_diff=first, max_objective_diff=float(rel))
    if "osqp" not in solvers:
        out["solvers"]["osqp"] = {"error": NOT_INSTALLED}
    return out


def _objective(qp, du, f) -> float:
    return float(0.5 * du @ qp.H @ du + f @ du)
