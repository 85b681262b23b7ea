"""JSON documents that stay valid JSON, written so that a reader never sees half a file.

`finite` replaces every NaN and infinity (which `json` would write as the invalid tokens
NaN and Infinity) by null and lists where it did so and what the value was, in a `nulls`
entry of the top level: the reason travels with the document. `write_atomic` writes to a
temporary file beside the target and renames it over the target, so a crash, a signal
or a full disk leaves the old file or the new one, never a torn one.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np


def finite(document: dict) -> dict:
    """A copy of `document` with non-finite numbers as None, and `nulls` saying which."""
    nulls: list[dict] = []

    def clean(value, path: str):
        if isinstance(value, dict):
            return {k: clean(v, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v, f"{path}[{i}]") for i, v in enumerate(value)]
        if isinstance(value, np.ndarray):
            return clean(value.tolist(), path)
        if isinstance(value, (np.floating, float)) and not math.isfinite(float(value)):
            nulls.append({"key": path, "was": repr(float(value))})
            return None
        if isinstance(value, np.integer):
            return int(value)
        if isinstance(value, np.floating):
            return float(value)
        if isinstance(value, np.bool_):
            return bool(value)
        return value

    out = clean(document, "")
    if nulls:
        out["nulls"] = out.get("nulls", []) + nulls
    return out


def dumps(document: dict, indent: int | None = 2) -> str:
    """Valid JSON text of `document` (non-finite numbers as null, listed under `nulls`)."""
    return json.dumps(finite(document), indent=indent, allow_nan=False)


def write_atomic(path: str | Path, text: str) -> Path:
    """Write `text` to `path` through a temporary file and a rename (same directory)."""
    return replace_atomically(path, lambda f: f.write(text.encode()))


def replace_atomically(path: str | Path, write) -> Path:
    """`write(binary_file)` into a temporary file beside `path`, synced, then renamed over it:
    a crash or a full disk leaves the old file or the new one, and no temporary behind."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path
