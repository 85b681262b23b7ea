"""Foxglove's own message types beside the recording's JSON channels, so Foxglove and
Rerun show the events, the aircraft's attitude and the aircraft without a plug-in.

  /foxglove/log     foxglove.Log: every event, as the line the Rerun view shows
                    (a warning where a user should look: misses, fallbacks, losses)
  /foxglove/tf      foxglove.FrameTransform: "map" (east-north-up, what Foxglove's 3-D
                    panel draws upright) to "ned" (north-east-down) once, then "ned" to
                    "aircraft" (the body axes: forward, right, down), position in m and
                    attitude, every TRANSFORM_EVERY_S of simulated time
  /foxglove/scene   foxglove.SceneUpdate: the airframe (fuselage, wings, tailplane, fin;
                    m, locked to "aircraft") once, and the air velocity against the body
                    axes (the sideslip is its angle off the nose) every SCENE_EVERY_S

The channels are protobuf, encoded by Foxglove's own SDK (foxglove-sdk): measured, Rerun's
MCAP import decodes foxglove.Log and foxglove.FrameTransform into a text log and a 3-D
transform only in protobuf; the same types as JSON it shows as opaque blobs. The SDK
writes its own MCAP files too, but the recorder keeps one writer (mcap's), which gives
the metadata, attachments and chunking the recording is built on (tools/foxglove_bench.py
measures both ways).

The 3-D channels exist where the clock task's class has `live_pose` and `live_airframe`
(the plant: plant_node/flight_path.py states the kinematics and what they leave out).
"""

from __future__ import annotations

import numpy as np

from rt_target.recording.event_text import event_kind, event_line, warns
from rt_target.recording.reader import VIEW_PREFIX  # the prefix our reader counts rather than decodes

LOG_TOPIC, TF_TOPIC, SCENE_TOPIC = (VIEW_PREFIX + leaf for leaf in ("log", "tf", "scene"))
TRANSFORM_EVERY_S = 0.01  # 100 Hz: the aircraft's fastest motion (the roll mode, a few Hz) well resolved
SCENE_EVERY_S = 0.1
VELOCITY_LINE_M = 15.0  # as long as the airframe, so its angle off the nose reads at a glance
MAP, NED, BODY = "map", "ned", "aircraft"
CHANNEL_NOTES = {
    LOG_TOPIC: "events of the run: name = the node, message = what happened, figures to 4 significant digits",
    TF_TOPIC: "map (east-north-up) -> ned (north-east-down), then ned -> aircraft (body: forward, right, down); "
              "translation in m from where the run began, rotation body to NED (psi, then theta, then phi)",
    SCENE_TOPIC: "the airframe in the aircraft frame (m), and the air velocity's direction in body axes "
                 f"({VELOCITY_LINE_M:g} m long: the sideslip is its angle off the nose)",
}  # fmt: skip


def _messages():
    import foxglove.messages as m  # the SDK's message classes: their schemas and protobuf encoding

    return m


def schemas(with_pose: bool) -> dict[str, tuple[str, str, bytes]]:
    """topic -> (schema name, schema encoding, schema data) of the channels written."""
    m = _messages()
    types = {LOG_TOPIC: m.Log}
    if with_pose:
        types.update({TF_TOPIC: m.FrameTransform, SCENE_TOPIC: m.SceneUpdate})
    out = {}
    for topic, cls in types.items():
        schema = cls.get_schema()
        out[topic] = (schema.name, schema.encoding, bytes(schema.data))
    return out


class FoxgloveChannels:
    """Turns events and the clock task's rows into Foxglove messages for `write(topic,
    log_time_ns, data)`; `epoch(tick)` gives a tick's wall-clock time in ns."""

    def __init__(self, write, clock_cls, tick_s: float):
        self.m = _messages()
        self.write = write
        self.tick_s = tick_s
        has_pose = hasattr(clock_cls, "live_pose") and hasattr(clock_cls, "live_airframe")
        self.pose = clock_cls.live_pose(tick_s) if has_pose else None
        self.airframe = clock_cls.live_airframe() if has_pose else []
        self.every_tf = max(1, round(TRANSFORM_EVERY_S / tick_s))
        self.every_scene = max(1, round(SCENE_EVERY_S / tick_s))
        self.started = False

    @property
    def topics(self) -> dict[str, tuple[str, str, bytes]]:
        return schemas(self.pose is not None)

    def _stamp(self, ns: int):
        return self.m.Timestamp(int(ns // 1_000_000_000), int(ns % 1_000_000_000))

    def event(self, event: dict, when_ns: int) -> None:
        m = self.m
        level = m.LogLevel.Warning if warns(event_kind(event)) else m.LogLevel.Info
        message = m.Log(timestamp=self._stamp(when_ns), level=level, message=event_line(event),
                        name=str(event.get("node", "launcher")))  # fmt: skip
        self.write(LOG_TOPIC, when_ns, message.encode())

    def clock_rows(self, rows: dict, epoch_of_tick) -> None:
        """The clock task's consecutive ticks: the pose every `every_tf` ticks."""
        if self.pose is None:
            return
        ticks = np.asarray(rows["step"])
        keep = ticks % self.every_tf == 0
        if not keep.any():
            return
        kept = {k: np.asarray(v)[keep] for k, v in rows.items()}
        pose = self.pose.update(kept)
        if not self.started:
            self._start(epoch_of_tick(int(kept["step"][0])))
        m = self.m
        for tick, p, q, v in zip(kept["step"].tolist(), pose["position"].tolist(), pose["quaternion"].tolist(),
                                 pose["velocity_body"].tolist()):  # fmt: skip
            ns = epoch_of_tick(tick)
            stamp = self._stamp(ns)
            self.write(TF_TOPIC, ns, m.FrameTransform(
                timestamp=stamp, parent_frame_id=NED, child_frame_id=BODY,
                translation=m.Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=m.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])).encode())  # fmt: skip
            if tick % self.every_scene == 0:
                line = m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, thickness=3.0, scale_invariant=True,
                                       points=[m.Point3(x=0.0, y=0.0, z=0.0), m.Point3(
                                           x=v[0] * VELOCITY_LINE_M, y=v[1] * VELOCITY_LINE_M,
                                           z=v[2] * VELOCITY_LINE_M)],
                                       color=m.Color(r=1.0, g=0.5, b=0.05, a=1.0))  # fmt: skip
                entity = m.SceneEntity(timestamp=stamp, frame_id=BODY, id="velocity", frame_locked=True, lines=[line])
                self.write(SCENE_TOPIC, ns, m.SceneUpdate(entities=[entity]).encode())

    def _start(self, ns: int) -> None:
        """The fixed frames and the airframe, once, at the first pose."""
        m = self.m
        stamp = self._stamp(ns)
        h = float(np.sqrt(0.5))  # NED -> ENU: swap north and east, flip down to up
        self.write(TF_TOPIC, ns, m.FrameTransform(timestamp=stamp, parent_frame_id=MAP, child_frame_id=NED,
                                                  translation=m.Vector3(x=0.0, y=0.0, z=0.0),
                                                  rotation=m.Quaternion(x=h, y=h, z=0.0, w=0.0)).encode())  # fmt: skip
        lines = [m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, thickness=0.3, scale_invariant=False,
                                 points=[m.Point3(x=float(a), y=float(b), z=float(c)) for a, b, c in strip],
                                 color=m.Color(r=0.12, g=0.47, b=0.71, a=1.0))
                 for strip in self.airframe]  # fmt: skip
        entity = m.SceneEntity(timestamp=stamp, frame_id=BODY, id="airframe", frame_locked=True, lines=lines)
        self.write(SCENE_TOPIC, ns, m.SceneUpdate(entities=[entity]).encode())
        self.started = True
