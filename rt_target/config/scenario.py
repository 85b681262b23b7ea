"""Scenario files: what a run does, in TOML, validated completely before anything runs.

A user's file is laid over the default scenario shipped in the package, so it need only
name what it changes. Every key is checked for type and range, unknown keys are refused,
and the first problem raises `ScenarioError` with one message naming the key, the bad
value and what is allowed.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from dmdc_node.options import INPUT_SAMPLINGS, NUISANCE_TERMS, REGRESSIONS, SENSOR_ALIGNMENTS, STATE_ESTIMATORS
from dmdc_node.sampling import IntervalSampler
from plant_node.actuators import AILERON, RUDDER
from plant_node.excitation import SURFACES, Pulse, Sweep
from plant_node.supervision import REVERSION_MODES, SupervisionConfig

NOISE_CASES = ("clean", "medium", "high")
CONTROLLERS = ("mpc", "classic")
PHASES = ("training", "validation", "control")

# Keys a scenario may set that the default leaves out (commented there).
OPTIONAL_KEYS = {("noise", "sigma")}

# Upper bounds where a value beyond them cannot work (docs/scenarios.md says why for each).
# The plant: the real-time loop's own work (wake-up, spin, timing) takes tens of
# microseconds a tick on these machines, so above 10 kHz no tick fits its period; below
# 100 Hz Heun's method is unstable on the sensors' fastest pole (-140 rad/s).
PLANT_HZ_RANGE = (100, 10_000)
# The condensed QP has 2M variables and 8M inequalities; a step at M = 20 takes ~0.7 ms here
# (p99 1 ms, BENCHMARKS.md) and grows about as M^1.5, so beyond M = 50 no step fits the
# MPC's 10 ms period. P costs memory (8 P M floats in Su) and the build for a new model, not
# the step: P = 1000 (100 s ahead at 0.1 s) holds Su in 0.8 MB at M = 50.
MAX_CONTROL_HORIZON = 50
MAX_PREDICTION_HORIZON = 1000
# References the aircraft can follow: full aileron holds a steady roll rate of about
# 180 deg/s (-C_l,da / C_l,p * 2V/b * 25 deg); sideslip commands beyond 10 deg leave the
# regime where the cubic terms of Table 4.2 are small and approach the departure limit.
MAX_P_COM_DPS = 180.0
MAX_BETA_COM_DEG = 10.0
SURFACE_LIMITS_DEG = {"da": math.degrees(AILERON.position_limit_rad), "dr": math.degrees(RUDDER.position_limit_rad)}


class ScenarioError(ValueError):
    """A scenario value that cannot run; the message says which and what would be valid."""


@dataclass(frozen=True)
class RollCommand:
    start_s: float
    duration_s: float
    p_com_dps: float


@dataclass(frozen=True)
class Phases:
    training_end_s: float
    validation_end_s: float
    end_s: float


@dataclass(frozen=True)
class Rates:
    plant_hz: int
    mpc_hz: int
    dmdc_hz: int


@dataclass(frozen=True)
class Cores:
    plant: int
    mpc: int
    dmdc: int


@dataclass(frozen=True)
class NoiseConfig:
    case: str
    seed: int
    sigma: tuple[float, float, float] | None


@dataclass(frozen=True)
class MpcConfig:
    ts_s: float
    prediction_horizon: int
    control_horizon: int
    output_weights: tuple[float, ...]
    rate_weights: tuple[float, ...]
    input_limits_deg: tuple[float, ...]
    rate_limits_dps: tuple[float, ...]
    integral_gain_p: float
    integral_gain_beta: float
    state_estimator: str = "none"  # or "kalman": the MPC filters its measurements with the model


@dataclass(frozen=True)
class DmdcConfig:
    """How the DMDc samples the 1 kHz measurements (dmdc_node/options.py, docs/dmdc.md)."""

    rank: int  # 0: no truncation
    input_sampling: str = "mean_and_slope"  # "instant" + "none" + no terms: the thesis's plain DMDc
    sensor_alignment: str = "sensor_matched"
    nuisance_terms: tuple[str, ...] = NUISANCE_TERMS
    regression: str = "least_squares"  # or "instrumental_variables" (noise-robust)
    adaptive: bool = False  # keep updating the model online (dmdc_node/adaptive.py)
    forgetting: float = 0.996  # per 0.1 s snapshot; memory 1 / (1 - forgetting) snapshots
    update_every_s: float = 1.0  # how often an adaptive model is published


@dataclass(frozen=True)
class ClawConfig:
    k_p: float
    k_p_int: float
    k_r: float
    k_beta: float
    k_beta_int: float
    k_ari: float


@dataclass(frozen=True)
class Scenario:
    name: str
    phases: Phases
    sweeps: tuple[Sweep, ...]
    pulses: tuple[Pulse, ...]
    controller: str
    beta_com_deg: float
    rolls: tuple[RollCommand, ...]
    noise: NoiseConfig
    rates: Rates
    cores: Cores
    mpc: MpcConfig
    dmdc: DmdcConfig
    claw: ClawConfig
    supervision: SupervisionConfig = SupervisionConfig()
    source: str = field(default="<default>", compare=False)

    # Tick arithmetic: every period is a whole number of plant ticks (checked on load).
    @property
    def plant_dt_s(self) -> float:
        return 1.0 / self.rates.plant_hz

    @property
    def mpc_period_ticks(self) -> int:
        return self.rates.plant_hz // self.rates.mpc_hz

    @property
    def dmdc_period_ticks(self) -> int:
        return self.rates.plant_hz // self.rates.dmdc_hz

    def tick_of(self, t_s: float) -> int:
        return round(t_s * self.rates.plant_hz)

    @property
    def total_ticks(self) -> int:
        return self.tick_of(self.phases.end_s)

    @property
    def training_end_tick(self) -> int:
        return self.tick_of(self.phases.training_end_s)

    @property
    def control_start_tick(self) -> int:
        return self.tick_of(self.phases.validation_end_s)

    def phase_at_tick(self, tick: int) -> str:
        if tick < self.training_end_tick:
            return "training"
        if tick < self.control_start_tick:
            return "validation"
        return "control"

    def with_run_options(self, controller: str | None = None, noise_case: str | None = None,
                         seed: int | None = None) -> "Scenario":  # fmt: skip
        """A copy with the command line's usual overrides applied (None keeps a value)."""
        if controller is not None and controller not in CONTROLLERS:
            raise ScenarioError(f"controller {controller!r}: must be one of {', '.join(CONTROLLERS)}")
        if noise_case is not None and noise_case not in NOISE_CASES:
            raise ScenarioError(f"noise case {noise_case!r}: must be one of {', '.join(NOISE_CASES)}")
        noise = NoiseConfig(
            noise_case or self.noise.case, self.noise.seed if seed is None else seed, self.noise.sigma
        )
        return self.with_overrides(controller=controller or self.controller, noise=noise)

    def with_overrides(self, **changes) -> "Scenario":
        """A copy with top-level fields replaced, e.g. controller="classic"."""
        from dataclasses import replace

        return replace(self, **changes)


# ---------------------------------------------------------------- loading


def default_scenario_text() -> str:
    return resources.files("rt_target.config").joinpath("scenarios/default.toml").read_text()


def builtin_scenarios() -> list[str]:
    return sorted(
        p.name[: -len(".toml")] for p in resources.files("rt_target.config").joinpath("scenarios").iterdir()
        if p.name.endswith(".toml") and p.name != "default.toml"
    )  # fmt: skip


def load_scenario(path=None) -> Scenario:
    """The default scenario, with a file (or a built-in scenario's name) laid over it; a
    list of them is laid on in order, each over the result of the ones before."""
    data = tomllib.loads(default_scenario_text())
    layers = [] if path is None else list(path) if isinstance(path, (list, tuple)) else [path]
    for layer in layers:
        source, text = scenario_layer_text(layer)
        try:
            user = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
        data = _overlay(data, user, source)
    return parse_scenario(data, source=" + ".join(map(str, layers)) or "<default>")


def scenario_layer_text(layer) -> tuple[str, str]:
    if isinstance(layer, str) and layer in builtin_scenarios() and not Path(layer).exists():
        return layer, resources.files("rt_target.config").joinpath(f"scenarios/{layer}.toml").read_text()
    path = Path(layer)
    if path.exists() and not path.is_file():
        raise ScenarioError(f"{path}: not a regular file; a scenario is a TOML file")
    try:
        return str(path), path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason}); a scenario is a TOML file") from None
    except OSError as exc:
        raise ScenarioError(
            f"{path}: cannot read scenario file ({exc.strerror}); built-in scenarios: "
            + ", ".join(["default", *builtin_scenarios()])
        ) from None


def _overlay(base: dict, user: dict, source: str, where: str = "") -> dict:
    """User tables replace keys of the default; arrays of tables replace the whole list."""
    merged = dict(base)
    for key, value in user.items():
        name = f"{where}.{key}" if where else key
        if key not in base and (where, key) in OPTIONAL_KEYS:
            merged[key] = value
            continue
        if key not in base:
            allowed = ", ".join(sorted(set(base) | {k for w, k in OPTIONAL_KEYS if w == where})) or "(none)"
            raise ScenarioError(f"{source}: unknown key '{name}'; allowed here: {allowed}")
        if isinstance(value, dict) and isinstance(base[key], dict):
            merged[key] = _overlay(base[key], value, source, name)
        else:
            merged[key] = value
    return merged


class _Reader:
    """Typed access to one TOML table that reports its problems with the full key name."""

    def __init__(self, table: Any, where: str, source: str):
        if not isinstance(table, dict):
            raise ScenarioError(f"{source}: '{where}' must be a table, got {table!r}")
        self.table, self.where, self.source = table, where, source
        self.used: set[str] = set()

    def fail(self, key: str, value: Any, allowed: str):
        raise ScenarioError(f"{self.source}: {self.where}.{key} = {value!r}: {allowed}")

    def raw(self, key: str):
        self.used.add(key)
        if key not in self.table:
            raise ScenarioError(f"{self.source}: {self.where}.{key} is missing")
        return self.table[key]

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

    def tables(self, key: str) -> list["_Reader"]:
        value = self.raw(key)
        if not isinstance(value, list):
            self.fail(key, value, "must be an array of tables ([[...]])")
        return [_Reader(item, f"{self.where}.{key}[{i}]", self.source) for i, item in enumerate(value)]

    def done(self):
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            allowed = ", ".join(sorted(self.used))
            raise ScenarioError(
                f"{self.source}: unknown key '{self.where}.{unknown[0]}'; allowed here: {allowed}"
            )


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    root = _Reader(data, "scenario", source)
    root.where = ""

    def section(name: str) -> _Reader:
        return _Reader(root.raw(name), name, source)

    name = root.text("name")

    ph = section("phases")
    phases = Phases(
        ph.number("training_end_s", positive=True),
        ph.number("validation_end_s", positive=True),
        ph.number("end_s", positive=True),
    )
    ph.done()
    if not phases.training_end_s <= phases.validation_end_s <= phases.end_s:
        raise ScenarioError(
            f"{source}: phases must satisfy 0 < training_end_s <= validation_end_s <= end_s, got "
            f"{phases.training_end_s}, {phases.validation_end_s}, {phases.end_s}"
        )

    tr = section("training")
    sweeps = []
    for s in tr.tables("sweep"):
        sweep = Sweep(
            s.choice("surface", SURFACES),
            s.number("start_s", min_value=0.0),
            s.number("duration_s", positive=True),
            s.number("f0_hz", positive=True),
            s.number("f1_hz", positive=True),
            s.number("amplitude_deg"),
        )
        _amplitude(s, sweep.surface, sweep.amplitude_deg)
        s.done()
        _within(s, sweep.start_s, sweep.duration_s, 0.0, phases.training_end_s, "training")
        sweeps.append(sweep)
    tr.done()

    va = section("validation")
    pulses = []
    for p in va.tables("pulse"):
        pulse = Pulse(
            p.choice("surface", SURFACES),
            p.number("start_s", min_value=0.0),
            p.number("duration_s", positive=True),
            p.number("amplitude_deg"),
        )
        _amplitude(p, pulse.surface, pulse.amplitude_deg)
        p.done()
        _within(p, pulse.start_s, pulse.duration_s, phases.training_end_s, phases.validation_end_s, "validation")
        pulses.append(pulse)
    va.done()

    co = section("control")
    controller = co.choice("controller", CONTROLLERS)
    beta_com_deg = co.number("beta_com_deg")
    if abs(beta_com_deg) > MAX_BETA_COM_DEG:
        co.fail("beta_com_deg", beta_com_deg, f"must lie within +-{MAX_BETA_COM_DEG:g} deg: beyond it the cubic "
                "terms of the aerodynamics dominate and the aircraft nears its departure limit")  # fmt: skip
    rolls = []
    for r in co.tables("roll"):
        roll = RollCommand(r.number("start_s", min_value=0.0), r.number("duration_s", positive=True), r.number("p_com_dps"))
        r.done()
        _within(r, roll.start_s, roll.duration_s, phases.validation_end_s, phases.end_s, "control")
        rolls.append(roll)
    _roll_rates(co, rolls)
    supervision = SupervisionConfig(
        co.choice("reversion", REVERSION_MODES),
        int(co.number("reversion_after", integer=True, positive=True)),
        int(co.number("reengage_after", integer=True, min_value=0)),
        co.number("departure_beta_deg", positive=True, max_value=90.0),
        co.number("departure_p_dps", positive=True),
        co.number("tolerated_missing_pct", min_value=0.0, max_value=100.0),
    )
    co.done()

    no = section("noise")
    case = no.choice("case", NOISE_CASES)
    seed = int(no.number("seed", integer=True, min_value=0))
    sigma = no.vector("sigma", 3, non_negative=True) if "sigma" in no.table else None
    no.used.add("sigma")
    no.done()

    ra = section("rates")
    low, high = PLANT_HZ_RANGE
    ra.number("plant_hz", integer=True, min_value=low, max_value=high,
              why="a real-time tick does not fit a shorter period on these machines (and below 100 Hz Heun's "
                  "method is unstable on the sensors' fastest pole)")  # fmt: skip
    rates = Rates(*(int(ra.number(k, integer=True, positive=True)) for k in ("plant_hz", "mpc_hz", "dmdc_hz")))
    ra.done()
    for key in ("mpc_hz", "dmdc_hz"):
        rate = getattr(rates, key)
        if rate > rates.plant_hz or rates.plant_hz % rate:
            ra.fail(
                key, rate,
                f"the period must be a whole multiple of the plant period (plant_hz = {rates.plant_hz}); "
                f"valid rates divide {rates.plant_hz}, e.g. {_divisors_hint(rates.plant_hz)}",
            )

    cr = section("cores")
    cores = Cores(*(int(cr.number(k, integer=True, min_value=0)) for k in ("plant", "mpc", "dmdc")))
    cr.done()

    mp = section("mpc")
    mpc = MpcConfig(
        mp.number("ts_s", positive=True),
        int(mp.number("prediction_horizon", integer=True, positive=True, max_value=MAX_PREDICTION_HORIZON,
                      why="100 s ahead at 0.1 s; the prediction matrices grow with it")),
        int(mp.number("control_horizon", integer=True, positive=True, max_value=MAX_CONTROL_HORIZON,
                      why="the QP grows with 2M variables; beyond it no step fits the MPC's period")),
        mp.vector("output_weights", 4, non_negative=True),
        mp.vector("rate_weights", 2, positive=True),
        mp.vector("input_limits_deg", 2, positive=True),
        mp.vector("rate_limits_dps", 2, positive=True),
        mp.number("integral_gain_p", min_value=0.0),
        mp.number("integral_gain_beta", min_value=0.0),
        mp.choice("state_estimator", STATE_ESTIMATORS),
    )
    mp.done()
    if mpc.prediction_horizon < mpc.control_horizon:
        mp.fail(
            "prediction_horizon", mpc.prediction_horizon,
            f"must be >= control_horizon ({mpc.control_horizon}): moves are held after M, inside P",
        )
    for i, surface in enumerate(SURFACES):
        if mpc.input_limits_deg[i] > SURFACE_LIMITS_DEG[surface] + 1e-9:
            mp.fail("input_limits_deg", list(mpc.input_limits_deg),
                    f"the {surface} limit must be <= the actuator's position limit {SURFACE_LIMITS_DEG[surface]:g} deg: "
                    "the plant refuses a command beyond it")  # fmt: skip
    if not any(w > 0 for w in mpc.output_weights):
        mp.fail("output_weights", list(mpc.output_weights), "at least one weight must be > 0")
    dmdc_period_s = 1.0 / rates.dmdc_hz
    if not math.isclose(mpc.ts_s, dmdc_period_s, rel_tol=1e-9):
        mp.fail(
            "ts_s", mpc.ts_s,
            f"must equal the DMDc sample period 1/dmdc_hz = {dmdc_period_s} s: the MPC predicts "
            "with the discovered model's own timebase",
        )

    dm = section("dmdc")
    terms = dm.raw("nuisance_terms")
    if not (isinstance(terms, list) and all(t in NUISANCE_TERMS for t in terms) and len(set(terms)) == len(terms)):
        names = ", ".join(f'"{t}"' for t in NUISANCE_TERMS)
        dm.fail("nuisance_terms", terms, f"must be a list of distinct names from {names} ([] for none)")
    adaptive = dm.raw("adaptive")
    if not isinstance(adaptive, bool):
        dm.fail("adaptive", adaptive, "must be true or false")
    forgetting = dm.number("forgetting", positive=True)
    if forgetting > 1:
        dm.fail("forgetting", forgetting, "must be in (0, 1]: the weight an old snapshot keeps per new one (1: no forgetting)")
    update_every_s = dm.number("update_every_s", positive=True)
    if abs(update_every_s * rates.dmdc_hz - round(update_every_s * rates.dmdc_hz)) > 1e-9:
        dm.fail("update_every_s", update_every_s, f"must be a whole number of DMDc periods (1/dmdc_hz = {1 / rates.dmdc_hz} s)")
    dmdc = DmdcConfig(
        int(dm.number("rank", integer=True, min_value=0)),
        dm.choice("input_sampling", INPUT_SAMPLINGS),
        dm.choice("sensor_alignment", SENSOR_ALIGNMENTS),
        tuple(terms),
        dm.choice("regression", REGRESSIONS),
        adaptive,
        float(forgetting),
        float(update_every_s),
    )
    dm.done()
    width = IntervalSampler(dmdc.input_sampling, dmdc.nuisance_terms, max(1, rates.plant_hz // rates.dmdc_hz)).width
    if dmdc.rank > width:
        dm.fail("rank", dmdc.rank, f"must be 0..{width}: Omega has {width} rows with these options (4 states, 2 "
                f"inputs and {width - 6} extra regressors)")  # fmt: skip

    cl = section("claw")
    claw = ClawConfig(*(cl.number(k) for k in ("k_p", "k_p_int", "k_r", "k_beta", "k_beta_int", "k_ari")))
    cl.done()

    root.done()
    return Scenario(
        name, phases, tuple(sweeps), tuple(pulses), controller, beta_com_deg, tuple(rolls),
        NoiseConfig(case, seed, sigma), rates, cores, mpc, dmdc, claw, supervision, source,
    )  # fmt: skip


def _within(reader: _Reader, start: float, duration: float, lo: float, hi: float, phase: str):
    if start < lo - 1e-12 or start + duration > hi + 1e-12:
        reader.fail(
            "start_s", start,
            f"the signal [{start}, {start + duration}] s must lie inside the {phase} phase [{lo}, {hi}] s",
        )


def _amplitude(reader: _Reader, surface: str, amplitude_deg: float) -> None:
    limit = SURFACE_LIMITS_DEG[surface]
    if abs(amplitude_deg) > limit:
        reader.fail("amplitude_deg", amplitude_deg, f"must lie within the {surface} actuator's position limit "
                    f"+-{limit:g} deg (the surface saturates there)")  # fmt: skip


def _roll_rates(reader: _Reader, rolls: list) -> None:
    """The commanded roll rate, overlapping rolls summed, must be one the aircraft can hold."""
    from plant_node.references import References

    table = References(rolls, 0.0, 0.0).table()[3]
    worst = max((abs(math.degrees(v)) for v in table), default=0.0)
    if worst > MAX_P_COM_DPS + 1e-9:
        reader.fail("roll", f"p_com {worst:g} deg/s", f"the roll-rate command (overlapping rolls add up) must lie "
                    f"within +-{MAX_P_COM_DPS:g} deg/s, the steady roll rate full aileron holds")  # fmt: skip


def _divisors_hint(n: int) -> str:
    divisors = [d for d in range(n, 0, -1) if n % d == 0]
    return ", ".join(map(str, divisors[:12])) + (", ..." if len(divisors) > 12 else "")
