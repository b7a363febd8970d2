"""Command-line options shared by `uavjam export` and `uavjam upload`."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import HomeError, MissionBuildError, UsageError
from ..planfile import Plan, check_constraints, check_plan, read_plan
from . import settings
from .geo import parse_home
from .mission import AUTOPILOTS, END_ACTIONS, Mission, build_mission



def add_mission_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("plan", help="a uavjam.plan/1 or /2 (fleet) file")
    p.add_argument("--home", metavar="LAT,LON,ALT",
                   help="WGS84 home (Alice's position), degrees, degrees, metres AMSL "
                        "(default: the config's, else ArduPilot SITL's CMAC "
                        "-35.363261,149.165230,584)")
    p.add_argument("--config", metavar="YAML",
                   help="mission settings from a ROS parameter file (default keys: "
                        f"{settings.DEFAULT_CONFIG_PATH.name})")
    p.add_argument("--autopilot", choices=AUTOPILOTS,
                   help="item 0 is home for ardupilot; px4 has none")
    p.add_argument("--end", dest="end_action", choices=END_ACTIONS,
                   help="end action (default rtl)")
    p.add_argument("--tolerance-m", type=float, help="merge tolerance, metres (default 1)")
    p.add_argument("--servo-channel", type=int,
                   help="DO_SET_SERVO channel for the jammer (default 9)")
    p.add_argument("--pwm-min-us", type=int, help="PWM for 0 W (default 1000)")
    p.add_argument("--pwm-max-us", type=int, help="PWM for full scale (default 2000)")
    p.add_argument("--power-full-scale-w", type=float,
                   help="power at pwm-max (default: peak UAV power)")
    p.add_argument("--power-step-w", type=float,
                   help="emit a servo item when the power changes by more than this "
                        "(default 5%% of full scale)")
    p.add_argument("--power-encoding", choices=("dbm", "linear"),
                   help="jammer power -> PWM: dbm (default; linear in dBm above a floor, plus "
                        "'off') or linear in watts (docs/MAVLINK.md)")
    p.add_argument("--pwm-floor-us", type=int,
                   help="dbm: PWM of the floor power (default pwm-min + 10%% of the span)")
    p.add_argument("--power-floor-db", type=float,
                   help="dbm: floor below full scale, dB (default 60)")
    p.add_argument("--power-step-db", type=float,
                   help="dbm: emit a servo item when the power moves more than this, dB "
                        "(default 0.25)")
    p.add_argument("--max-items", type=int, help="refuse missions longer than this (default 700)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")


_KEYS = ("autopilot", "end_action", "tolerance_m", "servo_channel", "pwm_min_us", "pwm_max_us",
         "power_full_scale_w", "power_step_w", "max_items", "power_encoding", "pwm_floor_us",
         "power_floor_db", "power_step_db")


def settings_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Config file values overridden by the command line, as flat settings keys."""
    values: dict[str, Any] = {}
    try:
        if args.config:
            conf = settings.load_config(args.config)
            values.update({k: v for k, v in conf.items() if k in settings.DEFAULTS})
            values.update(settings.load_encoding_config(args.config))
        for k in _KEYS:
            v = getattr(args, k, None)
            if v is not None:
                values[k] = v
        if args.home is not None:
            h = parse_home(args.home)
            values.update(home_lat_deg=h.lat_deg, home_lon_deg=h.lon_deg, home_alt_m=h.alt_m)
    except (HomeError, MissionBuildError) as e:
        raise UsageError(str(e)) from None
    return values


def load_mission(args: argparse.Namespace) -> tuple[Plan, Mission]:
    """Read the plan, check it, and build the mission; every problem is a UsageError or a
    PlanFileError (one line, exit status 2)."""
    plan = read_plan(args.plan)
    return plan, mission_for(plan, settings_from_args(args), args.plan)


def mission_for(plan: Plan, values: dict[str, Any], source: str) -> Mission:
    """Check the plan's constraints and build its mission from settings values."""
    rep = check_constraints(plan.scenario, plan.q_xy_m, plan.source_power_w, plan.jam_power_w)
    if not rep.ok:
        raise UsageError(f"{source}: plan violates constraints, refusing to fly it: {rep}")
    try:
        return build_mission(plan, settings.mission_options(values))
    except (HomeError, MissionBuildError) as e:
        raise UsageError(str(e)) from None


# ---- a fleet (MODEL.md section 8): one mission per vehicle ------------------------------------
def load_fleet_missions(args: argparse.Namespace) -> tuple[Plan, list[tuple[Plan, Mission]]]:
    """Read the plan (any K), check the fleet's constraints (the separation too), and build
    each vehicle's mission from its one-vehicle plan (Plan.vehicle_plan)."""
    values = settings_from_args(args)  # in load_mission's order: settings, plan, constraints
    plan = read_plan(args.plan)
    rep = check_plan(plan)
    if not rep.ok:
        raise UsageError(f"{args.plan}: plan violates constraints, refusing to fly it: {rep}")
    out = []
    for k, vid in enumerate(plan.scenario.vehicle_ids):
        alone = plan.vehicle_plan(k)
        out.append((alone, mission_for(alone, values,
                                       args.plan if plan.k == 1 else f"{args.plan}: {vid}")))
    return plan, out
# ---- end fleet ----------------------------------------------------------------------------


def describe(mission: Mission) -> str:
    r = mission.report()
    return (f"mission: {r['items']} items ({r['autopilot']}), {r['waypoints']} waypoints for "
            f"{r['slots']} slots, {r['servo_events']} power changes; tolerance "
            f"{r['tolerance_m']:g} m, worst deviation {r['worst_deviation_m']:.3g} m at slot "
            f"{r['worst_deviation_slot']}")


def stem_of(path: str) -> str:
    return Path(path).name.removesuffix(".json") or "mission"


def secrecy_lines(a: dict[str, Any], b: dict[str, Any], name_a: str, name_b: str) -> list[str]:
    """Two secrecy figure sets (expected, worst, at each candidate) side by side."""
    out = [f"secrecy [bit/s/Hz] expected over E: {name_a} {a['expected_bps_hz']:.4f}, {name_b} "
           f"{b['expected_bps_hz']:.4f}; worst: {name_a} {a['worst_bps_hz']:.4f}, {name_b} "
           f"{b['worst_bps_hz']:.4f}"]
    for ca, cb in zip(a["at_candidates"], b["at_candidates"]):
        e = ca["eve_m"]
        out.append(f"  at Eve ({e[0]:g}, {e[1]:g}): {name_a} {ca['secrecy_bps_hz']:.4f}, "
                   f"{name_b} {cb['secrecy_bps_hz']:.4f}")
    return out
