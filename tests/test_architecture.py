"""The code's habits, checked on its syntax trees: layers, the planner registry, small functions.

docs/architecture.md explains the layer order; a new package gets a layer here and there.
"""

from __future__ import annotations

import ast
import inspect
import re
import typing
from pathlib import Path

import pytest

import activehof
from activehof.planning.registry import REGISTRY

PACKAGE = Path(activehof.__file__).parent

LAYERS: list[set[str]] = [
    {"io", "configs", "schema", "memory", "registries"},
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


def _option_fields(kind: type, prefix: str = "") -> list[tuple[str, bool]]:
    """(dotted name, is an ``option()`` field) of every leaf field of an options dataclass."""
    import dataclasses

    hints = typing.get_type_hints(kind)
    out = []
    for f in dataclasses.fields(kind):
        if dataclasses.is_dataclass(hints[f.name]):
            out += _option_fields(hints[f.name], f"{prefix}{f.name}.")
        else:
            out.append((prefix + f.name, "help" in f.metadata))
    return out


def test_every_planner_names_typed_options_and_the_episode_settings_hold_none():
    """A planner's options are a frozen PlannerOptions dataclass named by its spec, every field
    an ``option()`` (help for the CLI, a Literal or bounds checked on construction); the CLI's
    planner flags are derived from them without a clash (planning/options.py). EpisodeSettings
    keeps the episode's own fields only: none of them is a planner option."""
    import dataclasses

    from activehof.cli.episode_args import planner_flags
    from activehof.configs import flat_options
    from activehof.planning.episode import EpisodeSettings
    from activehof.planning.options import PlannerOptions

    wrong = []
    for spec in REGISTRY.values():
        kind = type(spec.options)
        if not (isinstance(spec.options, PlannerOptions)
                and kind.__dataclass_params__.frozen):  # type: ignore[attr-defined]
            wrong.append(f"{spec.name}: options {kind.__name__} is not a frozen PlannerOptions")
        wrong += [f"{spec.name}: {kind.__name__}.{name} is not an option()"
                  for name, is_option in _option_fields(kind) if not is_option]
    assert not wrong, "\n".join(wrong)
    planner_names = set(planner_flags()) | {
        part for spec in REGISTRY.values() for o in flat_options(type(spec.options))
        for part in (o.name, *o.path)}
    episode = {f.name for f in dataclasses.fields(EpisodeSettings)}
    both = episode & planner_names
    assert not both, f"planner options in EpisodeSettings: {sorted(both)}"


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


EXPERIMENT_MODULES = {"coverage", "entropy", "multiview", "novel_class", "robot", "stopping"}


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


VISIBILITY_DISPATCH = Path("geometry", "visibility", "methods.py")


def _names_a_visibility_method(node: ast.AST) -> bool:
    from activehof.geometry.visibility import VisibilityMethod

    names = typing.get_args(VisibilityMethod)
    if isinstance(node, ast.Constant):
        return node.value in names
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return any(_names_a_visibility_method(e) for e in node.elts)
    # `x in get_args(PointVisibility)`: a membership test of the method Literals
    return isinstance(node, ast.Call) and "Visibility" in ast.unparse(node)


def test_the_visibility_method_is_dispatched_in_one_module():
    """Only geometry/visibility/methods.py turns a method's name ("fast", "hpr", "exact") into
    its function: no `method == "hpr"`, `visibility in ("fast", "hpr")` or name-keyed table
    elsewhere; the others call make_visibility / point_visibility / check_point_method."""
    wrong = []
    for _, path, tree in modules():
        if path.relative_to(PACKAGE) == VISIBILITY_DISPATCH:
            continue
        for node in ast.walk(tree):
            hit = False
            if isinstance(node, ast.Compare) and any(
                    isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) for op in node.ops):
                hit = any(_names_a_visibility_method(s) for s in [node.left, *node.comparators])
            elif isinstance(node, ast.Dict):
                hit = sum(_names_a_visibility_method(k) for k in node.keys if k) >= 2
            if hit:
                wrong.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {ast.unparse(node)}")
    assert not wrong, "visibility dispatch outside geometry/visibility/methods.py:\n" + "\n".join(
        wrong)


_TRANSFORM_NAME = re.compile(r"pose|_to_|transform|extrinsic|c2w|w2c", re.IGNORECASE)


def _is_rigid_inverse(node: ast.AST) -> bool:
    """``np.linalg.inv(<a pose or transform>)`` or the hand-written ``-R.T @ t`` of a rotation
    (``R`` a ``[:3, :3]`` block or named r / rot / rotation)."""
    if (isinstance(node, ast.Call) and ast.unparse(node.func).endswith("linalg.inv")
            and node.args and _TRANSFORM_NAME.search(ast.unparse(node.args[0]))):
        return True
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
        left = node.left.operand if isinstance(node.left, ast.UnaryOp) and isinstance(
            node.left.op, ast.USub) else None
        if isinstance(left, ast.Attribute) and left.attr == "T":
            base = ast.unparse(left.value)
            return ":3, :3" in base or base in ("r", "rot", "rotation")
    return False


def test_one_rigid_inverse():
    """A rigid transform is inverted by geometry.camera.invert_rigid (exact in R^T, batched),
    never by np.linalg.inv or by hand outside geometry."""
    wrong = []
    for top, path, tree in modules():
        if top == "geometry":
            continue
        wrong += [f"{path.relative_to(PACKAGE)}:{node.lineno}: {ast.unparse(node)}"
                  for node in ast.walk(tree) if _is_rigid_inverse(node)]
    assert not wrong, "rigid inverses outside geometry (use invert_rigid):\n" + "\n".join(wrong)


def test_the_rigid_inverse_check_sees_the_old_copies():
    """The check above knows the three copies that it replaced."""
    for source in ("np.linalg.inv(object_to_base)", "rigid(r.T, -r.T @ t)",
                   "-pose[:3, :3].T @ pose[:3, 3]"):
        assert any(_is_rigid_inverse(n) for n in ast.walk(ast.parse(source))), source
    assert not any(_is_rigid_inverse(n) for n in ast.walk(ast.parse("-jac.T @ err")))


def _names_compared(tree: ast.Module, names: set[str], about: tuple[str, ...]) -> list[ast.AST]:
    """Comparisons of something called ``about`` with a string constant of ``names``."""
    hits: list[ast.AST] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare) and any(a in ast.unparse(node) for a in about):
            sides = [node.left, *node.comparators]
            consts = [s for s in sides if isinstance(s, ast.Constant)] + [
                e for s in sides if isinstance(s, (ast.Tuple, ast.List, ast.Set))
                for e in s.elts if isinstance(e, ast.Constant)]
            if any(c.value in names for c in consts):
                hits.append(node)
    return hits


def test_experiments_and_capture_formats_are_found_through_their_registries():
    """An experiment is an ExperimentSpec of experiments.registry, a capture format a
    FormatSpec of captures.formats: nothing maps their names to modules or readers by hand,
    compares their names, or imports an experiment module by name (importlib)."""
    from activehof.captures.formats import FORMATS
    from activehof.experiments.registry import EXPERIMENTS

    wrong = []
    for _, path, tree in modules():
        rel = str(path.relative_to(PACKAGE))
        hits = _names_compared(tree, set(EXPERIMENTS), ("experiment",)) + _names_compared(
            tree, set(FORMATS), ("format", "fmt"))
        hits += [node for node in ast.walk(tree) if isinstance(node, ast.Constant)
                 and isinstance(node.value, str)
                 and node.value.startswith("activehof.experiments.")
                 and node.value.split(".")[2] in EXPERIMENT_MODULES]
        wrong += [f"{rel}:{node.lineno}: {ast.unparse(node)}" for node in hits]
    assert not wrong, "experiments or formats told apart by name:\n" + "\n".join(wrong)


def test_the_cli_offers_exactly_the_registered_experiments_and_formats():
    from activehof.captures.formats import FORMATS
    from activehof.cli import build_parser
    from activehof.experiments.registry import EXPERIMENTS

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, __import__("argparse")
                                                                 ._SubParsersAction)).choices
    names = next(a for a in commands["experiment"]._actions
                 if a.dest == "experiment").choices
    assert list(names) == [*EXPERIMENTS, "report"]
    fmt = next(a for a in commands["import"]._actions if a.dest == "format")
    assert list(fmt.choices) == list(FORMATS)


def test_unit_results_are_typed_not_probed_by_key():
    """Unit params and results are dataclasses (experiments.records): no ``"error" in r``,
    ``r.get("error")`` or ``u.params["planner"]``; a failed unit is a UnitFailure."""
    wrong = []
    for top, path, tree in modules():
        if top not in ("experiments", "cli"):  # where sweeps run and are read
            continue
        # results.csv's rows are plain dicts with an "error" column: reading them is fine.
        rows = {id(n) for c in ast.walk(tree) if isinstance(c, (ast.ListComp, ast.DictComp,
                                                                ast.SetComp, ast.GeneratorExp))
                and any(isinstance(g.iter, ast.Name) and g.iter.id == "rows"
                        for g in c.generators) for n in ast.walk(c)}
        for node in ast.walk(tree):
            if id(node) in rows:
                continue
            hit = (isinstance(node, ast.Compare) and isinstance(node.left, ast.Constant)
                   and node.left.value == "error"
                   and any(isinstance(op, (ast.In, ast.NotIn)) for op in node.ops))
            hit |= (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "get" and node.args
                    and isinstance(node.args[0], ast.Constant) and node.args[0].value == "error")
            hit |= (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute)
                    and node.value.attr == "params")
            if hit:
                wrong.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {ast.unparse(node)}")
    assert not wrong, "string-keyed unit results or params:\n" + "\n".join(wrong)


PLANNER_NAMES = {"CoveragePlanner", "Planner", "MotionAwarePlanner"}


def test_choice_rules_get_a_context_never_the_planner():
    """A choice rule reads the planner's state only through the ChoiceContext it is handed
    (planning/choice.py): every ``choose`` of a class in planning/ takes (self, context:
    ChoiceContext), and no module that defines one imports the planner."""
    wrong, rules = [], 0
    for _, path, tree in modules():
        if "planning" not in path.relative_to(PACKAGE).parts:
            continue
        where = path.relative_to(PACKAGE)
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
            for fn in cls.body:
                if not (isinstance(fn, ast.FunctionDef) and fn.name == "choose"):
                    continue
                rules += 1
                args = fn.args
                names = [a.arg for a in args.args]
                note = ast.unparse(args.args[1].annotation) if len(args.args) == 2 and \
                    args.args[1].annotation else ""
                if names != ["self", "context"] or note != "ChoiceContext" or \
                        args.vararg or args.kwarg or args.kwonlyargs:
                    wrong.append(f"{where}:{fn.lineno} {cls.name}.choose{ast.unparse(args)}")
                for node in ast.walk(fn):
                    if isinstance(node, ast.Name) and node.id in PLANNER_NAMES:
                        wrong.append(f"{where}:{node.lineno} {cls.name}.choose uses {node.id}")
        if any(isinstance(n, ast.FunctionDef) and n.name == "choose" for n in ast.walk(tree)):
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and (
                        node.module == "activehof.planning.greedy"
                        or any(a.name in PLANNER_NAMES for a in node.names)):
                    wrong.append(f"{where}:{node.lineno} a choice rule's module imports "
                                 f"{node.module}")
    assert rules >= 3, "no choice rules found: has planning/choice.py moved?"
    assert not wrong, "\n".join(wrong)
