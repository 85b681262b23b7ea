"""Tell a finished run's misses the machine's or ours again, from the files it left.

The run's cyclictest_beside.json (every stall cyclictest saw beside the tasks) and the
tasks' timing logs are all the attribution needs, so a run keeps its verdict up to date
with the code without being flown again. Rewrites summary.json and, for a soak, soak.json
and soak.md.

    python tools/reattribute_misses.py runs/soak-30m
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rt_target.apps import soak
from rt_target.witness.beside import beside_report
from rt_target.runtime.run_config import RunConfig


def reattribute(run_dir: Path) -> dict:
    config = RunConfig.load(run_dir / "run.json")
    seen = json.loads((run_dir / "cyclictest_beside.json").read_text())
    if "spike_end_ns" in seen:  # written when cyclictest stood beside the plant only
        seen = {str(config.nodes["plant"].cpu): seen}
    during = beside_report({int(cpu): s for cpu, s in seen.items()}, config)
    summary = json.loads((run_dir / "summary.json").read_text())
    summary.setdefault("cyclictest", {"cpu": config.nodes["plant"].cpu})["during"] = during
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if (run_dir / "soak.json").exists():
        report = json.loads((run_dir / "soak.json").read_text())
        report["cyclictest"] = summary["cyclictest"]
        report.setdefault("cores", summary.get("cores"))
        soak.write_report(report, run_dir)
    return during


if __name__ == "__main__":
    for arg in sys.argv[1:] or ["."]:
        for task, told in reattribute(Path(arg))["tasks"].items():
            print(f"{arg}: {task}: {told['miss_episodes']} miss episodes, {told['machine']} the machine's, {told['ours']} ours")
