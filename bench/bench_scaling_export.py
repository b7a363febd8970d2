"""Time of `uavjam export`'s work (mission building + files) at 1e4, 1e5 and 1e6 slots.

    python bench/bench_scaling_export.py [--sizes 10000,100000,1000000] [--files]

A straight Table I flight with a jamming schedule that steps a few times, stretched to N
slots by shrinking slot_s (the flight stays 300 s). `time_export(n)` is what another
scaling benchmark can call. The last column is time per slot relative to the smallest size:
about 1 for O(N), growing for worse.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from uavjam_ros.baselines import straight  # noqa: E402
from uavjam_ros.mavlink import files  # noqa: E402
from uavjam_ros.mavlink.mission import build_mission  # noqa: E402
from uavjam_ros.scenario import Scenario  # noqa: E402


def scaling_plan(n_slots: int):
    sc = Scenario().replace(slot_s=300.0 / n_slots)
    p = straight(sc)
    k = np.arange(n_slots)
    p.jam_power_w = np.where(k < n_slots // 8, sc.uav_power_peak_w,
                             np.where(k < n_slots // 2, 0.0, 0.5 * sc.uav_power_avg_w))
    return p


def time_export(n_slots: int, write_files: bool = False) -> dict[str, float]:
    """Seconds to build the mission (and optionally write the export files) for N slots."""
    plan = scaling_plan(n_slots)
    t0 = time.perf_counter()
    m = build_mission(plan)
    t1 = time.perf_counter()
    out = {"n_slots": n_slots, "build_s": t1 - t0, "items": len(m.items)}
    if write_files:
        with tempfile.TemporaryDirectory() as d:
            files.export(plan, m, d, files.FORMATS, "bench")
        out["files_s"] = time.perf_counter() - t1
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10000,100000,1000000")
    ap.add_argument("--files", action="store_true", help="also write the export files")
    a = ap.parse_args()
    sizes = [int(float(s)) for s in a.sizes.split(",")]
    base = None
    print(f"{'slots':>9} {'items':>6} {'build s':>9} {'files s':>9} {'per-slot vs first':>18}")
    for n in sizes:
        r = time_export(n, a.files)
        total = r["build_s"] + r.get("files_s", 0.0)
        per = total / n
        base = base or per
        print(f"{n:>9} {r['items']:>6} {r['build_s']:>9.3f} "
              f"{r.get('files_s', float('nan')):>9.3f} "
              f"{per / base:>18.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
