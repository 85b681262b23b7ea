"""Making a process behave like a core of a real-time target, as far as the OS allows.

`apply_realtime` pins the calling thread to a CPU, gives it SCHED_FIFO priority, locks
the process's memory, sets the minimal timer slack, asks the kernel to keep CPUs out of
deep idle states (PM QoS, as cyclictest does) and freezes the garbage collector.
Each of these can be refused (no privilege, a CPU that does not exist, a container's
limits); then it is reported, never fatal, and the run carries on without it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import shutil
import threading
from dataclasses import dataclass, field

PR_SET_TIMERSLACK = 29
MCL_CURRENT, MCL_FUTURE = 1, 2
CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1

_libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_clock_nanosleep = _libc.clock_nanosleep
_clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]


def sleep_until_ns(deadline_ns: int) -> None:
    """Absolute sleep on CLOCK_MONOTONIC (no drift from computing relative durations).

    ctypes releases the GIL for the call, so other threads run meanwhile."""
    ts = _Timespec(deadline_ns // 1_000_000_000, deadline_ns % 1_000_000_000)
    while _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None) == 4:  # EINTR
        pass


@dataclass(frozen=True)
class RealtimeRequest:
    cpu: int | None
    fifo_priority: int | None = None
    lock_memory: bool = True
    timer_slack_ns: int | None = 1
    freeze_gc: bool = True
    cpu_dma_latency_us: int | None = 0
    """PM QoS request: keep CPUs out of deep idle states while the run lasts, as
    cyclictest does by default; a CPU that wakes from deep idle wakes late."""


_pm_qos_handle = None  # held open for the life of the process: closing it drops the request


def request_cpu_dma_latency(max_us: int) -> None:
    global _pm_qos_handle
    handle = open("/dev/cpu_dma_latency", "wb", buffering=0)
    handle.write(int(max_us).to_bytes(4, "little", signed=True))
    _pm_qos_handle = handle


@dataclass
class RealtimeReport:
    applied: list[str] = field(default_factory=list)
    not_applied: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"applied": self.applied, "not_applied": self.not_applied}


# The CPUs the process may use, read once at import, before any thread is pinned (after
# pinning, sched_getaffinity(0) would report the calling thread's narrower set).
_PROCESS_CPUS = frozenset(os.sched_getaffinity(0))


def dies_with_us(command: list[str], signal_name: str = "TERM") -> list[str]:
    """`command` so that the kernel signals it when the process that starts it dies, even by
    SIGKILL (util-linux's setpriv sets PR_SET_PDEATHSIG across the exec): a cyclictest left
    behind would go on waking above a CPU's real-time tasks. As it is where setpriv is missing."""
    setpriv = shutil.which("setpriv")
    return [setpriv, f"--pdeathsig={signal_name}", "--", *command] if setpriv else list(command)


def available_cpus() -> set[int]:
    return set(_PROCESS_CPUS)


def other_cpus(cpus: set[int]) -> set[int]:
    """The CPUs this process may use that are not in `cpus` (all of them if none are left)."""
    rest = available_cpus() - set(cpus)
    return rest or available_cpus()


def pin_thread(cpus: set[int]) -> None:
    """Affinity of the calling thread only (Linux: pid 0 means this thread); threads
    started later inherit it."""
    os.sched_setaffinity(0, cpus)


def tune_helper_threads(cpus: set[int], fifo_priority: int | None) -> list[str]:
    """Affinity and priority of every thread of this process but the calling one.

    Zenoh's I/O threads take a process's GIL now and then (to hand over or release
    Python objects). If a SCHED_OTHER I/O thread holding it is starved by a SCHED_FIFO
    task on its CPU, the process's own real-time thread cannot get the GIL back either:
    an unbounded priority inversion (we measured a 46 ms plant stall). So they run at a
    real-time priority above the compute tasks of the CPUs they share, where nothing but
    a higher-priority thread can hold them up. Threads they start later inherit this."""
    me = threading.get_native_id()
    problems = []
    for name in os.listdir("/proc/self/task"):
        tid = int(name)
        if tid == me:
            continue
        try:
            os.sched_setaffinity(tid, cpus)
            if fifo_priority is not None:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(fifo_priority))
        except (OSError, ProcessLookupError) as exc:
            problems.append(f"I/O thread {tid}: {getattr(exc, 'strerror', exc)}")
    return problems


def apply_realtime(request: RealtimeRequest) -> RealtimeReport:
    report = RealtimeReport()
    if request.cpu is not None:
        if request.cpu in available_cpus():
            try:
                pin_thread({request.cpu})
                report.applied.append(f"affinity CPU {request.cpu}")
            except OSError as exc:
                report.not_applied.append(f"affinity CPU {request.cpu} ({exc.strerror})")
        else:
            report.not_applied.append(
                f"affinity CPU {request.cpu} (this machine offers CPUs {sorted(available_cpus())})"
            )
    if request.fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(request.fifo_priority))
            report.applied.append(f"SCHED_FIFO {request.fifo_priority}")
        except (OSError, AttributeError) as exc:
            report.not_applied.append(f"SCHED_FIFO {request.fifo_priority} ({getattr(exc, 'strerror', exc)})")
    if request.lock_memory:
        if _libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            report.applied.append("mlockall")
        else:
            report.not_applied.append(f"mlockall ({os.strerror(ctypes.get_errno())})")
    if request.timer_slack_ns is not None:
        if _libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(request.timer_slack_ns), 0, 0, 0) == 0:
            report.applied.append(f"timer slack {request.timer_slack_ns} ns")
        else:
            report.not_applied.append(f"timer slack ({os.strerror(ctypes.get_errno())})")
    if request.cpu_dma_latency_us is not None:
        try:
            request_cpu_dma_latency(request.cpu_dma_latency_us)
            report.applied.append(f"cpu_dma_latency {request.cpu_dma_latency_us} us")
        except OSError as exc:
            report.not_applied.append(f"cpu_dma_latency {request.cpu_dma_latency_us} us ({exc.strerror})")
    if request.freeze_gc:
        gc.collect()
        gc.freeze()  # everything allocated so far is never scanned again
        gc.disable()
        report.applied.append("gc frozen and disabled in the loop")
    return report
