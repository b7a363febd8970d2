"""launch/uavjam.launch.py cannot run here (no `launch` package): check it statically.

Its executables must be console scripts of setup.py that point at node modules with a
main(); its node names must be the sections of config/nodes.yaml; every parameter it or the
params file sets must be declared by that node, with a value its descriptor accepts.
"""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest
import yaml

from uavjam_ros.nodes.monitor_node import monitor_specs
from uavjam_ros.nodes.params import check_value
from uavjam_ros.nodes.planner_node import planner_specs
from uavjam_ros.nodes.sim_uav_node import sim_specs

REPO = Path(__file__).resolve().parent.parent
LAUNCH = REPO / "launch" / "uavjam.launch.py"
CONFIG = REPO / "config" / "nodes.yaml"
SPECS = {"planner": planner_specs(), "sim_uav": sim_specs(), "monitor": monitor_specs()}


def _kw(call: ast.Call) -> dict[str, ast.AST]:
    return {k.arg: k.value for k in call.keywords if k.arg}


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", getattr(n.func, "attr", None)) == name]


@pytest.fixture(scope="module")
def launch_tree() -> ast.Module:
    return ast.parse(LAUNCH.read_text(), str(LAUNCH))


@pytest.fixture(scope="module")
def console_scripts() -> dict[str, str]:
    tree = ast.parse((REPO / "setup.py").read_text())
    setup = _calls(tree, "setup")[0]
    eps = ast.literal_eval(_kw(setup)["entry_points"])
    out = {}
    for line in eps["console_scripts"]:
        name, target = (s.strip() for s in line.split("=", 1))
        out[name] = target
    return out


def launch_nodes(tree: ast.Module) -> list[dict]:
    nodes = []
    for call in _calls(tree, "Node"):
        kw = _kw(call)
        params_dicts = []
        files = []
        for item in kw["parameters"].elts:
            if isinstance(item, ast.Dict):
                params_dicts.append([ast.literal_eval(k) for k in item.keys])
            else:
                files.append(ast.unparse(item))
        nodes.append({"package": ast.literal_eval(kw["package"]),
                      "executable": ast.literal_eval(kw["executable"]),
                      "name": ast.literal_eval(kw["name"]),
                      "namespace": ast.unparse(kw["namespace"]) if "namespace" in kw else None,
                      "param_keys": [k for d in params_dicts for k in d], "files": files})
    return nodes


def node_sections() -> dict:
    """config/nodes.yaml by node name; every section is "/**/<node>", so that it applies in
    any namespace (a plain "planner" section would not reach /uav1/planner)."""
    raw = yaml.safe_load(CONFIG.read_text())
    assert all(k.startswith("/**/") for k in raw), sorted(raw)
    return {k.removeprefix("/**/"): v for k, v in raw.items()}


def test_launch_executables_are_console_scripts_with_main(launch_tree, console_scripts):
    nodes = launch_nodes(launch_tree)
    assert sorted(n["executable"] for n in nodes) == ["monitor", "planner", "sim_uav"]
    for n in nodes:
        assert n["package"] == "uavjam_ros"
        target = console_scripts[n["executable"]]
        module, func = target.split(":")
        assert module == f"uavjam_ros.nodes.{n['executable']}_node"
        assert callable(getattr(importlib.import_module(module), func))
        assert n["files"] == ["params_file"], "each node reads config/nodes.yaml"
        assert n["namespace"] == "namespace", "each node runs in the launch file's namespace"


def test_launch_node_names_match_config_sections(launch_tree):
    config = node_sections()
    names = [n["name"] for n in launch_nodes(launch_tree)]
    assert sorted(names) == sorted(config)
    for name in names:
        mod = importlib.import_module(f"uavjam_ros.nodes.{name}_node")
        assert mod.NODE_NAME == name  # the node's own default name is the config section


def test_every_parameter_is_declared_and_valid(launch_tree):
    config = node_sections()
    for name, section in config.items():
        specs = {s.name: s for s in SPECS[name]}
        params = section["ros__parameters"]
        assert params, name
        for key, value in params.items():
            assert key in specs, f"{name}: {key} is not a parameter of the node"
            why = check_value(specs[key], value)
            assert why is None, f"config/nodes.yaml {name}.{key}: {why}"
            # ROS types values from YAML: 300 is an integer and a double parameter refuses it
            assert type(value) is specs[key].kind or (specs[key].kind is list
                                                      and isinstance(value, list)), (name, key)
    for n in launch_nodes(launch_tree):
        specs = {s.name for s in SPECS[n["name"]]}
        for key in n["param_keys"]:
            assert key in specs, f"launch file sets {n['name']}.{key}, which is not declared"


def test_launch_arguments_are_declared_and_used(launch_tree):
    declared = {ast.literal_eval(c.args[0]) for c in _calls(launch_tree, "DeclareLaunchArgument")}
    used = {ast.literal_eval(c.args[0]) for c in _calls(launch_tree, "LaunchConfiguration")}
    assert declared == used and {"time_scale", "objective"} <= declared


def test_setup_installs_launch_and_config(launch_tree):
    text = (REPO / "setup.py").read_text()
    assert 'glob("launch/*.launch.py")' in text and 'glob("config/*.yaml")' in text
    assert LAUNCH.name.endswith(".launch.py") and CONFIG.suffix == ".yaml"
    assert "get_package_share_directory" in LAUNCH.read_text()
    assert '"config", "nodes.yaml"' in LAUNCH.read_text()
