"""A run's plant time series as column arrays, and its documented CSV form.

Both the lockstep simulator and the real-time run produce a `Trace`, so their
trajectories can be compared element by element.

CSV format (`timeseries.csv`, one row per plant tick, SI units, angles in radians):
  tick, t_s (k * dt_s: as many decimals as the tick needs), phase (0 training, 1 validation, 2 control),
  beta_rad, p_rad_s, r_rad_s, phi_rad             true aircraft state x_k
  da_rad, da_rate_rad_s, dr_rad, dr_rate_rad_s     actual surface deflections and rates
  beta_m_rad, p_m_rad_s, r_m_rad_s, phi_m_rad,
  da_m_rad, dr_m_rad                               measurements y_k (noise included)
  da_cmd_rad, dr_cmd_rad                           surface commands u_k
  p_com_rad_s, beta_com_rad                        pilot references
The sensor filter states are not written; `Trace.plant_state` holds the full 16-state
vector in memory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

CSV_COLUMNS = (
    "tick", "t_s", "phase",
    "beta_rad", "p_rad_s", "r_rad_s", "phi_rad",
    "da_rad", "da_rate_rad_s", "dr_rad", "dr_rate_rad_s",
    "beta_m_rad", "p_m_rad_s", "r_m_rad_s", "phi_m_rad", "da_m_rad", "dr_m_rad",
    "da_cmd_rad", "dr_cmd_rad",
    "p_com_rad_s", "beta_com_rad",
)  # fmt: skip


@dataclass
class Trace:
    dt_s: float
    tick: np.ndarray  # (N,)
    phase: np.ndarray  # (N,)
    plant_state: np.ndarray  # (N, 16) full plant state x_k
    measurement: np.ndarray  # (N, 6) y_k
    command: np.ndarray  # (N, 2) u_k
    p_com: np.ndarray  # (N,)
    beta_com: np.ndarray  # (N,)

    @property
    def t_s(self) -> np.ndarray:
        return self.tick * self.dt_s

    @property
    def x(self) -> np.ndarray:
        """True aircraft state [beta, p, r, phi]."""
        return self.plant_state[:, 0:4]

    @property
    def delta(self) -> np.ndarray:
        return self.plant_state[:, [4, 6]]

    @property
    def delta_rate(self) -> np.ndarray:
        return self.plant_state[:, [5, 7]]

    def __len__(self) -> int:
        return self.tick.size

    def save_csv(self, path: str | Path) -> Path:
        path = Path(path)
        table = np.column_stack(
            [self.tick, self.t_s, self.phase, self.x, self.plant_state[:, 4:8], self.measurement,
             self.command, self.p_com, self.beta_com]
        )  # fmt: skip
        formats = ["%d", f"%.{time_decimals(self.dt_s)}f", "%d"] + ["%.17g"] * (table.shape[1] - 3)
        np.savetxt(path, table, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt=formats)
        return path


def time_decimals(dt_s: float) -> int:
    """Decimals that write every k * dt_s exactly (3 at 1 kHz, 4 at 2 kHz), or 12 where dt_s
    has no short decimal form (3 kHz): always enough that no two ticks share a time."""
    for decimals in range(10):
        scaled = dt_s * 10**decimals
        if abs(scaled - round(scaled)) < 1e-9 * max(1.0, scaled):
            return decimals
    return 12


class TraceBuilder:
    """Collects `PlantTick` records one tick at a time, cheaply."""

    def __init__(self, dt_s: float):
        self.dt_s = dt_s
        self._ticks: list[int] = []
        self._phases: list[int] = []
        self._states: list[tuple] = []
        self._measurements: list[tuple] = []
        self._commands: list[tuple] = []
        self._p_com: list[float] = []
        self._beta_com: list[float] = []

    def add(self, record) -> None:
        self._ticks.append(record.tick)
        self._phases.append(record.phase)
        self._states.append(record.state)
        self._measurements.append(record.measurement)
        self._commands.append(record.command)
        self._p_com.append(record.p_com)
        self._beta_com.append(record.beta_com)

    def build(self) -> Trace:
        return Trace(
            self.dt_s,
            np.array(self._ticks, dtype=np.int64),
            np.array(self._phases, dtype=np.int8),
            np.array(self._states, dtype=float).reshape(-1, 16),
            np.array(self._measurements, dtype=float).reshape(-1, 6),
            np.array(self._commands, dtype=float).reshape(-1, 2),
            np.array(self._p_com, dtype=float),
            np.array(self._beta_com, dtype=float),
        )
