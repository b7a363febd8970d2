"""Time of `uavjam evaluate` and `uavjam export` against the number of slots (issue 9 item 7).

    .venv/bin/python bench/bench_scaling.py [--sizes 1e4,1e5,1e6] [--kind hover|straight]
                                            [--exact] [--timeout 600] [--compare-max 1e4]

Each size N is a valid plan of N slots of 0.5 s (Table I otherwise): `hover` (default) is the
long-endurance mission (fly to Eve candidate 0, hover, fly on), `straight` flies the q0-qf
line, so every slot is a different state. Both commands run as users run them, in a process
of their own (reading the plan file included), with a time limit. The ratio column is
t(N) / t(previous N): about N / N_prev for O(N).

Two ways in one run: up to --compare-max slots, the metrics are also computed slot by slot
(the former way) and the ratio of the two times and their largest difference are printed.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from uavjam_ros import baselines, metrics  # noqa: E402
from uavjam_ros.planfile import write_plan  # noqa: E402
from uavjam_ros.scenario import Scenario  # noqa: E402


def make_plan(n: int, kind: str):
    sc = Scenario().replace(flight_time_s=0.5 * n, slot_s=0.5)
    if kind == "hover":
        return baselines.hover(sc, np.array(sc.eve_candidates_m[0][:2]))
    return baselines.straight(sc)


def timed(cmd: list[str], timeout_s: float) -> tuple[float | None, str]:
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return None, f"> {timeout_s:g} s (stopped)"
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        return None, f"exit {r.returncode}: {(r.stderr.strip().splitlines() or [''])[-1][:80]}"
    return dt, f"{dt:.2f} s"


def per_slot_metrics(plan) -> dict:
    """The former way: every slot's N x M block, no grouping of equal states."""
    ev = metrics.SecrecyEvaluator(plan.scenario)
    s = ev.secrecy_per_point(plan.q_xy_m, plan.source_power_w, plan.jam_power_w)
    return {"expected_bps_hz": float(s.mean()), "worst_bps_hz": float(s.min())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1e4,1e5,1e6")
    ap.add_argument("--kind", choices=("hover", "straight"), default="hover")
    ap.add_argument("--exact", action="store_true", help="evaluate with exact ergodic rates too")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per command")
    ap.add_argument("--compare-max", type=float, default=1e4)
    args = ap.parse_args()
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="uavjam-bench-scaling.") as tmp:
        for n in sizes:
            plan = make_plan(n, args.kind)
            f = Path(tmp) / f"p{n}.plan.json"
            write_plan(f, plan)
            uq, *_ = metrics.distinct_states(plan.q_xy_m, plan.source_power_w, plan.jam_power_w)
            ev_cmd = [sys.executable, "-m", "uavjam_ros.cli", "evaluate", str(f), "--json"]
            if not args.exact:
                ev_cmd.append("--no-exact")
            t_ev, s_ev = timed(ev_cmd, args.timeout)
            t_ex, s_ex = timed([sys.executable, "-m", "uavjam_ros.cli", "export", str(f), "--out",
                                str(Path(tmp) / f"m{n}"), "--json"], args.timeout)
            rows.append((n, len(uq), t_ev, s_ev, t_ex, s_ex))
            print(f"N = {n:>8}: {len(uq):>8} distinct states, evaluate {s_ev}, export {s_ex}",
                  flush=True)
            if n <= args.compare_max:
                t0 = time.perf_counter()
                new = metrics.evaluate_plan(plan, exact=False).to_dict()
                t1 = time.perf_counter()
                old = per_slot_metrics(plan)
                t2 = time.perf_counter()
                diff = max(abs(new[k] - old[k]) for k in old)
                print(f"  in-process, two ways: slot by slot {t2 - t1:.2f} s, distinct states "
                      f"{t1 - t0:.2f} s (ratio {(t2 - t1) / max(t1 - t0, 1e-9):.1f}), largest "
                      f"difference {diff:.2e} bps/Hz", flush=True)
    print(f"\n{args.kind} plans, evaluate{' (exact too)' if args.exact else ' --no-exact'}:")
    print(f"{'N':>8}  {'distinct':>8}  {'evaluate':>22}  {'ratio':>6}  "
          f"{'export':>22}  {'ratio':>6}")
    prev = None
    for r in rows:
        def ratio(i):
            return (f"{r[i] / prev[i]:6.1f}" if prev and r[i] and prev[i] else f"{'-':>6}")
        print(f"{r[0]:>8}  {r[1]:>8}  {r[3]:>22}  {ratio(2)}  {r[5]:>22}  {ratio(4)}")
        prev = r
    json.dump([{"n_slots": r[0], "distinct_states": r[1], "evaluate_s": r[2], "export_s": r[4]}
               for r in rows], sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
