"""The sweep group `fleet` (issue 18 item 6): K vehicles made from the base scenario at the
same total jamming power or at K times it, its grid, its figure (Fig. 14) and its section of
the report, all from a tiny sweep (seconds)."""
from __future__ import annotations

import csv
import itertools
import json
import math

import numpy as np
import pytest

from uavjam_ros import cli, figures, report, sweep
from uavjam_ros.errors import UsageError
from uavjam_ros.scenario import (FLEET_POWER_RULES, load_scenario, scenario_from_mapping)

#: Tiny but real: the fleet solver on N = 10 slots of the Table I geometry.
TINY_BASE = {"flight_time_s": 220.0, "slot_s": 22.0, "opt_sample_points": 20,
             "max_iterations": 4}
DBM = 10.0 * math.log10(4.0)  # Table I's peak is 4 x the average (6.02 dB above it)


def fleet_spec(fleet=None, methods=("expected", "cvar", "coverage", "known"), eve="all",
               base=None):
    return sweep.parse_sweep({
        "name": "fleetsweep", "base": dict(TINY_BASE if base is None else base),
        "groups": [{"name": "fleet", "fleet": fleet or {"k": [1, 2, 3]}, "methods": list(methods),
                    "eve": eve}]})


def test_the_group_expands_to_every_k_power_rule_objective_and_candidate():
    pts = sweep.expand(fleet_spec())
    cands = load_scenario(None).eve_candidates_m
    want = {(k, p, m, i) for k, p in itertools.product((1, 2, 3), FLEET_POWER_RULES)
            for m, i in [("expected", None), ("cvar", None), ("coverage", None)]
            + [("known", i) for i in range(len(cands))]}
    got = [(p.axes["k"], p.axes["power"], p.method, p.eve_index) for p in pts]
    assert len(got) == len(set(got)) == len(want) == 42 and set(got) == want
    for p in pts:
        assert p.infeasible is None
        sc = scenario_from_mapping(p.scenario)
        assert sc.k == p.axes["k"]
        if p.method == "known":
            assert p.eve_m == list(cands[p.eve_index])
    # K = 1 is the base itself (no uavs:), one run for both power rules; every K > 1 its own
    one = [p for p in pts if p.axes["k"] == 1]
    assert all("uavs" not in p.scenario for p in one)
    by = {(p.axes["power"], p.method, p.eve_index): p.key for p in one}
    assert all(by[("same_total", m, i)] == by[("k_times", m, i)] for _, m, i in by)
    assert len({p.key for p in pts}) == 7 + 2 * 2 * 7
    # the same inputs written as a one-UAV group give the same K = 1 keys (one cache)
    plain = sweep.parse_sweep({"name": "x", "base": TINY_BASE,
                               "groups": [{"name": "h", "methods": ["expected"]}]})
    assert sweep.expand(plain)[0].key == by[("same_total", "expected", None)]


@pytest.mark.parametrize("power", FLEET_POWER_RULES)
def test_the_k_vehicle_scenario_is_valid_and_keeps_the_power_rule(power):
    base = load_scenario(None, TINY_BASE)
    avg_w, peak_w = 10 ** (base.uav_power_avg_dbm / 10) / 1e3, 10 ** (
        base.uav_power_peak_dbm / 10) / 1e3
    pts = sweep.expand(fleet_spec({"k": [1, 2, 3], "power": [power], "spacing_m": 45.0},
                                  methods=["expected"]))
    assert [p.axes["k"] for p in pts] == [1, 2, 3]
    for p in pts:
        sc = scenario_from_mapping(p.scenario)  # validation of MODEL.md sections 1 and 8
        k = p.axes["k"]
        fleet = sc.fleet
        total_avg = sum(10 ** (u.uav_power_avg_dbm / 10) / 1e3 for u in fleet)
        total_peak = sum(10 ** (u.uav_power_peak_dbm / 10) / 1e3 for u in fleet)
        factor = 1.0 if power == "same_total" else float(k)
        assert total_avg == pytest.approx(factor * avg_w, rel=1e-12)
        assert total_peak == pytest.approx(factor * peak_w, rel=1e-12)
        for u in fleet:  # every vehicle: the base's altitude, speed, peak/average ratio
            assert (u.altitude_m, u.max_speed_mps) == (base.altitude_m, base.max_speed_mps)
            assert u.uav_power_peak_dbm - u.uav_power_avg_dbm == pytest.approx(DBM, abs=1e-9)
        # vehicle 0 on the base's line, the others parallel to it, 45 m to either side
        assert fleet[0].uav_start_m == base.uav_start_m and fleet[0].uav_end_m == base.uav_end_m
        ys = [u.uav_start_m[1] - base.uav_start_m[1] for u in fleet]
        assert ys == pytest.approx([0.0, 45.0, -45.0][:k])
        for u in fleet:
            dy = u.uav_start_m[1] - base.uav_start_m[1]
            assert u.uav_end_m[1] - base.uav_end_m[1] == pytest.approx(dy)
            assert (u.uav_start_m[0], u.uav_end_m[0]) == (base.uav_start_m[0],
                                                          base.uav_end_m[0])
        for a, b in itertools.combinations(fleet, 2):  # starts and ends at least d_sep apart
            for key in ("uav_start_m", "uav_end_m"):
                assert math.dist(getattr(a, key), getattr(b, key)) >= sc.separation_m


def test_lines_closer_than_the_separation_are_infeasible_rows_naming_the_key():
    pts = sweep.expand(fleet_spec({"k": [1, 2], "power": ["k_times"], "spacing_m": 15.0},
                                  methods=["expected"]))
    assert pts[0].infeasible is None
    assert "uavs[1].uav_start_m" in pts[1].infeasible and "separation_m" in pts[1].infeasible
    assert pts[1].key != pts[0].key


@pytest.mark.parametrize("fleet, words", [
    ({"k": [0, 2]}, "fleet.k: must be a list of whole numbers >= 1"),
    ({"k": [2], "power": ["double"]}, "fleet.power: unknown rule 'double'"),
    ({"k": [2], "spacing_m": -3}, "fleet.spacing_m: must be a number > 0"),
    ({"k": [2], "lanes": 3}, "fleet.lanes: unknown key"),
    ("two", "fleet: must be a mapping"),
])
def test_bad_fleet_blocks_are_one_line_usage_errors(fleet, words):
    with pytest.raises(UsageError) as e:
        fleet_spec(fleet)
    assert words in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(UsageError, match="do not set uavs too"):
        sweep.parse_sweep({"groups": [{"name": "f", "fleet": {"k": [2]},
                                       "set": {"uavs": [{"id": "a"}]}}]})


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleetsweep")
    spec = fleet_spec({"k": [1, 2], "power": list(FLEET_POWER_RULES)}, methods=["known"],
                      eve=[0])
    res = sweep.run_sweep(spec, root / "sweep", workers=1, progress=False)
    assert [r["status"] for r in res.rows] == ["ok"] * 4, [r["message"] for r in res.rows]
    done, _ = figures.draw_all(root / "sweep", root / "figs", ["fleet"])
    return res, {f.name: f for f in done}, root


def test_rows_name_k_and_the_power_rule_and_sum_the_fleet_jamming(tiny):
    res, _, _ = tiny
    for r in res.rows:
        plan = json.loads((res.out / r["plan_file"]).read_text())
        assert r["n_uavs"] == len(plan.get("vehicles") or [None])
        assert r["fleet_power"] in FLEET_POWER_RULES
        per = (np.array([v["jam_power_w"] for v in plan["vehicles"]]) if "vehicles" in plan
               else np.array([plan["slots"]["jam_power_w"]]))
        assert r["jam_power_mean_w"] == pytest.approx(per.sum(axis=0).mean(), rel=1e-12,
                                                      abs=1e-18)
        assert r["jam_power_max_w"] == pytest.approx(per.sum(axis=0).max(), rel=1e-12,
                                                     abs=1e-18)


def test_only_the_fleet_figure_is_drawn_from_the_rows(tiny):
    res, figs, _ = tiny
    assert set(figs) == {"fig14_fleet"}
    f = figs["fig14_fleet"]
    with open(f.csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    measured = {(r["fleet_power"], int(float(r["n_uavs"]))): float(r["secrecy_bps_hz"])
                for r in rows if r["kind"] == "measure"}
    want = {(r["fleet_power"], r["n_uavs"]): r["secrecy_at_eve0_bps_hz"] for r in res.rows}
    assert measured == want
    # the path rows are the K = 2, K x plan's vehicles, slot for slot
    big = next(r for r in res.rows if r["n_uavs"] == 2 and r["fleet_power"] == "k_times")
    plan = json.loads((res.out / big["plan_file"]).read_text())
    for v in plan["vehicles"]:
        path = [r for r in rows if r["kind"] == "path" and r["vehicle"] == v["id"]]
        assert [float(r["x_m"]) for r in path] == v["x_m"]
        assert [float(r["jam_power_w"]) for r in path] == v["jam_power_w"]


def _independent_stats(plan, eve_xy):
    """Per vehicle: share of the jamming energy, jam-weighted 3-D distance to Bob and Eve."""
    bob = plan["scenario"]["bob_m"]
    vs = plan.get("vehicles") or [{"id": "uav0", "x_m": plan["slots"]["x_m"],
                                   "y_m": plan["slots"]["y_m"], "z_m": plan["slots"]["z_m"],
                                   "jam_power_w": plan["slots"]["jam_power_w"]}]
    total = sum(sum(v["jam_power_w"]) for v in vs)
    out = {}
    for v in vs:
        pu = v["jam_power_w"]
        db = [math.dist((x, y, z), (bob[0], bob[1], 0.0))
              for x, y, z in zip(v["x_m"], v["y_m"], v["z_m"])]
        de = [math.dist((x, y, z), (eve_xy[0], eve_xy[1], 0.0))
              for x, y, z in zip(v["x_m"], v["y_m"], v["z_m"])]
        e = sum(pu)
        out[v["id"]] = (e / total if total else None,
                        sum(p * d for p, d in zip(pu, db)) / e if e else None,
                        sum(p * d for p, d in zip(pu, de)) / e if e else None,
                        sum(db) / len(db))
    return out


def test_the_report_section_is_made_from_the_rows_and_plans(tiny):
    res, figs, root = tiny
    d = figures.SweepData(res.out)
    text = "\n".join(report.fleet_section(d, figs["fig14_fleet"], root / "R.md"))
    assert text.startswith(report.SECTION_BEGIN.format(name="fleet"))
    assert text.rstrip().endswith(report.SECTION_END.format(name="fleet"))
    by = {(r["n_uavs"], r["fleet_power"]): r for r in res.rows}
    one = by[(1, "same_total")]["secrecy_at_eve0_bps_hz"]
    line = next(ln for ln in text.splitlines() if ln.startswith("| known, Eve 0"))
    cells = [c.strip() for c in line.strip("|").split("|")][1:]
    assert cells == [report.g(one), report.g(by[(2, "same_total")]["secrecy_at_eve0_bps_hz"]),
                     report.g(by[(2, "k_times")]["secrecy_at_eve0_bps_hz"])]
    for (k, power), r in by.items():
        plan = json.loads((res.out / r["plan_file"]).read_text())
        for vid, (share, bob_jam, eve_jam, bob_mean) in _independent_stats(
                plan, (r["eve_x_m"], r["eve_y_m"])).items():
            if k == 1 and power == "k_times":
                continue  # one UAV: one line, under the first rule
            kp = "1" if k == 1 else f"2, {'same total' if power == 'same_total' else 'K x'}"
            row = next(ln for ln in text.splitlines()
                       if ln.startswith(f"| known, Eve 0 (150, 250) | {kp} | {vid} |"))
            c = [x.strip() for x in row.strip("|").split("|")]
            assert c[3] == ("n/a" if share is None else f"{100 * share:.1f} %")
            assert c[6] == report.g(bob_mean) and c[7] == report.g(bob_jam)
            assert c[9] == report.g(eve_jam)
    gain = by[(2, "same_total")]["secrecy_at_eve0_bps_hz"] - one
    word = "helps" if gain >= max(1e-4, 0.01 * one) else "does not help"
    assert f"a second UAV at the same total power {word} ({gain:+.4g} bits/s/Hz" in text
    assert "`cvar` is not among this group's methods" in text
    assert "![A fleet of K jammers (new)](fig" in text


def test_only_rewrites_the_fleet_section_and_leaves_the_rest(tiny, tmp_path, capsys):
    res, _, root = tiny
    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(json.dumps({"name": "fleetsweep", "base": TINY_BASE, "groups": [
        {"name": "fleet", "fleet": {"k": [1, 2]}, "methods": ["known"], "eve": [0]},
        {"name": "headline", "methods": ["straight"]}]}))
    md = tmp_path / "RESULTS.md"
    head = "# Results\n\nkept as it is\n\n"
    tail = "## The finding of MODEL.md section 5\n\nalso kept\n"
    md.write_text(head + tail)
    argv = ["figures", "--config", str(cfg), "--only", "fleet", "--no-run", "--sweep-out",
            str(res.out), "--out", str(tmp_path / "figs"), "--report", str(md)]
    assert cli.main(argv) == 0
    first = md.read_text()
    assert first.startswith(head) and first.endswith(tail)
    assert report.SECTION_BEGIN.format(name="fleet") in first
    assert [p.name for p in (tmp_path / "figs").iterdir()] and all(
        p.name.startswith("fig14") for p in (tmp_path / "figs").iterdir())
    assert cli.main(argv) == 0  # a second time: the section replaced, not added again
    assert md.read_text() == first and first.count("## When a second and a third UAV") == 1
    capsys.readouterr()
    for bad, msg in ((["--only", "nosuch"], "--only: 'nosuch' is not a group"),
                     (["--only", "headline"], "--only headline: that group has no section")):
        assert cli.main(argv[:3] + bad + argv[5:]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1
