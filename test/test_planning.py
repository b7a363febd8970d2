"""make_plan and the objectives table: one plan path, with honest metrics and errors."""
import numpy as np
import pytest

from uavjam_ros import objectives, planning, region, solver, sweep
from uavjam_ros.errors import INPUT_ERRORS
from uavjam_ros.planfile import Plan
from uavjam_ros.scenario import Scenario

SC = Scenario(slot_s=10.0, opt_sample_points=40, eval_grid_spacing_m=10.0)


def grid_expected_bits(sc, q, pa, pu):
    """Mean over the evaluation grid of S(w), written out from MODEL.md section 3."""
    pts = region.RegionGeometry.of(sc).evaluation_grid(sc.eval_grid_spacing_m)
    g0, psi, h2 = 10 ** (sc.beta0_db / 10), sc.path_loss_exponent, sc.altitude_m ** 2
    wa, wb = np.array(sc.alice_m[:2]), np.array(sc.bob_m[:2])
    c_ab = g0 * np.hypot(*(wb - wa)) ** -psi
    c_aw = g0 * np.hypot(*(pts - wa).T) ** -psi
    total = np.zeros(len(pts))
    for n in range(len(q)):
        d_b = np.sum((q[n] - wb) ** 2) + h2
        d_w = np.sum((q[n] - pts) ** 2, axis=1) + h2
        r_b = np.log2(1 + np.exp(-np.euler_gamma) * pa[n] * c_ab / (pu[n] * g0 / d_b + 1))
        r_e = np.log2(1 + pa[n] * c_aw / (pu[n] * g0 / d_w + 1))
        total += np.maximum(0.0, r_b - r_e)
    return float((total / len(q)).mean())


def test_objective_table_is_the_one_list():
    assert objectives.ALL == objectives.SOLVED + objectives.BASELINES
    assert [o for o in objectives.ALL if objectives.needs_eve(o)] == ["known", "hover"]
    assert set(objectives.MEANING) == set(objectives.ALL)
    assert sweep.METHODS == objectives.ALL


@pytest.mark.parametrize("name,eve,words", [
    ("best", None, "objective: must be one of"),
    ("hover", None, "hover objective needs an Eve"),
    ("known", None, "known objective needs an Eve"),
])
def test_bad_objective_or_missing_eve_is_an_input_error(name, eve, words):
    with pytest.raises(INPUT_ERRORS) as e:
        planning.make_plan(SC, name, eve_xy_m=eve)
    assert words in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("name", ["straight", "hover"])
def test_baseline_objective_is_the_grid_expected_value(name):
    out = planning.make_plan(SC, name, eve_xy_m=(150.0, 250.0), exact_metrics=False)
    p = out.plan
    assert out.success and out.feasible and out.result is None
    ref = grid_expected_bits(SC, p.q_xy_m, p.source_power_w, p.jam_power_w)
    assert p.metrics["objective_bps_hz"] == pytest.approx(ref, rel=1e-9)
    assert p.metrics["expected_bps_hz"] == pytest.approx(ref, rel=1e-9)
    if name == "hover":  # it hovers above the given Eve, not above a candidate it chose
        assert np.min(np.hypot(*(p.q_xy_m - [150.0, 250.0]).T)) < 1e-9


def test_solved_objective_is_the_solvers_value_and_feasible():
    out = planning.make_plan(SC, "known", eve_xy_m=(150.0, 250.0), init="straight",
                             exact_metrics=False)
    assert out.feasible and out.result is not None
    assert out.plan.metrics["objective_bps_hz"] == out.result.fun
    at = {tuple(c["eve_m"][:2]): c["secrecy_bps_hz"] for c in out.plan.metrics["at_candidates"]}
    assert at[(150.0, 250.0)] == pytest.approx(out.result.fun, rel=1e-9)
    assert out.plan.extra["eve_m"] == [150.0, 250.0, 0.0]


def test_an_infeasible_plan_is_reported_not_returned_as_success(monkeypatch):
    """A plan that breaks a constraint (here: the UAV jumps) is flagged, whatever made it."""
    good = planning.make_plan(SC, "straight", exact_metrics=False).plan
    bad = Plan(SC, "expected", good.q_xy_m * 1.5, good.source_power_w, good.jam_power_w)
    fake = solver.SolveResult(plan=bad, fun=0.1, nit=1, success=True, converged=True,
                              message="converged")
    monkeypatch.setattr(solver, "solve", lambda *a, **k: fake)
    out = planning.make_plan(SC, "expected", exact_metrics=False)
    assert not out.success and not out.feasible and "violates" in out.message


def test_sweep_point_uses_make_plan_for_baselines():
    task = {"key": "k", "method": "straight", "eve_index": None, "eve_m": None,
            "scenario": SC.to_dict(), "exact": False}
    res = sweep.compute_point(task)
    p = res["plan"]["slots"]
    ref = grid_expected_bits(SC, np.column_stack([p["x_m"], p["y_m"]]),
                             np.array(p["source_power_w"]), np.array(p["jam_power_w"]))
    assert res["metrics"]["objective_bps_hz"] == pytest.approx(ref, rel=1e-9)
