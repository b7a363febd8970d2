"""What the autopilot tells us, as state: position, jammer PWM, mode, arming, heartbeats,
mission progress, status texts and the wind it estimates (MAVSDK-Python's `telemetry`).

`TelemetryReader` is the flight's one reader of the link: every message from the autopilot
goes through `recv`, which updates `TelemetryState` and calls the handlers registered for
its type (the flight logs each position there). A lost link (no message for the link
timeout, or a closed connection) is a LinkLost; the caller's `stop` event an Interrupted.
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..errors import FlightError, Interrupted, LinkLost, TransferError, VehicleAborted
from . import geo
from .geo import Home
from .transport import Link, mavlink

#: ArduCopter custom modes (HEARTBEAT custom_mode).
COPTER_MODES = {"auto": 3, "guided": 4, "rtl": 6, "land": 9}


@dataclass(frozen=True)
class Wind:
    """ArduPilot's WIND estimate: where the wind comes from, its horizontal and vertical speed."""

    direction_deg: float
    speed_mps: float
    speed_z_mps: float


@dataclass
class TelemetryState:
    """The autopilot as last heard (plan frame: ENU metres about home)."""

    time_boot_ms: int = -1
    xy_m: np.ndarray = field(default_factory=lambda: np.zeros(2))
    z_m: float = 0.0
    speed_mps: float = 0.0
    #: ENU yaw (from east, counter-clockwise); 0 when the heading is unknown.
    yaw_rad: float = 0.0
    pwm_us: int | None = None
    armed: bool = False
    custom_mode: int = -1
    mission_seq: int = -1
    #: Wall clock (monotonic) of the last message and of the autopilot's last HEARTBEAT.
    last_rx: float = field(default_factory=time.monotonic)
    last_heartbeat: float | None = None
    statustext: list[str] = field(default_factory=list)
    wind: Wind | None = None

    @property
    def mode(self) -> str:
        """The ArduCopter mode's name, or 'mode N' for one we do not command."""
        return next((k for k, v in COPTER_MODES.items() if v == self.custom_mode),
                    f"mode {self.custom_mode}")

    def reason(self) -> str:
        """' (last status text)' for an error message, or ''."""
        return f" ({self.statustext[-1]})" if self.statustext else ""


@dataclass(frozen=True)
class Telemetry:
    """One GLOBAL_POSITION_INT as the flight sees it (plan frame), passed to `on_sample`.
    Once the slot clock runs, t_s, xyz_m, jam_power_w and source_power_w are the flight.csv
    row's numbers, to the digit; before it, t_s and slot are None and source_power_w 0.

    The progress figures (NaN before the slot clock): `error_m`, the horizontal distance to
    the planned position at t_s; `lateness_s`, t_s minus the time the planned track passes
    closest to the vehicle (positive: behind the plan); `flown_secrecy_bps_hz`, the running
    mean of the flown slots' expected secrecy over E (NaN until the first slot has ended;
    after the last one it equals flight.json's flown expected_bps_hz)."""

    time_boot_ms: int
    t_s: float | None
    xyz_m: np.ndarray
    yaw_rad: float
    jam_power_w: float  # decoded SERVO_OUTPUT_RAW; NaN before the first one
    source_power_w: float
    slot: int | None = None
    error_m: float = math.nan
    lateness_s: float = math.nan
    flown_secrecy_bps_hz: float = math.nan
    #: Slots whose secrecy is in flown_secrecy_bps_hz.
    slots_flown: int = 0


class TelemetryReader:
    """Reads the link into a TelemetryState; handlers per message type get each message after
    the state has taken it."""

    def __init__(self, link: Link, home: Home, servo_channel: int, link_timeout_s: float,
                 stop: threading.Event | None = None,
                 progress: Callable[[str], None] | None = None):
        self.link, self.home, self.ch = link, home, servo_channel
        self.link_timeout_s = link_timeout_s
        self.stop = stop
        self.progress = progress or (lambda s: sys.stderr.write(s + "\n"))
        self.echo_statustext = bool(os.environ.get("UAVJAM_FLY_VERBOSE"))
        self.st = TelemetryState()
        self.handlers: dict[str, list[Callable[[Any], None]]] = {}
        self._state_of: dict[str, Callable[[Any], None]] = {
            "GLOBAL_POSITION_INT": self._position, "SERVO_OUTPUT_RAW": self._servo,
            "HEARTBEAT": self._heartbeat, "STATUSTEXT": self._statustext,
            "MISSION_CURRENT": self._mission_current, "WIND": self._wind}
        self._k_ref: tuple[int, float] | None = None
        #: Wall clock of the last position message, and autopilot seconds per wall second.
        self.rx_wall = time.monotonic()
        self.speed_ratio: float | None = None
        #: The mode last commanded (Action.set_mode); with watch_mode, a HEARTBEAT that
        #: changes to any other mode is the vehicle's own decision: VehicleAborted.
        self.commanded_mode: int | None = None
        self.watch_mode = False

    @property
    def ts(self) -> int:
        return int(self.link.target_system)

    @property
    def tc(self) -> int:
        return int(self.link.target_component)

    def on(self, msg_type: str, handler: Callable[[Any], None]) -> None:
        self.handlers.setdefault(msg_type, []).append(handler)

    def recv(self, timeout_s: float) -> Any | None:
        """One message from the autopilot (handled into the state), or None after timeout_s
        of nothing."""
        deadline = time.monotonic() + timeout_s
        while True:
            if self.stop is not None and self.stop.is_set():
                raise Interrupted("stopped by the caller")
            self.link.heartbeat()
            try:
                m = self.link.read()
            except TransferError as e:
                raise LinkLost(str(e)) from None
            if m is not None:
                if m.get_srcSystem() == self.ts:
                    self._handle(m)
                    return m
                continue
            if time.monotonic() - self.st.last_rx > self.link_timeout_s:
                raise LinkLost(f"link to {self.link.url} lost: no message for "
                               f"{self.link_timeout_s:g} s")
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.link.select(min(left, 0.02))

    def wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Read until cond(); FlightError after timeout_s."""
        if not self.wait_for(cond, timeout_s, 0.1):
            raise FlightError(f"{what}: not within {timeout_s:g} s")

    def wait_for(self, cond: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
        """Read until cond() (True) or timeout_s (False)."""
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                return False
            self.recv(poll_s)
        return True

    def _handle(self, m: Any) -> None:
        self.st.last_rx = time.monotonic()
        t = m.get_type()
        fn = self._state_of.get(t)
        if fn is not None:
            fn(m)
        for h in self.handlers.get(t, ()):
            h(m)

    def _position(self, m: Any) -> None:
        st, now = self.st, time.monotonic()
        if self._k_ref is None or m.time_boot_ms < self._k_ref[0]:
            self._k_ref = (int(m.time_boot_ms), now)
        elif now - self._k_ref[1] >= 1.0:  # autopilot seconds per wall second (speed-up)
            k = (m.time_boot_ms - self._k_ref[0]) / 1000.0 / (now - self._k_ref[1])
            self.speed_ratio = k if self.speed_ratio is None else 0.7 * self.speed_ratio + 0.3 * k
            self._k_ref = (int(m.time_boot_ms), now)
        st.time_boot_ms = int(m.time_boot_ms)
        self.rx_wall = now
        x, y, _ = geo.geodetic_to_enu(m.lat / 1e7, m.lon / 1e7, self.home.alt_m, self.home)
        st.xy_m = np.array([float(x), float(y)])
        st.z_m = m.relative_alt / 1000.0
        st.speed_mps = math.hypot(m.vx, m.vy) / 100.0
        # hdg: centidegrees clockwise from north (65535: unknown); ENU yaw: from east, CCW
        st.yaw_rad = 0.0 if m.hdg == 65535 else math.radians(90.0 - m.hdg / 100.0)

    def _servo(self, m: Any) -> None:
        v = getattr(m, f"servo{self.ch}_raw", None) if self.ch <= 16 else None
        if v is not None:
            self.st.pwm_us = int(v)

    def _heartbeat(self, m: Any) -> None:
        if m.get_srcComponent() == self.tc:
            before, st = self.st.custom_mode, self.st
            st.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            st.custom_mode = int(m.custom_mode)
            st.last_heartbeat = st.last_rx
            # A change to the mode just commanded is ours; the old mode lingering for a
            # heartbeat or two after a command is no change at all.
            if self.watch_mode and st.custom_mode not in (before, self.commanded_mode):
                self.watch_mode = False
                raise VehicleAborted(f"aborted by the vehicle: it switched to {st.mode.upper()}"
                                     f"{st.reason()}")

    def _statustext(self, m: Any) -> None:
        self.st.statustext = (self.st.statustext + [str(m.text)])[-20:]
        if self.echo_statustext:
            self.progress(f"autopilot: {m.text}")

    def _mission_current(self, m: Any) -> None:
        self.st.mission_seq = int(m.seq)

    def _wind(self, m: Any) -> None:
        self.st.wind = Wind(float(m.direction), float(m.speed), float(m.speed_z))


class SlotClock:
    """The slot clock on the autopilot's time_boot_ms: t = 0 when `start()` is called (the
    UAV leaves q0), so a SITL speed-up changes nothing."""

    def __init__(self, reader: TelemetryReader):
        self.rx = reader
        self.t0_ms: int | None = None

    @property
    def started(self) -> bool:
        return self.t0_ms is not None

    def start(self) -> None:
        self.t0_ms = self.rx.st.time_boot_ms

    def at_s(self) -> float:
        """The slot clock at the last position message; -1 before start."""
        return -1.0 if self.t0_ms is None else (self.rx.st.time_boot_ms - self.t0_ms) / 1000.0

    def now_s(self) -> float:
        """The slot clock now: the last position message's time plus the wall time since,
        scaled by the measured speed-up (a slow reader would otherwise lag the vehicle)."""
        k = self.rx.speed_ratio or 1.0
        return self.at_s() + min(time.monotonic() - self.rx.rx_wall, 0.5) * k
