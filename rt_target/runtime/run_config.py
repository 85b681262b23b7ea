"""Everything a node process needs to join a run, written by the launcher as JSON."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

from rt_target.config.scenario import Scenario, load_scenario
from rt_target.transport.sessions import Endpoints


ROLES = ("clock", "task", "clock_io", "recorder")
RECORDER = "recorder"


@dataclass(frozen=True)
class NodeSettings:
    cpu: int | None
    fifo_priority: int | None
    spin_us: int = 0
    offset_us: int = 0
    role: str = "task"  # "clock" (the plant), "task", "clock_io" (the clock task's I/O process), "recorder"
    period_ticks: int = 1  # of its task (the clock task's I/O process: the clock's, 1)
    rehearse_us: int = 0  # a task node: rehearse its last step this long before each release


def clock_io_name(clock: str) -> str:
    """The node that carries the clock task's messages (the plant's I/O process)."""
    return f"{clock}_io"


# t0, the first release of every task, falls this far past a whole millisecond of
# CLOCK_MONOTONIC. The kernel's scheduler tick fires on whole multiples of its period
# (HZ 250: 4 ms) of that clock; with releases on whole milliseconds it came with every
# fourth plant release and made those 15-100 us late, 25 % of all ticks. Half a
# millisecond past keeps it in the plant's idle time, and gives a witness beside the run
# a known phase to keep clear of (rt_target.witness.beside).
RELEASE_PHASE_US = 500
# Zenoh I/O threads of every node: off the clock task's CPU, above the compute tasks there
# (rt_target.runtime.realtime.tune_helper_threads says why).
IO_THREAD_PRIORITY = 75
# The clock task's I/O process sends its samples and frames from a reader's CPU: above
# every task there (a sample must not wait for a QP), under the I/O threads that carry
# it. It looks for the clock task's rows of a tick this far after its release (the
# plant's tick takes 25-50 us) and polls from there.
CLOCK_IO_PRIORITY_ABOVE = 2
CLOCK_IO_OFFSET_US = 100


@dataclass(frozen=True)
class RunConfig:
    run_id: str
    run_dir: str
    private_dir: str  # sockets, the heartbeat and the plant's record columns; short path for unix sockets
    scenario_path: str | list[str] | None  # one file, or layers laid over the default in order
    controller: str
    noise_case: str
    seed: int
    end_tick: int
    endpoints: dict[str, str]
    nodes: dict[str, NodeSettings] = field(default_factory=dict)
    realtime: bool = True
    record: bool = True  # the recorder process records the nodes' records and events
    live: str | None = None  # the recorder also streams to Rerun: "spawn", "serve", or None
    faults: dict = field(default_factory=dict)  # injected for tests (tools/faults.py): {"lose_frames": [ticks]}
    # A run on several hosts (rt_target.config.hosts); all empty on one host.
    public_endpoints: dict[str, str] = field(default_factory=dict)  # node -> its listener for other hosts
    dial_endpoints: dict[str, str] = field(default_factory=dict)  # node -> what other hosts connect to
    node_hosts: dict[str, str] = field(default_factory=dict)  # node -> the host it runs on
    clock_offsets_ns: dict[str, int] = field(default_factory=dict)  # host -> its CLOCK_MONOTONIC minus the master's
    host: str = ""  # the host this copy is for (each agent writes its own)
    tls_dir: str | None = None  # this host's certificates: ca.pem, <host>.pem, <host>.key

    @property
    def node_names(self) -> list[str]:
        """Every node of the run, in the order they connect (node i to those before it)."""
        return list(self.nodes)

    def index(self, node: str) -> int:
        """A node's slot in the heartbeat."""
        return self.node_names.index(node)

    def nodes_of(self, role: str) -> list[str]:
        return [name for name, settings in self.nodes.items() if settings.role == role]

    @property
    def clock(self) -> str:
        return self.nodes_of("clock")[0]

    @property
    def task_nodes(self) -> list[str]:
        """The nodes on fixed-rate loops that are the graph's tasks."""
        return [name for name, settings in self.nodes.items() if settings.role in ("clock", "task")]

    def scenario(self) -> Scenario:
        return load_scenario(self.scenario_path).with_run_options(self.controller, self.noise_case, self.seed)

    @property
    def endpoint_plan(self) -> Endpoints:
        return Endpoints(dict(self.endpoints), dict(self.public_endpoints), dict(self.dial_endpoints),
                         dict(self.node_hosts))  # fmt: skip

    def tls(self) -> dict | None:
        """zenoh's TLS section for this host's links to the others, None on one host."""
        if not self.tls_dir:
            return None
        from rt_target.transport.tls import tls_section

        return tls_section(self.tls_dir, self.host)

    def to_master_ns(self, node: str) -> int:
        """What to add to a CLOCK_MONOTONIC reading of `node`'s host to make it master time."""
        return -int(self.clock_offsets_ns.get(self.node_hosts.get(node, ""), 0))

    @property
    def heartbeat_path(self) -> Path:
        return Path(self.private_dir) / "heartbeat"

    def slots_path(self, node: str, input_name: str) -> Path:
        """A clock input's slots, which the clock's I/O process fills (rt_target.runtime.command_slots)."""
        return Path(self.private_dir) / f"{node}.{input_name}.slots"

    def columns_path(self, node: str) -> Path:
        """The file mapping of the node's record columns, which the recorder reads."""
        return Path(self.private_dir) / f"{node}.columns"

    def save(self, path: str | Path) -> None:
        write_private(path, json.dumps(asdict(self), indent=2))

    @classmethod
    def load(cls, path: str | Path) -> "RunConfig":
        data = json.loads(Path(path).read_text())
        data["nodes"] = {k: NodeSettings(**v) for k, v in data["nodes"].items()}
        return cls(**data)


def write_private(path: str | Path, text: str | bytes) -> None:
    """A file only its owner can read (0600): a run's files name its private directory and
    endpoints, which are nobody else's business."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb" if isinstance(text, bytes) else "w") as f:
        f.write(text)
    os.chmod(path, 0o600)  # an existing file keeps its mode through O_CREAT


def make_private_dir(prefix: str) -> str:
    """A run's private directory (its heartbeat, the plant's record columns and its unix
    sockets), in memory when it can be.

    The heartbeat and the columns are shared file mappings that the loops write each step. On a disk file
    system (here /tmp is ext4) the kernel write-protects its page at every writeback, and
    the loop's next write then faults and may wait for the journal. tmpfs has no writeback.
    """
    shm = Path("/dev/shm")
    in_memory = shm.is_dir() and os.access(shm, os.W_OK | os.X_OK)
    return tempfile.mkdtemp(prefix=prefix, dir=str(shm) if in_memory else None)


SUMMARY_RESERVE = ".summary-reserve"
SUMMARY_RESERVE_BYTES = 1 << 20


def reserve_summary_space(run_dir: Path) -> None:
    """Hold space for summary.json from the start: a disk the run fills (its recording, its
    logs) still takes the summary, which frees the reserve just before it is written."""
    fd = os.open(Path(run_dir) / SUMMARY_RESERVE, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.posix_fallocate(fd, 0, SUMMARY_RESERVE_BYTES)
    finally:
        os.close(fd)
