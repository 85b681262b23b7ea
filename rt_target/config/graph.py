"""The task graph: which tasks run, how fast, where, and where each input comes from.

Declared once, as data: the scenario's [tasks.<name>] tables (the default's hold the
thesis's graph: the plant at 1 kHz on its own CPU, the DMDc at 10 Hz and the MPC at 100 Hz
sharing the other, the MPC's commands flying the plant). A task's entry:

    [tasks.mpc]
    factory = "mpc_node.task:MpcTask"   # or a file, relative to the scenario: "my_task.py:MyTask"
    enabled = true
    rate_hz = 100                       # must divide the clock task's rate
    core = 0                            # the CPU it is pinned to
    priority = 70                       # SCHED_FIFO, rate-monotonic: the faster, the higher
    policy = "skip"                     # overrun policy: "skip" or "catch_up" (rt_target.runtime.loop)
    offset_us = 1000                    # its releases this far past the clock task's
    spin_us = 0                         # spin this long before each release instead of sleeping
    rehearse_us = 0                     # this long before each release, run the last step again,
                                        # its result dropped: the step then finds its caches warm
    host = "b"                          # optional: the host it runs on (rt_target.config.hosts)
    inputs = { sample = "plant", model = "dmdc" }   # input name -> the task it comes from
    config = "mpc"                      # the scenario table its class parses (default: the class's own)

The clock task is the one with the highest rate; its period is the tick, every other
enabled task's rate divides it. A task is active when the clock task is, or when an active task reads from it,
and it is enabled: replacing the plant's command source (`with_controller`) replaces which
tasks fly. Everything that runs, records, shows or reports a run reads the graph; no part
of the runtime names a task.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

from rt_target.core.config_reader import ScenarioError, TableReader
from rt_target.core.task import SIGNALS, Input

POLICIES = ("catch_up", "skip")
NONE = ""  # an input left unconnected (the clock task's commands: its own classical law flies)


@dataclass(frozen=True)
class TaskEntry:
    name: str
    factory: str
    enabled: bool
    rate_hz: int
    core: int
    priority: int
    policy: str
    offset_us: int
    spin_us: int
    inputs: dict  # input name -> source task name, or NONE
    config: str | None  # the scenario table the class parses, None for none
    keep: bool = False  # active even when no active task reads from it (an observer)
    rehearse_us: int = 0  # the runtime's rehearsal lead (rt_target.runtime.task_node); 0: none
    host: str = ""  # the [hosts] entry it runs on; "" for the launcher's (rt_target.config.hosts)
    period_ticks: int = 0  # set by the graph: the clock's rate over rate_hz


@dataclass(frozen=True)
class TaskGraph:
    entries: tuple[TaskEntry, ...]
    base_dir: str = field(default=".", compare=False)  # where a file factory's relative path starts

    # ------------------------------------------------------------ lookup
    def __getitem__(self, name: str) -> TaskEntry:
        for entry in self.entries:
            if entry.name == name:
                return entry
        raise KeyError(f"no task {name!r} in the graph ({', '.join(self.names)})")

    def __contains__(self, name: str) -> bool:
        return any(entry.name == name for entry in self.entries)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(entry.name for entry in self.entries)

    @property
    def clock(self) -> TaskEntry:
        """The task whose period is the tick (the plant): the first enabled one of the highest rate."""
        top = max(e.rate_hz for e in self.entries if e.enabled)
        return next(e for e in self.entries if e.enabled and e.rate_hz == top)

    @property
    def tick_hz(self) -> int:
        return self.clock.rate_hz

    # ------------------------------------------------------------ what runs
    def active(self) -> tuple[TaskEntry, ...]:
        """The clock task and every enabled task an active task reads from (or kept), in order."""
        clock = self.clock.name
        wanted = {clock} | {e.name for e in self.entries if e.enabled and e.keep}
        frontier = list(wanted)
        while frontier:
            entry = self[frontier.pop()]
            for source in entry.inputs.values():
                if source and source not in wanted and source in self and self[source].enabled:
                    wanted.add(source)
                    frontier.append(source)
        return tuple(e for e in self.entries if e.name in wanted)

    def left_out(self) -> list[str]:
        """A line naming the enabled tasks that do not run because no running task reads
        them (none when every enabled task runs)."""
        active = set(self.active_names)
        unread = []
        for e in self.entries:
            if e.enabled and e.name not in active:
                writes = sorted(set(self.task_class(e.name).outputs.values()))
                unread.append(f"tasks.{e.name} ({'its ' + ' or '.join(writes) if writes else 'it writes nothing'})")
        if not unread:
            return []
        return [f"not run, as no running task reads them: {', '.join(unread)}; keep = true in a task's entry runs it "
                "all the same"]  # fmt: skip

    @property
    def active_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.active())

    def others(self) -> tuple[TaskEntry, ...]:
        """The active tasks but the clock, in graph order."""
        clock = self.clock.name
        return tuple(e for e in self.active() if e.name != clock)

    def task_class(self, name: str):
        return load_factory(self[name].factory, self.base_dir, f"tasks.{name}.factory")

    def command_inputs(self) -> list[str]:
        """The clock task's inputs of signal "command" (those a controller feeds)."""
        cls = self.task_class(self.clock.name)
        return [name for name, spec in cls.inputs.items() if spec.signal == "command"]

    def controller(self) -> str:
        """The task whose commands fly the clock task, or "classic": its own law."""
        sources = [self.clock.inputs.get(name, NONE) for name in self.command_inputs()]
        return next((s for s in sources if s), "classic")

    def with_controller(self, controller: str) -> "TaskGraph":
        """The graph with `controller`'s commands flying the clock task ("classic": none, the
        clock task's own law); a disabled controller is enabled."""
        if controller != "classic" and controller not in self:
            writers = [e.name for e in self.entries if "command" in self.task_class(e.name).outputs.values()]
            raise ScenarioError(f"controller {controller!r}: must be classic or a task writing commands "
                                f"({', '.join(writers) or 'none in the graph'})")  # fmt: skip
        clock = self.clock
        if controller != "classic" and not self[controller].enabled:
            self._check_rate(self[controller])  # before enabling it, which could make it the clock
        inputs = dict(clock.inputs)
        for name in self.command_inputs():
            inputs[name] = NONE if controller == "classic" else controller
        entries = []
        for e in self.entries:
            if e.name == clock.name:
                e = replace(e, inputs=inputs)
            elif e.name == controller and not e.enabled:
                e = replace(e, enabled=True)
            entries.append(e)
        graph = replace(self, entries=tuple(entries))
        graph.check()
        return graph

    # ------------------------------------------------------------ checks
    def check_rates(self) -> None:
        """Every enabled task's period is a whole number of the clock task's ticks."""
        for e in self.entries:
            if e.enabled:
                self._check_rate(e)

    def _check_rate(self, entry: TaskEntry) -> None:
        clock = self.clock
        if clock.rate_hz % entry.rate_hz:
            raise ScenarioError(f"tasks.{entry.name}.rate_hz = {entry.rate_hz}: the period must be a whole multiple of "
                                f"the clock task's ({clock.name}, {clock.rate_hz} Hz); valid rates divide "
                                f"{clock.rate_hz}, e.g. {_divisors_hint(clock.rate_hz)}")  # fmt: skip

    def check(self) -> None:
        """Every enabled task's rate suits the clock's, and every active task's inputs come
        from an active task that writes their signal."""
        self.check_rates()
        active = {e.name: e for e in self.active()}
        for entry in active.values():
            cls = self.task_class(entry.name)
            for name in entry.inputs:
                if name not in cls.inputs:
                    raise ScenarioError(f"tasks.{entry.name}.inputs: {name!r} is not an input of {entry.factory} "
                                        f"(its inputs: {', '.join(cls.inputs) or 'none'})")  # fmt: skip
            for name, spec in cls.inputs.items():
                source = entry.inputs.get(name, NONE)
                if not source:
                    if not spec.optional:
                        raise ScenarioError(f"tasks.{entry.name}.inputs.{name} is not connected: it needs a task "
                                            f"writing {spec.signal}")  # fmt: skip
                    continue
                if source not in active:
                    raise ScenarioError(f"tasks.{entry.name}.inputs.{name} = {source!r}: no such enabled task "
                                        f"(tasks: {', '.join(active)})")  # fmt: skip
                if spec.signal not in self.task_class(source).outputs.values():
                    raise ScenarioError(f"tasks.{entry.name}.inputs.{name} = {source!r}: {source} writes no "
                                        f"{spec.signal}")  # fmt: skip
                if spec.how == "trigger" and source != self.clock.name:
                    raise ScenarioError(f"tasks.{entry.name}.inputs.{name}: a task steps on the clock task's "
                                        f"samples or frames ({self.clock.name}), not on {source}'s")  # fmt: skip


def load_factory(spec: str, base_dir: str = ".", key: str = "factory"):
    """The class a factory names: "package.module:Class", or "FILE.py:Class" (FILE a path
    relative to the scenario file that names it)."""
    module_name, _, class_name = spec.rpartition(":")
    if not module_name or not class_name:
        raise ScenarioError(f"{key} = {spec!r}: must be 'package.module:Class' or 'path/file.py:Class'")
    try:
        if module_name.endswith(".py"):
            path = Path(module_name)
            if not path.is_absolute():
                path = Path(base_dir) / path
            path = path.resolve()
            name = f"rt_target_task_{abs(hash(str(path)))}"
            module = sys.modules.get(name)  # loaded once: a recording's copy may be gone since
            if module is None and not path.is_file():
                raise ScenarioError(f"{key} = {spec!r}: no file {path}")
            if module is None:
                _importable_folder(path.parent)
                loader_spec = importlib.util.spec_from_file_location(name, path)
                module = importlib.util.module_from_spec(loader_spec)
                sys.modules[name] = module
                try:
                    loader_spec.loader.exec_module(module)
                except BaseException:
                    del sys.modules[name]  # a fixed file is imported afresh next time
                    raise
        else:
            module = importlib.import_module(module_name)
    except ScenarioError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever a user's module does on import, one line says it
        raise ScenarioError(f"{key} = {spec!r}: cannot import it ({type(exc).__name__}: {exc})") from None
    cls = getattr(module, class_name, None)
    if cls is None:
        raise ScenarioError(f"{key} = {spec!r}: {module_name} has no {class_name}")
    for attribute in ("inputs", "outputs", "initial_state", "step", "report"):
        if not hasattr(cls, attribute):
            raise ScenarioError(f"{key} = {spec!r}: {class_name} is not a task (it has no {attribute}; "
                                "see rt_target.core.task)")  # fmt: skip
    for output, signal in dict(cls.outputs).items():
        if signal not in SIGNALS:
            raise ScenarioError(f"{key} = {spec!r}: {class_name}.outputs[{output!r}] = {signal!r}: an output's "
                                f"signal must be one of {', '.join(SIGNALS)}")  # fmt: skip
    return cls


_FOLDERS_ADDED: set[Path] = set()  # folders of file factories put on sys.path here


def _importable_folder(folder: Path) -> None:
    """A file factory's folder on sys.path (first, as Python puts a script's own), so that
    its module imports the modules beside it as a script would."""
    if folder in _FOLDERS_ADDED or str(folder) in sys.path:
        return
    _FOLDERS_ADDED.add(folder)
    sys.path.insert(0, str(folder))


def sibling_modules(file: Path) -> list[Path]:
    """The modules (and packages) a file factory's module imported from its own folder, as
    paths relative to it: what must go with it where it is to be imported again (a
    recording, another host); none for a folder that was importable anyway (a checkout's
    own packages are not carried)."""
    folder = Path(file).resolve().parent
    if folder not in _FOLDERS_ADDED:
        return []
    found = []
    for module in list(sys.modules.values()):
        origin = getattr(getattr(module, "__spec__", None), "origin", None)
        if not origin or not origin.endswith(".py") or module.__name__.startswith("rt_target_task_"):
            continue
        path = Path(origin).resolve()
        if path != Path(file).resolve() and path.is_relative_to(folder):
            found.append(path.relative_to(folder))
    return sorted(found)


def parse_graph(tables: TableReader, base_dir: str) -> TaskGraph:
    """The [tasks] table: one entry per task, validated, periods set from the clock's rate."""
    entries = []
    for name in tables.keys():
        t = tables.sub(name)
        if not name.replace("_", "").isalnum():
            t.fail("name", name, "a task's name is letters, digits and _")
        factory = t.text("factory")
        inputs = t.raw("inputs") if "inputs" in t.table else {}
        t.used.add("inputs")
        if not isinstance(inputs, dict) or not all(isinstance(v, str) for v in inputs.values()):
            t.fail("inputs", inputs, "must be a table of input name = \"source task\" (\"\" for none)")
        config = t.table.get("config", None)
        t.used.add("config")
        if config is not None and not (isinstance(config, str) and config):
            t.fail("config", config, "must be the name of a scenario table")
        policy = t.choice("policy", POLICIES)
        rate_hz = t.table.get("rate_hz")
        rehearse_max = 1_000_000 // rate_hz - 1 if isinstance(rate_hz, int) and rate_hz > 0 else None
        entries.append(TaskEntry(
            name=name, factory=factory, enabled=t.boolean("enabled"),
            rate_hz=int(t.number("rate_hz", integer=True, positive=True)),
            core=int(t.number("core", integer=True, min_value=0)),
            priority=int(t.number("priority", integer=True, min_value=1, max_value=98,
                                  why="SCHED_FIFO priorities run 1..99 and 99 is the kernel's")),
            policy=policy, offset_us=int(t.number("offset_us", integer=True, min_value=0)),
            spin_us=int(t.number("spin_us", integer=True, min_value=0)),
            inputs=dict(inputs), config=config,
            keep=t.boolean("keep") if "keep" in t.table else False,
            rehearse_us=int(t.number("rehearse_us", integer=True, min_value=0, max_value=rehearse_max,
                                     why="the rehearsal must start after the step before was released")),
            host=t.text("host") if "host" in t.table else "",
        ))  # fmt: skip
        t.used |= {"keep", "host"}
        t.done()
    if not any(e.enabled for e in entries):
        raise ScenarioError(f"{tables.source}: tasks: no task is enabled")
    graph = TaskGraph(tuple(entries), base_dir)
    clock = graph.clock
    # A disabled task's rate need not suit this clock (the default's 1000 Hz classical law
    # beside a 500 Hz plant): it has no period (0) until it is enabled, and then `check` fails.
    graph = TaskGraph(tuple(replace(e, period_ticks=0 if clock.rate_hz % e.rate_hz else clock.rate_hz // e.rate_hz)
                            for e in entries), base_dir)  # fmt: skip
    try:
        graph.check_rates()
    except ScenarioError as exc:
        raise ScenarioError(f"{tables.source}: {exc}") from None
    return graph


def _divisors_hint(n: int) -> str:
    divisors = [d for d in range(n, 0, -1) if n % d == 0]
    return ", ".join(map(str, divisors[:12])) + (", ..." if len(divisors) > 12 else "")
