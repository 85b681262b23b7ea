"""`python -m mpc_node --config RUN.json`: the MPC process of a real-time run."""

import argparse
import sys

from mpc_node.node import run

parser = argparse.ArgumentParser(prog="python -m mpc_node", description=__doc__)
parser.add_argument("--config", required=True, help="run configuration written by the launcher")
sys.exit(run(parser.parse_args().config))
