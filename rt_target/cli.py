"""`rt-target`: the command line of the real-time target."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

from rt_target.reports import tables as report
from rt_target.reports.control_verdict import CONTROL_NOT_OK
from rt_target.core.errors import RunError, UsageError
from rt_target.core.task_failure import TaskFailed
from rt_target.core.json_files import dumps, finite, write_atomic
from rt_target.config.scenario import NOISE_CASES, ScenarioError, load_scenario


def _scenario_from_args(args):
    return load_scenario(getattr(args, "scenario", None)).with_run_options(
        getattr(args, "controller", None), getattr(args, "noise", None), getattr(args, "seed", None)
    )


def cmd_model(args) -> int:
    scenario = _scenario_from_args(args)
    clock = scenario.graph.clock.name
    clock_cls = scenario.graph.task_class(clock)
    if not hasattr(clock_cls, "linearization"):
        raise UsageError(f"the clock task {clock} ({scenario.graph[clock].factory}) has no linearisation to show")
    model = clock_cls.linearization()
    data = report.model_json(model)
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print(report.model_table(model))
    return 0


def cmd_fmu_export(args) -> int:
    """The scenario's clock task as an FMU, where it offers one (the aircraft: docs/fmu.md)."""
    scenario = _scenario_from_args(args)
    clock = scenario.graph.clock.name
    clock_cls = scenario.graph.task_class(clock)
    if not hasattr(clock_cls, "export_fmu"):
        raise UsageError(f"the clock task {clock} ({scenario.graph[clock].factory}) cannot be exported as an FMU")
    out = Path(args.out)
    if out.suffix != ".fmu" or out.is_dir():
        raise UsageError(f"--out {out}: an FMU is a file whose name ends in .fmu")
    try:
        written = clock_cls.export_fmu(scenario, out)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    print(f"{written}: FMI 2.0 co-simulation FMU of {clock} (linux64, with its C sources)")
    return 0


def cmd_sim(args) -> int:
    from rt_target.sim.engine import simulate

    scenario = _scenario_from_args(args)
    out = _output_dir(args.out) if args.out else None  # before the work, not after it
    for line in scenario.graph.left_out():
        print(f"rt-target sim: {line}", file=sys.stderr)
    show_progress = not args.json or sys.stderr.isatty()
    progress = report.Progress("sim", sys.stderr) if show_progress else None
    result = simulate(scenario, progress=progress)
    if progress:
        progress.done()
    data = finite(report.sim_json(result))
    if out is not None:
        try:
            write_atomic(out / "summary.json", dumps(data) + "\n")
            result.trace.save_csv(out / "timeseries.csv")
        except OSError as exc:
            raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
        data["files"] = {"timeseries": str(out / "timeseries.csv"), "summary": str(out / "summary.json")}
    if args.json:
        print(dumps(data))
    else:
        print(report.sim_table(data))
    return CONTROL_NOT_OK if (data.get("control") or {}).get("ok") is False else 0


def _output_dir(text: str) -> Path:
    """--out DIR made (with its parents) and writable, or a UsageError naming why not."""
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".rt-target-write-test-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    return out


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP from a command's start to its last file written: each one
    asks the launcher (once there is one) to stop its run, and is remembered, so that a
    signal at any phase (start-up, the run, the summary) still ends in a summary."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self):
        self.received: str | None = None
        self.launcher = None
        self._previous = {}

    def __enter__(self) -> "StopSignals":
        self._previous = {sig: signal.getsignal(sig) for sig in self.SIGNALS}
        for sig in self.SIGNALS:
            signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _on_signal(self, signum, frame) -> None:
        self.received = self.received or signal.Signals(signum).name
        if self.launcher is not None:
            self.launcher.request_stop(signal.Signals(signum).name)

    def attach(self, launcher) -> None:
        self.launcher = launcher
        if self.received:
            launcher.request_stop(self.received)

    @property
    def exit_code(self) -> int | None:
        """128 + the signal, as a shell reports it."""
        return None if self.received is None else 128 + getattr(signal.Signals, self.received).value


def _faults(specs: list[str]) -> dict:
    """--fault lose-frame:TICK (repeatable): faults injected for tests (tools/faults.py)."""
    faults: dict = {}
    for spec in specs:
        kind, _, value = spec.partition(":")
        if kind != "lose-frame" or not value.lstrip("-").isdigit():
            raise UsageError(f"--fault {spec}: the fault that can be injected is lose-frame:TICK (a DMDc release tick)")
        faults.setdefault("lose_frames", []).append(int(value))
    return faults


def _agent_key(path: str | None) -> bytes | None:
    from rt_target.transport.agent_auth import AgentAuthError, load_agent_key

    if path is None:
        return None
    try:
        return load_agent_key(path)
    except AgentAuthError as exc:
        raise UsageError(f"--agent-key {exc}") from None


def _make_launcher(args, scenario=None, duration_s=None, status=None):
    from rt_target.runtime.launch import Launcher

    try:
        return Launcher(
            scenario if scenario is not None else args.scenario, controller=getattr(args, "controller", None),
            noise=getattr(args, "noise", None), seed=getattr(args, "seed", None),
            duration_s=duration_s if duration_s is not None else getattr(args, "duration", None),
            out_dir=args.out, realtime=not args.no_realtime, transport=args.transport,
            record=not args.no_record, live=getattr(args, "live", None), status=status,
            faults=_faults(getattr(args, "fault", None) or []), tls_dir=getattr(args, "tls", None),
            agent_key=_agent_key(getattr(args, "agent_key", None)),
        )  # fmt: skip
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _execute(launcher, status, cyclictest_s: float, signals: StopSignals, compare: bool = True, beside: bool = False,
             trace: bool = False):  # fmt: skip
    """Run a launcher, with an optional cyclictest baseline before and after, an optional
    cyclictest beside the tasks and an optional capture of the scheduler's events on their
    CPUs; returns (result, summary, summary written)."""
    from rt_target.reports.summary import build_summary, write_summary

    for warning in launcher.warnings:
        print(f"rt-target {launcher.command}: {warning}", file=sys.stderr)
    clock_cpu = launcher.config.nodes[launcher.config.clock].cpu
    baseline, not_run = {}, None
    if cyclictest_s:
        if clock_cpu is None:
            not_run = "the clock task is not pinned to a CPU (--no-realtime, or its CPU is not offered here)"
        elif shutil.which("cyclictest") is None:
            not_run = "cyclictest is not installed (apt-get install rt-tests, or make rt-tools)"
        if not_run:
            print(f"rt-target {launcher.command}: --cyclictest {cyclictest_s:g}: not run: {not_run}", file=sys.stderr)
    if cyclictest_s and not not_run and not signals.received:
        from rt_target.witness.cyclictest import run_cyclictest

        print(f"rt-target: cyclictest for {cyclictest_s:g} s on CPU {clock_cpu} (before)", file=sys.stderr)
        baseline["before"] = run_cyclictest(clock_cpu, cyclictest_s)
        if not baseline["before"].get("available"):
            print(f"rt-target {launcher.command}: cyclictest failed: {baseline['before'].get('reason')}", file=sys.stderr)
    signals.attach(launcher)
    witnesses = {}
    tracer = _sched_trace(launcher) if trace else None
    try:
        if beside:
            from rt_target.witness.beside import start_beside

            witnesses = start_beside(launcher)
        result = launcher.run()
    except BaseException:
        # A cyclictest left running would keep waking above the next run's tasks.
        for witness in witnesses.values():
            witness.stop()
        if tracer is not None:
            tracer.abandon()
        raise
    status.clear()
    sched_trace = None
    if tracer is not None:
        try:
            sched_trace = tracer.stop(Path(result.config.run_dir) / "sched_trace.npz")
        except OSError as exc:
            sched_trace = {"available": False, "reason": f"the capture could not be read or saved ({exc.strerror or exc})"}
        if not sched_trace.get("available"):
            print(f"rt-target {launcher.command}: --trace: {sched_trace.get('reason')}", file=sys.stderr)
    if witnesses:
        from rt_target.witness.beside import beside_report

        baseline["during"] = beside_report({cpu: w.stop() for cpu, w in witnesses.items()}, launcher.config)
    if result.failure:
        print(f"rt-target {launcher.command}: error: {result.failure}", file=sys.stderr)
    for line in report.realtime_lines(result.realtime):
        print(f"rt-target {launcher.command}: {line}", file=sys.stderr)
    if baseline.get("before", {}).get("available") and not signals.received:
        print(f"rt-target: cyclictest for {cyclictest_s:g} s on CPU {clock_cpu} (after)", file=sys.stderr)
        baseline["after"] = run_cyclictest(clock_cpu, cyclictest_s)
    summary = build_summary(result, compare=compare, should_stop=lambda: signals.received is not None)
    if baseline or not_run:
        summary["cyclictest"] = {"cpu": clock_cpu, **baseline, **({"not_run": not_run} if not_run else {})}
    if sched_trace is not None:
        summary["sched_trace"] = sched_trace
    problem = write_summary(Path(result.config.run_dir), summary)
    lost = storage_losses(summary)
    if problem or lost:
        print(f"rt-target {launcher.command}: error: " + "; ".join(filter(None, [problem, *lost])), file=sys.stderr)
    return result, summary, problem is None and not lost


def _sched_trace(launcher):
    """The capture of sched_switch and sched_wakeup on the run's task CPUs (every CPU of the
    process when none is pinned), started just before the run's t0."""
    from rt_target.runtime.realtime import available_cpus
    from rt_target.witness.sched_trace import SchedTrace

    config = launcher.config
    cpus = {config.nodes[n].cpu for n in config.node_names if config.nodes[n].cpu is not None} or available_cpus()
    tracer = SchedTrace(f"rt-target-{config.run_id}", cpus, config.end_tick / launcher.scenario.tick_hz)
    launcher.at_start.append(tracer.start)
    return tracer


def storage_losses(summary: dict) -> list[str]:
    """What the run could not write (a full or failing disk): each node's log, the recording."""
    lost = [t["log_error"] for t in summary.get("transfers", {}).values() if (t or {}).get("log_error")]
    recording = summary.get("recording") or {}
    if recording.get("error"):
        lost.append(f"run.mcap: {recording['error']} (its complete chunks stay readable)")
    return lost


def _exit_code(result, summary: dict, written: bool, signals: StopSignals) -> int:
    """1 a failed run (a node, or its files); 128 + signal when stopped by one; 3 a control
    phase that was not flown as asked; 0 otherwise (README, "Exit status")."""
    if result.failure or not written:
        return 1
    if signals.exit_code is not None:
        return signals.exit_code
    if (summary.get("control") or {}).get("ok") is False:
        return CONTROL_NOT_OK
    return 1 if any(code != 0 for name, code in result.exit_codes.items() if name != "recorder") else 0


def run_duration(text: str | None) -> float | None:
    """--duration of a run: seconds (checked against the scenario by the launcher), or with a
    unit as soak takes it (90s, 2m, 1h)."""
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        pass
    from rt_target.apps.soak import parse_duration

    try:
        return parse_duration(text)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def cmd_run(args) -> int:
    args.duration = run_duration(args.duration)
    if args.trace:
        from rt_target.witness.sched_trace import SchedTraceUnavailable, check_available

        try:
            check_available()
        except SchedTraceUnavailable as exc:
            raise UsageError(f"--trace: {exc}") from None
    made = bool(args.out) and not Path(args.out).exists()
    if args.out:
        _output_dir(args.out)
    status = report.StatusLine(sys.stderr)
    with StopSignals() as signals:
        try:
            launcher = _make_launcher(args, status=status)
        except (UsageError, ScenarioError, RunError):  # nothing ran: no run directory of ours is left
            if made:
                shutil.rmtree(args.out, ignore_errors=True)
            raise
        launcher.command = "run"
        result, summary, written = _execute(launcher, status, args.cyclictest, signals, beside=args.beside,
                                            trace=args.trace)  # fmt: skip
        print(dumps(summary) if args.json else report.run_table(summary))
        return _exit_code(result, summary, written, signals)


def cmd_soak(args) -> int:
    from rt_target.apps import soak
    from rt_target.apps.bench.machine import LoadOver

    try:
        duration_s = soak.parse_duration(args.duration)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.max_misses < 0:
        raise UsageError(f"--max-misses {args.max_misses}: must be >= 0")
    out = Path(args.out) if args.out else Path("runs") / f"soak-{time.strftime('%Y%m%d-%H%M%S')}"
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    args.out = str(out)
    try:
        layers = soak.write_soak_scenario(args.scenario, duration_s, out)
    except ValueError as exc:  # a bad scenario leaves nothing behind
        if made:
            shutil.rmtree(out, ignore_errors=True)
        raise UsageError(str(exc)) from None
    load, load_command = None, None
    if args.load:
        try:
            load, load_command = soak.start_load(duration_s)
        except FileNotFoundError as exc:
            if made:
                shutil.rmtree(out, ignore_errors=True)
            raise UsageError(str(exc)) from None
        print(f"rt-target soak: load: {load_command}", file=sys.stderr)
    status = report.StatusLine(sys.stderr)
    with StopSignals() as signals:
        try:
            try:
                launcher = _make_launcher(args, scenario=layers, duration_s=duration_s, status=status)
            except (UsageError, ScenarioError, RunError):
                if made:
                    shutil.rmtree(out, ignore_errors=True)
                raise
            launcher.command = "soak"
            with LoadOver() as machine:
                result, summary, written = _execute(launcher, status, args.cyclictest, signals, compare=False,
                                                    beside=args.beside)  # fmt: skip
        finally:
            if load is not None:
                load.terminate()
                load.wait(10)
        soak_report = soak.soak_report(summary, out, load_command, summary.get("cyclictest"), machine.result)
        path = soak.write_report(soak_report, out)
        print(soak.soak_markdown(soak_report))
        misses = sum(t["misses"] for t in soak_report["tasks"].values())
        print(f"rt-target soak: {misses} misses in all (limit --max-misses {args.max_misses}); report {path}")
        code = _exit_code(result, summary, written, signals)
        if code in (0, CONTROL_NOT_OK) and misses > args.max_misses:
            return 1
        return code


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """--scenario, --controller, --noise, --seed: what every command that flies takes."""
    p.add_argument("--scenario", metavar="FILE", action="append",
                   help="scenario TOML or a built-in name (default: the built-in one); repeat it to lay several "
                        "over the default in order")  # fmt: skip
    p.add_argument("--controller", metavar="TASK",
                   help="the task whose commands fly the control phase (a task of the scenario's graph that writes "
                        "commands), or classic: the clock task's own law (by default the aircraft's classical law) (default: the scenario's)")
    p.add_argument("--noise", choices=NOISE_CASES, help="override the scenario's noise case")
    p.add_argument("--seed", type=int, help="override the noise seed")


def cmd_agent(args) -> int:
    from rt_target.config.code_policy import is_module_name
    from rt_target.config.code_policy import CodePolicy
    from rt_target.runtime.agent import Agent
    from rt_target.transport.tls import TlsError, link_policy

    scheme = "tcp" if args.insecure else "tls"
    locator = f"{scheme}/{args.listen}"
    refusal = link_policy([locator], args.insecure)
    if refusal:
        raise UsageError(refusal)
    if not args.insecure and not args.tls:
        raise UsageError("--tls DIR is needed (this host's certificates from `rt-target certs`), or --insecure")
    if args.insecure and not args.agent_key:
        raise UsageError("--insecure needs --agent-key FILE (a key the launcher holds too, `rt-target agent-key`): "
                         "in the clear, the key is what proves a launcher")  # fmt: skip
    host, _, port = args.listen.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--listen {args.listen}: must be ADDRESS:PORT, e.g. 192.168.1.11:7447")
    for module in args.allow_module or []:
        if not is_module_name(module):
            raise UsageError(f"--allow-module {module}: must be a module's dotted name (PKG.MOD), installed on this host")
    key = _agent_key(args.agent_key)
    policy = CodePolicy(tuple(args.allow_module or ()), args.accept_code)
    if args.insecure:
        print(f"rt-target agent: warning: listening on {args.listen} in the clear (--insecure): anyone on that network "
              "can read the runs' traffic and cut them off; launches and requests are taken only when sealed with "
              f"the agent key ({args.agent_key})", file=sys.stderr)  # fmt: skip
    if args.accept_code:
        print("rt-target agent: warning: --accept-code: this agent imports the task modules a launcher holding its "
              "credentials sends, and runs them as this user", file=sys.stderr)  # fmt: skip
    try:
        agent = Agent(args.name, locator, None if args.insecure else args.tls, args.work, key=key, policy=policy)
    except TlsError as exc:
        raise UsageError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - the reason it cannot listen
        raise RunError(f"cannot listen on {locator}: {exc}") from None
    agent.serve()
    return 0


def cmd_agent_key(args) -> int:
    from rt_target.transport.agent_auth import AgentAuthError, write_agent_key

    try:
        path = write_agent_key(args.out)
    except AgentAuthError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise RunError(f"{args.out}: cannot write the key ({exc.strerror or exc})") from None
    print(f"rt-target agent-key: a new agent key in {path} (mode 600); copy it to the launcher's host and to every "
          "agent's, and give it to both as --agent-key")  # fmt: skip
    return 0


def cmd_certs(args) -> int:
    from rt_target.transport.tls import TlsError, make_run_ca

    hosts = {}
    for spec in args.hosts:
        name, _, addresses = spec.partition("=")
        if not name or not addresses:
            raise UsageError(f"{spec}: must be NAME=ADDRESS[,ADDRESS...], e.g. b=192.168.1.11")
        hosts[name] = addresses.split(",")
    try:
        out = make_run_ca(args.out, hosts)
    except TlsError as exc:
        raise RunError(str(exc)) from None
    print(f"rt-target certs: a CA and a certificate for {', '.join(hosts)} in {out}; copy ca.pem, NAME.pem and "
          f"NAME.key to each host (ca.key stays here)")  # fmt: skip
    return 0


class _Version(argparse.Action):
    """--version: made only when asked for (it runs git and reads package metadata)."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        from rt_target.reports.provenance import one_line

        print(one_line())
        parser.exit()


class Parser(argparse.ArgumentParser):
    """argparse with abbreviations refused (an option is spelt out or it is unknown), and an
    unknown option told in its own command's usage with the option it most likely meant."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self.commands: dict[str, "Parser"] = {}
        self.command_dest: str | None = None

    def add_subparsers(self, **kwargs):
        sub = super().add_subparsers(parser_class=Parser, **kwargs)
        self.commands, self.command_dest = sub.choices, sub.dest
        return sub

    def parse_args(self, args=None, namespace=None):
        namespace, extra = self.parse_known_args(args, namespace)
        if extra:
            parser = self  # the command's own parser, however deep (rt-target fmu export)
            while parser.commands and getattr(namespace, parser.command_dest, None) in parser.commands:
                parser = parser.commands[getattr(namespace, parser.command_dest)]
            parser.error(parser.unrecognized(extra))
        return namespace

    def error(self, message: str):
        import difflib
        import re

        bad = re.search(r"invalid choice: '([^']*)'", message)
        if bad and self.commands:
            close = difflib.get_close_matches(bad.group(1), list(self.commands), n=1, cutoff=0.5)
            message += f" (did you mean {close[0]}?)" if close else ""
        super().error(message)

    def unrecognized(self, extra: list[str]) -> str:
        text = f"unrecognized arguments: {' '.join(extra)}"
        typed = next((a.split("=", 1)[0] for a in extra if a.startswith("-")), None)
        meant = self.meant(typed) if typed else None
        return text + (f" (did you mean {meant}?)" if meant else "")

    def meant(self, typed: str) -> str | None:
        import difflib

        options = [o for action in self._actions for o in action.option_strings if o.startswith("--")]
        longer = [o for o in options if o.startswith(typed)]
        if len(longer) == 1:
            return longer[0]
        close = difflib.get_close_matches(typed, options, n=1, cutoff=0.6)
        return close[0] if close else None


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="rt-target",
        description="Open real-time target for data-driven flight control (DMDc + MPC).",
    )
    parser.add_argument("--version", action=_Version,
                        help="the version, commit, Python, kernel and library versions, and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("model", help="the continuous linearisation at trim (eq 4.30)")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML or a built-in name (default: the built-in one)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_model)

    p = sub.add_parser("sim", help="run a scenario in lockstep, in simulated time")
    add_scenario_arguments(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--out", metavar="DIR", help="also write DIR/timeseries.csv and DIR/summary.json")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("run", help="the real-time run: the scenario's tasks (by default the aircraft, MPC and DMDc) as pinned "
                                   "processes over zenoh")
    add_scenario_arguments(p)
    p.add_argument("--duration", metavar="D", help="stop after D: seconds, or 90s, 2m, 1h as soak takes it "
                                                   "(default: the whole scenario)")
    p.add_argument("--out", metavar="DIR", help="run directory (default: runs/<time>-<id>)")
    p.add_argument("--transport", choices=("unix", "tcp"), default="unix",
                   help="zenoh links: unix-domain sockets (default) or TCP on 127.0.0.1")
    p.add_argument("--no-realtime", action="store_true", help="do not pin, prioritise or lock memory")
    p.add_argument("--cyclictest", type=float, metavar="S", default=0,
                   help="also run cyclictest for S seconds on the clock task's CPU before and after, for comparison")
    p.add_argument("--beside", action="store_true",
                   help="also run cyclictest on each task's CPU for the whole run, one priority above all of ours "
                        "there, and tell each miss the machine's (cyclictest stalled too) or ours (it did not)")
    p.add_argument("--trace", action="store_true",
                   help="also capture the kernel's sched_switch and sched_wakeup on the tasks' CPUs for the run "
                        "(tracefs, root), into DIR/sched_trace.npz: `rt-target profile` then shows each step's "
                        "preemptions and who took the CPU")
    p.add_argument("--no-record", action="store_true", help="do not write run.mcap")
    p.add_argument("--live", nargs="?", const="auto", choices=("auto", "spawn", "serve"),
                   help="stream to Rerun while running: spawn a viewer, or serve one on loopback "
                        "(auto: spawn when a display is available, else serve)")
    p.add_argument("--json", action="store_true", help="print summary.json instead of a table")
    p.add_argument("--fault", action="append", metavar="KIND:VALUE", help=argparse.SUPPRESS)  # tools/faults.py
    p.add_argument("--tls", metavar="DIR", help="this host's certificates (`rt-target certs`), for a scenario "
                                                "with tasks on other hosts")  # fmt: skip
    p.add_argument("--agent-key", metavar="FILE", help="the key the other hosts' agents take launches with "
                                                       "(`rt-target agent-key`; needed with hosts.insecure = true)")  # fmt: skip
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("agent", help="serve this host's part of runs whose scenario puts tasks here ([hosts])")
    p.add_argument("--name", required=True, help="this host's name in the scenario's [hosts]")
    p.add_argument("--listen", required=True, metavar="ADDRESS:PORT", help="where the launcher reaches this agent")
    p.add_argument("--tls", metavar="DIR", help="this host's certificates: ca.pem, NAME.pem, NAME.key (`rt-target certs`)")
    p.add_argument("--insecure", action="store_true", help="listen in the clear, unencrypted (for a scenario with "
                   "hosts.insecure = true); launchers are still authenticated, by --agent-key")  # fmt: skip
    p.add_argument("--agent-key", metavar="FILE", help="take launches only from a launcher that proves this key "
                                                       "(`rt-target agent-key`); needed with --insecure")  # fmt: skip
    p.add_argument("--allow-module", action="append", metavar="PKG.MOD",
                   help="also import this task module, from this host's installation (repeatable); by default only "
                        "the target's built-in task modules are imported")  # fmt: skip
    p.add_argument("--accept-code", action="store_true", help="also write and import the task files a launcher's "
                                                              "scenario carries (its code runs here as this user)")  # fmt: skip
    p.add_argument("--work", metavar="DIR", default="agent-runs", help="where the runs' files go (default ./agent-runs)")
    p.set_defaults(func=cmd_agent)

    p = sub.add_parser("agent-key", help="make a key for launchers to prove themselves to agents (for --insecure)")
    p.add_argument("--out", default="rt-target-agent.key", metavar="FILE", help="where (default ./rt-target-agent.key)")
    p.set_defaults(func=cmd_agent_key)

    p = sub.add_parser("certs", help="make a CA and a certificate per host for runs across hosts (needs openssl)")
    p.add_argument("hosts", nargs="+", metavar="NAME=ADDRESS[,ADDRESS...]", help="each host and the addresses it is dialled at")
    p.add_argument("--out", default="rt-target-tls", metavar="DIR", help="where to write them (default ./rt-target-tls)")
    p.set_defaults(func=cmd_certs)

    p = sub.add_parser("soak", help="the real-time target for a long time; exit non-zero on too many misses")
    p.add_argument("--duration", default="30m", metavar="D",
                   help="how long: 30m, 1h, 600s ... (default 30m); longer than the scenario's training and "
                        "validation (longer than 50 s by default), since a soak flies its control phase")  # fmt: skip
    p.add_argument("--max-misses", type=int, default=0, metavar="N", help="fail when all tasks miss more than N deadlines in all (default 0)")
    p.add_argument("--load", action="store_true", help="run stress-ng on every CPU meanwhile")
    p.add_argument("--scenario", metavar="FILE", help="scenario whose control phase is repeated (default: the built-in one)")
    p.add_argument("--out", metavar="DIR", help="run directory (default: runs/soak-<time>)")
    p.add_argument("--transport", choices=("unix", "tcp"), default="unix", help=argparse.SUPPRESS)
    p.add_argument("--no-realtime", action="store_true", help="do not pin, prioritise or lock memory")
    p.add_argument("--no-record", action="store_true", help="do not write run.mcap")
    p.add_argument("--cyclictest", type=float, metavar="S", default=30.0,
                   help="cyclictest for S seconds on the clock task's CPU before and after (default 30; 0: none)")
    p.add_argument("--beside", action="store_true",
                   help="also run cyclictest on each task's CPU for the whole run, one priority above all of ours "
                        "there, and tell each miss the machine's (cyclictest stalled too) or ours (it did not)")
    p.set_defaults(func=cmd_soak)

    p = sub.add_parser("fmu", help="the scenario's clock task (the aircraft) as an FMI 2.0 co-simulation FMU")
    actions = p.add_subparsers(dest="fmu_action", metavar="ACTION", required=True)
    e = actions.add_parser("export", help="write the FMU, compiled here from the clock task's C source (docs/fmu.md)")
    e.add_argument("--out", required=True, metavar="FILE.fmu", help="where to write it")
    e.add_argument("--scenario", metavar="FILE", action="append",
                   help="scenario TOML or a built-in name whose clock task and tick the FMU is (default: the "
                        "built-in one)")  # fmt: skip
    e.set_defaults(func=cmd_fmu_export)

    from rt_target.apps.bench.cli import add_parser as add_bench_command
    from rt_target.apps.recordings import add_parsers as add_recording_commands
    from rt_target.apps.study.cli import add_parser as add_study_command

    add_recording_commands(sub)
    add_study_command(sub)
    add_bench_command(sub)
    helps = {action.dest: action.help for action in sub._choices_actions}
    for name, command in sub.choices.items():  # each command's --help: what it does, and examples
        command.description = command.description or (helps.get(name) or "").rstrip(".") + "."
        if name in EXAMPLES:
            command.epilog = "examples:\n" + "\n".join(f"  {line}" for line in EXAMPLES[name])
            command.formatter_class = argparse.RawDescriptionHelpFormatter
    return parser


EXAMPLES = {
    "model": ["rt-target model", "rt-target model --json"],
    "sim": ["rt-target sim", "rt-target sim --controller classic --noise medium --seed 7",
            "rt-target sim --scenario my-scenario.toml --json"],
    "run": ["rt-target run", "rt-target run --duration 2m --live", "rt-target run --beside --cyclictest 30",
            "rt-target run --trace --duration 10",
            "rt-target run --scenario two-hosts.toml --tls rt-target-tls   # across machines (docs/hosts.md)"],
    "agent": ["rt-target agent --name b --listen 192.168.1.11:7447 --tls rt-target-tls",
              "rt-target agent --name b --listen 192.168.1.11:7447 --tls rt-target-tls --allow-module my_tasks.controller",
              "rt-target agent --name b --listen 192.168.1.11:7447 --insecure --agent-key rt-target-agent.key"],
    "agent-key": ["rt-target agent-key --out rt-target-agent.key"],
    "certs": ["rt-target certs a=192.168.1.10 b=192.168.1.11", "rt-target certs --out tls a=10.0.0.1 b=10.0.0.2,10.0.0.3"],
    "soak": ["rt-target soak --duration 30m --beside", "rt-target soak --duration 2h --load --max-misses 10"],
    "tet": ["rt-target tet runs/RUN/run.mcap"],
    "profile": ["rt-target profile runs/RUN/run.mcap --out trace.json",
                "rt-target run --trace --beside --out runs/traced && rt-target profile runs/traced/run.mcap"],
    "replay": ["rt-target replay runs/RUN/run.mcap", "rt-target replay runs/RUN/run.mcap --rerun-node TASK"],
    "layout": ["rt-target layout --out foxglove-layout.json", "rt-target layout --scenario my-scenario.toml --out my.json"],
    "study": ["rt-target study", "rt-target study --seeds 20 --out docs/study"],
    "bench": ["rt-target bench --quick", "rt-target bench --out BENCHMARKS.md"],
    "fmu": ["rt-target fmu export --out aircraft.fmu"],
}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except (ScenarioError, UsageError) as exc:
        print(f"rt-target {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (RunError, TaskFailed) as exc:  # a task's own code failing is its author's to fix: one line, where
        print(f"rt-target {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"rt-target {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
