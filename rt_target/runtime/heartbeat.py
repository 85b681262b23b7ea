"""A shared-memory heartbeat: each node's progress, readable by the launcher at no cost to the loop.

One small file in the run's private directory, mapped by every process. A node writes
its step count after every step (a plain store, no system call, never blocks); the
launcher reads the counters to notice a node that stopped answering.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


FIELDS = ("steps", "phase", "alive")  # phase: 0 setting up, 1 ready, 2 looping, 3 writing, 4 finished


class Heartbeat:
    # WRITING: the loop is over and the node saves its logs, which after a long soak
    # takes seconds without a step; the launcher must not take that for a hang.
    SETTING_UP, READY, LOOPING, WRITING, FINISHED = 0, 1, 2, 3, 4

    def __init__(self, path: str | Path, n_nodes: int, create: bool = False):
        """One row per node of the run (its index: RunConfig.index)."""
        path = Path(path)
        if create:
            np.zeros((n_nodes, len(FIELDS)), dtype=np.int64).tofile(path)
        self._map = np.memmap(path, dtype=np.int64, mode="r+", shape=(n_nodes, len(FIELDS)))

    def beat(self, node_index: int, steps: int) -> None:
        self._map[node_index, 0] = steps

    def set_phase(self, node_index: int, phase: int) -> None:
        self._map[node_index, 1] = phase

    def steps(self, node_index: int) -> int:
        return int(self._map[node_index, 0])

    def phase(self, node_index: int) -> int:
        return int(self._map[node_index, 1])
