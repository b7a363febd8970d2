"""A fleet's solver iteration against one UAV's (issue 18 item 7), in one run.

    .venv/bin/python bench/bench_fleet.py [--repeat R] [--json FILE]

Table I (N = 600 slots, 300 optimization points), objective `expected`. K = 1 is the
single-UAV code; K = 2 and 3 fly parallel lines 80 m apart (y = 100, 180, 20 m; the first
is Table I's line). From the straight start at 0.5 % of the average jamming, after one
iteration (a typical iterate), one full iteration (P_a, P_u, Q) is timed R times for each
K, alternately; prints the median times, the ratio K = 2 / K = 1 (the issue asks <= 2.5),
K = 3 / K = 1, and the tracemalloc peak of one iteration for K = 1, 2, 3 with its ratio to
K = 1 (linear in K: about K). The machine may be shared: only ratios are judged.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from uavjam_ros.scenario import Scenario  # noqa: E402
from uavjam_ros.solver import ascent  # noqa: E402
from uavjam_ros.solver.fleet import FleetData, fleet_starts  # noqa: E402
from uavjam_ros.solver.problem import Phase, ProblemData  # noqa: E402
from uavjam_ros.solver.starts import initial_point  # noqa: E402


def setup(k: int):
    """The problem data and a typical iterate (one iteration after the straight start)."""
    sc = Scenario()
    if k == 1:
        d = ProblemData(sc, "expected", None)
        x = initial_point(d, f"straight/jam={0.005 * sc.uav_power_avg_w:.6g}")
    else:
        ys = (100.0, 180.0, 20.0)[:k]
        uavs = [{"uav_start_m": [-100.0, y], "uav_end_m": [500.0, y]} for y in ys]
        sc = sc.replace(uavs=uavs)
        d = FleetData(sc, "expected", None)
        x = dict(fleet_starts(d, []))["straight/jam=0.5%"]
    f = d.objective_value(*x)
    x, f, _ = ascent.iteration(d, x, f, Phase.TRUE)
    return d, x, f


def one_iteration(d, x, f) -> float:
    t0 = time.perf_counter()
    ascent.iteration(d, x, f, Phase.TRUE)
    return time.perf_counter() - t0


def peak_bytes(d, x, f) -> int:
    tracemalloc.start()
    ascent.iteration(d, x, f, Phase.TRUE)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args(argv)
    cases = {k: setup(k) for k in (1, 2, 3)}
    times: dict[int, list[float]] = {k: [] for k in cases}
    for _ in range(args.repeat):
        for k, (d, x, f) in cases.items():  # alternately, so load changes hit all alike
            d._memo = []  # every repeat computes its rates afresh
            times[k].append(one_iteration(d, x, f))
    med = {k: statistics.median(v) for k, v in times.items()}
    peaks = {}
    for k, (d, x, f) in cases.items():
        d._memo = []
        peaks[k] = peak_bytes(d, x, f)
    out = {"n_slots": cases[1][0].n, "points": cases[1][0].n_sample, "repeat": args.repeat,
           "iteration_s": med, "time_ratio_k2_k1": med[2] / med[1],
           "time_ratio_k3_k1": med[3] / med[1], "peak_bytes": peaks,
           "peak_ratio": {k: peaks[k] / peaks[1] for k in peaks}}
    for k in cases:
        print(f"K = {k}: iteration {med[k]:.3f} s (median of {args.repeat}), "
              f"ratio to K = 1 {med[k] / med[1]:.2f}; peak {peaks[k] / 1e6:.1f} MB, "
              f"ratio {peaks[k] / peaks[1]:.2f}")
    verdict = "meets" if out["time_ratio_k2_k1"] <= 2.5 else "misses"
    print(f"K = 2 / K = 1 = {out['time_ratio_k2_k1']:.2f} ({verdict} the issue's 2.5)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
