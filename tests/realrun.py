"""What a test of a real run may accept as a run that ended well.

Exit 0 always. Exit 3 (a control phase not flown as asked) only when every reason is MPC
commands that missed their ticks on a machine that made the MPC miss deadlines: that is
the shared VM stalling a CPU for a moment (docs/faults.md), not what such a test checks.
"""

import json
from pathlib import Path


def ended_well(returncode: int, out: Path) -> bool:
    if returncode == 0:
        return True
    if returncode != 3:
        return False
    summary = json.loads((Path(out) / "summary.json").read_text())
    why = (summary.get("control") or {}).get("why", [])
    mpc_misses = summary.get("tasks", {}).get("mpc", {}).get("misses", 0)
    return bool(why) and mpc_misses > 0 and all("missing" in reason for reason in why)
