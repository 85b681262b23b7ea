"""Everything a node process needs to join a run, written by the launcher as JSON."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

from rt_target.config.scenario import Scenario, load_scenario
from rt_target.transport.sessions import Endpoints


@dataclass(frozen=True)
class NodeSettings:
    cpu: int | None
    fifo_priority: int | None
    spin_us: int = 0
    offset_us: int = 0


# SCHED_FIFO priorities in rate-monotonic order (the faster task wins), under the
# kernel's own threads at 99 and cyclictest's customary 80..99. The plant's I/O process
# sends the plant's samples and frames from the MPC's CPU: above the MPC and the DMDc
# there (a sample must not wait for a QP), under the I/O threads that carry it.
DEFAULT_PRIORITIES = {"plant": 80, "plant_io": 72, "mpc": 70, "dmdc": 60, "recorder": None}
# t0, the first release of every task, falls this far past a whole millisecond of
# CLOCK_MONOTONIC. The kernel's scheduler tick fires on whole multiples of its period
# (HZ 250: 4 ms) of that clock; with releases on whole milliseconds it came with every
# fourth plant release and made those 15-100 us late, 25% of all ticks (2026-12-14 00:49).
# Half a millisecond past keeps it in the plant's idle time, and gives a witness beside
# the run a known phase to keep clear of (rt_target.witness.beside).
RELEASE_PHASE_US = 500
# Zenoh I/O threads of every node: off the plant's CPU, above the compute tasks there
# (rt_target.runtime.realtime.tune_helper_threads says why).
IO_THREAD_PRIORITY = 75
# The plant spins the last 100 us before a release: waking from a sleep alone is tens
# of microseconds late on this VM (NOTES.md). The slower tasks start a little after
# their release so that the plant's sample of that tick has arrived.
DEFAULT_SPIN_US = {"plant": 100, "mpc": 0, "dmdc": 0, "recorder": 0, "plant_io": 0}
# The plant's I/O process looks for the plant's rows of a tick 100 us after its release
# (the plant's tick takes 25-50 us) and polls from there.
DEFAULT_OFFSET_US = {"plant": 0, "mpc": 1000, "dmdc": 2000, "recorder": 0, "plant_io": 100}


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

    def scenario(self) -> Scenario:
        return load_scenario(self.scenario_path).with_run_options(self.controller, self.noise_case, self.seed)

    @property
    def endpoint_plan(self) -> Endpoints:
        return Endpoints(dict(self.endpoints))

    @property
    def heartbeat_path(self) -> Path:
        return Path(self.private_dir) / "heartbeat"

    @property
    def commands_path(self) -> Path:
        """The plant's command slots, which the plant's I/O process fills (rt_target.runtime.command_slots)."""
        return Path(self.private_dir) / "plant.commands"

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


def write_private(path: str | Path, text: str) -> None:
    """A file only its owner can read (0600): a run's files name its private directory and
    endpoints, which are nobody else's business."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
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
