"""JSON Schema pieces for the recordings' channels: objects whose every field says what it
is and its unit (in `description`, which schema readers and Foxglove show, and as `unit`,
which JSON Schema validators ignore)."""

from __future__ import annotations


def obj(properties: dict, required=None, description: str = "") -> dict:
    schema = {"type": "object", "properties": properties,
              "required": list(properties if required is None else required)}  # fmt: skip
    return {**({"description": description} if description else {}), **schema}


def field(kind: str, description: str, unit: str = "") -> dict:
    out = {"type": kind, "description": description + (f" [{unit}]" if unit else "")}
    return {**out, "unit": unit} if unit else out
