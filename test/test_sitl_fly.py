"""`uavjam fly` against the real ArduCopter SITL (issue 10, items 2, 4 and 5).

Each test starts its own SITL instance (-I N, own working dir, --speedup 10) and stops it by
PID (UAVJAM_SITL_INSTANCE_BASE, default 0, shifts every instance: parallel runs on one machine
stay apart). The flights use config/scenarios/sitl_short.yaml (the Table I geometry, an 80 s
flight at 30 m) so the whole file takes a few minutes, except one: Table I itself (300 s at
100 m), its known plan offboard. The flown secrecy is recomputed here from
flight.csv with plain numpy from MODEL.md section 3, not with uavjam's evaluator.
"""
from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

from uavjam_ros.mavlink.sitl import Sitl, bundle_dir
from uavjam_ros.planfile import read_plan

from terminal import sigint_default

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "config" / "scenarios" / "sitl_short.yaml"
SPEEDUP = 10.0
INSTANCE_BASE = int(os.environ.get("UAVJAM_SITL_INSTANCE_BASE", "0"))
EULER = 0.5772156649


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("plans")
    out = {}
    for obj in ("known", "expected"):
        p = d / f"{obj}.json"
        r = cli("plan", "--scenario", str(SHORT), "--objective", obj, "--eve", "150,250",
                "--out", str(p), "--quiet")
        assert r.returncode == 0, r.stderr
        out[obj] = p
    # one flight of Table I itself (300 s, 100 m up): its known plan, offboard
    p = d / "known_table1.json"
    r = cli("plan", "--objective", "known", "--eve", "150,250", "--out", str(p), "--quiet")
    assert r.returncode == 0, r.stderr
    out["known_table1"] = p
    return out


def test_bundle_is_found_and_a_missing_one_is_a_clear_failure(monkeypatch, tmp_path):
    assert (bundle_dir() / "arducopter").is_file()
    monkeypatch.setenv("UAVJAM_ARDUPILOT_SITL", str(tmp_path))
    from uavjam_ros.errors import SitlNotFound
    with pytest.raises(SitlNotFound, match="set UAVJAM_ARDUPILOT_SITL"):
        bundle_dir()


# ---- an evaluator of our own (MODEL.md section 3), plain numpy -----------------------------
def _rate(sinr):
    return np.log2(1.0 + sinr)


def secrecy_at(sc, q, pa, pu, pts):
    """S(w) for each ground point w: (1/N) sum_n max(0, R_b[n] - R_e[n](w))."""
    g0 = 10 ** (sc.beta0_db / 10)
    psi, h = sc.path_loss_exponent, sc.altitude_m
    a, b = np.array(sc.alice_m[:2]), np.array(sc.bob_m[:2])
    d_b = np.sum((q - b) ** 2, axis=1) + h * h
    sinr_b = math.exp(-EULER) * pa * g0 * np.linalg.norm(b - a) ** (-psi) / (pu * g0 / d_b + 1)
    d_w = np.sum((q[:, None, :] - pts[None, :, :]) ** 2, axis=2) + h * h
    d_aw = np.linalg.norm(pts - a, axis=1)
    sinr_e = pa[:, None] * g0 * d_aw[None, :] ** (-psi) / (pu[:, None] * g0 / d_w + 1)
    return np.maximum(_rate(sinr_b)[:, None] - _rate(sinr_e), 0.0).mean(axis=0)


def region_points(sc, spacing=10.0):
    """Eve's region E: ground ellipse (foci Alice, Bob, 2a) minus the guard discs."""
    a, b = np.array(sc.alice_m[:2]), np.array(sc.bob_m[:2])
    c = (a + b) / 2
    r = sc.ellipse_a_m
    xs = np.arange(c[0] - r, c[0] + r + 1e-9, spacing)
    ys = np.arange(c[1] - r, c[1] + r + 1e-9, spacing)
    p = np.array(np.meshgrid(xs, ys)).reshape(2, -1).T
    da, db = np.linalg.norm(p - a, axis=1), np.linalg.norm(p - b, axis=1)
    keep = (da + db <= 2 * r) & (da > sc.guard_alice_m) & (db > sc.guard_bob_m)
    return p[keep]


def flown_states(plan, rows):
    """Per slot: position at the slot's end (linear between rows), jamming at mid-slot."""
    t = rows[:, 0]
    te = plan.slot_s * np.arange(1, plan.n_slots + 1)
    q = np.column_stack([np.interp(te, t, rows[:, 1]), np.interp(te, t, rows[:, 2])])
    idx = [max(i for i in range(len(t)) if t[i] <= m) if t[0] <= m else 0
           for m in te - plan.slot_s / 2]
    pu = np.nan_to_num(rows[idx, 4])
    return q, pu


def read_rows(path):
    lines = Path(path).read_text().splitlines()
    assert lines[0] == "t_s,x_m,y_m,z_m,jam_power_w,source_power_w"
    return np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


def start(instance: int, **params: float) -> Sitl:
    return Sitl(instance=INSTANCE_BASE + instance, speedup=SPEEDUP, params=params).start()


# ---- flights ------------------------------------------------------------------------------
CASES = [("known_table1", "offboard", 1), ("known", "mission", 2), ("expected", "offboard", 3),
         ("expected", "mission", 4)]


@pytest.mark.parametrize("objective, mode, instance", CASES)
def test_fly_plan_in_sitl_and_score_it_independently(plans, tmp_path, objective, mode, instance):
    plan = read_plan(plans[objective])
    sc = plan.scenario
    out = tmp_path / "out"
    with start(instance) as s:
        t0 = time.monotonic()
        r = cli("fly", str(plans[objective]), "--connect", s.url, "--mode", mode,
                "--out", str(out))
        wall = time.monotonic() - t0
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ready to arm" in r.stderr  # progress while the autopilot boots
    rows = read_rows(out / "flight.csv")
    rep = json.loads((out / "flight.json").read_text())
    assert (out / "flight.png").stat().st_size > 10_000
    T = plan.n_slots * plan.slot_s
    # >= 4 Hz on the slot clock, covering the whole schedule
    assert rows[0, 0] <= 0.3 and rows[-1, 0] >= T - 0.3
    assert np.min(np.diff(rows[:, 0])) > 0 and np.percentile(np.diff(rows[:, 0]), 99) <= 0.25
    # altitude held, positions in the plan frame near the plan's start and end
    mid = (rows[:, 0] > 5) & (rows[:, 0] < T - 5)
    assert np.all(np.abs(rows[mid, 3] - sc.altitude_m) < 3.0)
    assert np.hypot(*(rows[0, 1:3] - sc.q0_m)) < 3.0
    # Alice's column is the plan's schedule at t_s
    k = np.clip(np.floor(rows[:, 0] / plan.slot_s).astype(int), 0, plan.n_slots - 1)
    assert np.allclose(rows[:, 5], plan.source_power_w[k], rtol=1e-5)

    # secrecy recomputed here, at the candidates exactly and over E on our own grid
    q_f, pu_f = flown_states(plan, rows)
    cand = np.array([c[:2] for c in sc.eve_candidates_m])
    s_plan = secrecy_at(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w, cand)
    s_flown = secrecy_at(sc, q_f, plan.source_power_w, pu_f, cand)
    got_plan = [c["secrecy_bps_hz"] for c in rep["planned"]["at_candidates"]]
    got_flown = [c["secrecy_bps_hz"] for c in rep["flown"]["at_candidates"]]
    assert np.allclose(got_plan, s_plan, rtol=1e-6, atol=1e-9)
    assert np.allclose(got_flown, s_flown, rtol=1e-6, atol=1e-9)
    pts = region_points(sc)
    e_plan = secrecy_at(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w, pts).mean()
    e_flown = secrecy_at(sc, q_f, plan.source_power_w, pu_f, pts).mean()
    assert rep["planned"]["expected_bps_hz"] == pytest.approx(e_plan, rel=0.03)
    assert rep["flown"]["expected_bps_hz"] == pytest.approx(e_flown, rel=0.03)
    # the flight keeps most of the plan (the targets themselves are bench/bench_flight.py's)
    if objective.startswith("known"):
        assert s_flown[0] >= (0.9 if mode == "offboard" else 0.75) * s_plan[0]
    else:
        assert e_flown >= (0.9 if mode == "offboard" else 0.75) * e_plan

    # horizontal error against the plan at the same time, recomputed
    tk = np.concatenate([[0.0], plan.slot_s * np.arange(1, plan.n_slots + 1)])
    qk = np.vstack([sc.q0_m, plan.q_xy_m])
    inside = rows[:, 0] <= T
    ex = np.interp(rows[inside, 0], tk, qk[:, 0]) - rows[inside, 1]
    ey = np.interp(rows[inside, 0], tk, qk[:, 1]) - rows[inside, 2]
    assert rep["max_horizontal_error_m"] == pytest.approx(float(np.max(np.hypot(ex, ey))),
                                                          abs=1e-3)
    if mode == "offboard":
        # <= 5 m wherever the ground station kept streaming: on a machine so loaded that fly
        # was starved for over 2.5 s of autopilot time (0.25 s of wall time at 10x), the
        # vehicle coasted on its last setpoint; those spans (and 5 s after) are excluded, and
        # they must stay a small part of the flight
        err = np.hypot(ex, ey)
        excl = np.zeros(len(err), bool)
        for a, b in rep["setpoint_gaps"]:
            excl |= (rows[inside, 0] >= a) & (rows[inside, 0] <= b + 5.0)
        assert excl.mean() <= 0.25, rep["setpoint_gaps"]
        assert np.max(err[~excl]) <= 5.0, (np.max(err[~excl]), rep["setpoint_gaps"])
    assert rep["lateness"] and all(x["lateness_s"] is not None for x in rep["lateness"])

    # emitted power against the schedule
    floor_w = sc.uav_power_peak_w * 1e-6  # the default floor: 60 dB below full scale
    jam = rows[:, 4]
    assert not np.any(np.isnan(jam[rows[:, 0] > 1.0]))
    if mode == "offboard":
        # slot by slot: away from the slot edges (command latency), the decoded output is the
        # plan's power within 0.5 dB where it jams, and off where it does not
        frac = rows[:, 0] / plan.slot_s - k
        body = (frac > 0.4) & (rows[:, 0] < T - 0.5) & (rows[:, 0] > 0.5)
        p = plan.jam_power_w[k[body]]
        on = p >= floor_w
        ok_on = np.abs(10 * np.log10(np.maximum(jam[body][on], 1e-30) / p[on])) <= 0.5
        ok_off = jam[body][~on] == 0
        share = (ok_on.sum() + ok_off.sum()) / body.sum()
        assert share >= 0.95, share
    else:
        # mission: the output steps through exactly the mission's servo levels, in order
        side = json.loads(_export_sidecar(plans[objective], tmp_path).read_text())
        levels = [e["power_w"] for e in side["servo_events"]]
        seen = [jam[0]] + [v for a, v in zip(jam[:-1], jam[1:]) if v != a]
        on_levels = [x for x in levels if x > 0]
        for v in seen:
            assert v == 0 or min(abs(10 * np.log10(v / x)) for x in on_levels) <= 0.07, v
        assert len(seen) >= 0.8 * len(side["servo_events"])
    print(f"{objective}/{mode}: wall {wall:.1f} s, "
          f"flown/planned at Eve {s_flown[0] / max(s_plan[0], 1e-12):.3f}, "
          f"expected {e_flown / max(e_plan, 1e-12):.3f}, "
          f"max err {rep['max_horizontal_error_m']:.2f} m")


def _export_sidecar(plan_path: Path, tmp: Path) -> Path:
    r = cli("export", str(plan_path), "--out", str(tmp / "exp"), "--stem", "m", "--no-score")
    assert r.returncode == 0, r.stderr
    return tmp / "exp" / "m.power.json"


# ---- faults -------------------------------------------------------------------------------
def _free_port(kind=socket.SOCK_STREAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.parametrize("scheme", ["tcp", "udpin"])
def test_no_autopilot_is_a_clear_error_within_15_s(plans, tmp_path, scheme):
    t0 = time.monotonic()
    r = cli("fly", str(plans["known"]), "--connect", f"{scheme}:127.0.0.1:{_free_port()}",
            "--out", str(tmp_path / "o"), timeout=60)
    took = time.monotonic() - t0
    assert r.returncode == 1 and took < 15, (r.returncode, took, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("uavjam fly: ") and ("no autopilot" in lines[-1]
                                                     or "cannot open" in lines[-1])
    assert not (tmp_path / "o" / "flight.csv").exists()


def test_inexpressible_plan_exit_2_with_the_reason(plans, tmp_path):
    r = cli("fly", str(plans["known"]), "--connect", "tcp:127.0.0.1:9",
            "--out", str(tmp_path / "o"), "--power-full-scale-w", "1e-6")
    assert r.returncode == 2
    assert (r.stderr.count("\n") == 1 and "cannot express the plan" in r.stderr
            and "above" in r.stderr)


def test_arming_refused_quotes_the_autopilots_reason(plans, tmp_path):
    # the battery (12.6 V in SITL) is below this arming minimum: ArduPilot refuses for ever
    with start(5, BATT_ARM_VOLT=30.0) as s:
        t0 = time.monotonic()
        r = cli("fly", str(plans["known"]), "--connect", s.url, "--out", str(tmp_path / "o"),
                "--ready-timeout-s", "20")
        took = time.monotonic() - t0
    assert r.returncode == 1, r.stderr[-1000:]
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("uavjam fly: arming refused") and "Battery" in last, last
    assert took < 60


def _start_fly(plan: Path, url: str, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "uavjam_ros.cli", "fly", str(plan),
                             "--connect", url, "--out", str(out), "--link-timeout-s", "3"],
                            cwd=REPO, preexec_fn=sigint_default,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_rows(out: Path, n: int, proc: subprocess.Popen, timeout_s: float = 120.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1][-1000:]
        f = out / ".flight.csv.part"  # in flight the rows go here; flight.csv at the end
        if f.exists():
            k = len(f.read_text().splitlines()) - 1
            if k >= n:
                return k
        time.sleep(0.1)
    raise AssertionError("the flight never started")


def test_link_lost_mid_flight_exit_1_and_the_log_is_kept(plans, tmp_path):
    out = tmp_path / "o"
    s = start(6)
    try:
        proc = _start_fly(plans["known"], s.url, out)
        try:
            k = _wait_rows(out, 100, proc)
            s.proc.kill()  # the autopilot is gone mid-flight
            s.proc.wait(10)
            _, err = proc.communicate(timeout=120)  # scoring and the plot follow
        finally:
            if proc.poll() is None:
                proc.kill()
    finally:
        s.stop()
    assert proc.returncode == 1, err[-1000:]
    assert "lost" in err.strip().splitlines()[-1]
    rows = read_rows(out / "flight.csv")
    assert len(rows) >= k and rows[-1, 0] < 80.0
    rep = json.loads((out / "flight.json").read_text())
    assert rep["finished"] is False and rep["rows"] == len(rows)


def test_ctrl_c_commands_rtl_then_exit_130_and_keeps_the_log(plans, tmp_path):
    from pymavlink import mavutil

    out = tmp_path / "o"
    with start(7) as s:
        proc = _start_fly(plans["known"], s.url, out)
        try:
            _wait_rows(out, 60, proc)
            watch = mavutil.mavlink_connection(s.extra_urls[0], source_system=254)
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=120)
            modes = []
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and 6 not in modes:
                m = watch.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
                if m is not None and m.get_srcSystem() == 1 and m.type != 6:
                    modes.append(m.custom_mode)
            watch.close()
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 130, err[-1000:]
    assert "RTL commanded" in err
    assert 6 in modes, modes  # ArduCopter RTL
    rows = read_rows(out / "flight.csv")
    assert len(rows) >= 60
    assert json.loads((out / "flight.json").read_text())["finished"] is False
