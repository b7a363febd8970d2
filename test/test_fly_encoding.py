"""The jamming schedule in the mission (issue 10 item 1) and the flight scoring, without SITL.

Checked against the test's own decoding of the DO_SET_SERVO items (docs/MAVLINK.md formulas),
not against the library's decoder."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavjam_ros.baselines import straight
from uavjam_ros.mavlink import mission as mm
from uavjam_ros.mavlink.report import flight_report
from uavjam_ros.mavlink.track import plan_xy_at
from uavjam_ros.errors import MissionBuildError
from uavjam_ros.mavlink.mission import MissionOptions, build_mission
from uavjam_ros.planfile import write_plan
from uavjam_ros.scenario import Scenario

REPO = Path(__file__).resolve().parent.parent


def decode(pwm: float, peak_w: float) -> float:
    """docs/MAVLINK.md defaults: 1000 us off; 1100..2000 us linear in dBm over 60 dB."""
    if pwm < 1100:
        return 0.0
    dbm_peak = 10 * math.log10(peak_w * 1000)
    return 10 ** ((dbm_peak - 60 + 60 * (pwm - 1100) / 900) / 10) / 1000


def weak_jamming_plan(seed: int = 0):
    """Like the issue's known-Eve plan: off in about 40 % of the slots, on at 10 uW..0.25 mW."""
    sc = Scenario()
    p = straight(sc)
    rng = np.random.default_rng(seed)
    n = sc.n_slots
    blocks = np.repeat(rng.uniform(-5, math.log10(2.5e-4), n // 20), 20)
    p.jam_power_w = np.where(np.repeat(rng.random(n // 20) < 0.4, 20), 0.0, 10 ** blocks)
    return p


def per_slot_commanded(m, n_slots: int, peak_w: float) -> np.ndarray:
    """Walk the items: a DO_SET_SERVO after the waypoint ending slot k powers slots k+1...
    (DO commands run when the preceding NAV item completes)."""
    end_slot = dict(m.waypoint_slots)  # seq -> slot
    out = np.full(n_slots, np.nan)
    cur, start = 0.0, 0
    last_wp_slot = None
    for it in m.items:
        if it.seq in end_slot:
            last_wp_slot = end_slot[it.seq]
        if it.command == mm.MAV_CMD_DO_SET_SERVO and last_wp_slot is not None:
            s = last_wp_slot + 1
            out[start:s] = cur
            cur, start = decode(it.param2, peak_w), s
    out[start:] = cur
    return out


def test_every_power_the_plan_uses_survives_within_half_a_db():
    for seed in range(3):
        plan = weak_jamming_plan(seed)
        peak = plan.scenario.uav_power_peak_w
        m = build_mission(plan)
        got = per_slot_commanded(m, plan.n_slots, peak)
        pu = plan.jam_power_w
        on = pu > 0
        assert np.all(got[~on] == 0.0)
        err_db = np.abs(10 * np.log10(got[on] / pu[on]))
        assert (err_db.max() <= 0.5
                and m.max_power_error_db == pytest.approx(err_db.max(), abs=1e-9))
        # one servo item per 20-slot block at most (the blocks are constant)
        assert len(m.servo_events) <= plan.n_slots // 20 + 1


def test_the_old_linear_default_loses_this_schedule():
    """The issue's finding: 5 % of 40 mW steps on a watts-linear scale write down 0 W."""
    plan = weak_jamming_plan()
    lin = build_mission(plan, MissionOptions(power_encoding="linear"))
    pwms = {int(i.param2) for i in lin.items if i.command == mm.MAV_CMD_DO_SET_SERVO}
    assert pwms <= {1000, 1001, 1002, 1003, 1004, 1005, 1006, 1007}
    dbm = build_mission(plan)
    assert max(int(i.param2) for i in dbm.items if i.command == mm.MAV_CMD_DO_SET_SERVO) > 1500


def test_power_items_follow_the_db_step():
    sc = Scenario()
    plan = straight(sc)
    plan.jam_power_w = np.geomspace(1e-6, sc.uav_power_peak_w, sc.n_slots)  # 46 dB ramp
    for step in (0.1, 0.25, 0.45):
        m = build_mission(plan, MissionOptions(power_step_db=step, max_items=2000))
        levels = [e["power_w"] for e in m.servo_events]
        # a new item as soon as the power has moved more than `step` dB: every k-th slot,
        # k = floor(step / d) + 1 for a ramp of d dB per slot
        d = 10 * math.log10(sc.uav_power_peak_w / 1e-6) / (sc.n_slots - 1)
        k = math.floor(step / d) + 1
        assert abs(len(levels) - (math.ceil((sc.n_slots - 1) / k) + 1)) <= 1
        steps = np.abs(np.diff(10 * np.log10(levels)))
        assert np.all(steps > step) and np.all(steps <= step + d + 1e-9)


@pytest.mark.parametrize("kw, why", [
    (dict(power_step_db=1.0), "dB off the plan"),
    (dict(power_full_scale_w=0.001), "above the power_full_scale_w"),
    (dict(pwm_floor_us=1998, power_floor_db=120), "dB off the plan"),
])
def test_a_plan_the_mission_cannot_express_is_refused_with_the_reason(kw, why):
    plan = straight(Scenario())
    plan.jam_power_w = np.geomspace(1e-6, 0.002, plan.n_slots)
    with pytest.raises(MissionBuildError, match=why):
        build_mission(plan, MissionOptions(**kw))


def test_cli_export_reports_the_secrecy_as_flown_and_refuses_what_it_cannot_express(tmp_path):
    plan = weak_jamming_plan()
    pf = tmp_path / "p.json"
    write_plan(pf, plan)
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "export", str(pf), "--out",
                        str(tmp_path / "o"), "--json"], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    sec = rep["secrecy"]
    # independent check of the as-flown figure: the mission's ideal flight stays within the
    # merge tolerance and the powers within 0.5 dB, so the candidates' secrecy barely moves
    for p, f in zip(sec["plan"]["at_candidates"], sec["as_flown"]["at_candidates"]):
        assert f["secrecy_bps_hz"] == pytest.approx(p["secrecy_bps_hz"], rel=0.05, abs=1e-4)
    assert sec["as_flown"]["expected_bps_hz"] == pytest.approx(sec["plan"]["expected_bps_hz"],
                                                               rel=0.05)
    assert rep["power_encoding"] == "dbm" and rep["max_power_error_db"] <= 0.5
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "export", str(pf), "--out",
                        str(tmp_path / "o2"), "--power-step-db", "2"], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert (r.returncode == 2 and r.stderr.count("\n") == 1
            and "cannot express the plan" in r.stderr)


def test_encoding_is_configurable_from_the_yaml(tmp_path):
    conf = tmp_path / "m.yaml"
    conf.write_text("mavlink_bridge:\n  ros__parameters:\n    servo_channel: 10\n"
                    "uavjam_mission:\n  ros__parameters:\n    power_floor_db: 40.0\n"
                    "    power_step_db: 0.1\n")
    plan = weak_jamming_plan()
    pf = tmp_path / "p.json"
    write_plan(pf, plan)
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "export", str(pf), "--out",
                        str(tmp_path / "o"), "--config", str(conf), "--stem", "m", "--no-score"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    side = json.loads((tmp_path / "o" / "m.power.json").read_text())
    assert side["servo"]["power_floor_db"] == 40.0 and side["servo"]["channel"] == 10
    # 40 dB below 40 mW is 4 uW: the 10 uW slots are now 4 dB above the floor
    peak = plan.scenario.uav_power_peak_w
    for e in side["servo_events"]:
        if e["pwm_us"] >= 1100:
            want = 1100 + 900 * (10 * math.log10(e["power_w"] / peak) + 40) / 40
            assert e["pwm_us"] == round(want)
    conf.write_text("mavlink_bridge:\n  ros__parameters:\n    servo_channel: 10\n"
                    "uavjam_mission:\n  ros__parameters:\n    power_floor: 40.0\n")
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "export", str(pf), "--out",
                        str(tmp_path / "o"), "--config", str(conf)], cwd=REPO, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and "power_floor" in r.stderr


def test_straight_plan_of_200000_slots_merges_into_a_handful_of_items():
    sc = Scenario().replace(slot_s=300.0 / 200_000)
    plan = straight(sc)
    m = build_mission(plan)
    assert len(m.items) < 12 and m.worst_deviation_m <= 1.0


# ---- scoring of a flight log ----------------------------------------------------------------
def _rows_following(plan, dt=0.1, shift=(0.0, 0.0)):
    T = plan.n_slots * plan.slot_s
    t = np.arange(0.0, T + 1e-9, dt)
    xy = plan_xy_at(plan, t) + np.array(shift)
    k = np.clip(np.floor(t / plan.slot_s).astype(int), 0, plan.n_slots - 1)
    return np.column_stack([t, xy, np.full_like(t, plan.scenario.altitude_m),
                            plan.jam_power_w[k], plan.source_power_w[k]])


def test_flight_report_of_a_perfect_flight_is_the_plan_and_a_shift_is_measured():
    plan = weak_jamming_plan()
    m = build_mission(plan)
    rep = flight_report(plan, _rows_following(plan), m)
    for p, f in zip(rep["planned"]["at_candidates"], rep["flown"]["at_candidates"]):
        assert f["secrecy_bps_hz"] == pytest.approx(p["secrecy_bps_hz"], rel=1e-9, abs=1e-12)
    assert rep["max_horizontal_error_m"] == pytest.approx(0.0, abs=1e-9)
    assert all(abs(x["lateness_s"]) <= 0.1 + 1e-9 for x in rep["lateness"])
    rep = flight_report(plan, _rows_following(plan, shift=(3.0, 4.0)), m)
    assert rep["max_horizontal_error_m"] == pytest.approx(5.0, abs=1e-9)
