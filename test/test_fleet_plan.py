"""Issue 18 items 1 and 3: the fleet scenario (`uavs:`, `separation_m`) and the plan file
`uavjam.plan/2`; a scenario without `uavs:` gives the same bytes as before the fleet."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavjam_ros import baselines
from uavjam_ros.errors import InfeasiblePlanError, PlanFileError, ScenarioError
from uavjam_ros.planfile import (SCHEMA, SCHEMA_FLEET, check_constraints, plan_from_dict,
                                 read_plan, write_plan)
from uavjam_ros.scenario import Scenario, load_scenario, reach_discs, scenario_from_mapping

import fleet_reference

REPO = Path(__file__).resolve().parent.parent

#: fleet_reference.py's cases as main wrote them without the fleet's solver and metrics: at
#: e27cfad (main with the planfile/scenario commit 8cce522, whose bytes equalled ed1e42f's,
#: before the fleet), with numpy's OpenBLAS on its Haswell kernels (fleet_reference.BLAS_ENV).
#: Regenerate (fleet_reference.py) only when main changes the one-UAV plans on purpose.
#: hover-table1, known-short, coverage-short and worst-short are main's own (issue 17 item 2):
#: evaluate_plan's N x M pass sums in another order, and their expected_bps_hz (and hover's
#: objective) moved in the last bit (at most 2.2e-16 relative); every plan array and every
#: other byte were compared equal with e27cfad's.
#: Why the kernel is pinned: OpenBLAS picks its kernels by CPU, and they round differently. The
#: first digests were made where it picked SkylakeX (AVX-512); on an AMD EPYC it picks Zen,
#: and there sitl_short's expected plan after 3 iterations lies up to 1.6 m (0.9 %) away from
#: the SkylakeX one (two Q-step solves end AlmostSolved instead of Solved), so no byte test
#: could hold on both. Haswell's AVX2 kernels run on every x86-64 machine this suite targets.
REFERENCE_DIGESTS = {
    "straight-table1": "2576f3c4f0108a2753030a7342b08c97e55f310e62ae89f1eb7ab93d5274bb61",
    "hover-table1": "b643a38c995e64e0f034378d15743c5dbaa4e0872f38c65aaf2594442e5fec82",
    "expected-short": "7a9fdb4bd1d448679555e9ba730742c477b0529f7ae6eeecc175d6f285a8ecd6",
    "known-short": "6c56464647df87acc9a2188125b0d6548440a1ebdd72690926a4447df04b85b9",
    "coverage-short": "b2748a57ddd4d8dd226a33257354e222a587e3f39ca269591bd2438faf34f07c",
    # e27cfad too (added with the fleet's worst and cvar steps, whose one-UAV plans they pin)
    "worst-short": "1d3854c9b25beeffaec31eef0f65510d4b9f7b78bbca4ba12304d9343f3301e3",
    # main's: cvar.ru_step no longer solves a column whose weights repeat the last one's, so
    # solver.conic_statuses counts 3 solves fewer (66 + 8 -> 64 + 7); every other byte equal
    "cvar-short": "153a39890ba266fee2fd8485864217ff1f6685033dec4e3f69cc7828e67ee4cb",
}


@pytest.fixture(scope="module")
def reference_digests() -> dict[str, str]:
    """fleet_reference.py's digests of this checkout, in a fresh interpreter on the pinned
    BLAS kernels (the variable must be set before numpy loads OpenBLAS)."""
    env = dict(os.environ, **fleet_reference.BLAS_ENV,
               PYTHONPATH=os.pathsep.join([str(REPO)] + [
                   q for q in os.environ.get("PYTHONPATH", "").split(os.pathsep) if q]))
    r = subprocess.run([sys.executable, str(REPO / "test" / "fleet_reference.py")], env=env,
                       capture_output=True, text=True, timeout=600, cwd=REPO)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


TWO = [{"uav_start_m": [-100.0, 60.0], "uav_end_m": [500.0, 60.0]},
       {"id": "east", "uav_start_m": [-100.0, 140.0], "uav_end_m": [500.0, 140.0],
        "uav_power_avg_dbm": 7.0}]


def fleet(uavs=TWO, **kw) -> Scenario:
    return Scenario().replace(uavs=uavs, **kw)


# ---- K = 1 unchanged ----------------------------------------------------------------------
@pytest.mark.parametrize("case", fleet_reference.CASES, ids=[c[0] for c in fleet_reference.CASES])
def test_one_uav_plan_files_are_the_bytes_before_the_fleet(case, reference_digests):
    assert reference_digests[case[0]] == REFERENCE_DIGESTS[case[0]]


def test_the_straight_plan_needs_no_pinned_kernel():
    # straight-table1 uses no BLAS call whose rounding matters: the same bytes in-process
    assert fleet_reference.case_digest(fleet_reference.CASES[0]) == \
        REFERENCE_DIGESTS["straight-table1"]


def test_separation_without_uavs_changes_no_byte():
    case = fleet_reference.CASES[0]
    assert fleet_reference.case_digest(case, {"separation_m": 35.0}) == REFERENCE_DIGESTS[case[0]]


def test_one_uav_scenario_dict_has_todays_keys_only():
    d = Scenario().to_dict()
    assert "uavs" not in d and "separation_m" not in d
    assert Scenario().k == 1 and Scenario().vehicle_ids == ("uav0",)
    assert Scenario().vehicle(0) is not None and Scenario().fleet[0].altitude_m == 100.0


# ---- the scenario's fleet -----------------------------------------------------------------
def test_uavs_entries_take_the_top_level_value_of_a_key_left_out():
    sc = fleet(altitude_m=80.0)
    assert sc.k == 2 and sc.vehicle_ids == ("uav0", "east")
    east = sc.fleet[1]
    assert east.altitude_m == 80.0 and east.max_speed_mps == 3.0
    assert east.uav_power_avg_dbm == 7.0 and sc.fleet[0].uav_power_avg_dbm == 10.0
    assert sc.separation_m == 20.0
    # top-level per-UAV keys are vehicle 0's; vehicle(k) is a one-UAV scenario of k's keys
    assert sc.uav_start_m == (-100.0, 60.0)
    v1 = sc.vehicle(1)
    assert v1.k == 1 and v1.uav_start_m == (-100.0, 140.0) and v1.uav_power_avg_dbm == 7.0
    assert v1.alice_m == sc.alice_m and v1.flight_time_s == sc.flight_time_s
    # the resolved form reads back to the same scenario
    assert scenario_from_mapping(json.loads(json.dumps(sc.to_dict()))) == sc


@pytest.mark.parametrize("uavs, key", [
    ([{"uav_start_m": [-100.0, 100.0]}, {"uav_start_m": [-100.0, 110.0]}],
     "uavs[1].uav_start_m: vehicle uav1 is 10 m from vehicle uav0"),
    ([{}, {"uav_start_m": [-100.0, 60.0]}], "uavs[1].uav_end_m: vehicle uav1 is"),
    ([{"speed": 3}], "uavs[0].speed: unknown key"),
    ([{"id": "a/b"}], "uavs[0].id: must be"),
    ([{"id": "a"}, {"id": "a", "uav_start_m": [0.0, 0.0]}], "uavs[1].id: 'a' is already"),
    ([{}, {"altitude_m": -5}], "uavs[1].altitude_m: must be > 0"),
    ([{}, {"uav_start_m": [-100.0, 140.0], "uav_end_m": [500.0, 300.0]}],
     "uavs[1].uav_end_m: must lie inside the coverage ellipse"),
    ([{}, {"uav_start_m": [0.0, 130.0], "uav_end_m": [0.0, 130.0],
           "uav_power_peak_dbm": 5.0}], "uavs[1].uav_power_peak_dbm: peak power"),
    ([{}, {"uav_start_m": [-100.0, 140.0], "uav_end_m": [500.0, 140.0],
           "max_speed_mps": 1.0}], "uavs[1].flight_time_s: too short"),
    ([], "uavs: must be a non-empty list"),
    ("two", "uavs: must be a non-empty list"),
])
def test_bad_fleets_are_refused_naming_the_key(uavs, key):
    with pytest.raises(ScenarioError) as e:
        fleet(uavs)
    assert str(e.value).startswith(key) and "\n" not in str(e.value)


def test_separation_m_is_not_negative():
    with pytest.raises(ScenarioError, match=r"^separation_m: must be >= 0"):
        fleet(separation_m=-1.0)


CROSSING = [{"uav_start_m": [-100.0, 100.0], "uav_end_m": [500.0, 100.0]},
            {"uav_start_m": [200.0, -200.0], "uav_end_m": [200.0, 400.0]}]


def test_vehicles_that_must_cross_are_refused():
    # 200 s for 600 m at 3 m/s: both fly their lines at full speed and meet above (200, 100)
    with pytest.raises(ScenarioError, match=r"^separation_m: vehicles uav0 and uav1 must cross"):
        fleet(CROSSING, flight_time_s=200.0)
    # with time to spare they can go round each other: left to the solver
    assert fleet(CROSSING, flight_time_s=300.0).k == 2
    # 30 m of altitude between them: the crossing is separated in 3-D
    sc = fleet([CROSSING[0], dict(CROSSING[1], altitude_m=130.0)], flight_time_s=200.0)
    assert sc.k == 2


def test_reach_discs_hold_every_reachable_position():
    """The must-cross check is sound: every point of the start/end lens lies in its disc."""
    rng = np.random.default_rng(3)
    sc = fleet(CROSSING, flight_time_s=300.0)
    u = sc.uavs[1]
    n_slots, step = sc.n_slots, u.max_speed_mps * sc.slot_s
    centre, radius = reach_discs(u, n_slots, sc.slot_s)
    q0, qf = np.array(u.uav_start_m), np.array(u.uav_end_m)
    for n in rng.choice(n_slots, 40, replace=False):
        r0, rf = (n + 1) * step, (n_slots - 1 - n) * step
        pts = q0 + rng.uniform(-r0, r0, (4000, 2))
        lens = pts[(np.linalg.norm(pts - q0, axis=1) <= r0)
                   & (np.linalg.norm(pts - qf, axis=1) <= rf)]
        assert np.all(np.linalg.norm(lens - centre[n], axis=1) <= radius[n] + 1e-9)


# ---- the plan file /2 ---------------------------------------------------------------------
def test_fleet_plan_round_trips_through_plan_2(tmp_path):
    sc = fleet()
    plan = baselines.straight(sc)
    assert plan.k == 2 and plan.q_xy_m.shape == (2, sc.n_slots, 2)
    path = tmp_path / "plan.json"
    write_plan(path, plan)
    d = json.loads(path.read_text())
    assert d["schema"] == SCHEMA_FLEET
    assert set(d["slots"]) == {"t_s", "source_power_w"}
    assert [v["id"] for v in d["vehicles"]] == ["uav0", "east"]
    assert set(d["vehicles"][1]) == {"id", "x_m", "y_m", "z_m", "jam_power_w"}
    back = read_plan(path)
    assert back.k == 2 and back.scenario == sc
    for a, b in zip(back.vehicles, plan.vehicles):
        assert a.id == b.id
        np.testing.assert_array_equal(a.q_xy_m, b.q_xy_m)
        np.testing.assert_array_equal(a.jam_power_w, b.jam_power_w)
        np.testing.assert_array_equal(a.z_m, np.full(sc.n_slots, 100.0))
    east = back.vehicles[1]
    assert east.x_m[-1] == 500.0 and east.y_m[-1] == 140.0
    assert math.isclose(float(east.jam_power_w.mean()), 10 ** (7.0 / 10) / 1000)
    # one vehicle alone is a one-UAV plan of its own scenario
    alone = back.vehicle_plan(1)
    assert alone.k == 1 and alone.scenario.uav_start_m == (-100.0, 140.0)
    assert check_constraints(alone.scenario, alone.q_xy_m, alone.source_power_w,
                             alone.jam_power_w).ok


def test_one_uav_reads_as_a_one_vehicle_plan(tmp_path):
    plan = baselines.straight(Scenario())
    path = tmp_path / "p.json"
    write_plan(path, plan)
    assert json.loads(path.read_text())["schema"] == SCHEMA
    back = read_plan(path)
    assert back.k == 1 and [v.id for v in back.vehicles] == ["uav0"]
    np.testing.assert_array_equal(back.vehicles[0].q_xy_m, plan.q_xy_m)
    np.testing.assert_array_equal(back.fleet_q_xy_m[0], plan.q_xy_m)
    # a one-entry `uavs:` is K = 1 too: written as /1, read back
    one = Scenario().replace(uavs=[{"id": "solo"}])
    write_plan(path, baselines.straight(one))
    d = json.loads(path.read_text())
    assert d["schema"] == SCHEMA and read_plan(path).vehicles[0].id == "solo"
    # and a /2 file of one vehicle reads too
    d["schema"] = SCHEMA_FLEET
    d["vehicles"] = [{"id": "solo", **{k: d["slots"].pop(k)
                                       for k in ("x_m", "y_m", "z_m", "jam_power_w")}}]
    assert plan_from_dict(d).vehicles[0].id == "solo"


def _fleet_dict() -> dict:
    return json.loads(json.dumps(baselines.straight(fleet()).to_dict()))


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.pop("vehicles"), "vehicles must be a non-empty list"),
    (lambda d: d["vehicles"].pop(), "vehicles has 1 entries, scenario.uavs describes 2"),
    (lambda d: d["vehicles"][1].__setitem__("x_m", ["a"] * 600),
     "vehicles[1].x_m must hold only numbers"),
    (lambda d: d["vehicles"][1].__setitem__("jam_power_w", [0.01]),
     "vehicles[1].jam_power_w has 1 entries, slots.source_power_w has 600"),
    (lambda d: d["vehicles"][0].__setitem__("id", "west"), "vehicles[0].id must be 'uav0'"),
    (lambda d: d["vehicles"][1]["z_m"].__setitem__(3, 90.0),
     "vehicles[1].z_m must equal scenario.uavs[1].altitude_m"),
    (lambda d: d["vehicles"].__setitem__(0, 7), "vehicles[0] must be an object"),
    (lambda d: d["slots"].pop("source_power_w"), "slots.source_power_w must be a non-empty"),
    (lambda d: d.__setitem__("schema", SCHEMA),
     "scenario.uavs: a uavjam.plan/1 file holds one UAV"),
])
def test_bad_plan_2_files_name_the_key(edit, message):
    d = _fleet_dict()
    edit(d)
    with pytest.raises(PlanFileError) as e:
        plan_from_dict(d, "p.json")
    assert str(e.value).startswith(f"p.json: {message}"), str(e.value)


def test_a_fleet_plan_that_breaks_the_separation_is_never_written(tmp_path):
    sc = fleet([{"uav_start_m": [-100.0, 60.0], "uav_end_m": [500.0, 60.0]},
                {"uav_start_m": [-100.0, 140.0], "uav_end_m": [500.0, 140.0]}])
    plan = baselines.straight(sc)
    plan.q_xy_m[1, 300] = plan.q_xy_m[0, 300] + [0.0, 5.0]  # one slot 5 m apart
    with pytest.raises(InfeasiblePlanError, match="separation: slot 300 has two vehicles 5 m"):
        write_plan(tmp_path / "p.json", plan)
    assert not (tmp_path / "p.json").exists()
    # and a vehicle's own limits name the vehicle
    plan = baselines.straight(sc)
    plan.jam_power_w[1] *= 2.0
    with pytest.raises(InfeasiblePlanError, match=r"uav1: jam_power_w: average"):
        write_plan(tmp_path / "p.json", plan)


def test_short_scenario_fleet_file_loads():
    sc = load_scenario(fleet_reference.short_path(), {"uavs": [
        {"uav_start_m": [60.0, 80.0], "uav_end_m": [240.0, 80.0]},
        {"uav_start_m": [60.0, 120.0], "uav_end_m": [240.0, 120.0]}]})
    assert sc.k == 2 and sc.vehicle(1).uav_start_m == (60.0, 120.0)
