"""What a plant tick costs through the aircraft's FMU (FMPy), against our compiled and Python steps.

    .venv/bin/python tools/fmu_cost.py               # 100 000 ticks each
    .venv/bin/python tools/fmu_cost.py --ticks 20000 --json

The FMU is built afresh (plant_node/fmu_export.py) and flown in this process over the default
scenario's open-loop excitation (repeated), one tick at a time, four ways:
- through FMPy's FMU2Slave: setReal (the two commands) + doStep(1 ms) + getReal (the six
  measured outputs), as a Python clock task would call it;
- through the same FMI functions FMPy binds (fmi2SetReal, fmi2DoStep, fmi2GetReal), with the
  ctypes arrays made once: the floor under FMPy's convenience methods;
- the compiled plant: Plant.measure + Plant.step (plant_model.h through the extension);
- the Python plant: the same with compiled=False.
Each tick is timed with the wall clock (time.perf_counter_ns), the collector off; the ways
take turns in blocks of --block ticks, so a moment of load on the shared machine falls on
all of them. Medians and p99s in microseconds.
"""

from __future__ import annotations

import argparse
import gc
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference  # noqa: E402

from plant_node.excitation import OpenLoopCommands  # noqa: E402
from plant_node.fmu_export import build_fmu  # noqa: E402
from plant_node.plant import Plant  # noqa: E402
from plant_node.task import plant_params_for  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402

MEASURED = [f"measured.{name}" for name in ("beta", "p", "r", "phi", "da", "dr")]


class FmpyTick:
    label = "FMU via FMPy: setReal + doStep + getReal"

    def __init__(self, model, unzipped, h_s):
        self.h_s = h_s
        vr = {v.name: v.valueReference for v in model.modelVariables}
        self.inputs, self.outputs = [vr["da_command"], vr["dr_command"]], [vr[n] for n in MEASURED]
        self.fmu = FMU2Slave(guid=model.guid, unzipDirectory=unzipped,
                             modelIdentifier=model.coSimulation.modelIdentifier, instanceName=type(self).__name__)  # fmt: skip
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.k = 0

    def tick(self, command):
        self.fmu.setReal(self.inputs, command)
        self.fmu.doStep(self.k * self.h_s, self.h_s)
        self.k += 1
        return self.fmu.getReal(self.outputs)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


class FmiFunctionsTick(FmpyTick):
    label = "FMU via FMPy's fmi2 functions, arrays made once"

    def __init__(self, model, unzipped, h_s):
        super().__init__(model, unzipped, h_s)
        self.vr_in = (fmi2ValueReference * 2)(*self.inputs)
        self.vr_out = (fmi2ValueReference * len(self.outputs))(*self.outputs)
        self.values_in, self.values_out = (fmi2Real * 2)(), (fmi2Real * len(self.outputs))()
        f = self.fmu
        self.set_real, self.do_step, self.get_real = f.fmi2SetReal, f.fmi2DoStep, f.fmi2GetReal

    def tick(self, command):
        c = self.fmu.component
        self.values_in[0], self.values_in[1] = command
        self.set_real(c, self.vr_in, 2, self.values_in)
        self.do_step(c, self.k * self.h_s, self.h_s, 1)
        self.k += 1
        self.get_real(c, self.vr_out, len(self.vr_out), self.values_out)
        return self.values_out


class PlantTick:
    def __init__(self, params, compiled: bool):
        self.label = f"{'compiled' if compiled else 'Python'} plant: Plant.measure + Plant.step"
        self.plant = Plant(params, compiled=compiled)
        self.x, self.k = Plant.initial_state(), 0

    def tick(self, command):
        y = self.plant.measure(self.x, self.k)
        self.x = self.plant.step(self.x, command)
        self.k += 1
        return y

    def close(self):
        pass


def measure(ways, commands: list, ticks: int, block: int) -> list[np.ndarray]:
    samples = [np.empty(ticks, dtype=np.int64) for _ in ways]
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for start in range(0, ticks, block):
            for way, out in zip(ways, samples):
                tick = way.tick
                for i in range(start, min(start + block, ticks)):
                    command = commands[i % len(commands)]
                    t0 = clock()
                    tick(command)
                    out[i] = clock() - t0
    finally:
        gc.enable()
    return samples


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=100_000, help="ticks timed per way (default 100000)")
    parser.add_argument("--block", type=int, default=10_000, help="ticks of one way before the next takes its turn")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    scenario = load_scenario()
    params = plant_params_for(scenario)
    commands = [tuple(c) for c in OpenLoopCommands(scenario.sweeps + scenario.pulses).table(
        0, scenario.control_start_tick, scenario.tick_s).tolist()]  # fmt: skip
    work = Path(tempfile.mkdtemp(prefix="fmu-cost-"))
    try:
        fmu_path = build_fmu(work / "aircraft.fmu", params)
        model = read_model_description(str(fmu_path))
        unzipped = extract(str(fmu_path), unzipdir=str(work / "unzipped"))
        ways = [FmpyTick(model, unzipped, params.dt_s), FmiFunctionsTick(model, unzipped, params.dt_s),
                PlantTick(params, compiled=True), PlantTick(params, compiled=False)]  # fmt: skip
        try:
            samples = measure(ways, commands, args.ticks, args.block)
        finally:
            for way in ways:
                way.close()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    rows = [{"way": way.label, "median_us": float(np.median(s)) / 1e3, "p99_us": float(np.percentile(s, 99)) / 1e3}
            for way, s in zip(ways, samples)]  # fmt: skip
    if args.json:
        print(json.dumps({"ticks": args.ticks, "rows": rows}, indent=2))
        return 0
    print(f"one plant tick, {args.ticks} ticks each (wall clock, collector off, interleaved in blocks of {args.block})")
    print(f"{'':50} {'median us':>10} {'p99 us':>10}")
    for row in rows:
        print(f"{row['way']:50} {row['median_us']:10.2f} {row['p99_us']:10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
