"""Hosts made of Linux namespaces: each its own network namespace and, for the processes
started in it, its own CLOCK_MONOTONIC (a time namespace with an offset), so that a run
spread over them meets what separate machines give it: other addresses, other clocks.

    python tools/netns_hosts.py up 2 --offsets 0 5000     # prints the hosts, as JSON
    python tools/netns_hosts.py cut ID 1 2.0                # host1's cable out for 2 s
    python tools/netns_hosts.py down ID

The hosts hang off a bridge in a switch namespace of their own: no address or route is
added outside these namespaces, and `down` (or leaving the `Hosts` context) removes them
all. Needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN); `Hosts.available()` says why not.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import subprocess
import sys
from dataclasses import dataclass, field


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = (["ip", "netns", "exec", ns, "ip"] if ns else ["ip"]) + list(args)
    subprocess.run(cmd, check=True, capture_output=True, text=True)


@dataclass
class Host:
    name: str
    netns: str
    address: str  # on the hosts' private subnet
    monotonic_offset_s: int = 0  # its CLOCK_MONOTONIC is this far ahead of the machine's
    switch_port: str = ""  # its cable's end at the switch

    def command(self, argv: list[str]) -> list[str]:
        """`argv` run on this host: in its network namespace and, with an offset, a new time
        namespace whose CLOCK_MONOTONIC is `monotonic_offset_s` ahead."""
        inner = list(argv)
        if self.monotonic_offset_s:
            inner = ["unshare", "--fork", "--kill-child=SIGTERM", "--time", f"--monotonic={self.monotonic_offset_s}", "--", *inner]
        return ["ip", "netns", "exec", self.netns, *inner]

    def popen(self, argv: list[str], **kwargs) -> subprocess.Popen:
        """`argv` started on this host in a process group of its own, for `stop`: unshare's
        waiting parent ignores SIGTERM, so the signal must reach the whole group."""
        return subprocess.Popen(self.command(argv), start_new_session=True, **kwargs)


def stop(process: subprocess.Popen, timeout_s: float = 15.0) -> int | None:
    """SIGTERM to a `Host.popen` process's group; SIGKILL after `timeout_s`."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            break
        try:
            return process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            continue
    return process.poll()


@dataclass
class Hosts:
    run_id: str
    hosts: list[Host] = field(default_factory=list)

    @property
    def switch(self) -> str:
        return f"rtsw-{self.run_id}"

    @staticmethod
    def available() -> str | None:
        """None when hosts can be made here, else why not (one line)."""
        if os.geteuid() != 0:
            return "making network and time namespaces needs root"
        for tool in ("ip", "unshare"):
            if shutil.which(tool) is None:
                return f"{tool} is not installed"
        if not os.path.exists("/proc/self/ns/time"):
            return "this kernel has no time namespaces"
        return None

    @classmethod
    def make(cls, offsets_s: list[int], subnet: str = "10.77.0") -> "Hosts":
        hosts = cls(secrets.token_hex(3))
        try:
            subprocess.run(["ip", "netns", "add", hosts.switch], check=True, capture_output=True)
            _ip("link", "add", "br0", "type", "bridge", ns=hosts.switch)
            _ip("link", "set", "br0", "up", ns=hosts.switch)
            for i, offset in enumerate(offsets_s):
                port = f"p{i}-{hosts.run_id}"
                host = Host(f"host{i}", f"rth{i}-{hosts.run_id}", f"{subnet}.{i + 1}", int(offset), port)
                subprocess.run(["ip", "netns", "add", host.netns], check=True, capture_output=True)
                # Made inside the host's namespace, one end moved to the switch: nothing in ours.
                _ip("link", "add", "eth0", "type", "veth", "peer", "name", port, ns=host.netns)
                _ip("link", "set", port, "netns", hosts.switch, ns=host.netns)
                _ip("link", "set", port, "master", "br0", ns=hosts.switch)
                _ip("link", "set", port, "up", ns=hosts.switch)
                _ip("addr", "add", f"{host.address}/24", "dev", "eth0", ns=host.netns)
                _ip("link", "set", "eth0", "up", ns=host.netns)
                _ip("link", "set", "lo", "up", ns=host.netns)
                hosts.hosts.append(host)
        except BaseException:
            hosts.remove()
            raise
        return hosts

    def set_link(self, host: Host, up: bool) -> None:
        """Plug or pull the host's cable at the switch: while it is down, nothing reaches the
        host or leaves it, and its own interface stays up (as when a cable is cut further
        on: TCP sees silence, not an error)."""
        _ip("link", "set", host.switch_port, "up" if up else "down", ns=self.switch)

    def remove(self) -> None:
        for name in [h.netns for h in self.hosts] + [self.switch]:
            subprocess.run(["ip", "netns", "delete", name], capture_output=True)
        self.hosts = []

    @classmethod
    def existing(cls, run_id: str) -> "Hosts":
        names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()
        hosts = cls(run_id)
        hosts.hosts = [Host(n.split("-")[0].replace("rth", "host"), n, "") for n in names
                       if n.startswith("rth") and n.endswith(f"-{run_id}")]  # fmt: skip
        return hosts

    def __enter__(self) -> "Hosts":
        return self

    def __exit__(self, *exc) -> None:
        self.remove()

    def to_dict(self) -> dict:
        return {"id": self.run_id, "switch": self.switch,
                "hosts": [{"name": h.name, "netns": h.netns, "address": h.address,
                           "monotonic_offset_s": h.monotonic_offset_s} for h in self.hosts]}  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    up = sub.add_parser("up", help="make N hosts; prints them as JSON")
    up.add_argument("n", type=int)
    up.add_argument("--offsets", type=int, nargs="*", default=None, metavar="S",
                    help="each host's CLOCK_MONOTONIC offset in seconds (default: 0, 1000, 2000, ...)")
    down = sub.add_parser("down", help="remove the hosts of ID")
    down.add_argument("id")
    cut = sub.add_parser("cut", help="pull host I's cable at the switch for S seconds, then plug it back")
    cut.add_argument("id")
    cut.add_argument("index", type=int, metavar="I", help="the host's index (host0, host1, ...)")
    cut.add_argument("seconds", type=float, metavar="S")
    args = parser.parse_args(argv)
    why = Hosts.available()
    if why:
        print(f"netns_hosts: {why}", file=sys.stderr)
        return 2
    if args.what == "up":
        offsets = args.offsets if args.offsets else [1000 * i for i in range(args.n)]
        if len(offsets) != args.n:
            print(f"netns_hosts: --offsets has {len(offsets)} values for {args.n} hosts", file=sys.stderr)
            return 2
        print(json.dumps(Hosts.make(offsets).to_dict(), indent=1))
    elif args.what == "cut":
        import time

        hosts = Hosts(args.id, [Host(f"host{args.index}", "", "", 0, f"p{args.index}-{args.id}")])
        hosts.set_link(hosts.hosts[0], False)
        try:
            time.sleep(args.seconds)
        finally:
            hosts.set_link(hosts.hosts[0], True)
    else:
        Hosts.existing(args.id).remove()  # its hosts, then its switch
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
