"""`fly` keeps the vehicle commanded whatever happens (issue 16 item 3), without SITL.

The autopilot is fakepeer.FakeVehicle: it acknowledges commands, reaches every setpoint at
once and runs its clock 20x the wall's, so the 80 s short flight takes about 4 s. What it
heard (the modes commanded, arming) is read from the fake itself, not from fly's report."""
from __future__ import annotations

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from uavjam_ros.baselines import hover, straight
from uavjam_ros.mavlink import flight, report
from uavjam_ros.mavlink.fakepeer import FakeVehicle, VehicleBehaviour
from uavjam_ros.mavlink.flight import FlightOptions, fly
from uavjam_ros.mavlink.mission import MissionOptions, build_mission
from uavjam_ros.mavlink.report import CsvWriter
from uavjam_ros.metrics import SecrecyEvaluator, evaluate_plan
from uavjam_ros.planfile import write_plan
from uavjam_ros.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "config" / "scenarios" / "sitl_short.yaml"
GUIDED, RTL = 4, 6


@pytest.fixture(scope="module")
def plan():
    return straight(load_scenario(SHORT))


@pytest.fixture(scope="module")
def plan_file(plan, tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("plan") / "straight.json"
    write_plan(p, plan)
    return p


def fly_on(plan, fake: FakeVehicle, out: Path, **kw):
    mission = build_mission(plan, MissionOptions())
    return fly(plan, mission, fake.url, out, FlightOptions(**kw), progress=lambda s: None)


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_calm_flight_on_the_fake_vehicle_finishes_and_ends_with_rtl(plan, tmp_path):
    with FakeVehicle() as fake:
        res = fly_on(plan, fake, tmp_path / "out")
        assert res.exit_code == 0, res.message
        assert fake.modes[-1] == RTL
    rep = json.loads((tmp_path / "out" / "flight.json").read_text())
    assert rep["status"] == "finished" and rep["finished"] and rep["aborted"] is None


def test_a_mode_the_vehicle_chose_itself_aborts_the_flight_and_is_not_commanded_again(
        plan, tmp_path):
    """A geofence RTL 20 s (autopilot time) after arming: before, fly called it a success."""
    with FakeVehicle(VehicleBehaviour(own_mode=RTL, own_mode_after_s=20.0)) as fake:
        res = fly_on(plan, fake, tmp_path / "out")
        time.sleep(0.3)
        commanded = list(fake.modes)
    assert res.exit_code == 1
    assert res.message.startswith("aborted by the vehicle") and "Fence Breach" in res.message
    assert commanded[-1] == GUIDED  # no RTL/LAND of ours after the vehicle took over
    rep = json.loads((tmp_path / "out" / "flight.json").read_text())
    assert rep["status"] == "aborted" and not rep["finished"]
    assert "Fence Breach" in rep["aborted"]


def test_a_home_far_from_the_vehicle_is_refused_before_arming(plan, tmp_path):
    """The vehicle stands 0.02 deg (about 2.2 km) north of the plan's home."""
    with FakeVehicle(VehicleBehaviour(lat_e7=-353632620 + 200000)) as fake:
        res = fly_on(plan, fake, tmp_path / "out")
        assert not fake.armed
    assert res.exit_code == 2 and "limit 1000 m" in res.message
    assert "\n" not in res.message
    assert not (tmp_path / "out").exists()  # nothing left behind


def test_an_out_folder_without_space_is_refused_before_connecting(plan, tmp_path):
    with FakeVehicle() as fake:
        res = fly_on(plan, fake, tmp_path / "out", out_min_free_bytes=10 ** 18)
        assert fake.modes == [] and not fake.conn.clients  # never even connected
    assert res.exit_code == 2 and "MB free" in res.message
    assert not (tmp_path / "out").exists()


def test_cli_refuses_an_out_folder_it_cannot_write_in_with_one_line(plan_file):
    """/proc takes no new folder and no file, even for root (chmod would not stop root)."""
    for out in ("/proc/uavjam-fly-test", "/proc/self"):
        r = cli("fly", str(plan_file), "--connect", f"tcp:127.0.0.1:{closed_port()}",
                "--out", out)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "out: cannot write to" in lines[0], r.stderr


def test_cli_with_no_autopilot_answering_leaves_no_out_folder(plan_file, tmp_path):
    out = tmp_path / "out"
    r = cli("fly", str(plan_file), "--connect", f"tcp:127.0.0.1:{closed_port()}", "--out",
            str(out), "--connect-timeout-s", "1")
    assert r.returncode == 1, r.stderr
    assert not out.exists()


def signal_mid_flight(args: list[str], marker: str, sig: int, before=lambda: None,
                      timeout_s: float = 30.0) -> tuple[int, str, str]:
    """`uavjam ARGS`, sent `sig` 1 s after `marker` shows on its stderr (`before()` just
    before); (exit code, stdout, stderr after the marker) within timeout_s of the signal."""
    p = subprocess.Popen([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        seen = []
        for line in p.stderr:
            seen.append(line)
            if marker in line:
                break
        time.sleep(1.0)
        assert p.poll() is None, "".join(seen)
        before()
        p.send_signal(sig)
        out, err = p.communicate(timeout=timeout_s)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, out, err


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_cli_ends_on_sigterm_and_sighup_like_ctrl_c(plan_file, tmp_path, sig, code):
    """Mid-flight: RTL commanded, the logs kept, exit 128 + signal."""
    out = tmp_path / "out"
    with FakeVehicle(VehicleBehaviour(speedup=4.0)) as fake:
        n_before = []
        rc, _, err = signal_mid_flight(["fly", str(plan_file), "--connect", fake.url, "--out",
                                        str(out)], "slot clock started", sig,
                                       lambda: n_before.append(len(fake.modes)))
        assert rc == code, err
        assert RTL in fake.modes[n_before[0]:], fake.modes
    rep = json.loads((out / "flight.json").read_text())
    assert rep["status"] == "interrupted" and not rep["finished"]
    assert (out / "flight.csv").read_text().count("\n") > 2


class FullDiskWriter(CsvWriter):
    """flight.csv's writer on a disk that fills after 30 rows."""

    def _write(self, row):
        self.n = getattr(self, "n", 0) + 1
        if self.n > 30:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        super()._write(row)


def test_a_disk_that_fills_mid_flight_ends_it_with_rtl_and_leaves_no_partial_file(
        plan, tmp_path, monkeypatch):
    monkeypatch.setattr(flight, "CsvWriter", FullDiskWriter)
    out = tmp_path / "out"
    with FakeVehicle() as fake:
        res = fly_on(plan, fake, out)
        assert fake.modes[-1] == RTL
    assert res.exit_code == 1 and "No space left on device" in res.message
    assert not (out / "flight.csv").exists()
    assert sorted(p.name for p in out.iterdir()) == ["flight.json", "flight.png"]
    rep = json.loads((out / "flight.json").read_text())
    assert rep["status"] == "failed" and "No space left" in rep["message"]
    assert rep["flown_s"] < 0.5 * plan.n_slots * plan.slot_s


def _secrecy_over(ev, q, pa, pu, n):
    """Expected secrecy over E (prior weights) and at each candidate of the first n slots,
    from the per-slot rates (models' formulas through the evaluator, no evaluate_plan)."""
    rb = ev.bob_rate(q[:n], pa[:n], pu[:n])
    s_e = np.maximum(rb[:, None] - ev.eve_rate(q[:n], pa[:n], pu[:n], ev.points_xy_m,
                                               ev.c_aw), 0).mean(axis=0)
    s_c = np.maximum(rb[:, None] - ev.eve_rate(q[:n], pa[:n], pu[:n], ev.candidates_xy_m,
                                               ev.c_ac), 0).mean(axis=0)
    return float(ev.weights @ s_e), s_c


def test_an_interrupted_flight_is_scored_over_the_slots_it_flew(plan, tmp_path):
    """Stopped at slot 40 of 160 (t = 20 s): flight.json says so, both sides are scored over
    the slots flown (recomputed here from flight.csv), waypoints never reached have no
    lateness and flight.png's flown curve ends at the last slot flown."""
    stop = threading.Event()

    def on_sample(s):
        if s.t_s is not None and s.t_s >= 20.0:
            stop.set()
    out = tmp_path / "out"
    with FakeVehicle() as fake:
        res = fly(plan, build_mission(plan, MissionOptions()), fake.url, out, FlightOptions(),
                  progress=lambda s: None, on_sample=on_sample, stop=stop)
        assert fake.modes[-1] == RTL
    assert res.exit_code == 130, res.message
    rep = json.loads((out / "flight.json").read_text())
    rows = report.read_csv(out / "flight.csv")
    t_end = rows[-1, 0]
    assert 20.0 <= t_end < 40.0
    n = int(np.sum(plan.t_s <= t_end))  # the slots that ended while the flight logged
    assert rep["slots_flown"] == n and rep["slots_planned"] == plan.n_slots == 160
    assert 40 <= n < 160 and rep["status"] == "interrupted"
    ev = SecrecyEvaluator(plan.scenario)
    te = plan.t_s[:n]
    q = np.column_stack([np.interp(te, rows[:, 0], rows[:, j]) for j in (1, 2)])
    pu = rows[np.searchsorted(rows[:, 0], te - 0.5 * plan.slot_s, side="right") - 1, 4]
    pa = plan.source_power_w
    e_fl, c_fl = _secrecy_over(ev, q, pa, np.nan_to_num(pu), n)
    e_pl, c_pl = _secrecy_over(ev, plan.q_xy_m, pa, plan.jam_power_w, n)
    assert rep["flown"]["expected_bps_hz"] == pytest.approx(e_fl, rel=1e-9)
    assert rep["planned"]["expected_bps_hz"] == pytest.approx(e_pl, rel=1e-9)
    assert [c["secrecy_bps_hz"] for c in rep["flown"]["at_candidates"]] == \
        pytest.approx(list(c_fl), rel=1e-9)
    assert [c["secrecy_bps_hz"] for c in rep["planned"]["at_candidates"]] == \
        pytest.approx(list(c_pl), rel=1e-9)
    assert rep["ratio_expected"] == pytest.approx(e_fl / e_pl, rel=1e-9)
    e_all, _ = _secrecy_over(ev, plan.q_xy_m, pa, plan.jam_power_w, plan.n_slots)
    assert rep["planned_whole"]["expected_bps_hz"] == pytest.approx(e_all, rel=1e-9)
    assert abs(e_all - e_pl) > 1e-3 * e_all  # the comparison did change
    late = rep["lateness"]
    never = [w for w in late if w["planned_s"] > t_end + 30.0]
    assert never and all(w["lateness_s"] is None and w["reached_s"] is None for w in never)
    assert all(w["lateness_s"] is not None for w in late if w["planned_s"] <= t_end)
    assert all(w["lateness_s"] is None or w["lateness_s"] > -5.0 for w in late)
    cur = report.secrecy_curves(plan, rows, rep["slots_flown"])
    assert cur["flown"][0][-1] == plan.t_s[n - 1] and len(cur["planned"][0]) == 160
    assert cur["flown"][1][-1] == pytest.approx(e_fl, rel=1e-9)


def test_flight_png_of_a_known_eve_plan_plots_the_secrecy_at_eve(plan):
    """A hover baseline on Eve candidate 0 (a NEEDS_EVE plan): the curve's last value is the
    plan's secrecy at that candidate (evaluate_plan's figure), not the expected over E."""
    sc = plan.scenario
    eve = np.array(sc.eve_candidates_m[0][:2], float)
    hp = hover(sc, eve)
    rows = np.column_stack([np.r_[0.0, hp.t_s], np.vstack([sc.q0_m, hp.q_xy_m]),
                            np.full(hp.n_slots + 1, sc.altitude_m),
                            np.r_[hp.jam_power_w[0], hp.jam_power_w],
                            np.r_[hp.source_power_w[0], hp.source_power_w]])
    cur = report.secrecy_curves(hp, rows, hp.n_slots)
    m = evaluate_plan(hp, exact=False)
    assert "at Eve (150, 250)" in cur["ylabel"]
    for side in ("planned", "flown"):
        assert cur[side][1][-1] == pytest.approx(m.at_candidates[0].secrecy_bps_hz, rel=1e-9)
    assert cur["planned"][1][-1] > 2 * m.expected_bps_hz > 0  # not the mean over E
    e_curve = report.secrecy_curves(plan, rows[:0], 0)  # the straight plan: over E
    assert e_curve["ylabel"].startswith("expected secrecy over E")
    assert e_curve["planned"][1][-1] == pytest.approx(
        evaluate_plan(plan, exact=False).expected_bps_hz, rel=1e-9)
