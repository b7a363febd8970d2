"""Mission items and mission files (issue 4, parts 1 and 2), checked against independent
computations: pymap3d directly, pymavlink's mavwp parser, the raw JSON of the .plan file."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pymap3d
import pytest

from uavjam_ros.baselines import hover, straight
from uavjam_ros.mavlink import files, geo
from uavjam_ros.mavlink import mission as mm
from uavjam_ros.errors import ExportError, HomeError, MissionBuildError
from uavjam_ros.mavlink.mission import MissionOptions, build_mission
from uavjam_ros.planfile import Plan, write_plan
from uavjam_ros.scenario import Scenario

REPO = Path(__file__).resolve().parent.parent
CMAC = (-35.363261, 149.165230, 584.0)


def table1_plan() -> Plan:
    """Table I, straight q0 -> qf, 600 slots, piecewise jamming power (feasible: mean <= avg)."""
    sc = Scenario()
    p = straight(sc)
    k = np.arange(sc.n_slots)
    p.jam_power_w = np.where(k < 100, sc.uav_power_peak_w,
                             np.where(k < 300, 0.0, 0.5 * sc.uav_power_avg_w))
    return p


def wavy_plan() -> Plan:
    """A path that is not straight: a slow sine around the straight line (feasible speed)."""
    sc = Scenario()
    p = straight(sc)
    t = np.arange(1, sc.n_slots + 1) / sc.n_slots
    p.q_xy_m = p.q_xy_m + np.column_stack([np.zeros_like(t), 20.0 * np.sin(2 * np.pi * t)])
    return p


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


# ---- geo ------------------------------------------------------------------------------
def test_geo_matches_pymap3d_and_round_trips():
    home = geo.Home(*CMAC)
    lat, lon, h = geo.enu_to_geodetic(np.array([500.0, -100.0]), np.array([100.0, 100.0]), 100.0,
                                      home)
    ref = pymap3d.enu2geodetic(500.0, 100.0, 100.0, *CMAC)
    assert (lat[0] == pytest.approx(ref[0], abs=1e-12)
            and lon[0] == pytest.approx(ref[1], abs=1e-12))
    # 500 m east at -35.36 deg is about 0.0055 deg of longitude: a sanity check of the axis order
    assert lon[0] - CMAC[1] == pytest.approx(500.0 / (111320.0 * math.cos(math.radians(CMAC[0]))),
                                             rel=5e-3)
    e, n, u = geo.geodetic_to_enu(lat, lon, h, home)
    np.testing.assert_allclose(e, [500.0, -100.0], atol=1e-6)
    np.testing.assert_allclose(n, [100.0, 100.0], atol=1e-6)


@pytest.mark.parametrize("text", ["91,0,0", "-35,181,0", "nan,0,0", "1,2", "a,b,c", "0,0,inf",
                                  "90,0,0"])
def test_bad_home_is_refused(text):
    with pytest.raises(HomeError):
        geo.parse_home(text)


def test_default_home_is_cmac():
    assert geo.CMAC.as_list() == list(CMAC)
    assert MissionOptions().home == geo.CMAC


# ---- mission items --------------------------------------------------------------------
def test_table1_mission_layout_ardupilot():
    plan = table1_plan()
    m = build_mission(plan)
    it = m.items
    assert [i.seq for i in it] == list(range(len(it)))
    assert it[0].command == mm.MAV_CMD_NAV_WAYPOINT and it[0].frame == mm.MAV_FRAME_GLOBAL
    assert (it[0].x, it[0].y, it[0].z) == (round(CMAC[0] * 1e7), round(CMAC[1] * 1e7), 584.0)
    assert it[1].command == mm.MAV_CMD_NAV_TAKEOFF and it[1].z == pytest.approx(100.0)
    assert it[-1].command == mm.MAV_CMD_NAV_RETURN_TO_LAUNCH
    # a straight constant-speed line with three power levels: q0 + one waypoint per level
    wps = [i for i in it if i.command == mm.MAV_CMD_NAV_WAYPOINT
           and i.frame == mm.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT]
    assert len(wps) == 4 and len(it) < 20
    assert all(w.z == pytest.approx(100.0) for w in wps)
    speeds = [i.param2 for i in it if i.command == mm.MAV_CMD_DO_CHANGE_SPEED]
    assert speeds[0] == pytest.approx(3.0)            # transit at V
    assert speeds[1] == pytest.approx(600.0 / 300.0)  # |qf - q0| / T
    servos = [(i.param1, i.param2) for i in it if i.command == mm.MAV_CMD_DO_SET_SERVO]
    # off for the transit, peak, 0 W, half the average (0.005 W of 0.04 W full scale), off;
    # dbm encoding: 1100 us = 60 dB below full scale, 2000 us = full scale
    half_avg = round(1100 + 900 * (1 + math.log10(0.005 / 0.04) / 6))
    assert servos == [(9, 1000), (9, 2000), (9, 1000), (9, half_avg), (9, 1000)]
    assert m.worst_deviation_m < 1e-6
    assert m.report()["tolerance_m"] == 1.0


def test_servo_items_sit_before_the_slot_they_power():
    """DO commands run when the preceding waypoint is reached: the servo item for the level
    that starts at slot n must follow the waypoint that ends slot n-1."""
    m = build_mission(table1_plan())
    ends = dict(m.waypoint_slots)  # seq -> slot
    for ev in m.servo_events:
        prev_wp = max(s for s in ends if s < ev["seq"])
        assert ends[prev_wp] == ev["slot"] - 1
    assert [ev["slot"] for ev in m.servo_events] == [0, 100, 300]


def test_merge_reports_worst_deviation_within_tolerance_and_independent_check():
    plan = wavy_plan()
    for tol in (0.2, 1.0, 5.0):
        m = build_mission(plan, MissionOptions(tolerance_m=tol))
        assert m.worst_deviation_m <= tol + 1e-9
        # independent check: convert the items back with pymap3d, fly them at the emitted
        # speeds, compare with every slot of the plan
        home = m.home
        pts, t_s, t_cur, v = [], [], 0.0, None
        started = False
        prev = None
        for it in m.items:
            if it.command == mm.MAV_CMD_DO_CHANGE_SPEED:
                v = it.param2
            if (it.command == mm.MAV_CMD_NAV_WAYPOINT
                    and it.frame == mm.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                e, n, _ = pymap3d.geodetic2enu(it.x / 1e7, it.y / 1e7, home.alt_m + it.z,
                                               home.lat_deg, home.lon_deg, home.alt_m)
                p = np.array([e, n])
                if started:
                    t_cur += np.linalg.norm(p - prev) / v
                started = True
                pts.append(p)
                t_s.append(t_cur)
                if it.param1 > 0:
                    t_cur += it.param1
                    pts.append(p)
                    t_s.append(t_cur)
                prev = p
        pts = np.array(pts)
        t = plan.t_s
        x = np.interp(t, t_s, pts[:, 0])
        y = np.interp(t, t_s, pts[:, 1])
        dev = np.hypot(x - plan.q_xy_m[:, 0], y - plan.q_xy_m[:, 1])
        assert dev.max() == pytest.approx(m.worst_deviation_m, abs=0.05)  # degE7 rounding ~1 cm
    small = build_mission(plan, MissionOptions(tolerance_m=0.2))
    large = build_mission(plan, MissionOptions(tolerance_m=5.0))
    assert len(large.items) < len(small.items) <= 700


def test_hover_plan_uses_a_hold_and_whole_seconds_for_ardupilot():
    sc = Scenario()
    plan = hover(sc, np.array([300.0, 70.0]))
    m = build_mission(plan)
    holds = [i.param1 for i in m.items if i.command == mm.MAV_CMD_NAV_WAYPOINT and i.param1 > 0]
    assert len(holds) == 1 and holds[0] == int(holds[0]) and holds[0] > 10
    mp = build_mission(plan, MissionOptions(autopilot="px4"))
    assert m.worst_deviation_m <= 1.6 and mp.worst_deviation_m <= 1.0 + 1e-9


def test_px4_convention():
    m = build_mission(table1_plan(), MissionOptions(autopilot="px4", end_action="land"))
    assert m.items[0].command == mm.MAV_CMD_NAV_TAKEOFF  # no home item
    assert all(math.isnan(i.param4) for i in m.items
               if i.command in (mm.MAV_CMD_NAV_WAYPOINT, mm.MAV_CMD_NAV_TAKEOFF,
                                mm.MAV_CMD_NAV_LAND))
    land = m.items[-1]
    assert land.command == mm.MAV_CMD_NAV_LAND and land.z == 0.0
    e, n, _ = pymap3d.geodetic2enu(land.x / 1e7, land.y / 1e7, CMAC[2], *CMAC)
    assert (e, n) == pytest.approx((500.0, 100.0), abs=0.02)
    # files still get a home line 0
    assert m.items_with_home()[0].frame == mm.MAV_FRAME_GLOBAL
    assert len(m.items_with_home()) == len(m.items) + 1


def test_end_actions():
    assert build_mission(table1_plan(), MissionOptions(end_action="loiter")).items[-1].command \
        == mm.MAV_CMD_NAV_LOITER_UNLIM
    assert build_mission(table1_plan(), MissionOptions(end_action="land")).items[-1].command \
        == mm.MAV_CMD_NAV_LAND


def test_power_mapping_and_step():
    plan = table1_plan()
    sc = plan.scenario
    ramp = np.linspace(0, sc.uav_power_avg_w, sc.n_slots)
    plan.jam_power_w = ramp
    fine = build_mission(plan, MissionOptions(power_step_w=0.0005, tolerance_m=1.0,
                                              power_encoding="linear"))
    coarse = build_mission(plan, MissionOptions(power_step_w=0.004, power_encoding="linear"))
    assert len(fine.servo_events) > len(coarse.servo_events) >= 2
    for m, step in ((fine, 0.0005), (coarse, 0.004)):
        # the PWM rounds to 1 us = full_scale/1000
        assert m.max_power_error_w <= step + sc.uav_power_peak_w / 1000
    m = build_mission(plan, MissionOptions(servo_channel=11, pwm_min_us=1100, pwm_max_us=1900,
                                           power_full_scale_w=0.01, power_encoding="linear"))
    ev = m.servo_events[-1]
    assert ev["pwm_us"] == round(1100 + 800 * min(ev["power_w"] / 0.01, 1.0))
    assert all(i.param1 == 11 for i in m.items if i.command == mm.MAV_CMD_DO_SET_SERVO)


@pytest.mark.parametrize("kw", [dict(autopilot="inav"), dict(end_action="crash"),
                                dict(tolerance_m=0), dict(tolerance_m=float("nan")),
                                dict(servo_channel=0),
                                dict(pwm_min_us=2000, pwm_max_us=1000), dict(power_step_w=-1.0),
                                dict(max_items=3)])
def test_bad_options(kw):
    with pytest.raises(MissionBuildError):
        MissionOptions(**kw)


def test_too_many_items_is_refused_with_a_hint():
    plan = wavy_plan()
    with pytest.raises(MissionBuildError, match="raise tolerance_m"):
        build_mission(plan, MissionOptions(tolerance_m=0.001, max_items=50))


# ---- files ----------------------------------------------------------------------------
def _export(tmp_path: Path, plan: Plan, **opts) -> tuple[mm.Mission, list[Path]]:
    m = build_mission(plan, MissionOptions(**opts))
    return m, files.export(plan, m, tmp_path, files.FORMATS, "t1")


@pytest.mark.parametrize("make", [table1_plan, wavy_plan])
def test_waypoints_file_through_mavwp_gives_the_plan_coordinates(tmp_path, make):
    from pymavlink import mavwp

    plan = make()
    m, _ = _export(tmp_path, plan)
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(tmp_path / "t1.waypoints"))
    assert n == len(m.items)
    wps = [loader.wp(i) for i in range(n)]
    assert (wps[0].x, wps[0].y, wps[0].z) == pytest.approx(CMAC, abs=1e-9)
    side = json.loads((tmp_path / "t1.power.json").read_text())
    slot_of = {d["seq"]: d["slot"] for d in side["waypoint_slots"]}
    sc = plan.scenario
    checked = 0
    for w in wps:
        if w.seq not in slot_of:
            continue
        k = slot_of[w.seq]
        x, y = (sc.q0_m if k < 0 else plan.q_xy_m[k])
        assert w.command == mm.MAV_CMD_NAV_WAYPOINT and w.frame == mm.MAV_FRAME_GLOBAL_RELATIVE_ALT
        lat, lon, _ = pymap3d.enu2geodetic(x, y, sc.altitude_m, *CMAC)
        assert abs(w.x - lat) < 1e-6 and abs(w.y - lon) < 1e-6
        e, nn, _ = pymap3d.geodetic2enu(w.x, w.y, CMAC[2] + w.z, *CMAC)
        assert math.hypot(e - x, nn - y) < 0.02  # degE7 rounding: ~1 cm
        assert w.z == pytest.approx(sc.altitude_m)
        checked += 1
    assert checked == len(m.waypoint_slots)
    # every slot of the plan lies within the tolerance of the flown polyline
    poly = []
    for w in wps:
        if w.seq in slot_of:
            e, nn, _ = pymap3d.geodetic2enu(w.x, w.y, CMAC[2] + w.z, *CMAC)
            poly.append((e, nn))
    poly = np.array(poly)
    a, b = poly[:-1], poly[1:]
    for q in plan.q_xy_m:
        ab = b - a
        tt = np.clip(np.einsum("ij,ij->i", q - a, ab)
                     / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
        d = np.min(np.linalg.norm(a + tt[:, None] * ab - q, axis=1))
        assert d <= m.options.tolerance_m + 0.02


def test_plan_file_holds_the_same_items(tmp_path):
    m, _ = _export(tmp_path, wavy_plan(), autopilot="ardupilot")
    d = json.loads((tmp_path / "t1.plan").read_text())
    assert d["fileType"] == "Plan" and d["version"] == 1 and d["mission"]["version"] == 2
    assert d["mission"]["firmwareType"] == 3
    assert d["mission"]["plannedHomePosition"] == list(CMAC)
    entries = d["mission"]["items"]
    body = m.items[1:]  # ArduPilot's home is in plannedHomePosition, not in the items
    assert len(entries) == len(body)
    for k, (e, it) in enumerate(zip(entries, body)):
        assert e["type"] == "SimpleItem" and e["doJumpId"] == k + 1
        assert e["command"] == it.command
        back = files.item_from_plan_entry(it.seq, e)
        assert back.differences(it) == [], k
    # and for PX4 (NaN yaw is null in JSON, as QGC writes it)
    mp = build_mission(wavy_plan(), MissionOptions(autopilot="px4"))
    doc = files.plan_document(mp)
    assert doc["mission"]["firmwareType"] == 12
    assert [files.item_from_plan_entry(it.seq, e).differences(it)
            for e, it in zip(doc["mission"]["items"], mp.items)] == [[]] * len(mp.items)
    assert doc["mission"]["items"][0]["params"][3] is None


def test_sidecar_has_the_exact_power_schedule(tmp_path):
    plan = table1_plan()
    m, _ = _export(tmp_path, plan)
    side = json.loads((tmp_path / "t1.power.json").read_text())
    assert side["schema"] == files.SIDECAR_SCHEMA
    assert side["slots"]["jam_power_w"] == plan.jam_power_w.tolist()  # exact, not rounded
    assert side["slots"]["t_s"] == plan.t_s.tolist()
    assert len(side["slots"]["pwm_us"]) == plan.n_slots
    assert side["merge"]["worst_deviation_m"] == m.worst_deviation_m
    assert side["servo"]["channel"] == 9


def test_export_is_all_or_nothing(tmp_path, monkeypatch):
    plan = table1_plan()
    m = build_mission(plan)
    calls = []

    def failing_fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return None

    monkeypatch.setattr(files.os, "fsync", failing_fsync)
    with pytest.raises(ExportError, match="No space"):
        files.export(plan, m, tmp_path, files.FORMATS, "t1")
    assert list(tmp_path.iterdir()) == []  # no file, no staging folder


# ---- CLI ------------------------------------------------------------------------------
def test_cli_export_all(tmp_path):
    pf = tmp_path / "p.json"
    write_plan(pf, table1_plan())
    out = tmp_path / "out"
    r = run_cli("export", str(pf), "--format", "all", "--home", "-35.363261,149.165230,584",
                "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["p.plan", "p.power.json", "p.waypoints"]
    assert "worst deviation" in r.stdout and "tolerance 1 m" in r.stdout
    r = run_cli("export", str(pf), "--format", "waypoints", "--out", str(tmp_path / "w"), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert sorted(Path(p).name for p in rep["files"]) == ["p.power.json", "p.waypoints"]
    assert rep["tolerance_m"] == 1.0 and rep["worst_deviation_m"] < 1e-6


def test_cli_export_reads_config(tmp_path):
    pf = tmp_path / "p.json"
    write_plan(pf, table1_plan())
    r = run_cli("export", str(pf), "--config", str(REPO / "config" / "mavlink.yaml"),
                "--servo-channel", "12", "--out", str(tmp_path / "o"), "--json")
    assert r.returncode == 0, r.stderr
    wp = (tmp_path / "o" / "p.waypoints").read_text().splitlines()
    servo = [line.split("\t") for line in wp[1:] if line.split("\t")[3] == "183"]
    assert servo and all(float(s[4]) == 12 for s in servo)


def test_cli_export_out_is_a_file_exit_2(tmp_path):
    pf = tmp_path / "p.json"
    write_plan(pf, table1_plan())
    blocker = tmp_path / "out"
    blocker.write_text("x")
    r = run_cli("export", str(pf), "--out", str(blocker))
    assert r.returncode == 2 and "not a folder" in r.stderr
    assert (blocker.read_text() == "x"
            and sorted(p.name for p in tmp_path.iterdir()) == ["out", "p.json"])


def test_cli_export_refuses_an_infeasible_plan(tmp_path):
    d = table1_plan().to_dict()
    d["slots"]["x_m"][10] += 50.0  # a jump faster than V
    pf = tmp_path / "fast.json"
    pf.write_text(json.dumps(d))
    r = run_cli("export", str(pf), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "violates constraints" in r.stderr
    assert not (tmp_path / "o").exists()


def _bad_plans(tmp_path: Path) -> dict[str, Path]:
    good = table1_plan().to_dict()
    out = {}
    p = tmp_path / "corrupt.json"
    p.write_text(json.dumps(good)[:500])
    out["corrupt"] = p
    d = json.loads(json.dumps(good))
    d["schema"] = "uavjam.plan/2"
    p = tmp_path / "schema.json"
    p.write_text(json.dumps(d))
    out["schema"] = p
    text = json.dumps(good).replace('"x_m": [', '"x_m": [NaN, ', 1)
    p = tmp_path / "nan.json"
    p.write_text(text)
    out["nan"] = p
    return out


@pytest.mark.parametrize("case", ["corrupt", "schema", "nan", "home_lat", "home_lon", "missing"])
def test_cli_export_bad_input_one_line_exit_2_no_file(tmp_path, case):
    plans = _bad_plans(tmp_path)
    good = tmp_path / "good.json"
    write_plan(good, table1_plan())
    out = tmp_path / "out"
    args = {"corrupt": [str(plans["corrupt"])], "schema": [str(plans["schema"])],
            "nan": [str(plans["nan"])], "home_lat": [str(good), "--home", "-91,149,584"],
            "home_lon": [str(good), "--home", "-35,190,584"],
            "missing": [str(tmp_path / "nope.json")]}[case]
    r = run_cli("export", *args, "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uavjam export: "), r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists() or list(out.iterdir()) == []
