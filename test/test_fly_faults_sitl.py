"""The vehicle's own failsafe ends the flight (issue 16 item 3), on the real ArduCopter SITL.

A circular geofence of 150 m about home with FENCE_ACTION RTL: the short flight (q0 about
117 m from home, the end 260 m) breaches it. Before the mode watch, `fly` kept streaming and
called that flight a success. Run under `flock /tmp/uavjam-sitl.lock` (one SITL at a time)."""
from __future__ import annotations

import json

from test_sitl_fly import INSTANCE_BASE, SHORT, cli
from uavjam_ros.mavlink.sitl import Sitl


def test_a_geofence_rtl_mid_flight_is_an_abort_by_the_vehicle(tmp_path):
    plan = tmp_path / "known.json"
    r = cli("plan", "--scenario", str(SHORT), "--objective", "known", "--eve", "150,250",
            "--out", str(plan), "--quiet")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    fence = dict(FENCE_ENABLE=1, FENCE_TYPE=2, FENCE_RADIUS=150, FENCE_ACTION=1)
    with Sitl(instance=INSTANCE_BASE + 5, speedup=10.0, params=fence).start() as s:
        r = cli("fly", str(plan), "--connect", s.url, "--out", str(out))
    assert r.returncode == 1, r.stderr[-2000:]
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("uavjam fly: aborted by the vehicle: it switched to RTL"), last
    rep = json.loads((out / "flight.json").read_text())
    assert rep["status"] == "aborted" and not rep["finished"]
    assert rep["aborted"].startswith("aborted by the vehicle")
    # it was flying when the fence took over: not at the end of the schedule
    assert rep["flown_s"] < 80.0 - 5.0
    assert "RTL commanded" not in r.stderr  # not commanded again
