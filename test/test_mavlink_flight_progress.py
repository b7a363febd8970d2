"""The figures each flight sample carries (slot, horizontal error, lateness, running flown
secrecy) and the mavlink error branches, checked without an autopilot against independent
computations: a brute-force search of the planned track, a lag built into the rows, and
the whole-flight scoring of flight.json."""
from __future__ import annotations

import math

import numpy as np
import pytest

from uavjam_ros import errors
from uavjam_ros.mavlink import mission as mm
from uavjam_ros.mavlink.report import FlightProgress, flight_report
from uavjam_ros.mavlink.track import along_track_s, plan_track, plan_xy_at
from uavjam_ros.metrics import SecrecyEvaluator

from test_mavlink_mission import table1_plan, wavy_plan


def _brute_tau(plan, xy, t, window_s):
    """The closest time on a 1 ms grid of the window, ties to the one nearest t."""
    grid = np.arange(max(t - window_s, 0.0), min(t + window_s, plan.n_slots * plan.slot_s),
                     1e-3)
    d = np.hypot(*(plan_xy_at(plan, grid) - xy).T)
    near = d <= d.min() + 1e-6
    return float(grid[near][np.argmin(np.abs(grid[near] - t))])


def test_along_track_time_matches_a_brute_force_search():
    plan = wavy_plan()
    kt, kxy = plan_track(plan)
    rng = np.random.default_rng(7)
    for t in rng.uniform(5.0, plan.n_slots * plan.slot_s - 5.0, 25):
        lag = rng.uniform(-3.0, 3.0)
        xy = plan_xy_at(plan, np.array([t - lag]))[0] + rng.normal(0, 0.3, 2)
        got = along_track_s(kt, kxy, xy, t, 10.0)
        want = _brute_tau(plan, xy, t, 10.0)
        assert abs(got - want) < 5e-3, (t, lag, got, want)


def _rows(plan, lag_s, offset_m, dt_s=0.1):
    """flight.csv rows of a vehicle that flies the plan lag_s late, offset_m to the east."""
    T = plan.n_slots * plan.slot_s
    t = np.arange(0.0, T + 1.0, dt_s)
    xy = plan_xy_at(plan, t - lag_s) + np.array([offset_m, 0.0])
    pu = np.asarray(plan.jam_power_w)[np.clip((t // plan.slot_s).astype(int), 0, plan.n_slots - 1)]
    pa = np.asarray(plan.source_power_w)[np.clip((t // plan.slot_s).astype(int), 0,
                                                 plan.n_slots - 1)]
    rows = np.column_stack([t, xy, np.full(len(t), plan.scenario.altitude_m), pu, pa])
    return np.array([[float(f"{v:.3f}") for v in r[:4]] + [float(f"{v:.6e}") for v in r[4:]]
                     for r in rows])


def test_sample_figures_slot_error_lateness_and_running_secrecy():
    plan = table1_plan()  # straight at constant speed: a lag is a distance along the line
    rows = _rows(plan, lag_s=2.0, offset_m=0.0)
    prog = FlightProgress(plan)
    ev = SecrecyEvaluator(plan.scenario)
    speed = float(np.hypot(*(plan.q_xy_m[1] - plan.q_xy_m[0]))) / plan.slot_s
    figs = [prog.add(tuple(r)) for r in rows]
    T = plan.n_slots * plan.slot_s
    checked = 0
    for r, f in zip(rows, figs):
        t = r[0]
        assert f["slot"] == min(int(math.floor(t / plan.slot_s)), plan.n_slots - 1)
        planned = plan_xy_at(plan, np.array([t]))[0]
        assert f["error_m"] == pytest.approx(float(np.hypot(*(r[1:3] - planned))), abs=1e-9)
        if 5.0 < t < T - 5.0:
            assert f["lateness_s"] == pytest.approx(2.0, abs=0.01)
            assert f["error_m"] == pytest.approx(2.0 * speed, abs=0.01)
        k = f["slots_flown"]  # slots whose end the rows have reached
        assert k == min(int(np.searchsorted(plan.t_s, t, side="right")), plan.n_slots)
        if k and k % 97 == 0 and checked < 4 and f is figs[np.flatnonzero(rows[:, 0] == t)[0]]:
            # an independent formulation: the flown states at the slot ends, interpolated
            # here, through SecrecyEvaluator.secrecy_per_point and the prior's weights
            te = plan.t_s[:k]
            q = np.column_stack([np.interp(te, rows[:, 0], rows[:, j]) for j in (1, 2)])
            mid = te - 0.5 * plan.slot_s
            pu = rows[np.searchsorted(rows[:, 0], mid, side="right") - 1, 4]
            s = ev.secrecy_per_point(q, plan.source_power_w[:k], pu)
            assert f["flown_secrecy_bps_hz"] == pytest.approx(float(ev.weights @ s), rel=1e-9)
            checked += 1
    assert checked == 4
    m = mm.build_mission(plan)
    rep = flight_report(plan, rows, m)
    assert figs[-1]["slots_flown"] == plan.n_slots
    assert figs[-1]["flown_secrecy_bps_hz"] == pytest.approx(rep["flown"]["expected_bps_hz"],
                                                             rel=1e-9)
    assert figs[0]["flown_secrecy_bps_hz"] != figs[0]["flown_secrecy_bps_hz"]  # NaN: none yet


def test_a_vehicle_ahead_of_the_plan_has_negative_lateness():
    plan = wavy_plan()
    prog = FlightProgress(plan)
    rows = _rows(plan, lag_s=-1.5, offset_m=0.0)
    mid = [prog.add(tuple(r))["lateness_s"] for r in rows
           if 10.0 < r[0] < plan.n_slots * plan.slot_s - 10.0]
    assert np.median(mid) == pytest.approx(-1.5, abs=0.02)


@pytest.mark.parametrize("cls, branch, status", [
    (errors.LinkError, errors.InputError, 2), (errors.SigningError, errors.InputError, 2),
    (errors.HomeError, errors.InputError, 2), (errors.MissionBuildError, errors.InputError, 2),
    (errors.ExportError, errors.InputError, 2), (errors.FlightOptionsError, errors.InputError, 2),
    (errors.FlightError, errors.VehicleError, 1), (errors.LinkLost, errors.FlightError, 1),
    (errors.SitlNotFound, errors.SitlError, 1), (errors.SitlError, errors.VehicleError, 1),
])
def test_mavlink_errors_sit_on_their_branch(cls, branch, status):
    e = cls("x")
    assert isinstance(e, branch) and isinstance(e, errors.UavjamError)
    assert errors.exit_code(e) == status


def test_transfer_errors_keep_their_kind():
    e = errors.TransferError("nack", "refused")
    assert isinstance(e, errors.VehicleError) and e.kind == "nack" and errors.exit_code(e) == 1
    n = errors.NoAutopilot("url: nobody")
    assert isinstance(n, errors.TransferError) and n.kind == "timeout" and str(n) == "url: nobody"
    assert errors.Interrupted().exit_code == 130 and errors.LinkLost("x").exit_code == 1
    assert not isinstance(errors.Interrupted(), (errors.InputError, errors.VehicleError))
