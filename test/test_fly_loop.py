"""Tracking that catches up and the closed loop (issue 16 items 1-3), on fakepeer.FakeVehicle.

What the vehicle heard (setpoints, speed commands) is read from the fake itself; the expected
values are computed here from the scenario (the straight plan flies q0 -> qf at one speed).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

from uavjam_ros import planning
from uavjam_ros.baselines import straight
from uavjam_ros.mavlink import geo
from uavjam_ros.mavlink.closedloop import splice
from uavjam_ros.mavlink.fakepeer import FakeVehicle, VehicleBehaviour, mavlink
from uavjam_ros.mavlink.flight import FlightOptions, fly
from uavjam_ros.mavlink.mission import (MissionOptions, build_mission, catch_up_speed_mps)
from uavjam_ros.mavlink.report import read_csv
from uavjam_ros.planfile import read_plan
from uavjam_ros.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "config" / "scenarios" / "sitl_short.yaml"
AUTO = 3
POS_BITS, VEL_BITS, ACC_BITS = 1 | 2 | 4, 8 | 16 | 32, 64 | 128 | 256


@pytest.fixture(scope="module")
def plan():
    return straight(load_scenario(SHORT))


def enu(lat_e7: int, lon_e7: int) -> np.ndarray:
    e, n, _ = geo.geodetic_to_enu(lat_e7 / 1e7, lon_e7 / 1e7, geo.CMAC.alt_m, geo.CMAC)
    return np.array([float(e), float(n)])


class Recorder(FakeVehicle):
    """Keeps every position setpoint (boot ms, type mask, ENU xy, east and north velocity) and
    every DO_CHANGE_SPEED (boot ms, speed); `place(xy_setpoint)` says where the vehicle goes."""

    def __init__(self, v: VehicleBehaviour | None = None):
        super().__init__(v)
        self.setpoints: list[tuple[int, int, np.ndarray, float, float]] = []
        self.speeds: list[tuple[int, float]] = []

    def place(self, lat_e7: int, lon_e7: int) -> tuple[int, int]:
        return lat_e7, lon_e7

    def _handle(self, m):
        if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
            self.setpoints.append((self.boot_ms(), int(m.type_mask), enu(m.lat_int, m.lon_int),
                                   float(m.vy), float(m.vx)))
            self.lat_e7, self.lon_e7 = self.place(int(m.lat_int), int(m.lon_int))
            return
        if m.get_type() == "COMMAND_LONG" and int(m.command) == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self.speeds.append((self.boot_ms(), float(m.param2)))
            return
        super()._handle(m)


def test_position_setpoints_carry_the_plans_velocity_feed_forward(plan, tmp_path):
    sc = plan.scenario
    v_plan = (np.asarray(sc.uav_end_m) - np.asarray(sc.uav_start_m)) / sc.flight_time_s
    with Recorder() as fake:
        res = fly(plan, build_mission(plan), fake.url, tmp_path / "out", FlightOptions(),
                  progress=lambda s: None)
        sps = list(fake.setpoints)
    assert res.exit_code == 0, res.message
    moving = [s for s in sps if np.hypot(s[3], s[4]) > 0]
    assert len(moving) > 50  # 80 s at 20x, 25 positions a wall second
    for _, mask, _, ve, vn in sps:
        assert mask & (POS_BITS | VEL_BITS) == 0  # position and velocity are used
        assert mask & ACC_BITS == ACC_BITS  # acceleration ignored
    got = np.array([[s[3], s[4]] for s in moving])
    assert np.allclose(got, v_plan, atol=1e-4), (got.min(0), got.max(0), v_plan)
    # the goto q0 setpoints hold still: zero velocity at q0
    still = [s for s in sps if s[0] < moving[0][0]]
    assert still and all(np.hypot(s[3], s[4]) == 0 for s in still)
    assert np.allclose(still[-1][2], sc.uav_start_m, atol=0.05)


class Jitter(Recorder):
    """Turbulence that never lets the vehicle settle within 1 m: it stands 2.5 m off every
    setpoint, east then west."""

    def place(self, lat_e7, lon_e7):
        xy = enu(lat_e7, lon_e7) + [2.5 if len(self.setpoints) % 2 else -2.5, 0.0]
        lat, lon, _ = geo.enu_to_geodetic(xy[0], xy[1], 30.0, geo.CMAC)
        e7 = geo.deg_to_e7([float(lat), float(lon)])
        return int(e7[0]), int(e7[1])


def test_q0_arrival_is_best_effort_when_gusts_never_allow_the_tolerance(plan, tmp_path):
    with Jitter() as fake:
        res = fly(plan, build_mission(plan), fake.url, tmp_path / "out", FlightOptions(),
                  progress=lambda s: None)
    assert res.exit_code == 0, res.message
    rep = json.loads((tmp_path / "out" / "flight.json").read_text())
    assert len(rep["notes"]) == 1 and rep["notes"][0].startswith("q0 best effort: 2.5 m off")


class StuckInAuto(Recorder):
    """In AUTO it reports q0 reached and the next waypoint current, but stays at q0 (a
    headwind it cannot beat); the last waypoint is reached 90 s after q0."""

    def __init__(self, mission):
        super().__init__()
        self.mission, self._auto_ms = mission, None

    def _tick(self, now):
        super()._tick(now)
        if self.custom_mode != AUTO:
            return
        ms = self.boot_ms()
        q0_seq, nxt = self.mission.waypoint_slots[0][0], self.mission.waypoint_slots[1][0]
        if self._auto_ms is None:
            self._auto_ms = ms
            q0 = self.mission.knots_xy_m[0]
            lat, lon, _ = geo.enu_to_geodetic(q0[0], q0[1], 30.0, geo.CMAC)
            self.lat_e7, self.lon_e7 = (int(v) for v in geo.deg_to_e7([float(lat), float(lon)]))
            self._send("mission_item_reached_send", q0_seq)
        self._send("mission_current_send", nxt)
        if ms - self._auto_ms > 90_000:
            self._send("mission_item_reached_send", self.mission.waypoint_slots[-1][0])


def test_mission_mode_commands_a_rising_speed_while_late_bounded_by_the_limit(plan, tmp_path):
    mission = build_mission(plan, MissionOptions())
    assert len(mission.waypoint_slots) == 2  # straight: q0 and qf, one segment
    with StuckInAuto(mission) as fake:
        res = fly(plan, mission, fake.url, tmp_path / "out", FlightOptions(mode="mission"),
                  progress=lambda s: None)
        speeds = [v for _, v in fake.speeds]
    assert res.exit_code == 0, res.message
    sc = plan.scenario
    dist = float(np.hypot(*(np.asarray(sc.uav_end_m) - sc.uav_start_m)))
    v_plan = dist / sc.flight_time_s
    v_max = 10.0  # WPNAV_SPEED floor: the plan's 2.25 m/s x 1.5 is below it
    assert len(speeds) >= 5
    assert speeds[0] > v_plan and all(b > a for a, b in zip(speeds, speeds[1:]))
    assert speeds[-1] > v_max - 0.05 and max(speeds) <= v_max + 1e-6
    rep = json.loads((tmp_path / "out" / "flight.json").read_text())
    # each command is dist / (time left): the vehicle never left q0
    for t, v in rep["speed_commands"]:
        want = catch_up_speed_mps(dist, sc.flight_time_s - t, v_plan, v_max)
        assert v == pytest.approx(want, abs=0.01) and (v == v_max or
                                                       v == pytest.approx(dist / (80 - t), 0.01))


def test_catch_up_speed_is_bounded():
    assert catch_up_speed_mps(100, 50, 1.0, 10) == 2.0
    assert catch_up_speed_mps(10, 50, 1.0, 10) == 1.0  # never slower than planned
    assert catch_up_speed_mps(100, 5, 1.0, 10) == 10.0
    assert catch_up_speed_mps(100, -1, 1.0, 10) == 10.0


def test_remainder_scenario_keeps_the_energy_budget(plan):
    sc = plan.scenario
    k = 60
    used = (float(plan.jam_power_w[:k + 1].sum()) * sc.slot_s,
            float(plan.source_power_w[:k + 1].sum()) * sc.slot_s)
    rest = planning.remainder_scenario(sc, [100.0, 120.0], plan.n_slots - 1 - k, used)
    assert rest.n_slots == plan.n_slots - 1 - k and list(rest.uav_start_m) == [100.0, 120.0]
    # all of the flight: what was spent plus what the rest may spend is the whole budget
    for avg_rest, avg_all, e in ((rest.uav_power_avg_w, sc.uav_power_avg_w, used[0]),
                                 (rest.source_power_avg_w, sc.source_power_avg_w, used[1])):
        assert e + avg_rest * rest.flight_time_s == pytest.approx(avg_all * sc.flight_time_s,
                                                                  rel=1e-9)
    same = planning.remainder_scenario(sc, [100.0, 120.0], 99)
    assert same.uav_power_avg_dbm == sc.uav_power_avg_dbm


class Holds(Recorder):
    """Holds its position for 10 s (autopilot) from 20 s after it leaves q0, then follows the
    setpoints at once again."""

    def __init__(self):
        super().__init__(VehicleBehaviour(speedup=4.0))
        self.t_leave: int | None = None

    def place(self, lat_e7, lon_e7):
        sp = self.setpoints[-1]
        if self.t_leave is None and np.hypot(sp[3], sp[4]) > 0:
            self.t_leave = sp[0]
        if self.t_leave is not None and 20_000 <= sp[0] - self.t_leave < 30_000:
            return self.lat_e7, self.lon_e7
        return lat_e7, lon_e7


def test_a_forced_lag_replans_once_and_the_new_schedule_is_flown(plan, tmp_path):
    out = tmp_path / "out"
    with Holds() as fake:
        res = fly(plan, build_mission(plan), fake.url, out,
                  FlightOptions(replan_late_s=3.0, replan_solve_s=6.0),
                  progress=lambda s: None)
    assert res.exit_code == 0, res.message
    rep = json.loads((out / "flight.json").read_text())
    flown = [r for r in rep["replans"] if r["status"] == "flown"]
    assert len(flown) == 1, rep["replans"]  # (a loaded machine may add a "not replanned")
    r = flown[0]
    assert r["reason"].startswith("late ")
    assert 22.0 <= r["t_s"] <= 30.0  # 3 s late plus the 1 s hold, give or take a busy CPU
    for k in ("objective_before", "objective_after", "switch_t_s", "start_m", "solve_s"):
        assert k in r
    # The remainder is the straight baseline from the start to qf in the time left (built
    # here from the scenario, not by the flight's code): the rows after the switch follow it.
    sc = plan.scenario
    rows = read_csv(out / "flight.csv")
    t_sw, start = r["switch_t_s"], np.array(r["start_m"])
    assert start[1] == pytest.approx(100.0, abs=1e-6)  # on the old track, behind it
    rest = straight(sc.replace(uav_start_m=list(start), flight_time_s=sc.flight_time_s - t_sw))
    kt = np.concatenate([[0.0], rest.t_s]) + t_sw
    kxy = np.vstack([start, rest.q_xy_m])
    after = rows[(rows[:, 0] > t_sw + 1.0) & (rows[:, 0] < sc.flight_time_s - 0.5)]
    want = np.column_stack([np.interp(after[:, 0] + 0.1, kt, kxy[:, j]) for j in (0, 1)])
    # medians: on a loaded machine a row may repeat a stale position
    assert np.median(np.hypot(*(after[:, 1:3] - want).T)) < 2.5
    # ... which is not the old schedule (the start lies behind it by the lateness)
    old = np.asarray(sc.uav_start_m) + (after[:, 0] / sc.flight_time_s)[:, None] * (
        np.asarray(sc.uav_end_m) - sc.uav_start_m)
    assert np.median(np.hypot(*(after[:5, 1:3] - old[:5]).T)) > 5.0
    assert math.isfinite(r["objective_after"])


def test_splice_keeps_the_flown_slots_and_the_slot_count(plan):
    sc = plan.scenario
    rest_sc = planning.remainder_scenario(sc, [90.0, 100.0], plan.n_slots - 1 - 50)
    rest = straight(rest_sc)
    s = splice(plan, 50, np.array([90.0, 100.0]), rest)
    assert s.n_slots == plan.n_slots
    assert np.array_equal(s.q_xy_m[:50], plan.q_xy_m[:50])
    assert np.array_equal(s.q_xy_m[50], [90.0, 100.0])
    assert np.array_equal(s.q_xy_m[51:], rest.q_xy_m)
    assert np.array_equal(s.jam_power_w[:51], plan.jam_power_w[:51])


def test_a_speed_margin_plans_at_the_design_speed_and_zero_changes_nothing(tmp_path):
    sc = load_scenario(SHORT)
    assert planning.with_speed_margin(sc, 0.0) is sc
    for m in (0.2,):  # m = 0 is the scenario itself (above)
        out = tmp_path / f"m{m}.json"
        r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "plan", "--scenario",
                            str(SHORT), "--objective", "hover", "--eve", "150,250",
                            "--speed-margin", str(m),
                            "--out", str(out), "--quiet"], cwd=REPO, capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        p = read_plan(out)
        q = np.vstack([sc.q0_m, p.q_xy_m])
        step = float(np.max(np.hypot(*np.diff(q, axis=0).T)))
        # the hover baseline flies at full design speed, hovers, flies on: its largest step is
        # exactly V / (1 + m) per slot
        assert step == pytest.approx(sc.max_speed_mps / (1 + m) * sc.slot_s, rel=1e-9)
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "plan", "--scenario", str(SHORT),
                        "--objective", "straight", "--speed-margin", "nan", "--out",
                        str(tmp_path / "bad.json")], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and r.stderr.strip().endswith("got nan")
    assert "Traceback" not in r.stderr and not (tmp_path / "bad.json").exists()
