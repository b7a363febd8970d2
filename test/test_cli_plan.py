"""`uavjam plan` and `uavjam evaluate` end to end, as a user runs them."""
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from uavjam_ros import baselines, metrics
from uavjam_ros.planfile import read_plan
from uavjam_ros.scenario import DEFAULT_SCENARIO_PATH, Scenario


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def small_scenario(tmp_path_factory):
    data = yaml.safe_load(DEFAULT_SCENARIO_PATH.read_text())
    data.update(slot_s=5.0, opt_sample_points=60, eval_grid_spacing_m=10.0)
    f = tmp_path_factory.mktemp("sc") / "small.yaml"
    f.write_text(yaml.safe_dump(data))
    return f


def test_plan_then_evaluate(tmp_path, small_scenario):
    out = tmp_path / "p.json"
    r = cli("plan", "--scenario", str(small_scenario), "--objective", "known", "--eve", "150,250",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "iter" in r.stderr and "objective" in r.stderr       # progress on stderr
    d = json.loads(out.read_text())
    assert d["schema"] == "uavjam.plan/1"
    for k in ("t_s", "x_m", "y_m", "z_m", "source_power_w", "jam_power_w"):
        assert len(d["slots"][k]) == 60
    assert (d["slots"]["t_s"][0] == pytest.approx(5.0)
            and d["slots"]["t_s"][-1] == pytest.approx(300.0))
    assert set(d["metrics"]) >= {"objective_bps_hz", "expected_bps_hz", "worst_bps_hz",
                                 "at_candidates"}
    assert [h["iteration"] for h in d["history"]] == list(range(len(d["history"])))
    assert d["iterations"] == len(d["history"]) - 1 and isinstance(d["converged"], bool)
    # the known objective is the secrecy at the given Eve, on the evaluation grid's candidate list
    at = {tuple(c["eve_m"][:2]): c["secrecy_bps_hz"] for c in d["metrics"]["at_candidates"]}
    assert at[(150.0, 250.0)] == pytest.approx(d["metrics"]["objective_bps_hz"], rel=1e-9)

    r = cli("evaluate", str(out), "--json")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    for k in ("expected_bps_hz", "worst_bps_hz"):
        assert m[k] == pytest.approx(d["metrics"][k], rel=1e-12, abs=1e-15)
    r = cli("evaluate", str(out))
    assert (r.returncode == 0 and "expected (mean over region)" in r.stdout
            and "all constraints hold" in r.stdout)


def test_evaluate_foreign_plan(tmp_path):
    """A plan file written by someone else: only the required fields, Table I implied."""
    sc = Scenario()
    b = baselines.straight(sc)
    d = {"schema": "uavjam.plan/1",
         "slots": {"x_m": b.q_xy_m[:, 0].tolist(), "y_m": b.q_xy_m[:, 1].tolist(),
                   "source_power_w": [1.0] * 600, "jam_power_w": [0.01] * 600}}
    f = tmp_path / "foreign.json"
    f.write_text(json.dumps(d))
    r = cli("evaluate", str(f), "--json", "--no-exact")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    ref = metrics.evaluate_plan(b, exact=False)
    assert m["expected_bps_hz"] == pytest.approx(ref.expected_bps_hz, rel=1e-12)
    # a foreign plan with other timing: 120 slots of 2.5 s
    d2 = {"schema": "uavjam.plan/1", "slot_s": 2.5,
          "slots": {"x_m": np.linspace(-95, 500, 120).tolist(), "y_m": [100.0] * 120,
                    "source_power_w": [1.0] * 120, "jam_power_w": [0.0] * 120}}
    f.write_text(json.dumps(d2))
    r = cli("evaluate", str(f), "--no-exact")
    assert r.returncode == 0 and "120 x 2.5 s" in r.stdout, r.stderr + r.stdout


@pytest.mark.parametrize("content,needle", [
    ("{not json", "not valid JSON"),
    ('{"schema": "uavjam.plan/3"}', "schema"),
    ('{"schema": "uavjam.plan/1", "slots": {"x_m": [NaN], "y_m": [1], '
     '"source_power_w": [1], "jam_power_w": [0]}}', "NaN"),
    ('{"schema": "uavjam.plan/1", "slots": {"x_m": [1, 2], "y_m": [1], '
     '"source_power_w": [1], "jam_power_w": [0]}}', "entries"),
])
def test_evaluate_bad_plan_files(tmp_path, content, needle):
    f = tmp_path / "bad.json"
    f.write_text(content)
    r = cli("evaluate", str(f))
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_written_plan_roundtrips(tmp_path, small_scenario):
    out = tmp_path / "s.json"
    assert cli("plan", "--scenario", str(small_scenario), "--objective", "straight",
               "--out", str(out)).returncode == 0
    p = read_plan(out)
    b = baselines.straight(p.scenario)
    assert np.array_equal(p.q_xy_m, b.q_xy_m) and np.array_equal(p.jam_power_w, b.jam_power_w)


def test_written_files_honour_the_umask(tmp_path):
    """Plan and data files get the mode a plain open() gives (mkstemp alone would make 0600)."""
    import os
    import stat

    from uavjam_ros.planfile import atomic_write_text

    umask = os.umask(0o022)
    os.umask(umask)
    atomic_write_text(tmp_path / "a.txt", "x")
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o666 & ~umask
    assert (tmp_path / "a.txt").read_text() == "x"


@pytest.mark.parametrize("init", ["bogus", "hover:", "hover:a,b", "hover:1,2/jam=x", "hover:1,2,3",
                                  "straight/loud", "hover:nan,1", "straight/jam=99"])
def test_bad_init_is_one_line_exit_2(init, small_scenario, tmp_path, capsys):
    from uavjam_ros import cli as uavjam

    rc = uavjam.main(["plan", "--scenario", str(small_scenario), "--init", "straight",
                      "--init", init, "--out", str(tmp_path / "p.json"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "init:" in err and err.count("\n") == 1, err
    assert not (tmp_path / "p.json").exists()


def test_bad_init_has_no_traceback(small_scenario, tmp_path):
    r = cli("plan", "--scenario", str(small_scenario), "--init", "bogus",
            "--out", str(tmp_path / "p.json"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == ["uavjam plan: init: must be 'straight' or "
                                             "'hover:X,Y' (optionally /jam=W or /nojam), "
                                             "got 'bogus'"]


@pytest.mark.parametrize("eve_args", [["--eve", "-25,-74"], ["--eve=-25,-74"],
                                      ["--eve", "-25.5,-7.4e1"]])
def test_negative_coordinates_as_typed(eve_args, small_scenario, tmp_path):
    from uavjam_ros import cli as uavjam

    out = tmp_path / "h.json"
    rc = uavjam.main(["plan", "--scenario", str(small_scenario), "--objective", "hover", *eve_args,
                      "--out", str(out), "--quiet"])
    assert rc == 0
    p = read_plan(out)
    x, y = (float(v) for v in eve_args[-1].split("=")[-1].split(","))
    assert p.extra["eve_m"] == [x, y, 0.0]
    # the hover baseline flies to the typed point (it is reachable in Table I's 300 s)
    assert np.min(np.hypot(p.q_xy_m[:, 0] - x, p.q_xy_m[:, 1] - y)) < 1e-6


def test_negative_hover_start(small_scenario, tmp_path):
    data = yaml.safe_load(small_scenario.read_text())
    data["max_iterations"] = 2
    f = tmp_path / "short.yaml"
    f.write_text(yaml.safe_dump(data))
    out = tmp_path / "k.json"
    r = cli("plan", "--scenario", str(f), "--objective", "known", "--eve", "-25,-74",
            "--init", "hover:-10,5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert d["solver"]["init"] == "hover:-10,5" and d["eve_m"][:2] == [-25.0, -74.0]


def test_a_missing_subcommand_module_is_an_error_not_skipped(monkeypatch):
    from uavjam_ros import cli as uavjam

    monkeypatch.setattr(uavjam, "SUBCOMMANDS", uavjam.SUBCOMMANDS + [
        ("ghost", "uavjam_ros.commands.ghost", "a subcommand whose module does not exist")])
    with pytest.raises(ModuleNotFoundError, match="uavjam_ros.commands.ghost"):
        uavjam.build_parser([])


def test_jobs_give_the_same_plan_file(small_scenario, tmp_path, capsys):
    """`--jobs 1` and `--jobs 2` write the same plan file but for the clock fields; `--jobs 0`
    is a usage error."""
    from uavjam_ros import cli as uavjam

    files = {}
    for jobs in ("1", "2"):
        out = tmp_path / f"p{jobs}.json"
        assert uavjam.main(["plan", "--scenario", str(small_scenario), "--objective", "cvar",
                            "--jobs", jobs, "--out", str(out), "--quiet"]) == 0
        p = json.loads(out.read_text())
        p.pop("solve_s")
        p["solver"].pop("step_times_s")
        files[jobs] = p
    assert files["1"] == files["2"]
    capsys.readouterr()
    rc = uavjam.main(["plan", "--scenario", str(small_scenario), "--jobs", "0",
                      "--out", str(tmp_path / "p0.json"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "--jobs: must be at least 1" in err and not (tmp_path / "p0.json").exists()
