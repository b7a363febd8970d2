"""What a 2nd and 3rd UAV add (issue 18), on config/scenarios/sitl_short.yaml.

    .venv/bin/python bench/fleet_quality.py [--json FILE]
    .venv/bin/python bench/fleet_quality.py --objectives cvar worst --k 1 2 [--json FILE]

K = 1, 2, 3 vehicles on parallel lines 60 m apart (y = 100, 160, 40 m; K = 1 is the file's
own line), each at the file's power ("K x the power") or at 1/K of it ("same total"), for
`expected` and `known` at each Eve candidate inside Eve's region (default), or the given
objectives (`known` at each candidate, the others once). Prints the solver's value, the
evaluation grid's expected secrecy, worst case, CVaR, coverage and share with S > 0, each
vehicle's energy of jamming (J) and its mean distance to Bob, the minimum separation flown,
the iterations and the solve time. The vehicles are made as the sweep group `fleet` makes
them (scenario.fleet_from_base); that group, on Table I, is the results' record
(docs/RESULTS.md): this is a measurement for docs/SOLVER.md, "A fleet".
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from uavjam_ros.metrics import evaluate_plan  # noqa: E402
from uavjam_ros.planfile import check_plan  # noqa: E402
from uavjam_ros.resources import default_file  # noqa: E402
from uavjam_ros.scenario import (FLEET_POWER_K_TIMES, FLEET_POWER_SAME_TOTAL,  # noqa: E402
                                 fleet_from_base, load_scenario)
from uavjam_ros.solver import solve  # noqa: E402

SPACING_M = 60.0  # the lines y = 100, 160, 40 m
CANDIDATES = ((150.0, 250.0), (350.0, 0.0), (300.0, 70.0))  # (300, 20) is in Bob's guard disc


def scenario(k: int, total: bool, overrides=None):
    base = load_scenario(default_file("scenarios", "sitl_short.yaml"), overrides or {})
    return fleet_from_base(base, k, FLEET_POWER_SAME_TOTAL if total else FLEET_POWER_K_TIMES,
                           SPACING_M)


def row(k, total, objective, eve, overrides=None):
    sc = scenario(k, total, overrides)
    res = solve(sc, objective, eve_xy_m=eve)
    p = res.plan
    m = evaluate_plan(p, exact=False)
    bob = np.array(sc.bob_m[:2])
    return {"k": k, "power": "same total" if total else "K x", "objective": objective,
            "overrides": overrides or {},
            "eve": None if eve is None else list(eve), "solver_bps_hz": res.fun,
            "expected_bps_hz": m.expected_bps_hz, "worst_bps_hz": m.worst_bps_hz,
            "cvar_bps_hz": m.cvar_bps_hz, "coverage": m.coverage,
            "positive_share": m.positive_share, "iterations": res.nit, "solve_s": res.solve_s,
            "at_eve_bps_hz": None if eve is None else next(
                c.secrecy_bps_hz for c in m.at_candidates if tuple(c.eve_m[:2]) == eve),
            "jam_energy_j": [float(v.jam_power_w.sum() * sc.slot_s) for v in p.vehicles],
            "mean_dist_bob_m": [float(np.linalg.norm(v.q_xy_m - bob, axis=1).mean())
                                for v in p.vehicles],
            "min_separation_m": check_plan(p).min_separation_m, "success": res.success}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--objectives", nargs="+", default=["expected", "known"])
    ap.add_argument("--k", nargs="+", type=int, default=[1, 2, 3], choices=[1, 2, 3])
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=JSON",
                    help="scenario overrides, e.g. alpha=0.8 guard_alice_m=400")
    args = ap.parse_args(argv)
    try:
        overrides = {k: json.loads(v) for k, v in (a.split("=", 1) for a in args.set)}
    except ValueError:
        ap.error(f"--set: expected KEY=JSON values, got {args.set}")
    rows = []
    for objective in args.objectives:
        for eve in (list(CANDIDATES) if objective == "known" else [None]):
            for k in args.k:
                for total in ((False,) if k == 1 else (False, True)):
                    r = row(k, total, objective, eve, overrides)
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
