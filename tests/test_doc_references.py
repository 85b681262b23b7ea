"""Every repository file and every module (module.attribute) the docs name exists.

Scanned: docs/*.md, README.md, BENCHMARKS.md, the examples' READMEs, and the docstrings and
comments of every Python file of the packages, the examples, the tools and the tests.
Named there:
- a path under one of the repository's own folders (`rt_target/core/task.py`,
  `docs/study/sampling.png`) or under a folder beside the text (`study/sampling.png` in
  docs/study.md), or a `.py` file anywhere with a folder in its name
  (`apps/study/change.py`, found under one of the packages, beside the text or from the
  root);
- a dotted name that starts with one of the packages (`rt_target.sim.engine.simulate`,
  `plant_node.linearize.trim_linearization`), or a path with an attribute
  (`rt_target/core/modes.label_modes`, `examples/lqr/lqr.py:LqrTask`): the longest module
  prefix is imported and the rest looked up on it.
A name that does not resolve fails the test with its file and line.
"""

import ast
import functools
import importlib
import importlib.util
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("rt_target", "plant_node", "mpc_node", "dmdc_node")
FOLDERS = (*PACKAGES, "examples", "tests", "tools", "docs")
SOURCE_DIRS = (*PACKAGES, "examples", "tools", "tests")

# A path: word characters, dots and dashes in segments joined by "/", the last with a suffix
# (or a trailing "/": a folder); optionally ":Name" or ".name" after a .py-less module path.
PATH = re.compile(r"(?<![\w./:-])((?:[A-Za-z_][\w.-]*/)+[\w.-]*)(:\w+(?:\.\w+)*)?")
DOTTED = re.compile(r"(?<![\w./])((?:%s)(?:\.\w+)+)" % "|".join(PACKAGES))
SUFFIXES = (".py", ".md", ".toml", ".c", ".png", ".json", ".txt")


@functools.cache
def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def dotted_problem(name: str) -> str | None:
    """Why `name` (a module, or module.attribute...) does not resolve, or None."""
    name = name.rstrip(".")
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        module = ".".join(parts[:cut])
        if _importable(module):
            break
    else:
        return f"no module {parts[0]}"
    obj = importlib.import_module(module)
    for i, attribute in enumerate(parts[cut:], start=cut):
        if not hasattr(obj, attribute):
            return f"{'.'.join(parts[:i])} has no {attribute}"
        obj = getattr(obj, attribute)
    return None


def _module_of(path: Path) -> str | None:
    """The dotted module of a repository .py file, or None outside the packages and examples."""
    rel = path.relative_to(ROOT).with_suffix("")
    if rel.parts[0] in PACKAGES:
        return ".".join(rel.parts[:-1] if rel.parts[-1] == "__init__" else rel.parts)
    return None


def _attribute_problem(path: Path, attributes: str) -> str | None:
    module = _module_of(path)
    if module is not None:
        return dotted_problem(f"{module}.{attributes}")
    # A file outside the packages (an example's factory, a tool): its definitions, read, not run.
    body = ast.parse(path.read_text()).body
    for attribute in attributes.split("."):
        names = {}
        for node in body:
            if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                names[node.name] = node.body if isinstance(node, ast.ClassDef) else []
            elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                    if isinstance(target, ast.Name):
                        names[target.id] = []
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                names.update({(a.asname or a.name).split(".")[0]: [] for a in node.names})
        if attribute not in names:
            return f"{path.relative_to(ROOT)} defines no {attribute}"
        body = names[attribute]
    return None


def path_problem(token: str, attribute: str | None, beside: Path) -> str | None:
    """Why the path `token` (with ":attribute") named in a file of folder `beside` does not
    resolve, or None; also None for a path that is not the repository's (runs/RUN/run.mcap)."""
    first = token.split("/", 1)[0]
    own = first in FOLDERS or (beside / first).is_dir()  # docs/study.md's study/sampling.png
    bases = [ROOT, beside, *(ROOT / p for p in PACKAGES)]
    if own or token.endswith(".py"):
        candidates = [token]
        if attribute is None and not token.endswith(SUFFIXES) and not token.endswith("/") and "." in token.rsplit("/", 1)[-1]:
            head, _, tail = token.rpartition(".")  # rt_target/core/modes.label_modes
            candidates.append((f"{head}.py", tail))
        for candidate in candidates:
            name, attr = candidate if isinstance(candidate, tuple) else (candidate, attribute and attribute[1:])
            for base in bases:
                found = base / name
                if found.exists():
                    if attr:
                        return _attribute_problem(found, attr) if found.suffix == ".py" else f"{name} is not a module"
                    return None
        return f"no file {token}"
    return None  # a path of the user's machine or of a run (runs/RUN/run.mcap): not the repository's


def references(text: str, first_line: int = 1):
    """(line, kind, name) of every repository path and dotted name in `text`."""
    for offset, line in enumerate(text.splitlines()):
        for match in PATH.finditer(line):
            if "://" in line[max(0, match.start() - 8) : match.start() + 3]:
                continue  # a URL
            yield first_line + offset, "path", match.group(1).rstrip(".,;"), match.group(2)
        for match in DOTTED.finditer(line):
            if line[match.end() : match.end() + 1] == "/":
                continue
            yield first_line + offset, "dotted", match.group(1).rstrip("."), None


def problems_in(text: str, where: Path, first_line: int = 1) -> list[str]:
    out = []
    for line, kind, name, attribute in references(text, first_line):
        if kind == "path":
            problem = path_problem(name, attribute, where.parent)
        else:
            problem = dotted_problem(name)
        if problem:
            out.append(f"{where.relative_to(ROOT)}:{line}: {name}{attribute or ''}: {problem}")
    return out


def python_texts(source: str):
    """(first line, text) of each docstring and comment of a Python source."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):  # fmt: skip
                yield body[0].lineno, body[0].value.value
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            yield token.start[0], token.string


def documents() -> list[Path]:
    found = [ROOT / "README.md", ROOT / "BENCHMARKS.md", *sorted((ROOT / "docs").rglob("*.md")),
             *sorted((ROOT / "examples").glob("*/README.md"))]  # fmt: skip
    return [p for p in found if p.is_file()]


def sources() -> list[Path]:
    return [p for d in SOURCE_DIRS for p in sorted((ROOT / d).rglob("*.py"))]


def test_every_path_and_module_named_in_the_docs_exists():
    bad = [problem for doc in documents() for problem in problems_in(doc.read_text(), doc)]
    assert not bad, "\n".join(bad)


def test_every_path_and_module_named_in_docstrings_and_comments_exists():
    bad = [problem for path in sources() for line, text in python_texts(path.read_text())
           for problem in problems_in(text, path, line)]  # fmt: skip
    assert not bad, "\n".join(bad)


PLANTED = """\
![a figure](study/no_such.png) beside docs/study.md; the clock's contract (`rt_target.runtime.clock`), the filter (dmdc_node/estimator.py),
`rt_target.lockstep.simulate`, the mode labels (`dmdc_node/modes.py`), `apps/study/segments.py`,
`rt_target/study/linear_margins.py`, `plant_node.linearize.no_such_function`,
`rt_target/core/modes.no_such_name`, `examples/lqr/lqr.py:NoSuchTask`, docs/images/none.png.
"""

GOOD = """\
`rt_target.sim.engine.simulate`, `plant_node/linearize.py`, `apps/study/change.py`,
`rt_target/core/modes.label_modes`, `plant_node.linearize.trim_linearization`,
`examples/lqr/lqr.py`, docs/images/live.png, `runs/RUN/run.mcap`, `DIR/summary.json`,
https://example.org/a/b.py, `rt_target/config/scenarios/default.toml`, ![a figure](study/sampling.png).
"""


def test_a_planted_bad_reference_is_found_and_a_good_one_is_not():
    where = ROOT / "docs" / "planted.md"
    found = problems_in(PLANTED, where)
    for name in ("rt_target.runtime.clock", "dmdc_node/estimator.py", "rt_target.lockstep.simulate",
                 "dmdc_node/modes.py", "apps/study/segments.py", "rt_target/study/linear_margins.py",
                 "plant_node.linearize.no_such_function", "rt_target/core/modes.no_such_name",
                 "examples/lqr/lqr.py:NoSuchTask", "docs/images/none.png", "study/no_such.png"):  # fmt: skip
        assert any(f": {name}:" in line for line in found), (name, found)
    assert problems_in(GOOD, where) == []


@pytest.mark.parametrize("source, name", [('"""The contract (`rt_target.runtime.clock`)."""\n', "rt_target.runtime.clock"),
                                          ("x = 1  # see dmdc_node/modes.py\n", "dmdc_node/modes.py")])
def test_a_planted_bad_reference_in_a_docstring_or_comment_is_found(source, name):
    planted = ROOT / "tests" / "planted.py"
    found = [problem for line, text in python_texts(source) for problem in problems_in(text, planted, line)]
    assert found == [f"tests/planted.py:1: {name}: " + found[0].split(f"{name}: ", 1)[1]] if found else found, found
    assert len(found) == 1
