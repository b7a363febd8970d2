"""`uavjam export PLAN.json --format waypoints|plan|all --home LAT,LON,ALT --out DIR`:
mission files for Mission Planner / QGroundControl, plus the exact power schedule.

A fleet plan (`uavjam.plan/2`) gives one mission per vehicle, its files named by the vehicle's
id (`uav0.plan`, ...; `STEM.uav0.plan` with --stem), and `fleet.json` (`STEM.fleet.json`) that
lists each vehicle's system id (1, 2, ... in the plan's order: SYSID_THISMAV of its autopilot)
and files."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..errors import ExportError, UsageError
from ..mavlink import files
from ..mavlink.cliargs import (add_mission_args, describe, load_fleet_missions, secrecy_lines,
                               stem_of)
from ..mavlink.mission import Mission
from ..mavlink.report import secrecy_figures
from ..planfile import Plan
from ..outpath import claimed


#: Scoring costs slots x grid points; beyond this many slots it waits for --score (export
#: itself is O(N log N): bench/bench_scaling_export.py).
AUTO_SCORE_SLOTS = 20_000


def register(parser: argparse.ArgumentParser) -> None:
    add_mission_args(parser)
    parser.add_argument("--format", default="all", choices=("waypoints", "plan", "all"),
                        help="QGC WPL 110 .waypoints, QGroundControl .plan, or both (default); "
                             "the .power.json sidecar is always written")
    parser.add_argument("--out", default=".", metavar="DIR",
                        help="folder for the files (default .)")
    parser.add_argument("--stem", help="file name without extension (default: the plan's)")
    score = parser.add_mutually_exclusive_group()
    score.add_argument("--score", dest="score", action="store_true", default=None,
                       help="score the mission as flown next to the plan (default: when the plan "
                            f"has at most {AUTO_SCORE_SLOTS:,} slots)")
    score.add_argument("--no-score", dest="score", action="store_false",
                       help="skip scoring the mission as flown")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    formats = files.FORMATS if args.format == "all" else (args.format,)
    plan, missions = load_fleet_missions(args)
    if plan.k > 1:
        return run_fleet(args, plan, missions, formats)
    plan, mission = missions[0]
    stem = args.stem or stem_of(args.plan)
    if "/" in stem or stem.startswith("."):
        raise UsageError(f"stem: must be a plain file name, got {stem!r}")
    try:
        with claimed(args.out, "--out"):
            paths = files.export(plan, mission, args.out, formats, stem)
    except ExportError as e:
        raise UsageError(str(e)) from None
    want = args.score if args.score is not None else plan.n_slots <= AUTO_SCORE_SLOTS
    score = mission_score(plan, mission) if want else None
    if args.score is None and not want:
        sys.stderr.write(f"uavjam export: {plan.n_slots} slots: not scored as flown (--score to "
                         "do it)\n")
    if args.json:
        print(json.dumps({"files": [str(p) for p in paths], **mission.report(),
                          **({"secrecy": score} if score else {})}))
    else:
        for p in paths:
            print(f"wrote {p}")
        print(describe(mission))
        if score:
            print("\n".join(secrecy_lines(score["plan"], score["as_flown"], "plan",
                                          "mission as flown")))
    return 0


def run_fleet(args: argparse.Namespace, plan: Plan, missions: list, formats) -> int:
    """One mission per vehicle and the fleet's index, all written or none. Not scored as
    flown: a vehicle's mission alone misses the others' jamming (`uavjam fly` scores the
    fleet together)."""
    if args.stem is not None and ("/" in args.stem or args.stem.startswith(".")):
        raise UsageError(f"stem: must be a plain file name, got {args.stem!r}")
    prefix = f"{args.stem}." if args.stem else ""
    rendered: dict[str, str] = {}
    index = []
    for sysid, (vid, (alone, mission)) in enumerate(zip(plan.scenario.vehicle_ids, missions), 1):
        out = files.render(alone, mission, formats, prefix + vid)
        rendered.update(out)
        index.append({"id": vid, "system_id": sysid, "files": sorted(out), **mission.report()})
    rendered[f"{prefix}fleet.json"] = json.dumps({"vehicles": index}, indent=1) + "\n"
    try:
        with claimed(args.out, "--out"):
            paths = files.write_all(args.out, rendered)
    except ExportError as e:
        raise UsageError(str(e)) from None
    if args.json:
        print(json.dumps({"files": [str(p) for p in paths], "vehicles": index}))
    else:
        for p in paths:
            print(f"wrote {p}")
        for (vid, (_, mission)), entry in zip(zip(plan.scenario.vehicle_ids, missions), index):
            print(f"{vid} (system {entry['system_id']}): {describe(mission)}")
    return 0


def mission_score(plan: Plan, mission: Mission) -> dict[str, Any]:
    """The plan's secrecy and the mission's as flown (merged path, quantized powers), both by
    metrics.evaluate_plan on the evaluation grid."""
    return {"plan": secrecy_figures(plan), "as_flown": secrecy_figures(mission.as_flown(plan))}
