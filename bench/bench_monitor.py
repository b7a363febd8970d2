"""Monitor update rate: 10,000-point evaluation grid, a Table I flight of N = 600 slots.

    .venv/bin/python bench/bench_monitor.py [--points 10000] [--naive-updates 5] [--json]

Runs on one core (CPU affinity, single-threaded BLAS). Times ``MonitorCore.on_state`` (what
the monitor node does for every /uav/state: the slot's figures over the grid and the flight
averages) over whole flights, and the same figures computed by a straightforward per-point
Python loop for a few updates; checks that both agree and prints both rates and their ratio.
The goal is >= 200 updates per second.
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from uavjam_ros import baselines  # noqa: E402
from uavjam_ros.nodes import convert  # noqa: E402
from uavjam_ros.nodes.convert import StateSample  # noqa: E402
from uavjam_ros.nodes.monitor_core import MonitorCore  # noqa: E402
from uavjam_ros.region import RegionGeometry  # noqa: E402
from uavjam_ros.scenario import Scenario  # noqa: E402

GOAL_UPDATES_PER_S = 200.0
EULER_GAMMA = 0.5772156649015329


def grid_points(sc: Scenario, n: int) -> np.ndarray:
    """Exactly n points of Eve's region, evenly taken from a regular grid that has >= n."""
    geo = RegionGeometry.of(sc)
    spacing = 10.0
    while True:
        pts = geo._lattice(spacing, None)
        if len(pts) >= n:
            break
        spacing /= 1.05
    idx = np.linspace(0, len(pts) - 1, n).round().astype(int)
    return pts[np.unique(idx)][:n]


def naive_update(sc: Scenario, pts: list[tuple[float, float]], cand: list[tuple[float, float]],
                 acc: dict, q: tuple[float, float], pa: float, pu: float) -> dict:
    """One monitor update, point by point, straight from MODEL.md section 3."""
    g0 = 10.0 ** (sc.beta0_db / 10.0)
    psi, h2 = sc.path_loss_exponent, sc.altitude_m ** 2
    ax, ay = sc.alice_m[0], sc.alice_m[1]
    bx, by = sc.bob_m[0], sc.bob_m[1]
    d_ab = math.hypot(bx - ax, by - ay)
    d_b = (q[0] - bx) ** 2 + (q[1] - by) ** 2 + h2
    sinr_b = math.exp(-EULER_GAMMA) * pa * g0 * d_ab ** (-psi) / (pu * g0 / d_b + 1.0)
    rb = math.log2(1.0 + sinr_b)

    def eve_rate(wx: float, wy: float) -> float:
        d_aw = math.hypot(wx - ax, wy - ay)
        d_w = (q[0] - wx) ** 2 + (q[1] - wy) ** 2 + h2
        return math.log2(1.0 + pa * g0 * d_aw ** (-psi) / (pu * g0 / d_w + 1.0))

    worst_re, sum_re, worst_s, sum_s, positive = -math.inf, 0.0, math.inf, 0.0, 0
    sums = acc.setdefault("point_sums", [0.0] * len(pts))
    for i, (wx, wy) in enumerate(pts):
        re = eve_rate(wx, wy)
        s = max(0.0, rb - re)
        sums[i] += s
        worst_re, sum_re = max(worst_re, re), sum_re + re
        worst_s, sum_s = min(worst_s, s), sum_s + s
        positive += s > 0
    acc["n"] = acc.get("n", 0) + 1
    n = acc["n"]
    cand_s = [max(0.0, rb - eve_rate(wx, wy)) for wx, wy in cand]
    return {"bob": rb, "eve_worst": worst_re, "eve_mean": sum_re / len(pts),
            "secrecy_worst": worst_s, "secrecy_mean": sum_s / len(pts),
            "positive_share": positive / len(pts), "cand": cand_s,
            "avg_secrecy_mean": sum(sums) / len(sums) / n, "avg_secrecy_worst": min(sums) / n}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=10_000)
    ap.add_argument("--flights", type=int, default=3, help="flights of N slots to time (best of)")
    ap.add_argument("--naive-updates", type=int, default=5)
    ap.add_argument("--objective", default="hover", choices=("hover", "straight"))
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    cpu = None
    if hasattr(os, "sched_setaffinity"):
        cpu = sorted(os.sched_getaffinity(0))[-1]
        os.sched_setaffinity(0, {cpu})

    sc = Scenario()  # Table I: N = 600 slots of 0.5 s
    plan = (baselines.hover(sc, np.array(sc.eve_candidates_m[3][:2])) if args.objective == "hover"
            else baselines.straight(sc))
    plan.extra[convert.PLAN_ID_KEY] = "bench"
    pts = grid_points(sc, args.points)
    states = [StateSample(n, (n + 1) * sc.slot_s, plan.q_xyz_m[n], float(plan.source_power_w[n]),
                          float(plan.jam_power_w[n]), "bench") for n in range(plan.n_slots)]

    best = math.inf
    for _ in range(args.flights):
        mon = MonitorCore(points_xy_m=pts)
        mon.on_plan(convert.FlightPlan.of(plan))
        t0 = time.perf_counter()
        for s in states:
            mon.on_state(s)
        best = min(best, time.perf_counter() - t0)
    fast_rate = len(states) / best
    final = mon.last_record

    # the per-point loop, on the first slots of the same flight; it must agree
    mon = MonitorCore(points_xy_m=pts)
    mon.on_plan(convert.FlightPlan.of(plan))
    pts_l = [tuple(map(float, p)) for p in pts]
    cand_l = [tuple(map(float, c[:2])) for c in sc.eve_candidates_m]
    acc: dict = {}
    k = max(1, args.naive_updates)
    t0 = time.perf_counter()
    naive = [naive_update(sc, pts_l, cand_l, acc, tuple(s.xyz_m[:2]), s.source_power_w,
                          s.jam_power_w) for s in states[:k]]
    naive_rate = k / (time.perf_counter() - t0)
    worst_diff = 0.0
    for s, ref in zip(states[:k], naive):
        rec = mon.on_state(s)[-1]
        now, avg = rec.now, rec.avg
        pairs = [(now.bob_rate_bps_hz, ref["bob"]), (now.eve_rate_worst_bps_hz, ref["eve_worst"]),
                 (now.eve_rate_mean_bps_hz, ref["eve_mean"]),
                 (now.secrecy_worst_bps_hz, ref["secrecy_worst"]),
                 (now.secrecy_mean_bps_hz, ref["secrecy_mean"]),
                 (now.positive_share, ref["positive_share"]),
                 (avg.secrecy_mean_bps_hz, ref["avg_secrecy_mean"]),
                 (avg.secrecy_worst_bps_hz, ref["avg_secrecy_worst"])]
        pairs += list(zip(now.secrecy_at_candidates_bps_hz, ref["cand"]))
        worst_diff = max(worst_diff, max(abs(a - b) for a, b in pairs))
    agree = worst_diff <= 1e-9
    out = {"points": int(len(pts)), "slots": plan.n_slots, "cpu": cpu,
           "monitor_updates_per_s": fast_rate, "naive_updates_per_s": naive_rate,
           "ratio": fast_rate / naive_rate, "goal_updates_per_s": GOAL_UPDATES_PER_S,
           "goal_met": fast_rate >= GOAL_UPDATES_PER_S, "max_abs_diff": worst_diff,
           "agree": agree, "final_avg_secrecy_mean_bps_hz": final.avg.secrecy_mean_bps_hz}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"monitor update, {out['points']} grid points, Table I flight N = {plan.n_slots}, "
              f"one core (cpu {cpu})")
        print(f"  MonitorCore.on_state (vectorized):  {fast_rate:10.1f} updates/s  "
              f"({1000 / fast_rate:.3f} ms each, best of {args.flights} flights)")
        print(f"  per-point Python loop:              {naive_rate:10.1f} updates/s  "
              f"({1000 / naive_rate:.1f} ms each, {k} updates)")
        print(f"  ratio: {out['ratio']:.1f}x; goal >= {GOAL_UPDATES_PER_S:g} updates/s: "
              f"{'met' if out['goal_met'] else 'NOT met'}; both agree to {worst_diff:.1e}")
    return 0 if agree else 1


if __name__ == "__main__":
    raise SystemExit(main())
