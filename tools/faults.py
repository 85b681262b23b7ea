"""Fault injection: every way a real-time run can be hurt, driven against real runs, each
observed and written up as a row of docs/faults.md.

    python tools/faults.py                 every case (about 18 minutes; some need root)
    python tools/faults.py --list          the cases' ids
    python tools/faults.py --case ID ...   some of them
    python tools/faults.py --out docs/faults.md

Each case starts `rt-target run` (a short scenario unless it needs the default), does the
harm (a signal to a node or to the launcher, an intruder, a forged or malformed message,
a lost frame, a full disk), waits for the run to end and reads what it left: exit status,
summary.json, the recording, /dev/shm, the processes. A row says what was expected, what
was observed, what was lost, and whether the two agree; the tool exits 1 if any disagrees.
"""

from __future__ import annotations

import argparse
import json
import os
import pwd
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHORT = str(ROOT / "tests" / "scenarios" / "short.toml")
INTRUDER = str(ROOT / "tools" / "intruder.py")
AGENT_INTRUDER = str(ROOT / "tools" / "agent_intruder.py")
FLOOD = str(ROOT / "tools" / "tcp_flood.py")
STRANGER = "rt-target-stranger"


@dataclass
class Outcome:
    observed: str
    lost: str
    ok: bool


@dataclass
class Case:
    id: str
    what: str
    expected: str
    action: Callable[[Path], Outcome]
    needs_root: bool = False


@dataclass
class Run:
    out: Path
    proc: subprocess.Popen
    pids: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    stdout: str = ""
    stderr: str = ""

    def wait(self, timeout: float = 300) -> int:
        self.stdout, self.stderr = self.proc.communicate(timeout=timeout)
        return self.proc.returncode

    @property
    def summary(self) -> dict:
        try:
            return json.loads((self.out / "summary.json").read_text())
        except (OSError, json.JSONDecodeError):
            return {}


def cli(*args) -> list[str]:
    return [sys.executable, "-m", "rt_target.cli", *args]


def start(out: Path, *args, scenario: str | None = SHORT, wait_for: str = "start.json") -> Run:
    extra = ["--scenario", scenario] if scenario else []
    proc = subprocess.Popen(cli("run", "--out", str(out), *extra, *args), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip
    run = Run(out, proc)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not (out / wait_for).exists():
        if proc.poll() is not None:
            break
        time.sleep(0.02)
    if (out / "pids.json").exists():
        run.pids = json.loads((out / "pids.json").read_text())
    if (out / "run.json").exists():
        run.config = json.loads((out / "run.json").read_text())
    return run


def after_start(run: Run, seconds: float) -> None:
    """Sleep until `seconds` after the run's t0."""
    t0 = json.loads((run.out / "start.json").read_text())["t0_ns"]
    time.sleep(max(0.0, (t0 + seconds * 1e9 - time.monotonic_ns()) / 1e9))


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def recording_state(out: Path) -> str:
    from rt_target.recording.reader import RecordingError, read_recording

    try:
        rec, topics = read_recording(out / "run.mcap")
    except RecordingError as exc:
        return f"run.mcap unreadable ({exc})"
    ticks = len(topics.get("/plant/tick", []))
    return f"run.mcap {'truncated, ' if rec.truncated else 'complete, '}{ticks} plant ticks"


def first_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if "error" in line or "warning" in line]
    return (lines[0] if lines else text.strip().splitlines()[0] if text.strip() else "")[:160]


def shm_entries() -> set:
    return {p for p in os.listdir("/dev/shm") if p.startswith("rt-")}


# ---------------------------------------------------------------- the cases


def kill_node(node: str) -> Callable[[Path], Outcome]:
    def act(out: Path) -> Outcome:
        run = start(out, "--duration", "6")
        after_start(run, 2.0)
        killed = time.monotonic()
        os.kill(run.pids[node], signal.SIGKILL)
        code = run.wait()
        noticed = time.monotonic() - killed
        s = run.summary
        if node == "recorder":
            ok = code == 0 and "recorder" in run.stderr and s.get("failure") is None
            return Outcome(f"exit {code}; {first_line(run.stderr)}; the run flew to its end "
                           f"({s.get('tasks', {}).get('plant', {}).get('steps')} plant ticks)",
                           f"{recording_state(out)}: the recording from the kill on", ok)  # fmt: skip
        ok = code == 1 and f"{node} died (killed by SIGKILL)" in run.stderr and bool(s)
        failure = str(s.get("failure")).split(". Its log")[0]
        return Outcome(f"exit {code} after {noticed:.1f} s; failure: {failure}",
                       f"{recording_state(out)}; the run from the kill on", ok)  # fmt: skip

    return act


def stop_node(node: str, seconds: float | None) -> Callable[[Path], Outcome]:
    def act(out: Path) -> Outcome:
        # the recorder's limit is 10 s: its cases fly the default scenario's first 30 s
        run = start(out, "--duration", "30", scenario=None) if node == "recorder" else start(out, "--duration", "6")
        after_start(run, 2.0)
        os.kill(run.pids[node], signal.SIGSTOP)
        if seconds is not None:
            time.sleep(seconds)
            os.kill(run.pids[node], signal.SIGCONT)
        code = run.wait()
        s = run.summary
        if node == "recorder":
            lost_for_good = seconds is None
            ok = code == 0 and s.get("failure") is None and (("unrecorded" in run.stderr) == lost_for_good)
            return Outcome(f"exit {code}; " + (first_line(run.stderr) if lost_for_good else "nothing reported"),
                           recording_state(out), ok)  # fmt: skip
        ok = code == 1 and f"{node} stopped answering" in run.stderr
        failure = str(s.get("failure")).split(". Its log")[0]
        return Outcome(f"exit {code}; failure: {failure}", recording_state(out), ok)

    return act


def signal_launcher(sig: signal.Signals, code_expected: int) -> Callable[[Path], Outcome]:
    def act(out: Path) -> Outcome:
        run = start(out, "--duration", "6")
        after_start(run, 2.0)
        run.proc.send_signal(sig)
        code = run.wait()
        s = run.summary
        ok = code == code_expected and s.get("interrupted") is True
        return Outcome(f"exit {code}; summary.json interrupted={s.get('interrupted')}", recording_state(out), ok)

    return act


def sigkill_launcher(out: Path) -> Outcome:
    run = start(out, "--duration", "6")
    after_start(run, 2.0)
    private = Path(run.config["private_dir"])
    os.kill(run.pids["launcher"], signal.SIGKILL)
    run.wait()
    nodes = [pid for name, pid in run.pids.items() if name != "launcher"]
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and (any(alive(p) for p in nodes) or private.exists()):
        time.sleep(0.1)
    left = [name for name, pid in run.pids.items() if name != "launcher" and alive(pid)]
    ok = not left and not private.exists()
    return Outcome(f"orphaned nodes: {left or 'none'}; /dev/shm private directory "
                   f"{'left behind' if private.exists() else 'removed'}",
                   f"no summary (the launcher is dead); {recording_state(out)}; node logs kept", ok)  # fmt: skip


def sigterm_at_start_up(out: Path) -> Outcome:
    run = start(out, wait_for="pids.json")
    run.proc.send_signal(signal.SIGTERM)
    code = run.wait()
    s = run.summary
    ok = code == 143 and s.get("stopped_in") == "start-up"
    return Outcome(f"exit {code}; summary.json stopped_in={s.get('stopped_in')}", "the run (it never started)", ok)


def sigterm_in_summary(out: Path) -> Outcome:
    run = start(out, "--duration", "40", "--no-record", scenario=None)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not all((out / f"{n}.npz").exists() for n in ("plant", "mpc", "dmdc")):
        time.sleep(0.01)
    time.sleep(0.3)
    run.proc.send_signal(signal.SIGTERM)
    code = run.wait()
    s = run.summary
    ok = code == 143 and bool(s.get("lockstep_skipped"))
    return Outcome(f"exit {code}; summary.json written, lockstep_skipped: {bool(s.get('lockstep_skipped'))}",
                   "the lockstep comparison", ok)  # fmt: skip


def intruder(*args, node="plant_io", as_user=None, seconds=3.0, **run_args):
    def act(out: Path) -> Outcome:
        run = start(out, *run_args.get("extra", ()))
        config = run.config
        command = [sys.executable, INTRUDER, "--connect", config["endpoints"][node], "--run-id", config["run_id"],
                   "--seconds", str(seconds),
                   *[a.replace("{private}", config["private_dir"]).replace("{out}", str(out)) for a in args]]
        if as_user is not None:
            uid, gid = as_user()
            command = ["setpriv", f"--reuid={uid}", f"--regid={gid}", "--clear-groups", *command]
        seen = subprocess.run(command, capture_output=True, text=True, timeout=60, cwd="/")
        code = run.wait()
        s = run.summary
        try:
            got = json.loads(seen.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            got = {"error": seen.stderr.strip()[-200:]}
        return run_args["judge"](code, s, got)

    return act


def stranger_user():
    if os.geteuid() != 0:
        raise PermissionError("needs root")
    subprocess.run(["userdel", STRANGER], capture_output=True)
    subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", STRANGER], check=True)
    entry = pwd.getpwnam(STRANGER)
    return entry.pw_uid, entry.pw_gid


def lockstep_ok(s: dict) -> bool:
    """Bit for bit, or first different after a transfer the machine made miss (a stall)."""
    miss = s.get("first_transfer_miss_tick")
    return s.get("bit_identical") is True or (miss is not None and (s.get("first_differing_tick") or 0) >= miss)


def lockstep_text(s: dict) -> str:
    if s.get("bit_identical"):
        return "lockstep bit for bit"
    return f"lockstep equal up to the machine's first transfer miss at tick {s.get('first_transfer_miss_tick')}"


def judge_locked_out(code, s, got) -> Outcome:
    heard_others = [k for k in got.get("heard_keys", []) if not k.endswith("/mpc/command")]
    ok = code in (0, 3) and got.get("peers") == 0 and not heard_others and lockstep_ok(s)
    return Outcome(f"peers reached {got.get('peers')}, heard {len(heard_others)} of the run's keys; exit {code}, "
                   f"{lockstep_text(s)}", "nothing", ok)  # fmt: skip


def judge_forged(receiver: str):
    def judge(code, s, got) -> Outcome:
        t = s.get("transfers", {}).get(receiver, {})
        ok = code in (0, 3) and got.get("peers", 0) >= 1 and t.get("forged_messages", 0) > 0 and lockstep_ok(s)
        return Outcome(f"joined ({got.get('peers')} peer), sent {got.get('sent')}; {receiver} dropped "
                       f"{t.get('forged_messages')} as forged; exit {code}, {lockstep_text(s)}", "nothing", ok)  # fmt: skip

    return judge


def judge_nan(code, s, got) -> Outcome:
    control = s.get("control") or {}
    ok = code == 3 and control.get("rejected_commands", 0) > 0 and control.get("reversions") and not control.get("departure")
    return Outcome(f"exit {code}; {control.get('rejected_commands')} commands rejected, reverted at "
                   f"{[r['t_s'] for r in control.get('reversions', [])][:2]} s; departure: {control.get('departure')}",
                   "the MPC's control of the rest of the phase (the classical law flew it)", bool(ok))  # fmt: skip


def judge_malformed(receiver: str):
    def judge(code, s, got) -> Outcome:
        t = s.get("transfers", {}).get(receiver, {})
        dropped = t.get("wire_errors", 0) or (s.get("recording") or {}).get("dropped_messages", 0)
        ok = code == 0 and dropped > 0 and s.get("failure") is None
        return Outcome(f"exit {code}; {receiver} dropped {dropped} malformed messages and flew on", "nothing", ok)

    return judge


def lost_frame(out: Path) -> Outcome:
    run = start(out, "--fault", "lose-frame:2000")
    code = run.wait()
    s = run.summary
    data = (s.get("identification") or {}).get("data") or {}
    ok = code == 0 and (s.get("control") or {}).get("ok") and data.get("lost_frames") == 1
    return Outcome(f"exit {code}; model published from {data.get('training_pairs_used')} of "
                   f"{data.get('training_pairs_expected')} pairs; control ok: {(s.get('control') or {}).get('ok')}",
                   f"{data.get('training_pairs_dropped')} training pairs", bool(ok))  # fmt: skip


def full_disk(before_start: bool) -> Callable[[Path], Outcome]:
    def act(out: Path) -> Outcome:
        if os.geteuid() != 0:
            raise PermissionError("needs root")
        disk = out / "disk"
        disk.mkdir(parents=True)
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={'256k' if before_start else '2m'}", "tmpfs", str(disk)],
                       check=True)  # fmt: skip
        try:
            if before_start:
                with open(disk / "filler", "wb") as f:
                    try:
                        while True:
                            f.write(b"\0" * 65536)
                            f.flush()
                    except OSError:
                        pass
            shm = shm_entries()
            proc = subprocess.run(cli("run", "--scenario", SHORT, "--out", str(disk / "run")), capture_output=True,
                                  text=True, timeout=300, cwd=ROOT)  # fmt: skip
            summary_kept = (disk / "run" / "summary.json").exists()
            leaked = shm_entries() - shm
            line = first_line(proc.stderr)
            ok = proc.returncode == 1 and "Traceback" not in proc.stderr and not leaked and (before_start or summary_kept)
            return Outcome(f"exit {proc.returncode}; \"{line[:120]}\"; summary.json {'kept' if summary_kept else 'none'}; "
                           f"/dev/shm {'leaked ' + str(leaked) if leaked else 'clean'}",
                           "the run" if before_start else "the node logs that did not fit; the recording's tail", ok)  # fmt: skip
        finally:
            subprocess.run(["umount", "-l", str(disk)], check=False)

    return act


# ------------------------------------------------------- another host's agent


def free_ports(n: int) -> int:
    """A loopback port p with p .. p + n - 1 all free."""
    import socket

    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + n >= 65000:
            continue
        try:
            held = []
            for port in range(base, base + n):
                sock = socket.socket()
                held.append(sock)
                sock.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for sock in held:
                sock.close()


@dataclass
class LoopbackAgent:
    """`rt-target agent` for host b on 127.0.0.1 (the launcher's host is a, also 127.0.0.1)."""

    out: Path
    args: tuple = ()

    def __post_init__(self):
        self.port = free_ports(1)
        self.work = self.out / "agent-runs"
        self.out.mkdir(parents=True, exist_ok=True)
        self.process = subprocess.Popen(cli("agent", "--name", "b", "--listen", f"127.0.0.1:{self.port}", "--work",
                                            str(self.work), *self.args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, cwd=ROOT)  # fmt: skip
        line = self.process.stdout.readline()
        if '"serving": true' not in line:
            raise RuntimeError(f"the agent did not start: {self.process.stderr.read()[-300:]}")

    def fds(self) -> int:
        return len(os.listdir(f"/proc/{self.process.pid}/fd"))

    def placement(self) -> Path:
        path = self.out / f"placement-{self.port}.toml"
        path.write_text(f"""
[hosts.a]
address = "127.0.0.1"
ports = {free_ports(4)}
[hosts.b]
address = "127.0.0.1"
agent = "127.0.0.1:{self.port}"
ports = {free_ports(4)}
[tasks.mpc]
host = "b"
[tasks.dmdc]
host = "b"
""")
        return path

    def stop(self) -> str:
        self.process.terminate()
        try:
            return self.process.communicate(timeout=30)[1]
        except subprocess.TimeoutExpired:
            self.process.kill()
            return self.process.communicate()[1]


def agent_key_file(out: Path) -> Path:
    from rt_target.transport.agent_auth import write_agent_key

    out.mkdir(parents=True, exist_ok=True)
    return write_agent_key(out / "agent.key")


def intrude_agent(agent: LoopbackAgent, *args, as_user=None) -> dict:
    command = [sys.executable, AGENT_INTRUDER, "--connect", f"tcp/127.0.0.1:{agent.port}", "--host", "b", *map(str, args)]
    if as_user is not None:
        uid, gid = as_user()
        command = ["setpriv", f"--reuid={uid}", f"--regid={gid}", "--clear-groups", *command]
    seen = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd="/")
    try:
        return json.loads(seen.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"error": seen.stderr.strip()[-200:]}


def agent_code_from_stranger(out: Path) -> Outcome:
    mark = out / "mark"
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o777)  # where the stranger's module would write, as whoever imported it
    agent = LoopbackAgent(out, ("--insecure", "--agent-key", str(agent_key_file(out))))
    try:
        got = intrude_agent(agent, "--code", mark, as_user=stranger_user)
        time.sleep(3.0)
    finally:
        agent.stop()
    error = str((got.get("launch") or {}).get("error"))
    started = list(agent.work.glob("*/run.json"))
    ok = not mark.exists() and "refused" in error and not started
    return Outcome(f"the launch answered: \"{error[:110]}\"; its module {'RAN as uid ' + mark.read_text() if mark.exists() else 'never imported'}; "
                   f"{len(started)} runs started", "nothing", ok)  # fmt: skip


def agent_run_id_escape(out: Path) -> Outcome:
    key = agent_key_file(out)
    agent = LoopbackAgent(out, ("--insecure", "--agent-key", str(key)))
    try:
        got = intrude_agent(agent, "--run-id", "../escaped", "--key", key)
    finally:
        agent.stop()
    error = str((got.get("launch") or {}).get("error"))
    ok = not (out / "escaped").exists() and "run_id '../escaped'" in error
    return Outcome(f"\"{error[:120]}\"; {'a directory made outside the work directory' if (out / 'escaped').exists() else 'nothing written outside the work directory'}",
                   "nothing", ok)  # fmt: skip


def agent_foreign_code(out: Path) -> Outcome:
    from rt_target.transport.tls import make_run_ca

    tls = make_run_ca(out / "tls", {"a": ["127.0.0.1"], "b": ["127.0.0.1"]})
    agent = LoopbackAgent(out, ("--tls", str(tls)))
    try:
        proc = subprocess.run(cli("run", "--scenario", SHORT, "--scenario", str(ROOT / "examples/plain_dmd/scenario.toml"),
                                  "--scenario", str(agent.placement()), "--tls", str(tls), "--out", str(out / "run")),
                              capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
    finally:
        agent.stop()
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    reached = agent.work.exists() and list(agent.work.iterdir())
    ok = proc.returncode == 2 and len(errors) == 1 and "does not import it" in errors[0] and not reached
    line = errors[0].replace(str(ROOT) + "/", "").split(" (a file")[0] if errors else ""
    return Outcome(f"exit {proc.returncode}; \"{line[:150]}\"; the agent's work directory {'got files' if reached else 'untouched'}",
                   "the run (it never started)", ok)  # fmt: skip


def agent_flood(out: Path) -> Outcome:
    """The issue's flood: 3 s of junk TCP connections (sent 64 random bytes, closed) at the
    agent's TLS port, while a launcher connects and right before one does; 3 tries."""
    from rt_target.transport.tls import make_run_ca

    tls = make_run_ca(out / "tls", {"a": ["127.0.0.1"], "b": ["127.0.0.1"]})
    agent = LoopbackAgent(out, ("--tls", str(tls)))
    results, floods = [], []
    try:
        subprocess.run([sys.executable, AGENT_INTRUDER, "--connect", f"tls/127.0.0.1:{agent.port}", "--host", "b",
                        "--hello-only", "--tls", str(tls)], capture_output=True, timeout=60)  # fmt: skip
        baseline = agent.fds()
        for i in range(3):
            for when in ("during", "right after"):
                flood = subprocess.Popen([sys.executable, FLOOD, f"127.0.0.1:{agent.port}", "--seconds", "3",
                                          "--mode", "churn"], stdout=subprocess.PIPE, text=True)  # fmt: skip
                if when == "right after":
                    floods.append(json.loads(flood.communicate(timeout=60)[0]))
                else:
                    time.sleep(0.5)
                run_out = out / f"run-{i}-{when.replace(' ', '-')}"
                proc = subprocess.run(cli("run", "--scenario", SHORT, "--scenario", str(agent.placement()), "--tls", str(tls),
                                          "--out", str(run_out)), capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
                if when == "during":
                    floods.append(json.loads(flood.communicate(timeout=60)[0]))
                try:
                    s = json.loads((run_out / "summary.json").read_text())
                except (OSError, json.JSONDecodeError):
                    s = {}
                results.append((proc.returncode, s, first_line(proc.stderr)))
            deadline = time.monotonic() + 20
            while agent.fds() > baseline and time.monotonic() < deadline:
                time.sleep(0.2)
        fds = agent.fds()
    finally:
        agent.stop()
    flown = [code in (0, 3) and s.get("failure") is None and (s.get("hosts") or {}).get("hosts", {}).get("b", {}).get("agent") == "ok"
             for code, s, _ in results]  # fmt: skip
    exact = sum(1 for _, s, _ in results if lockstep_ok(s))
    made = [f["connections"] + f["timed_out"] for f in floods]
    failed = [line for (code, s, line), good in zip(results, flown) if not good]
    ok = all(flown) and fds <= baseline and exact == len(results)
    return Outcome(f"{sum(flown)} of {len(results)} launches flew (3 tries, a flood during each launcher's connect and one "
                   f"right before); {exact} equal their lockstep; floods of {min(made)}-{max(made)} connections; "
                   f"the agent's descriptors {baseline} before, {fds} after" + (f"; {failed[0]}" if failed else ""),
                   "nothing" if ok else "the runs that did not fly", ok)  # fmt: skip


CASES = [
    *[Case(f"kill-{n}", f"SIGKILL the {n} mid-run",
           "the run goes on unrecorded to its end, exit 0, a warning line" if n == "recorder" else
           "noticed within a second, the others stopped, exit 1 naming it; summary and recording kept",
           kill_node(n)) for n in ("plant", "plant_io", "mpc", "dmdc", "recorder")],  # fmt: skip
    *[Case(f"stop-{n}", f"SIGSTOP the {n} mid-run", "noticed after 1 s without progress, killed, named, exit 1",
           stop_node(n, None)) for n in ("plant", "plant_io", "mpc", "dmdc")],  # fmt: skip
    Case("stall-recorder", "SIGSTOP the recorder for 3 s", "nothing: a slow recorder catches up, exit 0",
         stop_node("recorder", 3.0)),
    Case("stop-recorder", "SIGSTOP the recorder for good", "given up after 10 s, the run flies on unrecorded, exit 0",
         stop_node("recorder", None)),
    Case("sigint", "SIGINT (Ctrl-C) to the launcher", "exit 130, summary, complete recording",
         signal_launcher(signal.SIGINT, 130)),
    Case("sigterm", "SIGTERM to the launcher", "exit 143, summary, complete recording",
         signal_launcher(signal.SIGTERM, 143)),
    Case("sighup", "SIGHUP (the terminal closed)", "as SIGTERM: exit 129, summary, complete recording",
         signal_launcher(signal.SIGHUP, 129)),
    Case("sigkill-launcher", "SIGKILL the launcher", "every node stops within a second, nothing left in /dev/shm",
         sigkill_launcher),
    Case("sigterm-start-up", "SIGTERM while the nodes start", "exit 143 and a summary saying so", sigterm_at_start_up),
    Case("sigterm-summary", "SIGTERM while the summary is built", "exit 143, the summary without the lockstep comparison",
         sigterm_in_summary),
    Case("intruder-same-user", "the run's own user, without its credentials, connects, subscribes to ** and "
         "sends full-deflection commands", "cannot connect: hears nothing, flies nothing",
         intruder(judge=judge_locked_out)),
    Case("intruder-tcp", "the same over --transport tcp", "cannot connect: hears nothing, flies nothing",
         intruder(judge=judge_locked_out, extra=("--transport", "tcp"))),
    Case("intruder-other-user", "another local user tries the same (TCP)", "cannot connect: hears nothing, flies nothing",
         intruder(judge=judge_locked_out, as_user=stranger_user, extra=("--transport", "tcp")), needs_root=True),
    Case("forged-commands", "stolen transport passwords, no message secret: forged commands",
         "joins, but every forged command is dropped and counted; the flight is untouched",
         intruder("--users", "{private}/zenoh-users", "--as", "recorder", judge=judge_forged("plant_io"))),
    Case("forged-model", "the same with a forged (wild) model", "dropped and counted by the MPC; flight untouched",
         intruder("--users", "{private}/zenoh-users", "--as", "recorder", "--forge", "model", node="mpc",
                  judge=judge_forged("mpc"))),
    Case("nan-commands", "an insider (the run's secret) sends NaN commands", "rejected where the plant takes them, "
         "reversion to the classical law, exit 3", intruder("--users", "{private}/zenoh-users", "--as", "recorder",
                                                           "--secret", "{private}", "--sign-as", "mpc", "--forge",
                                                           "nan-command", "--aim", "{out}/start.json", seconds=6.0,
                                                           judge=judge_nan)),
    Case("malformed-model", "an insider sends a model whose payload is []", "dropped and counted, the MPC lives",
         intruder("--users", "{private}/zenoh-users", "--as", "recorder", "--secret", "{private}", "--sign-as", "dmdc",
                  "--forge", "malformed-model", node="mpc", judge=judge_malformed("mpc"))),
    Case("malformed-event", "an insider sends an event [1, 2]", "dropped and counted, the recorder lives",
         intruder("--users", "{private}/zenoh-users", "--as", "dmdc", "--secret", "{private}", "--sign-as", "mpc",
                  "--forge", "malformed-event", node="recorder", judge=judge_malformed("recorder"))),
    Case("lost-frame", "one DMDc frame lost in transport (--fault lose-frame:2000)",
         "the model is discovered from the pairs left and flown; the loss reported", lost_frame),
    Case("agent-code-from-stranger", "another user reaches an --insecure agent's port and sends a launch carrying a "
         "task module of its own", "refused in one line without the agent key; no code of it runs, nothing starts",
         agent_code_from_stranger, needs_root=True),
    Case("agent-run-id-escape", "a launcher holding the agent key sends a run id that climbs out of the agent's work "
         "directory (../escaped)", "refused in one line naming the run id; nothing written outside", agent_run_id_escape),
    Case("agent-foreign-code", "a scenario whose task file the agent was not started to import (no --accept-code)",
         "the launcher refuses in one line, exit 2, before anything reaches the agent", agent_foreign_code),
    Case("agent-flood", "3 s of junk TCP connections at the agent's TLS port, while a launcher connects and right "
         "before one does (3 tries)", "every launch flies; the agent's descriptors come back", agent_flood),
    Case("disk-full-before", "a full disk before the start", "one line, exit 1, nothing in /dev/shm",
         full_disk(True), needs_root=True),
    Case("disk-full-during", "a disk that fills during the run", "one line, exit 1, the summary kept, nothing in /dev/shm",
         full_disk(False), needs_root=True),
]


def scrub(text: str, tmp: str) -> str:
    """No path of the machine it ran on in the table: the case's directory and the run's
    private directory by what they are."""
    import re

    text = str(text).replace(tmp, "<case dir>")
    return re.sub(r"/dev/shm/rt-[\w-]*", "<private dir>", text)


def markdown(rows: list[dict]) -> str:
    lines = ["| case | harm | expected | observed | lost | agrees | reproduce |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        cell = lambda text: str(text).replace("|", "\\|")  # noqa: E731
        lines.append(f"| {r['id']} | {cell(r['what'])} | {cell(r['expected'])} | {cell(r['observed'])} | "
                     f"{cell(r['lost'])} | {'yes' if r['ok'] else '**no**'} | `python tools/faults.py --case {r['id']}` |")
    return "\n".join(lines)


BEGIN, END = "<!-- faults table", "<!-- end of faults table -->"


def write_table(path: Path, table: str) -> None:
    """Into the marked place of a document (docs/faults.md), or as the whole file."""
    text = path.read_text() if path.exists() else ""
    if BEGIN in text and END in text:
        head = text[: text.index("\n", text.index(BEGIN)) + 1]
        tail = text[text.index(END) :]
        path.write_text(head + table + "\n" + tail)
    else:
        path.write_text(table + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", nargs="+", metavar="ID", help="only these cases (see --list)")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    parser.add_argument("--out", metavar="FILE", help="write the Markdown table to FILE (else print it)")
    parser.add_argument("--json", metavar="FILE", help="also write every row as JSON")
    args = parser.parse_args(argv)
    if args.list:
        for case in CASES:
            print(f"{case.id:<22} {case.what}")
        return 0
    chosen = [c for c in CASES if not args.case or c.id in args.case]
    unknown = set(args.case or ()) - {c.id for c in CASES}
    if unknown:
        print(f"faults.py: error: no case {sorted(unknown)[0]!r} (--list shows them)", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="rt-faults-") as tmp:
        for i, case in enumerate(chosen, 1):
            print(f"[{i}/{len(chosen)}] {case.id}: {case.what}", file=sys.stderr, flush=True)
            out = Path(tmp) / case.id
            try:
                if case.needs_root and os.geteuid() != 0:
                    raise PermissionError("needs root")
                outcome = case.action(out)
            except PermissionError as exc:
                outcome = Outcome(f"not run ({exc})", "-", True)
            except Exception as exc:  # noqa: BLE001 - a case that breaks is a row that says so
                outcome = Outcome(f"the case itself failed: {type(exc).__name__}: {exc}", "?", False)
            outcome.observed, outcome.lost = scrub(outcome.observed, tmp), scrub(outcome.lost, tmp)
            rows.append({"id": case.id, "what": case.what, "expected": case.expected, **outcome.__dict__})
            print(f"    {'ok' if outcome.ok else 'DISAGREES'}: {outcome.observed}", file=sys.stderr, flush=True)
    if shutil.which("userdel"):
        subprocess.run(["userdel", STRANGER], capture_output=True)
    table = markdown(rows)
    if args.out:
        write_table(Path(args.out), table)
    else:
        print(table)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
