"""Quality of the optimum: Algorithm 1 from several feasible starts, for each Table I Eve
candidate (objective `known`) and for `expected`. Prints the spread of the optima; run as
`.venv/bin/python bench/quality.py [--json out.json]` (several minutes on two cores)."""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from uavjam_ros import baselines, solver
from uavjam_ros.solver.starts import best_hover_start
from uavjam_ros.metrics import SecrecyEvaluator
from uavjam_ros.scenario import Scenario


def starts_for(sc: Scenario, objective: str, eve: tuple[float, float] | None) -> list[str]:
    """The paper's start, hovers at average jamming, the same with sparing jamming, and the
    solver's own best-hover start."""
    pts = [(0.0, 0.0), (150.0, 150.0), (150.0, -150.0), (-60.0, 0.0)]
    if eve is not None:
        pts.insert(0, eve)
    low = f"/jam={0.005 * sc.uav_power_avg_w:g}"
    out = ["straight", "straight" + low]
    out += [f"hover:{x:g},{y:g}" for x, y in pts] + [f"hover:{x:g},{y:g}{low}" for x, y in pts]
    out.append(best_hover_start(solver.ProblemData(sc, objective, eve))[0])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--slot-s", type=float, default=0.5)
    args = ap.parse_args()
    sc = Scenario(slot_s=args.slot_s)
    rows = []
    cases = [("known", tuple(e[:2])) for e in sc.eve_candidates_m] + [("expected", None)]
    for objective, eve in cases:
        ev = SecrecyEvaluator(sc, candidates_xy_m=None if eve is None else np.array([eve]))
        base = {}
        for name, plan in (("straight", baselines.straight(sc)),
                           ("hover", baselines.hover(sc, np.array(eve)) if eve else None)):
            if plan is None:
                continue
            if eve is None:
                base[name] = float(ev.secrecy_per_point(plan.q_xy_m, plan.source_power_w,
                                                        plan.jam_power_w).mean())
            else:
                base[name] = float(ev.secrecy_per_point(plan.q_xy_m, plan.source_power_w,
                                                        plan.jam_power_w, ev.candidates_xy_m,
                                                        ev.c_ac)[0])
        vals = {}
        for init in starts_for(sc, objective, eve):
            t0 = time.perf_counter()
            r = solver.solve(sc, objective, eve_xy_m=eve, init=init)
            vals[init] = {"objective_bps_hz": r.fun, "iterations": r.nit,
                          "seconds": time.perf_counter() - t0}
            print(f"{objective:8s} eve={eve} init={init:18s} objective={r.fun:.6f} it={r.nit:3d} "
                  f"{vals[init]['seconds']:6.1f} s", flush=True)
        f = np.array([v["objective_bps_hz"] for v in vals.values()])
        row = {"objective": objective, "eve_m": eve, "starts": vals, "baselines": base,
               "best": float(f.max()), "worst_start": float(f.min()),
               "spread_ratio": float(f.max() / f.min()) if f.min() > 0 else None,
               "default_choice": solver.default_inits(solver.ProblemData(sc, objective, eve))}
        rows.append(row)
        print(f"  -> best {f.max():.6f}, lowest start {f.min():.6f}, baselines {base}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
