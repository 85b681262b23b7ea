"""The plant's ticks in a recording: the JSON schema of /<plant>/tick and its messages.

One message per tick: the true state, the surface deflections and rates, the measurements,
the command in effect (and whether a controller's command was flown), the references.
Angles in radians, times in seconds of simulated time (tick x tick period). Built with
%-templates (floats by repr, which round-trips exactly): about 4 us a message, against 25 us
for json.dumps; a row with a non-finite number goes through json.dumps with it as null.
"""

from __future__ import annotations

import json

import numpy as np

from rt_target.core.flight import PHASE_NAMES
from rt_target.core.json_schema import field, obj

_TF = ("false", "true")
_RAD, _RAD_S = "rad", "rad/s"


def _angles(what: str, **names) -> dict:
    return obj({n: field("number", f"{text} ({what})", unit) for n, (text, unit) in names.items()})


SCHEMA_NAME = "rt_target.PlantTick"
SCHEMA = obj({
    "tick": field("integer", "the plant's tick, from 0 at the run's start"),
    "t_s": field("number", "simulated time: tick x the tick period", "s"),
    "phase": {**field("string", "the flight phase"), "enum": list(PHASE_NAMES)},
    "state": _angles("true", beta=("sideslip", _RAD), p=("roll rate", _RAD_S), r=("yaw rate", _RAD_S),
                     phi=("bank angle", _RAD)),
    "deflection": _angles("true", da=("aileron deflection", _RAD), da_rate=("aileron rate", _RAD_S),
                          dr=("rudder deflection", _RAD), dr_rate=("rudder rate", _RAD_S)),
    "measurement": _angles("measured, noise included", beta=("sideslip", _RAD), p=("roll rate", _RAD_S),
                           r=("yaw rate", _RAD_S), phi=("bank angle", _RAD), da=("aileron", _RAD), dr=("rudder", _RAD)),
    "command": obj({"da": field("number", "aileron command in effect", _RAD),
                    "dr": field("number", "rudder command in effect", _RAD),
                    "from_mpc": field("boolean", "the controller's command was flown (not the classical law's)")}),
    "reference": obj({"p_com": field("number", "roll-rate command", _RAD_S),
                      "beta_com": field("number", "sideslip command", _RAD)}),
}, description="One tick of the aircraft: true state, surfaces, measurements, command, references")  # fmt: skip

_PLANT = (
    '{"tick":%d,"t_s":%.3f,"phase":"%s",'
    '"state":{"beta":%r,"p":%r,"r":%r,"phi":%r},'
    '"deflection":{"da":%r,"da_rate":%r,"dr":%r,"dr_rate":%r},'
    '"measurement":{"beta":%r,"p":%r,"r":%r,"phi":%r,"da":%r,"dr":%r},'
    '"command":{"da":%r,"dr":%r,"from_mpc":%s},'
    '"reference":{"p_com":%r,"beta_com":%r}}'
)


def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(a)) for a in arrays)


def tick_messages(rows: dict, dt_s: float) -> list[bytes]:
    """One message per tick of a batch of the plant's columns (plant_node/realtime.py, with a `step` column)."""
    if not _finite(rows["state"], rows["measurement"], rows["command"], rows["reference"]):
        return [_plant_tick_slow({k: v[i] for k, v in rows.items()}, dt_s) for i in range(len(rows["step"]))]
    out = []
    for tick, phase, applied, s, m, c, ref in zip(
        rows["step"].tolist(), rows["phase"].tolist(), rows["mpc_applied"].tolist(), rows["state"].tolist(),
        rows["measurement"].tolist(), rows["command"].tolist(), rows["reference"].tolist(),
    ):  # fmt: skip
        out.append((_PLANT % (
            tick, tick * dt_s, PHASE_NAMES[phase], s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7],
            *m, c[0], c[1], _TF[applied], ref[0], ref[1],
        )).encode())  # fmt: skip
    return out


def _plant_tick_slow(row, dt_s: float) -> bytes:
    """The same message through json.dumps, with non-finite numbers as null (valid JSON)."""

    def num(x):
        x = float(x)
        return x if np.isfinite(x) else None

    s, m, c, ref = row["state"], row["measurement"], row["command"], row["reference"]
    return json.dumps({
        "tick": int(row["step"]), "t_s": int(row["step"]) * dt_s, "phase": PHASE_NAMES[int(row["phase"])],
        "state": dict(zip(("beta", "p", "r", "phi"), map(num, s[:4]))),
        "deflection": dict(zip(("da", "da_rate", "dr", "dr_rate"), map(num, s[4:8]))),
        "measurement": dict(zip(("beta", "p", "r", "phi", "da", "dr"), map(num, m))),
        "command": {"da": num(c[0]), "dr": num(c[1]), "from_mpc": bool(row["mpc_applied"])},
        "reference": {"p_com": num(ref[0]), "beta_com": num(ref[1])},
    }).encode()  # fmt: skip


def columns_from_ticks(ticks: list[dict]) -> dict[str, np.ndarray]:
    """The plant's columns (RECORD_COLUMNS, with a `step` column) rebuilt from recorded tick
    messages, sorted by tick: what the readers' samples and frames are made of. The state
    beyond its first 8 entries (the sensors' filters) is not in a tick message: NaN."""
    rows = sorted(ticks, key=lambda d: d["tick"])
    n = len(rows)

    def table(part, keys):
        return np.array([[d[part][k] for k in keys] for d in rows], dtype=float).reshape(n, len(keys))

    state = np.full((n, 16), np.nan)
    state[:, :4] = table("state", ("beta", "p", "r", "phi"))
    state[:, 4:8] = table("deflection", ("da", "da_rate", "dr", "dr_rate"))
    return {
        "step": np.fromiter((d["tick"] for d in rows), np.int64, n),
        "phase": np.fromiter((PHASE_NAMES.index(d["phase"]) for d in rows), np.int8, n),
        "mpc_applied": np.fromiter((d["command"]["from_mpc"] for d in rows), bool, n),
        "state": state,
        "measurement": table("measurement", ("beta", "p", "r", "phi", "da", "dr")),
        "command": table("command", ("da", "dr")),
        "reference": table("reference", ("p_com", "beta_com")),
    }


# The live view's flight signals (rt_target.recording.live): entity -> (view title, series
# names, colours), and their values from (decimated) columns, in degrees.
_BLUE, _ORANGE, _RED, _GREY = [31, 119, 180], [255, 127, 14], [214, 39, 40], [150, 150, 150]
LIVE_SERIES = {
    "outputs/p": ("roll rate p vs p_com (deg/s)", ["p (deg/s)", "p measured", "p_com"], [_BLUE, _GREY, _RED]),
    "outputs/beta": ("sideslip beta vs beta_com (deg)", ["beta (deg)", "beta measured", "beta_com"], [_BLUE, _GREY, _RED]),
    "outputs/phi": ("bank angle phi (deg)", ["phi (deg)", "phi measured"], [_BLUE, _GREY]),
    "outputs/r": ("yaw rate r (deg/s)", ["r (deg/s)", "r measured"], [_BLUE, _GREY]),
    "actuators/da": ("aileron: command vs deflection (deg)", ["da command (deg)", "da deflection"], [_RED, _BLUE]),
    "actuators/dr": ("rudder: command vs deflection (deg)", ["dr command (deg)", "dr deflection"], [_RED, _BLUE]),
}  # fmt: skip
_DEG = 180.0 / np.pi


def live_values(rows: dict) -> dict[str, np.ndarray]:
    s, m, c, r = rows["state"], rows["measurement"], rows["command"], rows["reference"]
    return {
        "outputs/p": np.column_stack([s[:, 1], m[:, 1], r[:, 0]]) * _DEG,
        "outputs/beta": np.column_stack([s[:, 0], m[:, 0], r[:, 1]]) * _DEG,
        "outputs/phi": np.column_stack([s[:, 3], m[:, 3]]) * _DEG,
        "outputs/r": np.column_stack([s[:, 2], m[:, 2]]) * _DEG,
        "actuators/da": np.column_stack([c[:, 0], s[:, 4]]) * _DEG,
        "actuators/dr": np.column_stack([c[:, 1], s[:, 6]]) * _DEG,
    }


# The same signals as plots of a Foxglove layout (rt_target/recording/foxglove_layout.py):
# title -> (path within a /<plant>/tick message, label), in degrees by Foxglove's @degrees.
FOXGLOVE_PLOTS = {
    "roll rate p vs p_com (deg/s)": [(".state.p.@degrees", "p"), (".measurement.p.@degrees", "p measured"),
                                     (".reference.p_com.@degrees", "p_com")],
    "sideslip beta vs beta_com (deg)": [(".state.beta.@degrees", "beta"), (".measurement.beta.@degrees", "beta measured"),
                                        (".reference.beta_com.@degrees", "beta_com")],
    "bank angle phi (deg)": [(".state.phi.@degrees", "phi"), (".measurement.phi.@degrees", "phi measured")],
    "yaw rate r (deg/s)": [(".state.r.@degrees", "r"), (".measurement.r.@degrees", "r measured")],
    "aileron: command vs deflection (deg)": [(".command.da.@degrees", "da command"),
                                             (".deflection.da.@degrees", "da deflection")],
    "rudder: command vs deflection (deg)": [(".command.dr.@degrees", "dr command"),
                                            (".deflection.dr.@degrees", "dr deflection")],
}  # fmt: skip
