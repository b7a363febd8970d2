"""Issue 18 item 8: an independent fleet evaluator, written from MODEL.md section 8 (not from
metrics.py or the solver), against the project's numbers."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from uavjam_ros import baselines, metrics
from uavjam_ros.errors import ObjectiveError
from uavjam_ros.planfile import Plan, write_plan
from uavjam_ros.scenario import load_scenario
from uavjam_ros.solver import solve

import fleet_reference

UAVS = [{"uav_start_m": [60.0, 80.0], "uav_end_m": [240.0, 80.0]},
        {"id": "north", "uav_start_m": [60.0, 140.0], "uav_end_m": [240.0, 140.0],
         "altitude_m": 45.0, "uav_power_avg_dbm": 4.0}]


def short_fleet(uavs=UAVS):
    return load_scenario(fleet_reference.short_path(), {"uavs": uavs})


def independent_secrecy(sc, q_fleet, pa, pu_fleet, points_xy):
    """S(w) of MODEL.md sections 3 and 8, slot by slot and vehicle by vehicle:
    J_X[n] = sum_k P_u,k[n] gamma0 / |q_k[n] - w_X|^2 (3-D),
    SINR_b = exp(-euler_gamma) P_a gamma0 d_ab^-psi / (J_b + 1),
    SINR_e(w) = P_a gamma0 d_aw^-psi / (J_w + 1), S(w) = mean_n max(0, log2 ratio)."""
    g0 = 10.0 ** (sc.beta0_db / 10.0)
    psi = sc.path_loss_exponent
    alice, bob = np.array(sc.alice_m, float), np.array(sc.bob_m, float)
    heights = [u.altitude_m for u in sc.fleet]
    pts = np.column_stack([np.asarray(points_xy, float), np.zeros(len(points_xy))])
    c_ab = g0 * np.linalg.norm(bob - alice) ** -psi
    c_aw = g0 * np.linalg.norm(pts - alice, axis=1) ** -psi
    total = np.zeros(len(pts))
    for n in range(len(pa)):
        j_b = 0.0
        j_w = np.zeros(len(pts))
        for k, h in enumerate(heights):
            uav = np.array([q_fleet[k][n][0], q_fleet[k][n][1], h])
            j_b += pu_fleet[k][n] * g0 / np.sum((uav - bob) ** 2)
            j_w += pu_fleet[k][n] * g0 / np.sum((uav - pts) ** 2, axis=1)
        r_b = math.log2(1.0 + math.exp(-np.euler_gamma) * pa[n] * c_ab / (j_b + 1.0))
        r_e = np.log2(1.0 + pa[n] * c_aw / (j_w + 1.0))
        total += np.maximum(0.0, r_b - r_e)
    return total / len(pa)


def uneven_fleet_plan(sc, seed=0) -> Plan:
    """The straight fleet with uneven, feasible powers (some slots silent, bursts)."""
    rng = np.random.default_rng(seed)
    plan = baselines.straight(sc)
    n = plan.n_slots
    pa = rng.uniform(0.0, 1.0, n) * sc.source_power_avg_w
    pa[rng.choice(n, 10, replace=False)] = 0.0
    pu = np.stack([rng.uniform(0.0, 1.0, n) ** 3 * sc.vehicle(k).uav_power_avg_w
                   for k in range(sc.k)])
    plan.source_power_w, plan.jam_power_w = pa, pu
    return plan


def test_fleet_secrecy_matches_the_independent_evaluator():
    sc = short_fleet()
    plan = uneven_fleet_plan(sc)
    ev = metrics.SecrecyEvaluator(sc)
    pts = ev.points_xy_m[::97]
    want = independent_secrecy(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w, pts)
    got = ev.secrecy_per_point(plan.q_xy_m, plan.source_power_w, plan.jam_power_w, pts,
                               ev.c_aw[::97])
    assert want.max() > 0.01  # the case is not trivially 0
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)


def test_evaluate_plan_of_a_fleet_agrees_with_the_independent_evaluator():
    sc = short_fleet()
    plan = uneven_fleet_plan(sc, seed=1)
    m = metrics.evaluate_plan(plan, exact=False)
    ev = metrics.SecrecyEvaluator(sc)
    s = independent_secrecy(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w,
                            ev.points_xy_m)
    assert math.isclose(m.worst_bps_hz, float(s.min()), rel_tol=1e-9, abs_tol=1e-13)
    assert math.isclose(m.expected_bps_hz, float(ev.weights @ s), rel_tol=1e-9)
    cands = np.array([e[:2] for e in sc.eve_candidates_m])
    s_c = independent_secrecy(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w, cands)
    np.testing.assert_allclose([c.secrecy_bps_hz for c in m.at_candidates], s_c, rtol=1e-9,
                               atol=1e-13)


def test_a_silent_second_vehicle_leaves_the_one_uav_numbers():
    """A second formulation: the fleet with vehicle 1 not jamming is vehicle 0's plan alone."""
    sc = short_fleet()
    plan = uneven_fleet_plan(sc, seed=2)
    plan.jam_power_w[1] = 0.0
    alone = plan.vehicle_plan(0)
    a = metrics.evaluate_plan(plan, exact=True)
    b = metrics.evaluate_plan(alone, exact=True)
    for key in ("expected_bps_hz", "worst_bps_hz", "cvar_bps_hz", "bob_rate_mean_bps_hz",
                "paper_model_bps_hz"):
        assert math.isclose(getattr(a, key), getattr(b, key), rel_tol=1e-10, abs_tol=1e-14)
    assert math.isclose(a.exact_ergodic.expected_bps_hz, b.exact_ergodic.expected_bps_hz,
                        rel_tol=1e-10)
    # and jamming from the second vehicle changes them
    plan.jam_power_w[1] = sc.vehicle(1).uav_power_avg_w
    assert metrics.evaluate_plan(plan, exact=False).bob_rate_mean_bps_hz < a.bob_rate_mean_bps_hz


def test_uavjam_evaluate_reads_a_plan_2_file(tmp_path):
    sc = short_fleet()
    path = tmp_path / "fleet.json"
    write_plan(path, uneven_fleet_plan(sc, seed=3))
    out = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", str(path),
                          "--json", "--no-exact"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    m = metrics.evaluate_plan(uneven_fleet_plan(sc, seed=3), exact=False)
    assert d["expected_bps_hz"] == m.expected_bps_hz
    table = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", str(path),
                            "--no-exact"], capture_output=True, text=True, timeout=300)
    assert table.returncode == 0, table.stderr
    assert "vehicles" in table.stdout and "uav0, north" in table.stdout


def test_the_solver_refuses_an_unknown_objective_for_a_fleet_in_one_line():
    with pytest.raises(ObjectiveError, match=r"^objective: must be one of .*, got 'nonsense'$"):
        solve(short_fleet(), "nonsense")
