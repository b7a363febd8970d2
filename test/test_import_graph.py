"""The package's import graph (every import that can run, read with ast) has no cycle, and
nothing outside uavjam_ros/nodes/ imports from it (issue 15 item 3: arrows only downward).

On 438f540 the graph had scenario -> prior -> region -> scenario, hidden by function-level
imports; `test_no_import_cycle` fails there."""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "uavjam_ros"

#: What `uavjam evaluate PLAN` must not import (issue 17 item 2: it is >= 10x faster than on
#: 438f540, and Python start-up and imports are a large share of what is left): the solver's
#: and the other commands' libraries and modules.
EVALUATE_NEVER_IMPORTS = (
    "scipy", "yaml", "matplotlib", "cvxpy", "clarabel", "pymavlink", "dask", "rclpy",
    "uavjam_ros.solver", "uavjam_ros.conic", "uavjam_ros.planning", "uavjam_ros.bound",
    "uavjam_ros.bag", "uavjam_ros.flown", "uavjam_ros.mavlink", "uavjam_ros.nodes",
    "uavjam_ros.baselines", "uavjam_ros.sweep", "uavjam_ros.figures", "uavjam_ros.report")

#: Runs the CLI in this process (argv from the command line, its stdout to stderr), then
#: prints the names of every module loaded.
_MODULES_AFTER = """
import contextlib, json, runpy, sys
sys.argv = ["uavjam", *sys.argv[1:]]
try:
    with contextlib.redirect_stdout(sys.stderr):
        runpy.run_module("uavjam_ros.cli", run_name="__main__")
except SystemExit as e:
    code = e.code
print(json.dumps({"exit": code, "modules": sorted(sys.modules)}))
"""


def modules_loaded_by(*cli_args: str) -> tuple[int, set[str]]:
    """Exit status and loaded modules of `uavjam CLI_ARGS`, in a fresh interpreter."""
    r = subprocess.run([sys.executable, "-c", _MODULES_AFTER, *cli_args], cwd=PKG.parent,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    return out["exit"], set(out["modules"])

#: Modules outside nodes/ that still import nodes/: commands/demo.py starts the nodes and
#: probes their topics (it is the ROS front end of the CLI), the one known exception.
KNOWN_NODES_USERS = {"uavjam_ros.commands.demo"}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _runtime_imports(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    """Every import that can run: at module level and inside functions (a function-level
    import only hides a cycle until the function runs), but not `if TYPE_CHECKING:` (a type
    annotation only, never executed)."""
    out: list[ast.Import | ast.ImportFrom] = []
    todo: list[ast.AST] = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        elif isinstance(node, ast.If) and _is_type_checking(node.test):
            todo += node.orelse
        else:
            todo += list(ast.iter_child_nodes(node))
    return out


def _targets(mod: str, is_pkg: bool, node: ast.Import | ast.ImportFrom, known: set[str]
             ) -> set[str]:
    """The package modules an import statement loads."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = mod.split(".") if is_pkg else mod.split(".")[:-1]
            base = base[:len(base) - (node.level - 1)]
            root = ".".join(base + ([node.module] if node.module else []))
        else:
            root = node.module or ""
        names = [root] + [f"{root}.{a.name}" for a in node.names]
    out = set()
    for n in names:
        # `from . import x` loads the package and the submodule x; `import a.b.c` loads each.
        parts = n.split(".")
        for i in range(1, len(parts) + 1):
            if ".".join(parts[:i]) in known:
                out.add(".".join(parts[:i]))
    return out


def import_graph() -> dict[str, set[str]]:
    files = {(_module_name(p)): p for p in PKG.rglob("*.py")}
    known = set(files)
    graph = {}
    for mod, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        is_pkg = path.name == "__init__.py"
        deps: set[str] = set()
        for node in _runtime_imports(tree):
            deps |= _targets(mod, is_pkg, node, known)
        # A package's parent package is loaded first anyway; an edge to it is no arrow.
        graph[mod] = {d for d in deps if d != mod and not mod.startswith(d + ".")}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph as a list of modules (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (c := visit(d)):
                return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (c := visit(m)):
            return c
    return None


def test_graph_sees_the_imports():
    """The graph is read right: edges that exist today are found (else the other tests
    would pass on an empty graph)."""
    g = import_graph()
    assert "uavjam_ros.errors" in g["uavjam_ros.planfile"]
    assert "uavjam_ros.region" in g["uavjam_ros.scenario"]
    assert "uavjam_ros.prior" in g["uavjam_ros.scenario"]
    assert "uavjam_ros.flown" in g["uavjam_ros.nodes.convert"]
    assert "uavjam_ros.planning" in g["uavjam_ros.commands.plan"]  # a function-level import
    assert "uavjam_ros.scenario" not in g["uavjam_ros.region"]  # under TYPE_CHECKING only
    assert g["uavjam_ros.errors"] == set()


def test_find_cycle_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_nothing_outside_nodes_imports_nodes():
    g = import_graph()
    users = {m for m, deps in g.items()
             if not m.startswith("uavjam_ros.nodes")
             and any(d.startswith("uavjam_ros.nodes") for d in deps)}
    assert users <= KNOWN_NODES_USERS, f"modules outside nodes/ import nodes/: {sorted(users)}"


@pytest.mark.parametrize("mod", ["uavjam_ros.scenario", "uavjam_ros.region", "uavjam_ros.prior"])
def test_scenario_trio_imports_at_module_level(mod):
    """prior, region and scenario need no function-level import of the package."""
    path = PKG / (mod.split(".")[-1] + ".py")
    tree = ast.parse(path.read_text())
    inner = [n for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
             for n in ast.walk(f) if isinstance(n, ast.ImportFrom) and n.level]
    assert inner == [], f"{mod}: function-level imports at lines {[n.lineno for n in inner]}"


def _loaded(modules: set[str], name: str) -> bool:
    return any(m == name or m.startswith(name + ".") for m in modules)


def test_evaluate_imports_only_what_it_needs(tmp_path):
    """`uavjam evaluate PLAN --json` (exact rates included) loads none of
    EVALUATE_NEVER_IMPORTS; the module list is read right (what it needs is in it)."""
    from uavjam_ros import baselines
    from uavjam_ros.planfile import write_plan
    from uavjam_ros.scenario import Scenario

    f = tmp_path / "straight.plan.json"
    write_plan(f, baselines.straight(Scenario()))
    code, mods = modules_loaded_by("evaluate", str(f), "--json")
    assert code == 0
    assert {"numpy", "uavjam_ros.metrics", "uavjam_ros.commands.evaluate"} <= mods
    heavy = sorted(n for n in EVALUATE_NEVER_IMPORTS if _loaded(mods, n))
    assert heavy == [], f"uavjam evaluate imports {heavy}"


def test_modules_loaded_by_sees_a_heavy_import(tmp_path):
    """The check above can fail: `uavjam evaluate --bag` loads bag.py (and flown.py) before
    it finds that the folder holds no recording."""
    code, mods = modules_loaded_by("evaluate", "--bag", str(tmp_path / "no-such-bag"))
    assert code == 2
    assert _loaded(mods, "uavjam_ros.bag") and _loaded(mods, "uavjam_ros.flown")
