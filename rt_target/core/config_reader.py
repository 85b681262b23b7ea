"""Reading a scenario's TOML tables: typed values, and one-line errors naming the key.

Every table of a scenario, the runtime's and each task's own, is read through a
`TableReader`: it checks each value's type and range, and the first problem raises
`ScenarioError` with one message naming the full key, the bad value and what would be
valid, e.g. `s.toml: mpc.prediction_horizon = 5: must be >= control_horizon (10)`.
`done()` refuses the keys nobody read.
"""

from __future__ import annotations

import math
from typing import Any


class ScenarioError(ValueError):
    """A scenario value that cannot run; the message says which and what would be valid."""


class TableReader:
    """Typed access to one TOML table that reports its problems with the full key name."""

    def __init__(self, table: Any, where: str, source: str):
        if not isinstance(table, dict):
            raise ScenarioError(f"{source}: '{where}' must be a table, got {table!r}")
        self.table, self.where, self.source = table, where, source
        self.used: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, value: Any, allowed: str):
        raise ScenarioError(f"{self.source}: {self._key(key)} = {value!r}: {allowed}")

    def raw(self, key: str):
        self.used.add(key)
        if key not in self.table:
            raise ScenarioError(f"{self.source}: {self._key(key)} is missing")
        return self.table[key]

    def keys(self) -> list[str]:
        return list(self.table)

    def sub(self, key: str) -> "TableReader":
        """The reader of the table under `key`."""
        return TableReader(self.raw(key), self._key(key), self.source)

    def number(self, key: str, *, min_value=None, max_value=None, positive=False, integer=False, why="") -> float:
        value = self.raw(key)
        kind = "an integer" if integer else "a number"
        if isinstance(value, bool) or not isinstance(value, (int, float) if not integer else int):
            self.fail(key, value, f"must be {kind}")
        if not math.isfinite(value):
            self.fail(key, value, "must be finite")
        if positive and not value > 0:
            self.fail(key, value, f"must be {kind} > 0")
        if min_value is not None and value < min_value:
            self.fail(key, value, f"must be {kind} >= {min_value}")
        if max_value is not None and value > max_value:
            self.fail(key, value, f"must be {kind} <= {max_value}" + (f": {why}" if why else ""))
        return value

    def boolean(self, key: str) -> bool:
        value = self.raw(key)
        if not isinstance(value, bool):
            self.fail(key, value, "must be true or false")
        return value

    def choice(self, key: str, allowed: tuple[str, ...]) -> str:
        value = self.raw(key)
        if value not in allowed:
            self.fail(key, value, "must be one of " + ", ".join(f'"{a}"' for a in allowed))
        return value

    def text(self, key: str) -> str:
        value = self.raw(key)
        if not isinstance(value, str) or not value:
            self.fail(key, value, "must be a non-empty string")
        return value

    def vector(self, key: str, length: int, *, positive=False, non_negative=False) -> tuple[float, ...]:
        value = self.raw(key)
        ok = (
            isinstance(value, list)
            and len(value) == length
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        )
        if not ok:
            self.fail(key, value, f"must be a list of {length} numbers")
        if positive and not all(v > 0 for v in value):
            self.fail(key, value, "every entry must be > 0")
        if non_negative and not all(v >= 0 for v in value):
            self.fail(key, value, "every entry must be >= 0")
        return tuple(float(v) for v in value)

    def tables(self, key: str) -> list["TableReader"]:
        value = self.raw(key)
        if not isinstance(value, list):
            self.fail(key, value, "must be an array of tables ([[...]])")
        return [TableReader(item, f"{self._key(key)}[{i}]", self.source) for i, item in enumerate(value)]

    def done(self):
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            allowed = ", ".join(sorted(self.used))
            raise ScenarioError(f"{self.source}: unknown key '{self._key(unknown[0])}'; allowed here: {allowed}")
