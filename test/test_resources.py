"""Default files found through the installed package (uavjam_ros/resources.py), in the
editable install the tests run from and in a wheel installed elsewhere (`pip install
--target`); the non-symlink colcon install is covered by test/test_ros2_cli.py.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from uavjam_ros import resources
from uavjam_ros.errors import UsageError
from uavjam_ros.mavlink import settings
from uavjam_ros.scenario import DEFAULT_SCENARIO_PATH, ScenarioError, load_scenario
from uavjam_ros.sweep import load_sweep

REPO = Path(__file__).resolve().parent.parent
#: every default file, relative to config/
DEFAULT_FILES = ("scenarios/table1.yaml", "scenarios/sitl_short.yaml",
                 "scenarios/fleet_short.yaml", "sweeps/paper.yaml", "sweeps/small.yaml",
                 "nodes.yaml", "mavlink.yaml")
#: what to leave out of a copy of the source tree
SKIP = shutil.ignore_patterns(".git", ".venv*", ".ros_ws*", ".ros2cli_ws", "build", "install",
                              "log", "__pycache__", "*.egg-info", "demo_out", "out",
                              ".pytest_cache")


def source_copy(dest: Path) -> Path:
    """A copy of the repo as a user would have it (links kept as links)."""
    shutil.copytree(REPO, dest, symlinks=True, ignore=SKIP)
    return dest


def test_config_files_match_the_source_tree():
    assert sorted(str(p.relative_to(REPO / "config"))
                  for p in (REPO / "config").rglob("*.yaml")) == \
        sorted(DEFAULT_FILES), "a new config file: add it here and check setup.py's package_data"
    for rel in DEFAULT_FILES:
        p = resources.default_file(*rel.split("/"))
        assert p.is_file() and p.read_bytes() == (REPO / "config" / rel).read_bytes(), rel


def test_module_defaults_use_the_helper():
    assert DEFAULT_SCENARIO_PATH == resources.default_file("scenarios", "table1.yaml")
    assert settings.DEFAULT_CONFIG_PATH == resources.default_file("mavlink.yaml")
    assert load_sweep("small").source == str(resources.default_file("sweeps", "small.yaml"))


def test_missing_default_file_is_a_one_line_error(tmp_path):
    with pytest.raises(ScenarioError) as e:
        load_scenario(resources.default_file("scenarios", "no_such.yaml"))
    assert "file not found" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(UsageError) as e:
        load_sweep("no_such_sweep")
    assert "\n" not in str(e.value)


WHEEL_CHECK = r"""
import json, sys
from pathlib import Path
import uavjam_ros
from uavjam_ros import resources
from uavjam_ros.scenario import DEFAULT_SCENARIO_PATH, load_scenario
from uavjam_ros.sweep import load_sweep, SWEEPS_DIR
from uavjam_ros.mavlink import settings
sc = load_scenario(DEFAULT_SCENARIO_PATH)
print(json.dumps({"package": uavjam_ros.__file__, "scenario": str(DEFAULT_SCENARIO_PATH),
                  "n_slots": sc.n_slots, "sweep": load_sweep("paper").source,
                  "mavlink": sorted(settings.load_config(settings.DEFAULT_CONFIG_PATH)),
                  "files": [str(resources.default_file(*r.split("/"))) for r in sys.argv[1:]]}))
"""


@pytest.fixture(scope="module")
def wheel_target(tmp_path_factory) -> Path:
    """`pip wheel` of a copy of the source tree, installed with `pip install --target`."""
    base = tmp_path_factory.mktemp("wheel")
    src = source_copy(base / "src")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input"]
    r = subprocess.run(pip + ["wheel", "--no-deps", "-w", str(base / "dist"),
                              str(src)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    wheels = list((base / "dist").glob("uavjam_ros-*.whl"))
    assert len(wheels) == 1
    r = subprocess.run(pip + ["install", "--no-deps", "--target", str(base / "site"),
                              str(wheels[0])],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return base / "site"


def _run_installed(site: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site)}  # before the editable install of the repo
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=300)


def test_wheel_install_finds_every_default_file(wheel_target, tmp_path):
    import json

    r = _run_installed(wheel_target, "-c", WHEEL_CHECK, *DEFAULT_FILES, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    site = str(wheel_target.resolve())
    assert got["package"].startswith(site), got["package"]  # the wheel, not the repo
    assert got["scenario"].startswith(site) and got["sweep"].startswith(site)
    assert got["n_slots"] == 600
    assert "home_lat_deg" in got["mavlink"]
    for rel, path in zip(DEFAULT_FILES, got["files"]):
        p = Path(path)
        assert path.startswith(site) and not p.is_symlink(), path
        assert p.read_bytes() == (REPO / "config" / rel).read_bytes(), rel


def test_wheel_install_plans_and_a_missing_default_file_is_named(wheel_target, tmp_path):
    out = tmp_path / "plan.json"
    r = _run_installed(wheel_target, "-m", "uavjam_ros.cli", "plan", "--objective", "straight",
                       "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert out.is_file()
    # a broken install (file removed): one line on stderr naming the path, exit 2
    broken = tmp_path / "broken"
    shutil.copytree(wheel_target / "uavjam_ros", broken / "uavjam_ros")
    (broken / "uavjam_ros" / "config" / "scenarios" / "table1.yaml").unlink()
    r = _run_installed(broken, "-c", "from uavjam_ros.scenario import DEFAULT_SCENARIO_PATH as p, "
                       "load_scenario\nload_scenario(p)", cwd=tmp_path)
    last = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 1
    assert last.startswith("uavjam_ros.errors.ScenarioError: scenario: file not found")
    assert str(broken / "uavjam_ros" / "config" / "scenarios" / "table1.yaml") in last
