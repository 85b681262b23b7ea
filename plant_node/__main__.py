"""`python -m plant_node --config RUN.json`: the plant process of a real-time run."""

import argparse
import sys

from plant_node.node import run

parser = argparse.ArgumentParser(prog="python -m plant_node", description=__doc__)
parser.add_argument("--config", required=True, help="run configuration written by the launcher")
sys.exit(run(parser.parse_args().config))
