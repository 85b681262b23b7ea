"""`python -m rt_target.recording --config RUN.json`: the recorder process of a real-time run."""

import argparse
import sys

from rt_target.recording.recorder import run

parser = argparse.ArgumentParser(prog="python -m rt_target.recording", description=__doc__)
parser.add_argument("--config", required=True, help="run configuration written by the launcher")
sys.exit(run(parser.parse_args().config))
