"""Hostile inputs to the `uavjam` CLI, as a table: every bad input is exactly one line on
stderr with exit status 2 and no traceback; the legitimate oddities survive.

The cases call `uavjam_ros.cli.main` in-process (fast); a subprocess only where the real
process matters (how a warning prints). Fault tests: corrupt stored plans read by `evaluate`
(in the table), a corrupt sweep cache entry (below); the double Ctrl-C on the demo is
test_demo.py::test_ctrl_c_stops_every_process_the_demo_started[again-during-clean-up].
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from uavjam_ros import baselines, cli, region, sweep
from uavjam_ros.planfile import write_plan
from uavjam_ros.scenario import DEFAULT_SCENARIO_PATH, Scenario, ScenarioError, load_scenario

REPO = Path(__file__).resolve().parent.parent
TABLE1 = yaml.safe_load(DEFAULT_SCENARIO_PATH.read_text())
SMALL = {"slot_s": 5.0, "opt_sample_points": 60, "eval_grid_spacing_m": 10.0}


def _yaml(d: dict) -> str:
    return yaml.safe_dump(d, sort_keys=False)


def _scenario(**changes) -> str:
    return _yaml({**TABLE1, **changes})


def _sweep(vary=None, set_=None, scenario=None, base=None) -> str:
    d = {"name": "hostile"}
    if scenario is not None:
        d["scenario"] = scenario
    if base is not None:
        d["base"] = base
    g = {"name": "g", "methods": ["straight"]}
    if vary is not None:
        g["vary"] = vary
    if set_ is not None:
        g["set"] = set_
    d["groups"] = [g]
    return _yaml(d)


@pytest.fixture(scope="module")
def good_plan_text(tmp_path_factory) -> str:
    f = tmp_path_factory.mktemp("plan") / "ok.plan.json"
    write_plan(f, baselines.straight(Scenario()))
    return f.read_text()


def _plan_with(text: str, **changes) -> str:
    d = json.loads(text)
    d.update(changes)
    return json.dumps(d)


#: name -> content (str or bytes) of the input files the cases use; "{good}" is a valid plan.
FILES = {
    # scenarios
    "binary.yaml": bytes(range(256)) * 8,
    "dup.yaml": "slot_s: 0.5\nflight_time_s: 300.0\nslot_s: 1.0\n",
    "empty_region.yaml": _scenario(guard_alice_m=1000.0),
    "sliver_region.yaml": _scenario(guard_alice_m=440.0, guard_bob_m=440.0),
    "tiny_slots.yaml": _scenario(slot_s=1e-6),
    "mm_grid.yaml": _scenario(eval_grid_spacing_m=0.001),
    "huge_sample.yaml": _scenario(opt_sample_points=100_000_000),
    "eve_outside.yaml": _scenario(eve_candidates_m=[[2000.0, 0.0, 0.0]]),
    "nested.yaml": "[" * 1000 + "]" * 1000,
    "list.yaml": "- 1\n- 2\n",
    "nan.yaml": _scenario(altitude_m=float("nan")),
    # sweeps
    "vary_nan.yaml": _sweep(vary={"flight_time_s": [300.0, float("nan")]}),
    "vary_inf.yaml": _sweep(vary={"altitude_m": [float("inf")]}),
    "vary_text.yaml": _sweep(vary={"max_speed_mps": [3.0, "fast"]}),
    "vary_bool.yaml": _sweep(vary={"beta0_db": [True]}),
    "set_nan.yaml": _sweep(set_={"beta0_db": float("nan")}),
    "base_text.yaml": _sweep(base={"slot_s": "half"}),
    "sweep_missing_scenario.yaml": _sweep(scenario="no_such_scenario.yaml"),
    "sweep_binary_scenario.yaml": _sweep(scenario="binary.yaml"),
    "sweep_dup.yaml": "name: a\nname: b\ngroups: [{methods: [straight]}]\n",
    "sweep_ok.yaml": _sweep(base=SMALL),
    # plan files
    "nested.json": "[" * 100000 + "]" * 100000,
    "nested_metrics.json": "{good}",  # replaced below: deep nesting inside a valid plan
    "binary.json": bytes(range(256)) * 8,
    "empty.json": "",
    "truncated.json": "{good}[:2000]",
    "iterations_text.json": "{good}:iterations=abc",
    "metrics_list.json": "{good}:metrics=[1,2]",
    "converged_text.json": "{good}:converged=maybe",
    "solve_s_text.json": "{good}:solve_s=slow",
    "x_text.json": '{"schema": "uavjam.plan/1", "slots": {"x_m": ["a"], "y_m": [1], '
                   '"source_power_w": [1], "jam_power_w": [0]}}',
    "nan.json": '{"schema": "uavjam.plan/1", "slots": {"x_m": [NaN], "y_m": [1], '
                '"source_power_w": [1], "jam_power_w": [0]}}',
    "scenario_guard.json": "{good}:scenario.guard_alice_m=1000",
    "unknown_key.yaml": "bogus_m: 1\n",
    "cand_2d.yaml": "eve_candidates_m: [[1, 2]]\n",
    "alice_z.yaml": "alice_m: [0, 0, 5]\n",
    "a_file": "not a folder\n",
}


@pytest.fixture()
def files(tmp_path: Path, good_plan_text: str) -> Path:
    for name, content in FILES.items():
        if isinstance(content, bytes):
            (tmp_path / name).write_bytes(content)
            continue
        if content == "{good}[:2000]":
            content = good_plan_text[:2000]
        elif content.startswith("{good}:"):
            key, val = content[len("{good}:"):].split("=", 1)
            d = json.loads(good_plan_text)
            if key.startswith("scenario."):
                d["scenario"][key.split(".", 1)[1]] = float(val)
            else:
                d[key] = yaml.safe_load(val)
            content = json.dumps(d)
        elif name == "nested_metrics.json":
            content = good_plan_text.replace('"metrics": {', '"metrics": {"deep": '
                                             + "[" * 100000 + "]" * 100000 + ", ", 1)
        (tmp_path / name).write_text(content)
    (tmp_path / "a_dir").mkdir()
    return tmp_path


def _p(name: str) -> str:
    return "{tmp}/" + name


SWEEP = ["sweep", str(REPO / "config" / "sweeps" / "small.yaml"), "--workers", "1",
         "--no-progress"]

#: (case id, argv, a piece of the one-line error). "{tmp}" is the test's folder.
BAD = [
    # -- argparse: one line, not the usage block
    ("no-command", [], "a command is needed"),
    ("unknown-command", ["levitate"], "invalid choice"),
    ("unknown-option", ["--nonsense"], "unrecognized arguments"),
    ("plan-missing-out", ["plan"], "--out"),
    ("plan-bad-objective", ["plan", "--objective", "best", "--out", "x.json"], "invalid choice"),
    ("plan-flight-time-text", ["plan", "--flight-time", "long", "--out", "x.json"],
     "invalid float"),
    ("evaluate-missing-plan", ["evaluate"], "plan"),
    ("sweep-missing-config", ["sweep"], "config"),
    ("demo-domain-text", ["demo", "--domain-id", "ten"], "invalid int"),
    ("sweep-workers-text", ["sweep", "small", "--workers", "many"], "invalid int"),
    # -- output paths of plan (checked before any solve)
    ("plan-out-empty", ["plan", "--objective", "straight", "--out", ""], "empty path"),
    ("plan-out-dir", ["plan", "--objective", "straight", "--out", _p("a_dir")], "is a folder"),
    ("plan-out-slash", ["plan", "--objective", "straight", "--out", _p("new/")], "is a folder"),
    ("plan-out-under-file", ["plan", "--objective", "straight", "--out", _p("a_file/p.json")],
     "is a file, not a folder"),
    ("plan-out-read-only", ["plan", "--objective", "straight", "--out",
                            "/proc/uavjam-hostile/p.json"], "cannot write"),
    # -- output paths of sweep and figures
    ("sweep-out-empty", [*SWEEP, "--out", ""], "--sweep-out: empty path"),
    ("sweep-out-file", [*SWEEP, "--out", _p("a_file")], "is not a folder"),
    ("sweep-out-under-file", [*SWEEP, "--out", _p("a_file/sub")], "is a file, not a folder"),
    ("sweep-out-read-only", [*SWEEP, "--out", "/proc/uavjam-hostile"], "cannot write"),
    ("figures-out-file", ["figures", "--no-run", "--config", "small", "--out", _p("a_file")],
     "is not a folder"),
    ("figures-report-dir", ["figures", "--no-run", "--config", "small", "--out", _p("figs"),
                            "--report", _p("a_dir")], "is a folder"),
    # -- scenario files
    ("scenario-binary", ["plan", "--scenario", _p("binary.yaml"), "--out", _p("o.json")],
     "not a text file"),
    ("scenario-duplicate-key", ["plan", "--scenario", _p("dup.yaml"), "--out", _p("o.json")],
     "'slot_s' given twice"),
    ("scenario-nested", ["plan", "--scenario", _p("nested.yaml"), "--out", _p("o.json")],
     "nested too deeply"),
    ("scenario-a-list", ["plan", "--scenario", _p("list.yaml"), "--out", _p("o.json")],
     "mapping"),
    ("scenario-a-dir", ["plan", "--scenario", _p("a_dir"), "--out", _p("o.json")],
     "is a directory"),
    ("scenario-nan", ["plan", "--scenario", _p("nan.yaml"), "--out", _p("o.json")],
     "altitude_m: must be a finite number"),
    ("scenario-empty-region", ["plan", "--scenario", _p("empty_region.yaml"),
                               "--out", _p("o.json")], "guard_alice_m: the guard discs"),
    ("scenario-sliver-region", ["plan", "--scenario", _p("sliver_region.yaml"),
                                "--out", _p("o.json")], "it needs >= 1 %"),
    ("scenario-tiny-slots", ["plan", "--scenario", _p("tiny_slots.yaml"), "--out", _p("o.json")],
     "slot_s: 1e-06 s over flight_time_s = 300 s gives 300000000 slots"),
    ("scenario-mm-grid", ["plan", "--scenario", _p("mm_grid.yaml"), "--out", _p("o.json")],
     "eval_grid_spacing_m: a 0.001 m grid"),
    ("scenario-huge-sample", ["plan", "--scenario", _p("huge_sample.yaml"),
                              "--out", _p("o.json")], "opt_sample_points: at most 100000"),
    ("scenario-eve-outside", ["plan", "--scenario", _p("eve_outside.yaml"),
                              "--out", _p("o.json")], "eve_candidates_m[0]: must lie inside"),
    # -- sweep files
    ("sweep-vary-nan", ["sweep", _p("vary_nan.yaml"), "--out", _p("s")],
     "vary.flight_time_s[1]: must be a finite number"),
    ("sweep-vary-inf", ["sweep", _p("vary_inf.yaml"), "--out", _p("s")],
     "vary.altitude_m[0]: must be a finite number"),
    ("sweep-vary-text", ["sweep", _p("vary_text.yaml"), "--out", _p("s")],
     "vary.max_speed_mps[1]: must be a number"),
    ("sweep-vary-bool", ["sweep", _p("vary_bool.yaml"), "--out", _p("s")],
     "vary.beta0_db[0]: must be a number"),
    ("sweep-set-nan", ["sweep", _p("set_nan.yaml"), "--out", _p("s")],
     "set.beta0_db: must be a finite number"),
    ("sweep-base-text", ["sweep", _p("base_text.yaml"), "--out", _p("s")],
     "base.slot_s: must be a number"),
    ("sweep-missing-scenario", ["sweep", _p("sweep_missing_scenario.yaml"), "--out", _p("s")],
     "file not found"),
    ("sweep-binary-scenario", ["sweep", _p("sweep_binary_scenario.yaml"), "--out", _p("s")],
     "not a text file"),
    ("sweep-duplicate-key", ["sweep", _p("sweep_dup.yaml"), "--out", _p("s")],
     "'name' given twice"),
    ("sweep-missing-file", ["sweep", _p("nope.yaml"), "--out", _p("s")], "file not found"),
    # -- plan files read by evaluate (also the corrupt-stored-plan faults)
    ("evaluate-nested", ["evaluate", _p("nested.json")], "nested too deeply"),
    ("evaluate-nested-metrics", ["evaluate", _p("nested_metrics.json")], "nested too deeply"),
    ("evaluate-binary", ["evaluate", _p("binary.json")], "cannot read"),
    ("evaluate-empty", ["evaluate", _p("empty.json")], "not valid JSON"),
    ("evaluate-truncated", ["evaluate", _p("truncated.json")], "not valid JSON"),
    ("evaluate-iterations-text", ["evaluate", _p("iterations_text.json")],
     "iterations must be a whole number"),
    ("evaluate-metrics-list", ["evaluate", _p("metrics_list.json")], "metrics must be an object"),
    ("evaluate-converged-text", ["evaluate", _p("converged_text.json")],
     "converged must be true or false"),
    ("evaluate-solve-s-text", ["evaluate", _p("solve_s_text.json")], "solve_s must be a number"),
    ("evaluate-x-text", ["evaluate", _p("x_text.json")], "slots.x_m must hold only numbers"),
    ("evaluate-nan", ["evaluate", _p("nan.json")], "NaN"),
    ("evaluate-empty-region", ["evaluate", _p("scenario_guard.json")],
     "scenario.guard_alice_m: the guard discs"),
    ("evaluate-dir", ["evaluate", _p("a_dir")], "cannot read"),
    ("evaluate-missing", ["evaluate", _p("nope.json")], "file not found"),
    # -- other plan and sweep arguments (these held already; kept so they stay held)
    ("plan-eve-nan", ["plan", "--objective", "hover", "--eve", "nan,1", "--out", "o.json"],
     "--eve: expected two finite numbers"),
    ("plan-eve-four", ["plan", "--eve", "1,2,3,4", "--out", "o.json"], "--eve"),
    ("plan-known-without-eve", ["plan", "--objective", "known", "--out", "o.json"],
     "needs an Eve position"),
    ("plan-flight-time-negative", ["plan", "--flight-time", "-1", "--out", "o.json"],
     "--flight-time: must be a positive number"),
    ("plan-flight-time-huge", ["plan", "--flight-time", "1e12", "--out", "o.json"],
     "gives 2000000000000 slots; at most 1000000 fit"),
    ("scenario-unknown-key", ["plan", "--scenario", _p("unknown_key.yaml"), "--out", "o.json"],
     "bogus_m: unknown key"),
    ("scenario-candidate-2d", ["plan", "--scenario", _p("cand_2d.yaml"), "--out", "o.json"],
     "eve_candidates_m[0]: must be a list of 3 numbers"),
    ("scenario-alice-in-the-air", ["plan", "--scenario", _p("alice_z.yaml"), "--out", "o.json"],
     "alice_m: ground nodes must have z = 0"),
    ("sweep-workers-0", [*SWEEP, "--workers", "0"], "--workers: must be >= 1"),
    ("sweep-scheduler-bogus", ["sweep", "small", "--scheduler", "bogus"], "--scheduler"),
    ("figures-no-results", ["figures", "--no-run", "--config", "small", "--out", _p("figs"),
                            "--sweep-out", _p("none")], "no sweep results"),
    ("evaluate-dev-null", ["evaluate", "/dev/null"], "not valid JSON"),
    # -- demo (refused before any ROS process starts)
    ("demo-domain-0", ["demo", "--domain-id", "0", "--out", _p("d")],
     "--domain-id: must be in 1..232"),
    ("demo-domain-233", ["demo", "--domain-id", "233", "--out", _p("d")], "must be in 1..232"),
    ("demo-domain-negative", ["demo", "--domain-id", "-5", "--out", _p("d")], "must be in 1..232"),
    ("demo-set-bogus", ["demo", "--set", "bogus_key=1", "--out", _p("d")],
     "--set: unknown key 'bogus_key'; valid keys: "),
    ("demo-set-typo", ["demo", "--set", "flight_tme_s=240", "--out", _p("d")],
     "did you mean flight_time_s"),
    ("demo-set-no-equals", ["demo", "--set", "flight_time_s", "--out", _p("d")],
     "expected KEY=VALUE"),
]


def run_main(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        rc = cli.main(argv)
    except SystemExit as e:  # argparse
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("argv,needle", [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_input_is_one_line_exit_2(argv, needle, files, capsys, monkeypatch):
    monkeypatch.chdir(files)
    argv = [a.replace("{tmp}", str(files)) for a in argv]
    rc, out, err = run_main(argv, capsys)
    assert rc == 2, (rc, err)
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1 and err.endswith("\n"), err
    assert needle in err, err
    if argv and argv[0] == "plan":
        assert not (files / "o.json").exists()


def test_the_table_covers_every_class():
    """The tally in the report is counted from this table; keep its classes all present."""
    ids = [c[0] for c in BAD]
    assert len(ids) == len(set(ids))
    for prefix in ("plan-out-", "sweep-out-", "scenario-", "sweep-vary-", "evaluate-", "demo-"):
        assert sum(i.startswith(prefix) for i in ids) >= 3, prefix


# ---- what must survive -------------------------------------------------------------------------
@pytest.mark.parametrize("candidates", ["table1", "own"])
def test_candidate_inside_a_guard_disc_warns_in_one_line_and_plans(tmp_path, candidates):
    """A candidate inside a guard disc is legitimate, so a warning only, once; none for Table
    I's own candidate 2 (inside Bob's disc), which every run of the defaults would repeat."""
    out, small = tmp_path / "p.json", tmp_path / "small.yaml"
    cands = TABLE1["eve_candidates_m"]
    if candidates == "own":
        cands = cands[:3] + [[300.0, 10.0, 0.0]]
    small.write_text(_scenario(**SMALL, eve_candidates_m=cands))
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "plan", "--objective", "straight",
                        "--scenario", str(small), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    warn = [line for line in r.stderr.splitlines() if "warning" in line]
    assert warn == ([] if candidates == "table1" else
                    ["uavjam plan: warning: eve_candidates_m[3]: (300, 10) lies inside a guard "
                     "disc, outside Eve's region (allowed: it is still evaluated)"]), r.stderr
    assert "Traceback" not in r.stderr and out.exists()
    # it is evaluated: the plan reports a secrecy at all four candidates
    assert len(json.loads(out.read_text())["metrics"]["at_candidates"]) == 4


def test_output_path_in_a_new_folder_is_created(tmp_path, capsys):
    """Its last folder level only (test_hostile_door: a deeper one is refused)."""
    out, small = tmp_path / "a" / "p.json", tmp_path / "small.yaml"
    small.write_text(_scenario(**SMALL))
    rc, _, err = run_main(["plan", "--objective", "straight", "--scenario", str(small),
                           "--out", str(out), "--quiet"], capsys)
    assert rc == 0 and out.exists(), err


def test_region_sizes_at_the_limits_are_accepted():
    """Just inside every size limit: accepted (the limits refuse only what cannot fit)."""
    sc = load_scenario(None, {"guard_alice_m": 400.0, "guard_bob_m": 400.0})  # 2.6 % left
    assert 0.01 < region.RegionGeometry.of(sc).region_share() < 0.05
    sc = load_scenario(None, {"slot_s": 0.0003, "flight_time_s": 300.0})
    assert sc.n_slots == 1_000_000
    sc = load_scenario(None, {"opt_sample_points": 100_000, "eval_grid_spacing_m": 0.5})
    assert region.RegionGeometry.of(sc).lattice_size(0.5) <= region.MAX_LATTICE_POINTS


def test_region_code_never_loops_on_an_empty_region():
    """Even past validation, an empty region is an error in bounded time, not a loop."""
    geo = region.RegionGeometry((0.0, 0.0), (300.0, 0.0), 450.0, 1000.0, 50.0)
    assert geo.region_share() == 0.0
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="lattice|fewer than"):
        region._spacing_used(geo, 5.0)
    assert time.perf_counter() - t0 < 60  # generous: it used to run until memory ran out
    with pytest.raises(ValueError, match="points"):
        geo._lattice(0.001, None)


def test_region_share_against_the_area_formula():
    """region_share against geometry: a guard disc wholly inside the ellipse removes
    pi r^2 of its pi a b."""
    a, f, r = 450.0, 150.0, 100.0
    b = np.sqrt(a * a - f * f)
    geo = region.RegionGeometry((0.0, 0.0), (300.0, 0.0), a, r, 0.0)
    assert geo.region_share(n=1024) == pytest.approx(1 - r * r / (a * b), abs=2e-3)


def test_scenario_errors_name_the_key():
    for changes, key in (({"guard_bob_m": 2000.0}, "guard_bob_m"), ({"slot_s": 1e-5}, "slot_s"),
                         ({"eval_grid_spacing_m": 0.01}, "eval_grid_spacing_m")):
        with pytest.raises(ScenarioError) as e:
            load_scenario(None, changes)
        assert str(e.value).startswith(key + ":")


# ---- faults -------------------------------------------------------------------------------------
def test_corrupt_cache_entries_are_recomputed_and_reported(files, capsys):
    """A number edited in a point file fails its digest: recomputed (said on stderr), and
    rows.csv carries the true value again; a truncated point file likewise."""
    out = files / "sweep_out"
    argv = ["sweep", str(files / "sweep_ok.yaml"), "--out", str(out), "--workers", "1",
            "--no-progress"]
    rc, _, err = run_main(argv, capsys)
    assert rc == 0, err
    rows = sweep.read_rows(out)
    true_value = rows[0]["expected_bps_hz"]
    (point,) = (out / "points").glob("*.json")
    text = point.read_text()
    d = json.loads(text)
    d["result"]["metrics"]["expected_bps_hz"] = 42.0
    point.write_text(json.dumps(d, indent=1))
    rc, _, err = run_main(argv, capsys)
    assert rc == 0, err
    assert "fails its digest" in err and "computing the point again" in err
    assert "1 computed, 0 from cache" in err
    assert sweep.read_rows(out)[0]["expected_bps_hz"] == true_value
    assert "42.0" not in (out / "rows.csv").read_text()
    # the recomputed entry is trusted again
    rc, _, err = run_main(argv, capsys)
    assert rc == 0 and "0 computed, 1 from cache" in err and "digest" not in err, err
    point.write_text(point.read_text()[:100])
    rc, _, err = run_main(argv, capsys)
    assert rc == 0 and "is not valid JSON" in err and "1 computed" in err, err
    assert sweep.read_rows(out)[0]["expected_bps_hz"] == true_value
