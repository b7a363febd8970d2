"""`uavjam demo [--time-scale X] [--out DIR]`: plan, fly and monitor the Table I mission.

Starts the planner, the simulated UAV and the monitor as separate processes on a ROS domain
of its own with loopback-only discovery, prints a live table while the UAV flies, then a
summary; writes the plan, a per-slot status log and the node logs to the output folder.
Ctrl-C (or SIGTERM) stops every process it started.

`--autopilot sitl` (the bundled ArduCopter SITL, started and stopped here by PID) or
`--autopilot URL` (one already running): the mavlink_bridge flies the plan on the autopilot
(no sim_uav), the monitor follows its telemetry, and the summary sets the planned secrecy
against the flown one.

`--uavs K` flies the scenario's fleet (launch/fleet.launch.py's nodes): one sim_uav per vehicle
namespace, or with `--autopilot sitl` K SITLs (started and stopped here by PID, system ids
1..K) and one mavlink_bridge each. The bridges hold their vehicles at their starts until all K
are there and start slot 0 at one wall time; one vehicle's failure sends all to RTL. The
summary scores the fleet from every vehicle's flight.csv together (DIR/fleet/flight.json, as
`uavjam fly --connect ID=URL ...`) against the monitor, with the smallest flown separation.
"""
from __future__ import annotations

import argparse
import csv
import difflib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .. import objectives
from ..bag import BagRecorder, check_new_bag
from ..bound import attach, sentence
from ..errors import FlightOptionsError, LinkError, SitlError, UsageError
from ..mavlink.fleet import fleet_report, read_fleet, write_fleet_files
from ..mavlink.report import read_csv
from ..mavlink.sitl import SimWind, Sitl, free_instance
from ..mavlink.transport import parse_url
from ..metrics import Metrics
from ..nodes import convert, procs
from ..nodes.convert import (DIAGNOSTICS_TOPIC, Diag, PLAN_TOPIC, SECRECY_TOPIC,
                             UPLOAD_STATUS_TOPIC, diagnostic_name)
from ..nodes.fleet_stack import fleet_nodes
from ..nodes.params import by_name
from ..nodes.planner_core import NODE_NAME, PlannerCore, planner_specs
from ..nodes.probe import Probe
from ..objectives import Objective
from ..outpath import claimed
from ..planfile import read_plan
from ..resources import default_file
from ..rosenv import MAX_DOMAIN_ID, ros_environment
from ..scenario import DEFAULT_SCENARIO_PATH, FIELD_NAMES, load_scenario

DEFAULT_TIME_SCALE = 20.0  # Table I: 300 s of flight in 15 s
FLEET_SCENARIO = "fleet_short.yaml"  # --uavs 2 without --scenario
DEFAULT_SPEEDUP = 10.0     # --autopilot sitl: ArduCopter SITL's --speedup
MONITOR_STALL_S = 30.0     # after the flight: the longest wait for the monitor's next slot


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--time-scale", type=float, default=DEFAULT_TIME_SCALE, metavar="X",
                        help=f"simulated seconds per second (default {DEFAULT_TIME_SCALE:g}: the "
                             "300 s Table I flight takes 15 s)")
    parser.add_argument("--out", default="demo_out", metavar="DIR",
                        help="folder for plan.json, status.csv, summary.json and logs/ "
                             "(default ./demo_out)")
    parser.add_argument("--objective", default=Objective.EXPECTED.value, choices=objectives.ALL,
                        help="what the planner maximizes (default expected; straight and hover "
                             "are baselines without optimization)")
    parser.add_argument("--scenario", default="", metavar="FILE",
                        help="scenario YAML (default: Table I)")
    parser.add_argument("--bound", action="store_true",
                        help="certify an upper bound on the objective (uavjam_ros/bound.py)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="planner parameter override, e.g. --set flight_time_s=240.0")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS domain (default: a free one derived from the process id)")
    parser.add_argument("--print-period", type=float, default=0.5, metavar="S",
                        help="seconds between table rows (default 0.5)")
    parser.add_argument("--solve-timeout", type=float, default=900.0, metavar="S",
                        help="give up when no plan arrives in this many seconds (default 900)")
    parser.add_argument("--no-export", action="store_true",
                        help="do not write mission files (uavjam export) to DIR/mission")
    parser.add_argument("--bridge", nargs="?", const="", default=None, metavar="URL",
                        help="also run the mavlink_bridge node: it exports the plan's mission "
                             "files to DIR/bridge and, given URL (udpout:HOST:PORT, udpin:..., "
                             "tcp:...), uploads and verifies the mission on that autopilot")
    parser.add_argument("--bridge-timeout", type=float, default=120.0, metavar="S",
                        help="seconds to wait for the bridge's upload status (default 120)")
    parser.add_argument("--autopilot", default=None, metavar="sitl|URL",
                        help="fly the plan on an autopilot instead of sim_uav: 'sitl' starts the "
                             "bundled ArduCopter SITL (UAVJAM_ARDUPILOT_SITL), a URL "
                             "(tcp:HOST:PORT, "
                             "udpin:..., udpout:...) uses one already running; the mavlink_bridge "
                             "flies it, flight files in DIR/flight_<plan id>/")
    parser.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP, metavar="X",
                        help=f"--autopilot sitl: SITL speed-up (default {DEFAULT_SPEEDUP:g})")
    parser.add_argument("--fly-mode", choices=("offboard", "mission"), default="offboard",
                        help="--autopilot: offboard (GUIDED setpoints, default) or mission (AUTO)")
    parser.add_argument("--sitl-instance", type=int, default=None, metavar="N",
                        help="--autopilot sitl: SITL instance (ports 5760 + 10 N; a fleet: "
                             "the first vehicle's, then N + 1, ...; default the first free "
                             "one(s))")
    parser.add_argument("--wind", default=None, metavar="SPEED,FROM_DEG[,TURB]",
                        help="--autopilot sitl only: the SITL's wind (SIM_WIND_*, set by the "
                             "bridge before arming; m/s, the direction it comes from, "
                             "turbulence m/s), as `uavjam fly --wind`")
    parser.add_argument("--bag", default=None, metavar="DIR",
                        help="record every topic of the run to a new rosbag2 (MCAP) folder DIR "
                             "(`uavjam evaluate --bag DIR` recomputes the flown secrecy)")
    # ---- fleet (issue 18 item 5) -----------------------------------------------------------
    parser.add_argument("--uavs", type=int, default=1, metavar="K",
                        help="fly a fleet of K jammers (the scenario's `uavs:`; "
                             f"default scenario {FLEET_SCENARIO}): launch/fleet.launch.py's "
                             "nodes, one sim_uav per vehicle namespace (--autopilot sitl: K "
                             "SITLs, instances --sitl-instance.. and system ids 1..K, and one "
                             "mavlink_bridge each, flying on one slot clock), one monitor "
                             "summing their jamming")
    # ---- end fleet ------------------------------------------------------------------------
    parser.set_defaults(func=run)


# ---- formatting (tested without ROS) ----------------------------------------------------------
COLUMNS = (("t [s]", 7), ("x [m]", 8), ("y [m]", 8), ("Alice [W]", 9), ("jam [mW]", 8),
           ("worst S", 8), ("mean S", 8), ("avg mean S", 10), ("avg worst S", 11),
           ("avg CVaR", 9), ("avg cover", 9))


def table_header() -> str:
    head = "  ".join(f"{name:>{w}}" for name, w in COLUMNS)
    return head + "\n" + "  ".join("-" * w for _, w in COLUMNS)


def table_row(st: Any) -> str:
    """One row of the live table from a SecrecyStatus (or anything with its fields)."""
    vals = (f"{st.t_s:7.1f}", f"{st.uav_position.x:8.1f}", f"{st.uav_position.y:8.1f}",
            f"{st.source_power_w:9.3f}", f"{1000.0 * st.jam_power_w:8.2f}",
            f"{st.secrecy_worst_bps_hz:8.4f}",
            f"{st.secrecy_mean_bps_hz:8.4f}", f"{st.avg_secrecy_mean_bps_hz:10.6f}",
            f"{st.avg_secrecy_worst_bps_hz:11.6f}", f"{st.avg_cvar_bps_hz:9.6f}",
            f"{st.avg_coverage:9.4f}")
    return "  ".join(vals)


STATUS_FIELDS = ("slot", "t_s", "x_m", "y_m", "z_m", "source_power_w", "jam_power_w",
                 "bob_rate_bps_hz", "eve_rate_worst_bps_hz", "eve_rate_mean_bps_hz",
                 "secrecy_worst_bps_hz", "secrecy_mean_bps_hz", "positive_share",
                 "avg_secrecy_worst_bps_hz", "avg_secrecy_mean_bps_hz", "plan_id",
                 "cvar_bps_hz", "coverage", "avg_cvar_bps_hz", "avg_coverage")


def status_row(st: Any) -> dict[str, Any]:
    d = {k: getattr(st, k) for k in STATUS_FIELDS if hasattr(st, k)}
    d.update(x_m=st.uav_position.x, y_m=st.uav_position.y, z_m=st.uav_position.z)
    return d


def summary_lines(s: dict[str, Any]) -> list[str]:
    return [
        "",
        _plan_line(s),
        f"flown: {s['slots_flown']} slots, t = {s['flight_time_s']:g} s, in "
        f"{s['flight_wall_s']:.1f} s wall (time scale {s['time_scale']:g}); ended at "
        f"({s['end_xy_m'][0]:.1f}, {s['end_xy_m'][1]:.1f})",
        "average secrecy over Eve's region, plan file:  expected "
        f"{s['plan_expected_bps_hz']:.6f}, "
        f"worst {s['plan_worst_bps_hz']:.6f} bit/s/Hz",
        "average secrecy over Eve's region, monitored:  expected "
        f"{s['monitor_expected_bps_hz']:.6f}, "
        f"worst {s['monitor_worst_bps_hz']:.6f} bit/s/Hz",
    ] + ([
        f"CVaR_{s['alpha']:g} and coverage at {s['s_min']:g} (prior {s['prior']}): plan file "
        f"{s['plan_cvar_bps_hz']:.6f} bit/s/Hz, {100 * s['plan_coverage']:.1f} %; monitored "
        f"{s['monitor_cvar_bps_hz']:.6f} bit/s/Hz, {100 * s['monitor_coverage']:.1f} %",
    ] if "monitor_cvar_bps_hz" in s else []) + [
        f"difference: {s['max_abs_diff_bps_hz']:.2e} ({'match' if s['match'] else 'MISMATCH'})",
        f"wrote {s['out']}/plan.json, status.csv, summary.json, logs/"
        + (", mission/" if s.get("mission_files") else ""),
    ] + _bridge_lines(s.get("bridge")) + ([_bound_sentence(s["bound"])] if "bound" in s else [])


def _bound_sentence(b: dict[str, Any]) -> str:

    return sentence(b)


def _plan_line(s: dict[str, Any]) -> str:
    return (f"plan {s['plan_id']}: objective {s['objective']}, {s['slots']} slots of "
            f"{s['slot_s']:g} s, solved in {s['solve_s']:.1f} s ({s['iterations']} iterations)")


def autopilot_summary_lines(s: dict[str, Any]) -> list[str]:
    """The summary of a demo flown on an autopilot: planned versus flown secrecy."""
    a = s["autopilot"]

    def ratio(f: float, p: float) -> str:
        return f" ({f / p:.3f} of plan)" if p > 0 else ""
    err = a.get("max_horizontal_error_m")
    return [
        "",
        _plan_line(s),
        f"flown on {a['url']} ({a['fly_mode']}"
        f"{', SITL at %gx' % a['speedup'] if a['sitl'] else ''}): "
        f"{s['slots_flown']} slots, t = {s['flight_time_s']:g} s, in "
        f"{s['flight_wall_s']:.1f} s wall; "
        f"ended at ({s['end_xy_m'][0]:.1f}, {s['end_xy_m'][1]:.1f}); {a['message']}",
        f"secrecy over Eve's region, planned:  expected {s['plan_expected_bps_hz']:.6f}, "
        f"worst {s['plan_worst_bps_hz']:.6f} bit/s/Hz",
        f"secrecy over Eve's region, flown (monitor):  expected {s['monitor_expected_bps_hz']:.6f}"
        f"{ratio(s['monitor_expected_bps_hz'], s['plan_expected_bps_hz'])}, worst "
        f"{s['monitor_worst_bps_hz']:.6f} bit/s/Hz",
        f"monitor vs flight.json (uavjam fly's scoring of flight.csv): difference "
        f"{s['max_abs_diff_bps_hz']:.2e} ({'match' if s['match'] else 'MISMATCH'})"
        + (f"; largest horizontal error vs plan {err:.2f} m" if err is not None else ""),
        f"wrote {s['out']}/plan.json, status.csv, alice_power.csv, summary.json, logs/, "
        f"{Path(a['flight_dir']).name}/" + (", mission/" if s.get("mission_files") else ""),
    ]


def _bridge_lines(b: dict[str, Any] | None) -> list[str]:
    if b is None:
        return []
    files = ", ".join(Path(f).name for f in b.get("exported_files", []))
    return [f"mavlink_bridge: {'OK' if b['success'] else 'FAILED'}: {b['message']}"
            + (f" ({b.get('item_count', 0)} items; files {files})" if b["success"] else "")]


def _literal(text: str) -> Any:

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def parse_sets(items: list[str]) -> dict[str, Any]:

    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            raise UsageError(f"--set: expected KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = _literal(v)
    return out


def check_set_keys(sets: dict[str, Any], valid: set[str]) -> None:
    """Refuse an unknown --set key, naming the closest valid ones."""


    for k in sets:
        if k not in valid:
            close = difflib.get_close_matches(k, sorted(valid), n=3)
            hint = (f"did you mean {' or '.join(close)}?" if close
                    else f"valid keys: {', '.join(sorted(valid))}")
            raise UsageError(f"--set: unknown key {k!r}; {hint}")


# ---- running ----------------------------------------------------------------------------------
class _Stop(Exception):
    pass


def _wait_recording(recorder: Any, started: list, topic: str, timeout_s: float) -> None:
    """Until the bag recorder has written a message of ``topic`` (its subscription matched)."""
    _wait_recorder(lambda: recorder.counts.get(topic, 0) > 0, started,
                   f"--bag: the recorder received no {topic} after {timeout_s:g} s", timeout_s)


def _wait_subscribed(recorder: Any, started: list, topic: str, timeout_s: float) -> None:
    """Until the bag recorder has subscribed to ``topic`` and its subscription matched the
    publisher (which publishes nothing yet)."""
    def matched() -> bool:
        sub = recorder.subscription(topic)
        return sub is not None and sub.get_publisher_count() > 0
    _wait_recorder(matched, started,
                   f"--bag: the recorder found no publisher of {topic} after {timeout_s:g} s",
                   timeout_s)


def _wait_recorder(done: Any, started: list, why: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        _check_alive(started)
        if time.monotonic() > deadline:
            raise _Stop(why)
        time.sleep(0.05)


def _ensure_ros_importable(args: argparse.Namespace) -> None:
    """Re-exec under the ROS environment (rosenv) when the messages are not importable."""
    try:  # the messages need the ROS environment, which this function may still have to set
        import rclpy  # noqa: F401
        import uavjam_msgs.msg  # noqa: F401
        return
    except ImportError:
        if os.environ.get("UAVJAM_DEMO_REEXEC"):
            raise

    env = ros_environment(None)
    env["UAVJAM_DEMO_REEXEC"] = "1"
    sys.stdout.flush()
    os.execve(sys.executable, [sys.executable, "-m", "uavjam_ros.cli", *sys.argv[1:]], env)


@dataclass
class _Setup:
    """What the demo runs, every part checked before anything starts (`_check_inputs`)."""

    scenario_path: Path
    sc: Any                      # the scenario with the --set overrides (sim_uav's start)
    planner_params: dict[str, Any]
    domain_id: int | None        # --domain-id, else ROS_DOMAIN_ID, else None: pick a free one


@dataclass
class _Stack:
    """What the demo started, stopped in `_stop_stack` (in this order)."""

    started: list = field(default_factory=list)
    probe: Any = None
    recorder: Any = None
    sitls: list = field(default_factory=list)  # the SITLs it started (one per vehicle)
    url: str = ""
    #: the ~/fly_plan goal of each bridge (_start_flight), by its namespace ("": one UAV)
    flights: dict = field(default_factory=dict)
    #: a fleet: each vehicle's plan message, by vehicle id
    vehicle_plans: dict = field(default_factory=dict)


def _domain_of(args: argparse.Namespace) -> int | None:
    """--domain-id, else ROS_DOMAIN_ID when set, else None; UsageError for an invalid one."""

    if args.domain_id is not None:
        if not 1 <= args.domain_id <= MAX_DOMAIN_ID:
            raise UsageError(f"--domain-id: must be in 1..{MAX_DOMAIN_ID}, got {args.domain_id}")
        return args.domain_id
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return None
    if not text.isdigit() or not 0 <= int(text) <= MAX_DOMAIN_ID:
        raise UsageError(f"ROS_DOMAIN_ID: must be an integer in 0..{MAX_DOMAIN_ID}, got {text!r} "
                         "(or give --domain-id)")
    return int(text)


def _check_planner_params(params: dict[str, Any], scenario_path: Path) -> None:
    """The planner's own checks of its parameters (its ParamSpec table and PlannerCore.check,
    as its on-set callback runs them), so a bad --set fails here, before any node starts."""

    base = load_scenario(scenario_path)
    specs = by_name(planner_specs(base))
    values = {s.name: s.default for s in specs.values() if s.name != "scenario_file"}
    values.update((k, v) for k, v in params.items() if k in values)
    why = PlannerCore(base, params["plan_store_path"], log=_quiet, warn=_quiet).check(values,
                                                                                      specs)
    if why:
        raise UsageError(f"--set {why}")


def _quiet(text: str) -> None:
    pass


def _check_inputs(args: argparse.Namespace) -> _Setup:
    """Every option and --set checked: a one-line UsageError (exit 2) before the demo starts
    any process, creates any folder or connects to anything."""

    if not (0.001 <= args.time_scale <= 10000.0):
        raise UsageError(f"--time-scale: must be in 0.001..10000, got {args.time_scale:g}")
    if args.print_period <= 0:
        raise UsageError(f"--print-period: must be > 0, got {args.print_period:g}")
    domain = _domain_of(args)
    if args.autopilot is not None:
        _check_autopilot_args(args)
    elif args.wind is not None:
        raise UsageError("--wind: only with --autopilot sitl (the simulator's wind)")
    sets = parse_sets(args.set)
    check_set_keys(sets, _planner_keys())
    scenario_path = Path(args.scenario).resolve() if args.scenario else (
        DEFAULT_SCENARIO_PATH if args.uavs == 1 else default_file("scenarios", FLEET_SCENARIO))
    overrides = {k: v for k, v in sets.items() if k in _scenario_keys()}
    sc = load_scenario(scenario_path, overrides)  # bad input: one line, exit 2
    _check_fleet_args(args, sc)
    out = Path(args.out).resolve()
    planner_params: dict[str, Any] = {
        "objective": args.objective, "scenario_file": str(scenario_path),
        "plan_store_path": str(out / "plan.json"), "restore_plan": False,
        "replan_on_change": False}
    for k, v in sets.items():
        planner_params[k] = float(v) if isinstance(v, int) and k in _float_keys() else v
    _check_planner_params(planner_params, scenario_path)
    if args.bag is not None:

        args.bag = str(check_new_bag(args.bag))  # before the re-exec and the nodes
    return _Setup(scenario_path, sc, planner_params, domain)


# ---- fleet (issue 18 item 5) ---------------------------------------------------------------
def _check_fleet_args(args: argparse.Namespace, sc: Any) -> None:
    """--uavs K: the scenario's K; a simulated fleet, or one on K SITLs (one UsageError
    line)."""
    if args.uavs < 1:
        raise UsageError(f"--uavs: must be >= 1, got {args.uavs}")
    if sc.k != args.uavs:
        raise UsageError(f"--uavs: {args.uavs}, but the scenario has {sc.k} vehicle(s) "
                         "(its `uavs:` list)")
    if args.uavs > 1:
        if args.autopilot not in (None, "sitl"):
            raise UsageError(f"--autopilot: a fleet (--uavs {args.uavs}) flies on sitl only "
                             "(K SITLs started here); autopilots already running: uavjam fly "
                             "PLAN --connect ID=URL ...")
        for opt in ("bridge", "bag"):
            if getattr(args, opt) is not None:
                raise UsageError(f"--{opt}: not with --uavs {args.uavs} (a fleet)")
        if args.bound:
            raise UsageError(f"--bound: not with --uavs {args.uavs} (no fleet bound)")
        if args.sitl_instance is not None and args.sitl_instance + args.uavs - 1 > 99:
            raise UsageError(f"--sitl-instance: {args.sitl_instance} + {args.uavs} vehicles "
                             "passes instance 99")


def _start_fleet_stack(args: argparse.Namespace, setup: _Setup, stack: _Stack, env: dict,
                       out: Path) -> Any:
    """fleet_stack.fleet_nodes (launch/fleet.launch.py's nodes), the planner last; with
    --autopilot sitl, first K SITLs (instances base..base + K - 1, system ids 1..K) for the
    K bridges. The first vehicle's plan once every vehicle has its own."""
    stack.probe = probe = Probe(int(env["ROS_DOMAIN_ID"]), "uavjam_demo")
    probe.listen_defaults()
    sc = setup.sc
    base = 0
    if args.autopilot == "sitl":
        from uavjam_msgs.msg import UploadStatus  # ROS messages: only once ROS is set up

        try:
            base = (args.sitl_instance if args.sitl_instance is not None
                    else free_instance(count=sc.k))
        except SitlError as e:
            raise _Stop(str(e)) from None
        for k, vid in enumerate(sc.vehicle_ids):
            stack.sitls.append(_start_sitl(args, out, base + k, k + 1, out / "sitl" / vid))
            probe.listen(_status_key(vid), UploadStatus, convert.latched_qos())
        stack.url = ", ".join(f"{vid} {s.url}" for vid, s in zip(sc.vehicle_ids, stack.sitls))
    nodes = fleet_nodes(sc, "sitl" if args.autopilot == "sitl" else "sim", base)
    extra: dict[str, dict[str, Any]] = {
        "planner": setup.planner_params, "sim_uav": {"time_scale": float(args.time_scale)},
        "mavlink_bridge": {"fly_mode": args.fly_mode, "flight_dir": str(out),
                           **({"sim_wind": args.wind} if args.wind is not None else {})}}
    for exe, ns, params in nodes[1:] + nodes[:1]:
        if ns:
            probe.listen_defaults(ns)
        more = {"export_dir": str(out / "bridge" / ns)} if exe == "mavlink_bridge" else {}
        stack.started.append(procs.start_node(
            exe, env, params={**params, **extra.get(exe, {}), **more}, namespace=ns or None,
            log_path=out / "logs" / f"{ns + '.' if ns else ''}{exe}.log"))
    print(f"planning a fleet of {sc.k} ({', '.join(sc.vehicle_ids)}): objective "
          f"{args.objective}, {sc.n_slots} slots of {sc.slot_s:g} s ...", flush=True)
    domain = int(env["ROS_DOMAIN_ID"])
    plans = {v: _wait_plan(probe, stack.started, args.solve_timeout, domain,
                           topic=convert.topic_in(v, PLAN_TOPIC)) for v in sc.vehicle_ids}
    if args.autopilot is not None:
        stack.vehicle_plans = plans
    return plans[sc.vehicle_ids[0]]


def _fleet_autopilot_summary(args: argparse.Namespace, stack: _Stack, summary: dict[str, Any],
                             last: Any, out: Path) -> None:
    """The fleet's flights on the SITLs: each bridge's result, and the fleet scored from
    every vehicle's flight.csv together (mavlink.fleet.fleet_report, as `uavjam fly` does)
    into DIR/fleet/flight.json and flight.png, against the monitor's figures."""
    plan, vehicles = read_fleet(out / "plan.json")
    per = {vid: _flight_result(box, args.bridge_timeout) for vid, box in stack.flights.items()}
    rows, starts = {}, {}
    for vid, r in per.items():
        csv_path = Path(r["flight_dir"]) / "flight.csv" if r["flight_dir"] else None
        if csv_path is not None and csv_path.is_file():
            rows[vid] = read_csv(csv_path)
            rep = json.loads((csv_path.parent / "flight.json").read_text())
            starts[vid] = rep.get("clock_start_unix_s")
    finished = all(r["finished"] for r in per.values())
    ap: dict[str, Any] = {
        "fleet": True, "url": stack.url, "sitl": True, "speedup": args.speedup,
        "fly_mode": args.fly_mode, "finished": finished,
        "message": "every vehicle finished" if finished else "; ".join(
            f"{vid}: {r['message']}" for vid, r in per.items() if not r["finished"]),
        "vehicles": per, "flight_dir": str(out / "fleet"),
        "monitor_at_candidates_bps_hz": list(last.avg_secrecy_at_candidates_bps_hz),
        "clock_start_unix_s": starts,
        "clock_start_spread_s": (max(starts.values()) - min(starts.values())
                                 if len(starts) == len(per) and None not in starts.values()
                                 else None)}
    if rows:
        rep = fleet_report(plan, vehicles, rows, {}, finished=finished)
        write_fleet_files(out / "fleet", vehicles, rows, rep, lambda text: None)
        ap.update(planned=_figures(rep["planned"]), flown=_figures(rep["flown"]),
                  separation=rep["separation"], slots_scored=rep["slots_flown"])
    summary["autopilot"] = ap
    summary["time_scale"] = None
    fl = ap.get("flown")
    if fl is not None:  # the monitor against uavjam fly's fleet scoring of the same flights
        diff = max(abs(last.avg_secrecy_mean_bps_hz - fl["expected_bps_hz"]),
                   abs(last.avg_secrecy_worst_bps_hz - fl["worst_bps_hz"]))
        summary.update(max_abs_diff_bps_hz=diff, match=bool(diff <= 1e-6))
    else:
        summary.update(max_abs_diff_bps_hz=float("nan"), match=False)


def fleet_autopilot_summary_lines(s: dict[str, Any]) -> list[str]:
    """The summary of a fleet flown on SITLs: planned versus flown fleet secrecy, the
    separation, each vehicle."""
    a = s["autopilot"]
    sep = (a.get("separation") or {}).get("flown")
    planned_sep = (a.get("separation") or {}).get("planned")
    spread = a.get("clock_start_spread_s")
    p, f = s["plan_expected_bps_hz"], s["monitor_expected_bps_hz"]
    lines = [
        "",
        _plan_line(s),
        f"flown on {len(a['vehicles'])} SITLs ({a['url']}; {a['fly_mode']}, SITL at "
        f"{a['speedup']:g}x): {s['slots_flown']} slots, t = {s['flight_time_s']:g} s, in "
        f"{s['flight_wall_s']:.1f} s wall; {a['message']}"
        + ("" if spread is None else f"; slot clocks started within {spread:.3f} s (wall)"),
        f"fleet secrecy over Eve's region, planned:  expected {p:.6f}, "
        f"worst {s['plan_worst_bps_hz']:.6f} bit/s/Hz",
        f"fleet secrecy over Eve's region, flown (monitor):  expected {f:.6f}"
        + (f" ({f / p:.3f} of plan)" if p > 0 else "")
        + f", worst {s['monitor_worst_bps_hz']:.6f} bit/s/Hz",
        f"monitor vs fleet/flight.json (uavjam fly's fleet scoring of every flight.csv): "
        f"difference {s['max_abs_diff_bps_hz']:.2e} ({'match' if s['match'] else 'MISMATCH'})",
    ]
    if sep is not None:
        lines.append(f"smallest flown separation {sep['min_m']:.2f} m ({' and '.join(sep['pair'])}"
                     f" at t={sep['at_s']:.1f} s)" + ("" if planned_sep is None else
                                                       f"; planned {planned_sep['min_m']:.2f} m"))
    for vid, v in a["vehicles"].items():
        err = v.get("max_horizontal_error_m")
        lines.append(f"  {vid}: {v['message']}" + ("" if err is None else
                                                   f"; largest horizontal error {err:.2f} m"))
    lines.append(f"wrote {s['out']}/plan.json, status.csv, summary.json, logs/, fleet/, "
                 "flight_<plan id>/ per vehicle"
                 + (", mission/" if s.get("mission_files") else ""))
    return lines
# ---- end fleet ----------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:

    setup = _check_inputs(args)
    _ensure_ros_importable(args)
    with claimed(Path(args.out).resolve(), "--out") as out:  # refused if another run has it
        return _run_in(args, setup, out)


def _run_in(args: argparse.Namespace, setup: _Setup, out: Path) -> int:
    """The demo in its (held) output folder: start, fly, summarize, stop."""

    (out / "logs").mkdir(exist_ok=True)
    for stale in ("plan.json", "status.csv", "summary.json"):
        (out / stale).unlink(missing_ok=True)
    domain = setup.domain_id if setup.domain_id is not None else procs.pick_domain_id()
    env = procs.node_environment(domain)
    env["UAVJAM_DEMO_OUT"] = str(out)  # marks the processes this demo started
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS",
              "RMW_IMPLEMENTATION"):
        os.environ[k] = env[k]
    stack = _Stack()

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term)
    t_start = time.monotonic()
    try:
        print(f"uavjam demo: ROS domain {domain} (localhost only); logs in {out}/logs", flush=True)
        if args.uavs > 1:
            plan_msg = _start_fleet_stack(args, setup, stack, env, out)
        else:
            _start_stack(args, setup, stack, env, out)
            plan_msg = _wait_plan(stack.probe, stack.started, args.solve_timeout, domain)
        last, flight_wall = _fly_plan(args, stack, plan_msg, domain)
        summary = _summary(args, stack, plan_msg, last, out)
        summary.update(flight_wall_s=flight_wall, domain_id=domain,
                       wall_s=time.monotonic() - t_start)
        return _finish(args, stack, summary, plan_msg, last, out)
    except KeyboardInterrupt:
        # Ctrl-C again (now, or after the clean-up below) must not cut the clean-up or the exit
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("\nuavjam demo: interrupted; stopping the nodes", file=sys.stderr, flush=True)
        return 130
    except _Stop as e:
        print(f"uavjam demo: {e}", file=sys.stderr, flush=True)
        return 1
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # finish the clean-up first
        _stop_stack(args, stack)
        signal.signal(signal.SIGTERM, old_term)


def _start_stack(args: argparse.Namespace, setup: _Setup, stack: _Stack, env: dict,
                 out: Path) -> None:
    """The probe (and the bag recorder), the monitor, the UAV side, then the planner."""

    stack.probe = probe = Probe(int(env["ROS_DOMAIN_ID"]), "uavjam_demo")
    probe.listen_defaults()
    if args.bag is not None:

        stack.recorder = BagRecorder(probe.node, args.bag)
    started = stack.started
    started.append(procs.start_node("monitor", env, log_path=out / "logs" / "monitor.log"))
    if args.bridge is not None or args.autopilot is not None:
        from uavjam_msgs.msg import UploadStatus  # ROS messages: only once ROS is set up

        probe.listen(convert.UPLOAD_STATUS_TOPIC, UploadStatus, convert.latched_qos())
    if args.autopilot is not None:
        from std_msgs.msg import Float64  # ROS messages: only once ROS is set up

        probe.listen(convert.ALICE_POWER_TOPIC, Float64, convert.state_qos())
        if args.autopilot == "sitl":
            stack.sitls.append(_start_sitl(args, out))
        stack.url = stack.sitls[0].url if stack.sitls else args.autopilot
        params = {"export_dir": str(out / "bridge"), "url": stack.url,
                  "fly_mode": args.fly_mode, "flight_dir": str(out)}
        if args.wind is not None:
            params["sim_wind"] = args.wind
        started.append(procs.start_node(
            "mavlink_bridge", env, log_path=out / "logs" / "mavlink_bridge.log", params=params))
    elif args.bridge is not None:
        started.append(procs.start_node(
            "mavlink_bridge", env, log_path=out / "logs" / "mavlink_bridge.log",
            params={"export_dir": str(out / "bridge"), "url": args.bridge}))
    if args.autopilot is None:
        started.append(procs.start_node(
            "sim_uav", env, log_path=out / "logs" / "sim_uav.log",
            params={"time_scale": float(args.time_scale),
                    "initial_xy_m": list(setup.sc.uav_start_m),
                    "altitude_m": float(setup.sc.altitude_m)}))
    if stack.recorder is not None:
        # /uav/pose is volatile: the flight may start only once the recorder takes it. sim_uav
        # publishes poses from its start; the bridge only while it flies (issue 16, fault 8:
        # waiting for one deadlocked), so there the recorder's subscription is enough.
        pose = convert.topic_in("", convert.POSE_TOPIC)
        if args.autopilot is None:
            _wait_recording(stack.recorder, started, pose, args.solve_timeout)
        else:
            _wait_subscribed(stack.recorder, started, pose, args.solve_timeout)
    # the planner last: the UAV and the monitor are ready before a plan can exist
    started.append(procs.start_node("planner", env, params=setup.planner_params,
                                    log_path=out / "logs" / "planner.log"))
    sc = setup.sc
    print(f"planning: objective {args.objective}, {sc.n_slots} slots of {sc.slot_s:g} s "
          f"(T = {sc.flight_time_s:g} s) ...", flush=True)


def _fly_plan(args: argparse.Namespace, stack: _Stack, plan_msg: Any,
              domain: int) -> tuple[Any, float]:
    """Fly the plan, printing the table: the monitor's last status and the wall time."""
    n = len(plan_msg.waypoints)
    pace = (f"on {stack.url} ({args.fly_mode}); the table starts when the UAV leaves q0 (after "
            "arming, take-off and the way to q0)" if args.autopilot is not None
            else f"at time scale {args.time_scale:g}")
    print(f"plan {plan_msg.plan_id}: expected {plan_msg.expected_bps_hz:.6f}, worst "
          f"{plan_msg.worst_bps_hz:.6f} bit/s/Hz (solved in {plan_msg.solve_s:.1f} s); flying "
          f"{pace}\n", flush=True)
    print(table_header(), flush=True)
    t_fly = time.monotonic()
    if args.autopilot is not None:
        speed = args.speedup if stack.sitls else 1.0
    else:
        speed = args.time_scale
    budget = 3.0 * n * plan_msg.slot_s / speed + (300.0 if args.autopilot is not None else 60.0)
    failed = None
    if args.autopilot is not None:
        plans = {vid: m.plan_id for vid, m in stack.vehicle_plans.items()} or {
            "": plan_msg.plan_id}
        checks = []
        for ns, pid in plans.items():  # a fleet: each bridge holds at q0 for the others
            stack.flights[ns] = box = _start_flight(stack.probe, stack.started, pid,
                                                    args.bridge_timeout, budget, ns)
            checks.append(_flight_failed(stack.probe, pid, box, ns))
        failed = _first_failure(checks)
    landed = ((lambda: all(box.get("result") is not None for box in stack.flights.values()))
              if args.autopilot is not None else None)
    try:
        last = _fly(stack.probe, stack.started, n, plan_msg.slot_s, args, budget, failed, domain,
                    landed)
    except _Stop as e:
        if len(stack.flights) < 2:
            raise
        raise _Stop(_fleet_failure(stack, str(e), args.bridge_timeout)) from None
    return last, time.monotonic() - t_fly


def _fleet_failure(stack: _Stack, why: str, timeout_s: float) -> str:
    """One vehicle failed: the others' bridges send theirs to RTL and end their goals; wait
    for those (timeout_s at most, before any node is stopped) and add what they said."""
    deadline = time.monotonic() + timeout_s
    for box in stack.flights.values():
        box["thread"].join(max(0.0, deadline - time.monotonic()))
    said = {ns: box["result"].message for ns, box in stack.flights.items()
            if box.get("result") is not None}
    # every vehicle's word in vehicle order, whichever bridge answered first; `why` first
    # only when it is not one of them (a refusal, a bridge that never answered)
    told = any(m and m in why for m in said.values())
    return "; ".join(([] if told else [why]) + [f"{ns}: {m}" for ns, m in said.items()])


def _summary(args: argparse.Namespace, stack: _Stack, plan_msg: Any, last: Any,
             out: Path) -> dict[str, Any]:
    """status.csv, and the summary of the plan file against the monitor's figures."""

    statuses = sorted({s.slot: s for s in stack.probe.got(convert.SECRECY_TOPIC)}.values(),
                      key=lambda s: s.slot)
    plan = read_plan(out / "plan.json")
    with open(out / "status.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=STATUS_FIELDS)
        w.writeheader()
        for s in statuses:
            w.writerow(status_row(s))
    m = Metrics.from_dict(plan.metrics)
    diff = max(abs(last.avg_secrecy_mean_bps_hz - m.expected_bps_hz),
               abs(last.avg_secrecy_worst_bps_hz - m.worst_bps_hz),
               abs(last.avg_cvar_bps_hz - m.cvar_bps_hz))
    return {
        "plan_id": convert.plan_id_of(plan), "objective": plan.objective,
        "slots": plan.n_slots, "slot_s": plan.slot_s, "solve_s": plan.solve_s,
        "iterations": plan.iterations, "slots_flown": len(statuses),
        "flight_time_s": last.t_s, "flight_wall_s": 0.0,
        "time_scale": args.time_scale, "end_xy_m": [last.uav_position.x, last.uav_position.y],
        "plan_expected_bps_hz": m.expected_bps_hz, "plan_worst_bps_hz": m.worst_bps_hz,
        "monitor_expected_bps_hz": last.avg_secrecy_mean_bps_hz,
        "monitor_worst_bps_hz": last.avg_secrecy_worst_bps_hz,
        "plan_cvar_bps_hz": m.cvar_bps_hz, "plan_coverage": m.coverage,
        "monitor_cvar_bps_hz": last.avg_cvar_bps_hz, "monitor_coverage": last.avg_coverage,
        "alpha": last.alpha, "s_min": last.s_min, "prior": last.prior,
        "max_abs_diff_bps_hz": diff, "match": bool(diff <= 1e-6),
        "domain_id": None, "wall_s": 0.0, "out": str(out),
    }


def _autopilot_summary(args: argparse.Namespace, stack: _Stack, summary: dict[str, Any],
                       plan_msg: Any, last: Any, out: Path) -> None:
    """The flight on the autopilot, against the monitor's figures, into the summary."""

    ap = _flight_result(stack.flights[""], args.bridge_timeout)
    ap.update(url=stack.url, sitl=bool(stack.sitls),
              speedup=args.speedup if stack.sitls else None, fly_mode=args.fly_mode,
              monitor_at_candidates_bps_hz=list(last.avg_secrecy_at_candidates_bps_hz))
    alice = [float(m.data) for m in stack.probe.got(convert.ALICE_POWER_TOPIC)]
    (out / "alice_power.csv").write_text(
        "source_power_w\n" + "".join(f"{p!r}\n" for p in alice))
    ap["alice_power_messages"] = len(alice)
    summary["autopilot"] = ap
    summary["time_scale"] = None
    fl = ap.get("flown")
    if fl is not None:  # the monitor against uavjam fly's scoring of the same flight
        diff = max(abs(last.avg_secrecy_mean_bps_hz - fl["expected_bps_hz"]),
                   abs(last.avg_secrecy_worst_bps_hz - fl["worst_bps_hz"]))
        summary.update(max_abs_diff_bps_hz=diff, match=bool(diff <= 1e-6))
    else:
        summary.update(max_abs_diff_bps_hz=float("nan"), match=False)


def _finish(args: argparse.Namespace, stack: _Stack, summary: dict[str, Any], plan_msg: Any,
            last: Any, out: Path) -> int:
    """Mission files, the bridge's and the autopilot's results; summary.json; exit status."""
    if args.bound:

        plan = read_plan(out / "plan.json")
        summary["bound"] = attach(plan, dict(plan.metrics))
    if not args.no_export:
        summary["mission_files"] = _export(out)
    if args.bridge is not None:
        summary["bridge"] = _bridge_result(stack.probe, stack.started, plan_msg.plan_id,
                                           args.bridge_timeout)
    if args.autopilot is not None and stack.vehicle_plans:
        _fleet_autopilot_summary(args, stack, summary, last, out)
    elif args.autopilot is not None:
        _autopilot_summary(args, stack, summary, plan_msg, last, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    lines = (fleet_autopilot_summary_lines(summary) if args.autopilot is not None
             and stack.vehicle_plans else autopilot_summary_lines(summary)
             if args.autopilot is not None else summary_lines(summary))
    print("\n".join(lines), flush=True)
    bridge_ok = args.bridge is None or summary["bridge"]["success"]
    flown_ok = args.autopilot is None or summary["autopilot"]["finished"]
    return 0 if summary["match"] and bridge_ok and flown_ok else 1


def _stop_stack(args: argparse.Namespace, stack: _Stack) -> None:

    with procs.interrupts_deferred():  # a second Ctrl-C waits for it too, then exits 130
        procs.stop_all(stack.started)  # the bridge first commands RTL/LAND, then SITL goes
        for sitl in stack.sitls:
            sitl.stop()
            print(f"uavjam demo: ArduCopter SITL (pid {sitl.proc.pid}) stopped", flush=True)
        if stack.recorder is not None:
            counts = stack.recorder.close()
            print(f"uavjam demo: recorded {sum(counts.values())} messages on {len(counts)} "
                  f"topics to {args.bag}", flush=True)
        if stack.probe is not None:
            stack.probe.close()


def _check_autopilot_args(args: argparse.Namespace) -> None:

    if args.bridge is not None:
        raise UsageError("--bridge: not with --autopilot (the bridge then flies the plan)")
    if args.autopilot != "sitl":
        try:
            parse_url(args.autopilot)
        except LinkError as e:
            raise UsageError(f"--autopilot: must be sitl or a URL; {str(e).removeprefix('url: ')}"
                             ) from None
    if args.wind is not None:
        if args.autopilot != "sitl":
            raise UsageError("--wind: only with --autopilot sitl (the simulator's wind), not on "
                             f"{args.autopilot}")
        try:
            SimWind.parse(args.wind)
        except FlightOptionsError as e:
            raise UsageError(f"--{e}") from None
    if not 1.0 <= args.speedup <= 100.0:
        raise UsageError(f"--speedup: must be in 1..100, got {args.speedup:g}")
    if args.sitl_instance is not None and not 0 <= args.sitl_instance <= 99:
        raise UsageError(f"--sitl-instance: must be in 0..99, got {args.sitl_instance}")


def _start_sitl(args: argparse.Namespace, out: Path, instance: int | None = None,
                sysid: int | None = None, workdir: Path | None = None) -> Any:
    """The bundled ArduCopter SITL, its working dir and log in DIR/sitl (stopped by PID); a
    fleet's vehicle: its instance, system id and working dir."""

    workdir = workdir or out / "sitl"
    try:
        inst = instance if instance is not None else (
            args.sitl_instance if args.sitl_instance is not None else free_instance())
        s = Sitl(instance=inst, speedup=args.speedup, workdir=workdir, sysid=sysid).start()
    except SitlError as e:
        raise _Stop(str(e)) from None
    print(f"ArduCopter SITL: instance {inst} on {s.url}, speed-up {args.speedup:g}, pid "
          f"{s.proc.pid}{'' if sysid is None else f', system id {sysid}'}; log "
          f"{workdir / 'sitl.log'}", flush=True)
    return s


def _latest_status(probe: Any, plan_id: str, ns: str = "") -> Any:
    """A check for probe.wait_for: the bridge's (in namespace ns) latest UploadStatus of
    plan_id, or None."""

    def latest() -> Any:
        got = [m for m in probe.got(_status_key(ns)) if m.plan_id == plan_id]
        return got[-1] if got else None
    return latest


def _start_flight(probe: Any, started: list, plan_id: str, ready_s: float,
                  flight_s: float, ns: str = "") -> dict[str, Any]:
    """Once the bridge (in namespace ns) has exported plan_id, send its ~/fly_plan goal from
    a thread; the dict gets the FlyPlan result ("result") or why there is none ("error")."""
    from uavjam_msgs.action import FlyPlan  # ROS messages: only once ROS is set up

    try:
        probe.wait_for(_latest_status(probe, plan_id, ns), ready_s, "the mavlink_bridge's export")
    except TimeoutError as e:
        raise _Stop(f"the mavlink_bridge did not export plan {plan_id}: {e}") from None
    _check_alive(started)
    box: dict[str, Any] = {}
    action = convert.topic_in(ns, "mavlink_bridge/fly_plan")

    def send() -> None:
        try:
            box["result"] = probe.send_goal(FlyPlan, action, FlyPlan.Goal(plan_id=plan_id),
                                            flight_s + ready_s)
        except (TimeoutError, RuntimeError) as e:
            box["error"] = str(e)
    box["thread"] = threading.Thread(target=send, name=f"fly_plan-goal{ns}", daemon=True)
    box["thread"].start()
    return box


def _flight_result(flight: dict[str, Any], timeout_s: float) -> dict[str, Any]:
    """The FlyPlan result of the flight, and its flight.json figures."""
    flight["thread"].join(timeout_s)
    r = flight.get("result")
    if r is None:
        why = flight.get("error", f"no FlyPlan result within {timeout_s:g} s")
        return {"finished": False, "message": f"no flight result: {why}", "flight_dir": ""}
    from uavjam_msgs.action import FlyPlan  # ROS messages: only once ROS is set up

    files = list(r.flight_files)
    out: dict[str, Any] = {"finished": r.status == FlyPlan.Result.FINISHED,
                           "message": r.message, "flight_files": files,
                           "flight_dir": str(Path(files[0]).parent) if files else ""}
    fj = next((f for f in files if f.endswith("flight.json")), None)
    if fj is not None:
        rep = json.loads(Path(fj).read_text())
        out.update(planned=_figures(rep["planned"]), flown=_figures(rep["flown"]),
                   max_horizontal_error_m=rep["max_horizontal_error_m"],
                   setpoint_gaps=rep.get("setpoint_gaps", []))
    return out


def _flight_failed(probe: Any, plan_id: str, flight: dict[str, Any], ns: str = "") -> Any:
    """A check for _fly: the bridge's reason when the flight of plan_id ended unfinished (its
    FlyPlan result), or when the bridge refused or failed to export the plan."""
    from uavjam_msgs.action import FlyPlan  # ROS messages: only once ROS is set up

    who = f"the {ns + ' ' if ns else ''}mavlink_bridge"

    def why() -> str | None:
        r = flight.get("result")
        if r is not None and r.status != FlyPlan.Result.FINISHED:
            return f"{who}: {r.message}"
        if "error" in flight:
            return f"{who}'s ~/fly_plan: {flight['error']}"
        for m in probe.got(_status_key(ns)):
            if m.plan_id == plan_id and not m.success:
                return f"{who}: {m.message}"
        return None
    return why


def _first_failure(checks: list) -> Any:
    """One check for _fly of several bridges' checks: the first reason any gives."""
    return lambda: next((w for w in (c() for c in checks) if w), None)


def _status_key(ns: str) -> str:
    """The probe's key of the UploadStatus topic of the bridge in namespace ns."""
    return convert.topic_in(ns, UPLOAD_STATUS_TOPIC) if ns else UPLOAD_STATUS_TOPIC


def _figures(f: dict[str, Any] | None) -> dict[str, Any] | None:
    if f is None:  # no slot flown
        return None
    return {"expected_bps_hz": f["expected_bps_hz"], "worst_bps_hz": f["worst_bps_hz"],
            "at_candidates_bps_hz": [c["secrecy_bps_hz"] for c in f["at_candidates"]]}


def _bridge_result(probe: Any, started: list, plan_id: str, timeout_s: float) -> dict[str, Any]:
    """The mavlink_bridge's UploadStatus for the flown plan (export, and upload if a URL)."""
    try:
        msg = probe.wait_for(_latest_status(probe, plan_id), timeout_s,
                             "the mavlink_bridge's upload status")
    except TimeoutError as e:  # reported, not raised: the flight itself went fine
        return {"success": False, "message": f"no upload status: {e}"}
    return {"success": bool(msg.success), "message": msg.message, "url": msg.url,
            "item_count": int(msg.item_count), "duration_s": float(msg.duration_s),
            "exported_files": list(msg.exported_files)}


def _export(out: Path) -> list[str]:
    """Mission files of the flown plan (`uavjam export`, default settings); [] on failure."""

    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "export", str(out / "plan.json"),
                        "--out", str(out / "mission"), "--json"], capture_output=True, text=True,
                       timeout=300)
    if r.returncode != 0:
        print(f"uavjam demo: mission export failed: {r.stderr.strip()[-500:]}", flush=True)
        return []
    try:
        return [str(f) for f in json.loads(r.stdout.strip().splitlines()[-1]).get("files", [])]
    except (ValueError, IndexError, AttributeError):
        return []


def _scenario_keys() -> set[str]:

    return set(FIELD_NAMES)


def _planner_keys() -> set[str]:
    """What --set may name: the planner's parameters (the scenario keys among them)."""

    return {s.name for s in planner_specs()} | _scenario_keys()


def _float_keys() -> set[str]:

    return {s.name for s in planner_specs() if s.kind is float}


def _check_alive(started: list) -> None:
    for p in started:
        if not p.alive():
            tail = "\n".join(p.log_text().splitlines()[-15:])
            raise _Stop(f"{p.name} exited with status {p.popen.returncode}:\n{tail}")


def _other_plan_publishers(probe: Any) -> list[str]:
    """A second planner publishing plans on our topic (another stack on this domain), as a
    one-name list, or []. Other publishers (a plan sent by hand, which the UAV side refuses
    mid-flight) are no conflict."""
    infos = probe.node.get_publishers_info_by_topic("/" + PLAN_TOPIC)
    ours = "/" + NODE_NAME
    planners = [i for i in infos if f"{i.node_namespace.rstrip('/')}/{i.node_name}" == ours]
    return [ours] if len(planners) > 1 else []


def _check_alone(probe: Any, domain: int | None) -> None:
    """_Stop naming the cause when another stack publishes plans on this domain: each side's
    nodes would refuse the other's plans and the flight would never end."""
    if domain is None:
        return
    others = _other_plan_publishers(probe)
    if others:
        raise _Stop(f"another plan publisher ({', '.join(others)}) is on ROS domain {domain}: "
                    "a second stack (another uavjam demo?); give --domain-id N or another "
                    "ROS_DOMAIN_ID")


def _wait_plan(probe: Any, started: list, timeout_s: float, domain: int | None = None,
               topic: str = PLAN_TOPIC) -> Any:

    planner = diagnostic_name(NODE_NAME, Diag.PLANNER_TASK)
    deadline = time.monotonic() + timeout_s
    last_note = ""
    next_print = time.monotonic() + 2.0
    next_alone = time.monotonic()
    while time.monotonic() < deadline:
        if time.monotonic() >= next_alone:
            _check_alone(probe, domain)
            next_alone = time.monotonic() + 0.5
        plans = probe.got(topic)
        if plans:
            return plans[-1]
        _check_alive(started)
        for arr in reversed(probe.got(DIAGNOSTICS_TOPIC)):
            st = next((s for s in arr.status if s.name == planner), None)
            if st is None:
                continue
            kv = {k.key: k.value for k in st.values}
            lvl = st.level[0] if isinstance(st.level, bytes) else st.level
            if kv.get(Diag.LAST_SOLVE) == "failed":
                raise _Stop(f"the planner failed: {kv.get(Diag.LAST_SOLVE_MESSAGE, st.message)}")
            pre = Diag.PROGRESS
            note = (f"  solving: {kv.get(pre + 'start', '')} iteration {kv[pre + 'iteration']}, "
                    f"objective {kv.get(pre + 'objective_bps_hz', '?')} bit/s/Hz"
                    if pre + "iteration" in kv else f"  {st.message}")
            if note != last_note and time.monotonic() >= next_print and lvl < 2:
                print(note, flush=True)
                last_note, next_print = note, time.monotonic() + 2.0
            break
        time.sleep(0.1)
    raise _Stop(f"no plan after {timeout_s:g} s")


def _fly(probe: Any, started: list, n: int, slot_s: float, args: argparse.Namespace,
         wall_budget: float, failed: Any = None, domain: int | None = None,
         landed: Any = None) -> Any:
    """The monitor's last SecrecyStatus of the flight, printing the table meanwhile;
    `failed()` (the flight's end as a reason, or None) stops the wait early. Once `landed()`
    (every flight has its result), the monitor may still be catching up on slots it has
    received; the wait goes on while it makes progress and ends after MONITOR_STALL_S
    without a new slot (counted from the flight's end at the earliest)."""

    next_print = time.monotonic()
    printed_slot = -1
    wall_budget = max(60.0, wall_budget)
    deadline = time.monotonic() + wall_budget
    next_alone = time.monotonic()
    seen_slot, seen_at, told, landed_at = -1, time.monotonic(), False, 0.0
    while time.monotonic() < deadline:
        _check_alive(started)
        if time.monotonic() >= next_alone:
            _check_alone(probe, domain)
            next_alone = time.monotonic() + 0.5
        why = failed() if failed is not None else None
        if why:
            raise _Stop(why)
        sts = probe.got(SECRECY_TOPIC)
        if sts:
            last = sts[-1]
            done = last.slot >= n - 1
            if (time.monotonic() >= next_print or done) and last.slot != printed_slot:
                print(table_row(last), flush=True)
                printed_slot = last.slot
                next_print = time.monotonic() + args.print_period
            if done:
                return last
        slot = sts[-1].slot if sts else -1
        if slot != seen_slot:
            seen_slot, seen_at = slot, time.monotonic()
        if landed is not None and landed():
            if not told:  # the flight is over; what is left is the monitor's own backlog
                print(f"(the flight has ended; the monitor is at slot {slot + 1} of {n})",
                      flush=True)
                told, landed_at = True, time.monotonic()
            if time.monotonic() - max(seen_at, landed_at) > MONITOR_STALL_S:
                raise _Stop(f"the flight ended, but the secrecy monitor stopped at slot "
                            f"{slot + 1} of {n} ({MONITOR_STALL_S:g} s without a new slot)")
        time.sleep(0.02)
    raise _Stop(f"the flight did not end within {wall_budget:.0f} s")
