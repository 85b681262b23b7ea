"""The CLI run in this process: what `rt-target ARGS` prints and returns, without the
second or two a new interpreter spends importing numpy, scipy, zenoh and rerun. The tests
of the console script itself (test_cli.py) still start a real process."""

import contextlib
import io
import subprocess

from rt_target.cli import main


def cli(*args) -> subprocess.CompletedProcess:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's own usage errors
            code = exc.code if isinstance(exc.code, int) else 2
    return subprocess.CompletedProcess(["rt-target", *args], code, out.getvalue(), err.getvalue())
