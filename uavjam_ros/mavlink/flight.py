"""Fly a plan on an ArduPilot autopilot over MAVLink, and log what was flown (issue 10).

No ROS: `uavjam fly` calls `fly()`, and so does the mavlink_bridge node (it passes `on_sample`,
called with every position message as a `telemetry.Telemetry`, and a `stop` event). Two modes:

- `mission`: upload and verify the mission of `mission.build_mission` (items, servo and
  speed commands), take off in GUIDED, switch to AUTO;
- `offboard`: take off in GUIDED, go to q0, then stream position + velocity setpoints along
  the plan on the slot clock, and command the jammer (DO_SET_SERVO) slot by slot
  (`offboard.Offboard`).

The sequence (`Flight.run`) is configure, arm, take off, fly the mode, end; each step is one
method, the place for its checks. The slot clock starts when the UAV leaves q0, and runs on
the autopilot's `time_boot_ms`, so a SITL speed-up changes nothing. Telemetry
(GLOBAL_POSITION_INT, SERVO_OUTPUT_RAW) becomes flight.csv rows (`report`).
"""
from __future__ import annotations

import math
import shutil
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import (EXIT_FAILURE, EXIT_INPUT, EXIT_INTERRUPTED, FlightError,
                      FlightOptionsError, HomeTooFar, InputError, Interrupted, LinkError,
                      LinkLost, TransferError, UsageError, VehicleAborted)
from . import geo
from . import mission as mm
from . import report
from .action import Action
from .closedloop import ClosedLoop, LoopSettings
from .mission import Mission
from .mission_protocol import transfer
from .offboard import Offboard
from .param import Param
from .report import CsvWriter, FlightProgress, flight_report, row_text, wind_summary
from .sitl import SimWind, set_sim_wind
from .telemetry import SlotClock, Telemetry, TelemetryReader
from .track import plan_limits, slot_at
from .transport import Link, Timeouts, mavlink
from ..outpath import check_output_dir
from ..planfile import Plan

MODES = ("offboard", "mission")
END_ACTIONS = ("rtl", "land")


@dataclass(frozen=True)
class FlightOptions:
    mode: str = "offboard"
    end_action: str = "rtl"
    #: Wall-clock limit for the autopilot's first heartbeat.
    connect_timeout_s: float = 5.0
    #: Wall-clock limit for the autopilot to accept arming (GPS lock, EKF...).
    ready_timeout_s: float = 120.0
    #: No telemetry for this long (wall clock) mid-flight: the link is lost.
    link_timeout_s: float = 5.0
    #: Telemetry rate asked of the autopilot (its own clock), Hz.
    telemetry_hz: float = 10.0
    #: q0 counts as reached within this horizontal distance and below this speed.
    arrive_m: float = 1.0
    arrive_speed_mps: float = 0.3
    #: Setpoints lead the slot clock by this (autopilot seconds): the controller's lag.
    lead_s: float = 0.1
    #: Mission mode: stop waiting for the last waypoint this long after T (autopilot time).
    overrun_s: float = 60.0
    #: The plan's home must be within this of the vehicle's reported position (metres).
    home_limit_m: float = 1000.0
    #: The --out folder needs this much free space before arming (bytes).
    out_min_free_bytes: int = 50_000_000
    #: The vehicle's speed limit (WPNAV_SPEED) is this times the plan's fastest segment
    #: (at least 10 m/s): room to catch up when late (MODEL.md section 9).
    catch_up_margin: float = 1.5
    #: Simulated wind set before arming (SITL only; `sitl.SimWind`), None: leave it.
    wind: SimWind | None = None
    #: The vehicle's lean-angle limit (ANGLE_MAX), degrees, set for the flight as an operator
    #: sets it for wind; 0: leave the vehicle's (ArduCopter: 30 deg).
    angle_max_deg: float = 0.0
    #: Gusts that never allow arrive_m: q0 counts as reached after arrive_near_s autopilot
    #: seconds within arrive_near_m (best effort, with a one-line note).
    arrive_near_m: float = 5.0
    arrive_near_s: float = 10.0
    #: Mission mode: later than this (s) at the next waypoint's schedule, DO_CHANGE_SPEED to
    #: the speed that arrives on time (at most the speed limit); 0: off.
    mission_late_s: float = 1.0
    #: The closed loop (closedloop.LoopSettings): replan past these (0: off), the solve's
    #: wall-clock limit, at most this many replans.
    #: Rehearse a lag: (slot-clock start s, duration s) during which offboard holds the
    #: vehicle where it is (a 10 s brake, to try the closed loop); None: no hold.
    hold: tuple[float, float] | None = None
    replan_error_m: float = 0.0
    replan_late_s: float = 0.0
    replan_solve_s: float = 60.0
    max_replans: int = 2

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise FlightOptionsError(f"mode: must be offboard or mission, got {self.mode!r}")
        if self.end_action not in END_ACTIONS:
            raise FlightOptionsError(f"end: must be rtl or land, got {self.end_action!r}")
        if not self.catch_up_margin >= 1.0 or not math.isfinite(self.catch_up_margin):
            raise FlightOptionsError(f"catch_up_margin: must be a number >= 1, got "
                                     f"{self.catch_up_margin!r}")
        if not (self.angle_max_deg == 0 or 10 <= self.angle_max_deg <= 80):
            raise FlightOptionsError(f"angle_max_deg: must be 0 (leave it) or 10..80, got "
                                     f"{self.angle_max_deg!r}")
        for k in ("arrive_near_m", "arrive_near_s", "mission_late_s", "replan_error_m",
                  "replan_late_s", "replan_solve_s"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < math.inf:
                raise FlightOptionsError(f"{k}: must be a finite number >= 0, got {v!r}")
        if self.hold is not None and not (len(self.hold) == 2 and all(
                math.isfinite(x) and x >= 0 for x in self.hold)):
            raise FlightOptionsError(f"hold: expected START_S,DURATION_S >= 0, got {self.hold!r}")
        if isinstance(self.max_replans, bool) or not isinstance(self.max_replans, int) \
                or self.max_replans < 0:
            raise FlightOptionsError(f"max_replans: must be a whole number >= 0, got "
                                     f"{self.max_replans!r}")

    @property
    def loop(self) -> LoopSettings:
        return LoopSettings(self.replan_error_m, self.replan_late_s, self.replan_solve_s,
                            self.max_replans)


@dataclass
class FlightResult:
    exit_code: int
    message: str
    report: dict[str, Any] | None
    out_dir: Path


class Flight:
    """One flight over a connected link. `run()` raises FlightError, LinkLost, Interrupted or
    KeyboardInterrupt; `end()` commands the end action."""

    def __init__(self, plan: Plan, mission: Mission, link: Link, out_dir: Path,
                 opts: FlightOptions, progress: Callable[[str], None] | None = None,
                 on_sample: Callable[[Telemetry], None] | None = None,
                 stop: threading.Event | None = None):
        self.plan, self.mission, self.link, self.opts = plan, mission, link, opts
        self.on_sample = on_sample
        self.out_dir = Path(out_dir)
        self.progress = progress or (lambda s: sys.stderr.write(s + "\n"))
        self.code = mission.power_code or mm.PowerCode.of(mission.options,
                                                          mission.power_full_scale_w)
        self.ch = mission.options.servo_channel
        self.rx = TelemetryReader(link, mission.home, self.ch, opts.link_timeout_s, stop,
                                  self.progress)
        self.st = self.rx.st
        self.action = Action(self.rx, self.progress)
        self.param = Param(self.rx)
        self.offboard = Offboard(self.rx, self.action, mission.home, self.progress)
        self.clock = SlotClock(self.rx)
        #: The closed loop; its schedule is the plan in force (the plan, or a replanned one).
        self.loop = ClosedLoop(plan, opts.loop, self.progress)
        self.v_limit_mps = 0.0
        self.notes: list[str] = []
        #: (slot clock s, ground speed m/s) of each catch-up DO_CHANGE_SPEED (mission mode).
        self.speed_commands: list[tuple[float, float]] = []
        self.rows: list[tuple[float, ...]] = []
        #: time.time() when the slot clock started (None: not started); compares flights.
        self.clock_start_unix_s: float | None = None
        self.reached_s: dict[int, float] = {}
        #: (slot clock s, from_deg, speed_mps) of each WIND estimate while the clock runs.
        self.wind_samples: list[tuple[float, float, float]] = []
        self._writer: CsvWriter | None = None
        self._last_row_ms = -1
        self._progress_of = FlightProgress(plan) if on_sample is not None else None
        self.rx.on("GLOBAL_POSITION_INT", self._on_position)
        self.rx.on("MISSION_ITEM_REACHED", self._on_reached)
        self.rx.on("WIND", self._on_wind)

    @property
    def stop(self) -> threading.Event | None:
        return self.rx.stop

    @stop.setter
    def stop(self, event: threading.Event | None) -> None:
        self.rx.stop = event

    @property
    def setpoint_gaps(self) -> list[tuple[float, float]]:
        return self.offboard.setpoint_gaps

    # -- telemetry -> flight.csv and on_sample ----------------------------------------------
    def _on_position(self, _m: Any) -> None:
        st = self.st
        row = self._log_row()
        if self.on_sample is None:
            return
        if row is None:
            jam = float(self.code.to_power_w(st.pwm_us)) if st.pwm_us is not None else math.nan
            self.on_sample(Telemetry(st.time_boot_ms, None, np.array([*st.xy_m, st.z_m]),
                                     st.yaw_rad, jam, 0.0))
            return
        fig = self._progress_of.add(row) if self._progress_of is not None else {}
        self.on_sample(Telemetry(st.time_boot_ms, row[0], np.array(row[1:4]), st.yaw_rad,
                                 row[4], row[5], **fig))

    def _log_row(self) -> tuple[float, ...] | None:
        st = self.st
        if not self.clock.started or self._writer is None or st.time_boot_ms <= self._last_row_ms:
            return None
        self._last_row_ms = st.time_boot_ms
        t = self.clock.at_s()
        jam = float(self.code.to_power_w(st.pwm_us)) if st.pwm_us is not None else math.nan
        pa = float(self.loop.schedule.source_power_w[slot_at(self.plan, t)])
        text = row_text(t, (st.xy_m[0], st.xy_m[1], st.z_m), jam, pa)
        row = tuple(float(v) for v in text)  # what the file holds, to the digit
        self.rows.append(row)
        if self._writer.error is not None:  # a full disk: end the flight now, with RTL
            e = self._writer.error
            raise FlightError(f"flight.csv: cannot write in {self.out_dir}: {e.strerror or e}; "
                              "flight ended")
        self._writer.put(text)
        return row

    def _on_reached(self, m: Any) -> None:
        if self.clock.started or int(m.seq) == self._q0_seq():
            self.reached_s.setdefault(int(m.seq), self.clock.at_s())

    def _on_wind(self, m: Any) -> None:
        if self.clock.started:
            self.wind_samples.append((self.clock.at_s(), float(m.direction), float(m.speed)))

    def _q0_seq(self) -> int:
        return self.mission.waypoint_slots[0][0]

    def _start_clock(self, why: str) -> None:
        """t = 0 of the slot clock (at the last message, or at `slot0()`), and flight.csv
        opened."""
        at = self.slot0()
        self.clock.start()
        if at is None:
            self.clock_start_unix_s = time.time()
        else:  # rows from t = 0 on: older messages still queued are no part of the flight
            (self.clock.t0_ms, self.clock_start_unix_s), note = at[:2], at[2]
            self._last_row_ms = max(self._last_row_ms, self.clock.t0_ms)
            why += note
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._writer = CsvWriter(self.out_dir / "flight.csv")
        self.progress(f"fly: slot clock started at time_boot_ms {self.clock.t0_ms}{why}")

    def slot0(self) -> tuple[int, float, str] | None:
        """(the autopilot's time_boot_ms at slot 0, its time.time(), a note) when slot 0
        is set elsewhere (a fleet's: fleet.FleetFlight); None: slot 0 is the last message."""
        return None

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    # -- the sequence ---------------------------------------------------------------------
    def run(self) -> None:
        self.configure()
        self.action.arm(self.opts.ready_timeout_s, before_arm=self.check_home)
        self.rx.watch_mode = True  # from now on a mode we did not command ends the flight
        self.action.takeoff(float(self.plan.scenario.altitude_m))
        if self.opts.mode == "offboard":
            self.fly_offboard()
        else:
            self.fly_mission()
        self.end()

    def configure(self) -> None:
        """Simulated wind, telemetry rates, the jammer channel, speed/acceleration limits
        the plan needs (with the catch-up margin)."""
        if self.opts.wind is not None:
            set_sim_wind(self.param, self.opts.wind)
            self.progress(f"fly: SITL wind {self.opts.wind.speed_mps:g} m/s from "
                          f"{self.opts.wind.from_deg:g} deg, turbulence "
                          f"{self.opts.wind.turbulence_mps:g} m/s")
        for msg_id in (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                       mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                       mavlink.MAVLINK_MSG_ID_MISSION_CURRENT):
            self.action.message_interval(msg_id, self.opts.telemetry_hz)
        self.action.message_interval(mavlink.MAVLINK_MSG_ID_WIND, 2.0)  # the wind estimate
        ch, opts, p = self.ch, self.mission.options, self.param
        p.set(f"SERVO{ch}_FUNCTION", 0)  # DO_SET_SERVO works on 0 or 1 only
        # GUIDED stops the vehicle when setpoints pause this long (autopilot seconds; at most
        # 5): at a 10x speed-up a busy ground station pauses for 0.3 s of wall time easily.
        p.set("GUID_TIMEOUT", 5.0)
        p.set(f"SERVO{ch}_MIN", min(opts.pwm_min_us, 1100))
        p.set(f"SERVO{ch}_MAX", max(opts.pwm_max_us, 1900))
        v_need, a_need = plan_limits(self.plan)
        wpnav_cm_s = max(1000.0, math.ceil(100 * v_need * self.opts.catch_up_margin))
        p.set("WPNAV_SPEED", wpnav_cm_s)
        self.v_limit_mps = self.loop.speed_limit_mps = wpnav_cm_s / 100.0
        p.set("WPNAV_ACCEL", max(250.0, math.ceil(100 * a_need * 1.2)))
        if self.opts.angle_max_deg > 0:
            p.set("ANGLE_MAX", round(100 * self.opts.angle_max_deg))
        self.action.servo(ch, self.code.pwm_off_us)

    def check_home(self) -> None:
        """HomeTooFar when the vehicle is further from the plan's home than the limit (the
        plan would send it there). Called in GUIDED, which ArduCopter refuses until it has a
        position: before that, GLOBAL_POSITION_INT says 0 N 0 E."""
        # GUIDED can be in a moment before GLOBAL_POSITION_INT leaves 0 N 0 E (seen with two
        # SITLs booting at once): wait for the first real position, 10 s at most.
        null_xy = np.array(geo.geodetic_to_enu(0.0, 0.0, self.mission.home.alt_m,
                                               self.mission.home)[:2], float)
        self.rx.wait_for(lambda: float(np.hypot(*(self.st.xy_m - null_xy))) > 1.0, 10.0)
        d = float(np.hypot(*self.st.xy_m))
        if d > self.opts.home_limit_m:
            raise HomeTooFar(f"home: the vehicle is {d:.0f} m from the plan's home (limit "
                             f"{self.opts.home_limit_m:g} m): check --home")

    def fly_offboard(self) -> None:
        plan, o = self.plan, self.opts
        q0 = np.asarray(plan.scenario.q0_m, float)
        self.progress(f"fly: GUIDED to q0 ({q0[0]:g}, {q0[1]:g})")
        note = self.offboard.goto(q0, float(plan.scenario.altitude_m), o.arrive_m,
                                  o.arrive_speed_mps, near_m=o.arrive_near_m,
                                  near_for_s=o.arrive_near_s)
        if note:
            self.notes.append(note)
            self.progress(f"fly: {note}")
        pwm = self.code.to_pwm(plan.jam_power_w)  # per slot, no merging
        self.at_start()
        self._start_clock(f"; flying {plan.n_slots} slots")
        self.offboard.follow(plan, self.clock, pwm, self.ch, o.lead_s, on_tick=self._loop_tick,
                             hold=o.hold)
        self.action.servo(self.ch, self.code.pwm_off_us)

    def at_start(self) -> None:
        """Before slot 0: a fleet (fleet.FleetFlight) waits here, at q0, for every vehicle;
        one vehicle alone has nothing to wait for."""

    def _loop_tick(self, t_s: float) -> tuple[Plan, np.ndarray] | None:
        """The closed loop's new schedule and its PWM per slot, at its switch; else None."""
        new = self.loop.tick(t_s, self.st.xy_m, self.rx.speed_ratio)
        return None if new is None else (new, self.code.to_pwm(new.jam_power_w))

    def fly_mission(self) -> None:
        self.progress(f"fly: uploading {len(self.mission.items)} mission items")
        rep = transfer(self.link, self.mission.items, autopilot="ardupilot")
        if not rep.success:
            raise FlightError(f"mission upload failed: {rep.message}")
        self.at_start()
        self.progress(f"fly: {rep.message}; AUTO")
        self.action.set_mode("auto")  # starts at seq 1, the takeoff: at altitude, it completes
        q0_seq, last_seq = self._q0_seq(), self.mission.waypoint_slots[-1][0]
        self.rx.wait(lambda: q0_seq in self.reached_s, 600.0, "reaching q0 in AUTO")
        self.reached_s[q0_seq] = 0.0
        self._start_clock(" (q0 reached)")
        T = self.plan.n_slots * self.plan.slot_s
        last_p, t_speed = 0, 0.0
        while last_seq not in self.reached_s:
            self.rx.recv(0.5)
            t = self.clock.at_s()
            if self.opts.mission_late_s > 0 and t - t_speed >= 1.0:
                t_speed = t
                self._keep_schedule(t)
            if t > T + self.opts.overrun_s:
                raise FlightError(f"mission: last waypoint not reached {self.opts.overrun_s:g} s "
                                  "after T")
            if int(10 * t / T) > last_p:
                last_p = int(10 * t / T)
                self.progress(f"fly: t={t:.1f} s, mission item {self.st.mission_seq}")
        # Keep logging until the slot clock has covered the schedule.
        while self.clock.at_s() < T:
            self.rx.recv(0.5)

    def _keep_schedule(self, t_s: float) -> None:
        """Mission mode: when the vehicle is later than mission_late_s at the waypoint it flies
        to, DO_CHANGE_SPEED to the speed that arrives when it is due (mm.catch_up_speed_mps);
        back on time, the ideal mission's speed again (once)."""
        ms = self.mission
        i = next((i for i, (seq, _) in enumerate(ms.waypoint_slots)
                  if seq >= self.st.mission_seq), None)
        if i is None or i == 0 or self.st.mission_seq < 0:
            return
        slot = ms.waypoint_slots[i][1]
        wp = np.asarray(self.plan.q_xy_m[slot], float)
        due_s = ms.waypoint_arrival_s[i]
        v_plan = mm.segment_speed_mps(ms, due_s)
        dist = float(np.hypot(*(self.st.xy_m - wp)))
        late_s = t_s + dist / max(v_plan, 1e-6) - due_s
        catching = bool(self.speed_commands) and self.speed_commands[-1][1] != v_plan
        if late_s > self.opts.mission_late_s:
            v = mm.catch_up_speed_mps(dist, due_s - t_s, v_plan, self.v_limit_mps)
        elif catching and late_s <= 0.5 * self.opts.mission_late_s:
            v = v_plan
        else:
            return
        if self.speed_commands and abs(self.speed_commands[-1][1] - v) < 0.05:
            return
        self.action.change_speed(v)
        self.speed_commands.append((round(t_s, 3), round(v, 3)))

    def end(self) -> None:
        self.rx.watch_mode = False
        self.action.servo(self.ch, self.code.pwm_off_us)
        self.action.set_mode(self.opts.end_action)
        self.progress(f"fly: {self.opts.end_action.upper()} commanded")

    def end_after_failure(self, e: FlightError) -> None:
        """The end action after a failure, when the vehicle is armed and still answers."""
        if self.st.armed and not isinstance(e, (LinkLost, VehicleAborted)):
            self.stop = None
            try:
                self.end()
            except FlightError:
                pass

    def end_after_interrupt(self) -> str:
        """The end action after Ctrl-C or the caller's stop; '' or why it is unconfirmed."""
        self.stop = None  # the end action still needs the link
        if self.st.last_heartbeat is None:
            return ""  # never connected: nothing to command
        try:
            self.end()
        except (FlightError, KeyboardInterrupt) as e:
            return f"; end action not confirmed ({e})"
        return ""


def prepare_out(out: Path, min_free_bytes: int) -> list[Path]:
    """`out` checked (outpath.check_output_dir: created, a file fits) with min_free_bytes
    free, before anything is commanded; returns the folders created (for `remove_created`).
    A one-line UsageError otherwise, with nothing left behind."""
    created = [] if out.exists() else [out]
    try:
        check_output_dir(out, "out")
        free = shutil.disk_usage(out).free
        if free < min_free_bytes:
            raise UsageError(f"out: {out} has {free / 1e6:.1f} MB free, the flight needs "
                             f"{min_free_bytes / 1e6:g} MB")
    except UsageError:
        remove_created(created)
        raise
    return created


def remove_created(created: list[Path]) -> None:
    """Remove the folders prepare_out created, innermost first, if they are still empty."""
    for p in reversed(created):
        try:
            p.rmdir()
        except OSError:
            return


def fly(plan: Plan, mission: Mission, url: str, out_dir: str | Path, opts: FlightOptions,
        progress: Callable[[str], None] | None = None,
        on_sample: Callable[[Telemetry], None] | None = None,
        stop: threading.Event | None = None, link: Link | None = None,
        make: Callable[..., Flight] = Flight) -> FlightResult:
    """Check the output folder, connect, configure, arm, take off, fly, end; write
    flight.csv/json/png (nothing at all when nothing was flown).
    `on_sample` gets every position message (Telemetry, with the slot, error, lateness and
    running flown secrecy once the slot clock runs); `stop` set ends the flight like Ctrl-C;
    `link` (connected or not; closed at the end) replaces a new one to `url`; `make` builds
    the Flight (a fleet's vehicle: a partial of fleet.FleetFlight).
    Exit codes: 0 finished, 1 failed (no autopilot, refused, link lost, aborted by the
    vehicle), 2 refused before arming (output folder, home, --wind on an autopilot that is
    not a SITL), 130 interrupted, 128 + signal for errors.Terminated (SIGTERM 143, SIGHUP
    129)."""
    out = Path(out_dir)
    say = progress or (lambda s: sys.stderr.write(s + "\n"))
    try:
        created = prepare_out(out, opts.out_min_free_bytes)
    except UsageError as e:
        return FlightResult(EXIT_INPUT, str(e), None, out)
    if link is None:
        try:
            link = Link(url, timeouts=Timeouts(heartbeat_s=opts.connect_timeout_s, response_s=1.5))
        except (LinkError, TransferError) as e:
            remove_created(created)
            return FlightResult(EXIT_FAILURE, str(e), None, out)
    fl = make(plan, mission, link, out, opts, say, on_sample, stop)
    code, msg = _fly_connected(fl, link, say)
    rep = None
    if fl.rows:
        rows = np.array(fl.rows, float)
        rep = flight_report(plan, rows, mission, fl.reached_s if opts.mode == "mission" else None,
                            finished=code == 0,  # else scored over the slots flown (fault 7)
                            schedule=fl.loop.schedule)
        aborted = code == EXIT_FAILURE and msg.startswith("aborted by the vehicle")
        rep.update(mode=opts.mode, finished=code == 0, message=msg, url=link.url,
                   setpoint_gaps=fl.setpoint_gaps, wind_estimate=wind_summary(fl.wind_samples),
                   wind_set=opts.wind.as_dict() if opts.wind is not None else None,
                   status="finished" if code == 0 else "aborted" if aborted else
                   "interrupted" if code > 128 else "failed",  # 130, or 128 + signal
                   aborted=msg if aborted else None, notes=fl.notes, replans=fl.loop.replans,
                   speed_commands=fl.speed_commands, clock_start_unix_s=fl.clock_start_unix_s)
        report.write_files(out, plan, rows, rep, say)
    else:
        remove_created(created)
    return FlightResult(code, msg, rep, out)


def _fly_connected(fl: Flight, link: Link, say: Callable[[str], None]) -> tuple[int, str]:
    """Connect and run the flight, ending it on every way out; (exit code, message)."""
    code, msg = 0, "flight finished"
    try:
        try:
            link.connect(stop=fl.stop)  # a stop set while waiting ends it (issue 16, fault 5)
        except (LinkError, TransferError) as e:
            raise FlightError(str(e).removeprefix("url: ")) from None
        fl.st.last_rx = time.monotonic()
        say(f"fly: connected to system {link.target_system} at {link.url}")
        fl.run()
    except (KeyboardInterrupt, Interrupted) as e:
        code = int(getattr(e, "exit_code", EXIT_INTERRUPTED))
        msg = "interrupted" + ("" if code == EXIT_INTERRUPTED else f" by signal {code - 128}")
        msg += fl.end_after_interrupt()
    except FlightError as e:
        code, msg = e.exit_code, str(e)
        fl.end_after_failure(e)
    except InputError as e:  # refused before arming (HomeTooFar, --wind on a non-SITL)
        code, msg = EXIT_INPUT, str(e)
    finally:
        fl.loop.close()
        fl.close()
        link.close()
    return code, msg
