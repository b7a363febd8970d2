"""`uavjam sweep`: same rows serially, on a process pool and on Dask; per-point cache that
resumes an interrupted sweep and never serves a changed input."""
from __future__ import annotations

import json
import shutil

import pytest

from uavjam_ros import cli, sweep

#: Tiny but real: the actual solver on N = 20 slots, Table I geometry otherwise.
TINY = {
    "name": "tiny",
    "base": {"flight_time_s": 220.0, "slot_s": 11.0, "opt_sample_points": 30,
             "max_iterations": 8},
    "groups": [
        {"name": "headline", "methods": ["expected", "known", "paper", "straight", "hover"],
         "eve": [3]},
        {"name": "beta0", "vary": {"beta0_db": [85.0, 90.0]}, "methods": ["expected", "straight"]},
        {"name": "altitude", "vary": {"altitude_m": [100.0, 300.0]}, "methods": ["straight"]},
    ],
}


def tiny_spec(**changes):
    d = json.loads(json.dumps(TINY))
    for k, v in changes.items():
        d[k] = v
    return sweep.parse_sweep(d)


def n_distinct(spec) -> int:
    return len({p.key for p in sweep.expand(spec) if p.infeasible is None})


def _untimed(d):
    """A plan dict without its measured wall times (the only fields allowed to differ)."""
    if isinstance(d, dict):
        return {k: _untimed(v) for k, v in d.items() if k not in ("solve_s", "step_times_s")}
    if isinstance(d, list):
        return [_untimed(v) for v in d]
    return d


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    res = sweep.run_sweep(tiny_spec(), out, workers=1, progress=False)
    bad = [(r["point_id"], r["message"]) for r in res.rows
           if r["status"] not in ("ok", "infeasible")]
    assert not bad, f"reference sweep has failed points: {bad}"
    return res, (out / "rows.csv").read_text()


def test_grid_expansion_dedupes_and_marks_infeasible(reference):
    res, text = reference
    ids = [p.point_id for p in res.points]
    assert ids[:6] == ["headline/expected", "headline/known-eve3", "headline/paper",
                       "headline/straight", "headline/hover-eve3", "beta0/expected/beta0_db=85"]
    assert len(ids) == len(set(ids)) == 11
    # beta0 = 90 dB is the headline point: one run, two rows.
    by_id = {r["point_id"]: r for r in res.rows}
    assert by_id["beta0/expected/beta0_db=90"]["key"] == by_id["headline/expected"]["key"]
    assert (by_id["beta0/expected/beta0_db=90"]["expected_bps_hz"]
            == by_id["headline/expected"]["expected_bps_hz"])
    # headline 5 + beta0=85 (expected, straight); the rest are shared or infeasible
    assert n_distinct(res.spec) == 7 == len(res.computed)
    bad = by_id["altitude/straight/altitude_m=300"]
    assert bad["status"] == "infeasible" and "uav_end_m" in bad["message"]
    assert by_id["headline/expected"]["status"] == "ok"
    assert (by_id["headline/expected"]["expected_bps_hz"]
            > by_id["headline/straight"]["expected_bps_hz"])
    # every ok row has its plan file, which is a valid uavjam.plan/1 file
    from uavjam_ros.planfile import read_plan

    for r in res.rows:
        if r["status"] == "ok":
            plan = read_plan(res.out / r["plan_file"])
            assert plan.objective == r["method"]
            assert plan.metrics["expected_bps_hz"] == r["expected_bps_hz"]
    # rows.csv has the declared columns and one line per point, in grid order
    lines = text.splitlines()
    assert lines[0].split(",") == list(sweep.ROW_COLUMNS)
    assert len(lines) == 1 + len(ids)
    assert [ln.split(",")[0] for ln in lines[1:]] == [str(i) for i in range(len(ids))]
    assert "solve_s" not in lines[0]


def test_same_rows_serial_pool_and_dask(reference, tmp_path):
    from distributed import LocalCluster

    _, ref_text = reference
    pool = sweep.run_sweep(tiny_spec(), tmp_path / "pool", workers=2, progress=False)
    assert pool.backend == "pool" and len(pool.cached) == 0
    assert (tmp_path / "pool" / "rows.csv").read_text() == ref_text
    with LocalCluster(host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        dask = sweep.run_sweep(tiny_spec(), tmp_path / "dask", scheduler=cluster.scheduler_address,
                               progress=False)
    assert dask.backend == "dask" and len(dask.cached) == 0
    assert (tmp_path / "dask" / "rows.csv").read_text() == ref_text
    assert json.loads((tmp_path / "dask" / "rows.json").read_text()) == pool.rows
    # the plans themselves are identical too (apart from the measured solve time)
    for r in pool.rows:
        if r["plan_file"]:
            a = json.loads((tmp_path / "pool" / r["plan_file"]).read_text())
            b = json.loads((tmp_path / "dask" / r["plan_file"]).read_text())
            assert _untimed(a) == _untimed(b)


def test_dask_in_process_cluster(reference, tmp_path):
    from distributed import LocalCluster

    _, ref_text = reference
    with LocalCluster(host="127.0.0.1", protocol="tcp", n_workers=1, threads_per_worker=1,
                      processes=False,
                      dashboard_address=None) as cluster:
        sweep.run_sweep(tiny_spec(), tmp_path / "d", scheduler=cluster.scheduler_address,
                        progress=False)
    assert (tmp_path / "d" / "rows.csv").read_text() == ref_text


def test_interrupted_sweep_resumes_only_missing_points(reference, tmp_path, monkeypatch):
    _, ref_text = reference
    spec = tiny_spec()
    total = n_distinct(spec)
    done = []

    def stop_after_three(point, res):
        done.append(point.key)
        if len(done) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(spec, tmp_path, workers=1, progress=False, on_point=stop_after_three)
    partial = (tmp_path / "rows.csv").read_text()
    assert partial.count(",missing,") == sum(
        1 for p in sweep.expand(spec) if p.infeasible is None and p.key not in done)
    assert len(list((tmp_path / "points").glob("*.json"))) == 3
    # Resume: exactly the missing points are computed (counted at the worker function).
    calls = []
    real = sweep.compute_point
    monkeypatch.setattr(sweep, "compute_point", lambda t: calls.append(t["key"]) or real(t))
    res = sweep.run_sweep(spec, tmp_path, workers=1, progress=False)
    assert sorted(res.cached) == sorted(done)
    assert len(calls) == total - 3 and not set(calls) & set(done)
    assert (tmp_path / "rows.csv").read_text() == ref_text
    # And a third run computes nothing.
    calls.clear()
    res = sweep.run_sweep(spec, tmp_path, workers=1, progress=False)
    assert calls == [] and len(res.cached) == total
    assert (tmp_path / "rows.csv").read_text() == ref_text
    runs = sweep.read_runs(tmp_path)
    assert [r["computed"] for r in runs] == [3, total - 3, 0]


def test_interrupted_pool_sweep_stops_and_resumes(reference, tmp_path):
    _, ref_text = reference
    spec = tiny_spec()
    seen = []

    def stop_after_one(point, res):
        seen.append(point.key)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(spec, tmp_path, workers=2, progress=False, on_point=stop_after_one)
    assert len(seen) == 1
    stored = {p.stem for p in (tmp_path / "points").glob("*.json")}
    assert stored == set(seen)  # the point in flight on the other worker is lost, not half-written
    res = sweep.run_sweep(spec, tmp_path, workers=2, progress=False)
    assert res.cached == seen and len(res.computed) == n_distinct(spec) - 1
    assert (tmp_path / "rows.csv").read_text() == ref_text


def test_changed_inputs_are_never_served_from_cache(reference, tmp_path, monkeypatch):
    ref, _ = reference
    shutil.copytree(ref.out, tmp_path / "c")
    out = tmp_path / "c"
    total = n_distinct(ref.spec)
    calls = []
    real = sweep.compute_point
    monkeypatch.setattr(sweep, "compute_point", lambda t: calls.append(t["key"]) or real(t))

    assert len(sweep.run_sweep(tiny_spec(), out, workers=1, progress=False).cached) == total
    assert calls == []
    # One changed value in one group: only its points (expected and straight) run again.
    d = json.loads(json.dumps(TINY))
    d["groups"][1]["vary"]["beta0_db"] = [84.0, 90.0]
    res = sweep.run_sweep(sweep.parse_sweep(d), out, workers=1, progress=False)
    assert len(calls) == 2 and len(res.computed) == 2
    new_keys = {r["key"] for r in res.rows if r["beta0_db"] == 84.0}
    assert set(calls) == new_keys
    row = next(r for r in res.rows if r["point_id"] == "beta0/expected/beta0_db=84")
    assert row["beta0_db"] == 84.0 and row["status"] == "ok"
    old = next(r for r in ref.rows if r["point_id"] == "beta0/expected/beta0_db=85")
    assert row["key"] != old["key"]
    # A change in the base scenario reaches every point.
    calls.clear()
    d = json.loads(json.dumps(TINY))
    d["base"]["guard_bob_m"] = 40.0
    res = sweep.run_sweep(sweep.parse_sweep(d), out, workers=1, progress=False)
    assert len(calls) == total and res.cached == []
    # A changed scenario *file* too (the sweep names it by path; keys use its contents).
    scen = tmp_path / "scen.yaml"
    scen.write_text("beta0_db: 90.0\n")
    d = json.loads(json.dumps(TINY))
    d["scenario"] = str(scen)
    calls.clear()
    sweep.run_sweep(sweep.parse_sweep(d), out, workers=1, progress=False)
    assert calls == []  # same resolved inputs as Table I: served from the cache
    before = {p.key for p in sweep.expand(sweep.parse_sweep(d))}
    scen.write_text("beta0_db: 89.0\n")
    after_spec = sweep.parse_sweep(d)
    after = {p.key for p in sweep.expand(after_spec) if p.infeasible is None}
    res = sweep.run_sweep(after_spec, out, workers=1, progress=False)
    assert len(after - before) >= 5 and sorted(calls) == sorted(after - before)
    assert all(r["beta0_db"] == 89.0 for r in res.rows
               if r["group"] != "beta0" and r["status"] == "ok")
    # A new code version (e.g. the solver changed) invalidates everything as well.
    calls.clear()
    monkeypatch.setattr(sweep, "code_version", lambda: "something else")
    sweep.run_sweep(tiny_spec(), out, workers=1, progress=False)
    assert len(calls) == total


def test_damaged_cache_entries_are_recomputed(reference, tmp_path, monkeypatch):
    ref, ref_text = reference
    shutil.copytree(ref.out, tmp_path / "c")
    out = tmp_path / "c"
    row = next(r for r in ref.rows if r["point_id"] == "headline/expected")
    plan = out / row["plan_file"]
    plan.write_text(plan.read_text().replace('"objective": "expected"', '"objective": "expectex"'))
    other = next(r for r in ref.rows if r["point_id"] == "headline/paper")
    (out / "points" / f"{other['key']}.json").write_text("{not json")
    calls = []
    real = sweep.compute_point
    monkeypatch.setattr(sweep, "compute_point", lambda t: calls.append(t["key"]) or real(t))
    sweep.run_sweep(tiny_spec(), out, workers=1, progress=False)
    assert sorted(calls) == sorted([row["key"], other["key"]])
    assert (out / "rows.csv").read_text() == ref_text


def test_recompute_flag_ignores_cache(reference, tmp_path):
    ref, ref_text = reference
    shutil.copytree(ref.out, tmp_path / "c")
    res = sweep.run_sweep(tiny_spec(), tmp_path / "c", workers=1, progress=False, recompute=True)
    assert res.cached == [] and len(res.computed) + len(res.failed) == n_distinct(ref.spec)
    assert (tmp_path / "c" / "rows.csv").read_text() == ref_text


def test_failed_points_are_rows_and_not_cached(tmp_path, monkeypatch):
    from uavjam_ros import solver

    def broken(*a, **k):
        raise RuntimeError("solver exploded\nsecond line")

    monkeypatch.setattr(solver, "solve", broken)
    spec = sweep.parse_sweep({"name": "f", "base": TINY["base"],
                              "groups": [{"name": "headline",
                                          "methods": ["expected", "straight"]}]})
    res = sweep.run_sweep(spec, tmp_path, workers=1, progress=False)
    by = {r["method"]: r for r in res.rows}
    assert by["expected"]["status"] == "error"
    assert by["expected"]["message"] == "RuntimeError: solver exploded second line"
    assert by["straight"]["status"] == "ok"
    assert len(res.failed) == 1 and len(res.computed) == 1
    monkeypatch.undo()
    res = sweep.run_sweep(spec, tmp_path, workers=1, progress=False)
    assert len(res.cached) == 1 and len(res.computed) == 1  # the error was retried


@pytest.mark.parametrize("data, words", [
    ({"groups": []}, "groups"),
    ({"groups": [{"methods": ["best"]}]}, "unknown method 'best'"),
    ({"groups": [{"vary": {"altitude": [1]}}]}, "altitude: unknown scenario key"),
    ({"groups": [{"vary": {"altitude_m": []}}]}, "non-empty list"),
    ({"groups": [{"eve": ["x"]}]}, "eve"),
    ({"groups": [{"name": "a"}, {"name": "a"}]}, "unique"),
    ({"colour": 1, "groups": [{}]}, "colour: unknown key"),
    ({"groups": [{"bound": "yes"}]}, "bound: must be true or false"),
])
def test_bad_sweep_files_are_one_line_usage_errors(data, words):
    from uavjam_ros.errors import UsageError

    with pytest.raises(UsageError) as e:
        sweep.parse_sweep(data, source="s.yaml")
    assert words in str(e.value) and "\n" not in str(e.value)


def test_cli_sweep(tmp_path, capsys):
    cfg = tmp_path / "mini.yaml"
    cfg.write_text("name: mini\nbase: {flight_time_s: 220.0, slot_s: 22.0}\n"
                   "groups:\n  - name: headline\n    methods: [straight, hover]\n    eve: [1]\n")
    rc = cli.main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--workers", "1",
                   "--no-progress"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "2 computed, 0 from cache" in err
    assert (tmp_path / "o" / "rows.csv").read_text().count("\n") == 3
    assert len(list((tmp_path / "o" / "plans").glob("*.plan.json"))) == 2
    rc = cli.main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--no-progress"])
    assert rc == 0 and "0 computed, 2 from cache" in capsys.readouterr().err
    for argv, msg in ((["sweep", str(tmp_path / "none.yaml")], "sweep: file not found"),
                      (["sweep", str(cfg), "--workers", "0"], "--workers"),
                      (["sweep", str(cfg), "--scheduler", "http://x"], "tcp://HOST:PORT")):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1


def test_shipped_sweep_files_parse():
    for name in ("small", "paper"):
        spec = sweep.load_sweep(name)
        pts = sweep.expand(spec)
        assert pts and len({p.point_id for p in pts}) == len(pts)
        assert {g.name for g in spec.groups} >= {"headline", "flight_time", "eve_gain",
                                                 "altitude", "speed", "beta0"}


def test_solver_config_fingerprints_the_real_settings(monkeypatch):
    from uavjam_ros.solver import ascent, problem

    cfg = sweep.solver_config()
    assert cfg["version"] == "bca-sca/1"
    assert cfg["screen_iterations"] == ascent.SCREEN_ITERATIONS
    assert cfg["monotone_tol"] == problem.MONOTONE_TOL
    key = sweep.fingerprint()
    monkeypatch.setattr(ascent, "SCREEN_ITERATIONS", ascent.SCREEN_ITERATIONS + 1)
    assert sweep.fingerprint() != key  # a changed setting is a new cache key


def test_baseline_rows_carry_their_objective_and_a_real_success(tmp_path):
    spec = sweep.parse_sweep({"name": "b", "base": TINY["base"],
                              "groups": [{"name": "headline", "methods": ["straight"]}]})
    res = sweep.run_sweep(spec, tmp_path, workers=1, progress=False)
    (row,) = res.rows
    assert row["objective_bps_hz"] == row["expected_bps_hz"] and row["success"] is True


def test_a_group_with_bound_certifies_each_plan_and_leaves_other_keys_alone(tmp_path):
    """`bound: true` (issue 17): the bound_* columns hold the plan's certificate (the share
    times the bound is the plan's own value); a group without it keeps its cache keys."""
    g = {"name": "headline", "methods": ["hover"], "eve": [1]}
    plain = sweep.parse_sweep({"name": "b", "base": TINY["base"], "groups": [g]})
    spec = sweep.parse_sweep({"name": "b", "base": TINY["base"], "groups": [dict(g, bound=True)]})
    assert sweep.expand(plain)[0].key == sweep.point_key(
        sweep.expand(plain)[0]) != sweep.expand(spec)[0].key
    (row,) = sweep.run_sweep(spec, tmp_path, workers=1, progress=False).rows
    assert row["bound_objective"] == "known"
    assert row["bound_bps_hz"] >= row["secrecy_at_eve1_bps_hz"] > 0
    assert row["bound_share"] * row["bound_bps_hz"] == pytest.approx(row["secrecy_at_eve1_bps_hz"])
