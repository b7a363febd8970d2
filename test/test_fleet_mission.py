"""Issue 18 item 3: `export` writes one mission per vehicle (files named by vehicle id,
distinct system ids), `upload` takes one connection per vehicle (`--connect ID=URL`)."""
from __future__ import annotations

import json
import subprocess
import sys

from uavjam_ros import baselines
from uavjam_ros.mavlink.cliargs import settings_from_args
from uavjam_ros.mavlink.fakepeer import FakeAutopilot
from uavjam_ros.mavlink.files import read_plan_items, render
from uavjam_ros.mavlink.mission import build_mission
from uavjam_ros.mavlink import settings
from uavjam_ros.planfile import write_plan
from uavjam_ros.scenario import load_scenario

import fleet_reference

UAVS = [{"uav_start_m": [60.0, 80.0], "uav_end_m": [240.0, 80.0]},
        {"id": "north", "uav_start_m": [60.0, 140.0], "uav_end_m": [240.0, 140.0],
         "altitude_m": 45.0}]


def fleet_plan_file(tmp_path):
    sc = load_scenario(fleet_reference.short_path(), {"uavs": UAVS})
    plan = baselines.straight(sc)
    path = tmp_path / "fleet.json"
    write_plan(path, plan)
    return plan, path


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_export_writes_one_mission_per_vehicle(tmp_path):
    plan, path = fleet_plan_file(tmp_path)
    out = tmp_path / "out"
    r = cli("export", str(path), "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["fleet.json", "uav0.plan", "uav0.waypoints", "uav0.power.json",
                            "north.plan", "north.waypoints", "north.power.json"])
    index = json.loads((out / "fleet.json").read_text())["vehicles"]
    assert [v["id"] for v in index] == ["uav0", "north"]
    assert [v["system_id"] for v in index] == [1, 2]
    # each vehicle's file is its own mission: the one-UAV mission of its one-vehicle plan
    opts = settings.mission_options(settings_from_args(_no_args()))
    for k, vid in enumerate(("uav0", "north")):
        want = build_mission(plan.vehicle_plan(k), opts)
        text = render(plan.vehicle_plan(k), want, ["plan", "waypoints"], vid)
        assert (out / f"{vid}.plan").read_text() == text[f"{vid}.plan"]
        assert (out / f"{vid}.waypoints").read_text() == text[f"{vid}.waypoints"]
        _, items = read_plan_items(out / f"{vid}.plan")
        alts = {round(float(i["params"][6]), 3) for i in items if i["command"] == 16}
        assert alts == {float(plan.scenario.fleet[k].altitude_m)}
    # --stem prefixes every name
    r = cli("export", str(path), "--out", str(tmp_path / "s"), "--stem", "mission")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "s" / "mission.north.plan").exists()
    assert (tmp_path / "s" / "mission.fleet.json").exists()


def _no_args():
    import argparse
    return argparse.Namespace(config=None, home=None)


def test_upload_takes_one_connection_per_vehicle(tmp_path):
    plan, path = fleet_plan_file(tmp_path)
    with FakeAutopilot(system_id=1) as a, FakeAutopilot(system_id=2) as b:
        r = cli("upload", str(path), "--connect", f"uav0={a.url}", "--connect",
                f"north={b.url}", "--json", timeout=120)
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        assert [v["id"] for v in d["vehicles"]] == ["uav0", "north"]
        assert all(v["success"] for v in d["vehicles"])
        assert a.state.uploads_completed == 1 and b.state.uploads_completed == 1
        # each autopilot holds its own vehicle's mission
        assert a.state.stored != b.state.stored
    bad = cli("upload", str(path), "--connect", "uav0=udpout:127.0.0.1:9")
    assert bad.returncode == 2 and "connect: the plan's vehicles are uav0, north" in bad.stderr
    bad = cli("upload", str(path), "--url", "udpout:127.0.0.1:9")
    assert bad.returncode == 2 and "connect:" in bad.stderr
