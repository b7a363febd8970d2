"""Flying a fleet (issue 18 item 4) without SITL: two fakepeer.FakeVehicles (clocks 20x the
wall's, every setpoint reached at once), and the fleet's scoring against computations of our
own from MODEL.md section 8 (plain numpy, the jamming summed over the vehicles)."""
from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from test_fly_faults import signal_mid_flight
from uavjam_ros.baselines import straight
from uavjam_ros.mavlink.fakepeer import FakeVehicle, VehicleBehaviour
from uavjam_ros.mavlink.fleet import (fleet_figures, fly_fleet,
                                      min_separation, parse_connects, read_fleet)
from uavjam_ros.mavlink.flight import FlightOptions
from uavjam_ros.mavlink.mission import MissionOptions, build_mission
from uavjam_ros.mavlink.report import read_csv, secrecy_figures
from uavjam_ros.mavlink.track import plan_xy_at
from uavjam_ros.metrics import SecrecyEvaluator
from uavjam_ros.planfile import Plan, write_plan
from uavjam_ros.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "config" / "scenarios" / "sitl_short.yaml"
GUIDED, RTL, LAND = 4, 6, 9
DY_M = 40.0
EULER = 0.5772156649015329


def fleet_scenario(dy_m: float = DY_M):
    """The short scenario with two vehicles: uav0 as the scenario has it, uav1 dy_m north."""
    sc = load_scenario(SHORT)
    (x0, y0), (x1, y1) = sc.uav_start_m, sc.uav_end_m
    return load_scenario(SHORT, {"uavs": [{"id": "uav0"}, {
        "id": "uav1", "uav_start_m": [x0, y0 + dy_m], "uav_end_m": [x1, y1 + dy_m]}]})


def two_of(plan, dy_m: float = DY_M) -> Plan:
    """A fleet plan of two: the one-UAV plan of the short scenario, and its copy (track and
    jamming) dy_m north, starting and ending there (fleet_scenario)."""
    q = np.stack([plan.q_xy_m, plan.q_xy_m + [0.0, dy_m]])
    return Plan(fleet_scenario(dy_m), plan.objective, q, plan.source_power_w,
                np.stack([plan.jam_power_w] * 2), extra=dict(plan.extra))


def write_fleet_plan(path: Path, plan=None) -> Path:
    """two_of(plan) as a uavjam.plan/2 file; without a plan, the straight one (each vehicle
    at its average powers: straight(fleet_scenario()))."""
    write_plan(path, straight(fleet_scenario()) if plan is None else two_of(plan))
    return path


@pytest.fixture(scope="module")
def plan():
    return straight(load_scenario(SHORT))


@pytest.fixture(scope="module")
def fleet_file(tmp_path_factory) -> Path:
    return write_fleet_plan(tmp_path_factory.mktemp("fleet") / "fleet.json")


@pytest.fixture(scope="module")
def fleet_plan(fleet_file):
    return read_fleet(fleet_file)[0]


@pytest.fixture(scope="module")
def vehicles(fleet_file):
    return [replace(v, mission=build_mission(v.plan, MissionOptions()))
            for v in read_fleet(fleet_file)[1]]


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


# ---- the plan file and the scoring ------------------------------------------------------------
def test_read_fleet_takes_a_plan_1_as_one_vehicle_and_a_plan_2_per_vehicle(plan, fleet_file,
                                                                          tmp_path):
    one = tmp_path / "one.json"
    write_plan(one, plan)
    p1, (v,) = read_fleet(one)
    assert p1.k == 1 and v.id == "uav0" and np.array_equal(v.plan.q_xy_m, plan.q_xy_m)
    p2, (a, b) = read_fleet(fleet_file)
    assert p2.k == 2 and (a.id, b.id) == ("uav0", "uav1")
    assert np.allclose(b.plan.q_xy_m - a.plan.q_xy_m, [0.0, DY_M])
    assert np.allclose(b.plan.scenario.q0_m, plan.scenario.q0_m + [0.0, DY_M])
    assert np.array_equal(b.plan.source_power_w, plan.source_power_w)
    assert np.array_equal(b.plan.jam_power_w, plan.jam_power_w)


def test_parse_connects_takes_one_url_or_an_id_per_vehicle():
    assert parse_connects(["tcp:127.0.0.1:5760"]) == {"": "tcp:127.0.0.1:5760"}
    assert parse_connects(["uav0=tcp:a:1", "uav1=udpin:b:2"]) == {"uav0": "tcp:a:1",
                                                                   "uav1": "udpin:b:2"}
    for bad in (["uav0=tcp:a:1", "uav0=tcp:a:2"], ["tcp:a:1", "uav1=tcp:a:2"]):
        with pytest.raises(Exception, match="connect:"):
            parse_connects(bad)


def secrecy_brute(sc, qs, zs, pa, pus, pts):
    """S(w), MODEL.md section 8, slot by slot and vehicle by vehicle in plain Python loops."""
    g0 = 10 ** (sc.beta0_db / 10)
    psi = sc.path_loss_exponent
    a, b = np.array(sc.alice_m[:2]), np.array(sc.bob_m[:2])
    c_ab = g0 * np.linalg.norm(b - a) ** (-psi)
    out = np.zeros(len(pts))
    N = len(pa)
    for n in range(N):
        jb = sum(pus[k][n] * g0 / (np.sum((qs[k][n] - b) ** 2) + zs[k] ** 2)
                 for k in range(len(qs)))
        rb = math.log2(1 + math.exp(-EULER) * pa[n] * c_ab / (jb + 1))
        for i, w in enumerate(pts):
            jw = sum(pus[k][n] * g0 / (np.sum((qs[k][n] - w) ** 2) + zs[k] ** 2)
                     for k in range(len(qs)))
            caw = g0 * np.linalg.norm(w - a) ** (-psi)
            out[i] += max(0.0, rb - math.log2(1 + pa[n] * caw / (jw + 1)))
    return out / N


def fleet_of_two(altitude_1_m: float):
    """sitl_short with a second vehicle 60 m north at altitude_1_m (the first at 30 m)."""
    return load_scenario(SHORT, {"uavs": [
        {"uav_start_m": [60.0, 80.0], "uav_end_m": [240.0, 80.0]},
        {"uav_start_m": [60.0, 140.0], "uav_end_m": [240.0, 140.0],
         "altitude_m": altitude_1_m}]})


def test_fleet_secrecy_sums_the_jamming_as_model_section_8_says(plan):
    """The flight's fleet scoring (metrics.SecrecyEvaluator with K states) against a brute
    force written from MODEL.md section 8."""
    sc = fleet_of_two(55.0)
    ev = SecrecyEvaluator(sc)
    rng = np.random.default_rng(5)
    N = 12
    q = np.stack([plan.q_xy_m[:N], plan.q_xy_m[:N] + [30.0, 45.0]])
    z = np.array([30.0, 55.0])
    pa = plan.source_power_w[:N]
    pu = rng.uniform(0, sc.uav_power_peak_w, (2, N))
    pts = ev.points_xy_m[rng.choice(len(ev.points_xy_m), 25, replace=False)]
    got = ev.secrecy_per_point(q, pa, pu, pts, ev.channel.c_aw(pts))
    assert np.allclose(got, secrecy_brute(sc, q, z, pa, pu, pts), rtol=1e-10, atol=1e-12)
    # two jammers at one place, each with half the power, are one with all of it
    ev_30 = SecrecyEvaluator(fleet_of_two(30.0))
    half = ev_30.secrecy_per_point(np.stack([q[0], q[0]]), pa,
                                   np.stack([pu[0] / 2, pu[0] / 2]), pts, ev.channel.c_aw(pts))
    one = SecrecyEvaluator(plan.scenario).secrecy_per_point(q[0], pa, pu[0], pts,
                                                            ev.channel.c_aw(pts))
    assert np.allclose(half, one, rtol=1e-12)


def test_a_fleet_of_one_scores_like_the_single_vehicle_report(plan):
    ev = SecrecyEvaluator(plan.scenario)
    got = fleet_figures(ev, plan.q_xy_m[None], plan.source_power_w, plan.jam_power_w[None])
    want = secrecy_figures(plan)
    assert got["expected_bps_hz"] == pytest.approx(want["expected_bps_hz"], rel=1e-12)
    assert got["worst_bps_hz"] == pytest.approx(want["worst_bps_hz"], rel=1e-12, abs=1e-15)
    assert [c["secrecy_bps_hz"] for c in got["at_candidates"]] == pytest.approx(
        [c["secrecy_bps_hz"] for c in want["at_candidates"]], rel=1e-12)


def test_min_separation_against_a_dense_resampling():
    t1 = np.linspace(0, 10, 37)
    t2 = np.linspace(0.3, 9.5, 23)
    a = np.column_stack([t1, 5 * t1, np.zeros_like(t1), np.full_like(t1, 30.0)])
    b = np.column_stack([t2, 50 - 4 * t2, 3 + 0 * t2, np.full_like(t2, 32.0)])
    got = min_separation({"uav0": a, "uav1": b})
    # both tracks are straight: the distance is convex in t, its minimum found on a fine grid
    tt = np.linspace(0.3, 9.5, 200001)
    d = np.sqrt((5 * tt - (50 - 4 * tt)) ** 2 + 9 + 4)
    assert got["min_m"] == pytest.approx(d.min(), abs=0.05)
    assert got["pair"] == ["uav0", "uav1"] and abs(got["at_s"] - tt[d.argmin()]) < 0.3


# ---- flying two fakes -------------------------------------------------------------------------
def fly_two(fleet_plan, vehicles, fakes, out, **kw):
    urls = {v.id: f.url for v, f in zip(vehicles, fakes)}
    return fly_fleet(fleet_plan, vehicles, urls, out, FlightOptions(**kw),
                     progress=lambda s: None)


class LateVehicle(FakeVehicle):
    """A FakeVehicle that ignores setpoints for `late_s` wall seconds after arming: it reaches
    its start that much after the others."""

    late_s = 1.5
    reached_wall = None

    def _handle(self, m):
        if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
            if self._armed_ms is None or time.monotonic() - self.armed_wall < self.late_s:
                return
            if self.reached_wall is None:
                self.reached_wall = time.monotonic()
        elif m.get_type() == "COMMAND_LONG" and int(m.command) == 400 and m.param1 == 1:
            self.armed_wall = time.monotonic()
        super()._handle(m)


def test_two_vehicles_wait_for_each_other_fly_on_one_clock_and_write_the_files(
        fleet_plan, vehicles, tmp_path):
    out = tmp_path / "out"
    with FakeVehicle(system_id=1) as a, LateVehicle(system_id=2) as b:
        t0 = time.monotonic()
        res = fly_two(fleet_plan, vehicles, (a, b), out)
        assert res.exit_code == 0, res.message
        assert a.modes[-1] == RTL and b.modes[-1] == RTL
        assert RTL not in a.modes[:-1]  # a held GUIDED at its start while b was late
    assert b.reached_wall is not None and b.reached_wall - t0 > 1.0
    assert sorted(p.name for p in out.iterdir()) == ["flight.json", "flight.png", "uav0", "uav1"]
    rep = json.loads((out / "flight.json").read_text())
    assert rep["status"] == "finished" and rep["vehicles"] == ["uav0", "uav1"]
    assert rep["clock_start_spread_s"] < 0.25  # one clock: both started together
    assert {r["system_id"] for r in rep["results"].values()} == {1, 2}
    T = vehicles[0].plan.n_slots * vehicles[0].plan.slot_s
    for v in vehicles:
        rows = read_csv(out / v.id / "flight.csv")
        # the fake streams a position per 0.8 s of its clock (more on a loaded machine)
        assert rows[0, 0] <= 2.0 and rows[-1, 0] >= T - 2.0
        # near where its own plan is then (the fake jumps to each setpoint; 50 ms of wall
        # jitter on a loaded machine is 1 s of its clock, 2.25 m of this plan)
        assert np.hypot(*(rows[0, 1:3] - plan_xy_at(v.plan, rows[:1, 0])[0])) < 5.0
    # the fakes are where they are told: the flown fleet keeps the planned secrecy, and the
    # separation is the 40 m offset
    assert rep["flown"]["expected_bps_hz"] >= 0.95 * rep["planned"]["expected_bps_hz"]
    assert rep["separation"]["planned"]["min_m"] == pytest.approx(DY_M, abs=1e-9)
    assert rep["separation"]["flown"]["min_m"] == pytest.approx(DY_M, abs=1.0)
    assert (out / "flight.png").stat().st_size > 10_000


def test_one_vehicle_that_aborts_sends_the_other_to_rtl(fleet_plan, vehicles, tmp_path):
    """uav1's autopilot lands on its own 20 s (its time) after arming: uav0 gets RTL."""
    out = tmp_path / "out"
    with FakeVehicle(system_id=1) as a, \
            FakeVehicle(VehicleBehaviour(own_mode=LAND, own_mode_after_s=20.0),
                        system_id=2) as b:
        res = fly_two(fleet_plan, vehicles, (a, b), out)
        time.sleep(0.3)
        assert a.modes[-1] == RTL
        assert b.modes[-1] == GUIDED  # nothing of ours after uav1's autopilot took over
    assert res.exit_code == 1 and res.message.startswith("uav1: aborted by the vehicle")
    rep = json.loads((out / "flight.json").read_text())
    assert rep["status"] == "failed" and rep["results"]["uav0"]["exit_code"] == 130
    assert read_csv(out / "uav0" / "flight.csv")[-1, 0] < 40.0  # ended early


def test_a_lost_link_sends_the_other_vehicle_to_rtl(fleet_plan, vehicles, tmp_path):
    out = tmp_path / "out"
    with FakeVehicle(system_id=1) as a, FakeVehicle(system_id=2) as b:
        threading.Timer(2.0, lambda: setattr(b, "silent", True)).start()
        res = fly_two(fleet_plan, vehicles, (a, b), out, link_timeout_s=1.0)
        assert a.modes[-1] == RTL
    assert res.exit_code == 1 and res.message.startswith("uav1: link to")


def test_duplicate_system_ids_are_refused_before_anything_is_commanded(fleet_plan, vehicles,
                                                                      tmp_path):
    with FakeVehicle(system_id=1) as a, FakeVehicle(system_id=1) as b:
        res = fly_two(fleet_plan, vehicles, (a, b), tmp_path / "out")
        assert a.modes == [] and b.modes == [] and not a.armed and not b.armed
    assert res.exit_code == 2 and "\n" not in res.message
    assert "both answer as system 1" in res.message and "SYSID_THISMAV" in res.message
    assert not (tmp_path / "out").exists()


def test_cli_flies_the_fleet_and_sigterm_sends_every_vehicle_to_rtl(fleet_file, tmp_path):
    with FakeVehicle(system_id=1) as a, FakeVehicle(system_id=2) as b:
        r = cli("fly", str(fleet_file), "--connect", a.url, "--out", str(tmp_path / "x"))
        assert r.returncode == 2 and "give --connect ID=URL for each" in r.stderr
        r = cli("fly", str(fleet_file), "--connect", f"uav0={a.url}", "--connect",
                f"uav7={b.url}", "--replan-late-s", "3", "--out", str(tmp_path / "x"))
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
        assert "vehicles are uav0, uav1, --connect names uav0, uav7" in r.stderr
        assert not a.modes and not b.modes and not (tmp_path / "x").exists()
        out = tmp_path / "out"
        rc, so, err = signal_mid_flight(["fly", str(fleet_file), "--connect", f"uav0={a.url}",
                                         "--connect", f"uav1={b.url}", "--out", str(out)],
                                        "slot clock starts", signal.SIGTERM,
                                        timeout_s=120.0)  # three scorings and a plot
        assert rc == 143, err
        assert a.modes[-1] == RTL and b.modes[-1] == RTL
    assert "interrupted by signal 15" in err and "smallest flown separation" in so
    rep = json.loads((out / "flight.json").read_text())
    assert rep["status"] == "interrupted"
    assert all((out / vid / "flight.csv").is_file() for vid in ("uav0", "uav1"))
