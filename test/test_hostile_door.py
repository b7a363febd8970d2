"""Hostile input checked at the door (issue 15 items 2 and 7), through the real `uavjam`
CLI in a subprocess: each case ends in exactly one line on stderr and exit status 2, leaves
no output behind, and ends within a generous bound (a hang detector, not a speed test)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from uavjam_ros import baselines, outpath
from uavjam_ros.planfile import write_plan
from uavjam_ros.scenario import Scenario

HANG_S = 60.0
PRIORS = {  # the eight kinds of malformed --set prior=... and a few more
    "empty": ("prior=", "prior: must be a string"),
    "unknown_kind": ("prior=cauchy(x=1, y=2, sigma=3)", "is not a prior"),
    "missing_paren": ("prior=gaussian(x=150, y=250, sigma=40", "is not a prior"),
    "sigma_text": ("prior=gaussian(x=150, y=250, sigma=wide)", "is not a prior"),
    "sigma_negative": ("prior=gaussian(x=150, y=250, sigma=-4)", "sigmas_m[0]: must be > 0"),
    "sigma_zero": ("prior=gaussian(x=150, y=250, sigma=0)", "sigmas_m[0]: must be > 0"),
    "sigma_tiny": ("prior=gaussian(x=150, y=250, sigma=1e-300)", "sigmas_m[0]: must be finite"),
    "mixture_zero": ("prior=mixture(0*gaussian(x=150, y=250, sigma=40))", "all weights are 0"),
    "mixture_negative": ("prior=mixture(-1*gaussian(x=150, y=250, sigma=40) + "
                         "2*gaussian(x=150, y=250, sigma=40))", "weights[0]: must be >= 0"),
    "grid_missing": ("prior=grid(/no/such/grid.csv)", "cannot read /no/such/grid.csv"),
    "grid_device": ("prior=grid(/dev/zero)", "/dev/zero: not a regular file"),
    "extra_args": ("prior=gaussian(x=150, y=250, sigma=40, z=1)", "is not a prior"),
    "objective": ("objective=nonsense", "objective: must be one of"),
}


def uavjam(*argv: str, env: dict | None = None, cwd: Path | None = None
           ) -> subprocess.CompletedProcess:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *argv], capture_output=True,
                       text=True, timeout=HANG_S + 60, env=env, cwd=cwd)
    assert time.monotonic() - t0 < HANG_S, f"took {time.monotonic() - t0:.0f} s: {argv}"
    return r


def one_line_exit_2(r: subprocess.CompletedProcess, needle: str) -> None:
    lines = r.stderr.splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert len(lines) == 1 and needle in lines[0], r.stderr[-2000:]
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("case", sorted(PRIORS))
def test_demo_refuses_a_bad_set_before_anything_starts(case, tmp_path):
    text, needle = PRIORS[case]
    out = tmp_path / "demo_out"
    r = uavjam("demo", "--set", text, "--out", str(out), cwd=tmp_path)
    one_line_exit_2(r, needle)
    assert r.stdout == "" and not out.exists() and list(tmp_path.iterdir()) == []


def _grid_scenario(tmp_path: Path, grid: str) -> Path:
    sc = tmp_path / "sc.yaml"
    sc.write_text(f"eve_prior: grid\neve_prior_file: {grid}\n")
    return sc


@pytest.mark.parametrize("kind", ["urandom", "zero", "fifo", "folder", "huge"])
def test_plan_refuses_a_grid_file_that_is_not_a_small_regular_file(kind, tmp_path):
    grid = {"urandom": "/dev/urandom", "zero": "/dev/zero"}.get(kind, str(tmp_path / "g"))
    if kind == "fifo":
        os.mkfifo(grid)
    elif kind == "folder":
        os.mkdir(grid)
    elif kind == "huge":  # sparse: no disk used, but its size is over the limit
        with open(grid, "wb") as f:
            f.truncate(outpath_limit() + 1)
    out = tmp_path / "o" / "p.json"
    sc = _grid_scenario(tmp_path, grid)
    r = uavjam("plan", "--objective", "straight", "--scenario", str(sc), "--out", str(out),
               "--quiet")
    one_line_exit_2(r, "bytes; at most" if kind == "huge" else "not a regular file")
    assert not out.parent.exists()


def outpath_limit() -> int:
    from uavjam_ros.prior import MAX_GRID_FILE_BYTES

    return MAX_GRID_FILE_BYTES


def test_a_gaussian_sigma_that_underflows_is_refused_naming_the_prior(tmp_path):
    sc = tmp_path / "sc.yaml"
    sc.write_text("eve_prior: gaussian\neve_prior_centres_m: [[150, 250]]\n"
                  "eve_prior_sigmas_m: [1.0e-300]\n")
    r = uavjam("plan", "--objective", "straight", "--scenario", str(sc), "--out",
               str(tmp_path / "p.json"), "--quiet")
    one_line_exit_2(r, "eve_prior_sigmas_m[0]: must be finite and >= 1e-06 m")
    assert not (tmp_path / "p.json").exists()


def test_weights_that_are_not_finite_are_refused_naming_the_prior():
    """Past validation (a scenario built around it), weights() itself refuses NaN weights."""
    import numpy as np

    from uavjam_ros import prior
    from uavjam_ros.errors import ScenarioError

    sc = Scenario()
    object.__setattr__(sc, "eve_prior", "gaussian")
    object.__setattr__(sc, "eve_prior_centres_m", ((150.0, 250.0),))
    object.__setattr__(sc, "eve_prior_sigmas_m", (1e-300,))
    with pytest.raises(ScenarioError, match=r"eve_prior: gaussian\(x=150.*not finite"):
        prior.weights(sc, np.array([[150.0, 250.0], [160.0, 250.0]]))


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    f = tmp_path_factory.mktemp("plan") / "ok.plan.json"
    write_plan(f, baselines.straight(Scenario().replace(slot_s=5.0)))
    return f


def test_evaluate_refuses_strings_in_the_z_column(plan_file, tmp_path):
    d = json.loads(plan_file.read_text())
    d["slots"]["z_m"] = ["high"] * len(d["slots"]["z_m"])
    bad = tmp_path / "z.json"
    bad.write_text(json.dumps(d))
    one_line_exit_2(uavjam("evaluate", str(bad)), "slots.z_m must hold only numbers")


def _bag(tmp_path: Path, topic: str, type_name: str, definition: str, data: dict) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(definition, type_name))
    msg = ts.types[type_name](**data)
    path = tmp_path / "bag"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection(topic, type_name, typestore=ts)
        w.write(c, 1, ts.serialize_cdr(msg, type_name))
    return path


def _no_ros_env() -> dict:
    return {k: v for k, v in os.environ.items()
            if k not in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH")}


@pytest.mark.parametrize("case", ["foreign_plan_definition", "foreign_type_on_plan_topic"])
def test_evaluate_bag_refuses_foreign_definitions_without_ros(case, tmp_path):
    if case == "foreign_plan_definition":
        bag = _bag(tmp_path, "/uavjam/plan", "uavjam_msgs/msg/Plan",
                   "string objective\nint32 slot_s\n", {"objective": "x", "slot_s": 3})
        needle = "uavjam_msgs/msg/Plan is not this suite's definition"
    else:
        bag = _bag(tmp_path, "/uavjam/plan", "other_msgs/msg/Plan", "string data\n",
                   {"data": "x"})
        needle = "no uavjam_msgs/msg/Plan message"
    one_line_exit_2(uavjam("evaluate", "--bag", str(bag), env=_no_ros_env()), needle)


def test_typestore_needs_no_ros_environment():
    """uavjam_msgs from msg_defs/: the same fields as the shipped Plan.msg."""
    from uavjam_ros import bag

    ts = bag.typestore()
    fields = [name for name, _ in ts.fielddefs[bag.PLAN_TYPE][1]]
    text = (bag.MSG_DEFS_DIR / "Plan.msg").read_text()
    for name in fields:
        assert f" {name}" in text, name


@pytest.mark.parametrize("flag", ["--out", "--bag"])
def test_demo_refuses_an_unwritable_folder_up_front(flag, tmp_path):
    target = "/proc/uavjam_door_test"  # not writable, even for root
    argv = ["demo", flag, target] + (["--out", str(tmp_path / "o")] if flag == "--bag" else [])
    one_line_exit_2(uavjam(*argv), "cannot write to /proc")
    assert not (tmp_path / "o").exists()


def test_a_folder_in_use_by_another_run_is_refused(plan_file, tmp_path):
    out = tmp_path / "o"
    with outpath.claimed(out):  # another run holds it
        r = uavjam("demo", "--out", str(out))
        one_line_exit_2(r, f"is in use by another run (pid {os.getpid()})")
        r = uavjam("export", str(plan_file), "--out", str(out))
        one_line_exit_2(r, "is in use by another run")
    assert list(out.iterdir()) == []  # the lock goes with its run


def test_a_lock_of_a_dead_run_is_taken_over(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (out / outpath.LOCK_NAME).write_text(dead + "\n")
    with outpath.claimed(out):
        assert (out / outpath.LOCK_NAME).read_text() == f"{os.getpid()}\n"
    assert not (out / outpath.LOCK_NAME).exists()


def test_no_option_abbreviations(plan_file):
    one_line_exit_2(uavjam("demo", "--time-scal", "5"), "unrecognized arguments: --time-scal")
    one_line_exit_2(uavjam("evaluate", str(plan_file), "--jso"), "unrecognized arguments")


def test_only_the_last_folder_level_is_created(plan_file, tmp_path):
    out = tmp_path / "no" / "dir" / "x.json"
    r = uavjam("plan", "--objective", "straight", "--out", str(out), "--quiet")
    one_line_exit_2(r, f"folder {tmp_path / 'no'} does not exist")
    r = uavjam("export", str(plan_file), "--out", str(tmp_path / "no" / "dir"))
    one_line_exit_2(r, "does not exist")
    assert not (tmp_path / "no").exists()


def test_demo_honours_and_checks_ros_domain_id(monkeypatch):
    import argparse

    from uavjam_ros.commands import demo
    from uavjam_ros.errors import UsageError

    args = argparse.Namespace(domain_id=None)
    monkeypatch.setenv("ROS_DOMAIN_ID", "17")
    assert demo._domain_of(args) == 17
    assert demo._domain_of(argparse.Namespace(domain_id=23)) == 23
    monkeypatch.setenv("ROS_DOMAIN_ID", "")
    assert demo._domain_of(args) is None
    for bad in ("x", "-1", "999"):
        monkeypatch.setenv("ROS_DOMAIN_ID", bad)
        with pytest.raises(UsageError, match="ROS_DOMAIN_ID: must be an integer"):
            demo._domain_of(args)
    env = dict(os.environ, ROS_DOMAIN_ID="999")
    one_line_exit_2(uavjam("demo", env=env), "ROS_DOMAIN_ID: must be an integer in 0..232")
