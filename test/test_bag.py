"""`uavjam evaluate --bag` on flights written by a second, independent writer (mcap-ros2-support,
its own CDR encoder and the message definitions written out here), without ROS.

The flight is a Table I straight-line plan flown exactly: its flown secrecy must equal what
`metrics.evaluate_plan` computes from the plan file (the monitor's flight averages equal
`uavjam evaluate` after the last slot; README, monitor). The recording of a real run
(`uavjam demo --bag`) is tested in test/test_demo_bag.py.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavjam_ros import baselines, metrics
from uavjam_ros.bag import evaluate_bag
from uavjam_ros.errors import BagError
from uavjam_ros.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
MSG_DIR = REPO / "msg_defs" / "uavjam_msgs" / "msg"
SEP = "=" * 80
# the ROS 2 definitions our messages depend on, as rosbag2 stores them
DEPS = {
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
}


def msgdef(text: str, deps: list[str]) -> str:
    return text + "".join(f"\n{SEP}\nMSG: {d}\n{DEPS[d]}" for d in deps)


PLAN_DEF = msgdef((MSG_DIR / "Plan.msg").read_text(),
                  ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Point"])
STATE_DEF = msgdef((MSG_DIR / "UavState.msg").read_text(),
                   ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Point"])
POSE_DEF = msgdef("std_msgs/Header header\ngeometry_msgs/Pose pose\n",
                  ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose",
                   "geometry_msgs/Point", "geometry_msgs/Quaternion"])


@pytest.fixture(scope="module")
def straight():
    sc = load_scenario(None)
    plan = baselines.straight(sc)
    plan.metrics = metrics.evaluate_plan(plan, exact=False).to_dict()
    return plan


def _hdr(t_ns: int) -> dict:
    return {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": "map"}


def _pt(x: float, y: float, z: float) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def write_flight(path: Path, plan, *, states: bool, poses: bool, plan_id: str = "p-test") -> dict:
    """An MCAP file as `ros2 bag record` of the run would hold it; returns message counts."""
    from mcap_ros2.writer import Writer

    sc = plan.scenario
    z = sc.altitude_m
    q = np.column_stack([plan.q_xy_m, np.full(plan.n_slots, z)])
    q0 = np.array([*sc.q0_m, z])
    counts = {"/uavjam/plan": 0, "/uav/state": 0, "/uav/pose": 0}
    t = 1_700_000_000 * 10**9
    with open(path, "wb") as f:
        w = Writer(f)
        s_plan = w.register_msgdef("uavjam_msgs/msg/Plan", PLAN_DEF)
        s_state = w.register_msgdef("uavjam_msgs/msg/UavState", STATE_DEF)
        s_pose = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_DEF)

        def put(topic, schema, msg):
            nonlocal t
            t += 1_000_000
            w.write_message(topic=topic, schema=schema, message=msg, log_time=t, publish_time=t)
            counts[topic] += 1

        put("/uavjam/plan", s_plan, {
            "header": _hdr(t), "objective": plan.objective, "slot_s": plan.slot_s,
            "waypoints": [_pt(*p) for p in q], "t_s": [float(x) for x in plan.t_s],
            "source_power_w": [float(x) for x in plan.source_power_w],
            "jam_power_w": [float(x) for x in plan.jam_power_w],
            "expected_bps_hz": plan.metrics["expected_bps_hz"],
            "worst_bps_hz": plan.metrics["worst_bps_hz"],
            "objective_bps_hz": plan.metrics["expected_bps_hz"],
            "cvar_bps_hz": plan.metrics["cvar_bps_hz"],
            "coverage": plan.metrics["coverage"], "alpha": sc.alpha, "s_min": sc.s_min,
            "prior": "uniform",
            "converged": True, "iterations": 0,
            "solve_s": 0.0, "start": _pt(*q0), "plan_id": plan_id,
            "scenario_json": json.dumps(sc.to_dict(), sort_keys=True), "flight_offset_s": 0.0,
            "parent_plan_id": ""})
        prev = q0
        for n in range(plan.n_slots):
            if poses:  # three poses on the way, then the slot end
                for a in (0.25, 0.5, 0.75):
                    put("/uav/pose", s_pose, {"header": _hdr(t), "pose": {
                        "position": _pt(*(prev + a * (q[n] - prev))),
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}})
                put("/uav/pose", s_pose, {"header": _hdr(t), "pose": {
                    "position": _pt(*q[n]),
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}})
            if states:
                put("/uav/state", s_state, {
                    "header": _hdr(t), "slot": n, "t_s": float(plan.t_s[n]),
                    "position": _pt(*q[n]),
                    "source_power_w": float(plan.source_power_w[n]),
                    "jam_power_w": float(plan.jam_power_w[n]), "plan_id": plan_id,
                    "finished": n == plan.n_slots - 1, "holding": False})
            prev = q[n]
        if poses:  # holding at the end
            for _ in range(5):
                put("/uav/pose", s_pose, {"header": _hdr(t), "pose": {
                    "position": _pt(*q[-1]),
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}})
        w.finish()
    return counts


@pytest.mark.parametrize("states,poses", [(True, True), (True, False), (False, True)])
def test_evaluate_bag_of_an_independent_writer_equals_the_plan_metrics(tmp_path, straight, states,
                                                                       poses):
    f = tmp_path / "flight.mcap"
    write_flight(f, straight, states=states, poses=poses)
    r = evaluate_bag(f)
    assert r["source"] == ("state" if states else "pose")
    assert r["slots_flown"] == straight.n_slots == 600 and r["finished"]
    assert r["filled_from_plan"] == 0
    assert r["expected_bps_hz"] == pytest.approx(straight.metrics["expected_bps_hz"], abs=1e-9)
    assert r["worst_bps_hz"] == pytest.approx(straight.metrics["worst_bps_hz"], abs=1e-9)
    assert r["cvar_bps_hz"] == pytest.approx(straight.metrics["cvar_bps_hz"], abs=1e-9)
    assert r["coverage"] == pytest.approx(straight.metrics["coverage"], abs=1e-6)
    assert (r["alpha"], r["s_min"], r["prior"]) == (0.5, 0.05, "uniform")
    at = {tuple(c["eve_m"]): c["secrecy_bps_hz"] for c in r["at_candidates"]}
    for c in straight.metrics["at_candidates"]:
        assert at[tuple(c["eve_m"][:2])] == pytest.approx(c["secrecy_bps_hz"], abs=1e-9)


def test_evaluate_bag_cli_reads_a_folder_without_metadata(tmp_path, straight):
    d = tmp_path / "flight"
    d.mkdir()
    write_flight(d / "flight_0.mcap", straight, states=True, poses=False)
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", "--bag", str(d),
                        "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["expected_bps_hz"] == pytest.approx(straight.metrics["expected_bps_hz"], abs=1e-9)
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", "--bag", str(d)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "flown" in r.stdout and f"{got['worst_bps_hz']:.6f}" in r.stdout
    assert (f"{got['cvar_bps_hz']:.6f}" in r.stdout
            and "CVaR (mean over the worst 50 %)" in r.stdout)


def test_evaluate_bag_errors_are_one_line(tmp_path, straight):
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", "--bag",
                        str(tmp_path / "nope")],
                       capture_output=True, text=True, timeout=120)
    assert (r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
            and "not found" in r.stderr)
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    f = tmp_path / "no_plan.mcap"
    from mcap_ros2.writer import Writer

    with open(f, "wb") as fh:
        w = Writer(fh)
        s = w.register_msgdef("uavjam_msgs/msg/UavState", STATE_DEF)
        w.write_message(topic="/uav/state", schema=s, message={
            "header": _hdr(0), "slot": 0, "t_s": 0.5, "position": _pt(0, 0, 100),
            "source_power_w": 1.0, "jam_power_w": 0.0, "plan_id": "x", "finished": False,
            "holding": False}, log_time=1, publish_time=1)
        w.finish()
    with pytest.raises(BagError, match="no uavjam_msgs/msg/Plan"):
        evaluate_bag(f)
