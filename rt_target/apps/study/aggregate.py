"""One case's per-seed `rt-target sim --json` documents -> one document with the same keys.

- a number becomes {"mean", "std", "min", "max", "n", "per_seed"} (None values, e.g. a
  tau_r never reached, are left out of the statistics and kept in per_seed);
- a flag (the `meets` of each criterion) becomes {"count": seeds true, "of": seeds, "all"};
- a numeric array (a matrix, an eigenvalue list) becomes {"mean", "std", "min", "max"}
  element by element, no per-seed copy (it would be 20 copies of every matrix);
- text equal in every seed stays as it is, otherwise {"per_seed": [...]};
- a table is aggregated key by key; other lists of equal length position by position.
"""

from __future__ import annotations

import math
import warnings
from numbers import Real

import numpy as np


def _is_number(v) -> bool:
    return isinstance(v, Real) and not isinstance(v, bool)


def _numeric_array(values: list) -> np.ndarray | None:
    """The lists as one float array (seeds first) if they are rectangular and numeric."""
    try:
        arr = np.array([[np.nan if x is None else x for x in np.ravel(np.array(v, dtype=object))] for v in values],
                       dtype=float)  # fmt: skip
        shapes = {np.shape(np.array(v, dtype=object)) for v in values}
    except (TypeError, ValueError):
        return None
    if len(shapes) != 1:
        return None
    return arr.reshape((len(values),) + shapes.pop())


def number_stats(values: list) -> dict:
    present = [float(v) for v in values if _is_number(v) and math.isfinite(v)]
    stats = {"n": len(present), "per_seed": [None if v is None else v for v in values]}
    if present:
        arr = np.array(present)
        stats.update(mean=float(arr.mean()), std=float(arr.std()), min=float(arr.min()), max=float(arr.max()))
    else:
        stats.update(mean=None, std=None, min=None, max=None)
    return stats


def aggregate(values: list):
    """The aggregate of one key's per-seed values (see the module docstring)."""
    present = [v for v in values if v is not None]
    if not present:
        return None
    if all(isinstance(v, bool) for v in present):
        count = sum(bool(v) for v in present)
        return {"count": count, "of": len(values), "all": count == len(values)}
    if all(_is_number(v) for v in present):
        return number_stats(values)
    if all(isinstance(v, dict) for v in present):
        keys = list(dict.fromkeys(k for v in present for k in v))
        return {k: aggregate([v.get(k) if isinstance(v, dict) else None for v in values]) for k in keys}
    if all(isinstance(v, (list, tuple)) for v in present):
        arr = _numeric_array(present)
        if arr is not None and arr.size:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-None positions: None, quietly
                return {name: _nan_to_none(fn(arr, axis=0)) for name, fn in
                        (("mean", np.nanmean), ("std", np.nanstd), ("min", np.nanmin), ("max", np.nanmax))}  # fmt: skip
        if len({len(v) for v in present}) == 1:
            return [aggregate([v[i] for v in present]) for i in range(len(present[0]))]
        return {"per_seed": list(values)}
    if all(v == present[0] for v in present):
        return present[0]
    return {"per_seed": list(values)}


def _nan_to_none(arr: np.ndarray):
    return [None if not math.isfinite(x) else float(x) for x in arr] if arr.ndim == 1 else [_nan_to_none(a) for a in arr]


def stat(entry, *path, key: str = "mean"):
    """A statistic of an aggregated entry by key path, e.g. stat(e, "metrics", "beta_max_deg")."""
    node = entry
    for p in path:
        if not isinstance(node, dict) or p not in node:
            return None
        node = node[p]
    return node.get(key) if isinstance(node, dict) else node
