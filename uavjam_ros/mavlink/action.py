"""Vehicle commands (MAVSDK-Python's `action`): COMMAND_LONG with its ACK, modes, arming,
take-off, the jammer servo and the end action. Every wait reads the link through the
flight's TelemetryReader, so telemetry keeps flowing while a command waits."""
from __future__ import annotations

import sys
import time
from typing import Callable

from ..errors import FlightError
from .telemetry import COPTER_MODES, TelemetryReader
from .transport import mavlink


class Action:
    """Commands to the autopilot of a TelemetryReader's link."""

    def __init__(self, reader: TelemetryReader, progress: Callable[[str], None] | None = None):
        self.rx, self.link, self.st = reader, reader.link, reader.st
        self.progress = progress or (lambda s: sys.stderr.write(s + "\n"))

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0, tries: int = 3,
                check: bool = True) -> int:
        """COMMAND_LONG until its COMMAND_ACK; returns the MAV_RESULT."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(tries):
            self.link.mav.command_long_send(self.rx.ts, self.rx.tc, cmd, attempt, *p)
            deadline = time.monotonic() + timeout_s / tries
            while time.monotonic() < deadline:
                m = self.rx.recv(0.05)
                if m is not None and m.get_type() == "COMMAND_ACK" and int(m.command) == cmd:
                    if check and m.result != mavlink.MAV_RESULT_ACCEPTED:
                        raise FlightError(f"autopilot refused command {cmd}: result {m.result}"
                                          + self.st.reason())
                    return int(m.result)
        raise FlightError(f"no COMMAND_ACK for command {cmd} within {timeout_s:g} s")

    def set_mode(self, name: str, check: bool = True) -> None:
        self.rx.commanded_mode = COPTER_MODES[name]
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     COPTER_MODES[name], check=check)

    def message_interval(self, msg_id: int, rate_hz: float) -> None:
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, int(1e6 / rate_hz))

    def servo(self, channel: int, pwm: int) -> None:
        """DO_SET_SERVO without waiting for the ACK (slot by slot, the clock must not wait)."""
        self.link.mav.command_long_send(self.rx.ts, self.rx.tc, mavlink.MAV_CMD_DO_SET_SERVO, 0,
                                        channel, int(pwm), 0, 0, 0, 0, 0)

    def change_speed(self, speed_mps: float) -> None:
        """DO_CHANGE_SPEED (ground speed) without waiting for the ACK: the mission's speed
        from now on, until its next speed item (or ours)."""
        self.link.mav.command_long_send(self.rx.ts, self.rx.tc, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                                        0, 1, float(speed_mps), -1, 0, 0, 0, 0)

    def arm(self, ready_timeout_s: float, before_arm: Callable[[], None] | None = None) -> None:
        """GUIDED (refused until there is a position estimate), then arm, retrying until the
        autopilot accepts both, with progress. `before_arm` runs once GUIDED is in, with a
        position to check, before the first arming command."""
        deadline = time.monotonic() + ready_timeout_s
        t_start, last_msg = time.monotonic(), ""
        guided = COPTER_MODES["guided"]
        while True:
            res = mavlink.MAV_RESULT_FAILED
            if self.st.custom_mode != guided:
                self.set_mode("guided", check=False)
                self.rx.wait_for(lambda: self.st.custom_mode == guided, 1.5)
            if self.st.custom_mode == guided:
                if before_arm is not None:
                    before_arm()
                    before_arm = None
                res = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, check=False)
                if res == mavlink.MAV_RESULT_ACCEPTED and self.rx.wait_for(lambda: self.st.armed,
                                                                           5.0):
                    self.progress(f"fly: armed in GUIDED after {time.monotonic() - t_start:.1f} s")
                    return
            why = self._arm_refusal(res, guided)
            if time.monotonic() > deadline:
                raise FlightError(f"arming refused for {ready_timeout_s:g} s: {why}")
            if why != last_msg:
                self.progress(f"fly: waiting until the autopilot is ready to arm: {why}")
                last_msg = why
            self.rx.wait_for(lambda: False, 1.0)

    def _arm_refusal(self, res: int, guided: int) -> str:
        """Why arming did not happen: the autopilot's last arming text, else its last text."""
        return (next((s for s in reversed(self.st.statustext) if "Arm" in s), "")
                or self.st.reason().strip(" ()")
                or ("GUIDED refused" if self.st.custom_mode != guided else f"MAV_RESULT {res}"))

    def takeoff(self, alt_m: float) -> None:
        """NAV_TAKEOFF (retried while the motors spool up), then wait for the altitude."""
        deadline = time.monotonic() + 10.0
        # Right after arming the motors are still spooling up and ArduCopter refuses.
        while self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m, check=False) \
                != mavlink.MAV_RESULT_ACCEPTED:
            if time.monotonic() > deadline:
                raise FlightError(f"takeoff refused{self.st.reason()}")
            self.rx.recv(0.3)
        self.progress(f"fly: taking off to {alt_m:g} m")
        self.rx.wait(lambda: self.st.z_m >= alt_m - 1.0, 60 + alt_m, "takeoff")
