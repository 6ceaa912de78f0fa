"""The code's habits, checked on its syntax trees: layers, the planner registry, small functions.

docs/architecture.md explains the layer order; a new package gets a layer here and there.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

import activehof
from activehof.planning.registry import REGISTRY

PACKAGE = Path(activehof.__file__).parent

LAYERS: list[set[str]] = [
    {"io", "configs", "schema", "memory"},
    {"plotting", "workers", "geometry", "outdir"},
    {"objects"},
    {"capture"},
    {"reconstruction"},
    {"data"},
    {"model"},
    {"planning"},
    {"robot", "viz"},
    {"captures", "serve"},
    {"experiments", "client"},
    {"cli", "__init__", "__main__"},
]
"""Bottom to top: a module may import from its own package and from packages of lower layers
only (never from a higher layer, nor from another package of its own layer)."""

MAX_FUNCTION_LINES = 80


def modules() -> list[tuple[str, Path, ast.Module]]:
    """(top-level package or module name, path, syntax tree) of every module of activehof."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        top = path.relative_to(PACKAGE).with_suffix("").parts[0]
        out.append((top, path, ast.parse(path.read_text(), str(path))))
    return out


def imported_packages(tree: ast.Module) -> set[str]:
    """activehof packages a module imports, at the top or inside functions."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n.split(".")[1] for n in names if n.startswith("activehof.")}


def layer_of(package: str) -> int:
    for i, layer in enumerate(LAYERS):
        if package in layer:
            return i
    raise AssertionError(f"package activehof.{package} has no layer in tests/test_architecture.py")


def test_imports_only_go_down_the_layers():
    wrong = []
    for top, path, tree in modules():
        for target in imported_packages(tree) - {top}:
            if layer_of(target) >= layer_of(top):
                wrong.append(f"{path.relative_to(PACKAGE)} imports activehof.{target}")
    assert not wrong, "imports that run up (or across) a layer:\n" + "\n".join(wrong)


def _planner_name(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and isinstance(node.value, str) and (
        node.value in REGISTRY or node.value.rstrip("-") == "active-hof")


def test_planners_are_told_apart_by_the_registry_not_by_name():
    """No `== "set-cover"`, `in ("info-gain", ...)` or `.startswith("active-hof")` outside the
    registry: what a planner needs or does is a field of its PlannerSpec."""
    wrong = []
    for _, path, tree in modules():
        if path.name == "registry.py":
            continue
        for node in ast.walk(tree):
            hit = False
            # Only comparisons of something called a planner ("uniform" is also a sampler).
            if isinstance(node, ast.Compare) and "planner" in ast.unparse(node):
                sides = [node.left, *node.comparators]
                hit = any(_planner_name(s) for s in sides) or any(
                    isinstance(s, (ast.Tuple, ast.List, ast.Set))
                    and any(_planner_name(e) for e in s.elts) for s in sides)
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                  and node.func.attr in ("startswith", "endswith")):
                hit = any(_planner_name(a) for a in node.args)
            if hit:
                wrong.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {ast.unparse(node)}")
    assert not wrong, "planner-name comparisons:\n" + "\n".join(wrong)


def test_no_attribute_probing_of_planners():
    """Optional planner capabilities are protocols (planning/base.py, planning/belief.py)."""
    wrong = []
    for _, path, tree in modules():
        for node in ast.walk(tree):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in ("hasattr", "getattr") and node.args
                    and "planner" in ast.unparse(node.args[0])):
                wrong.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {ast.unparse(node)}")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("function", ["activehof.planning.scene.plan",
                                      "activehof.planning.episode.run_episode",
                                      "activehof.planning.registry.make_planner"])
def test_episode_entry_points_take_few_parameters(function):
    module, name = function.rsplit(".", 1)
    fn = getattr(__import__(module, fromlist=[name]), name)
    assert len(inspect.signature(fn).parameters) <= 5


def _is_numba_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any("numba" in ast.unparse(d) for d in node.decorator_list)


def test_functions_are_short():
    long = []
    for _, path, tree in modules():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not _is_numba_kernel(
                    node):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name}: "
                                f"{lines} lines")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(long)


def test_the_docs_planner_table_is_the_registry():
    from activehof.planning.registry import planner_table

    docs = Path(__file__).resolve().parents[1] / "docs" / "planning.md"
    assert planner_table() in docs.read_text(), (
        "docs/planning.md's planner table differs from the registry; paste "
        "activehof.planning.registry.planner_table() there")


EXPERIMENT_MODULES = {"coverage", "entropy", "multiview", "novel_class", "robot"}


def test_experiments_do_not_import_each_other():
    """What two experiments share lives in experiments/common.py, episodes.py or
    reconstructions.py, never in another experiment."""
    wrong = []
    for path in sorted((PACKAGE / "experiments").glob("*.py")):
        if path.stem not in EXPERIMENT_MODULES:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([node.module] if isinstance(node, ast.ImportFrom) and node.module
                     else [a.name for a in getattr(node, "names", [])]
                     if isinstance(node, ast.Import) else [])
            if isinstance(node, ast.ImportFrom) and node.module == "activehof.experiments":
                names = [f"activehof.experiments.{a.name}" for a in node.names]
            for name in names:
                other = name.split(".")[2] if name.startswith("activehof.experiments.") else ""
                if other in EXPERIMENT_MODULES - {path.stem}:
                    wrong.append(f"experiments/{path.name} imports {name}")
    assert not wrong, "\n".join(wrong)
