"""cvar, coverage and the prior on every surface (issue 12 items 1 and 4): the monitor, the
planner's parameters, the Plan message and file, the heat map, `uavjam evaluate`.

The monitor's figures are checked against the per-point secrecy written out here slot by
slot from MODEL.md section 3 (no SecrecyEvaluator), and its means against numpy weighted
means with the prior's density written out here.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from uavjam_ros import baselines, metrics, prior, risk
from uavjam_ros.nodes import convert
from uavjam_ros.errors import MessageError
from uavjam_ros.nodes.convert import FlightPlan, StateSample
from uavjam_ros.nodes.monitor_core import MonitorCore
from uavjam_ros.nodes.planner_core import PlannerCore, planner_specs
from uavjam_ros.nodes.viz import HeatGrid, build_markers
from uavjam_ros.planfile import read_plan, write_plan
from uavjam_ros.region import RegionGeometry
from uavjam_ros.scenario import Scenario

SHORT = dict(uav_start_m=[0.0, 100.0], uav_end_m=[300.0, 100.0], slot_s=2.0,
             flight_time_s=120.0, eval_grid_spacing_m=5.0)
GAUSS = dict(eve_prior="gaussian", eve_prior_centres_m=[[300.0, 90.0]], eve_prior_sigmas_m=[60.0])


def short_scenario(**kw) -> Scenario:
    return Scenario().replace(**{**SHORT, **kw})


def region_points(sc: Scenario, n: int, seed: int = 0) -> np.ndarray:
    """`n` random points of E (a small point set the monitor uses instead of its grid)."""
    rng = np.random.default_rng(seed)
    geo = RegionGeometry.of(sc)
    box = np.array([[-160.0, -420.0], [460.0, 420.0]])
    pts = rng.uniform(box[0], box[1], (20 * n, 2))
    return pts[geo.contains(pts)][:n]


def secrecy_by_slot(sc: Scenario, plan, pts: np.ndarray) -> np.ndarray:
    """S_n(w) of every slot n and point w, MODEL.md section 3 written out: (N, M)."""
    g0 = 10 ** (sc.beta0_db / 10)
    psi, h = sc.path_loss_exponent, sc.altitude_m
    a, b = np.array(sc.alice_m[:2]), np.array(sc.bob_m[:2])
    d_ab = np.hypot(*(b - a))
    d_aw = np.hypot(pts[:, 0] - a[0], pts[:, 1] - a[1])
    out = []
    for q, pa, pu in zip(plan.q_xy_m, plan.source_power_w, plan.jam_power_w):
        d_b = np.sum((q - b) ** 2) + h ** 2
        r_b = np.log2(1 + np.exp(-0.5772156649) * pa * g0 * d_ab ** -psi / (pu * g0 / d_b + 1))
        d_w = (pts[:, 0] - q[0]) ** 2 + (pts[:, 1] - q[1]) ** 2 + h ** 2
        r_e = np.log2(1 + pa * g0 * d_aw ** -psi / (pu * g0 / d_w + 1))
        out.append(np.maximum(0.0, r_b - r_e))
    return np.array(out)


def fly(mon: MonitorCore, plan, pid: str = "A") -> list:
    mon.on_plan(FlightPlan.of(_with_id(plan, pid)))
    recs = []
    for n in range(plan.n_slots):
        recs += mon.on_state(StateSample(n, (n + 1) * plan.slot_s, plan.q_xyz_m[n],
                                         float(plan.source_power_w[n]), float(plan.jam_power_w[n]),
                                         pid, finished=n == plan.n_slots - 1))
    return recs


def _with_id(plan, pid):
    plan.extra[convert.PLAN_ID_KEY] = pid
    return plan


# ---- the monitor ------------------------------------------------------------------------------
def test_monitor_cvar_and_coverage_of_the_flight_average_secrecy():
    sc = short_scenario(alpha=0.8, s_min=0.001)  # 63 % of these points stay at S = 0
    plan = baselines.hover(sc, np.array([300.0, 70.0]))
    pts = region_points(sc, 150)
    recs = fly(MonitorCore(points_xy_m=pts), plan)
    s_n = secrecy_by_slot(sc, plan, pts)
    w = np.full(len(pts), 1.0 / len(pts))
    s_avg = s_n.mean(axis=0)
    last = recs[-1]
    assert last.slots_averaged == plan.n_slots and last.alpha == 0.8 and last.s_min == 0.001
    assert last.avg.cvar_bps_hz == pytest.approx(risk.cvar_bits(s_avg, w, 0.8), rel=1e-9,
                                                 abs=1e-12)
    assert last.avg.coverage == risk.coverage_share(s_avg, w, 0.001)
    assert 0.0 < last.avg.coverage < 1.0 and last.avg.cvar_bps_hz > 0  # not trivial cases
    # the flight figures are of the per-point average, not averages of per-slot figures
    per_slot = np.mean([r.now.cvar_bps_hz for r in recs])
    assert abs(per_slot - last.avg.cvar_bps_hz) > 1e-3 * last.avg.cvar_bps_hz
    # live: this slot's secrecy, for a few slots
    for n in (0, plan.n_slots // 2, plan.n_slots - 1):
        assert recs[n].now.cvar_bps_hz == pytest.approx(risk.cvar_bits(s_n[n], w, 0.8), rel=1e-9,
                                                        abs=1e-12)
        assert recs[n].now.coverage == risk.coverage_share(s_n[n], w, 0.001)
    # ... and the message record names what they were taken at
    d = last.to_dict()
    assert d["avg_cvar_bps_hz"] == last.avg.cvar_bps_hz and d["prior"] == "uniform"
    assert d["avg_coverage"] == last.avg.coverage and d["coverage"] == last.now.coverage


def test_monitor_with_a_gaussian_prior_weights_its_expected_value():
    sc = short_scenario(**GAUSS)
    plan = baselines.straight(sc)
    pts = region_points(sc, 200, seed=1)
    recs = fly(MonitorCore(points_xy_m=pts), plan)
    s_n = secrecy_by_slot(sc, plan, pts)
    s_avg = s_n.mean(axis=0)
    dens = np.exp(-np.sum((pts - [300.0, 90.0]) ** 2, axis=1) / (2 * 60.0 ** 2))
    want = float(np.sum(dens * s_avg) / np.sum(dens))
    last = recs[-1]
    assert last.avg.secrecy_mean_bps_hz == pytest.approx(want, rel=1e-9)
    assert abs(want - s_avg.mean()) > 1e-3 * s_avg.mean()  # the prior matters here
    n = plan.n_slots // 3
    assert recs[n].now.secrecy_mean_bps_hz == pytest.approx(
        float(np.sum(dens * s_n[n]) / np.sum(dens)), rel=1e-9)
    assert last.prior == "gaussian(x=300, y=90, sigma=60)"
    # a plan of the same physics with another prior re-weights the flight so far
    mon = MonitorCore(points_xy_m=pts)
    fly(mon, plan)
    uni = plan.__class__(plan.scenario.replace(eve_prior="uniform", eve_prior_centres_m=[],
                                               eve_prior_sigmas_m=[]),
                         plan.objective, plan.q_xy_m, plan.source_power_w, plan.jam_power_w)
    mon.on_plan(FlightPlan.of(_with_id(uni, "U")))
    assert mon.evaluator.weights == pytest.approx(np.full(len(pts), 1.0 / len(pts)))


# ---- the planner's parameters -------------------------------------------------------------------
@pytest.fixture
def core(tmp_path) -> PlannerCore:
    return PlannerCore(short_scenario(), tmp_path / "plan.json", log=lambda s: None,
                       warn=lambda s: None)


@pytest.mark.parametrize("name, value, reason", [
    ("alpha", 0.0, "alpha: must be in (0, 1]"),
    ("alpha", -0.25, "alpha: must be >= 0"),
    ("alpha", 1.5, "alpha: must be <= 1"),
    ("s_min", -0.1, "s_min: must be >= 0"),
    ("s_min", 0.0, "s_min: must be > 0"),
    ("prior", "beta(2, 3)", "prior: 'beta(2, 3)' is not a prior"),
    ("prior", "gaussian(x=150, y=250, sigma=0)", "prior: eve_prior_sigmas_m[0]: must be > 0"),
    ("prior", "gaussian(x=0, y=0, sigma=30)",
     "prior: eve_prior_centres_m[0]: (0, 0) lies outside"),
    ("prior", "mixture(1*gaussian(x=150, y=250, sigma=30) + -1*gaussian(x=300, y=70, sigma=9))",
     "prior: eve_prior_weights[1]: must be >= 0"),
    ("prior", "grid(/nonexistent/prior.csv)", "prior: eve_prior_file: cannot read"),
])
def test_planner_rejects_bad_risk_parameters_with_a_one_line_reason(core, name, value, reason):
    specs = {s.name: s for s in planner_specs(core.base)}
    good = {s.name: s.default for s in specs.values()}
    assert core.check(good, specs) is None
    why = core.check({**good, name: value}, specs)
    assert why is not None and why.startswith(reason) and "\n" not in why, why


def test_planner_parameters_set_alpha_s_min_and_the_prior(core, tmp_path):
    specs = planner_specs(core.base)
    by = {s.name: s for s in specs}
    assert by["alpha"].default == 0.5 and by["s_min"].default == 0.05
    assert (by["prior"].default == "uniform"
            and "gaussian(x=X, y=Y, sigma=S)" in by["prior"].description)
    assert (by["alpha"].min, by["alpha"].max) == (0.0, 1.0)
    values = {s.name: s.default for s in specs}
    sc = core.scenario_for({**values, "alpha": 0.25, "s_min": 0.1,
                            "prior": "mixture(3*gaussian(x=150, y=250, sigma=40) + "
                                     "1*gaussian(x=300, y=70, sigma=20))"})
    assert (sc.alpha, sc.s_min, sc.eve_prior) == (0.25, 0.1, "mixture")
    assert sc.eve_prior_centres_m == ((150.0, 250.0), (300.0, 70.0))
    assert sc.eve_prior_weights == (3.0, 1.0) and sc.eve_prior_sigmas_m == (40.0, 20.0)
    f = tmp_path / "p.csv"
    f.write_text("x_m,y_m,weight\n150,250,1\n300,70,3\n")
    g = core.scenario_for({**values, "prior": f"grid({f})"})
    assert g.eve_prior_grid_m == ((150.0, 250.0, 1.0), (300.0, 70.0, 3.0))
    # back to uniform: no rows left behind
    assert core.scenario_for({**values, "prior": "uniform"}).eve_prior_grid_m == ()


# ---- plans are self-contained -------------------------------------------------------------------
def test_a_grid_prior_travels_with_the_plan_file(tmp_path):
    f = tmp_path / "prior.csv"
    f.write_text("x_m,y_m,weight\n150,250,2\n150,-250,0\n400,0,1\n")
    sc = short_scenario(eve_prior="grid", eve_prior_file=str(f))
    plan = baselines.straight(sc)
    plan.metrics = metrics.evaluate_plan(plan, exact=False).to_dict()
    write_plan(tmp_path / "plan.json", plan)
    f.unlink()  # another machine: the CSV is not there
    back = read_plan(tmp_path / "plan.json")
    assert back.scenario.eve_prior_grid_m == ((150.0, 250.0, 2.0), (150.0, -250.0, 0.0),
                                              (400.0, 0.0, 1.0))
    pts = np.array([[151.0, 249.0], [149.0, -251.0], [399.0, 1.0]])
    assert prior.weights(back.scenario, pts) == pytest.approx([2 / 3, 0.0, 1 / 3])
    again = metrics.evaluate_plan(back, exact=False)
    assert again.expected_bps_hz == plan.metrics["expected_bps_hz"]
    assert again.cvar_bps_hz == plan.metrics["cvar_bps_hz"]


@pytest.mark.ros
def test_plan_message_carries_the_levels_and_the_prior():
    sc = short_scenario(alpha=0.4, s_min=0.03, **GAUSS)
    plan = baselines.straight(sc)
    plan.metrics = metrics.evaluate_plan(plan, exact=False).to_dict()
    msg = convert.plan_to_msg(plan)
    assert (msg.alpha, msg.s_min, msg.prior) == (0.4, 0.03, "gaussian(x=300, y=90, sigma=60)")
    assert (msg.cvar_bps_hz == plan.metrics["cvar_bps_hz"]
            and msg.coverage == plan.metrics["coverage"])
    back = convert.plan_from_msg(msg)
    assert back.scenario == sc and back.metrics["cvar_bps_hz"] == plan.metrics["cvar_bps_hz"]
    for field, bad in (("alpha", 0.5), ("s_min", 0.05), ("prior", "uniform")):
        m = convert.plan_to_msg(plan)
        setattr(m, field, bad)
        with pytest.raises(MessageError) as e:
            convert.plan_from_msg(m)
        assert str(e.value).startswith(f"{field}: ") and "scenario_json" in str(e.value)


# ---- the heat map -------------------------------------------------------------------------------
def test_heat_map_hides_cells_the_prior_rules_out():
    s = StateSample(0, 1.0, np.array([150.0, 50.0, 100.0]), 1.0, 0.01, "A")
    uni = HeatGrid.of(short_scenario(), 20.0)
    gau = HeatGrid.of(short_scenario(**GAUSS), 20.0)
    d_uni, _ = uni.values(s)
    d_gau, _ = gau.values(s)
    assert np.all(d_uni[uni.inside] >= 0)          # uniform: every cell of E is drawn
    cells = np.column_stack([
        uni.origin_xy_m[0] + (np.arange(uni.width * uni.height) % uni.width + 0.5) * 20.0,
        uni.origin_xy_m[1] + (np.arange(uni.width * uni.height) // uni.width + 0.5) * 20.0])
    r2 = np.sum((cells - [300.0, 90.0]) ** 2, axis=1)
    # density below 1e-3 of the peak <=> r^2 > 2 sigma^2 ln(1000)
    # (the peak cell is near the centre)
    far = uni.inside & (r2 > 2 * 60.0 ** 2 * np.log(1000.0) + 2000.0)
    near = uni.inside & (r2 < 2 * 60.0 ** 2 * np.log(1000.0) - 2000.0)
    assert far.any() and near.any()
    assert np.all(d_gau[far] == -1) and np.all(d_gau[near] == d_uni[near])
    assert gau.key != uni.key
    mk = build_markers(short_scenario(**GAUSS), None, None)
    texts = [m.text for m in mk.markers if m.ns == "prior"]
    assert texts == ["prior: gaussian(x=300, y=90, sigma=60)"]
    assert sum(m.ns == "prior_centres" for m in mk.markers) == 3


# ---- uavjam evaluate ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("ev") / "plan.json"
    plan = baselines.straight(short_scenario())
    plan.metrics = metrics.evaluate_plan(plan, exact=False).to_dict()
    write_plan(path, plan)
    return path


def _evaluate(*args):
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("args, opt", [(["--alpha", "0"], "--alpha"),
                                       (["--alpha", "1.5"], "--alpha"),
                                       (["--alpha", "nan"], "--alpha"),
                                       (["--s-min", "-1"], "--s-min"),
                                       (["--s-min", "0"], "--s-min")])
def test_evaluate_refuses_bad_levels_in_one_line(plan_file, args, opt):
    r = _evaluate(plan_file, "--no-exact", *args)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and r.stderr.startswith(f"uavjam evaluate: {opt}: "), r.stderr


def test_evaluate_takes_alpha_and_s_min(plan_file):
    r = _evaluate(plan_file, "--no-exact", "--json", "--alpha", "1", "--s-min", "0.01")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert m["alpha"] == 1.0 and m["s_min"] == 0.01
    assert m["cvar_bps_hz"] == pytest.approx(m["expected_bps_hz"], rel=1e-12)  # CVaR_1 = mean
    base = read_plan(plan_file).metrics
    assert m["coverage"] >= base["coverage"]  # a lower bar covers at least as much
    t = _evaluate(plan_file, "--no-exact", "--alpha", "0.25")
    assert "CVaR (mean over the worst 25 %)" in t.stdout and "uniform over E" in t.stdout


def test_the_report_names_the_headline_prior():
    from types import SimpleNamespace

    from uavjam_ros import report

    plan = baselines.straight(short_scenario(**GAUSS))
    row = {"status": "ok"}
    d = SimpleNamespace(group=lambda name: [row], rows=[row], plan=lambda r: plan)
    assert report.prior_prose(d) == "gaussian at (300, 90) m sigma 60 m, truncated to E"
    empty = SimpleNamespace(group=lambda name: [], rows=[], plan=lambda r: None)
    assert report.prior_prose(empty) == "uniform over E"
