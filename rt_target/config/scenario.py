"""Scenario files: what a run does, in TOML, validated completely before anything runs.

A user's file is laid over the default scenario shipped in the package, so it need only
name what it changes. A scenario holds the flight (rt_target.core.flight: its phases, the
excitation, the control phase's commands and supervision, the noise case), the task graph
(rt_target.config.graph: the [tasks.*] tables) and each task's own table, which the task's
class parses (`parse_config`). Every key is checked for type and range, unknown keys are
refused, and the first problem raises `ScenarioError` with one message naming the key, the
bad value and what is allowed.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

from rt_target.config.graph import TaskGraph, parse_graph
from rt_target.config.hosts import Hosts, check_placement, parse_hosts
from rt_target.core.config_reader import ScenarioError, TableReader
from rt_target.core.flight import (NOISE_CASES, AircraftChange, REVERSION_MODES, SURFACES, NoiseConfig, Phases, Pulse, RollCommand,
                                   SupervisionConfig, Sweep)

__all__ = ["Scenario", "ScenarioError", "load_scenario", "NOISE_CASES"]

PHASES = ("training", "validation", "control")
FLIGHT_TABLES = ("name", "phases", "training", "validation", "control", "noise", "tasks", "change")
# Keys a scenario may set that the default leaves out (commented there).
OPTIONAL_KEYS = {("noise", "sigma")}
# Every key of a [tasks.<name>] entry (rt_target.config.graph): any layer may set any of them.
TASK_KEYS = {"factory", "enabled", "rate_hz", "core", "priority", "policy", "offset_us", "spin_us", "rehearse_us",
             "inputs", "config", "keep", "host"}  # fmt: skip
# The keys of an entry that belong to its class: a layer naming another factory starts them afresh.
TASK_CLASS_KEYS = {"inputs", "config"}
# Tables of an older layout, and where their values are now.
MOVED = {"rates": "the rates are [tasks.<name>] rate_hz now", "cores": "the CPUs are [tasks.<name>] core now"}
# The real-time loop's own work (wake-up, spin, timing) takes tens of microseconds a tick
# on these machines: above 10 kHz no tick fits its period.
MAX_TICK_HZ = 10_000
MAX_BETA_COM_DEG = 10.0  # beyond it the cubic terms of the aerodynamics dominate, near the departure limit


@dataclass(frozen=True)
class Scenario:
    name: str
    phases: Phases
    sweeps: tuple[Sweep, ...]
    pulses: tuple[Pulse, ...]
    beta_com_deg: float
    rolls: tuple[RollCommand, ...]
    noise: NoiseConfig
    supervision: SupervisionConfig
    graph: TaskGraph
    configs: dict = field(default_factory=dict, compare=False)  # task name -> its parsed config table
    source: str = field(default="<default>", compare=False)
    hosts: Hosts | None = None  # where the tasks run; None: all on this host
    change: AircraftChange | None = None  # the aircraft changing in flight ([change]); None: it never does

    # Tick arithmetic: every period is a whole number of the clock task's ticks (checked on load).
    @property
    def tick_hz(self) -> int:
        return self.graph.tick_hz

    @property
    def tick_s(self) -> float:
        return 1.0 / self.graph.tick_hz

    def period_ticks(self, task: str) -> int:
        return self.graph[task].period_ticks

    @property
    def surface_limits_deg(self) -> dict:
        """The clock task's surface position limits, deg ({"da": 25.0, "dr": 30.0}, the
        plant's): it drops a command beyond them as it drops a NaN. {} where it states none."""
        return dict(getattr(self.graph.task_class(self.graph.clock.name), "surface_limits_deg", {}))

    def config_of(self, task: str):
        """The parsed config table of a task (None for a task without one)."""
        return self.configs.get(task)

    @property
    def controller(self) -> str:
        """The task whose commands fly the control phase, or "classic": the plant's own law."""
        return self.graph.controller()

    def tick_of(self, t_s: float) -> int:
        return round(t_s * self.tick_hz)

    @property
    def total_ticks(self) -> int:
        return self.tick_of(self.phases.end_s)

    @property
    def training_end_tick(self) -> int:
        return self.tick_of(self.phases.training_end_s)

    @property
    def change_tick(self) -> int | None:
        """The first tick flown by the changed aircraft, or None."""
        return None if self.change is None else self.tick_of(self.change.at_s)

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
        if noise_case is not None and noise_case not in NOISE_CASES:
            raise ScenarioError(f"noise case {noise_case!r}: must be one of {', '.join(NOISE_CASES)}")
        noise = NoiseConfig(noise_case or self.noise.case, self.noise.seed if seed is None else seed, self.noise.sigma)
        graph = self.graph if controller is None else self.graph.with_controller(controller)
        return _checked(replace(self, noise=noise, graph=graph, configs=dict(self.configs)))

    def with_overrides(self, **changes) -> "Scenario":
        """A copy with top-level fields replaced, e.g. phases=..., noise=...."""
        return replace(self, configs=dict(self.configs), **changes)

    def with_config(self, task: str, config) -> "Scenario":
        """A copy with one task's parsed config replaced (the study's methods, the bench's horizons)."""
        return replace(self, configs={**self.configs, task: config})


# ---------------------------------------------------------------- loading


def default_scenario_text() -> str:
    return resources.files("rt_target.config").joinpath("scenarios/default.toml").read_text()


def builtin_scenarios() -> list[str]:
    return sorted(
        p.name[: -len(".toml")] for p in resources.files("rt_target.config").joinpath("scenarios").iterdir()
        if p.name.endswith(".toml") and p.name != "default.toml"
    )  # fmt: skip


def layers_of(path) -> list:
    """A scenario path as its list of layers: none, one, or the list given."""
    return [] if path is None else list(path) if isinstance(path, (list, tuple)) else [path]


def load_scenario(path=None) -> Scenario:
    """The default scenario, with a file (or a built-in scenario's name) laid over it; a
    list of them is laid on in order, each over the result of the ones before. A file
    factory in a layer's [tasks.*] is found relative to that layer's file."""
    data = tomllib.loads(default_scenario_text())
    layers = layers_of(path)
    written = set()  # the top-level tables some layer wrote (the rest are the default's alone)
    for layer in layers:
        source, text = scenario_layer_text(layer)
        try:
            user = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
        if Path(str(layer)).is_file():
            _anchor_factories(user, Path(str(layer)).resolve().parent)
        data = _overlay(data, user, source)
        written |= set(user)
    return parse_scenario(data, source=" + ".join(map(str, layers)) or "<default>", written=written)


def _relative_file(entry) -> str | None:
    """The relative file path a task entry's factory names ("my_task.py:MyTask" -> "my_task.py"), else None."""
    module = str(entry.get("factory", "")).rpartition(":")[0] if isinstance(entry, dict) else ""
    return module if module.endswith(".py") and not Path(module).is_absolute() else None


def file_factories(data: dict) -> list[str]:
    """The relative file paths of a scenario layer's file factories."""
    return [m for m in map(_relative_file, (data.get("tasks") or {}).values()) if m]


def _anchor_factories(data: dict, layer_dir: Path) -> None:
    """A layer's file factories found relative to that layer's file, whichever layer it is."""
    for entry in (data.get("tasks") or {}).values():
        module = _relative_file(entry)
        if module:
            entry["factory"] = f"{layer_dir / module}:{entry['factory'].rpartition(':')[2]}"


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
    """User tables replace keys of the layers below; arrays of tables replace the whole list.
    A new task ([tasks.<new>]) and a new top-level table (a new task's own) may be added;
    whether anything claims the latter is checked when the scenario is parsed. A task's
    entry takes any of its keys in any layer, and its inputs any input name (its class's,
    checked with the graph); a layer that names another factory for it keeps its schedule
    and starts its class's keys (inputs, config) afresh."""
    merged = dict(base)
    task_entry = where.startswith("tasks.") and where.count(".") == 1
    for key, value in user.items():
        name = f"{where}.{key}" if where else key
        optional = (where, key) in OPTIONAL_KEYS or (task_entry and key in TASK_KEYS)
        if key not in base and (where in ("", "tasks") or optional or where.endswith(".inputs")):
            merged[key] = value
            continue
        if key not in base:
            extra = TASK_KEYS if task_entry else {k for w, k in OPTIONAL_KEYS if w == where}
            allowed = ", ".join(sorted(set(base) | extra)) or "(none)"
            raise ScenarioError(f"{source}: unknown key '{name}'; allowed here: {allowed}")
        if where == "tasks" and isinstance(value, dict) and isinstance(base[key], dict) \
                and value.get("factory", base[key].get("factory")) != base[key].get("factory"):
            base_entry = {k: v for k, v in base[key].items() if k not in TASK_CLASS_KEYS}
            merged[key] = _overlay(base_entry, value, source, name)
        elif isinstance(value, dict) and isinstance(base[key], dict):
            merged[key] = _overlay(base[key], value, source, name)
        else:
            merged[key] = value
    return merged


TASK_DEFAULTS = {"enabled": True, "core": 0, "priority": 50, "policy": "skip", "offset_us": 1000, "spin_us": 0,
                 "rehearse_us": 0, "inputs": {}}  # fmt: skip


def parse_scenario(data: dict, source: str = "<scenario>", base_dir: str = ".", written: set | None = None) -> Scenario:
    """`written`: the top-level tables a user's layer wrote (None: all of them). A table of
    the default's alone that no task reads is left alone (the default's [mpc] when a task
    of one's own takes the MPC's name); one a layer wrote must be read."""
    root = TableReader(data, "", source)

    def section(name: str) -> TableReader:
        return TableReader(root.raw(name), name, source)

    name = root.text("name")
    tasks = section("tasks")
    for task_name in tasks.keys():  # a new task's entry need only say what differs from these
        entry = tasks.table[task_name]
        if isinstance(entry, dict):
            tasks.table[task_name] = {**TASK_DEFAULTS, **entry}
    graph = parse_graph(tasks, base_dir)
    clock = graph.clock
    if clock.rate_hz > MAX_TICK_HZ:
        tasks.sub(clock.name).fail("rate_hz", clock.rate_hz, f"must be an integer <= {MAX_TICK_HZ}: a real-time tick "
                                   "does not fit a shorter period on these machines")  # fmt: skip
    clock_cls = graph.task_class(clock.name)
    min_hz = getattr(clock_cls, "min_rate_hz", 1)
    if clock.rate_hz < min_hz:
        tasks.sub(clock.name).fail("rate_hz", clock.rate_hz, f"must be an integer >= {min_hz}: "
                                   f"{getattr(clock_cls, 'min_rate_why', 'the clock task cannot step slower')}")  # fmt: skip
    stops = getattr(clock_cls, "surface_limits_deg", {})

    ph = section("phases")
    phases = Phases(ph.number("training_end_s", positive=True), ph.number("validation_end_s", positive=True),
                    ph.number("end_s", positive=True))  # fmt: skip
    ph.done()
    if not phases.training_end_s <= phases.validation_end_s <= phases.end_s:
        raise ScenarioError(
            f"{source}: phases must satisfy 0 < training_end_s <= validation_end_s <= end_s, got "
            f"{phases.training_end_s}, {phases.validation_end_s}, {phases.end_s}"
        )

    tr = section("training")
    sweeps = []
    for s in tr.tables("sweep"):
        sweep = Sweep(s.choice("surface", SURFACES), s.number("start_s", min_value=0.0),
                      s.number("duration_s", positive=True), s.number("f0_hz", positive=True),
                      s.number("f1_hz", positive=True), s.number("amplitude_deg"))  # fmt: skip
        _amplitude(s, sweep.surface, sweep.amplitude_deg, stops)
        s.done()
        _within(s, sweep.start_s, sweep.duration_s, 0.0, phases.training_end_s, "training")
        sweeps.append(sweep)
    tr.done()

    va = section("validation")
    pulses = []
    for p in va.tables("pulse"):
        pulse = Pulse(p.choice("surface", SURFACES), p.number("start_s", min_value=0.0),
                      p.number("duration_s", positive=True), p.number("amplitude_deg"))  # fmt: skip
        _amplitude(p, pulse.surface, pulse.amplitude_deg, stops)
        p.done()
        _within(p, pulse.start_s, pulse.duration_s, phases.training_end_s, phases.validation_end_s, "validation")
        pulses.append(pulse)
    va.done()

    co = section("control")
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
    _roll_rates(co, rolls, getattr(clock_cls, "max_roll_rate_dps", None))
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

    change = _change(section("change"), phases) if "change" in data else None

    hosts = parse_hosts(section("hosts") if "hosts" in data else None)
    root.used.add("hosts")
    check_placement(hosts, graph, source)
    scenario = Scenario(name, phases, tuple(sweeps), tuple(pulses), beta_com_deg, tuple(rolls),
                        NoiseConfig(case, seed, sigma), supervision, graph, {}, source, hosts, change)  # fmt: skip
    scenario = _checked(_configured(scenario, data))
    claimed = {e.config or getattr(graph.task_class(e.name), "config_table", None) for e in graph.entries}
    default_alone = set() if written is None else set(data) - written
    root.used |= {key for key in data if key in claimed or key in FLIGHT_TABLES or key in default_alone}
    for key in sorted(set(data) - root.used):
        if key in MOVED:
            raise ScenarioError(f"{source}: unknown key '{key}': {MOVED[key]}")
    root.done()
    return scenario


# The airspeeds [change] takes: the aerodynamic data are the thesis's at 150 m/s and alpha 20
# deg; far from it they describe no aircraft, and below ~60 m/s the roll mode turns slow.
CHANGE_AIRSPEED_M_S = (60.0, 300.0)


def _change(ch: TableReader, phases: Phases) -> AircraftChange:
    at_s = ch.number("at_s", positive=True)
    if at_s >= phases.end_s:
        ch.fail("at_s", at_s, f"must lie before the flight's end_s = {phases.end_s:g}")
    lo, hi = CHANGE_AIRSPEED_M_S
    airspeed = (ch.number("airspeed_m_s", min_value=lo, max_value=hi, why="the aerodynamic data hold near 150 m/s")
                if "airspeed_m_s" in ch.table else None)  # fmt: skip
    effectiveness = ch.number("aileron_effectiveness", positive=True, max_value=1.0,
                              why="the fraction of the aileron's effectiveness left") if "aileron_effectiveness" in ch.table else 1.0  # fmt: skip
    ch.used |= {"airspeed_m_s", "aileron_effectiveness"}
    ch.done()
    if airspeed is None and effectiveness == 1.0:
        raise ScenarioError(f"{ch.source}: change: says no change; give airspeed_m_s ({lo:g}..{hi:g}) "
                            "and/or aileron_effectiveness (0..1)")  # fmt: skip
    return AircraftChange(at_s, airspeed, effectiveness)


def _configured(scenario: Scenario, tables: dict) -> Scenario:
    """Each task's own table, every task of the graph's (enabled or not, `--controller` may
    enable one) that has a period at this clock, parsed by its class."""
    configs = {}
    graph = scenario.graph
    for entry in graph.entries:
        cls = graph.task_class(entry.name)
        table = entry.config or getattr(cls, "config_table", None)
        parse = getattr(cls, "parse_config", None)
        if table and parse is not None and entry.period_ticks:
            if table not in tables:
                raise ScenarioError(f"{scenario.source}: '{table}' is missing: tasks.{entry.name} ({entry.factory}) "
                                    "is configured by it")  # fmt: skip
            configs[entry.name] = parse(TableReader(tables[table], table, scenario.source), entry, graph)
    return replace(scenario, configs=configs)


def _checked(scenario: Scenario) -> Scenario:
    """Every cross-check an active task's class makes (its config against the rest of the graph)."""
    graph = scenario.graph
    try:
        graph.check()
    except ScenarioError as exc:
        raise ScenarioError(f"{scenario.source}: {exc}") from None
    for entry in graph.active():
        check = getattr(graph.task_class(entry.name), "check_scenario", None)
        if check is not None:
            problems = check(scenario, entry)
            if problems:
                raise ScenarioError(problems[0])
    return scenario


def _within(reader: TableReader, start: float, duration: float, lo: float, hi: float, phase: str):
    if start < lo - 1e-12 or start + duration > hi + 1e-12:
        reader.fail(
            "start_s", start,
            f"the signal [{start}, {start + duration}] s must lie inside the {phase} phase [{lo}, {hi}] s",
        )


def _amplitude(reader: TableReader, surface: str, amplitude_deg: float, stops: dict) -> None:
    limit = stops.get(surface)
    if limit is not None and abs(amplitude_deg) > limit:
        reader.fail("amplitude_deg", amplitude_deg, f"must lie within the {surface} actuator's position limit "
                    f"+-{limit:g} deg (the surface saturates there)")  # fmt: skip


def _roll_rates(reader: TableReader, rolls: list, limit_dps: float | None) -> None:
    """The commanded roll rate, overlapping rolls summed, must be one the aircraft can hold."""
    if limit_dps is None:
        return
    edges = sorted({r.start_s for r in rolls} | {r.start_s + r.duration_s for r in rolls})
    worst = max((abs(sum(r.p_com_dps for r in rolls if r.start_s <= t < r.start_s + r.duration_s)) for t in edges),
                default=0.0)  # fmt: skip
    if worst > limit_dps + 1e-9:
        reader.fail("roll", f"p_com {worst:g} deg/s", f"the roll-rate command (overlapping rolls add up) must lie "
                    f"within +-{limit_dps:g} deg/s, the steady roll rate full aileron holds")  # fmt: skip


