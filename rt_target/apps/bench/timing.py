"""How every benchmark times and summarises: per-call clocks, the spread across
repeats, growth exponents on log-log axes, and one BLAS thread like the node processes.

Conventions of the whole suite:
- a *repeat* times many calls and keeps their median and p99 (us);
- a figure is the median of its repeats' values, shown with their min and max
  (`spread`), so the spread is between repeats, not between calls;
- a ratio is formed inside each repeat from figures measured in that repeat, then
  summarised across repeats the same way.
"""

from __future__ import annotations

import contextlib
import ctypes
import time

import numpy as np

clock_ns = time.perf_counter_ns


def call_stats_us(values_ns) -> dict:
    """Median, p99 and max of per-call times given in ns, in us."""
    us = np.asarray(values_ns, dtype=float) / 1e3
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "max": float(us.max())}


def spread(values) -> dict:
    """A figure over repeats: the median of the repeats' values, their min and max."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return {"median": None, "min": None, "max": None, "repeats": 0}
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "repeats": int(v.size)}


def spread_of(repeats: list[dict], *path: str) -> dict:
    """`spread` of one entry of each repeat's dict, e.g. spread_of(reps, "step", "median")."""
    values = []
    for rep in repeats:
        value = rep
        for key in path:
            value = value[key]
        values.append(value)
    return spread(values)


def time_calls(fn, budget_s: float, min_calls: int = 5, max_calls: int = 100_000) -> list[int]:
    """Call `fn()` until `budget_s` has passed (at least `min_calls` times); each call's ns."""
    times = []
    deadline = clock_ns() + int(budget_s * 1e9)
    while len(times) < max_calls and (len(times) < min_calls or clock_ns() < deadline):
        t0 = clock_ns()
        fn()
        times.append(clock_ns() - t0)
    return times


def loglog_fit(x, y) -> dict | None:
    """Least-squares slope of log y on log x: y ~ c x^exponent over [min x, max x]."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = (x > 0) & (y > 0) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size < 2 or np.ptp(np.log(x)) == 0:
        return None
    lx, ly = np.log(x), np.log(y)
    slope, intercept = np.polyfit(lx, ly, 1)
    residual = ly - (slope * lx + intercept)
    return {
        "exponent": float(slope),
        "range": [float(x.min()), float(x.max())],
        "points": int(x.size),
        "rms_log_residual": float(np.sqrt(np.mean(residual**2))),
    }


def series_fits(x, y, upper_points: int = 3) -> dict:
    """`loglog_fit` over the whole series and over its `upper_points` largest sizes (where
    fixed per-call overheads matter least); "upper" is None for a series that short."""
    order = np.argsort(np.asarray(x, dtype=float))
    x, y = np.asarray(x, dtype=float)[order], np.asarray(y, dtype=float)[order]
    upper = loglog_fit(x[-upper_points:], y[-upper_points:]) if x.size > upper_points else None
    return {"full": loglog_fit(x, y), "upper": upper}


def _openblas():
    """The OpenBLAS library this process loaded (numpy's wheel bundles scipy-openblas), or None."""
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.lower() and ".so" in line})
    except OSError:
        return None
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in ("scipy_openblas", "openblas"):
            for suffix in ("64_", ""):
                get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                put = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    return get, put
    return None


@contextlib.contextmanager
def single_blas_thread():
    """One BLAS thread inside the block, as the launcher gives every node
    (OPENBLAS_NUM_THREADS=1). Yields the thread count in effect, or None if unknown."""
    calls = _openblas()
    if calls is None:
        yield None
        return
    get, put = calls
    before = get()
    put(1)
    try:
        yield get()
    finally:
        put(before)
