"""Autopilot parameters (MAVSDK-Python's `param`): PARAM_SET until the PARAM_VALUE echo."""
from __future__ import annotations

import time

from ..errors import FlightError
from .telemetry import TelemetryReader
from .transport import mavlink


class Param:
    """Sets parameters on the autopilot of a TelemetryReader's link."""

    def __init__(self, reader: TelemetryReader):
        self.rx, self.link = reader, reader.link

    def set(self, name: str, value: float, timeout_s: float = 3.0) -> None:
        """PARAM_SET (three tries) until PARAM_VALUE echoes `name`; FlightError when the
        autopilot keeps another value or does not answer."""
        for _ in range(3):
            self.link.mav.param_set_send(self.rx.ts, self.rx.tc, name.encode(), float(value),
                                         mavlink.MAV_PARAM_TYPE_REAL32)
            deadline = time.monotonic() + timeout_s / 3
            while time.monotonic() < deadline:
                m = self.rx.recv(0.05)
                if m is not None and m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    if abs(m.param_value - value) > 1e-3 * max(1.0, abs(value)):
                        raise FlightError(f"autopilot kept {name} = {m.param_value:g}, "
                                          f"asked {value:g}")
                    return
        raise FlightError(f"no PARAM_VALUE for {name} within {timeout_s:g} s")

    def get(self, name: str, timeout_s: float = 2.0) -> float | None:
        """PARAM_REQUEST_READ (two tries): the value, or None when the autopilot has no
        such parameter (ArduPilot does not answer for unknown names)."""
        for _ in range(2):
            self.link.mav.param_request_read_send(self.rx.ts, self.rx.tc, name.encode(), -1)
            deadline = time.monotonic() + timeout_s / 2
            while time.monotonic() < deadline:
                m = self.rx.recv(0.05)
                if m is not None and m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    return float(m.param_value)
        return None
