"""The default run across hosts, against one host, on hosts made of namespaces (needs root):

    python tools/hosts_bench.py [--quick] [--out BENCHMARKS.md] [--json FILE]

Real runs of the built-in scenario (70 s; --quick: a 12 s one of the tests):
- one host: every task on host0 (unix sockets), the baseline;
- two hosts: the plant on host0, the MPC and the DMDc on host1 under `rt-target agent`,
  host1's CLOCK_MONOTONIC 5000 s ahead, mutual TLS over the namespaces' veth link;
- two hosts through a relay: the same, every link between them through
  tools/link_proxy.py on host2 (this kernel has no netem) with 0.2 ms one-way delay; then
  with 0.1 % loss as well. A TCP stream turns a loss into a wait for the retransmission,
  and everything behind it waits too: 5 ms when fast retransmit recovers it (a steady
  1 kHz stream brings the three duplicate ACKs within milliseconds), 200 ms when the
  retransmission timer must (Linux's minimum RTO; the worst case). Both are run;
- two hosts, cut: host1's cable pulled at the switch for 2 s in the middle of the
  control phase.

For each: the control phase against Table 5.6, the lockstep comparison, the commands
missing at their tick, the reversions, the clock offset found against the one set, and
the plant sample -> answering command delay (both stamps on the master's clock: the
plant's I/O process sends the sample and sees the command land). Prints the Markdown; with
--out, writes it as the "Across hosts" section of that file (rt-target bench keeps it when
it rewrites the rest).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT.parent))

from netns_hosts import Hosts, stop  # noqa: E402

SECTION_BEGIN = "<!-- across-hosts: tools/hosts_bench.py writes this section; rt-target bench keeps it -->"
SECTION_END = "<!-- /across-hosts -->"
OFFSET_S = 5000
SHORT = ROOT.parent / "tests" / "scenarios" / "short.toml"
LONGER = ROOT.parent / "tests" / "scenarios" / "longer_control.toml"  # over SHORT: 8 s of control
PORTS = {"a": 7450, "b": 7460}
AGENT_PORT = 7447
TLS_ROUND_TRIPS, TLS_REPEATS = 300, 3


def placement_text(a, b, reach: str | None = None) -> str:
    agent = f"{reach or b.address}:{AGENT_PORT}"
    via = f'reach = "{reach}"\n' if reach else ""
    # The relay's own threads cost ~75 us a crossing (tools/link_proxy.py), and the clock
    # exchange crosses it twice each way: its bound through the relay is ~1.1 ms, over the
    # default 1 ms. The relayed runs allow 3 ms, to run at all, and report what they found.
    allowance = "[hosts]\nmax_clock_uncertainty_us = 3000\n" if reach else ""
    return (f'{allowance}[hosts.a]\naddress = "{a.address}"\nports = {PORTS["a"]}\n{via}'
            f'[hosts.b]\naddress = "{b.address}"\nagent = "{agent}"\nports = {PORTS["b"]}\n{via}'
            '[tasks.mpc]\nhost = "b"\n[tasks.dmdc]\nhost = "b"\n')  # fmt: skip


def start_agent(host, tls: Path, work: Path) -> subprocess.Popen:
    agent = host.popen([sys.executable, "-m", "rt_target.cli", "agent", "--name", "b", "--listen",
                        f"{host.address}:{AGENT_PORT}", "--tls", str(tls), "--work", str(work)],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT.parent)  # fmt: skip
    line = agent.stdout.readline()
    if '"serving": true' not in line:
        raise SystemExit(f"hosts_bench: the agent did not start: {agent.stderr.read().strip()}")
    return agent


def start_relay(relay, a, b, delay_ms: float, loss: float, rto_ms: float) -> subprocess.Popen:
    pairs = [(PORTS["a"], a.address), (PORTS["b"], b.address), (PORTS["b"] + 1, b.address), (AGENT_PORT, b.address)]
    args = []
    for port, target in pairs:
        args += ["--listen", f"{relay.address}:{port}", "--target", f"{target}:{port}"]
    proxy = relay.popen([sys.executable, str(ROOT / "link_proxy.py"), *args, "--delay-ms", str(delay_ms),
                         "--loss", str(loss), "--rto-ms", str(rto_ms)], stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert "listening" in proxy.stdout.readline()
    return proxy


def run(host, out: Path, scenarios: list, tls: Path | None, during=None) -> dict:
    command = [sys.executable, "-m", "rt_target.cli", "run", "--out", str(out)]
    for s in scenarios:
        command += ["--scenario", str(s)]
    if tls is not None:
        command += ["--tls", str(tls)]
    proc = subprocess.Popen(host.command(command), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT.parent)  # fmt: skip
    if during is not None:
        during(out)
    stdout, stderr = proc.communicate(timeout=600)
    summary_path = out / "summary.json"
    if not summary_path.exists():
        raise SystemExit(f"hosts_bench: the run wrote no summary (exit {proc.returncode}): {stderr[-2000:]}")
    return {"exit": proc.returncode, "summary": json.loads(summary_path.read_text()), "dir": out}


def cut_at(hosts, host, at_s: float, seconds: float):
    def during(out: Path):
        deadline = time.monotonic() + 120
        while not (out / "start.json").exists():
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)
        t0_s = json.loads((out / "start.json").read_text())["t0_ns"] / 1e9  # the master's clock is ours
        time.sleep(max(0.0, t0_s + at_s - time.monotonic()))
        hosts.set_link(host, False)
        time.sleep(seconds)
        hosts.set_link(host, True)

    return during


def figures(result: dict, scenario) -> dict:
    from rt_target.apps.bench.realtime import end_to_end

    s = result["summary"]
    control, metrics = s.get("control") or {}, s.get("metrics") or {}
    clock = ((s.get("hosts") or {}).get("hosts", {}).get("b") or {}).get("clock_at_start")
    try:
        delay = end_to_end(result["dir"], scenario)["us"]["total"]
    except (OSError, KeyError, ValueError):
        delay = None
    return {
        "exit": result["exit"], "failure": s.get("failure"),
        "control_ok": control.get("ok"), "tau_r_s": metrics.get("tau_r_s"), "p_max_dps": metrics.get("p_max_dps"),
        "beta_max_deg": metrics.get("beta_max_deg"), "meets": metrics.get("meets"),
        "lockstep_match": s.get("lockstep_match"), "bit_identical": s.get("bit_identical"),
        "first_transfer_miss_tick": s.get("first_transfer_miss_tick"),
        "missing_commands": control.get("missing_commands"), "commands_due": control.get("commands_due"),
        "reversions": control.get("reversions"), "reengagements": control.get("reengagements"),
        "departure": control.get("departure"),
        "offset_error_us": None if clock is None else (clock["offset_ns"] - OFFSET_S * 1e9) / 1e3,
        "offset_bound_us": None if clock is None else clock["uncertainty_ns"] / 1e3,
        "sample_to_command_us": delay,
    }  # fmt: skip


def markdown(rows: dict, mode: str, tls_cost: dict | None = None) -> str:
    def num(v, fmt="{:.0f}"):
        return "—" if v is None else fmt.format(v)

    lines = [SECTION_BEGIN, "## 7. Across hosts", "",
             f"Generated by `sudo python tools/hosts_bench.py {mode}--out BENCHMARKS.md`: real runs of the "
             f"{'12 s test' if mode else 'built-in 70 s'} scenario on hosts made of network and time namespaces "
             f"(tools/netns_hosts.py), the plant on host0, the MPC and the DMDc on host1 ({OFFSET_S} s ahead on "
             "CLOCK_MONOTONIC) under `rt-target agent`, over mutual TLS. The relay is tools/link_proxy.py on "
             "host2 (user space: this kernel has no netem). Sample -> command: the plant's I/O process sends the "
             "sample and sees the answering command land, both on the master's clock; it is due 10 ms after.", "",
             "| run | sample -> command p50 / p99 / max (us) | commands missing | reversions | lockstep | "
             "Table 5.6 (tau_r s, abs p max deg/s, abs beta max deg) | offset found - set (bound), us |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, r in rows.items():
        d = r["sample_to_command_us"] or {}
        lock = ("bit for bit" if r["bit_identical"] else
                f"max diff {num(r['lockstep_match'], '{:.3g}')} (first transfer miss tick {r['first_transfer_miss_tick']})")  # fmt: skip
        meets = r["meets"] or {}
        table = (f"{num(r['tau_r_s'], '{:.3f}')} {'ok' if meets.get('tau_r') else 'FAILS'}, "
                 f"{num(r['p_max_dps'], '{:.1f}')} {'ok' if meets.get('p_max') else 'FAILS'}, "
                 f"{num(r['beta_max_deg'], '{:.2f}')} {'ok' if meets.get('beta') else 'FAILS'}")  # fmt: skip
        revs = ", ".join(f"{v['t_s']:.2f} s" for v in r["reversions"] or []) or "none"
        offset = "—" if r["offset_error_us"] is None else f"{r['offset_error_us']:+.0f} ({r['offset_bound_us']:.0f})"
        failure = f" FAILED: {r['failure']}" if r["failure"] else ""
        lines.append(f"| {name}{failure} | {num(d.get('p50'))} / {num(d.get('p99'))} / {num(d.get('max'))} | "
                     f"{r['missing_commands']} of {r['commands_due']} | {revs} | {lock} | {table} | {offset} |")  # fmt: skip
    if tls_cost:
        lines += ["", f"What TLS costs a message between host0 and host1 (zenoh round trips of the clock exchange, "
                      f"in the clear and on mutual TLS, {TLS_REPEATS} x {TLS_ROUND_TRIPS} each, interleaved): "
                      f"{tls_cost['tls_cost_us']:+.0f} us a message; median round trip {tls_cost['tcp']['median_us']:.0f} us "
                      f"in the clear, {tls_cost['tls']['median_us']:.0f} us on TLS (quickest {tls_cost['tcp']['best_us']:.0f} "
                      f"and {tls_cost['tls']['best_us']:.0f} us)."]  # fmt: skip
    lines += ["", SECTION_END]
    return "\n".join(lines) + "\n"


def write_section(path: Path, section: str) -> None:
    from rt_target.apps.bench.sections import write_section as write_kept

    write_kept(path, SECTION_BEGIN, SECTION_END, section)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a 12 s scenario of the tests instead of the 70 s one")
    parser.add_argument("--out", metavar="FILE", help="write the section into FILE (BENCHMARKS.md)")
    parser.add_argument("--json", metavar="FILE", help="also write every figure as JSON")
    args = parser.parse_args(argv)
    why = Hosts.available()
    if why:
        print(f"hosts_bench: {why}", file=sys.stderr)
        return 2
    from rt_target.config.scenario import load_scenario
    from rt_target.transport.tls import make_run_ca

    base = [SHORT, LONGER] if args.quick else []
    scenario = load_scenario([str(s) for s in base] or None)
    control_s = scenario.phases.validation_end_s
    cut_s = control_s + (scenario.phases.end_s - control_s) / 2 - 1.0
    work = Path(tempfile.mkdtemp(prefix="hosts-bench-"))
    rows = {}
    with Hosts.make([0, OFFSET_S, 0]) as hosts:
        a, b, relay = hosts.hosts
        tls = make_run_ca(work / "tls", {"a": [a.address, relay.address], "b": [b.address, relay.address]})
        direct = work / "direct.toml"
        direct.write_text(placement_text(a, b))
        relayed = work / "relayed.toml"
        relayed.write_text(placement_text(a, b, reach=relay.address))
        agent = start_agent(b, tls, work / "agent")
        try:
            plan = [
                ("one host", base, None, None, None),
                ("two hosts", base + [direct], tls, None, None),
                ("two hosts, relay: nothing added", base + [relayed], tls, (0.0, 0.0, 0.0), None),
                ("two hosts, relay: +0.2 ms one way", base + [relayed], tls, (0.2, 0.0, 0.0), None),
                ("two hosts, relay: +0.2 ms, 0.1 % loss, each recovered in 5 ms", base + [relayed], tls,
                 (0.2, 0.001, 5.0), None),
                ("two hosts, relay: +0.2 ms, 0.1 % loss, each a 200 ms timeout", base + [relayed], tls,
                 (0.2, 0.001, 200.0), None),
                (f"two hosts, cable cut {cut_s:.0f}-{cut_s + 2:.0f} s", base + [direct], tls, None,
                 cut_at(hosts, b, cut_s, 2.0)),
            ]  # fmt: skip
            for i, (name, layers, certs, link, during) in enumerate(plan):
                print(f"hosts_bench: {name} ...", file=sys.stderr, flush=True)
                proxy = start_relay(relay, a, b, *link) if link else None
                try:
                    result = run(a, work / f"run{i}", layers, certs, during)
                finally:
                    if proxy is not None:
                        stop(proxy)
                rows[name] = figures(result, scenario)
        finally:
            stop(agent)
        print("hosts_bench: what TLS costs a message between the hosts ...", file=sys.stderr, flush=True)
        from link_cost import compare

        tls_cost = compare(tls, TLS_ROUND_TRIPS, TLS_REPEATS, between=(a, b), names=("a", "b"))
    section = markdown(rows, "--quick " if args.quick else "", tls_cost)
    print(section)
    if args.out:
        write_section(Path(args.out), section)
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": rows, "tls_cost": tls_cost}, indent=2, default=str) + "\n")
    failed = [name for name, r in rows.items() if r["failure"]]
    if failed:
        print(f"hosts_bench: {len(failed)} run(s) failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
