"""`uavjam demo --uavs 2 --autopilot sitl` (issue 18 item 5): the fleet's planner, monitor and
one mavlink_bridge per vehicle namespace (fleet_stack.fleet_nodes, what
`ros2 launch uavjam_ros fleet.launch.py uavs:=2 autopilot:=sitl` starts), flying on two real
ArduCopter SITLs that the demo starts (instances UAVJAM_SITL_INSTANCE_BASE + 2, + 3; system
ids 1 and 2) and stops by PID, on config/scenarios/fleet_short.yaml (80 s at 30 m, 60 m
apart), speed-up 10.

What is checked, from the files, against computations of this file: both vehicles flew the
schedule from their own starts; the bridges' slot clocks started at one instant, within one
slot of autopilot time (the shared clock of bridge_core.FLEET_TOPIC), seen by an observer of
this file on each SITL's second MAVLink port (its SYSTEM_TIME against the wall clock), not by
the bridges' own figures; the fleet's
flown secrecy, both vehicles' jamming summed, recomputed with plain numpy from MODEL.md section
8 (test_fleet_fly.secrecy_brute) at Eve's candidates, equals the summary's and the monitor's
and is >= 0.95 of the plan's; the flown separation, recomputed from the rows, is >= 15 m; no
SITL is left running. And one vehicle's failure (its SITL killed mid-flight) sends the other
to RTL, as its own autopilot's heartbeats show.
"""
from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from test_fleet_fly import secrecy_brute
from test_sitl_fly import flown_states, read_rows
from uavjam_ros.planfile import read_plan

REPO = Path(__file__).resolve().parent.parent
INSTANCE = int(os.environ.get("UAVJAM_SITL_INSTANCE_BASE", "0")) + 2  # test_sitl_fleet: + 0, 1
SPEEDUP = 10.0
#: The demo must have ended by then (it takes ~25 s): below pytest's per-test limit (300 s),
#: so a hang shows the demo's own output and its nodes' logs.
DEMO_LIMIT_S = 200.0


def _text(b: bytes | str | None) -> str:
    return b.decode(errors="replace") if isinstance(b, bytes) else (b or "")


def _node_logs(out: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-2500:]}"
                     for p in (out / "logs").glob("*.log"))


class Observer(threading.Thread):
    """A second ground station on a SITL's SERIAL1 (port 5762 + 10 instance): it asks for
    SYSTEM_TIME and keeps (wall time, time_boot_ms) pairs, the autopilot's clock on the wall
    clock, independent of the bridges."""

    def __init__(self, instance: int, sysid: int):
        super().__init__(daemon=True)
        self.port, self.sysid = 5762 + 10 * instance, sysid
        self.samples: list[tuple[float, int]] = []
        self.modes: list[int] = []  # the autopilot's custom modes as its heartbeats say
        self.stop = threading.Event()

    def run(self) -> None:
        from pymavlink import mavutil

        while not self.stop.is_set():  # until the demo has started the SITL
            try:
                socket.create_connection(("127.0.0.1", self.port), 0.2).close()
                break
            except OSError:
                time.sleep(0.2)
        link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.port}", source_system=250)
        asked = 0.0
        while not self.stop.is_set():
            if time.monotonic() - asked > 3.0:  # SYSTEM_TIME every 0.1 s of autopilot time
                link.mav.command_long_send(self.sysid, 1, 511, 0, 2, 100000, 0, 0, 0, 0, 0)
                asked = time.monotonic()
            m = link.recv_match(type=["SYSTEM_TIME", "HEARTBEAT"], blocking=True, timeout=0.5)
            if m is None or m.get_srcSystem() != self.sysid:
                continue
            if m.get_type() == "SYSTEM_TIME":
                self.samples.append((time.time(), m.time_boot_ms))
            elif m.type != 6 and (not self.modes or self.modes[-1] != m.custom_mode):
                self.modes.append(m.custom_mode)  # (type 6: a ground station's heartbeat)
        link.close()

    def wall_at(self, boot_ms: int) -> tuple[float, float]:
        """(the wall time at which the autopilot's clock read boot_ms, its speed-up): a line
        fitted to the samples within 2 s of autopilot time of it (a SITL starved of CPU runs
        its clock in bursts, so only a local fit holds)."""
        a = np.array(self.samples, float)
        a = a[np.abs(a[:, 1] - boot_ms) <= 2000.0]
        assert len(a) >= 10, f"{len(a)} SYSTEM_TIME samples about slot 0"
        slope, icept = np.polyfit((a[:, 1] - boot_ms) / 1000.0, a[:, 0], 1)
        return float(icept), float(1.0 / slope)


@pytest.mark.ros
def test_demo_flies_a_fleet_on_two_sitls_on_one_slot_clock(ros_env, ros_domain_id, tmp_path):
    out = tmp_path / "demo"
    observers = [Observer(INSTANCE + k, k + 1) for k in range(2)]
    for o in observers:
        o.start()
    # `known` (Eve at the planner's default 150,250): the plan jams while Alice speaks, so the
    # summed jamming of the two flown vehicles counts in the secrecy checked below
    try:
        r = subprocess.run(
            [sys.executable, "-m", "uavjam_ros.cli", "demo", "--uavs", "2", "--autopilot",
             "sitl", "--speedup", f"{SPEEDUP:g}", "--sitl-instance", str(INSTANCE),
             "--objective", "known", "--domain-id", str(ros_domain_id), "--out", str(out),
             "--no-export", "--print-period", "2"],
            cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=DEMO_LIMIT_S)
    except subprocess.TimeoutExpired as e:  # its output and node logs, before pytest's limit
        pytest.fail(f"the demo still ran after {DEMO_LIMIT_S:g} s:\n{_text(e.stdout)[-3000:]}"
                    f"\n{_text(e.stderr)[-3000:]}\n{_node_logs(out)}")
    finally:
        for o in observers:
            o.stop.set()
            o.join(5.0)
        (tmp_path / "observed.json").write_text(json.dumps([o.samples for o in observers]))
    logs = _node_logs(out)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:], logs)
    # two SITLs, their own instances and system ids, both stopped by PID
    sitls = re.findall(r"SITL: instance (\d+) on \S+, speed-up 10, pid (\d+), system id (\d+)",
                       r.stdout)
    assert [(int(i), int(s)) for i, _, s in sitls] == [(INSTANCE, 1), (INSTANCE + 1, 2)], r.stdout
    for _, pid, _ in sitls:
        assert f"ArduCopter SITL (pid {pid}) stopped" in r.stdout
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(
            f"/proc/{pid}/status").read_text()
    t0_ms = []
    for k, vid in enumerate(("uav0", "uav1")):
        log = (out / "logs" / f"{vid}.mavlink_bridge.log").read_text()
        assert f"fly: connected to system {k + 1}" in log
        t0_ms.append(int(re.search(r"slot clock started at time_boot_ms (\d+)", log).group(1)))
    # one slot clock: each autopilot's slot 0 on the wall clock, by the observers
    (w0, k0), (w1, k1) = (o.wall_at(t) for o, t in zip(observers, t0_ms))
    assert k0 == pytest.approx(SPEEDUP, rel=0.5) and k1 == pytest.approx(SPEEDUP, rel=0.5)
    assert abs(w0 - w1) * max(k0, k1) <= 0.5, (w0, w1, k0, k1)  # one slot of autopilot time

    s = json.loads((out / "summary.json").read_text())
    ap = s["autopilot"]
    plan = read_plan(out / "plan.json")
    sc = plan.scenario
    assert plan.k == 2 and ap["finished"] and ap["fleet"] and s["match"], s
    assert s["slots_flown"] == plan.n_slots
    T = plan.n_slots * plan.slot_s
    qs, pus, rows, starts = [], [], {}, []
    for k, vid in enumerate(sc.vehicle_ids):
        v = ap["vehicles"][vid]
        assert v["finished"], v
        d = Path(v["flight_dir"])
        rows[vid] = read_rows(d / "flight.csv")
        rw = rows[vid]
        assert rw[0, 0] <= 1.0 and rw[-1, 0] >= T - 0.5  # each flew the whole schedule
        assert np.hypot(*(rw[0, 1:3] - sc.fleet[k].uav_start_m)) < 3.0  # from its own start
        vp = plan.vehicle_plan(k)
        q, pu = flown_states(vp, rw)
        qs.append(q)
        pus.append(pu)
        starts.append(json.loads((d / "flight.json").read_text())["clock_start_unix_s"])
    # the bridges' own figure: both took the same slot 0 (the fleet's go time)
    spread_s = max(starts) - min(starts)
    assert spread_s * SPEEDUP <= plan.slot_s, starts
    assert ap["clock_start_spread_s"] == pytest.approx(spread_s, abs=1e-9)

    # the flown separation, from the rows
    r0, r1 = rows["uav0"], rows["uav1"]
    sep = np.sqrt(sum((r0[:, j] - np.interp(r0[:, 0], r1[:, 0], r1[:, j])) ** 2
                      for j in (1, 2, 3)))
    assert sep.min() >= 15.0
    assert ap["separation"]["flown"]["min_m"] == pytest.approx(sep.min(), abs=0.5)

    # the fleet's secrecy at Eve's candidates, both vehicles' jamming summed, recomputed
    cand = np.array([c[:2] for c in sc.eve_candidates_m])
    z = np.array([u.altitude_m for u in sc.fleet])
    s_plan = secrecy_brute(sc, plan.fleet_q_xy_m, z, plan.source_power_w, plan.fleet_jam_power_w,
                           cand)
    s_flown = secrecy_brute(sc, qs, z, plan.source_power_w, pus, cand)
    assert np.allclose(ap["flown"]["at_candidates_bps_hz"], s_flown, rtol=1e-6, atol=1e-9)
    assert np.allclose(ap["monitor_at_candidates_bps_hz"], s_flown, rtol=1e-6, atol=1e-9)
    assert np.allclose(ap["planned"]["at_candidates_bps_hz"], s_plan, rtol=1e-6, atol=1e-9)
    on = plan.fleet_jam_power_w > 0  # (the known plan jams with one vehicle, the other flies)
    assert on.any(axis=0).sum() >= 10, "the fleet must jam for the flown jamming to count"
    print(f"fleet at Eve (150, 250): planned {s_plan[0]:.4f}, flown {s_flown[0]:.4f} "
          f"({s_flown[0] / s_plan[0]:.4f}); expected over E: planned "
          f"{s['plan_expected_bps_hz']:.4f}, flown {s['monitor_expected_bps_hz']:.4f}; "
          f"separation {sep.min():.1f} m; slot 0 apart: {abs(w0 - w1) * 1000:.1f} ms wall "
          f"(observers), {spread_s * 1000:.1f} ms (bridges); speed-ups {k0:.2f}, {k1:.2f}")
    assert s_flown[0] >= 0.95 * s_plan[0]  # the plan's own Eve
    assert s["monitor_expected_bps_hz"] >= 0.95 * s["plan_expected_bps_hz"]
    assert "fleet secrecy over Eve's region, flown (monitor)" in r.stdout
    assert "smallest flown separation" in r.stdout
    assert (out / "fleet" / "flight.json").is_file() and (out / "fleet" / "flight.png").is_file()


@pytest.mark.ros
def test_a_fleet_vehicle_that_fails_sends_the_other_to_rtl(ros_env, ros_domain_id, tmp_path):
    """uav1's SITL killed mid-flight: its bridge loses the link and says so on
    /uavjam/fleet_events, uav0's bridge sends uav0 to RTL (seen in uav0's heartbeats by an
    observer) before the demo stops anything; exit 1, one line naming both, no SITL left."""
    import glob
    import signal

    from terminal import sigint_default

    out, base = tmp_path / "demo", INSTANCE + 2
    watch = Observer(base, 1)
    watch.start()
    stdout = tmp_path / "stdout.txt"
    with open(stdout, "w") as f:
        proc = subprocess.Popen(
            [sys.executable, "-m", "uavjam_ros.cli", "demo", "--uavs", "2", "--autopilot",
             "sitl", "--speedup", f"{SPEEDUP:g}", "--sitl-instance", str(base), "--objective",
             "straight", "--domain-id", str(ros_domain_id), "--out", str(out), "--no-export"],
            cwd=REPO, env=ros_env, stdout=f, stderr=subprocess.PIPE, text=True,
            preexec_fn=sigint_default)
    try:
        deadline = time.monotonic() + 240
        rows = [0]
        while time.monotonic() < deadline and min(rows) < 20:
            assert proc.poll() is None, proc.communicate()
            parts = glob.glob(str(out / "flight_*" / ".flight.csv.part"))
            rows = [len(Path(f).read_text().splitlines()) - 1 for f in parts] if len(
                parts) == 2 else [0]
            time.sleep(0.1)
        assert min(rows) >= 20, "the fleet never flew"
        pid1 = int(re.search(r"pid (\d+), system id 2", stdout.read_text()).group(1))
        os.kill(pid1, signal.SIGKILL)  # uav1's autopilot is gone mid-flight
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
        watch.stop.set()
        watch.join(5.0)
    text = stdout.read_text()
    assert proc.returncode == 1, (text[-2000:], err[-2000:])
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "uav1" in lines[0] and "lost" in lines[0], err
    assert "uav0: fleet: uav1 failed" in lines[0] and "uav0 sent to RTL" in lines[0], err
    log0 = (out / "logs" / "uav0.mavlink_bridge.log").read_text()
    assert "fleet: uav1 failed" in log0 and "fly: RTL commanded" in log0, log0[-3000:]
    assert 6 in watch.modes, watch.modes  # ArduCopter RTL, on uav0's own autopilot
    for pid in re.findall(r"SITL: instance \d+ on \S+, speed-up 10, pid (\d+)", text):
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(
            f"/proc/{pid}/status").read_text()
    flown = [read_rows(f) for f in sorted(glob.glob(str(out / "flight_*" / "flight.csv")))]
    assert len(flown) == 2 and all(r[-1, 0] < 80.0 for r in flown)  # kept, unfinished
