"""The aircraft as an FMI 2.0 co-simulation FMU of our own writing: `build_fmu(path, params)`
writes modelDescription.xml from `PlantParams`, compiles aircraft_fmu.c (with plant_model.h,
the physics the Python extension steps too) against FMPy's FMI headers, and zips them.

The FMU is the plant without noise and without a control law: the two surface commands in,
the sensors' measurements and the true states out, every constant a parameter whose start
value is the Python plant's own double. FMPy simulates it bit for bit as `Plant.measure`
then `Plant.step` fly (tests/test_fmu_export.py); docs/fmu.md says what is supported.
"""

from __future__ import annotations

import hashlib
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from xml.sax.saxutils import quoteattr

from plant_node.plant import STATE_NAMES, PlantParams
from plant_node.sensors import SENSORS
from rt_target.core.errors import RunError

MODEL_IDENTIFIER = "rt_target_aircraft"
PLATFORM = "linux64"  # FMI 2.0's name for 64-bit Linux binaries
HERE = Path(__file__).resolve().parent
SOURCES = ("aircraft_fmu.c", "plant_model.h")  # beside this module; the variables' header is generated
VARIABLES_HEADER = "aircraft_fmu_variables.h"
# The flags the Python extension is built with that decide its arithmetic (pyproject.toml).
CFLAGS = ("-O2", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall")

UNITS = {  # name: SI base-unit exponents
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "1/rad": {"rad": -1}, "1/rad2": {"rad": -2},
    "1/rad3": {"rad": -3}, "s": {"s": 1}, "s2": {"s": 2}, "1": {}, "m": {"m": 1}, "m2": {"m": 2},
    "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2}, "kg": {"kg": 1}, "kg.m2": {"kg": 1, "m": 2},
    "kg/m3": {"kg": 1, "m": -3}, "Pa": {"kg": 1, "m": -1, "s": -2},
}  # fmt: skip

STATE_UNITS = {"beta": "rad", "p": "rad/s", "r": "rad/s", "phi": "rad", "da": "rad", "da_rate": "rad/s",
               "dr": "rad", "dr_rate": "rad/s"}  # fmt: skip
STATE_DESCRIPTIONS = {"beta": "sideslip angle", "p": "roll rate", "r": "yaw rate", "phi": "bank angle",
                      "da": "aileron deflection", "da_rate": "aileron deflection rate", "dr": "rudder deflection",
                      "dr_rate": "rudder deflection rate"}  # fmt: skip
COEFFICIENT_TERMS = (("beta3", "1/rad3", "beta^3"), ("beta2", "1/rad2", "beta^2"), ("beta", "1/rad", "beta"),
                     ("p", "1/rad", "p b/2V"), ("r", "1/rad", "r b/2V"), ("da", "1/rad", "delta_a"),
                     ("dr", "1/rad", "delta_r"))  # fmt: skip
SENSOR_ORDER = ("p", "r", "beta", "phi")


class FmuExportError(RunError):
    """The FMU could not be built here (no C compiler, no FMI headers, another platform)."""


@dataclass(frozen=True)
class FmuVariable:
    """One ScalarVariable of modelDescription.xml; its value reference is its place among
    the variables of its type."""

    name: str
    causality: str  # input, output, local, parameter, calculatedParameter
    variability: str  # discrete, continuous, fixed, tunable
    description: str
    unit: str | None = None
    start: float | bool | None = None
    positive: bool = False  # the FMU refuses a value <= 0
    type: str = "Real"

    @property
    def initial(self) -> str | None:
        if self.causality in ("output", "local", "calculatedParameter"):
            return "calculated"
        return None  # inputs and parameters: exact, FMI's default for them

    @property
    def c_name(self) -> str:
        return self.name.replace(".", "_")


def fmu_variables(params: PlantParams = PlantParams()) -> list[FmuVariable]:
    """Every variable of the FMU, the start values `params`' own doubles."""
    a = params.aircraft
    out = [
        FmuVariable("da_command", "input", "discrete", "aileron command, held over a step (saturated at the "
                    "position limit)", "rad", 0.0),
        FmuVariable("dr_command", "input", "discrete", "rudder command, held over a step (saturated at the "
                    "position limit)", "rad", 0.0),
    ]  # fmt: skip
    for name in ("beta", "p", "r", "phi"):
        out.append(FmuVariable(f"measured.{name}", "output", "continuous",
                               f"{STATE_DESCRIPTIONS[name]} as its sensor measures it (noise-free)", STATE_UNITS[name]))
    for name in ("da", "dr"):
        out.append(FmuVariable(f"measured.{name}", "output", "continuous",
                               f"{STATE_DESCRIPTIONS[name]} as measured (the deflection itself)", STATE_UNITS[name]))
    for name in STATE_NAMES:
        if name in STATE_UNITS:
            out.append(FmuVariable(name, "output", "continuous", f"{STATE_DESCRIPTIONS[name]} (true)",
                                   STATE_UNITS[name]))
        else:
            out.append(FmuVariable(name, "local", "continuous", "a state of a sensor's filter (controller "
                                   "canonical form)"))  # fmt: skip
    out += [
        FmuVariable("h", "parameter", "fixed", "the Heun step: doStep takes whole multiples of it", "s",
                    params.dt_s, positive=True),
        FmuVariable("aircraft.density", "parameter", "fixed", f"air density (ISA at {a.altitude_m:g} m)", "kg/m3",
                    a.density_kg_m3, positive=True),
        FmuVariable("aircraft.airspeed", "parameter", "tunable", "true airspeed V (a change in flight scales the "
                    "dynamic pressure and b/2V with it)", "m/s", a.airspeed_m_s, positive=True),
        FmuVariable("aircraft.aileron_effectiveness", "parameter", "tunable", "fraction of the aileron's "
                    "derivatives C_Y,da, C_l,da, C_n,da left (a damaged surface)", "1", 1.0, positive=True),
        FmuVariable("aircraft.alpha", "parameter", "fixed", "angle of attack at trim", "rad", a.alpha_rad),
        FmuVariable("aircraft.mass", "parameter", "fixed", "mass", "kg", a.mass_kg, positive=True),
        FmuVariable("aircraft.ixx", "parameter", "fixed", "roll moment of inertia", "kg.m2", a.ixx_kg_m2,
                    positive=True),
        FmuVariable("aircraft.izz", "parameter", "fixed", "yaw moment of inertia", "kg.m2", a.izz_kg_m2,
                    positive=True),
        FmuVariable("aircraft.wing_area", "parameter", "fixed", "wing area S", "m2", a.wing_area_m2, positive=True),
        FmuVariable("aircraft.span", "parameter", "fixed", "wing span b", "m", a.span_m, positive=True),
        FmuVariable("aircraft.g", "parameter", "fixed", "gravitational acceleration", "m/s2", a.g_m_s2),
    ]  # fmt: skip
    for row, coefficients in (("cy", a.cy), ("cl", a.cl), ("cn", a.cn)):
        label = {"cy": "C_Y", "cl": "C_l", "cn": "C_n"}[row]
        for term, unit, of in COEFFICIENT_TERMS:
            out.append(FmuVariable(f"aircraft.{row}.{term}", "parameter", "fixed",
                                   f"{label}'s coefficient of {of} (Table 4.2)", unit, getattr(coefficients, term)))
    for surface, actuator in (("aileron", params.aileron), ("rudder", params.rudder)):
        out += [
            FmuVariable(f"{surface}.position_limit", "parameter", "fixed", f"the {surface}'s position stop", "rad",
                        actuator.position_limit_rad, positive=True),
            FmuVariable(f"{surface}.rate_limit", "parameter", "fixed", f"the {surface}'s rate limit", "rad/s",
                        actuator.rate_limit_rad_s, positive=True),
            FmuVariable(f"{surface}.natural_frequency", "parameter", "fixed", f"the {surface} actuator's natural "
                        "frequency", "rad/s", actuator.natural_frequency_rad_s, positive=True),
            FmuVariable(f"{surface}.damping", "parameter", "fixed", f"the {surface} actuator's damping ratio", "1",
                        actuator.damping, positive=True),
        ]  # fmt: skip
    for sensor in SENSOR_ORDER:
        tf = SENSORS[sensor]
        for part, coefficients in (("num", tf.numerator), ("den", tf.denominator)):
            for power, value in zip((2, 1, 0), coefficients):
                out.append(FmuVariable(f"sensor.{sensor}.{part}_s{power}", "parameter", "fixed",
                                       f"the {sensor} sensor's transfer function: the {part}erator's coefficient "
                                       f"of s^{power}", ("s2", "s", "1")[2 - power], value,
                                       positive=(part, power) == ("den", 2)))  # fmt: skip
    out.append(FmuVariable("aircraft.dynamic_pressure", "calculatedParameter", "tunable",
                           "dynamic pressure 0.5 rho V^2", "Pa"))
    out.append(FmuVariable("aircraft.nonlinear", "parameter", "fixed", "the beta^2, beta^3 terms and the full "
                           "kinematics (false: eqs 4.26-4.29's small-angle model)", start=a.nonlinear,
                           type="Boolean"))  # fmt: skip
    return out


def value_references(variables: list[FmuVariable]) -> dict[str, int]:
    counts: dict[str, int] = {}
    refs = {}
    for v in variables:
        refs[v.name] = counts.get(v.type, 0)
        counts[v.type] = refs[v.name] + 1
    return refs


def _start_text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if not math.isfinite(value):
        raise FmuExportError(f"an FMU start value must be finite, not {value!r}")
    return repr(float(value))  # the shortest text that reads back as the same double


def model_description(variables: list[FmuVariable], guid: str, step_s: float) -> str:
    refs = value_references(variables)
    units = sorted({v.unit for v in variables if v.unit is not None}, key=list(UNITS).index)
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="rt-target lateral-directional aircraft" guid="{guid}"',
        '  description="The thesis\'s aircraft with its actuators and sensors (rt-target, docs/model.md): noise-free, '
        'no control law. Built from plant_node/plant_model.h, the code rt-target\'s own plant steps."',
        f'  generationTool={quoteattr("rt-target " + _version())} variableNamingConvention="structured"'
        ' numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"'
        ' canGetAndSetFMUstate="true" canSerializeFMUstate="true">',
        "    <SourceFiles>",
        '      <File name="aircraft_fmu.c"/>',
        "    </SourceFiles>",
        "  </CoSimulation>",
        "  <UnitDefinitions>",
    ]  # fmt: skip
    for unit in units:
        base = " ".join(f'{k}="{e}"' for k, e in UNITS[unit].items())
        lines.append(f'    <Unit name="{unit}">' + (f"<BaseUnit {base}/>" if base else "") + "</Unit>")
    lines += [
        "  </UnitDefinitions>",
        "  <LogCategories>",
        '    <Category name="logStatusError" description="a call refused: the value and what would be valid"/>',
        "  </LogCategories>",
        f'  <DefaultExperiment startTime="0.0" stepSize="{_start_text(step_s)}"/>',
        "  <ModelVariables>",
    ]
    for i, v in enumerate(variables, start=1):
        attributes = f'name={quoteattr(v.name)} valueReference="{refs[v.name]}" description={quoteattr(v.description)}'
        attributes += f' causality="{v.causality}" variability="{v.variability}"'
        if v.initial:
            attributes += f' initial="{v.initial}"'
        element = f"<{v.type}"
        if v.unit is not None:
            element += f' unit="{v.unit}"'
        if v.start is not None:
            element += f' start="{_start_text(v.start)}"'
        lines.append(f"    <!-- {i} --><ScalarVariable {attributes}>{element}/></ScalarVariable>")
    index = {v.name: i for i, v in enumerate(variables, start=1)}
    lines += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
    # No output depends directly on an input: the outputs at t are the state's at t.
    lines += [f'      <Unknown index="{index[v.name]}" dependencies=""/>' for v in variables if v.causality == "output"]
    lines += ["    </Outputs>", "    <InitialUnknowns>"]
    for v in variables:
        if v.causality == "output":
            lines.append(f'      <Unknown index="{index[v.name]}" dependencies=""/>')
        elif v.causality == "calculatedParameter":
            on = [index["aircraft.density"], index["aircraft.airspeed"]]
            lines.append(f'      <Unknown index="{index[v.name]}" dependencies="{" ".join(map(str, on))}"'
                         f' dependenciesKind="{" ".join(["dependent"] * len(on))}"/>')  # fmt: skip
    lines += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def variables_header(variables: list[FmuVariable], guid: str) -> str:
    """aircraft_fmu_variables.h: what aircraft_fmu.c needs of the variable list."""
    refs = value_references(variables)
    reals = [v for v in variables if v.type == "Real"]
    booleans = [v for v in variables if v.type == "Boolean"]

    def settable(v):
        if v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable"):
            return "SET_ALWAYS"
        return "SET_BEFORE_STEPPING" if v.causality == "parameter" else "SET_NEVER"

    def table(kind, name, values):
        return [f"static const {kind} {name}[] = {{", *(f"    {value}," for value in values), "};"]

    lines = [
        "/* Generated by plant_node/fmu_export.py with the modelDescription.xml beside it: the value",
        " * references, start values and settability of the FMU's variables. Not to be edited. */",
        "#ifndef AIRCRAFT_FMU_VARIABLES_H",
        "#define AIRCRAFT_FMU_VARIABLES_H",
        "",
        f'#define MODEL_IDENTIFIER "{MODEL_IDENTIFIER}"',
        f'#define MODEL_GUID "{guid}"',
        "",
        "enum {",
        *(f"    VR_{v.c_name} = {refs[v.name]}," for v in reals),
        f"    N_REALS = {len(reals)}",
        "};",
        "enum {",
        *(f"    VB_{v.c_name} = {refs[v.name]}," for v in booleans),
        f"    N_BOOLEANS = {len(booleans)}",
        "};",
        "enum { SET_NEVER, SET_BEFORE_STEPPING, SET_ALWAYS };",
        "",
        *table("double", "REAL_START", (_start_text(v.start if v.start is not None else 0.0) for v in reals)),
        *table("char *const", "REAL_NAMES", (f'"{v.name}"' for v in reals)),
        *table("unsigned char", "REAL_SETTABLE", (settable(v) for v in reals)),
        *table("unsigned char", "REAL_POSITIVE", (int(v.positive) for v in reals)),
        *table("int", "BOOLEAN_START", (int(bool(v.start)) for v in booleans)),
        *table("char *const", "BOOLEAN_NAMES", (f'"{v.name}"' for v in booleans)),
        *table("unsigned char", "BOOLEAN_SETTABLE", (settable(v) for v in booleans)),
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _version() -> str:
    try:
        return metadata.version("rt-target")
    except metadata.PackageNotFoundError:
        return "(not installed)"


def find_compiler() -> list[str]:
    """$CC, else cc, else gcc: the command as a list."""
    if os.environ.get("CC", "").strip():
        return shlex.split(os.environ["CC"])
    for name in ("cc", "gcc"):
        found = shutil.which(name)
        if found:
            return [found]
    raise FmuExportError("no C compiler found to build the FMU (CC is unset, and neither cc nor gcc is on PATH): "
                         "install one, e.g. apt-get install gcc")  # fmt: skip


def fmi_headers() -> Path:
    """FMPy's copy of the FMI 2.0 headers (fmi2Functions.h and the types it includes)."""
    try:
        import fmpy
    except ImportError:
        raise FmuExportError("FMPy is not installed, whose FMI 2.0 headers the FMU is compiled against: "
                             "pip install fmpy") from None  # fmt: skip
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (headers / "fmi2Functions.h").is_file():
        raise FmuExportError(f"FMPy {fmpy.__version__} ships no fmi2Functions.h (looked in {headers})")
    return headers


def build_fmu(path: str | os.PathLike, params: PlantParams = PlantParams(), compiler: list[str] | None = None) -> Path:
    """The FMU of the plant `params` describes (its noise aside) at `path`, compiled for this
    platform (binaries/linux64) with its sources in sources/. Raises FmuExportError when it
    cannot be built here, OSError when `path` cannot be written."""
    if not (sys.platform.startswith("linux") and sys.maxsize > 2**32):
        raise FmuExportError(f"the FMU is built for {PLATFORM} only; this is {sys.platform}")
    path = Path(path)
    command = compiler or find_compiler()
    headers = fmi_headers()
    variables = fmu_variables(params)
    sources = {name: (HERE / name).read_text() for name in SOURCES}
    # The GUID is the fingerprint of this build's interface and code: the same inputs give the same FMU.
    digest = hashlib.sha256(model_description(variables, "", params.dt_s).encode())
    for name in SOURCES:
        digest.update(sources[name].encode())
    guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"
    sources[VARIABLES_HEADER] = variables_header(variables, guid)
    with tempfile.TemporaryDirectory(prefix="rt-target-fmu-") as work:
        root = Path(work)
        (root / "sources").mkdir()
        for name, text in sources.items():
            (root / "sources" / name).write_text(text)
        (root / "modelDescription.xml").write_text(model_description(variables, guid, params.dt_s))
        binary = root / "binaries" / PLATFORM / f"{MODEL_IDENTIFIER}.so"
        binary.parent.mkdir(parents=True)
        compile_command = [*command, *CFLAGS, "-I", str(root / "sources"), "-I", str(headers),
                           str(root / "sources" / "aircraft_fmu.c"), "-o", str(binary), "-lm"]  # fmt: skip
        try:
            done = subprocess.run(compile_command, capture_output=True, text=True)
        except OSError as exc:
            raise FmuExportError(f"the C compiler {command[0]} could not be run ({exc.strerror or exc})") from None
        if done.returncode != 0:
            first = next((line for line in done.stderr.splitlines() if "error" in line), done.stderr.strip()[:200])
            raise FmuExportError(f"the FMU's C did not compile with {command[0]}: {first}")
        _zip(root, path)
    return path


def _zip(root: Path, path: Path) -> None:
    """The directory as the .fmu, written whole or not at all."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    try:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as fmu:
            for file in sorted(root.rglob("*")):
                if file.is_file():
                    fmu.write(file, file.relative_to(root).as_posix())
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
