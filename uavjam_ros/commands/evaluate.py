"""`uavjam evaluate PLAN.json`: the metrics of any uavjam.plan/1 or /2 (fleet) file, as a table
or JSON; a fleet's jamming adds up at every receiver (MODEL.md section 8).

`uavjam evaluate --bag DIR`: the flown secrecy of a recorded flight (any rosbag2 with the
plan topic and /uav/state or /uav/pose), computed as the monitor does (uavjam_ros/bag.py).
"""
from __future__ import annotations

import argparse
import json
import sys

from ..errors import UsageError
from ..metrics import Metrics, evaluate_plan
from ..planfile import Plan, check_plan, read_plan
from .plan import warn_about_scenario, with_levels


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("plan", nargs="?", help="a uavjam.plan/1 or /2 file (ours or anyone's)")
    p.add_argument("--bag", metavar="DIR",
                   help="instead of a plan file: a recorded flight (rosbag2 folder, .mcap or "
                        ".db3)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--no-exact", action="store_true", help="skip the exact ergodic rates (faster)")
    p.add_argument("--alpha", type=float, help="CVaR level in (0, 1]: the worst share of E the "
                   "cvar figure averages (default: the plan's scenario key alpha)")
    p.add_argument("--s-min", type=float, help="secrecy in bps/Hz (> 0) a point needs to count as "
                   "covered (default: the plan's scenario key s_min)")
    p.add_argument("--bound", action="store_true", help="also certify an upper bound on the "
                   "plan's objective over all feasible plans (see uavjam_ros/bound.py)")
    p.set_defaults(func=run)


def format_table(plan: Plan, m: Metrics) -> str:
    rep = check_plan(plan)
    ev = m.evaluation_set
    bps = "bps/Hz"
    rows = [
        ("objective (as optimized)", plan.objective),
        ("slots", f"{plan.n_slots} x {plan.slot_s:g} s = {plan.n_slots * plan.slot_s:g} s"),
        ("constraints", str(rep)),
        *([("vehicles", f"{plan.k} ({', '.join(plan.scenario.vehicle_ids)}); closest "
                        f"{rep.min_separation_m:.3f} m apart (separation_m "
                        f"{plan.scenario.separation_m:g} m)")] if plan.k > 1 else []),
        ("", ""),
        (f"secrecy over Eve's region ({ev.points} grid points, {ev.spacing_m:g} m)", ""),
        ("  prior over Eve's position", ev.prior),
        ("  expected (mean over region)", f"{m.expected_bps_hz:.6f} {bps}"),
        ("  worst (min over region)", f"{m.worst_bps_hz:.6f} {bps}"),
        (f"  CVaR (mean over the worst {100 * m.alpha:g} %)", f"{m.cvar_bps_hz:.6f} {bps}"),
        (f"  coverage (share with secrecy >= {m.s_min:g})", f"{100 * m.coverage:.1f} %"),
        ("  share of region with secrecy > 0", f"{100 * m.positive_share:.1f} %"),
        ("  share no plan can make secure", f"{100 * m.unprotectable_share:.1f} %"),
        ("  Bob's mean rate", f"{m.bob_rate_mean_bps_hz:.6f} {bps}"),
    ]
    if m.objective_bps_hz is not None:
        rows.insert(1, ("objective value (optimizer's point set)",
                        f"{m.objective_bps_hz:.6f} {bps}"))
    for c in m.at_candidates:
        e = c.eve_m
        rows.append((f"  Eve at ({e[0]:g}, {e[1]:g})", f"{c.secrecy_bps_hz:.6f} {bps}"))
    rows.append(("paper model (section 5), mean R_paper", f"{m.paper_model_bps_hz:.6f} {bps}"))
    if m.exact_ergodic is not None:
        x = m.exact_ergodic
        rows += [("", ""), ("exact ergodic rates (not bounds)", ""),
                 ("  expected", f"{x.expected_bps_hz:.6f} {bps}"),
                 ("  worst", f"{x.worst_bps_hz:.6f} {bps}"),
                 ("  Bob's mean rate", f"{x.bob_rate_mean_bps_hz:.6f} {bps}")]
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"{a:<{w}}  {b}" if a else "" for a, b in rows)


def format_bag_table(r: dict) -> str:
    rows = [("recorded flight", r["bag"]),
            ("plan", f"{r['plan_id']} ({r['objective']}; {r['plans']} plan message(s))"),
            ("slots flown", f"{r['slots_flown']} (from {r['source']} messages"
                            + (f", {r['filled_from_plan']} filled from the plan"
                               if r["filled_from_plan"] else "")
                            + (")" if r["finished"] else "; the flight did not finish)")),
            ("", ""), ("average secrecy over Eve's region, flown", ""),
            ("  expected (mean over region)", f"{r['expected_bps_hz']:.6f} bps/Hz"),
            ("  worst (min over region)", f"{r['worst_bps_hz']:.6f} bps/Hz"),
            (f"  CVaR (mean over the worst {100 * r['alpha']:g} %)", f"{r['cvar_bps_hz']:.6f} "
             "bps/Hz"),
            (f"  coverage (share with secrecy >= {r['s_min']:g})", f"{100 * r['coverage']:.1f} %"),
            ("  prior over Eve's position", r["prior"]),
            ("  Bob's mean rate", f"{r['bob_rate_mean_bps_hz']:.6f} bps/Hz")]
    for c in r["at_candidates"]:
        rows.append((f"  Eve at ({c['eve_m'][0]:g}, {c['eve_m'][1]:g})",
                     f"{c['secrecy_bps_hz']:.6f} bps/Hz"))
    rows += [("", ""), ("the plan message says", f"expected {r['plan_expected_bps_hz']:.6f}, "
                                                  f"worst {r['plan_worst_bps_hz']:.6f} bps/Hz")]
    w = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{w}}  {b}" if a else "" for a, b in rows)


def run(args: argparse.Namespace) -> int:
    if (args.plan is None) == (args.bag is None):
        raise UsageError("evaluate: give a plan file or --bag DIR (one of them)")
    if args.bag is not None and (args.alpha is not None or args.s_min is not None):
        raise UsageError("--alpha, --s-min: only with a plan file (a flight is evaluated at its "
                         "plan's)")
    if args.bag is not None:
        from ..bag import evaluate_bag  # a recorded flight only (bag and flown: ~20 ms)

        r = evaluate_bag(args.bag)
        if args.json:
            json.dump(r, sys.stdout, indent=1)
            sys.stdout.write("\n")
        else:
            sys.stdout.write(format_bag_table(r) + "\n")
        return 0
    plan = read_plan(args.plan)
    plan.scenario = with_levels(plan.scenario, args.alpha, args.s_min)
    m = evaluate_plan(plan, exact=not args.no_exact)
    if args.bound:
        from ..bound import attach, sentence

        entry = attach(plan, m)
        line = sentence(entry)
        if args.json:
            sys.stderr.write(line + "\n")
    warn_about_scenario("evaluate", plan.scenario)
    if args.json:
        json.dump(dict(m.to_dict(), **({"bound": entry} if args.bound else {})), sys.stdout,
                  indent=1)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(format_table(plan, m) + "\n" + (line + "\n" if args.bound else ""))
    return 0
