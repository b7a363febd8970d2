"""Fly a plan on an ArduPilot autopilot over MAVLink, and log what was flown (issue 10).

No ROS: `uavjam fly` calls `fly()`, and so does the mavlink_bridge node (it passes `on_sample`,
called with every position message as a `Telemetry`, and a `stop` event). Two modes:

- `mission`: upload and verify the mission of `mission.build_mission` (items, servo and
  speed commands), take off in GUIDED, switch to AUTO;
- `offboard`: take off in GUIDED, go to q0, then stream position + velocity setpoints along
  the plan on the slot clock, and command the jammer (DO_SET_SERVO) slot by slot.

The slot clock starts when the UAV leaves q0, and runs on the autopilot's `time_boot_ms`, so
a SITL speed-up changes nothing. Telemetry (GLOBAL_POSITION_INT, SERVO_OUTPUT_RAW) becomes
flight.csv rows: t_s, x_m, y_m, z_m (plan frame: ENU metres about Alice = home),
jam_power_w (decoded from the PWM the autopilot output), source_power_w (Alice's schedule).
"""
from __future__ import annotations

import csv
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import geo
from . import mission as mm
from .mission import Mission
from .protocol import Link, LinkError, Timeouts, TransferError, mavlink, transfer
from ..planfile import Plan

#: ArduCopter custom modes.
COPTER_MODES = {"auto": 3, "guided": 4, "rtl": 6, "land": 9}
MODES = ("offboard", "mission")
END_ACTIONS = ("rtl", "land")
#: Offboard setpoint gaps longer than this (autopilot seconds) are reported.
GAP_S = 2.5
CSV_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "jam_power_w", "source_power_w")
#: SET_POSITION_TARGET type mask: position + velocity, no acceleration, no yaw (auto yaw).
_POS_VEL_MASK = 64 | 128 | 256 | 1024 | 2048


class FlightError(RuntimeError):
    """The flight could not start or finish; one line. `exit_code`: 1 (2 for bad input)."""

    def __init__(self, message: str, exit_code: int = 1):
        super().__init__(message)
        self.exit_code = exit_code


class LinkLost(FlightError):
    pass


class Interrupted(Exception):
    """The caller's `stop` event was set (a node shutting down): handled like Ctrl-C."""


@dataclass(frozen=True)
class Telemetry:
    """One GLOBAL_POSITION_INT as the flight sees it (plan frame). Once the slot clock runs,
    t_s, xyz_m, jam_power_w and source_power_w are the flight.csv row's numbers, to the
    digit; before it, t_s is None and source_power_w 0."""

    time_boot_ms: int
    t_s: float | None
    xyz_m: np.ndarray
    yaw_rad: float
    jam_power_w: float  # decoded SERVO_OUTPUT_RAW; NaN before the first one
    source_power_w: float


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

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise FlightError(f"mode: must be offboard or mission, got {self.mode!r}", 2)
        if self.end_action not in END_ACTIONS:
            raise FlightError(f"end: must be rtl or land, got {self.end_action!r}", 2)


def plan_track(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Knots (t, xy) of the planned track: q0 at t = 0, q[n] at (n + 1) slot_s."""
    t = np.concatenate([[0.0], plan.t_s])
    xy = np.vstack([np.asarray(plan.scenario.q0_m, float)[None, :], plan.q_xy_m])
    return t, xy


def plan_xy_at(plan: Plan, t_s: np.ndarray) -> np.ndarray:
    t, xy = plan_track(plan)
    return np.column_stack([np.interp(t_s, t, xy[:, 0]), np.interp(t_s, t, xy[:, 1])])


def slot_at(plan: Plan, t_s: float) -> int:
    """The slot running at slot-clock time t_s (clipped to the flight)."""
    return int(min(max(math.floor(t_s / plan.slot_s), 0), plan.n_slots - 1))


# ---- scoring (pure; the test recomputes it independently) ---------------------------------
def flown_at(plan: Plan, rows: np.ndarray, slots: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Per slot n (all, or `slots`), from flight.csv rows: the flown position (x, y, z) at the
    slot's end, (n + 1) slot_s (linear between rows), and the jamming power in force at
    mid-slot (the last row at or before it). Rows after the slot's end do not change it, so
    a stream can score each slot as soon as a row reaches its end (bridge_core.FlownStates)."""
    t = rows[:, 0]
    te = plan.t_s if slots is None else plan.t_s[np.asarray(slots, int)]
    q = np.column_stack([np.interp(te, t, rows[:, j]) for j in (1, 2, 3)])
    mid = te - 0.5 * plan.slot_s
    k = np.clip(np.searchsorted(t, mid, side="right") - 1, 0, len(t) - 1)
    return q, np.nan_to_num(rows[k, 4], nan=0.0)  # no SERVO_OUTPUT_RAW yet: counted as off


def flown_slots(plan: Plan, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """flown_at for every slot, positions (x, y) only."""
    q, pu = flown_at(plan, rows)
    return q[:, :2], pu


def flight_report(plan: Plan, rows: np.ndarray, mission: Mission,
                  reached_s: dict[int, float] | None = None) -> dict[str, Any]:
    """Planned vs flown secrecy (metrics.evaluate_plan on both), horizontal error and lateness."""
    from dataclasses import replace

    q, pu = flown_slots(plan, rows)
    flown = replace(plan, q_xy_m=q, jam_power_w=pu, metrics={})
    pl, fl = secrecy_figures(plan), secrecy_figures(flown)
    T = plan.n_slots * plan.slot_s
    inside = (rows[:, 0] >= 0) & (rows[:, 0] <= T)
    err = np.hypot(*(rows[inside, 1:3] - plan_xy_at(plan, rows[inside, 0])).T)
    worst = int(np.argmax(err)) if len(err) else -1
    late = []
    for (seq, slot), t_plan in zip(mission.waypoint_slots, mission.waypoint_arrival_s):
        target = plan.scenario.q0_m if slot < 0 else plan.q_xy_m[slot]
        if reached_s and seq in reached_s:
            t_got, how = reached_s[seq], "MISSION_ITEM_REACHED"
        else:
            t_got, how = _arrival_s(rows, np.asarray(target, float), t_plan,
                                    _speed_into(plan, slot)), "closest approach on the first pass"
        late.append({"seq": seq, "slot": slot, "planned_s": t_plan, "reached_s": t_got,
                     "lateness_s": None if t_got is None else t_got - t_plan, "by": how})
    lat = [x["lateness_s"] for x in late if x["lateness_s"] is not None]
    return {
        "planned": pl,
        "flown": fl,
        "ratio_expected": _ratio(fl["expected_bps_hz"], pl["expected_bps_hz"]),
        "ratio_at_candidates": [_ratio(f["secrecy_bps_hz"], p["secrecy_bps_hz"])
                                for f, p in zip(fl["at_candidates"], pl["at_candidates"])],
        "max_horizontal_error_m": float(err[worst]) if worst >= 0 else None,
        "max_horizontal_error_at_s": float(rows[inside, 0][worst]) if worst >= 0 else None,
        "lateness": late,
        "max_lateness_s": max(lat, key=abs) if lat else None,
        "rows": int(len(rows)),
        "flown_s": float(rows[-1, 0]) if len(rows) else 0.0,
        "evaluation_set": pl["evaluation_set"],
    }


def secrecy_figures(plan: Plan) -> dict[str, Any]:
    """Expected and worst secrecy over E (evaluation grid) and at each candidate."""
    from ..metrics import evaluate_plan

    r = evaluate_plan(plan, exact=False).to_dict()  # the report's JSON form of the figures
    return {k: r[k] for k in ("expected_bps_hz", "worst_bps_hz", "at_candidates", "evaluation_set")}


def _speed_into(plan: Plan, slot: int) -> float:
    """The planned speed of the slot that ends at q[slot]."""
    if slot < 0:
        return 0.0
    prev = plan.scenario.q0_m if slot == 0 else plan.q_xy_m[slot - 1]
    return float(np.hypot(*(plan.q_xy_m[slot] - prev))) / plan.slot_s


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0 else None


def _arrival_s(rows: np.ndarray, xy: np.ndarray, t_plan: float, speed_mps: float,
               window_s: float = 30.0, near_m: float = 2.0) -> float | None:
    """When the flight reached xy, near t_plan (+- window_s): the closest approach during
    the first pass through the near_m disc (the time a pass at speed_mps takes to cross it),
    so that a hover there counts from its start; without a pass, the closest approach."""
    sel = np.abs(rows[:, 0] - t_plan) <= window_s
    if not np.any(sel):
        return None
    t = rows[sel, 0]
    d = np.hypot(rows[sel, 1] - xy[0], rows[sel, 2] - xy[1])
    near = np.flatnonzero(d <= near_m)
    if not len(near):
        return float(t[int(np.argmin(d))])
    t_in = t[near[0]]
    w = (t >= t_in) & (t <= t_in + 2 * near_m / max(speed_mps, 0.1))
    return float(t[w][int(np.argmin(d[w]))])


def read_csv(path: str | Path) -> np.ndarray:
    data = np.genfromtxt(path, delimiter=",", skip_header=1, ndmin=2)
    return data.reshape(-1, len(CSV_COLUMNS))


def plot(plan: Plan, rows: np.ndarray, path: str | Path) -> None:
    """flight.png: planned vs flown track, and secrecy over time (planned vs flown)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..metrics import SecrecyEvaluator

    q, pu = flown_slots(plan, rows)
    ev = SecrecyEvaluator(plan.scenario)
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    t, xy = plan_track(plan)
    a.plot(xy[:, 0], xy[:, 1], "k--", label="planned")
    a.plot(rows[:, 1], rows[:, 2], "C1", label="flown")
    sc = plan.scenario
    a.plot(*sc.alice_m[:2], "bs", label="Alice")
    a.plot(*sc.bob_m[:2], "g^", label="Bob")
    for c in sc.eve_candidates_m:
        a.plot(c[0], c[1], "rx")
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.axis("equal")
    a.legend(loc="best")
    a.set_title("track")
    pa = plan.source_power_w
    for lab, qq, pp, st in (("planned", plan.q_xy_m, plan.jam_power_w, "k--"), ("flown", q, pu, "C1")):
        rb = ev.bob_rate(qq, pa, pp)
        re = ev.eve_rate(qq, pa, pp, ev.points_xy_m, ev.c_aw)
        s = np.maximum(rb[:, None] - re, 0).mean(axis=1)  # per-slot secrecy, mean over E
        b.plot(plan.t_s, np.cumsum(s) / np.arange(1, len(s) + 1), st, label=f"{lab}: running mean")
    b.set_xlabel("slot clock t [s]")
    b.set_ylabel("expected secrecy over E [bit/s/Hz]")
    b.legend(loc="best")
    b.set_title("secrecy over time")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ---- the flight ---------------------------------------------------------------------------
class _CsvWriter:
    """flight.csv written and flushed by a thread every 0.5 s, so that a disk stalled by
    others' writes never holds up the setpoint stream; close() writes everything queued."""

    def __init__(self, path: Path):
        import queue
        import threading

        self._q: "queue.Queue[list[str] | None]" = queue.Queue()
        self._f = open(path, "w", newline="")
        self._w = csv.writer(self._f)
        self._t = threading.Thread(target=self._run, name="flight.csv", daemon=True)
        self._t.start()

    def put(self, row: list[str]) -> None:
        self._q.put(row)

    def _run(self) -> None:
        import queue

        last = time.monotonic()
        while True:
            try:
                row = self._q.get(timeout=0.5)
            except queue.Empty:
                row = []
            if row is None:
                break
            if row:
                self._w.writerow(row)
            if time.monotonic() - last >= 0.5:
                self._f.flush()
                last = time.monotonic()
        self._f.flush()
        self._f.close()

    def close(self) -> None:
        self._q.put(None)
        self._t.join()


@dataclass
class _State:
    time_boot_ms: int = -1
    xy_m: np.ndarray = field(default_factory=lambda: np.zeros(2))
    z_m: float = 0.0
    speed_mps: float = 0.0
    pwm_us: int | None = None
    armed: bool = False
    custom_mode: int = -1
    mission_seq: int = -1
    last_rx: float = field(default_factory=time.monotonic)
    statustext: list[str] = field(default_factory=list)


class Flight:
    """One flight over a connected link. `run()` raises FlightError, LinkLost, or
    KeyboardInterrupt (after commanding the end action)."""

    def __init__(self, plan: Plan, mission: Mission, link: Link, out_dir: Path,
                 opts: FlightOptions, progress: Callable[[str], None] | None = None,
                 on_sample: Callable[[Telemetry], None] | None = None,
                 stop: threading.Event | None = None):
        self.plan, self.mission, self.link, self.opts = plan, mission, link, opts
        self.on_sample, self.stop = on_sample, stop
        self.out_dir = Path(out_dir)
        self.progress = progress or (lambda s: sys.stderr.write(s + "\n"))
        self.code = mission.power_code or mm.PowerCode.of(mission.options, mission.power_full_scale_w)
        self.home = mission.home
        self.st = _State()
        self.t0_ms: int | None = None
        self.rows: list[tuple[float, ...]] = []
        self.reached_s: dict[int, float] = {}
        self._writer: _CsvWriter | None = None
        self._last_row_ms = -1
        self.ch = mission.options.servo_channel
        self.echo_statustext = bool(os.environ.get("UAVJAM_FLY_VERBOSE"))
        self._k_ref: tuple[int, float] | None = None
        self._rx_wall = time.monotonic()
        self.speed_ratio: float | None = None
        #: Offboard: spans of the slot clock (start, end) with no setpoint for over GAP_S (the
        #: ground station was starved of CPU); the vehicle coasts on the last one.
        self.setpoint_gaps: list[tuple[float, float]] = []

    # -- plumbing -------------------------------------------------------------------------
    @property
    def ts(self) -> int:
        return int(self.link.target_system)

    @property
    def tc(self) -> int:
        return int(self.link.target_component)

    def _recv(self, timeout_s: float) -> Any | None:
        """One message (handled into the state), or None after timeout_s of nothing."""
        deadline = time.monotonic() + timeout_s
        conn = self.link.conn
        while True:
            if self.stop is not None and self.stop.is_set():
                raise Interrupted
            self.link.heartbeat()
            try:
                m = conn.recv_msg()
            except (ConnectionError, OSError) as e:
                raise LinkLost(f"link to {self.link.url} lost: {e}") from None
            if m is not None:
                if m.get_srcSystem() == self.ts:
                    self._handle(m)
                    return m
                continue
            if time.monotonic() - self.st.last_rx > self.opts.link_timeout_s:
                raise LinkLost(f"link to {self.link.url} lost: no message for "
                               f"{self.opts.link_timeout_s:g} s")
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            conn.select(min(left, 0.02))

    def _handle(self, m: Any) -> None:
        st = self.st
        st.last_rx = time.monotonic()
        t = m.get_type()
        if t == "GLOBAL_POSITION_INT":
            now = time.monotonic()
            if self._k_ref is None or m.time_boot_ms < self._k_ref[0]:
                self._k_ref = (int(m.time_boot_ms), now)
            elif now - self._k_ref[1] >= 1.0:  # autopilot seconds per wall second (speed-up)
                k = (m.time_boot_ms - self._k_ref[0]) / 1000.0 / (now - self._k_ref[1])
                self.speed_ratio = k if self.speed_ratio is None else 0.7 * self.speed_ratio + 0.3 * k
                self._k_ref = (int(m.time_boot_ms), now)
            st.time_boot_ms = int(m.time_boot_ms)
            self._rx_wall = now
            x, y, _ = geo.geodetic_to_enu(m.lat / 1e7, m.lon / 1e7, self.home.alt_m, self.home)
            st.xy_m = np.array([float(x), float(y)])
            st.z_m = m.relative_alt / 1000.0
            st.speed_mps = math.hypot(m.vx, m.vy) / 100.0
            row = self._log_row()
            if self.on_sample is not None:
                # hdg: centidegrees clockwise from north (65535: unknown); ENU yaw: from east, CCW
                yaw = 0.0 if m.hdg == 65535 else math.radians(90.0 - m.hdg / 100.0)
                if row is None:
                    jam = (float(self.code.to_power_w(st.pwm_us)) if st.pwm_us is not None
                           else math.nan)
                    self.on_sample(Telemetry(st.time_boot_ms, None, np.array([*st.xy_m, st.z_m]),
                                             yaw, jam, 0.0))
                else:
                    self.on_sample(Telemetry(st.time_boot_ms, row[0], np.array(row[1:4]), yaw,
                                             row[4], row[5]))
        elif t == "SERVO_OUTPUT_RAW":
            v = getattr(m, f"servo{self.ch}_raw", None) if self.ch <= 16 else None
            if v is not None:
                st.pwm_us = int(v)
        elif t == "HEARTBEAT" and m.get_srcComponent() == self.tc:
            st.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            st.custom_mode = int(m.custom_mode)
        elif t == "STATUSTEXT":
            st.statustext = (st.statustext + [str(m.text)])[-20:]
            if self.echo_statustext:
                self.progress(f"autopilot: {m.text}")
        elif t == "MISSION_ITEM_REACHED":
            if self.t0_ms is not None or int(m.seq) == self._q0_seq():
                self.reached_s.setdefault(int(m.seq), self._clock_s())
        elif t == "MISSION_CURRENT":
            st.mission_seq = int(m.seq)

    def _clock_s(self) -> float:
        return -1.0 if self.t0_ms is None else (self.st.time_boot_ms - self.t0_ms) / 1000.0

    def _now_s(self) -> float:
        """The slot clock now: the last position message's time plus the wall time since,
        scaled by the measured speed-up (a slow reader would otherwise lag the vehicle)."""
        k = self.speed_ratio or 1.0
        return self._clock_s() + min(time.monotonic() - self._rx_wall, 0.5) * k

    def _q0_seq(self) -> int:
        return self.mission.waypoint_slots[0][0]

    def _log_row(self) -> tuple[float, ...] | None:
        if self.t0_ms is None or self._writer is None or self.st.time_boot_ms <= self._last_row_ms:
            return None
        self._last_row_ms = self.st.time_boot_ms
        t = self._clock_s()
        jam = float(self.code.to_power_w(self.st.pwm_us)) if self.st.pwm_us is not None else math.nan
        pa = float(self.plan.source_power_w[slot_at(self.plan, t)])
        text = [f"{t:.3f}", f"{self.st.xy_m[0]:.3f}", f"{self.st.xy_m[1]:.3f}", f"{self.st.z_m:.3f}",
                f"{jam:.6e}", f"{pa:.6e}"]
        row = tuple(float(v) for v in text)  # what the file holds, to the digit
        self.rows.append(row)
        self._writer.put(text)
        return row

    def _wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > deadline:
                raise FlightError(f"{what}: not within {timeout_s:g} s")
            self._recv(0.1)

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0, tries: int = 3,
                check: bool = True) -> int:
        """COMMAND_LONG until its COMMAND_ACK; returns the MAV_RESULT."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(tries):
            self.link.conn.mav.command_long_send(self.ts, self.tc, cmd, attempt, *p)
            deadline = time.monotonic() + timeout_s / tries
            while time.monotonic() < deadline:
                m = self._recv(0.05)
                if m is not None and m.get_type() == "COMMAND_ACK" and int(m.command) == cmd:
                    if check and m.result != mavlink.MAV_RESULT_ACCEPTED:
                        raise FlightError(f"autopilot refused command {cmd}: result {m.result}"
                                          + self._reason())
                    return int(m.result)
        raise FlightError(f"no COMMAND_ACK for command {cmd} within {timeout_s:g} s")

    def _reason(self) -> str:
        return f" ({self.st.statustext[-1]})" if self.st.statustext else ""

    def set_mode(self, name: str, check: bool = True) -> None:
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     COPTER_MODES[name], check=check)

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> None:
        for _ in range(3):
            self.link.conn.mav.param_set_send(self.ts, self.tc, name.encode(), float(value),
                                              mavlink.MAV_PARAM_TYPE_REAL32)
            deadline = time.monotonic() + timeout_s / 3
            while time.monotonic() < deadline:
                m = self._recv(0.05)
                if m is not None and m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    if abs(m.param_value - value) > 1e-3 * max(1.0, abs(value)):
                        raise FlightError(f"autopilot kept {name} = {m.param_value:g}, asked {value:g}")
                    return
        raise FlightError(f"no PARAM_VALUE for {name} within {timeout_s:g} s")

    def servo(self, pwm: int) -> None:
        """DO_SET_SERVO without waiting for the ACK (slot by slot, the clock must not wait)."""
        self.link.conn.mav.command_long_send(self.ts, self.tc, mavlink.MAV_CMD_DO_SET_SERVO, 0,
                                             self.ch, int(pwm), 0, 0, 0, 0, 0)

    def setpoint(self, xy: np.ndarray, v_xy: np.ndarray, alt_m: float) -> None:
        lat, lon, _ = geo.enu_to_geodetic(float(xy[0]), float(xy[1]), alt_m, self.home)
        e7 = geo.deg_to_e7([float(lat), float(lon)])
        self.link.conn.mav.set_position_target_global_int_send(
            max(self.st.time_boot_ms, 0), self.ts, self.tc,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _POS_VEL_MASK, int(e7[0]), int(e7[1]),
            float(alt_m), float(v_xy[1]), float(v_xy[0]), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    # -- steps ----------------------------------------------------------------------------
    def configure(self) -> None:
        """Telemetry rates, the jammer channel, speed/acceleration limits the plan needs."""
        us = int(1e6 / self.opts.telemetry_hz)
        for msg_id in (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                       mavlink.MAVLINK_MSG_ID_MISSION_CURRENT):
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, us)
        self.set_param(f"SERVO{self.ch}_FUNCTION", 0)  # DO_SET_SERVO works on 0 or 1 only
        # GUIDED stops the vehicle when setpoints pause this long (autopilot seconds; at most
        # 5): at a 10x speed-up a busy ground station pauses for 0.3 s of wall time easily.
        self.set_param("GUID_TIMEOUT", 5.0)
        self.set_param(f"SERVO{self.ch}_MIN", min(self.mission.options.pwm_min_us, 1100))
        self.set_param(f"SERVO{self.ch}_MAX", max(self.mission.options.pwm_max_us, 1900))
        v_need, a_need = plan_limits(self.plan)
        self.set_param("WPNAV_SPEED", max(1000.0, math.ceil(100 * v_need * 1.2)))
        self.set_param("WPNAV_ACCEL", max(250.0, math.ceil(100 * a_need * 1.2)))
        self.servo(self.code.pwm_off_us)

    def arm(self) -> None:
        """GUIDED (refused until there is a position estimate), then arm, retrying until the
        autopilot accepts both, with progress."""
        deadline = time.monotonic() + self.opts.ready_timeout_s
        t_start, last_msg = time.monotonic(), ""
        guided = COPTER_MODES["guided"]
        while True:
            res = mavlink.MAV_RESULT_FAILED
            if self.st.custom_mode != guided:
                self.set_mode("guided", check=False)
                self._wait_for(lambda: self.st.custom_mode == guided, 1.5)
            if self.st.custom_mode == guided:
                res = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, check=False)
                if res == mavlink.MAV_RESULT_ACCEPTED and self._wait_for(lambda: self.st.armed, 5.0):
                    self.progress(f"fly: armed in GUIDED after {time.monotonic() - t_start:.1f} s")
                    return
            why = next((s for s in reversed(self.st.statustext) if "Arm" in s), "") or \
                self._reason().strip(" ()") or ("GUIDED refused" if self.st.custom_mode != guided
                                                else f"MAV_RESULT {res}")
            if time.monotonic() > deadline:
                raise FlightError(f"arming refused for {self.opts.ready_timeout_s:g} s: {why}")
            if why != last_msg:
                self.progress(f"fly: waiting until the autopilot is ready to arm: {why}")
                last_msg = why
            self._wait_for(lambda: False, 1.0)

    def _wait_for(self, cond: Callable[[], bool], timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                return False
            self._recv(0.05)
        return True

    def takeoff(self) -> None:
        alt = float(self.plan.scenario.altitude_m)
        deadline = time.monotonic() + 10.0
        # Right after arming the motors are still spooling up and ArduCopter refuses.
        while self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt, check=False) \
                != mavlink.MAV_RESULT_ACCEPTED:
            if time.monotonic() > deadline:
                raise FlightError(f"takeoff refused{self._reason()}")
            self._recv(0.3)
        self.progress(f"fly: taking off to {alt:g} m")
        self._wait(lambda: self.st.z_m >= alt - 1.0, 60 + alt, "takeoff")

    def _open_csv(self) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._writer = _CsvWriter(self.out_dir / "flight.csv")
        self._writer.put(list(CSV_COLUMNS))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def fly_offboard(self) -> None:
        plan, alt = self.plan, float(self.plan.scenario.altitude_m)
        q0 = np.asarray(plan.scenario.q0_m, float)
        self.progress(f"fly: GUIDED to q0 ({q0[0]:g}, {q0[1]:g})")
        t_send = 0.0

        def near_q0() -> bool:
            nonlocal t_send
            if time.monotonic() - t_send > 0.2:
                self.setpoint(q0, np.zeros(2), alt)
                t_send = time.monotonic()
            return (np.hypot(*(self.st.xy_m - q0)) <= self.opts.arrive_m
                    and self.st.speed_mps <= self.opts.arrive_speed_mps)
        self._wait(near_q0, 600.0, "reaching q0")
        knots_t, knots_xy = plan_track(plan)
        vel = np.diff(knots_xy, axis=0) / np.diff(knots_t)[:, None]
        pwm = self.code.to_pwm(plan.jam_power_w)  # per slot, no merging
        T = plan.n_slots * plan.slot_s
        self.t0_ms = self.st.time_boot_ms
        self._open_csv()
        self.progress(f"fly: slot clock started at time_boot_ms {self.t0_ms}; flying {plan.n_slots} slots")
        last_slot, last_ms, t_last_sp = -1, -1, 0.0
        while True:
            m = self._recv(0.5)
            while m is not None:  # drain first: a setpoint for a stale message is worse than none
                m = self._recv(0.0)
            if self.st.time_boot_ms == last_ms:
                continue
            last_ms = self.st.time_boot_ms
            t = self._now_s()
            if t >= T:
                break
            n = slot_at(plan, t)
            if n != last_slot:
                self.servo(int(pwm[n]))
                last_slot = n
                if n % max(1, plan.n_slots // 10) == 0:
                    self.progress(f"fly: slot {n}/{plan.n_slots} t={t:.1f} s")
            tl = min(t + self.opts.lead_s, T)
            k = min(int(np.searchsorted(knots_t, tl, side="right")) - 1, len(vel) - 1)
            xy = np.array([np.interp(tl, knots_t, knots_xy[:, 0]), np.interp(tl, knots_t, knots_xy[:, 1])])
            self.setpoint(xy, vel[k], alt)
            if t - t_last_sp > GAP_S:
                self.setpoint_gaps.append((round(t_last_sp, 3), round(t, 3)))
            t_last_sp = t
        self.servo(self.code.pwm_off_us)

    def fly_mission(self) -> None:
        self.progress(f"fly: uploading {len(self.mission.items)} mission items")
        rep = transfer(self.link, self.mission.items, autopilot="ardupilot")
        if not rep.success:
            raise FlightError(f"mission upload failed: {rep.message}")
        self.progress(f"fly: {rep.message}; AUTO")
        self.set_mode("auto")  # starts at seq 1, the takeoff: already at altitude, it completes
        q0_seq, last_seq = self._q0_seq(), self.mission.waypoint_slots[-1][0]
        self._wait(lambda: q0_seq in self.reached_s, 600.0, "reaching q0 in AUTO")
        self.t0_ms = self.st.time_boot_ms
        self.reached_s[q0_seq] = 0.0
        self._open_csv()
        self.progress(f"fly: slot clock started at time_boot_ms {self.t0_ms} (q0 reached)")
        T = self.plan.n_slots * self.plan.slot_s
        last_p = 0
        while last_seq not in self.reached_s:
            self._recv(0.5)
            t = self._clock_s()
            if t > T + self.opts.overrun_s:
                raise FlightError(f"mission: last waypoint not reached {self.opts.overrun_s:g} s after T")
            if int(10 * t / T) > last_p:
                last_p = int(10 * t / T)
                self.progress(f"fly: t={t:.1f} s, mission item {self.st.mission_seq}")
        # Keep logging until the slot clock has covered the schedule.
        while self._clock_s() < T:
            self._recv(0.5)

    def end(self) -> None:
        self.servo(self.code.pwm_off_us)
        self.set_mode(self.opts.end_action)
        self.progress(f"fly: {self.opts.end_action.upper()} commanded")

    def run(self) -> None:
        self.configure()
        self.arm()
        self.takeoff()
        if self.opts.mode == "offboard":
            self.fly_offboard()
        else:
            self.fly_mission()
        self.end()


def plan_limits(plan: Plan) -> tuple[float, float]:
    """Largest speed and acceleration the plan asks for (m/s, m/s^2), q0 included."""
    t, xy = plan_track(plan)
    v = np.diff(xy, axis=0) / np.diff(t)[:, None]
    speed = float(np.max(np.hypot(v[:, 0], v[:, 1]))) if len(v) else 0.0
    acc = float(np.max(np.hypot(*(np.diff(v, axis=0) / plan.slot_s).T))) if len(v) > 1 else 0.0
    return max(speed, plan.scenario.max_speed_mps), acc


@dataclass
class FlightResult:
    exit_code: int
    message: str
    report: dict[str, Any] | None
    out_dir: Path


def fly(plan: Plan, mission: Mission, url: str, out_dir: str | Path, opts: FlightOptions,
        progress: Callable[[str], None] | None = None,
        on_sample: Callable[[Telemetry], None] | None = None,
        stop: threading.Event | None = None, link: Link | None = None) -> FlightResult:
    """Connect, configure, arm, take off, fly, end; write flight.csv/json/png.
    `on_sample` gets every position message (Telemetry); `stop` set ends the flight like
    Ctrl-C; `link` (connected or not; closed at the end) replaces a new one to `url`.
    Exit codes: 0 finished, 1 failed (no autopilot, refused, link lost), 130 interrupted."""
    out = Path(out_dir)
    say = progress or (lambda s: sys.stderr.write(s + "\n"))
    if link is None:
        try:
            link = Link(url, timeouts=Timeouts(heartbeat_s=opts.connect_timeout_s, response_s=1.5))
        except LinkError as e:
            return FlightResult(1, str(e), None, out)
    fl = Flight(plan, mission, link, out, opts, say, on_sample, stop)
    code, msg = 0, "flight finished"
    try:
        try:
            link.connect()
        except (LinkError, TransferError) as e:
            raise FlightError(str(e).removeprefix("url: ")) from None
        fl.st.last_rx = time.monotonic()
        say(f"fly: connected to system {link.target_system} at {link.url}")
        fl.run()
    except (KeyboardInterrupt, Interrupted):
        code, msg = 130, "interrupted"
        fl.stop = None  # the end action still needs the link
        try:
            fl.end()
        except (FlightError, KeyboardInterrupt) as e:
            msg += f"; end action not confirmed ({e})"
    except FlightError as e:
        code, msg = e.exit_code, str(e)
        if fl.st.armed and not isinstance(e, LinkLost):
            fl.stop = None
            try:
                fl.end()
            except FlightError:
                pass
    finally:
        fl.close()
        link.close()
    rep = None
    if fl.rows:
        rows = np.array(fl.rows, float)
        rep = flight_report(plan, rows, mission, fl.reached_s if opts.mode == "mission" else None)
        rep.update(mode=opts.mode, finished=code == 0, message=msg, url=link.url,
                   setpoint_gaps=fl.setpoint_gaps)
        from ..planfile import atomic_write_text
        import json
        atomic_write_text(out / "flight.json", json.dumps(rep, indent=1, allow_nan=False,
                                                          default=_json_default) + "\n")
        try:
            plot(plan, rows, out / "flight.png")
        except Exception as e:  # noqa: BLE001 - a plot must not lose the log
            say(f"fly: flight.png not written: {e}")
    return FlightResult(code, msg, rep, out)


def _json_default(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    raise TypeError(type(v).__name__)
