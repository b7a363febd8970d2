"""Wind in the tools (issue 16 item 4): `--wind` parsing and refusal, the wind estimate and
tracking statistics of flight.json, and one SITL flight in wind on the short scenario.

The pure parts are checked against independent computations (vector means by hand, sorted
samples, a vehicle that trails the plan by a known time). The SITL flight (UAVJAM_SITL_INSTANCE_
BASE shifts its instance) recomputes the largest error from flight.csv with plain numpy.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

from uavjam_ros.errors import FlightOptionsError
from uavjam_ros.mavlink.fakepeer import FakeAutopilot
from uavjam_ros.mavlink.flight import FlightOptions
from uavjam_ros.mavlink.report import flown_at, read_csv, row_lateness_s, stats, wind_summary
from uavjam_ros.metrics import evaluate_plan
from uavjam_ros.mavlink.sitl import Sitl, SimWind, set_sim_wind
from uavjam_ros.planfile import read_plan

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "config" / "scenarios" / "sitl_short.yaml"
INSTANCE_BASE = int(os.environ.get("UAVJAM_SITL_INSTANCE_BASE", "0"))


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def known_plan(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("plans") / "known.json"
    r = cli("plan", "--scenario", str(SHORT), "--objective", "known", "--eve", "150,250",
            "--out", str(p), "--quiet")
    assert r.returncode == 0, r.stderr
    return p


def test_wind_option_parses_and_refuses_nonsense():
    w = SimWind.parse("8,405,2")
    assert (w.speed_mps, w.from_deg, w.turbulence_mps) == (8.0, 45.0, 2.0)
    assert w.params() == {"SIM_WIND_SPD": 8.0, "SIM_WIND_DIR": 45.0, "SIM_WIND_TURB": 2.0}
    assert SimWind.parse("4,270").turbulence_mps == 0.0
    for bad in ("8", "8,45,2,1", "-1,45", "8,north", "nan,45", "8,45,-2", ""):
        with pytest.raises(FlightOptionsError, match="wind: expected SPEED,FROM_DEG"):
            SimWind.parse(bad)
    with pytest.raises(FlightOptionsError, match="catch_up_margin"):
        FlightOptions(catch_up_margin=0.9)


class _Params:
    def __init__(self, has_sim: bool):
        self.has_sim, self.set_calls = has_sim, []

    def get(self, name):
        return 0.0 if self.has_sim and name.startswith("SIM_") else None

    def set(self, name, value):
        self.set_calls.append((name, value))


def test_sim_wind_is_set_on_a_sitl_and_nothing_is_touched_elsewhere():
    p = _Params(True)
    set_sim_wind(p, SimWind(12.0, 180.0, 3.0))
    assert p.set_calls == [("SIM_WIND_SPD", 12.0), ("SIM_WIND_DIR", 180.0),
                           ("SIM_WIND_TURB", 3.0)]
    q = _Params(False)
    with pytest.raises(FlightOptionsError, match="not an ArduPilot SITL"):
        set_sim_wind(q, SimWind(12.0, 180.0, 3.0))
    assert q.set_calls == []


def test_fly_wind_on_an_autopilot_without_sim_params_is_exit_2_one_line(known_plan, tmp_path):
    with FakeAutopilot() as peer:  # answers no PARAM_REQUEST_READ: not a SITL
        r = cli("fly", str(known_plan), "--connect", peer.url, "--out", str(tmp_path / "o"),
                "--wind", "8,45,2", timeout=60)
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "SIM_WIND_SPD" in last and "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "flight.csv").exists()


def test_wind_summary_is_the_vector_mean():
    # 10 m/s from north and 10 m/s from east: the mean vector comes from 45 deg
    s = wind_summary([(0.0, 0.0, 10.0), (0.5, 90.0, 10.0)])
    assert s["samples"] == 2 and s["mean_speed_mps"] == 10.0 and s["max_speed_mps"] == 10.0
    assert s["mean_from_deg"] == pytest.approx(45.0)
    # across north: 350 and 10 deg average to 0, not 180
    d = wind_summary([(0, 350.0, 5.0), (1, 10.0, 5.0)])["mean_from_deg"]
    assert min(d, 360.0 - d) == pytest.approx(0.0, abs=1e-9)
    assert wind_summary([]) is None


def test_stats_and_row_lateness_of_a_vehicle_trailing_the_plan(known_plan):
    x = np.arange(1, 101, dtype=float)
    st = stats(x)
    assert st["mean"] == 50.5 and st["max"] == 100.0
    assert st["p95"] == pytest.approx(sorted(x)[94] + 0.05 * (sorted(x)[95] - sorted(x)[94]))
    assert stats(np.array([])) == {"mean": None, "p95": None, "max": None}
    plan = read_plan(known_plan)
    from uavjam_ros.mavlink.track import plan_xy_at
    t = np.arange(0.0, plan.n_slots * plan.slot_s, 0.1)
    lag_s = 2.0
    xy = plan_xy_at(plan, np.clip(t - lag_s, 0.0, None))
    rows = np.column_stack([t, xy, np.full(len(t), 30.0), np.zeros((len(t), 2))])
    late = row_lateness_s(plan, rows)
    # where the plan moves steadily (not hovering, not at the very start), lateness is the lag
    v = np.hypot(*np.gradient(plan_xy_at(plan, t), t, axis=0).T)
    moving = (v > 0.5 * plan.scenario.max_speed_mps) & (t > lag_s + 1)
    moving &= np.convolve(moving, np.ones(41), "same") >= 41  # 2 s inside a moving stretch
    assert moving.sum() > 50
    assert np.allclose(late[moving], lag_s, atol=0.05)


# ---- one SITL flight in wind (issue 16 item 6, first bullet) ------------------------------
#: Measured on this SITL at 10x (docs/MAVLINK.md, "Flying in wind"), with margin.
#: Measured once: ratio 1.003, largest error 2.9 m (p95 0.9 m).
WIND_RATIO_MIN = 0.97
WIND_ERROR_MAX_M = 8.0


def test_sitl_flight_in_wind_8_from_45_turbulence_2(known_plan, tmp_path):
    out = tmp_path / "fly"
    with Sitl(instance=INSTANCE_BASE + 3, speedup=10.0) as s:
        r = cli("fly", str(known_plan), "--connect", s.url, "--out", str(out),
                "--wind", "8,45,2", timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((out / "flight.json").read_text())
    assert rep["wind_set"] == {"speed_mps": 8.0, "from_deg": 45.0, "turbulence_mps": 2.0}
    est = rep["wind_estimate"]
    # the WIND stream arrives (2 Hz); the bundled copter's EKF does not estimate wind
    # (no drag fusion: EK3_DRAG_BCOEF_* = 0), so its speeds read 0 (docs/MAVLINK.md)
    assert est["samples"] > 20 and est["mean_speed_mps"] >= 0.0
    plan = read_plan(known_plan)
    rows = read_csv(out / "flight.csv")
    T = plan.n_slots * plan.slot_s
    inside = rows[(rows[:, 0] >= 0) & (rows[:, 0] <= T)]
    # largest error recomputed by hand: planned position by linear interpolation of the knots
    kt = np.concatenate([[0.0], plan.t_s])
    kq = np.vstack([plan.scenario.q0_m, plan.q_xy_m])
    px = np.interp(inside[:, 0], kt, kq[:, 0])
    py = np.interp(inside[:, 0], kt, kq[:, 1])
    err = np.hypot(inside[:, 1] - px, inside[:, 2] - py)
    assert rep["max_horizontal_error_m"] == pytest.approx(err.max(), abs=1e-6)
    assert rep["tracking"]["error_m"]["max"] == pytest.approx(err.max(), abs=1e-6)
    assert err.max() <= WIND_ERROR_MAX_M
    assert rep["ratio_at_candidates"][0] >= WIND_RATIO_MIN
    assert math.isfinite(rep["tracking"]["lateness_s"]["p95"])


# ---- the closed loop on SITL (issue 16 item 6, second bullet) -----------------------------
#: Measured on this SITL at 2x (docs/MAVLINK.md, "The closed loop"): a 10 s hold from t = 20 s
#: leaves flown/planned 0.841 at Eve without a replan (the catch-up margin regains the lag);
#: with replans 0.861 and 0.840 in two runs. The loop must not lose secrecy beyond run-to-run
#: noise (0.02), and flies only a remainder predicted better than the old one.
HOLD_RATIO_WITHOUT = 0.841
HOLD_RATIO_MIN = HOLD_RATIO_WITHOUT - 0.02
#: The flown remainder after a replan, over what the replan predicted for it (measured 1.014:
#: 0.2295 flown against 0.2264 predicted, and 0.2140 for the old remainder as planned).
REMAINDER_SHARE_MIN = 0.9


def test_sitl_forced_lag_replans_and_the_remainder_recovers_its_share(known_plan, tmp_path):
    out = tmp_path / "fly"
    # 2x: a replan's solve (about 2 s of wall time) must fit before its switch slot
    with Sitl(instance=INSTANCE_BASE + 4, speedup=2.0) as s:
        r = cli("fly", str(known_plan), "--connect", s.url, "--out", str(out), "--hold", "20,10",
                "--replan-late-s", "3", "--replan-solve-s", "4", timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((out / "flight.json").read_text())
    first = rep["replans"][0]
    assert first["reason"].startswith("late") and 20.0 < first["t_s"] < 30.0
    assert first["switch_t_s"] > first["t_s"] and first["solve_s"] > 0
    for x in rep["replans"]:
        if x["status"] == "flown":  # only a remainder predicted better is flown
            assert x["objective_after"] > x["objective_before"]
        else:
            assert x["status"].startswith(("kept", "failed", "dropped", "not replanned")), x
    # flown / planned at Eve, recomputed from flight.json's figures
    got = rep["flown"]["at_candidates"][0]["secrecy_bps_hz"] / rep["planned"]["at_candidates"][
        0]["secrecy_bps_hz"]
    assert got == pytest.approx(rep["ratio_at_candidates"][0], rel=1e-12)
    assert got >= HOLD_RATIO_MIN
    # The replanned remainder recovers its share: flown from its switch to the end, scored at
    # Eve from flight.csv alone (positions, jamming and Alice's logged power), it reaches what
    # the replan predicted for those slots.
    flown = [x for x in rep["replans"] if x["status"] == "flown"]
    assert flown, rep["replans"]
    rows, plan = read_csv(out / "flight.csv"), read_plan(known_plan)
    for x in flown:
        idx = np.arange(round(x["switch_t_s"] / plan.slot_s), plan.n_slots)
        q, pu = flown_at(plan, rows, idx)
        mid = plan.t_s[idx] - 0.5 * plan.slot_s
        pa = rows[np.clip(np.searchsorted(rows[:, 0], mid, side="right") - 1, 0, None), 5]
        rest = replace(plan, scenario=plan.scenario.replace(
            eve_candidates_m=[list(plan.scenario.eve_candidates_m[0])]), q_xy_m=q[:, :2],
            jam_power_w=pu, source_power_w=np.nan_to_num(pa), metrics={})
        share = evaluate_plan(rest, exact=False).at_candidates[0].secrecy_bps_hz
        assert share >= REMAINDER_SHARE_MIN * x["objective_after"], (share, x)
