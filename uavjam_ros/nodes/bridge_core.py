"""The mavlink_bridge without ROS (``BridgeCore``): settings -> mission -> files -> upload,
the autopilot's positions -> UAV states, and, flying a plan (``fly_mode``), the flight's
telemetry on the slot clock -> UAV states and Alice's power (``FlownStates``).
``mavlink_bridge_node`` is its adapter."""
from __future__ import annotations

import json
import math
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import (EXIT_FAILURE, ExportError, FlightOptionsError, HomeError, Interrupted,
                      LinkError, MissionBuildError, SigningError, TransferError)
from ..mavlink import files, flight, geo, settings
from ..mavlink.fleet import GO_DELAY_S, Fleet, FleetFlight
from ..mavlink.mission import AUTOPILOTS, END_ACTIONS, Mission, build_mission
from ..mavlink.mission_protocol import transfer
from ..mavlink.report import flown_at
from ..mavlink.sitl import SimWind
from ..mavlink.transport import Link, Signing, Timeouts, parse_url
from ..planfile import Plan, check_constraints
from . import convert
from .convert import StateSample
from .params import ParamSpec, settings_type

NODE_NAME = "mavlink_bridge"
STATUS_TOPIC = convert.UPLOAD_STATUS_TOPIC
#: A fleet's bridges tell each other (std_msgs/String, JSON `fleet_event`) when their
#: vehicle is at its start and when it failed; one absolute topic for every namespace.
FLEET_TOPIC = "/uavjam/fleet_events"
DEFAULT_EXPORT_DIR = "~/.uavjam/missions"
FLY_MODES = ("none",) + flight.MODES
#: FlyPlan result status codes (uavjam_msgs/action/FlyPlan's constants, by the same names).
FINISHED, ABORTED_BY_VEHICLE, LINK_LOST, CANCELLED, REFUSED = range(5)
#: Plans kept ready to fly (exported, with their missions), latest last.
READY_PLANS = 16


def bridge_specs() -> list[ParamSpec]:
    d = settings.DEFAULTS
    return [
        ParamSpec("home_lat_deg", float(d["home_lat_deg"]), "Home (Alice) latitude, WGS84 [deg].",
                  -89.0, 89.0),
        ParamSpec("home_lon_deg", float(d["home_lon_deg"]),
                  "Home (Alice) longitude, WGS84 [deg].", -180.0, 180.0),
        ParamSpec("home_alt_m", float(d["home_alt_m"]), "Home altitude above mean sea level [m].",
                  -500.0, 10000.0),
        ParamSpec("autopilot", str(d["autopilot"]),
                  "Mission convention (ArduPilot: item 0 is home).",
                  choices=AUTOPILOTS),
        ParamSpec("end_action", str(d["end_action"]), "What the vehicle does after the plan.",
                  choices=END_ACTIONS),
        ParamSpec("tolerance_m", float(d["tolerance_m"]), "Slot merge tolerance [m].", 1e-4, 1e4),
        ParamSpec("servo_channel", int(d["servo_channel"]), "DO_SET_SERVO channel of the jammer.",
                  1, 32),
        ParamSpec("pwm_min_us", int(d["pwm_min_us"]), "PWM for 0 W [us].", 500, 2500),
        ParamSpec("pwm_max_us", int(d["pwm_max_us"]), "PWM for full-scale power [us].", 500, 2500),
        ParamSpec("power_full_scale_w", float(d["power_full_scale_w"]),
                  "Power at pwm_max_us [W]; <= 0: the scenario's peak UAV power.", -1.0, 1e6),
        ParamSpec("power_step_w", float(d["power_step_w"]),
                  "New servo item when the power changes by more [W]; < 0: 5 % of full scale.",
                  -1.0, 1e6),
        ParamSpec("max_items", int(d["max_items"]), "Refuse missions longer than this.", 8,
                  100000),
        ParamSpec("export_dir", "", f"Folder for the mission files ('' : {DEFAULT_EXPORT_DIR})."),
        ParamSpec("formats", "all", "Mission files to write (the power sidecar always).",
                  choices=("waypoints", "plan", "all")),
        ParamSpec("url", "",
                  "Autopilot link: udpout:HOST:PORT, udpin:HOST:PORT or tcp:HOST:PORT; '' : no "
                  "upload."),
        ParamSpec("signing_key_file", "",
                  "MAVLink 2 signing key file (32 bytes or 64 hex digits); '' : unsigned."),
        ParamSpec("clear_on_failure", True, "Clear the vehicle's mission after a failed upload."),
        ParamSpec("response_timeout_s", 1.5, "Mission protocol response timeout [s].", 0.01, 60.0),
        ParamSpec("retries", 5, "Mission protocol retries per step.", 0, 20),
        ParamSpec("heartbeat_timeout_s", 5.0, "Wait for the autopilot's heartbeat [s].", 0.1,
                  600.0),
        ParamSpec("relay_position", False,
                  "Publish the autopilot's GLOBAL_POSITION_INT on /uav/pose "
                  "(and /uav/state) in local metres."),
        ParamSpec("diagnostics_period_s", 1.0, "Period of /diagnostics [s].", 0.05, 3600.0),
        ParamSpec("fly_mode", "none", "Fly each plan on the autopilot at url (uavjam fly): "
                  "offboard (GUIDED setpoints) or mission (upload, AUTO); none: export/upload "
                  "only.",
                  choices=FLY_MODES),
        ParamSpec("flight_dir", "", "Folder for each flight's flight.csv/json/png, in "
                  "flight_<plan id>/ ('' : export_dir)."),
        ParamSpec("ready_timeout_s", 120.0, "Flying: wait this long for the autopilot to accept "
                  "arming [s].", 1.0, 3600.0),
        ParamSpec("link_timeout_s", 5.0, "Flying: no telemetry for this long is a lost link [s].",
                  0.1, 600.0),
        ParamSpec("catch_up_margin", 1.5, "Flying: the vehicle's speed limit (WPNAV_SPEED) over "
                  "the plan's largest speed, room to catch up when late.", 1.0, 5.0),
        ParamSpec("sim_wind", "", "Flying on a SITL: SIM_WIND_* set before arming, as "
                  "SPEED,FROM_DEG[,TURB] (m/s, the direction it comes from, m/s; uavjam fly "
                  "--wind); an autopilot without them refuses the flight; '' : leave it."),
        # issue 16 closed loop (flight.FlightOptions; 0 = off)
        ParamSpec("mission_late_s", 1.0, "Flying a mission: later than this at the next "
                  "waypoint, DO_CHANGE_SPEED to arrive on time [s]; 0: off.", 0.0, 600.0),
        ParamSpec("replan_error_m", 0.0, "Flying: replan the rest from the current state when "
                  "the error passes this [m]; 0: off.", 0.0, 10000.0),
        ParamSpec("replan_late_s", 0.0, "Flying: replan the rest when this late [s]; 0: off.",
                  0.0, 3600.0),
        ParamSpec("replan_solve_s", 60.0, "Flying: a replan's solve time limit [s].", 1.0,
                  3600.0),
        # issue 18 item 5: a fleet's bridges fly on one slot clock (FLEET_TOPIC)
        ParamSpec("vehicle_id", "", "In a fleet: this bridge's vehicle (its plans' ids end in "
                  "'.<vehicle_id>'); '' : one vehicle alone."),
        ParamSpec("fleet_vehicles", "", "In a fleet: every vehicle's id, comma-separated; the "
                  "bridges hold their vehicles at their starts until all are there, start slot "
                  "0 together and RTL together when one fails; '' : alone."),
    ]


#: The bridge's frozen settings, one field per row of bridge_specs().
BridgeSettings = settings_type("BridgeSettings", bridge_specs())
MISSION_KEYS = tuple(settings.DEFAULTS)
#: Changing these needs a new link.
LINK_KEYS = ("url", "signing_key_file", "response_timeout_s", "retries", "heartbeat_timeout_s")


def check_values(values: dict[str, Any]) -> str | None:
    """Cross-field check of a full parameter set: None if usable, else the reason."""
    try:
        settings.mission_options({k: values[k] for k in MISSION_KEYS})
    except (HomeError, MissionBuildError) as e:
        return str(e)
    if values["url"]:
        try:
            parse_url(values["url"])
        except LinkError as e:
            return str(e)
    if values["signing_key_file"]:
        try:
            Signing.from_key_file(os.path.expanduser(values["signing_key_file"]))
        except SigningError as e:
            return str(e)
    if values["relay_position"] and not values["url"]:
        return "relay_position: needs url (the link the autopilot's positions come in on)"
    if values["fly_mode"] != "none":
        if not values["url"]:
            return f"fly_mode: {values['fly_mode']} needs url (the autopilot to fly)"
        if values["relay_position"]:
            return "fly_mode: publishes the flown states itself; relay_position must be false"
        if values["end_action"] not in flight.END_ACTIONS:
            return f"end_action: a flight ends with rtl or land, got {values['end_action']}"
    if values["sim_wind"]:
        try:
            SimWind.parse(values["sim_wind"])
        except FlightOptionsError as e:
            return f"sim_{e}"
    if values["fleet_vehicles"] or values["vehicle_id"]:
        ids = fleet_ids(values)
        if values["vehicle_id"] not in ids:
            return (f"vehicle_id: {values['vehicle_id']!r} is not one of fleet_vehicles "
                    f"({values['fleet_vehicles']!r})")
        if len(set(ids)) != len(ids):
            return f"fleet_vehicles: an id is given twice in {values['fleet_vehicles']!r}"
    return None


def fleet_ids(values: dict[str, Any]) -> list[str]:
    """fleet_vehicles as a list ([] : a vehicle alone)."""
    return [v.strip() for v in values["fleet_vehicles"].split(",") if v.strip()]


def fleet_event_from_text(text: str) -> dict[str, Any]:
    """A FLEET_TOPIC message's JSON (fleet_event's keys); convert.MessageError if not one."""
    try:
        ev = json.loads(text)
    except ValueError:
        ev = None
    if not (isinstance(ev, dict) and all(isinstance(ev.get(k), str) and ev[k]
                                         for k in ("fleet", "vehicle", "event"))
            and ev["event"] in ("at_start", "failed")):
        raise convert.MessageError("data", f"not a fleet event: {text[:80]!r}")
    if ev["event"] == "at_start" and not (isinstance(ev.get("at_unix_s"), (int, float))
                                          and math.isfinite(ev["at_unix_s"])):
        raise convert.MessageError("at_unix_s", f"an at_start without a time: {text[:80]!r}")
    return ev


def fleet_event(fleet_id: str, event: str, vid: str, data: Any) -> dict[str, Any]:
    """A FLEET_TOPIC message: "at_start" (data: time.time() of the arrival) or "failed"
    (data: the reason) of vehicle vid in the fleet plan fleet_id."""
    return {"fleet": fleet_id, "event": event, "vehicle": vid,
            **({"at_unix_s": float(data)} if event == "at_start" else {"message": str(data)})}


@dataclass
class BridgeResult:
    """What handling one plan did (an UploadStatus message's fields, plus the report)."""

    plan_id: str
    url: str
    success: bool
    message: str
    item_count: int = 0
    duration_s: float = 0.0
    exported_files: list[str] = field(default_factory=list)
    report: dict[str, Any] = field(default_factory=dict)
    #: a flight's end: FINISHED ... REFUSED (None: an export/upload), flight.json's report
    status: int | None = None
    flight_report: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FlightFeedback:
    """After each slot of a flight: the slot that ended and the progress figures of the
    sample that ended it (``telemetry.Telemetry``): lateness behind the planned track, the
    horizontal error and the running expected secrecy of the slots flown."""

    slot: int
    lateness_s: float
    horizontal_error_m: float
    running_secrecy_bps_hz: float


def flight_status(res: flight.FlightResult) -> int:
    """A flight's FlyPlan status: finished, cancelled (the stop event), link lost, else
    aborted by the vehicle (refused arming, a mode change, a timeout)."""
    if res.exit_code == 0:
        return FINISHED
    if res.exit_code == 130:
        return CANCELLED
    if res.message.startswith("link to ") or "heartbeat" in res.message:
        return LINK_LOST
    return ABORTED_BY_VEHICLE


class BridgeCore:
    """The bridge without ROS: settings -> mission -> files -> upload; position relay."""

    def __init__(self, values: dict[str, Any], log: Callable[[str], None] = print) -> None:
        self.values = dict(values)
        self.log = log
        self.plans_handled = 0
        self.last: BridgeResult | None = None
        self.positions_relayed = 0
        self.last_position_xyz_m: np.ndarray | None = None
        self.last_heartbeat_s: float | None = None
        # flight clock for /uav/state: the active plan, its mission, when q0 was reached
        self.active_plan: Plan | None = None
        self.active_mission: Mission | None = None
        self.flight_t0_s: float | None = None
        self.slots_published = 0
        # fly_mode: the plan id in the air, the last flight's states, the ids flown
        self.flying_id: str | None = None
        self.flown: FlownStates | None = None
        self.flown_ids: set[str] = set()
        self.ready: dict[str, tuple[Plan, Mission]] = {}
        self._last_hold_s = -math.inf
        # a fleet (fleet_vehicles): the other bridges' events, the fleet in the air, and
        # where this bridge's own events go (the node's FLEET_TOPIC publisher)
        self.fleet_events: list[dict[str, Any]] = []
        self.fleet: Fleet | None = None
        self.fleet_id = ""
        self.announce: Callable[[dict[str, Any]], None] | None = None
        self._fleet_lock = threading.Lock()

    @property
    def home(self) -> geo.Home:
        v = self.values
        return geo.Home(float(v["home_lat_deg"]), float(v["home_lon_deg"]), float(v["home_alt_m"]))

    def export_dir(self) -> Path:
        return Path(os.path.expanduser(self.values["export_dir"] or DEFAULT_EXPORT_DIR))

    def timeouts(self) -> Timeouts:
        v = self.values
        return Timeouts(response_s=float(v["response_timeout_s"]), retries=int(v["retries"]),
                                 heartbeat_s=float(v["heartbeat_timeout_s"]))

    def signing(self) -> Signing | None:
        f = self.values["signing_key_file"]
        return Signing.from_key_file(os.path.expanduser(f)) if f else None

    def open_link(self, stop: threading.Event | None = None) -> Link:
        """A connected link to `url` (LinkError / TransferError when nobody answers,
        errors.Interrupted when `stop` is set meanwhile)."""
        link = Link(self.values["url"], signing=self.signing(), timeouts=self.timeouts())
        try:
            link.connect(stop=stop)
        except BaseException:
            link.close()
            raise
        return link

    # ---- plans -----------------------------------------------------------------------
    def handle_plan(self, plan: Plan, link_for: Callable[[], Link] | None = None) -> BridgeResult:
        """Build, export and (when a link is given) upload and verify one plan."""
        t0 = time.monotonic()
        pid = convert.plan_id_of(plan)
        url = self.values["url"]
        self.plans_handled += 1
        rep = check_constraints(plan.scenario, plan.q_xy_m, plan.source_power_w, plan.jam_power_w,
                                start_xy_m=convert.start_xy_of(plan))
        if not rep.ok:
            return self._done(BridgeResult(pid, url, False, f"plan {pid} refused: {rep}"), t0)
        try:
            opts = settings.mission_options({k: self.values[k] for k in MISSION_KEYS})
            mission = build_mission(plan, opts)
        except (HomeError, MissionBuildError) as e:
            return self._done(BridgeResult(pid, url, False, f"plan {pid}: {e}"), t0)
        fmts = files.FORMATS if self.values["formats"] == "all" else (self.values["formats"],)
        try:
            paths = files.export(plan, mission, self.export_dir(), fmts, f"uavjam_{pid}")
        except ExportError as e:
            return self._done(BridgeResult(pid, url, False, f"plan {pid}: {e}", len(mission.items),
                                           report=mission.report()), t0)
        res = BridgeResult(pid, url, True, f"exported {len(paths)} files", len(mission.items),
                           exported_files=[str(p) for p in paths], report=mission.report())
        self.active_plan, self.active_mission, self.flight_t0_s = plan, mission, None
        self.slots_published = 0
        if self.values["fly_mode"] != "none":
            self.ready.pop(pid, None)
            self.ready[pid] = (plan, mission)
            while len(self.ready) > READY_PLANS:
                self.ready.pop(next(iter(self.ready)))
            res.message += f"; ready to fly ({self.values['fly_mode']}, ~/fly_plan)"
            return self._done(res, t0)
        if not url or link_for is None:
            res.message += "; no url set, upload skipped"
            return self._done(res, t0)
        try:
            link = link_for()
            up = transfer(link, mission.items, autopilot=mission.options.autopilot,
                                   clear_on_failure=bool(self.values["clear_on_failure"]))
        except (LinkError, TransferError) as e:
            res.success, res.message = False, f"{res.message}; upload failed: {e}"
            return self._done(res, t0)
        res.success = up.success
        res.message = (f"{res.message}; {up.message} (upload {up.upload_s:.3f} s, read-back "
                       f"{up.verify_s:.3f} s)" if up.success else f"{res.message}; {up.message}")
        return self._done(res, t0)

    def _done(self, res: BridgeResult, t0: float) -> BridgeResult:
        res.duration_s = time.monotonic() - t0
        self.last = res
        self.log(("" if res.success else "FAILED: ") + res.message)
        return res

    # ---- relay -------------------------------------------------------------------------
    def on_mavlink(self, m: Any, now_s: float) -> tuple[np.ndarray, float] | None:
        """Digest one message from the autopilot; returns (xyz, yaw) for GLOBAL_POSITION_INT."""
        t = m.get_type()
        if t == "HEARTBEAT":
            self.last_heartbeat_s = now_s
            return None
        if t == "MISSION_ITEM_REACHED" and self.active_mission is not None:
            start_seq = self.active_mission.waypoint_slots[0][0]
            if int(m.seq) == start_seq and self.flight_t0_s is None:
                self.flight_t0_s = now_s  # at q0: the plan's t = 0
            return None
        if t != "GLOBAL_POSITION_INT":
            return None
        x, y, z = geo.relative_to_local(int(m.lat), int(m.lon), m.relative_alt / 1000.0, self.home)
        # hdg: centidegrees clockwise from north (65535: unknown); ENU yaw is from east, CCW
        yaw = 0.0 if m.hdg == 65535 else math.radians(90.0 - m.hdg / 100.0)
        self.positions_relayed += 1
        self.last_position_xyz_m = np.array([x, y, z])
        return self.last_position_xyz_m, yaw

    def due_states(self, now_s: float) -> list[StateSample]:
        """UavState samples for every slot end passed since the last call (flight clock from
        the moment the vehicle reached q0), or a holding sample when not flying."""
        plan, pos = self.active_plan, self.last_position_xyz_m
        if plan is None or pos is None:
            return []
        pid = convert.plan_id_of(plan)
        if self.flight_t0_s is None:
            return [StateSample(0, 0.0, pos, 0.0, 0.0, pid, False, True, wall_s=now_s)]
        n_due = min(int((now_s - self.flight_t0_s) / plan.slot_s), plan.n_slots)
        out = []
        while self.slots_published < n_due:
            k = self.slots_published
            self.slots_published += 1
            out.append(StateSample(k, float((k + 1) * plan.slot_s), pos,
                                   float(plan.source_power_w[k]),
                                   float(plan.jam_power_w[k]), pid,
                                   self.slots_published == plan.n_slots,
                                   False, wall_s=now_s))
        return out

    # ---- flying ------------------------------------------------------------------------
    def flight_options(self) -> flight.FlightOptions:
        v = self.values
        return flight.FlightOptions(mode=v["fly_mode"], end_action=v["end_action"],
                                    connect_timeout_s=float(v["heartbeat_timeout_s"]),
                                    ready_timeout_s=float(v["ready_timeout_s"]),
                                    link_timeout_s=float(v["link_timeout_s"]),
                                    catch_up_margin=float(v["catch_up_margin"]),
                                    mission_late_s=float(v["mission_late_s"]),
                                    replan_error_m=float(v["replan_error_m"]),
                                    replan_late_s=float(v["replan_late_s"]),
                                    replan_solve_s=float(v["replan_solve_s"]),
                                    wind=SimWind.parse(v["sim_wind"]) if v["sim_wind"] else None)

    def flight_out_dir(self, plan_id: str) -> Path:
        base = self.values["flight_dir"]
        folder = Path(os.path.expanduser(base)) if base else self.export_dir()
        return folder / f"flight_{plan_id}"

    def refusal(self, plan_id: str) -> str | None:
        """Why a FlyPlan goal for `plan_id` ('' : the latest plan) is refused, or None."""
        if self.values["fly_mode"] == "none":
            return "fly_mode is none: set it to offboard or mission to fly plans"
        pid = plan_id or (next(reversed(self.ready)) if self.ready else "")
        if not pid:
            return "no plan received yet"
        if self.flying_id is not None:
            return f"plan {pid} refused: flying plan {self.flying_id}; send it after the flight"
        if pid in self.flown_ids:
            return f"plan {pid} refused: already flown"
        if pid not in self.ready:
            return f"plan {pid} refused: not a plan this bridge received and exported"
        return None

    def ready_plan(self, plan_id: str) -> Plan:
        """The plan a goal names ('' : the latest), made the active one (refusal() first)."""
        pid = plan_id or next(reversed(self.ready))
        self.active_plan, self.active_mission = self.ready[pid]
        return self.active_plan

    def new_link(self) -> Link:
        """A link to `url`, not yet connected (fly() connects it)."""
        return Link(self.values["url"], signing=self.signing(), timeouts=self.timeouts())

    def no_link(self, plan: Plan, e: Exception) -> BridgeResult:
        """The FlyPlan result of a flight whose link could not even be opened (LINK_LOST)."""
        why = str(e).removeprefix("url: ")
        self.flying_id = None  # claimed, never flown: the next goal may fly it
        self.log(f"FAILED: {why}")
        return BridgeResult(convert.plan_id_of(plan), self.values["url"], False,
                            f"{why} (exit 1)", status=LINK_LOST)

    # ---- a fleet: one slot clock for every bridge (issue 18 item 5) ----------------------
    def on_fleet_event(self, ev: dict[str, Any]) -> None:
        """Another bridge's FLEET_TOPIC event: kept (a flight that starts later replays it),
        and passed to the fleet in the air when it is that fleet's."""
        if not isinstance(ev, dict) or ev.get("vehicle") == self.values["vehicle_id"]:
            return
        with self._fleet_lock:
            self.fleet_events = (self.fleet_events + [ev])[-64:]
            fleet = self.fleet if ev.get("fleet") == self.fleet_id else None
        if fleet is not None:
            _apply_fleet_event(fleet, ev)

    def fleet_for(self, plan_id: str, stop: Any) -> tuple[Fleet | None, Any]:
        """(the Fleet of a fleet bridge's flight of plan_id, the flight's stop with the
        fleet's), or (None, stop) for a vehicle alone. The other bridges' events of that
        fleet seen so far are replayed into it."""
        ids, vid = fleet_ids(self.values), self.values["vehicle_id"]
        if not ids:
            return None, stop
        fleet_id = plan_id.removesuffix(f".{vid}")

        def announce(event: str, v: str, data: Any) -> None:
            if self.announce is not None:
                self.announce(fleet_event(fleet_id, event, v, data))
        fleet = Fleet(ids, self.log, announce, GO_DELAY_S)
        with self._fleet_lock:
            self.fleet, self.fleet_id = fleet, fleet_id
            seen = [e for e in self.fleet_events if e.get("fleet") == fleet_id]
        for ev in seen:
            _apply_fleet_event(fleet, ev)
        self.log(f"fleet {fleet_id}: {vid} of {', '.join(ids)}; holding at the start until "
                 "every vehicle is at its own")
        return fleet, _Stop(stop, fleet.stop) if stop is not None else fleet.stop

    def fly_plan(self, plan: Plan, link: Link,
                 emit: Callable[[tuple[np.ndarray, float] | None, list[StateSample], list[float]],
                                None],
                 now: Callable[[], float], stop: Any = None,
                 feedback: Callable[[FlightFeedback], None] | None = None) -> BridgeResult:
        """Fly an exported plan (handle_plan first) with flight.fly over `link` (it closes
        it). `emit(pose, states, alice_powers)` gets every position message's (xyz, yaw),
        the slot states due (holding ones at 2 Hz before the slot clock and after the
        flight) and Alice's powers; at the end (pose None) the rest. Returns the flight's
        FlyPlan result; `feedback` gets a FlightFeedback after every slot."""
        pid = convert.plan_id_of(plan)
        fs = FlownStates(plan)
        self.flown, self.flying_id = fs, pid
        self.flown_ids.add(pid)
        link.on_message = None  # the flight reads every message itself
        out = self.flight_out_dir(pid)
        self.log(f"flying plan {pid} ({self.values['fly_mode']}); flight files in {out}")

        def on_sample(s: flight.Telemetry) -> None:
            t = now()
            self.last_position_xyz_m = s.xyz_m
            states, alice = fs.on_sample(s, t)
            if feedback is not None and states:  # the flight's own progress figures
                feedback(FlightFeedback(states[-1].slot, s.lateness_s, s.error_m,
                                        s.flown_secrecy_bps_hz))
            if s.t_s is None or fs.last is not None and fs.last.finished:
                states = states + self._hold(fs.holding(t), t)
            emit((s.xyz_m, s.yaw_rad), states, alice)

        res = None
        fleet, stop = self.fleet_for(pid, stop)
        make = {} if fleet is None else {"make": partial(FleetFlight, fleet,
                                                         self.values["vehicle_id"])}
        try:
            res = flight.fly(plan, self.active_mission, self.values["url"], out,
                             self.flight_options(), progress=self.log, on_sample=on_sample,
                             stop=stop, link=link, **make)
        finally:  # also when fly() raised: Alice's power goes to 0
            emit(None, *fs.finish(res is not None and res.exit_code == 0, now()))
            self.flying_id = None
            if fleet is not None:
                res = self._fleet_end(fleet, res)
        return self.flight_result(pid, res)

    def _fleet_end(self, fleet: Fleet, res: flight.FlightResult | None
                   ) -> flight.FlightResult | None:
        """A fleet flight's end: this vehicle's failure (or cancel) goes to the others; a
        flight ended by another vehicle's failure says so."""
        vid = self.values["vehicle_id"]
        with self._fleet_lock:
            self.fleet = None
        # this bridge's own vehicle: announced even when it failed before its FleetFlight
        # was made (a link that never came up), so no other vehicle waits at its start
        if res is None:  # fly() raised (logged by the worker)
            fleet.fail(vid, "its flight ended in an error", own=True)
            return res
        if res.exit_code == 0:
            return res
        other = fleet.failed is not None and fleet.failed[0] != vid
        if not other:
            fleet.fail(vid, res.message, own=True)
            return res
        why = f"fleet: {fleet.failed[0]} failed ({fleet.failed[1]}); {vid} sent to RTL"
        return flight.FlightResult(EXIT_FAILURE, why, res.report, res.out_dir)  # not a cancel

    def hold_states(self, now_s: float) -> list[StateSample]:
        """fly_mode between flights: a holding state (2 Hz) at the autopilot's position."""
        pos = self.last_position_xyz_m
        if self.flying_id is not None or pos is None:
            return []
        s = self.flown.holding(now_s) if self.flown is not None else idle_state(pos, now_s)
        s.xyz_m = np.asarray(pos, float).copy()
        return self._hold(s, now_s)

    def _hold(self, s: StateSample, now_s: float) -> list[StateSample]:
        if now_s - self._last_hold_s < 0.5:
            return []
        self._last_hold_s = now_s
        return [s]

    def flight_result(self, plan_id: str, res: flight.FlightResult) -> BridgeResult:
        """A flight's end (the FlyPlan result): its status, success when it finished, the
        files it wrote and flight.json's figures in `report`."""
        names = ("flight.csv", "flight.json", "flight.png")
        out = [str(res.out_dir / n) for n in names if (res.out_dir / n).exists()]
        r = BridgeResult(plan_id, self.values["url"], res.exit_code == 0,
                         f"{res.message} (exit {res.exit_code})",
                         self.last.item_count if self.last else 0, exported_files=out,
                         report=self.last.report if self.last else {},
                         status=flight_status(res), flight_report=res.report or {})
        self.last = r
        self.log(("" if r.success else "FAILED: ") + r.message)
        return r

    def diagnostic(self, now_s: float) -> tuple[int, str, dict[str, str]]:
        """(level 0 OK / 1 WARN / 2 ERROR, message, key values)."""
        kv = {"plans_handled": str(self.plans_handled), "url": self.values["url"] or "(none)",
              "export_dir": str(self.export_dir()),
              "positions_relayed": str(self.positions_relayed)}
        level, msg = 0, "waiting for a plan"
        if self.values["url"]:
            age = None if self.last_heartbeat_s is None else now_s - self.last_heartbeat_s
            kv["heartbeat_age_s"] = "never" if age is None else f"{age:.1f}"
            if age is None or age > 3.0:
                level, msg = 1, "no autopilot heartbeat"
        if self.last is not None:
            r = self.last
            kv.update(plan_id=r.plan_id, success=str(r.success), item_count=str(r.item_count),
                      duration_s=f"{r.duration_s:.3f}", last_message=r.message)
            for k in ("worst_deviation_m", "tolerance_m", "waypoints", "servo_events"):
                if k in r.report:
                    kv[k] = f"{r.report[k]:.6g}" if isinstance(r.report[k],
                                                               float) else str(r.report[k])
            if not r.success:
                level, msg = 2, "last plan failed: " + r.message
            elif level == 0:
                msg = "last plan " + ("uploaded and verified" if self.values["url"]
                                      else "exported")
        fs, pid = self.flown, self.flying_id
        if pid is not None and fs is not None:  # the flight reads the link, not the relay
            level, msg = 0, f"flying plan {pid}: {fs.next_slot}/{fs.plan.n_slots} slots"
            kv.update(flying=pid, slots_flown=str(fs.next_slot))
        return level, msg, kv


# ---- the worker thread: the only user of the link -------------------------------------------
@dataclass
class FlyJob:
    """A FlyPlan goal for the worker: the plan, the goal's feedback and cancel."""

    plan: Plan
    feedback: Callable[[FlightFeedback], None] | None = None
    cancel: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    result: BridgeResult | None = None


@dataclass
class BridgeOutputs:
    """What the worker hands to the node, on the worker thread: an UploadStatus, a pose
    (xyz, yaw), `emit(pose, states, alice_powers)`, a diagnostics update, log lines."""

    status: Callable[[BridgeResult], None]
    pose: Callable[[np.ndarray, float], None]
    emit: Callable[[Any, list[StateSample], list[float]], None]
    diagnostics: Callable[[], None]
    warn: Callable[[str], None] = print
    error: Callable[[str], None] = print


def _apply_fleet_event(fleet: Fleet, ev: dict[str, Any]) -> None:
    """Another bridge's vehicle at its start, or failed, into this bridge's Fleet."""
    vid = str(ev.get("vehicle", ""))
    if ev.get("event") == "at_start":
        fleet.arrived(vid, float(ev["at_unix_s"]))
    elif ev.get("event") == "failed":
        fleet.fail(vid, str(ev.get("message", "failed")))


class _Stop:
    """flight.fly's stop event: the worker's stop or the goal's cancel."""

    def __init__(self, *events: threading.Event) -> None:
        self.events = events

    def is_set(self) -> bool:
        return any(e.is_set() for e in self.events)


class BridgeWorker:
    """The bridge's one thread on the MAVLink link: handles plans (latest first), flies
    FlyPlan jobs and, between them, pumps the link for the relay (a lost link is retried
    every RETRY_S). A parameter change swaps `core.values` (one reference) and sets
    `relink` when the link must be opened anew."""

    RETRY_S = 2.0

    def __init__(self, core: BridgeCore, out: BridgeOutputs,
                 now: Callable[[], float] = time.monotonic) -> None:
        self.core, self.out, self.now = core, out, now
        self.lock = threading.Lock()  # a goal's refusal check and claim
        self.relink = threading.Event()
        self.stop = threading.Event()
        self._plans: "queue.Queue[Plan]" = queue.Queue(maxsize=1)
        self._flights: "queue.Queue[FlyJob]" = queue.Queue()
        self._link: Link | None = None
        self._retry_s = 0.0
        self._link_error = ""
        self._last_hold_s = 0.0
        self._thread = threading.Thread(target=self._work, name="mavlink", daemon=True)

    def start(self) -> "BridgeWorker":
        self._thread.start()
        return self

    def close(self, timeout_s: float = 15.0) -> None:
        self.stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s)
        self._drop_link()

    # ---- from the node's callbacks ---------------------------------------------------------
    def offer_plan(self, plan: Plan) -> BridgeResult | None:
        """Queue a received plan (the latest wins); a refusal to publish, or None."""
        pid = convert.plan_id_of(plan)
        if pid in self.core.flown_ids:  # a repeat of a plan flown or in the air: no news
            self.core.log(f"plan {pid} ignored: already flown")
            return None
        if self.core.flying_id is not None:
            why = (f"plan {pid} refused: flying plan {self.core.flying_id}; send it after the "
                   "flight")
            self.out.warn(why)
            return BridgeResult(pid, self.core.values["url"], False, why)
        try:  # latest plan wins: drop a queued one that has not started
            self._plans.get_nowait()
        except queue.Empty:
            pass
        self._plans.put_nowait(plan)
        return None

    def claim(self, plan_id: str) -> tuple[Plan | None, str | None]:
        """(the plan a FlyPlan goal flies, None) or (None, why it is refused); a claimed plan
        refuses every goal after it until its flight ends."""
        with self.lock:
            why = self.core.refusal(plan_id)
            if why is not None:
                return None, why
            plan = self.core.ready_plan(plan_id)
            self.core.flying_id = convert.plan_id_of(plan)
            return plan, None

    def fly(self, job: FlyJob) -> FlyJob:
        self._flights.put(job)
        return job

    # ---- the thread -------------------------------------------------------------------------
    def _work(self) -> None:
        while not self.stop.is_set():
            try:
                plan = self._plans.get(timeout=0.02)
            except queue.Empty:
                plan = None
            try:
                job = None if plan is not None else self._flights.get_nowait()
            except queue.Empty:
                job = None
            if self.relink.is_set():
                self.relink.clear()
                self._drop_link()
            try:
                self._step(plan, job)
            except Interrupted:  # closing: a wait for the autopilot ended by the stop
                self._drop_link()
            except Exception as e:  # keep the node alive; report why
                self.out.error(f"bridge worker: {type(e).__name__}: {e}")
                self._drop_link()
            finally:
                if job is not None and not job.done.is_set():
                    self.core.flying_id = None
                    job.done.set()

    def _step(self, plan: Plan | None, job: FlyJob | None) -> None:
        v = self.core.values
        flying = v["fly_mode"] != "none"
        if plan is not None:
            res = self.core.handle_plan(plan, self._ensure_link)
            if not (v["relay_position"] or flying) or not res.success:
                self._drop_link()  # reconnect next time: fresh ids, no stale state
            self.out.status(res)
        elif job is not None:
            self._fly(job)
        elif v["url"] and (v["relay_position"] or flying):
            self._pump()
        self._publish_states()

    def _ensure_link(self) -> Link:
        if self._link is None:
            self._link = self.core.open_link(self.stop)
            self._link.on_message = self._on_mavlink
            self._link_error = ""
        return self._link

    def _drop_link(self) -> None:
        if self._link is not None:
            self._link.close()
            self._link = None

    def _pump(self) -> None:
        now = self.now()
        if self._link is None:
            if now < self._retry_s:
                return
            try:
                self._ensure_link()
            except Interrupted:
                return  # closing
            except (LinkError, TransferError) as e:
                if str(e) != self._link_error:
                    self.out.warn(f"relay: {e}; retrying")
                    self._link_error = str(e)
                self._retry_s = now + self.RETRY_S
                return
        try:
            self._link.recv((), 0.05)  # every message goes to _on_mavlink
        except TransferError as e:
            self.out.warn(f"relay: {e}")
            self._drop_link()

    def _on_mavlink(self, m: Any) -> None:
        out = self.core.on_mavlink(m, self.now())
        if out is not None and (self.core.values["relay_position"]
                                or self.core.values["fly_mode"] != "none"):
            self.out.pose(*out)

    def _fly(self, job: FlyJob) -> None:
        link, self._link = self._link, None  # fly() owns and closes it
        try:
            if link is None:
                try:
                    link = self.core.new_link()
                except (LinkError, TransferError) as e:  # a closed port: the goal says why
                    job.result = self.core.no_link(job.plan, e)
                    return
            job.result = self.core.fly_plan(job.plan, link, self.out.emit, self.now,
                                            _Stop(self.stop, job.cancel), job.feedback)
        finally:
            job.done.set()
            self.out.diagnostics()

    def _publish_states(self) -> None:
        if self.core.values["fly_mode"] != "none":
            self.out.emit(None, self.core.hold_states(self.now()), [])
            return
        if not self.core.values["relay_position"]:
            return
        now = self.now()
        states = self.core.due_states(now)
        if states and states[0].holding and self._last_hold_s > now - 0.5:
            return  # holding: 2 Hz is enough
        self.out.emit(None, states, [])
        if any(s.holding for s in states):
            self._last_hold_s = now


# ---- flying: the slot clock -> UAV states ----------------------------------------------------
def idle_state(xyz_m: np.ndarray, wall_s: float) -> StateSample:
    """/uav/state before any flight (as sim_uav holds before its first plan)."""
    return StateSample(0, 0.0, np.asarray(xyz_m, float).copy(), 0.0, 0.0, "", False, True,
                       wall_s=wall_s)


class FlownStates:
    """A flight's telemetry (``flight.Telemetry``, in order) -> the UavState of every slot and
    Alice's scheduled power, on the slot clock of ``flight.fly``.

    Slot n's state goes out once a sample reaches its end t = (n + 1) slot_s: the flown
    position at that time and the jamming power the autopilot output at mid-slot, exactly
    ``report.flown_at`` of the flight.csv rows (so the monitor's flight averages equal
    flight.json's flown figures); Alice's power is the plan's ``P_a[n]``. Alice's power goes
    out at each slot's start, then 0.0 once the schedule has ended or the flight stopped.
    """

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.plan_id = convert.plan_id_of(plan)
        self.T_s = plan.n_slots * plan.slot_s
        self._rows: list[tuple[float, ...]] = []  # the window the next slot needs
        self.next_slot = 0
        self.next_alice = 0
        self.alice_ended = False
        self.last: StateSample | None = None
        self.xyz_m: np.ndarray | None = None

    def on_sample(self, s: flight.Telemetry, wall_s: float) -> tuple[list[StateSample],
                                                                     list[float]]:
        """(states of the slots that ended, Alice's powers to publish, in order)."""
        self.xyz_m = np.asarray(s.xyz_m, float)
        if s.t_s is None or self.alice_ended and self.next_slot >= self.plan.n_slots:
            return [], []
        t = float(s.t_s)
        self._rows.append((t, *map(float, s.xyz_m), float(s.jam_power_w), float(s.source_power_w)))
        n_due = int(np.searchsorted(self.plan.t_s, t, side="right"))  # slots with t_end <= t
        states = self._states(n_due, wall_s)
        return states, self._alice(t)

    def finish(self, finished: bool, wall_s: float) -> tuple[list[StateSample], list[float]]:
        """At the flight's end: a finished flight scores the slots left (the rows it has:
        np.interp holds the last), an aborted one does not; Alice's power goes to 0."""
        states = self._states(self.plan.n_slots, wall_s) if finished and self._rows else []
        alice = [] if self.alice_ended else [0.0]
        self.alice_ended = True
        return states, alice

    def holding(self, wall_s: float) -> StateSample:
        """/uav/state while not flying: before the slot clock as before any flight; after the
        last slot its state, holding, at the vehicle's position now."""
        xyz = self.xyz_m if self.xyz_m is not None else np.zeros(3)
        if self.last is None or not self.last.finished:
            return idle_state(xyz, wall_s)
        s = self.last
        return StateSample(s.slot, s.t_s, xyz.copy(), s.source_power_w, s.jam_power_w, s.plan_id,
                           True, True, wall_s=wall_s)

    def _states(self, n_due: int, wall_s: float) -> list[StateSample]:
        plan, n_due = self.plan, min(n_due, self.plan.n_slots)
        if n_due <= self.next_slot:
            return []
        slots = np.arange(self.next_slot, n_due)
        rows = np.array(self._rows, float)
        q, pu = flown_at(plan, rows, slots)
        out = [StateSample(int(k), float(plan.t_s[k]), q[i].copy(), float(plan.source_power_w[k]),
                           float(pu[i]), self.plan_id, int(k) == plan.n_slots - 1, False,
                           wall_s=wall_s) for i, k in enumerate(slots)]
        self.next_slot = n_due
        self.last = out[-1]
        # keep the last row at or before the next slot's middle, and all after it
        mid = (self.next_slot + 0.5) * plan.slot_s
        i = int(np.searchsorted(rows[:, 0], mid, side="right")) - 1
        self._rows = self._rows[max(i, 0):]
        return out

    def _alice(self, t: float) -> list[float]:
        plan = self.plan
        if self.alice_ended:
            return []
        started = min(int(math.floor(t / plan.slot_s)) + 1, plan.n_slots) if t >= 0 else 0
        out = [float(plan.source_power_w[k]) for k in range(self.next_alice, started)]
        self.next_alice = max(self.next_alice, started)
        if t >= self.T_s:
            out.append(0.0)
            self.alice_ended = True
        return out
