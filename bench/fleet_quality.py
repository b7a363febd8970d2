"""What a 2nd and 3rd UAV add (issue 18), on config/scenarios/sitl_short.yaml.

    .venv/bin/python bench/fleet_quality.py [--json FILE]

K = 1, 2, 3 vehicles on parallel lines 60 m apart (y = 100, 160, 40 m; K = 1 is the file's
own line), each at the file's power ("K x the power") or at 1/K of it ("same total"), for
`expected` and `known` at each Eve candidate inside Eve's region. Prints the solver's value,
the evaluation grid's expected secrecy, each vehicle's energy of jamming (J) and its mean
distance to Bob, and the minimum separation flown. The vehicles are made as the sweep group
`fleet` makes them (scenario.fleet_from_base); that group runs the same comparison on Table
I (docs/RESULTS.md): this is the measurement on the short scenario for docs/SOLVER.md.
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


def scenario(k: int, total: bool):
    base = load_scenario(default_file("scenarios", "sitl_short.yaml"))
    return fleet_from_base(base, k, FLEET_POWER_SAME_TOTAL if total else FLEET_POWER_K_TIMES,
                           SPACING_M)


def row(k, total, objective, eve):
    sc = scenario(k, total)
    res = solve(sc, objective, eve_xy_m=eve)
    p = res.plan
    m = evaluate_plan(p, exact=False)
    bob = np.array(sc.bob_m[:2])
    return {"k": k, "power": "same total" if total else "K x", "objective": objective,
            "eve": None if eve is None else list(eve), "solver_bps_hz": res.fun,
            "expected_bps_hz": m.expected_bps_hz,
            "at_eve_bps_hz": None if eve is None else next(
                c.secrecy_bps_hz for c in m.at_candidates if tuple(c.eve_m[:2]) == eve),
            "jam_energy_j": [float(v.jam_power_w.sum() * sc.slot_s) for v in p.vehicles],
            "mean_dist_bob_m": [float(np.linalg.norm(v.q_xy_m - bob, axis=1).mean())
                                for v in p.vehicles],
            "min_separation_m": check_plan(p).min_separation_m, "success": res.success}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    rows = []
    for objective, eves in (("expected", [None]), ("known", list(CANDIDATES))):
        for eve in eves:
            for k in (1, 2, 3):
                for total in ((False,) if k == 1 else (False, True)):
                    r = row(k, total, objective, eve)
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
