"""The machine the figures come from, and how busy it was: read from /proc, never typed in."""

from __future__ import annotations

import os
import platform
import resource
import time

from rt_target.reports.provenance import package_versions

PACKAGES = ("numpy", "scipy", "clarabel", "eclipse-zenoh")
BUSY_FRACTION = 0.10  # of the whole machine, in the second before a measurement: "busy"


def _cpuinfo() -> dict[str, str]:
    """The first CPU's fields of /proc/cpuinfo."""
    fields = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if not line.strip():
                    break
                key, _, value = line.partition(":")
                fields[key.strip()] = value.strip()
    except OSError:
        pass
    return fields


def _cpu_model() -> str:
    info = _cpuinfo()
    name = info.get("model name") or platform.processor() or "unknown"
    extra = [f"family {info['cpu family']} model {info['model']}"] if "cpu family" in info and "model" in info else []
    extra += [f"{info[k]} {label}" for k, label in (("cpu MHz", "MHz"), ("cache size", "cache")) if k in info]
    return name + (f" ({', '.join(extra)})" if extra else "")


def _mem_total_gib() -> float | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return None


def _hypervisor() -> str | None:
    try:
        with open("/proc/cpuinfo") as f:
            if " hypervisor" in f.read():
                return "yes (the CPU flags say so)"
    except OSError:
        pass
    return None


def describe() -> dict:
    versions = package_versions(PACKAGES)
    return {
        "cpu_model": _cpu_model(),
        "cpus": os.cpu_count(),
        "cpus_usable": len(os.sched_getaffinity(0)),
        "ram_gib": _mem_total_gib(),
        "kernel": platform.release(),
        "virtual_machine": _hypervisor(),
        "python": platform.python_version(),
        "packages": versions,
    }


def _cpu_times() -> list[int]:
    with open("/proc/stat") as f:
        return [int(v) for v in f.readline().split()[1:]]


def _process_ticks() -> dict[int, tuple[str, int]]:
    """pid -> (command name, user + system clock ticks) of every process we can read."""
    out = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                text = f.read()
        except OSError:
            continue
        comm = text[text.index("(") + 1 : text.rindex(")")]
        fields = text[text.rindex(")") + 2 :].split()
        out[int(name)] = (comm, int(fields[11]) + int(fields[12]))
    return out


def load_now(seconds: float = 1.0) -> dict:
    """How busy the machine is while this process waits: the busy share of all CPUs over
    `seconds` (user, nice, system, irq, softirq), the hypervisor's steal, the load averages,
    and the processes that used the most CPU meanwhile (name and share of one CPU)."""
    before = _cpu_times()
    procs_before = _process_ticks()
    time.sleep(seconds)
    after = _cpu_times()
    procs_after = _process_ticks()
    hz = os.sysconf("SC_CLK_TCK")
    top = sorted(
        ((ticks - procs_before[pid][1], comm) for pid, (comm, ticks) in procs_after.items()
         if pid in procs_before and pid != os.getpid()),
        reverse=True,
    )[:3]  # fmt: skip
    delta = [b - a for a, b in zip(before, after)]
    user, nice, system, idle, iowait, irq, softirq, steal = (delta + [0] * 8)[:8]
    total = sum(delta[:8]) or 1
    with open("/proc/loadavg") as f:
        load1, load5, load15 = (float(v) for v in f.read().split()[:3])
    busy = (user + nice + system + irq + softirq) / total
    return {
        "when": time.strftime("%Y-%m-%d %H:%M:%S"),
        "busy_fraction": busy,
        "steal_fraction": steal / total,
        "loadavg": [load1, load5, load15],
        "busy": busy > BUSY_FRACTION,
        "top_processes": [{"name": comm, "cpu_fraction": ticks / hz / seconds} for ticks, comm in top if ticks > 0],
    }


def _busy_s() -> float:
    """CPU seconds the whole machine has been busy (user, nice, system, irq, softirq)."""
    user, nice, system, _idle, _iowait, irq, softirq = (_cpu_times() + [0] * 7)[:7]
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK")


def _own_s() -> float:
    """CPU seconds of this process and of its children that have been waited for."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


class OtherWork:
    """How much CPU everything but this suite (and the processes it started and waited
    for) used during a `with` block, as a share of the whole machine."""

    def __enter__(self) -> "OtherWork":
        self._start = (time.monotonic(), _busy_s(), _own_s())
        self.result = None
        return self

    def __exit__(self, *exc) -> None:
        wall, busy, own = (b - a for a, b in zip(self._start, (time.monotonic(), _busy_s(), _own_s())))
        cpus = os.cpu_count() or 1
        other = max(0.0, busy - own) / (wall * cpus) if wall > 0 else 0.0
        self.result = {"wall_s": wall, "other_fraction": other, "busy": other > BUSY_FRACTION}


def _loadavg() -> list[float]:
    with open("/proc/loadavg") as f:
        return [float(v) for v in f.read().split()[:3]]


class LoadOver:
    """How loaded the machine was over a `with` block (a soak): the load averages at its
    start and end, the share of all CPUs busy (user, nice, system, irq, softirq) and of the
    hypervisor's steal, and the share of work other than this process and the children it
    waited for (stress-ng of `--load` included in those)."""

    def __enter__(self) -> "LoadOver":
        self._start = (time.monotonic(), _cpu_times(), _busy_s(), _own_s(), _loadavg())
        self.result = None
        return self

    def __exit__(self, *exc) -> None:
        wall0, cpu0, busy0, own0, load0 = self._start
        wall, cpu, busy, own = time.monotonic() - wall0, _cpu_times(), _busy_s() - busy0, _own_s() - own0
        delta = [b - a for a, b in zip(cpu0, cpu)]
        total = sum(delta[:8]) or 1
        cpus = os.cpu_count() or 1
        steal = (delta + [0] * 8)[7]
        self.result = {
            "wall_s": wall, "cpus": cpus, "loadavg_start": load0, "loadavg_end": _loadavg(),
            "busy_fraction": busy / (wall * cpus) if wall > 0 else 0.0,
            "other_fraction": max(0.0, busy - own) / (wall * cpus) if wall > 0 else 0.0,
            "steal_fraction": steal / total,
        }  # fmt: skip
