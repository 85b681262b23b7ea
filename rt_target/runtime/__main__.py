"""`python -m rt_target.runtime --config RUN.json --node NAME`: one node of a real-time run.

The launcher starts one such process per task of the graph (the clock task's loop, or the
loop of any other task), and one for the clock task's I/O; the node's role is in the
run's configuration (rt_target.runtime.run_config).
"""

import argparse
import sys

from rt_target.runtime.run_config import RunConfig

parser = argparse.ArgumentParser(prog="python -m rt_target.runtime", description=__doc__.splitlines()[0])
parser.add_argument("--config", required=True, help="run configuration written by the launcher")
parser.add_argument("--node", required=True, help="the node to run (a task's name, or the clock task's I/O)")
args = parser.parse_args()
role = RunConfig.load(args.config).nodes[args.node].role
if role == "clock":
    from rt_target.runtime.clock_node import run
elif role == "clock_io":
    from rt_target.runtime.clock_io import run
elif role == "task":
    from rt_target.runtime.task_node import run
else:
    sys.exit(f"python -m rt_target.runtime: node {args.node!r} has role {role!r}: not a runtime node")
sys.exit(run(args.node, args.config))
