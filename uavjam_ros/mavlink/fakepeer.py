"""A small scripted autopilot on 127.0.0.1, for tests and demos without SITL.

It speaks just enough of the mission protocol (upload, download, clear) and can misbehave on
purpose: go silent after some items, refuse the upload (NACK), or require MAVLink 2 signing.
It can also send GLOBAL_POSITION_INT, as an autopilot streams it. Tests of the protocol
against an independent implementation use mavsdk's MissionRawServer instead; this peer is for
the failure cases that mavsdk cannot be made to produce.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from .mission import MissionItem  # noqa: E402

mavlink = mavutil.mavlink


@dataclass
class PeerBehaviour:
    """How the fake autopilot behaves (defaults: a well-behaved ArduPilot)."""

    #: Answer with MISSION_REQUEST (ArduPilot) or MISSION_REQUEST_INT (PX4, MAVSDK).
    request_int: bool = False
    #: Stop sending anything at all once this many items have been received.
    silent_after_items: int | None = None
    #: Answer MISSION_COUNT with this MAV_MISSION_RESULT instead of a request.
    nack_on_count: int | None = None
    #: Sign outgoing packets and refuse unsigned ones with this 32-byte key.
    signing_key: bytes | None = None
    #: Change this field of this item (seq, field, value) when it is read back.
    corrupt_readback: tuple[int, str, Any] | None = None
    heartbeat_period_s: float = 0.2


@dataclass
class PeerState:
    received: list[MissionItem] = field(default_factory=list)
    stored: list[MissionItem] = field(default_factory=list)
    uploads_completed: int = 0
    clears: int = 0
    counts: list[int] = field(default_factory=list)


class FakeAutopilot:
    """`udpin` on 127.0.0.1 (an ephemeral port unless given); run() in a thread."""

    def __init__(self, behaviour: PeerBehaviour | None = None, port: int = 0,
                 system_id: int = 1, component_id: int = 1):
        self.b = behaviour or PeerBehaviour()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=system_id,
                                               source_component=component_id)
        self.port = self.conn.port.getsockname()[1]
        if self.b.signing_key is not None:
            self.conn.setup_signing(self.b.signing_key, sign_outgoing=True)
        self.state = PeerState()
        self.silent = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="fake-autopilot", daemon=True)
        self._expected = 0
        self._count = 0

    @property
    def url(self) -> str:
        """The URL a ground station uses to reach this peer."""
        return f"udpout:127.0.0.1:{self.port}"

    def start(self) -> "FakeAutopilot":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self.conn.close()

    def __enter__(self) -> "FakeAutopilot":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def send_position(self, lat_e7: int, lon_e7: int, alt_mm: int, relative_alt_mm: int,
                      time_boot_ms: int = 0) -> None:
        """One GLOBAL_POSITION_INT, as an autopilot streams it (to every client seen)."""
        with self._lock:
            self.conn.mav.global_position_int_send(time_boot_ms, lat_e7, lon_e7, alt_mm,
                                                   relative_alt_mm, 0, 0, 0, 65535)

    # ---- loop ----------------------------------------------------------------------------
    def _send(self, fn: str, *args: Any) -> None:
        if self.silent:
            return
        with self._lock:
            getattr(self.conn.mav, fn)(*args)

    def _run(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_hb >= self.b.heartbeat_period_s and self.conn.clients:
                last_hb = now
                self._heartbeat()
            if self.conn.clients:
                self._tick(now)
            try:
                m = self.conn.recv_msg()
            except OSError:
                m = None
            if m is None:
                self.conn.select(0.02)
                continue
            self._handle(m)

    def _heartbeat(self) -> None:
        self._send("heartbeat_send", mavlink.MAV_TYPE_QUADROTOR,
                   mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mavlink.MAV_STATE_STANDBY)

    def _tick(self, now: float) -> None:
        """Called every loop once a client is seen (FakeVehicle streams telemetry here)."""

    def _request(self, seq: int, sender: Any) -> None:
        fn = "mission_request_int_send" if self.b.request_int else "mission_request_send"
        self._send(fn, sender[0], sender[1], seq, 0)

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        sender = (m.get_srcSystem(), m.get_srcComponent())
        if t == "MISSION_COUNT":
            self.state.counts.append(int(m.count))
            if self.b.nack_on_count is not None:
                self._send("mission_ack_send", sender[0], sender[1], self.b.nack_on_count, 0)
                return
            self._count, self._expected = int(m.count), 0
            self.state.received = []
            self._request(0, sender)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if m.seq != self._expected or self._count == 0:
                self._request(self._expected, sender)  # out of order: ask again for ours
                return
            self.state.received.append(MissionItem.from_msg(m))
            self._expected += 1
            silent = self.b.silent_after_items
            if silent is not None and self._expected >= silent:
                self.silent = True
                return
            if self._expected < self._count:
                self._request(self._expected, sender)
            else:
                self.state.stored = list(self.state.received)
                self.state.uploads_completed += 1
                self._count = 0
                self._send("mission_ack_send", sender[0], sender[1], mavlink.MAV_MISSION_ACCEPTED,
                           0)
        elif t == "MISSION_REQUEST_LIST":
            self._send("mission_count_send", sender[0], sender[1], len(self.state.stored), 0)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if 0 <= m.seq < len(self.state.stored):
                it = self.state.stored[m.seq]
                if self.b.corrupt_readback and self.b.corrupt_readback[0] == it.seq:
                    it = replace(it, **{self.b.corrupt_readback[1]: self.b.corrupt_readback[2]})
                self._send("mission_item_int_send", sender[0], sender[1], it.seq, it.frame,
                           it.command, it.current, it.autocontinue, it.param1, it.param2,
                           it.param3, it.param4, it.x, it.y, it.z, it.mission_type)
        elif t == "MISSION_CLEAR_ALL":
            self.state.stored = []
            self.state.clears += 1
            self._send("mission_ack_send", sender[0], sender[1], mavlink.MAV_MISSION_ACCEPTED, 0)


@dataclass
class VehicleBehaviour:
    """A FakeVehicle's flight: where it stands, how fast its clock runs, what it does alone."""

    lat_e7: int = -353632620  # CMAC, the default home
    lon_e7: int = 1491652370
    #: Autopilot seconds per wall second (time_boot_ms), like a SITL speed-up.
    speedup: float = 20.0
    position_hz: float = 25.0
    #: Switch to this custom mode on its own this many autopilot seconds after arming.
    own_mode: int | None = None
    own_mode_after_s: float = 0.0
    own_mode_text: str = "Fence Breach"


class FakeVehicle(FakeAutopilot):
    """A copter reduced to what `fly` needs, for fault tests without SITL: COMMAND_LONG is
    acknowledged (DO_SET_MODE sets the mode, arming arms, NAV_TAKEOFF climbs at once),
    PARAM_SET is echoed, a position setpoint is reached at once, and GLOBAL_POSITION_INT
    streams on a clock `speedup` times the wall's. `modes` lists every DO_SET_MODE heard."""

    def __init__(self, vehicle: VehicleBehaviour | None = None, port: int = 0,
                 system_id: int = 1):
        super().__init__(PeerBehaviour(heartbeat_period_s=0.05), port, system_id)
        self.v = vehicle or VehicleBehaviour()
        self.lat_e7, self.lon_e7, self.rel_alt_mm = self.v.lat_e7, self.v.lon_e7, 0
        self.custom_mode, self.armed = 0, False  # STABILIZE, disarmed
        self.modes: list[int] = []
        self._t0 = time.monotonic()
        self._armed_ms: int | None = None
        self._last_pos = 0.0

    def boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000 * self.v.speedup)

    def _heartbeat(self) -> None:
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        self._send("heartbeat_send", mavlink.MAV_TYPE_QUADROTOR,
                   mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, flags, self.custom_mode,
                   mavlink.MAV_STATE_ACTIVE)

    def _tick(self, now: float) -> None:
        ms, v = self.boot_ms(), self.v
        if (v.own_mode is not None and self._armed_ms is not None
                and ms - self._armed_ms >= 1000 * v.own_mode_after_s
                and self.custom_mode != v.own_mode):
            self.custom_mode, self._armed_ms = v.own_mode, None
            self._send("statustext_send", mavlink.MAV_SEVERITY_CRITICAL, v.own_mode_text.encode())
        if now - self._last_pos >= 1.0 / v.position_hz:
            self._last_pos = now
            self._send("global_position_int_send", ms, self.lat_e7, self.lon_e7,
                       self.rel_alt_mm, self.rel_alt_mm, 0, 0, 0, 65535)

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        if t == "COMMAND_LONG":
            self._command(m)
        elif t == "PARAM_SET":
            self._send("param_value_send", m.param_id.encode(), m.param_value, m.param_type, 1, 0)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self.lat_e7, self.lon_e7 = int(m.lat_int), int(m.lon_int)
        else:
            super()._handle(m)

    def _command(self, m: Any) -> None:
        c = int(m.command)
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            self.custom_mode = int(m.param2)
            self.modes.append(self.custom_mode)
        elif c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = m.param1 == 1
            self._armed_ms = self.boot_ms() if self.armed else None
        elif c == mavlink.MAV_CMD_NAV_TAKEOFF:
            self.rel_alt_mm = int(m.param7 * 1000)
        if c != mavlink.MAV_CMD_DO_SET_SERVO:
            self._send("command_ack_send", c, mavlink.MAV_RESULT_ACCEPTED, 0, 0,
                       m.get_srcSystem(), m.get_srcComponent())
