"""Upload-plus-verify time of the Table I mission on loopback, against mavsdk's MissionRawServer.

    .venv/bin/python bench/bench_upload.py [--repeat 10] [--tolerance-m 1.0] [--plan FILE] [--json]

Without --plan the mission is the Table I straight line with piecewise jamming power (no
solver run); with --plan any uavjam.plan/1 file (e.g. a solved Table I plan).

Times one `mission_protocol.transfer` (upload, download, compare) over an already connected link,
so the autopilot's 1 Hz heartbeat wait is not counted; the connect time is printed separately.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from uavjam_ros.baselines import straight  # noqa: E402
from uavjam_ros.mavlink.mission_protocol import transfer  # noqa: E402
from uavjam_ros.mavlink.mission import MissionOptions, build_mission  # noqa: E402
from uavjam_ros.mavlink.transport import Link  # noqa: E402
from uavjam_ros.scenario import Scenario  # noqa: E402


def table1_plan():
    sc = Scenario()
    p = straight(sc)
    k = np.arange(sc.n_slots)
    p.jam_power_w = np.where(k < 100, sc.uav_power_peak_w,
                             np.where(k < 300, 0.0, 0.5 * sc.uav_power_avg_w))
    return p


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--tolerance-m", type=float, default=1.0)
    ap.add_argument("--plan", help="a uavjam.plan/1 file (default: Table I straight line)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    import mavsdk
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw_server import MissionRawServer

    mavsdk.log_subscribe(lambda *x: True)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    peer = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    peer.add_any_connection(f"udpin://127.0.0.1:{port}")
    server = MissionRawServer(peer.server_component())
    try:
        t = time.perf_counter()
        from uavjam_ros.planfile import read_plan

        plan = read_plan(a.plan) if a.plan else table1_plan()
        mission = build_mission(plan, MissionOptions(tolerance_m=a.tolerance_m))
        build_s = time.perf_counter() - t
        times = []
        with Link(f"udpout:127.0.0.1:{port}") as link:
            t = time.perf_counter()
            link.connect()
            connect_s = time.perf_counter() - t
            for _ in range(a.repeat):
                t = time.perf_counter()
                rep = transfer(link, mission.items)
                times.append(time.perf_counter() - t)
                if not rep.success:
                    print(f"bench_upload: failed: {rep.message}", file=sys.stderr)
                    return 1
        out = {"items": len(mission.items), "slots": mission.n_slots, "repeat": a.repeat,
               "build_s": build_s, "connect_s": connect_s,
               "upload_verify_median_s": statistics.median(times),
               "upload_verify_min_s": min(times), "upload_verify_max_s": max(times)}
        if a.json:
            print(json.dumps(out))
        else:
            print(f"{'plan ' + a.plan if a.plan else 'Table I straight-line'} mission: "
                  f"{out['items']} items from {out['slots']} slots "
                  f"(build {build_s * 1e3:.1f} ms, connect {connect_s:.3f} s)")
            print(f"upload + read-back + compare over {a.repeat} runs: median "
                  f"{out['upload_verify_median_s'] * 1e3:.1f} ms, "
                  f"min {out['upload_verify_min_s'] * 1e3:.1f} ms, "
                  f"max {out['upload_verify_max_s'] * 1e3:.1f} ms")
    finally:
        del server
        peer.destroy()
    return 0


if __name__ == "__main__":
    sys.exit(main())
