"""The plant's I/O process: the plant's messages in and out, so that the plant's loop makes no transport call.

A zenoh put cost the plant's tick 80-250 us (p50; more when the machine was busy) of its
1 ms, draining a command 85 us, and the plant's overruns that no machine stall explained
fell mostly on the ticks that did either. The plant writes every tick's rows into its
record columns anyway, a file mapping this process maps too, and reads its commands from
command slots (rt_target.runtime.command_slots) that this process fills. So on another CPU this
process
- reads the rows of each release tick as soon as the plant has written them and puts the
  messages the plant would have sent: the MPC sample of tick 10j, and at a DMDc release
  the frame of the last N ticks (the values bit for bit those of the plant's step; the
  sender's timestamp is this process's);
- receives the MPC's commands (a subscriber callback, at once) and writes each into the
  slot of its effective tick, where the plant takes it at that tick.

Step j is released at t0 + offset + j * G, G the greatest common divisor of the MPC and
DMDc periods, offset 100 us: the plant's tick is 25-50 us long. It then polls until the
plant has written the tick's rows (a plant running late is waited for, never skipped: its
samples go out in order, and the MPC counts those that come too late). The MPC starts
its step 1 ms after its release and the DMDc 2 ms after. Which tick a task reads, and
when its output acts, do not change.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from rt_target.runtime.command_slots import CommandSlots
from rt_target.runtime.loop import FixedRateLoop
from rt_target.runtime.node import NodeRuntime
from rt_target.runtime.shared_columns import SharedColumns
from rt_target.core.signals import DmdcFrame, MpcSample
from rt_target.transport.wire import KIND_COMMAND, encode_frame, encode_sample

POLL_S = 20e-6  # sleeps between looks at the plant's progress (50-70 us with the wake-up)


def sample_of(columns: dict[str, np.ndarray], tick: int) -> MpcSample:
    """The MPC sample of `tick` from the plant's record columns: what the plant's step recorded."""
    y = columns["measurement"][tick]
    command, reference = columns["command"][tick], columns["reference"][tick]
    return MpcSample(tick, int(columns["phase"][tick]), (float(y[0]), float(y[1]), float(y[2]), float(y[3])),
                     (float(command[0]), float(command[1])), float(reference[0]), float(reference[1]))  # fmt: skip


def frame_of(columns: dict[str, np.ndarray], tick: int, period_ticks: int) -> DmdcFrame:
    """The DMDc frame of release `tick`: the measurements of ticks (tick - N, tick], those of
    tick 0 alone at tick 0 (rt_target.core.rate_transition.MeasurementFrame)."""
    rows = np.array(columns["measurement"][max(0, tick - period_ticks + 1) : tick + 1])
    return DmdcFrame(tick, int(columns["phase"][tick]), rows)


class CommandReceiver:
    """The subscriber callback: each command into its slot, at once (zenoh's thread)."""

    def __init__(self, rt: NodeRuntime):
        self.rt = rt
        self.slots: CommandSlots | None = None  # opened at the start; only warm-up traffic comes before
        self.unplaced = 0  # commands for no slot of this run (never seen so far)

    def __call__(self, sample) -> None:
        command = self.rt.decode(sample, KIND_COMMAND)
        if command is None or command.effective_tick < 0:  # dropped and counted, or warm-up traffic
            return
        try:
            placed = self.slots is not None and self.slots.write(command.effective_tick, command.command,
                                                                  time.monotonic_ns())  # fmt: skip
        except (TypeError, ValueError, OverflowError):  # a tick no slot can have
            placed = False
        if not placed:
            self.unplaced += 1


def run(config_path: str) -> int:
    rt = NodeRuntime("plant_io", config_path)
    scenario = rt.scenario
    mpc_ticks, dmdc_ticks = scenario.mpc_period_ticks, scenario.dmdc_period_ticks
    step_ticks = math.gcd(mpc_ticks, dmdc_ticks)
    n_ticks = rt.config.end_tick
    n_steps = -(-n_ticks // step_ticks)
    period_ns = step_ticks * 1_000_000_000 // scenario.rates.plant_hz
    n_mpc = -(-n_ticks // mpc_ticks)
    sample_sent_ns = np.zeros(n_mpc, dtype=np.int64)  # when each MPC release's sample went out

    session = rt.open_transport()
    receiver = CommandReceiver(rt)
    session.declare_subscriber(rt.topics.command, receiver)
    pub_sample = session.declare_publisher(rt.topics.sample, express=True)
    pub_frame = session.declare_publisher(rt.topics.frame, express=True)
    rt.publish_recording({"sample": pub_sample, "frame": pub_frame}, records=False)
    # Warm-up traffic (tick -1): the transport allocates its buffers on the first message
    # of each size, a 6 ms step when that happened inside the loop.
    pub_sample.put(encode_sample(MpcSample(-1, 0, (0.0,) * 4, (0.0, 0.0), 0.0, 0.0), rt.key))
    pub_frame.put(encode_frame(DmdcFrame(-1, 0, np.zeros((dmdc_ticks, 6))), rt.key))
    rt.go_realtime()
    t0_ns = rt.ready_and_wait_start()
    # The plant created its columns before it was ready, and every node was ready before the start.
    plant = SharedColumns("plant", n_ticks, rt.config.columns_path("plant"), create=False)
    columns = plant.columns
    receiver.slots = CommandSlots(rt.config.commands_path, n_mpc, mpc_ticks)

    loop = rt.loop = FixedRateLoop(t0_ns, period_ns, n_steps, offset_ns=rt.settings.offset_us * 1000, policy="catch_up")
    for j, _release, wake in loop.steps():
        tick = j * step_ticks
        while plant.rows_written <= tick and not loop.stop_requested:
            time.sleep(POLL_S)
        if loop.stop_requested:
            break
        work_start = time.monotonic_ns()
        if tick % mpc_ticks == 0:
            pub_sample.put(encode_sample(sample_of(columns, tick), rt.key))
            sample_sent_ns[tick // mpc_ticks] = time.monotonic_ns()
        if tick % dmdc_ticks == 0:
            pub_frame.put(encode_frame(frame_of(columns, tick, dmdc_ticks), rt.key))
        rt.heartbeat.beat(rt.index, j + 1)
        loop.finished(j, wake, work_start)

    # The command answering the last sample comes up to an MPC period after it: keep
    # receiving until the loops are over (finish waits so too, but the arrays are taken now).
    rt.wait_for_the_other_loops()
    arrays = {**{f"timing_{k}": v for k, v in loop.log.arrays().items()}, "sample_sent_ns": sample_sent_ns,
              "command_arrived_ns": receiver.slots.written_ns()}  # fmt: skip
    rt.finish(arrays, {"steps": loop.log.steps_run, "unplaced_commands": receiver.unplaced})
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m plant_node.io_process", description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, help="run configuration written by the launcher")
    sys.exit(run(parser.parse_args().config))
