"""Two vehicles on two ArduCopter SITLs (issue 18 item 8): `uavjam fly` a uavjam.plan/2 of
the short scenario (config/scenarios/sitl_short.yaml, 80 s at 30 m): the `known` plan for
Eve at (150, 250) for uav0, and its copy 40 m north for uav1, jamming on the same schedule
(test_fleet_fly.two_of; the two jammers together give 0.34 bit/s/Hz at that Eve, one alone
0.27). Each SITL has its own instance (UAVJAM_SITL_INSTANCE_BASE + 0, + 1) and system id,
--speedup 10, stopped by PID. The fleet's flown secrecy is recomputed here from both
flight.csv files with plain numpy from MODEL.md section 8 (test_fleet_fly.secrecy_brute, on
the candidates), and the flown separation from the rows."""
from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

from test_fleet_fly import DY_M, secrecy_brute, write_fleet_plan
from test_sitl_fly import cli, flown_states, read_rows
from uavjam_ros.mavlink.sitl import Sitl
from uavjam_ros.planfile import read_plan

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "config" / "scenarios" / "sitl_short.yaml"
INSTANCE_BASE = int(os.environ.get("UAVJAM_SITL_INSTANCE_BASE", "0"))


def test_two_sitl_vehicles_fly_a_fleet_plan_together(tmp_path):
    one = tmp_path / "known.json"
    r = cli("plan", "--scenario", str(SHORT), "--objective", "known", "--eve", "150,250",
            "--out", str(one), "--quiet")
    assert r.returncode == 0, r.stderr
    plan = read_plan(one)
    fleet = write_fleet_plan(tmp_path / "fleet.json", plan)
    fplan = read_plan(fleet)
    out = tmp_path / "out"
    with Sitl(instance=INSTANCE_BASE, speedup=10.0, sysid=1).start() as s0, \
            Sitl(instance=INSTANCE_BASE + 1, speedup=10.0, sysid=2).start() as s1:
        r = cli("fly", str(fleet), "--connect", f"uav0={s0.url}", "--connect", f"uav1={s1.url}",
                "--out", str(out), "--json", timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "flight.json").read_text())
    assert rep["status"] == "finished"
    assert {v["system_id"] for v in rep["results"].values()} == {1, 2}
    assert (out / "flight.png").stat().st_size > 10_000
    sc = plan.scenario
    T = plan.n_slots * plan.slot_s
    qs, pus = [], []
    for k, vid in enumerate(("uav0", "uav1")):
        rows = read_rows(out / vid / "flight.csv")
        assert rows[0, 0] <= 0.5 and rows[-1, 0] >= T - 0.5  # both flew the whole schedule
        assert np.hypot(*(rows[0, 1:3] - (sc.q0_m + [0.0, k * DY_M]))) < 3.0
        q, pu = flown_states(plan, rows)
        qs.append(q)
        pus.append(pu)
    rows0, rows1 = (read_rows(out / v / "flight.csv") for v in ("uav0", "uav1"))
    t = rows0[:, 0]
    sep = np.sqrt(sum((rows0[:, j] - np.interp(t, rows1[:, 0], rows1[:, j])) ** 2
                      for j in (1, 2, 3)))
    assert sep.min() >= 15.0
    assert rep["separation"]["flown"]["min_m"] == pytest.approx(sep.min(), abs=0.5)
    # the fleet's secrecy, both vehicles' jamming summed, at the candidates, recomputed
    cand = np.array([c[:2] for c in sc.eve_candidates_m])
    z = np.full(2, sc.altitude_m)
    s_plan = secrecy_brute(sc, fplan.fleet_q_xy_m, z, plan.source_power_w,
                           fplan.fleet_jam_power_w, cand)
    s_flown = secrecy_brute(sc, qs, z, plan.source_power_w, pus, cand)
    assert np.allclose([c["secrecy_bps_hz"] for c in rep["flown"]["at_candidates"]], s_flown,
                       rtol=1e-6, atol=1e-9)
    assert np.allclose([c["secrecy_bps_hz"] for c in rep["planned"]["at_candidates"]], s_plan,
                       rtol=1e-6, atol=1e-9)
    print(f"fleet at Eve (150, 250): planned {s_plan[0]:.4f}, flown {s_flown[0]:.4f} "
          f"({s_flown[0] / s_plan[0]:.4f}); expected over E: flown/planned "
          f"{rep['ratio_expected']:.4f}; separation {sep.min():.1f} m; largest error "
          f"{rep['max_horizontal_error_m']:.2f} m; clock start spread "
          f"{rep['clock_start_spread_s']:.3f} s; per vehicle (largest error m, at s; setpoint "
          f"gaps): " + "; ".join(f"{vid} {v['max_horizontal_error_m']:.1f}, "
                                 f"{v['max_horizontal_error_at_s']:.1f}, "
                                 f"{rep['results'][vid]['setpoint_gaps']}"
                                 for vid, v in rep["per_vehicle"].items()))
    assert s_plan[0] > 0.3  # the two jammers' plan (one alone: 0.27)
    assert s_flown[0] >= 0.95 * s_plan[0]  # the plan's own figure: its Eve
    assert rep["flown"]["expected_bps_hz"] >= 0.9 * rep["planned"]["expected_bps_hz"]
