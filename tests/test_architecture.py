"""The layout holds: no layer imports one above it, and the runtime names no task.

Layers, lowest first (docs/architecture.md): the task interface and signals (rt_target.core);
the tasks' own packages (plant_node, then mpc_node and dmdc_node, which never import each
other); configuration (the scenario and its task graph); simulated time; transport; the
real-time runtime; reports; recording; the witness; the applications on top (the study,
the benchmarks, soak, recordings), and the command line above them all. Imports inside
functions count: a lazy import is a dependency all the same.
"""

import ast
import functools
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYERS = [
    ["rt_target.core"],
    ["plant_node"],
    ["mpc_node", "dmdc_node"],
    ["rt_target.config"],
    ["rt_target.sim"],
    ["rt_target.transport"],
    ["rt_target.runtime"],
    ["rt_target.reports"],
    ["rt_target.recording"],
    ["rt_target.witness"],
    ["rt_target.apps"],
    ["rt_target.cli", "rt_target.__main__"],
]
PACKAGES = ("rt_target", "plant_node", "mpc_node", "dmdc_node")
# The default graph's task names, and the plant's classical law's table.
TASK_NAMES = re.compile(r"\b(plant|mpc|dmdc|plant_io|claw)\b")
# Applications about the thesis's own system may name its tasks: they study it.
NAMING_ALLOWED = ("rt_target/apps/study/", "rt_target/apps/bench/")


def layer_of(module: str):
    for rank, names in enumerate(LAYERS):
        for name in names:
            if module == name or module.startswith(name + "."):
                return rank, name
    return None, None


@functools.cache
def modules() -> tuple:
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found.append((name, path, ast.parse(path.read_text(), str(path))))
    return tuple(found)


def imported(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from ((alias.name, node.lineno) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, node.lineno


def upward_imports(files) -> list[str]:
    found = []
    for name, path, tree in files:
        rank, own = layer_of(name)
        if rank is None:
            continue
        for target, line in imported(tree):
            other_rank, other = layer_of(target)
            if other_rank is not None and (other_rank > rank or (other_rank == rank and other != own)):
                found.append(f"{path.relative_to(ROOT)}:{line} imports {target}")
    return found


def test_every_module_has_a_layer():
    unplaced = [name for name, _, _ in modules() if name not in PACKAGES and layer_of(name)[0] is None]
    assert unplaced == []


def test_no_layer_imports_a_layer_above_it():
    assert upward_imports(modules()) == []


def test_the_layering_check_sees_an_upward_import():
    lower = ("rt_target.core.fake", Path(ROOT / "rt_target/core/fake.py"), ast.parse("def f():\n    from rt_target.cli import main\n"))
    side = ("mpc_node.fake", Path(ROOT / "mpc_node/fake.py"), ast.parse("from dmdc_node.task import DmdcTask\n"))
    ok = ("rt_target.cli", Path(ROOT / "rt_target/cli.py"), ast.parse("import rt_target.core.task\n"))
    assert len(upward_imports([lower, side, ok])) == 2


def docstrings(tree) -> set[int]:
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                found.add(id(first.value))
    return found


def task_names_in(files) -> list[str]:
    """String literals (not docstrings, not comments) naming a task of the default graph,
    and imports of a task's package, in the runtime's modules."""
    found = []
    for name, path, tree in files:
        rel = str(path.relative_to(ROOT))
        if not name.startswith("rt_target") or rel.startswith(NAMING_ALLOWED):
            continue
        docs = docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
                if TASK_NAMES.search(node.value):
                    found.append(f"{rel}:{node.lineno} {node.value[:60]!r}")
        for target, line in imported(tree):
            if target.split(".")[0] in ("plant_node", "mpc_node", "dmdc_node"):
                found.append(f"{rel}:{line} imports {target}")
    return found


def test_no_module_of_the_runtime_names_a_task_of_the_default_graph():
    """Only the graph's definition (the default scenario's [tasks.*], data) names them."""
    assert task_names_in(modules()) == []


def test_the_names_check_sees_a_task_named_in_code():
    fake = ast.parse('"""The plant, in a docstring, is fine."""\nKEY = f"/{prefix}/mpc/command"\nimport dmdc_node.task\n')
    found = task_names_in([("rt_target.runtime.fake", ROOT / "rt_target/runtime/fake.py", fake)])
    assert len(found) == 2
