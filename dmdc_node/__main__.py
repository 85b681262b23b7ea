"""`python -m dmdc_node --config RUN.json`: the DMDc process of a real-time run."""

import argparse
import sys

from dmdc_node.node import run

parser = argparse.ArgumentParser(prog="python -m dmdc_node", description=__doc__)
parser.add_argument("--config", required=True, help="run configuration written by the launcher")
sys.exit(run(parser.parse_args().config))
