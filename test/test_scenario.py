"""Scenario validation: every bad input is one line naming the key, exit status 2."""
import subprocess
import sys

import pytest
import yaml

from uavjam_ros.scenario import DEFAULT_SCENARIO_PATH, Scenario, ScenarioError, load_scenario


def test_table1_file_matches_model_defaults():
    sc = load_scenario(DEFAULT_SCENARIO_PATH)
    assert sc == Scenario()
    assert sc.n_slots == 600
    assert sc.gamma0 == pytest.approx(1e9)
    assert sc.uav_power_avg_w == pytest.approx(0.01)
    assert sc.uav_power_peak_w == pytest.approx(0.04)
    assert sc.source_power_avg_w == pytest.approx(1.0)
    assert sc.source_power_peak_w == pytest.approx(3.981, rel=1e-3)
    assert sc.eve_mean_gain == pytest.approx(100.0)


BAD = [
    ({"ellipse_a_m": 150.0}, "ellipse_a_m", "2a >"),
    ({"flight_time_s": 150.0}, "flight_time_s", "too short"),
    ({"uav_start_m": [-900.0, 100.0]}, "uav_start_m", "inside the coverage ellipse"),
    ({"uav_end_m": [500.0, 900.0]}, "uav_end_m", "inside the coverage ellipse"),
    ({"altitude_m": -5.0}, "altitude_m", "> 0"),
    ({"beta0_db": float("nan")}, "beta0_db", "finite"),
    ({"max_speed_mps": float("inf")}, "max_speed_mps", "finite"),
    ({"guard_bob_m": -1.0}, "guard_bob_m", ">= 0"),
    ({"uav_power_peak_dbm": 5.0}, "uav_power_peak_dbm", "peak power must be >= average"),
    ({"source_power_peak_dbm": 20.0}, "source_power_peak_dbm", "peak power must be >= average"),
    ({"altitud_m": 100.0}, "altitud_m", "unknown key"),
    ({"slot_s": "fast"}, "slot_s", "must be a number"),
]


@pytest.mark.parametrize("override,key,rule", BAD)
def test_bad_values_name_key_and_rule(tmp_path, override, key, rule):
    data = yaml.safe_load(DEFAULT_SCENARIO_PATH.read_text())
    data.update(override)
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert msg.startswith(key) and rule in msg and "\n" not in msg


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("override,key,rule", BAD[:4] + BAD[5:6] + BAD[8:11])
def test_cli_bad_scenario_exit_2_one_line(tmp_path, override, key, rule):
    data = yaml.safe_load(DEFAULT_SCENARIO_PATH.read_text())
    data.update(override)
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(data))  # PyYAML writes NaN as .nan
    out = tmp_path / "p.json"
    r = _cli("plan", "--scenario", str(f), "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and rule in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_cli_missing_and_malformed_files(tmp_path):
    r = _cli("plan", "--scenario", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "p.json"))
    assert (r.returncode == 2 and "file not found" in r.stderr
            and len(r.stderr.strip().splitlines()) == 1)
    bad = tmp_path / "bad.yaml"
    bad.write_text("altitude_m: [1, 2\nslot_s: 0.5\n")
    r = _cli("plan", "--scenario", str(bad), "--out", str(tmp_path / "p.json"))
    assert (r.returncode == 2 and "malformed YAML" in r.stderr
            and len(r.stderr.strip().splitlines()) == 1)
    assert "Traceback" not in r.stderr


def test_cli_bad_arguments(tmp_path):
    r = _cli("plan", "--objective", "known", "--out", str(tmp_path / "p.json"))
    assert r.returncode == 2 and "--eve" in r.stderr
    r = _cli("plan", "--objective", "known", "--eve", "1,x", "--out", str(tmp_path / "p.json"))
    assert r.returncode == 2 and "--eve" in r.stderr
    r = _cli("plan", "--flight-time", "-3", "--out", str(tmp_path / "p.json"))
    assert r.returncode == 2 and "--flight-time" in r.stderr
