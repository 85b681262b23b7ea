"""Where the tasks run: the scenario's [hosts] table, and `host = "..."` in a task's entry.

A run is one host unless the scenario says otherwise. To spread it:

    [hosts]
    insecure = false                  # links between hosts in the clear: refused unless true
    max_clock_uncertainty_us = 1000   # refuse a run whose clocks are known worse than this
    link_timeout_s = 5.0              # a host's agent silent this long is lost

    [hosts.a]                         # the launcher's host (no agent): the clock task runs here
    address = "192.168.1.10"          # where the other hosts reach its nodes
    ports = 7450                      # its nodes listen on 7450, 7451, ... for the other hosts

    [hosts.b]
    address = "192.168.1.11"
    agent = "192.168.1.11:7447"       # the `rt-target agent --listen` of that host
    ports = 7450
    reach = "192.168.1.12"            # optional: the address the others dial for this host's
                                      # ports and agent (a relay in between), default `address`

    [tasks.mpc]
    host = "b"

A task without `host` runs on the launcher's host (the master: its CLOCK_MONOTONIC is the
run's time base), and so do the clock task, its I/O process and the recorder, which share
memory with it.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from rt_target.core.config_reader import ScenarioError, TableReader

DEFAULT_MAX_CLOCK_UNCERTAINTY_US = 1000  # a tenth of the MPC's 10 ms period: see docs/hosts.md
DEFAULT_LINK_TIMEOUT_S = 5.0
DEFAULT_PORTS = 7450


@dataclass(frozen=True)
class HostEntry:
    name: str
    address: str
    agent: str | None  # ADDRESS:PORT of its agent; None for the launcher's host
    ports: int
    reach: str  # the address other hosts dial (address, or a relay's)

    def dial(self, port: int) -> str:
        return _join(self.reach, port)


@dataclass(frozen=True)
class Hosts:
    entries: tuple[HostEntry, ...]
    insecure: bool = False
    max_clock_uncertainty_us: float = DEFAULT_MAX_CLOCK_UNCERTAINTY_US
    link_timeout_s: float = DEFAULT_LINK_TIMEOUT_S

    def __getitem__(self, name: str) -> HostEntry:
        for entry in self.entries:
            if entry.name == name:
                return entry
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    @property
    def master(self) -> HostEntry:
        return next(e for e in self.entries if e.agent is None)

    @property
    def agents(self) -> tuple[HostEntry, ...]:
        return tuple(e for e in self.entries if e.agent is not None)


def _join(address: str, port: int) -> str:
    try:
        if ipaddress.ip_address(address).version == 6:
            return f"[{address}]:{port}"
    except ValueError:
        pass
    return f"{address}:{port}"


def _address(t: TableReader, key: str) -> str:
    value = t.text(key)
    if not value or any(c.isspace() for c in value) or "/" in value:
        t.fail(key, value, "must be an IP address or a host name")
    return value


def parse_hosts(table: TableReader | None) -> Hosts | None:
    """The [hosts] table, or None when the scenario has none (a run on one host)."""
    if table is None:
        return None
    options = {"insecure", "max_clock_uncertainty_us", "link_timeout_s"}
    entries = []
    for name in table.keys():
        if name in options:
            continue
        t = table.sub(name)
        if not name.replace("_", "").replace("-", "").isalnum():
            table.fail(name, name, "a host's name is letters, digits, - and _")
        address = _address(t, "address")
        agent = t.text("agent") if "agent" in t.table else None
        if agent is not None:
            host, _, port = agent.rpartition(":")
            if not host or not port.isdigit() or not 0 < int(port) < 65536:
                t.fail("agent", agent, "must be ADDRESS:PORT of the host's `rt-target agent --listen`")
        ports = int(t.number("ports", integer=True, min_value=1, max_value=65000)) if "ports" in t.table else DEFAULT_PORTS
        t.used.add("ports")
        reach = _address(t, "reach") if "reach" in t.table else address
        t.used.add("reach")
        t.done()
        entries.append(HostEntry(name, address, agent, ports, reach))
    masters = [e.name for e in entries if e.agent is None]
    if len(masters) != 1:
        raise ScenarioError(f"{table.source}: hosts: exactly one host has no agent (the launcher's); "
                            f"found {len(masters)}: {', '.join(masters) or 'none'}")  # fmt: skip
    hosts = Hosts(
        tuple(entries),
        insecure=table.boolean("insecure") if "insecure" in table.table else False,
        max_clock_uncertainty_us=table.number("max_clock_uncertainty_us", positive=True)
        if "max_clock_uncertainty_us" in table.table else DEFAULT_MAX_CLOCK_UNCERTAINTY_US,
        link_timeout_s=table.number("link_timeout_s", positive=True)
        if "link_timeout_s" in table.table else DEFAULT_LINK_TIMEOUT_S,
    )  # fmt: skip
    table.used |= options
    table.done()
    return hosts


def check_placement(hosts: Hosts | None, graph, source: str) -> None:
    """Every `host` names a host of [hosts]; the clock task stays on the launcher's host."""
    for entry in graph.entries:
        if not entry.host:
            continue
        if hosts is None:
            raise ScenarioError(f"{source}: tasks.{entry.name}.host = {entry.host!r}: the scenario has no [hosts] "
                                "table to say where that host is")  # fmt: skip
        if entry.host not in hosts.names:
            raise ScenarioError(f"{source}: tasks.{entry.name}.host = {entry.host!r}: no such host "
                                f"(hosts: {', '.join(hosts.names)})")  # fmt: skip
    clock = graph.clock
    if hosts is not None and clock.host and clock.host != hosts.master.name:
        raise ScenarioError(f"{source}: tasks.{clock.name}.host = {clock.host!r}: the clock task runs on the "
                            f"launcher's host ({hosts.master.name}), whose clock is the run's time base")  # fmt: skip


def host_of(graph, hosts: Hosts | None, task: str) -> str:
    """The host a task runs on ("" for a run on one host)."""
    if hosts is None:
        return ""
    return graph[task].host or hosts.master.name
