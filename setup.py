"""The build as pyproject.toml declares it, plus the commit it is built from, written into
the package: an installed wheel has no .git for `rt-target --version` to ask. An sdist
carries the file too, so a wheel built from it names the same commit
(rt_target/reports/provenance.py, `write_build_commit`)."""

import importlib.util
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

ROOT = Path(__file__).resolve().parent


def _provenance():
    """rt_target/reports/provenance.py on its own (standard library only): the package's
    dependencies are not installed in the build's environment."""
    spec = importlib.util.spec_from_file_location("_rt_target_provenance", ROOT / "rt_target" / "reports" / "provenance.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class BuildPy(build_py):
    def run(self):
        super().run()
        if not self.editable_mode:  # an editable install is its checkout: git answers at run time
            _provenance().write_build_commit(Path(self.build_lib) / "rt_target", ROOT)


class Sdist(sdist):
    def make_release_tree(self, base_dir, files):
        super().make_release_tree(base_dir, files)
        _provenance().write_build_commit(Path(base_dir) / "rt_target", ROOT)


setup(cmdclass={"build_py": BuildPy, "sdist": Sdist})
