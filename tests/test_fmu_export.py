"""The aircraft as an FMI 2.0 co-simulation FMU (plant_node/fmu_export.py, aircraft_fmu.c):
FMPy's own checks pass on it, and FMPy flies it as our plant flies, to the last bit.

Equality, not closeness: the FMU steps plant_model.h, the code the compiled plant steps,
with its constants folded from the parameters as the Python plant folds them, so every
output's float64 bytes must be the plant's (`Plant.measure` then `Plant.step`, noise-free).
"""

import math
import shutil
from ctypes import byref
from dataclasses import replace

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Slave, defaultCallbacks  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from inprocess import cli  # noqa: E402
from plant_node.aircraft import AircraftParams, isa_density  # noqa: E402
from plant_node.excitation import OpenLoopCommands  # noqa: E402
from plant_node.fmu_export import FmuExportError, build_fmu, find_compiler  # noqa: E402
from plant_node.plant import STATE_NAMES, Plant, PlantParams  # noqa: E402

H_S = 0.001
MEASURED = [f"measured.{name}" for name in ("beta", "p", "r", "phi", "da", "dr")]
OUTPUTS = MEASURED + list(STATE_NAMES)  # what the plant's measure and state give, in that order
FMI2_ERROR = 3

try:
    find_compiler()
except FmuExportError as missing:
    pytestmark = pytest.mark.skip(reason=str(missing))


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("fmu") / "aircraft.fmu")


@pytest.fixture(scope="module")
def unzipped(fmu_path):
    directory = extract(str(fmu_path))
    yield directory
    shutil.rmtree(directory, ignore_errors=True)


@pytest.fixture(scope="module")
def model(fmu_path):
    return read_model_description(str(fmu_path))


@pytest.fixture(scope="module")
def commands(default_scenario):
    """The default scenario's open-loop excitation (training, then validation), per tick."""
    s = default_scenario
    return OpenLoopCommands(s.sweeps + s.pulses).table(0, s.control_start_tick, s.tick_s)


def refs(model) -> dict[str, int]:
    return {v.name: v.valueReference for v in model.modelVariables}


def slave(model, unzipped, initialise=True, name="aircraft") -> FMU2Slave:
    fmu = FMU2Slave(guid=model.guid, unzipDirectory=unzipped, modelIdentifier=model.coSimulation.modelIdentifier,
                    instanceName=name)  # fmt: skip
    fmu.instantiate()
    if initialise:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    return fmu


def fly_fmu(fmu, model, commands, first_tick=0, change_at=None, change=None) -> np.ndarray:
    """The outputs of every tick, read before the tick's step, as a clock task reads them."""
    vr = refs(model)
    outputs, inputs = [vr[n] for n in OUTPUTS], [vr["da_command"], vr["dr_command"]]
    rows = []
    for i, command in enumerate(commands.tolist()):
        k = first_tick + i
        if k == change_at:
            fmu.setReal([vr[name] for name in change], list(change.values()))
        rows.append(fmu.getReal(outputs))
        fmu.setReal(inputs, command)
        fmu.doStep(k * H_S, H_S)
    return np.array(rows)


def fly_plant(commands, params=PlantParams(), change_at=None, changed=None) -> np.ndarray:
    plant, x, rows = Plant(params), Plant.initial_state(), []
    for k, command in enumerate(commands.tolist()):
        if k == change_at:
            plant = Plant(changed)
        rows.append((*plant.measure(x, k), *x))
        x = plant.step(x, tuple(command))
    return np.array(rows)


def first_difference(got: np.ndarray, expected: np.ndarray) -> str:
    differ = np.argwhere(got.view(np.uint64) != expected.view(np.uint64))
    if not len(differ):
        return ""
    k, column = differ[0]
    return (f"{len(differ)} values differ, first at tick {k} {OUTPUTS[column]}: "
            f"{got[k, column]!r} != {expected[k, column]!r}")  # fmt: skip


def test_fmpy_finds_no_problem_and_reads_every_variable_with_its_unit(fmu_path, model):
    assert validate_fmu(str(fmu_path)) == []
    assert model.fmiVersion == "2.0" and model.modelExchange is None
    cs = model.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
    by_name = {v.name: v for v in model.modelVariables}
    assert [v.name for v in model.modelVariables if v.causality == "input"] == ["da_command", "dr_command"]
    assert [u.variable.name for u in model.outputs] == OUTPUTS[:14]
    assert all(u.dependencies == [] for u in model.outputs)  # no direct feedthrough: y_k is x_k's
    units = {name: by_name[name].unit for name in ("da_command", "measured.beta", "p", "dr_rate", "h",
                                                   "aircraft.ixx", "aircraft.density", "aircraft.dynamic_pressure")}
    assert units == {"da_command": "rad", "measured.beta": "rad", "p": "rad/s", "dr_rate": "rad/s", "h": "s",
                     "aircraft.ixx": "kg.m2", "aircraft.density": "kg/m3", "aircraft.dynamic_pressure": "Pa"}
    assert {u.name for u in model.unitDefinitions} >= {v.unit for v in model.modelVariables if v.unit}
    # The printed description too (FMPy's own reader of it).
    fmpy.dump(str(fmu_path))


def test_every_parameter_starts_at_the_plants_own_double(model):
    a, p = AircraftParams(), PlantParams()
    expected = {
        "h": p.dt_s, "aircraft.density": isa_density(a.altitude_m), "aircraft.airspeed": a.airspeed_m_s,
        "aircraft.alpha": math.radians(20.0), "aircraft.mass": a.mass_kg, "aircraft.izz": a.izz_kg_m2,
        "aircraft.cy.beta3": 5.083, "aircraft.cl.p": -0.25, "aircraft.cn.da": -0.0063,
        "aileron.position_limit": math.radians(25.0), "rudder.rate_limit": math.radians(120.0),
        "rudder.damping": 0.7, "sensor.p.num_s2": 0.00019, "sensor.beta.den_s0": 908.77,
        "aircraft.aileron_effectiveness": 1.0,
    }  # fmt: skip
    starts = {v.name: float(v.start) for v in model.modelVariables if v.causality == "parameter" and v.type == "Real"}
    assert {name: starts[name] for name in expected} == expected
    assert len(starts) == 1 + 10 + 21 + 8 + 24


def test_fmpy_simulation_with_an_input_signal_is_the_plant_bit_for_bit(fmu_path, commands):
    # 5 s of both training sweeps at once (the aileron's first 5 s, the rudder's first 5 s):
    # FMPy looks each step's next input event up from the first, so a signal that changes
    # every tick costs it time growing with the square of its length.
    training = np.column_stack([commands[:5000, 0], commands[12_500:17_500, 1]])
    n = len(training)
    signal = np.zeros(n, dtype=[("time", np.float64), ("da_command", np.float64), ("dr_command", np.float64)])
    signal["time"] = np.arange(n) * H_S
    signal["da_command"], signal["dr_command"] = training[:, 0], training[:, 1]
    result = simulate_fmu(str(fmu_path), stop_time=(n - 1) * H_S, output_interval=H_S, input=signal,
                          output=OUTPUTS[:14], fmi_type="CoSimulation")  # fmt: skip
    got = np.column_stack([result[name] for name in OUTPUTS[:14]])
    expected = fly_plant(training)[:, :14]
    assert got.shape == expected.shape == (n, 14)
    assert np.abs(expected[:, 0]).max() > 0.01 and np.abs(expected[:, 3]).max() > 0.1  # the aircraft moved
    assert first_difference(got, expected) == ""


def test_fmu2slave_stepped_by_hand_is_the_plant_bit_for_bit(model, unzipped, commands):
    fmu = slave(model, unzipped)
    try:
        got = fly_fmu(fmu, model, commands)  # training and validation: 50 s
    finally:
        fmu.terminate()
        fmu.freeInstance()
    expected = fly_plant(commands)
    assert np.abs(expected[:, 4:6]).max() > 0.05 and np.abs(expected[:, 4 + 6]).max() > 0.05  # surfaces moved
    assert first_difference(got, expected) == ""


def test_a_step_of_many_ticks_is_those_ticks_with_the_command_held(model, unzipped):
    vr = refs(model)
    outputs = [vr[n] for n in OUTPUTS]
    one, ten = slave(model, unzipped, name="one"), slave(model, unzipped, name="ten")
    try:
        for fmu in (one, ten):
            fmu.setReal([vr["da_command"], vr["dr_command"]], [0.2, -0.1])
        for k in range(100):
            one.doStep(k * H_S, H_S)
        t = 0.0
        for _ in range(10):  # the times as a master adds them up: 0.01 after 0.01 ...
            ten.doStep(t, 10 * H_S)
            t += 10 * H_S
        assert np.array(ten.getReal(outputs)).tobytes() == np.array(one.getReal(outputs)).tobytes()
        assert one.getRealStatus(2) == 100 * H_S  # fmi2LastSuccessfulTime
    finally:
        one.freeInstance()
        ten.freeInstance()


def test_a_change_in_flight_is_the_changed_plant_from_its_tick(model, unzipped, commands):
    # [change]: airspeed and aileron effectiveness are tunable, set between two steps. This
    # airspeed's dynamic pressure is one where libm's pow rounds apart from v * v (Python's
    # v**2 is pow), which the FMU must follow.
    airspeed = 197.07638679380696
    rho = isa_density(AircraftParams().altitude_m)
    assert 0.5 * rho * airspeed**2 != 0.5 * rho * (airspeed * airspeed)
    change_at, change = 20_000, {"aircraft.airspeed": airspeed, "aircraft.aileron_effectiveness": 0.4}
    base = PlantParams()
    changed = replace(base, aircraft=base.aircraft.changed(airspeed, 0.4))
    fmu = slave(model, unzipped)
    try:
        got = fly_fmu(fmu, model, commands[:30_000], change_at=change_at, change=change)
        qbar = fmu.getReal([refs(model)["aircraft.dynamic_pressure"]])[0]
    finally:
        fmu.freeInstance()
    expected = fly_plant(commands[:30_000], base, change_at, changed)
    assert qbar == changed.aircraft.dynamic_pressure_pa
    assert first_difference(got, expected) == ""
    unchanged = fly_plant(commands[:30_000])
    assert first_difference(got, unchanged) != ""  # the change did change the flight


def test_the_linear_aircraft_is_the_linear_plant(model, unzipped, commands):
    fmu = slave(model, unzipped, initialise=False)
    try:
        fmu.setBoolean([refs(model)["aircraft.nonlinear"]], [False])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        got = fly_fmu(fmu, model, commands[:10_000])
    finally:
        fmu.freeInstance()
    linear = PlantParams(aircraft=AircraftParams(nonlinear=False))
    assert first_difference(got, fly_plant(commands[:10_000], linear)) == ""
    assert first_difference(got, fly_plant(commands[:10_000])) != ""


def test_fmu_state_get_set_and_serialized_round_trip(model, unzipped, commands):
    fmu = slave(model, unzipped)
    other = slave(model, unzipped, name="other")
    try:
        fly_fmu(fmu, model, commands[:5000])
        state = fmu.getFMUstate()
        serialized = fmu.serializeFMUstate(state)
        ahead = fly_fmu(fmu, model, commands[5000:8000], first_tick=5000)
        fmu.setFMUstate(state)
        again = fly_fmu(fmu, model, commands[5000:8000], first_tick=5000)
        assert first_difference(again, ahead) == ""
        # Another instance, from the bytes: the same flight on.
        restored = other.deSerializeFMUstate(serialized)
        other.setFMUstate(restored)
        assert first_difference(fly_fmu(other, model, commands[5000:8000], first_tick=5000), ahead) == ""
        fmu.freeFMUstate(state)
        other.freeFMUstate(restored)
        with pytest.raises(FMICallException) as refused:  # bytes that are no state of this FMU
            other.deSerializeFMUstate(b"\0" * len(serialized))
        assert refused.value.status == FMI2_ERROR
    finally:
        fmu.freeInstance()
        other.freeInstance()


def call_refused(capsys, call, *args) -> str:
    """The call returns fmi2Error (FMPy raises on it) and logs one line; that line."""
    capsys.readouterr()
    with pytest.raises(FMICallException) as refused:
        call(*args)
    assert refused.value.status == FMI2_ERROR
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("[ERROR]")]
    assert len(lines) == 1, lines
    return lines[0]


def test_a_malformed_call_returns_an_error_status_and_changes_nothing(model, unzipped, commands, capsys):
    vr = refs(model)
    da = vr["da_command"]
    fmu, twin = slave(model, unzipped, name="mistreated"), slave(model, unzipped, name="twin")
    try:
        fly_fmu(fmu, model, commands[:1000])
        fly_fmu(twin, model, commands[:1000])
        t = 1000 * H_S
        assert "not a whole multiple" in call_refused(capsys, fmu.doStep, t, 1.5 * H_S)
        assert "not a whole multiple" in call_refused(capsys, fmu.doStep, t, 0.0)
        assert "not a whole multiple" in call_refused(capsys, fmu.doStep, t, -H_S)
        assert "not a whole multiple" in call_refused(capsys, fmu.doStep, t, math.nan)
        assert "the FMU is at t = 1" in call_refused(capsys, fmu.doStep, t + 0.5, H_S)
        held = fmu.getReal([da])
        assert "da_command = nan" in call_refused(capsys, fmu.setReal, [da], [math.nan])
        assert "must be finite" in call_refused(capsys, fmu.setReal, [vr["dr_command"], da], [0.1, math.inf])
        assert fmu.getReal([da, vr["dr_command"]]) == held + [commands[999, 1]]  # neither was set
        assert "fixed parameter" in call_refused(capsys, fmu.setReal, [vr["aircraft.mass"]], [20_000.0])
        assert "cannot be set" in call_refused(capsys, fmu.setReal, [vr["beta"]], [0.1])
        assert "must be > 0" in call_refused(capsys, fmu.setReal, [vr["aircraft.airspeed"]], [-150.0])
        assert "value reference 100000" in call_refused(capsys, fmu.getReal, [100_000])
        # The refused calls left it flying as its twin does.
        rest = commands[1000:3000]
        assert first_difference(fly_fmu(fmu, model, rest, 1000), fly_fmu(twin, model, rest, 1000)) == ""
    finally:
        fmu.freeInstance()
        twin.freeInstance()
    early = slave(model, unzipped, initialise=False, name="early")
    try:
        assert "must be > 0" in call_refused(capsys, early.setReal, [vr["aircraft.mass"]], [-1.0])
        assert "only in step mode" in call_refused(capsys, early.doStep, 0.0, H_S)
    finally:
        early.freeInstance()


def test_a_step_whose_state_stops_being_finite_is_refused_at_the_last_finite_tick(model, unzipped, commands,
                                                                                 capsys):
    vr = refs(model)
    fmu = slave(model, unzipped)
    try:
        fly_fmu(fmu, model, commands[:1000])  # rolling: p is not 0
        fmu.setReal([vr["aircraft.airspeed"]], [1e-300])  # legal, and b/2V overflows at once
        before = fmu.getReal([vr[name] for name in OUTPUTS])
        line = call_refused(capsys, fmu.doStep, 1000 * H_S, 10 * H_S)
        assert "not finite after tick 1000" in line
        assert fmu.getReal([vr[name] for name in OUTPUTS]) == before and all(map(math.isfinite, before))
        assert fmu.getRealStatus(2) == 1000 * H_S  # fmi2LastSuccessfulTime: no tick flown
    finally:
        fmu.freeInstance()


def test_another_guid_or_model_exchange_is_refused(model, unzipped):
    wrong = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=unzipped,
                      modelIdentifier=model.coSimulation.modelIdentifier)  # fmt: skip
    with pytest.raises(Exception, match="Failed to instantiate"):
        wrong.instantiate()
    wrong.freeLibrary()
    exchange = FMU2Slave(guid=model.guid, unzipDirectory=unzipped, modelIdentifier=model.coSimulation.modelIdentifier)
    model_exchange = 0  # fmi2ModelExchange
    component = exchange.fmi2Instantiate(b"exchange", model_exchange, model.guid.encode(), b"",
                                         byref(defaultCallbacks), 0, 0)  # fmt: skip
    assert component is None
    exchange.freeLibrary()


def test_fmpy_recompiles_it_from_its_sources(model, unzipped, tmp_path, commands):
    # sources/ is what another platform's user compiles: FMPy's own build (CMake) from it.
    build = pytest.importorskip("fmpy.build")
    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed")
    rebuilt = tmp_path / "rebuilt"
    shutil.copytree(unzipped, rebuilt)
    binary = rebuilt / "binaries" / "linux64" / f"{model.coSimulation.modelIdentifier}.so"
    binary.unlink()
    (tmp_path / "build").mkdir()
    build.build_platform_binary(rebuilt, build_dir=tmp_path / "build")
    assert binary.is_file()
    fmu = slave(model, str(rebuilt))
    try:
        got = fly_fmu(fmu, model, commands[:3000])
    finally:
        fmu.freeInstance()
    assert first_difference(got, fly_plant(commands[:3000])) == ""


def test_the_command_writes_the_fmu_and_says_so_in_one_line(tmp_path, monkeypatch):
    out = tmp_path / "aircraft.fmu"
    done = cli("fmu", "export", "--out", out)
    assert done.returncode == 0, done.stderr
    assert validate_fmu(str(out)) == [] and str(out) in done.stdout
    wrong = cli("fmu", "export", "--out", tmp_path / "aircraft.zip")
    assert wrong.returncode == 2 and wrong.stderr.count("\n") == 1 and "ends in .fmu" in wrong.stderr
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no compiler on it
    missing = cli("fmu", "export", "--out", tmp_path / "other.fmu")
    assert missing.returncode == 1 and missing.stderr.count("\n") == 1 and "no C compiler" in missing.stderr
    assert not (tmp_path / "other.fmu").exists()
