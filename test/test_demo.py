"""`uavjam demo`: the live table's formatting, a whole run, and Ctrl-C."""
from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from uavjam_ros import metrics
from uavjam_ros.commands.demo import parse_sets, summary_lines, table_header, table_row
from uavjam_ros.errors import UsageError
from uavjam_ros.planfile import read_plan, require_feasible

from terminal import sigint_default

REPO = Path(__file__).resolve().parent.parent


def fake_status(**kw):
    d = dict(t_s=12.5, uav_position=SimpleNamespace(x=-62.5, y=100.0, z=100.0),
             source_power_w=0.5, jam_power_w=0.0123, secrecy_worst_bps_hz=0.0,
             secrecy_mean_bps_hz=0.25,
             avg_secrecy_mean_bps_hz=0.123456, avg_secrecy_worst_bps_hz=0.001,
             avg_cvar_bps_hz=0.0625, avg_coverage=0.4375)
    d.update(kw)
    return SimpleNamespace(**d)


def test_table_rows_line_up_with_the_header():
    head, rule = table_header().splitlines()
    row = table_row(fake_status())
    assert len(row) == len(head) == len(rule)
    assert row.split() == ["12.5", "-62.5", "100.0", "0.500", "12.30", "0.0000", "0.2500",
                           "0.123456", "0.001000", "0.062500", "0.4375"]
    # the columns' right edges match the header's
    ends = [m.end() for m in re.finditer(r"\S+", row)]
    assert ends == [m.end() for m in re.finditer(r"-+", rule)]


def test_parse_sets():
    assert parse_sets(["flight_time_s=240", "objective=worst", "uav_start_m=[0, 1]"]) == \
        {"flight_time_s": 240, "objective": "worst", "uav_start_m": [0, 1]}
    with pytest.raises(UsageError):
        parse_sets(["flight_time_s"])


def test_summary_says_mismatch():
    s = {"plan_id": "x", "objective": "straight", "slots": 2, "slot_s": 0.5, "solve_s": 0.1,
         "iterations": 0, "slots_flown": 2, "flight_time_s": 1.0, "flight_wall_s": 0.1,
         "time_scale": 10.0, "end_xy_m": [1.0, 2.0], "plan_expected_bps_hz": 0.1,
         "plan_worst_bps_hz": 0.0, "monitor_expected_bps_hz": 0.2, "monitor_worst_bps_hz": 0.0,
         "max_abs_diff_bps_hz": 0.1, "match": False, "out": "/tmp/x"}
    assert any("MISMATCH" in line for line in summary_lines(s))


def test_bad_time_scale_is_one_line_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo", "--time-scale", "0",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "--time-scale" in r.stderr


def _demo_processes(out: Path) -> list[int]:
    """Pids of live processes carrying this demo's UAVJAM_DEMO_OUT marker."""
    mark = f"UAVJAM_DEMO_OUT={out}".encode()
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if mark in (d / "environ").read_bytes().split(b"\0"):
                stat = (d / "stat").read_text()
                if stat.rsplit(")", 1)[1].split()[0] != "Z":
                    pids.append(int(d.name))
        except OSError:
            continue
    return pids


@pytest.mark.ros
@pytest.mark.slow
def test_demo_runs_table1_and_its_summary_matches_the_plan(ros_env, tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo", "--objective", "straight",
                        "--time-scale", "100", "--print-period", "0.2", "--out", str(out)],
                       env=ros_env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    text = r.stdout
    assert "localhost only" in text and "t [s]" in text
    rows = [ln for ln in text.splitlines() if re.match(r"^\s+\d+\.\d\s+-?\d", ln)]
    assert len(rows) >= 3
    times = [float(ln.split()[0]) for ln in rows]
    assert times == sorted(times) and times[-1] == pytest.approx(300.0)

    plan = read_plan(out / "plan.json")
    require_feasible(plan)
    assert plan.n_slots == 600 and plan.objective == "straight"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plan_id"] == plan.extra["plan_id"] and summary["match"]
    # `uavjam evaluate` of the plan file the demo wrote (independent of the monitor)
    ev = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate",
                         str(out / "plan.json"), "--json", "--no-exact"], env=ros_env,
                        capture_output=True, text=True, timeout=300)
    assert ev.returncode == 0, ev.stderr
    ref = json.loads(ev.stdout)
    assert ref["expected_bps_hz"] == pytest.approx(metrics.evaluate_plan(plan, exact=False)
                                                   .expected_bps_hz, abs=1e-12)
    assert summary["monitor_expected_bps_hz"] == pytest.approx(ref["expected_bps_hz"], abs=1e-6)
    assert summary["monitor_worst_bps_hz"] == pytest.approx(ref["worst_bps_hz"], abs=1e-6)
    assert f"expected {ref['expected_bps_hz']:.6f}" in text
    assert f"plan {plan.extra['plan_id']}" in text
    # the last table row is the end of the flight: qf, and the flight average of the plan
    last = rows[-1].split()
    assert float(last[1]) == pytest.approx(plan.q_xy_m[-1, 0]) and \
        float(last[2]) == pytest.approx(plan.q_xy_m[-1, 1])
    assert float(last[7]) == pytest.approx(ref["expected_bps_hz"], abs=1e-6)
    assert float(last[9]) == pytest.approx(ref["cvar_bps_hz"], abs=1e-6)
    assert summary["monitor_cvar_bps_hz"] == pytest.approx(ref["cvar_bps_hz"], abs=1e-6)
    assert summary["prior"] == "uniform" and summary["alpha"] == ref["alpha"]
    assert float(last[3]) == pytest.approx(plan.source_power_w[-1], abs=1e-3)
    # the mission files of the flown plan
    assert summary["mission_files"] and all(Path(f).exists() for f in summary["mission_files"])
    with open(out / "status.csv") as f:
        log = list(csv.DictReader(f))
    assert [int(x["slot"]) for x in log] == list(range(600))
    assert np.allclose([[float(x["x_m"]), float(x["y_m"])] for x in log], plan.q_xy_m)
    assert float(log[-1]["avg_secrecy_mean_bps_hz"]) == pytest.approx(ref["expected_bps_hz"],
                                                                      abs=1e-6)
    for node in ("planner", "sim_uav", "monitor"):
        assert (out / "logs" / f"{node}.log").stat().st_size > 0
    assert _demo_processes(out) == []


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("more_ctrl_c", [0, 3], ids=["once", "again-during-clean-up"])
def test_ctrl_c_stops_every_process_the_demo_started(ros_env, ros_domain_id, tmp_path,
                                                     more_ctrl_c):
    """Ctrl-C, and Ctrl-C again while the demo stops its nodes (issue 9: that exited -2 or
    -6): exit 130, every process stopped. --domain-id from the test range (ids > 101 too)."""
    out = tmp_path / "demo"
    p = subprocess.Popen([sys.executable, "-m", "uavjam_ros.cli", "demo", "--objective",
                          "straight", "--time-scale", "2", "--out", str(out),
                          "--domain-id", str(ros_domain_id)], env=ros_env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True, preexec_fn=sigint_default)
    try:
        seen = ""
        deadline = time.monotonic() + 300
        while "t [s]" not in seen and time.monotonic() < deadline:  # flying
            line = p.stdout.readline()
            assert line, f"demo ended early:\n{seen}"
            seen += line
        assert len(_demo_processes(out)) == 3, seen
        p.send_signal(signal.SIGINT)  # what Ctrl-C sends to the demo
        time.sleep(0.3 if more_ctrl_c else 0.0)  # inside the clean-up now
        for _ in range(more_ctrl_c):
            p.send_signal(signal.SIGINT)
            time.sleep(0.1)
        rest, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, seen + rest
    assert "interrupted" in rest and "Traceback" not in rest, rest
    assert f"ROS domain {ros_domain_id}" in seen
    assert _demo_processes(out) == []


@pytest.mark.ros
@pytest.mark.slow
def test_demo_with_bridge_uploads_to_an_autopilot(ros_env, tmp_path):
    """`--bridge URL`: the mavlink_bridge node exports and uploads the flown plan to mavsdk's
    autopilot-side mission server on 127.0.0.1, and the read-back is verified."""
    os.environ.setdefault("MAVLINK20", "1")
    from test_mavlink_protocol import MavsdkPeer

    peer = MavsdkPeer()
    try:
        out = tmp_path / "demo"
        r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo",
                            "--objective", "straight", "--time-scale", "200",
                            "--print-period", "1", "--no-export",
                            "--bridge", peer.url, "--out", str(out)],
                           env=ros_env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        summary = json.loads((out / "summary.json").read_text())
        b = summary["bridge"]
        assert b["success"] and b["url"] == peer.url and b["item_count"] > 3, b
        assert "mavlink_bridge: OK" in r.stdout
        assert b["exported_files"] and all(Path(f).exists() and str(out / "bridge") in f
                                           for f in b["exported_files"])
        # the autopilot side really got the mission
        res, plan = peer.incoming.get(timeout=30)
        assert len(plan.mission_items) == b["item_count"]
        assert _demo_processes(out) == []
    finally:
        peer.close()


class _SlowMonitorProbe:
    """probe.got(SECRECY_TOPIC): one more slot each `every` calls, up to slot `upto`."""

    def __init__(self, upto: int, every: int):
        self.calls, self.upto, self.every = 0, upto, every

    def got(self, _topic):
        self.calls += 1
        top = min(self.upto, self.calls // self.every)
        return [fake_status(slot=k) for k in range(top + 1)]


def _fly_args():
    return SimpleNamespace(print_period=1e9)


def test_after_the_flight_the_demo_waits_for_a_monitor_that_catches_up(monkeypatch, capsys):
    from uavjam_ros.commands import demo
    monkeypatch.setattr(demo, "MONITOR_STALL_S", 0.5)
    # a new slot every ~0.2 s (10 polls of 20 ms): slower than nothing, faster than the stall
    probe = _SlowMonitorProbe(upto=9, every=10)
    last = demo._fly(probe, [], 10, 0.5, _fly_args(), 60.0, landed=lambda: True)
    assert last.slot == 9
    assert "the monitor is at slot" in capsys.readouterr().out


def test_after_the_flight_a_stalled_monitor_ends_the_demo_with_a_reason(monkeypatch):
    from uavjam_ros.commands import demo
    monkeypatch.setattr(demo, "MONITOR_STALL_S", 0.3)
    probe = _SlowMonitorProbe(upto=4, every=1)
    t0 = time.monotonic()
    with pytest.raises(demo._Stop, match=r"monitor stopped at slot 5 of 10"):
        demo._fly(probe, [], 10, 0.5, _fly_args(), 60.0, landed=lambda: True)
    assert time.monotonic() - t0 < 10.0  # not the 60 s budget
    # while the flight goes on, a quiet monitor is no reason to stop
    probe = _SlowMonitorProbe(upto=4, every=1)
    flying = {"until": time.monotonic() + 1.0}
    with pytest.raises(demo._Stop, match=r"monitor stopped"):
        demo._fly(probe, [], 10, 0.5, _fly_args(), 60.0,
                  landed=lambda: time.monotonic() > flying["until"])
    assert time.monotonic() - flying["until"] >= 0.3
