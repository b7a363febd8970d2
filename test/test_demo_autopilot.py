"""`uavjam demo --autopilot sitl` (issue 10, item 3): planner + mavlink_bridge flying the
plan on the real ArduCopter SITL + monitor, no sim_uav.

The demo starts its own SITL (instance 20 and up: the lead's and test_sitl_fly's SITL use
lower ones) at a speed-up of 10 on config/scenarios/sitl_short.yaml (80 s of flight). The
monitor's flown secrecy is recomputed here from flight.csv with plain numpy
(test_sitl_fly's evaluator of MODEL.md section 3, not uavjam's), the monitor's per-slot
states are checked against the same rows, and the Alice power the bridge published against
the plan's schedule.
"""
from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavjam_ros.planfile import read_plan

from terminal import sigint_default
from test_demo_bag import _rosbags_counts
from test_sitl_fly import flown_states, read_rows, region_points, secrecy_at

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "config" / "scenarios" / "sitl_short.yaml"
#: SITL instances of this file (ports 5960.. for 20): clear of the fly tests' 1..7.
INSTANCE = 20 + (os.getpid() % 5)


@pytest.mark.ros
def test_demo_flies_the_plan_on_sitl_and_the_monitor_follows_it(ros_env, ros_domain_id, tmp_path):
    out, bag = tmp_path / "demo", tmp_path / "bag"
    # `known` (Eve at the planner's default 150,250): on sitl_short its plan jams while Alice
    # speaks, so the quantized jamming output below has something to show; the `expected`
    # plan there jams nowhere (its only jamming was in silent slots, now zeroed).
    # Also (issue 16) `--bag` (fault 8: it deadlocked with --autopilot) and `--wind`, light.
    r = subprocess.run(
        [sys.executable, "-m", "uavjam_ros.cli", "demo", "--autopilot", "sitl", "--speedup", "10",
         "--sitl-instance", str(INSTANCE), "--scenario", str(SHORT), "--objective", "known",
         "--domain-id",
         str(ros_domain_id), "--out", str(out), "--no-export", "--print-period", "1",
         "--bag", str(bag), "--wind", "2,90"],
        cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=400)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}"
                     for p in (out / "logs").glob("*.log"))
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:], logs)
    s = json.loads((out / "summary.json").read_text())
    ap = s["autopilot"]
    plan = read_plan(out / "plan.json")
    sc = plan.scenario
    assert ap["finished"] and ap["sitl"] and ap["fly_mode"] == "offboard"
    assert s["slots_flown"] == plan.n_slots and s["match"], s
    assert "flown (monitor)" in r.stdout and "planned" in r.stdout
    # SITL started by the demo was stopped by it, by PID
    pid = int(re.search(r"SITL: instance \d+ on \S+, speed-up 10, pid (\d+)", r.stdout).group(1))
    assert f"ArduCopter SITL (pid {pid}) stopped" in r.stdout
    assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()

    # the monitor's per-slot states are the flown rows: position at the slot's end, jamming
    # output at mid-slot, Alice's scheduled power
    rows = read_rows(Path(ap["flight_dir"]) / "flight.csv")
    q_f, pu_f = flown_states(plan, rows)
    with open(out / "status.csv") as f:
        st = list(csv.DictReader(f))
    assert [int(x["slot"]) for x in st] == list(range(plan.n_slots))
    xy = np.array([[float(x["x_m"]), float(x["y_m"])] for x in st])
    assert np.allclose(xy, q_f, atol=1e-9)
    assert np.array_equal(np.array([float(x["jam_power_w"]) for x in st]), pu_f)
    assert np.array_equal(np.array([float(x["source_power_w"]) for x in st]), plan.source_power_w)
    # jamming actually flown, not the plan copied: the output is quantized (dBm PWM)
    on = plan.jam_power_w > 0
    assert on.sum() >= 10, "the plan must jam for this check to mean anything"
    assert np.any(pu_f[on] != plan.jam_power_w[on])

    # the monitor's flown secrecy, recomputed here
    cand = np.array([c[:2] for c in sc.eve_candidates_m])
    s_flown = secrecy_at(sc, q_f, plan.source_power_w, pu_f, cand)
    assert np.allclose(ap["monitor_at_candidates_bps_hz"], s_flown, rtol=1e-6, atol=1e-9)
    e_flown = secrecy_at(sc, q_f, plan.source_power_w, pu_f, region_points(sc)).mean()
    assert s["monitor_expected_bps_hz"] == pytest.approx(e_flown, rel=0.03)
    e_plan = secrecy_at(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w,
                        region_points(sc)).mean()
    assert s["plan_expected_bps_hz"] == pytest.approx(e_plan, rel=0.03)
    assert e_flown >= 0.9 * e_plan  # the targets themselves are bench/bench_flight.py's

    # Alice's power as published on /alice/source_power: the schedule slot by slot, then off
    alice = [float(v) for v in (out / "alice_power.csv").read_text().split()[1:]]
    assert alice == [*plan.source_power_w.tolist(), 0.0]
    assert ap["alice_power_messages"] == plan.n_slots + 1

    # the bag holds the flight: the plan, the bridge's poses, the monitor's secrecy per slot
    counts = {t: n for t, (_, n) in _rosbags_counts(bag).items()}
    assert counts.get("/uavjam/plan", 0) >= 1, counts
    assert counts.get("/uav/pose", 0) >= len(rows), counts  # every position message
    assert counts.get("/uavjam/secrecy", 0) >= plan.n_slots, counts
    # the wind: SIM_WIND_* set (each PARAM_SET confirmed by its PARAM_VALUE echo)
    rep = json.loads((Path(ap["flight_dir"]) / "flight.json").read_text())
    assert rep["wind_set"] == {"speed_mps": 2.0, "from_deg": 90.0, "turbulence_mps": 0.0}
    assert "fly: SITL wind 2 m/s from 90 deg" in (out / "logs" / "mavlink_bridge.log").read_text()


@pytest.mark.ros
def test_ctrl_c_mid_flight_commands_rtl_keeps_the_log_and_stops_sitl(ros_env, ros_domain_id,
                                                                     tmp_path):
    """Ctrl-C while the bridge flies: the bridge commands RTL, the demo exits 130, its SITL is
    stopped by PID, flight.csv is kept; a plan that arrives mid-flight is refused."""
    import glob
    import signal
    import time

    import rclpy

    from test_mavlink_bridge import plan_with_id
    from uavjam_ros.nodes import convert
    from uavjam_msgs.msg import Plan as PlanMsg

    out = tmp_path / "demo"
    rclpy.init(domain_id=ros_domain_id)
    node = rclpy.create_node("test_second_plan")  # discovered while the demo starts
    pub = node.create_publisher(PlanMsg, convert.PLAN_TOPIC, convert.latched_qos())
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavjam_ros.cli", "demo", "--autopilot", "sitl", "--speedup", "10",
         "--sitl-instance", str(INSTANCE + 5), "--scenario", str(SHORT), "--objective", "straight",
         "--domain-id", str(ros_domain_id), "--out", str(out), "--no-export"],
        cwd=REPO, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=sigint_default)
    bridge_log = out / "logs" / "mavlink_bridge.log"
    try:
        deadline = time.monotonic() + 240
        rows = 0
        while time.monotonic() < deadline and rows < 20:
            assert proc.poll() is None, proc.communicate()
            # in flight the rows go to a hidden part file, renamed flight.csv at the end
            f = glob.glob(str(out / "flight_*" / ".flight.csv.part"))
            rows = len(Path(f[0]).read_text().splitlines()) - 1 if f else 0
            time.sleep(0.05)
        assert rows >= 20, "the flight never started"
        pub.publish(convert.plan_to_msg(plan_with_id("second")))
        while time.monotonic() < deadline and "refused: flying plan" not in bridge_log.read_text():
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
        rclpy.try_shutdown()
    log = bridge_log.read_text()
    assert proc.returncode == 130, (stdout[-2000:], stderr[-2000:], log[-3000:])
    assert "plan second refused: flying plan" in log
    assert "fly: RTL commanded" in log, log[-3000:]
    pid = int(re.search(r"SITL: instance \d+ on \S+, speed-up 10, pid (\d+)", stdout).group(1))
    assert f"ArduCopter SITL (pid {pid}) stopped" in stdout
    assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()
    flown = read_rows(glob.glob(str(out / "flight_*" / "flight.csv"))[0])
    assert len(flown) >= 20 and flown[-1, 0] < 80.0  # kept, and the flight did not finish


@pytest.mark.parametrize("args, word", [
    (["--autopilot", "serial:/dev/ttyUSB0"], "--autopilot: must be sitl or a URL"),
    (["--autopilot", "sitl", "--bridge"], "--bridge: not with --autopilot"),
    (["--autopilot", "sitl", "--speedup", "0"], "--speedup: must be in 1..100"),
    (["--autopilot", "sitl", "--sitl-instance", "-1"], "--sitl-instance: must be in 0..99"),
    (["--wind", "8,45"], "--wind: only with --autopilot sitl"),
    (["--autopilot", "tcp:127.0.0.1:5760", "--wind", "8,45"],
     "--wind: only with --autopilot sitl (the simulator's wind), not on tcp:127.0.0.1:5760"),
    (["--autopilot", "sitl", "--wind", "8"], "--wind: expected SPEED,FROM_DEG[,TURB]"),
    (["--autopilot", "sitl", "--wind", "-1,45,2"], "--wind: expected SPEED,FROM_DEG[,TURB]"),
])
def test_bad_autopilot_options_are_one_line_exit_2(tmp_path, args, word):
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo", *args, "--out",
                        str(tmp_path / "o")], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and word in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.ros
def test_a_missing_sitl_bundle_is_a_clear_failure_and_nothing_is_left_running(
        ros_env, ros_domain_id, tmp_path):
    env = dict(ros_env, UAVJAM_ARDUPILOT_SITL=str(tmp_path / "nowhere"))
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo", "--autopilot", "sitl",
                        "--domain-id", str(ros_domain_id), "--out", str(tmp_path / "o")],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    assert "set UAVJAM_ARDUPILOT_SITL" in r.stderr and "no executable" in r.stderr
    # the monitor it had started is gone: no process of this demo's output folder remains
    out = str(tmp_path / "o")
    left = [p for p in Path("/proc").glob("[0-9]*") if _environ_has(p, out)]
    assert not left, left


@pytest.mark.ros
def test_an_autopilot_url_nobody_answers_ends_the_demo_in_one_line(ros_env, ros_domain_id,
                                                                   tmp_path):
    """Fault 5: a closed TCP port. The demo plans, the bridge's flight cannot open the link:
    exit 1 with the reason in one line, within the connect timeout's order, nothing left."""
    import socket
    import time

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "o"
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo", "--autopilot",
                        f"tcp:127.0.0.1:{port}", "--scenario", str(SHORT), "--objective",
                        "straight", "--domain-id", str(ros_domain_id), "--out", str(out),
                        "--no-export"], cwd=REPO, env=ros_env, capture_output=True, text=True,
                       timeout=240)
    took_s = time.monotonic() - t0
    assert r.returncode == 1, (r.stdout[-2000:], r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert f"cannot open tcp:127.0.0.1:{port}: Connection refused" in lines[0], lines
    assert took_s < 120, took_s
    left = [p for p in Path("/proc").glob("[0-9]*") if _environ_has(p, str(out))]
    assert not left, left


def _environ_has(proc: Path, out: str) -> bool:
    try:
        return f"UAVJAM_DEMO_OUT={out}".encode() in (proc / "environ").read_bytes()
    except OSError:
        return False
