"""`uavjam fly PLAN --connect URL --mode offboard|mission --out DIR`: fly a plan on an
ArduPilot autopilot (no ROS) and write flight.csv, flight.json and flight.png.
A fleet plan (`uavjam.plan/2`) takes `--connect ID=URL` once per vehicle and flies them all
at once (mavlink.fleet): DIR/<id>/flight.csv per vehicle, DIR/flight.json and flight.png for
the fleet.

Exit status: 0 the flight finished; 1 it failed (no autopilot, arming refused, link lost),
with everything flown so far kept, or the vehicle aborted the flight itself (a failsafe
changed its mode); 2 bad input, including a plan the mission cannot express, an --out
folder that cannot take the logs, or a home too far from the vehicle; 130 Ctrl-C, 143
SIGTERM, 129 SIGHUP (after commanding the end action)."""
from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterator

from ..errors import FlightOptionsError, LinkError, Terminated, UsageError
from ..mavlink.cliargs import (add_mission_args, load_mission, mission_for, secrecy_lines,
                               settings_from_args)
from ..mavlink.fleet import FleetResult, Vehicle, fly_fleet, parse_connects, read_fleet
from ..mavlink.flight import FlightOptions, FlightResult, fly, remove_created
from ..mavlink.sitl import SimWind
from ..mavlink.transport import parse_url
from ..outpath import check_output_dir, claimed
from ..planfile import Plan, check_plan


def register(parser: argparse.ArgumentParser) -> None:
    add_mission_args(parser)
    parser.add_argument("--connect", required=True, metavar="URL", action="append",
                        help="the autopilot: tcp:HOST:PORT (SITL: tcp:127.0.0.1:5760), udpin:, "
                             "udpout:; a fleet plan: ID=URL once per vehicle (uav0=tcp:...)")
    parser.add_argument("--mode", choices=("offboard", "mission"), default="offboard",
                        help="offboard: GUIDED setpoints slot by slot (default); mission: "
                             "upload, AUTO")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="folder for flight.csv/json/png")
    parser.add_argument("--connect-timeout-s", type=float, default=5.0,
                        help="wait this long for the autopilot's heartbeat (default 5 s)")
    parser.add_argument("--ready-timeout-s", type=float, default=120.0,
                        help="wait this long for the autopilot to accept arming (default 120 s)")
    parser.add_argument("--link-timeout-s", type=float, default=5.0,
                        help="mid-flight: no telemetry for this long is a lost link (default 5 s)")
    parser.add_argument("--home-limit-m", type=float, default=1000.0,
                        help="refuse to arm when the vehicle is further than this from the "
                             "plan's home (default 1000 m)")
    parser.add_argument("--wind", metavar="SPEED,FROM_DEG[,TURB]",
                        help="SITL only: set SIM_WIND_* before arming (m/s, the direction it "
                             "comes from, turbulence m/s); refused on a real autopilot")
    parser.add_argument("--angle-max-deg", type=float, default=0.0, metavar="DEG",
                        help="set the vehicle's lean-angle limit (ANGLE_MAX) for the flight, "
                             "room to fly into strong wind (default 0: leave it)")
    parser.add_argument("--hold", metavar="START_S,DURATION_S",
                        help="offboard: hold the vehicle where it is for DURATION_S from "
                             "slot-clock START_S (rehearse a lag for the closed loop)")
    parser.add_argument("--replan-error-m", type=float, default=0.0, metavar="M",
                        help="closed loop: replan the rest of the flight from the current "
                             "state when the error passes this (default 0: off)")
    parser.add_argument("--replan-late-s", type=float, default=0.0, metavar="S",
                        help="closed loop: replan when the vehicle is this late (default 0: off)")
    parser.add_argument("--replan-solve-s", type=float, default=60.0, metavar="S",
                        help="closed loop: a replan's solve time limit (wall; default 60 s)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    urls = parse_connects(args.connect)
    for url in urls.values():
        try:
            parse_url(url)
        except LinkError as e:
            raise UsageError(str(e).replace("url:", "connect:", 1)) from None
    for name in ("connect_timeout_s", "ready_timeout_s", "link_timeout_s", "home_limit_m"):
        v = getattr(args, name)
        if not v > 0 or v == float("inf"):
            unit = "metres" if name.endswith("_m") else "seconds"
            raise UsageError(f"{name.replace('_', '-')}: must be a positive number of {unit}, "
                             f"got {v!r}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"out: {out} exists and is not a folder")
    if not out.exists() and not (out.parent if str(out.parent) else Path(".")).is_dir():
        check_output_dir(out, "out")  # refuses, naming the missing folder
    plan, vehicles = read_fleet(args.plan)
    if "" in urls and plan.k == 1:
        plan, mission = load_mission(args)
    else:
        vehicles = fleet_missions(args, plan, vehicles, urls)
        mission = vehicles[0].mission
    end = mission.options.end_action
    if end == "loiter":
        raise UsageError("end: fly ends with rtl or land, got loiter")
    try:
        opts = FlightOptions(mode=args.mode, end_action=end,
                             connect_timeout_s=args.connect_timeout_s,
                             ready_timeout_s=args.ready_timeout_s,
                             link_timeout_s=args.link_timeout_s,
                             home_limit_m=args.home_limit_m,
                             wind=SimWind.parse(args.wind) if args.wind else None,
                             angle_max_deg=args.angle_max_deg, hold=parse_hold(args.hold),
                             replan_error_m=args.replan_error_m,
                             replan_late_s=args.replan_late_s,
                             replan_solve_s=args.replan_solve_s)
    except FlightOptionsError as e:
        raise UsageError(str(e)) from None
    if "" not in urls and (opts.replan_error_m > 0 or opts.replan_late_s > 0):
        raise UsageError("replan: not for a fleet (a vehicle replanned alone can break the "
                         "separation)")
    fresh = not out.exists()
    with claimed(out, "out"), terminated_like_ctrl_c():
        if "" in urls:
            res = fly(plan, mission, urls[""], out, opts)
        else:
            res = fly_fleet(plan, vehicles, urls, out, opts)
    if fresh and res.report is None:
        remove_created([out])  # refused or nothing flown: no empty folder left behind
    if res.report is not None and "" in urls:
        print_summary(res, res.report, out, args.json)
    elif res.report is not None:
        print_fleet_summary(res, res.report, out, args.json)
    if res.exit_code != 0:
        sys.stderr.write(f"uavjam fly: {res.message}\n")
    return res.exit_code


def fleet_missions(args: argparse.Namespace, plan: Plan, vehicles: list[Vehicle],
                   urls: dict[str, str]) -> list[Vehicle]:
    """Every vehicle of the plan with its mission; the --connect ids must be the plan's, and
    the fleet's constraints (the separation too) must hold."""
    ids = [v.id for v in vehicles]
    if "" in urls:
        raise UsageError(f"connect: the plan has {len(ids)} vehicles ({', '.join(ids)}): give "
                         "--connect ID=URL for each")
    if sorted(urls) != sorted(ids):
        raise UsageError(f"connect: the plan's vehicles are {', '.join(ids)}, --connect names "
                         f"{', '.join(sorted(urls))}")
    rep = check_plan(plan)
    if not rep.ok:
        raise UsageError(f"{args.plan}: plan violates constraints, refusing to fly it: {rep}")
    values = settings_from_args(args)
    return [replace(v, mission=mission_for(v.plan, values, f"{args.plan}: {v.id}"))
            for v in vehicles]


def parse_hold(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"hold: expected START_S,DURATION_S, got {text!r}") from None
    return a, b


@contextlib.contextmanager
def terminated_like_ctrl_c() -> Iterator[None]:
    """SIGTERM and SIGHUP raise errors.Terminated (a KeyboardInterrupt) once; later ones are
    ignored while the end action and the logs are done."""
    sigs = (signal.SIGTERM, signal.SIGHUP)

    def handler(signum: int, _frame: Any) -> None:
        for s in sigs:
            signal.signal(s, signal.SIG_IGN)
        raise Terminated(signum)
    old = {s: signal.signal(s, handler) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def print_summary(res: FlightResult, r: dict[str, Any], out: Path, as_json: bool) -> None:
    """The flight's summary on stdout: one JSON object, or three lines."""
    pl, fl = r["planned"], r["flown"]  # over the slots flown; fl None: none flown
    if as_json:
        print(json.dumps({"exit_code": res.exit_code, "message": res.message,
                          "planned_expected_bps_hz": pl["expected_bps_hz"],
                          "flown_expected_bps_hz": fl and fl["expected_bps_hz"],
                          "slots_flown": r["slots_flown"], "slots_planned": r["slots_planned"],
                          "max_horizontal_error_m": r["max_horizontal_error_m"],
                          "max_lateness_s": r["max_lateness_s"], "out": str(out)}))
        return
    print(f"{res.message}: {r['rows']} rows over {r['flown_s']:.1f} s in {out}/flight.csv")
    if r["slots_flown"] < r["slots_planned"]:
        print(f"scored over {r['scored_over']} of {r['slots_planned']}")
    if fl is not None:
        print("\n".join(secrecy_lines(pl, fl, "planned", "flown")))
    print(f"largest horizontal error vs plan {r['max_horizontal_error_m']:.2f} m; "
          f"largest waypoint lateness {r['max_lateness_s']} s")


def print_fleet_summary(res: FleetResult, r: dict[str, Any], out: Path, as_json: bool) -> None:
    """The fleet flight's summary on stdout: one JSON object, or a few lines."""
    pl, fl, sep = r["planned"], r["flown"], r["separation"]["flown"]
    if as_json:
        print(json.dumps({"exit_code": res.exit_code, "message": res.message,
                          "planned_expected_bps_hz": pl["expected_bps_hz"],
                          "flown_expected_bps_hz": fl and fl["expected_bps_hz"],
                          "min_flown_separation_m": sep and sep["min_m"],
                          "max_horizontal_error_m": r["max_horizontal_error_m"],
                          "max_lateness_s": r["max_lateness_s"], "out": str(out)}))
        return
    print(f"{res.message}: {len(r['per_vehicle'])} vehicles in {out}/<id>/flight.csv")
    if fl is not None:
        print("\n".join(secrecy_lines(pl, fl, "planned", "flown")))
    if sep is not None:
        print(f"smallest flown separation {sep['min_m']:.2f} m ({' and '.join(sep['pair'])} at "
              f"t={sep['at_s']:.1f} s)")
    for vid, v in r["per_vehicle"].items():
        e = v["max_horizontal_error_m"]
        print(f"  {vid}: largest horizontal error vs plan "
              f"{'n/a' if e is None else f'{e:.2f} m'}; largest waypoint lateness "
              f"{v['max_lateness_s']} s")
