"""Sample sent -> command in the plant's slot, split into its parts, for finished runs of
the default graph (the split `rt-target bench` reports, for any run directory).

    python tools/end_to_end.py RUN_DIR [RUN_DIR ...]

Prints per run: the commands that answered, the plant ticks they had to spare, and p50 /
p99 of each part (us): sample sent -> MPC release, release -> wake-up, wake-up -> work start
(waiting for the sample), work start -> command in the slot, the MPC's TET.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rt_target.apps.bench.realtime import end_to_end  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR", help="a finished run's directory")
    args = parser.parse_args(argv)
    scenario = load_scenario(None)
    for run in args.runs:
        e = end_to_end(Path(run), scenario)
        spare = e["ticks_to_spare"]
        print(f"{run}: {e['commands']} commands, ticks to spare min {spare['min']} p50 {spare['p50']}, MPC offset "
              f"{e['mpc_offset_us']:g} us")  # fmt: skip
        for part, figures in e["us"].items():
            if figures.get("p50") is not None:
                print(f"  {part:<30}p50 {figures['p50']:>8.1f}  p99 {figures['p99']:>8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
