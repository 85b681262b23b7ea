"""A recording's messages turned back into the arrays the nodes had, for `tet` and `replay`.

`load` reads a run.mcap whole or truncated (rt_target.recording.reader) and turns every
way a file can fail to parse into one `RecordingError` with the reason. The rest rebuilds
per-task timing logs, the clock task's per-tick columns and the scenario from the messages.
Which tasks a recording has, and which is the clock task, it says itself (its run
configuration, else its topics).
"""

from __future__ import annotations

import io
import json
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Attachment, Metadata
from mcap.stream_reader import StreamReader

from rt_target.recording.reader import RecordedMessage, Recording, RecordingError, Bounded, data_end, read_recording


@dataclass
class Loaded:
    """One recording: file facts, messages by topic (in file order), metadata, attachments."""

    recording: Recording
    topics: dict[str, list[RecordedMessage]]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)

    @property
    def path(self) -> Path:
        return self.recording.path

    @property
    def truncated(self) -> bool:
        return self.recording.truncated

    def count(self, topic: str) -> int:
        return len(self.topics.get(topic, ()))

    @property
    def run(self) -> dict[str, str]:
        return self.metadata.get("run", {})

    def run_config(self) -> dict:
        try:
            return json.loads(self.run.get("run_config", "{}"))
        except json.JSONDecodeError:
            return {}

    @property
    def tasks(self) -> list[str]:
        """The run's tasks, the clock task first: from its run configuration, else its timing topics."""
        nodes = self.run_config().get("nodes", {})
        names = [n for n, settings in nodes.items() if settings.get("role") in ("clock", "task")]
        if not names:
            names = [t[1:-len("/timing")] for t in self.topics if t.endswith("/timing")]
        clock = self.clock
        return sorted(names, key=lambda n: n != clock)

    @property
    def clock(self) -> str | None:
        """The clock task: the node of role "clock", else the owner of the /<name>/tick topic."""
        nodes = self.run_config().get("nodes", {})
        for name, settings in nodes.items():
            if settings.get("role") == "clock":
                return name
        return next((t[1:-len("/tick")] for t in self.topics if t.endswith("/tick") and t.count("/") == 2), None)

    @property
    def clock_topic(self) -> str | None:
        return None if self.clock is None else f"/{self.clock}/tick"

    @property
    def tick_ns(self) -> int | None:
        value = int(self.run.get("tick_ns", 0) or 0)
        return value or None

    def events(self) -> list[dict]:
        return [m.data for m in self.topics.get("/events", ())]

    def gaps(self) -> list[dict]:
        """Record batches the recorder never received (it writes a `gap` event for each)."""
        return [e for e in self.events() if e.get("kind") == "gap"]

    def last_log_time_s(self) -> float | None:
        """Seconds of the run the file holds: up to the end of its last clock tick, or the
        span of its log times for a file without ticks."""
        ticks = self.topics.get(self.clock_topic) if self.clock_topic else None
        if ticks and self.tick_ns:
            return (ticks[-1].data["tick"] + 1) * self.tick_ns / 1e9
        times = [m.log_time_ns for msgs in self.topics.values() for m in (msgs[0], msgs[-1])]
        return (max(times) - min(times)) / 1e9 if times else None


# The ways a damaged file shows up inside the mcap library (bad lengths, bad CRCs,
# broken compression, records cut short).
_PARSE_ERRORS = (McapError, ValueError, EOFError, OSError, struct.error, KeyError, IndexError, UnicodeDecodeError)
try:  # the compression libraries' own errors, when they are installed
    import zstandard

    _PARSE_ERRORS += (zstandard.ZstdError,)
except ImportError:  # pragma: no cover
    pass


def load(path: str | Path) -> Loaded:
    """Read a recording; RecordingError (one line, naming the file) if it cannot be read."""
    path = Path(path)
    if path.is_dir():
        raise RecordingError(f"{path}: is a directory; give the run's run.mcap")
    try:
        recording, topics = read_recording(path)
    except RecordingError:
        raise
    except _PARSE_ERRORS as exc:
        raise RecordingError(f"{path}: damaged, not a readable MCAP recording ({type(exc).__name__}: {exc})") from None
    metadata, attachments = _file_head(path)
    metadata.update(recording.metadata)
    return Loaded(recording, topics, metadata, attachments)


def _file_head(path: Path) -> tuple[dict, dict]:
    """Metadata and attachments, which the recorder writes before the first chunk, so that
    even a truncated file has them (the summary of an intact file indexes the same records)."""
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    try:
        with open(path, "rb", buffering=0) as raw:
            f = io.BufferedReader(Bounded(raw, data_end(raw)))
            for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                if isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    attachments[record.name] = bytes(record.data)
                elif type(record).__name__ in ("Chunk", "Message", "Channel", "Schema"):
                    break
    except _PARSE_ERRORS:
        pass
    return metadata, attachments


# ---------------------------------------------------------------- timing
@dataclass
class TaskTiming:
    """A task's timing log as `rt_target.runtime.loop.TimingLog.arrays()` had it: one slot per step
    up to the last step that ran, `ran` False for the steps that did not (skipped)."""

    task: str
    period_ns: int
    release_ns: np.ndarray
    wake_ns: np.ndarray
    start_ns: np.ndarray
    end_ns: np.ndarray
    ran: np.ndarray
    ticks_per_step: int

    @property
    def steps(self) -> np.ndarray:
        return np.flatnonzero(self.ran)

    def stats(self) -> dict:
        from rt_target.runtime.loop import timing_stats

        return timing_stats(self.release_ns, self.wake_ns, self.start_ns, self.end_ns, self.ran, self.period_ns)


def task_timing(task: str, messages: list[RecordedMessage], tick_ns: int | None = None,
                is_clock: bool = False) -> TaskTiming:  # fmt: skip
    """Rebuild a task's timing log from its /<task>/timing messages.

    A step with no message did not run: the overrun policy "skip" drops steps whose
    release has passed, and `timing_stats` counts those as misses, so the `ran` mask is
    rebuilt from the step numbers. The period is read off the releases themselves, which
    are exact (t0 + offset + step x period, integer nanoseconds)."""
    if not messages:
        raise RecordingError(f"no /{task}/timing messages")
    by_step = {}
    for m in messages:
        by_step[int(m.data["step"])] = m.data
    steps = np.array(sorted(by_step), dtype=np.int64)
    n = int(steps[-1]) + 1
    columns = {k: np.zeros(n, dtype=np.int64) for k in ("release_ns", "wake_ns", "start_ns", "end_ns")}
    for key, column in columns.items():
        column[steps] = [by_step[s][key] for s in steps.tolist()]
    ran = np.zeros(n, dtype=bool)
    ran[steps] = True
    ticks = {int(by_step[s]["tick"]) // int(s) for s in steps.tolist() if s > 0}
    ticks_per_step = ticks.pop() if len(ticks) == 1 else (1 if is_clock else 0)
    period_ns = _period_from_releases(task, steps, columns["release_ns"][steps])
    if period_ns is None:
        if not (tick_ns and ticks_per_step):
            raise RecordingError(f"/{task}/timing: one step only, and its period is not in the file")
        period_ns = tick_ns * ticks_per_step
    return TaskTiming(task, period_ns, columns["release_ns"], columns["wake_ns"], columns["start_ns"],
                      columns["end_ns"], ran, ticks_per_step)  # fmt: skip


def _period_from_releases(task: str, steps: np.ndarray, releases: np.ndarray) -> int | None:
    if steps.size < 2:
        return None
    span = int(steps[-1] - steps[0])
    period, rest = divmod(int(releases[-1] - releases[0]), span)
    if rest or np.any(releases - releases[0] != (steps - steps[0]) * period):
        raise RecordingError(f"/{task}/timing: the releases are not on one fixed period (a damaged recording?)")
    return period


def all_task_timing(loaded: Loaded, problems: list | None = None) -> dict[str, TaskTiming]:
    """Each task's timing log the file has; a task whose log cannot be rebuilt (a file cut
    short after its first step, say) is left out, and why goes to `problems` when given
    (else the RecordingError is raised)."""
    out = {}
    clock = loaded.clock
    for task in loaded.tasks:
        topic = f"/{task}/timing"
        if not loaded.topics.get(topic):
            continue
        try:
            out[task] = task_timing(task, loaded.topics[topic], loaded.tick_ns, task == clock)
        except RecordingError as exc:
            if problems is None:
                raise
            problems.append(f"{task} left out: {exc}")
    return out


# ---------------------------------------------------------------- the clock task's ticks
def clock_columns(loaded: Loaded, clock_cls) -> dict[str, np.ndarray]:
    """The clock task's columns rebuilt from its recorded ticks (its class's
    `columns_from_ticks`, with a `step` column), sorted by tick."""
    messages = loaded.topics.get(loaded.clock_topic or "", [])
    if not messages:
        raise RecordingError(f"{loaded.path}: no {loaded.clock_topic or 'clock task tick'} messages")
    return clock_cls.columns_from_ticks([m.data for m in messages])


# ---------------------------------------------------------------- scenario
TASK_FILE_PREFIX = "task-file:"  # an attachment holding a task module a scenario layer names by its file


def _layer_order(name: str) -> int:
    head = name.split("-", 1)[0]
    return int(head[len("layer"):]) if head[len("layer"):].isdigit() else 0


def scenario_layers(loaded: Loaded, directory: Path, with_default: bool = True) -> list[Path]:
    """Write the scenario files attached to the recording into `directory`, in the order
    they were laid over the default: the recorded default.toml first (so the run's own
    defaults apply, not today's), then layer1-..., layer2-...; an older recording's single
    scenario.toml alone. [] for a file with none (the built-in default)."""
    names = sorted((n for n in loaded.attachments if n.startswith("layer")), key=_layer_order)
    if "scenario.toml" in loaded.attachments:
        names = ["scenario.toml"]
    elif with_default and "default.toml" in loaded.attachments:
        names = ["default.toml", *names]
    directory.mkdir(parents=True, exist_ok=True)
    for name, content in loaded.attachments.items():  # the modules of the run's own tasks, where its layers find them
        module = Path(name[len(TASK_FILE_PREFIX):]) if name.startswith(TASK_FILE_PREFIX) else None
        if module is not None and not module.is_absolute() and ".." not in module.parts:
            (directory / module).parent.mkdir(parents=True, exist_ok=True)
            (directory / module).write_bytes(content)
    paths = []
    for i, name in enumerate(names):
        path = directory / f"{i}-{Path(name).name}"
        path.write_bytes(loaded.attachments[name])
        paths.append(path)
    return paths


def run_options(loaded: Loaded) -> tuple:
    """(controller, noise case, seed) the run was started with."""
    config = loaded.run_config()
    seed = config.get("seed", loaded.run.get("seed"))
    return (config.get("controller") or loaded.run.get("controller"),
            config.get("noise_case") or loaded.run.get("noise_case"), None if seed is None else int(seed))  # fmt: skip


def load_layers(paths: list[Path], options: tuple):
    from rt_target.config.scenario import load_scenario

    layers = [str(p) for p in paths]
    scenario = load_scenario(None if not layers else layers[0] if len(layers) == 1 else layers)
    return scenario.with_run_options(*options)


def recorded_scenario(loaded: Loaded, directory: Path | None = None):
    """(scenario, the layer files it was loaded from) of the run: the scenario files
    attached to the recording and the run's options (controller, noise, seed) from its
    metadata. The files go to `directory` (a temporary one, removed, if None)."""
    from rt_target.config.scenario import ScenarioError

    def attempt(where: Path):
        try:
            paths = scenario_layers(loaded, where)
            return load_layers(paths, run_options(loaded)), paths
        except ScenarioError:
            # a recorded default.toml with keys this version no longer has: today's default instead
            paths = scenario_layers(loaded, where, with_default=False)
            return load_layers(paths, run_options(loaded)), paths

    try:
        if directory is not None:
            return attempt(directory)
        with tempfile.TemporaryDirectory(prefix="rt-scenario-") as tmp:
            scenario = attempt(Path(tmp))[0]
            for name in scenario.graph.names:  # a task module of the recording's own, imported while its copy is here
                scenario.graph.task_class(name)
            return scenario, []
    except (ScenarioError, OSError, ValueError) as exc:
        raise RecordingError(f"{loaded.path}: the recorded scenario cannot be loaded ({exc})") from None
