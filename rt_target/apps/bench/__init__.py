"""`rt-target bench`: what the target costs on this machine and how the cost grows.

One module per family of figures (mpc, dmdc, plant, transport, realtime), the suite that
runs them in order (suite.py), and the table and Markdown they print (report.py).
"""


class BenchError(RuntimeError):
    """A part of the suite could not measure (a run failed, a child process died); the
    message says which and why."""
