"""Offboard flight (MAVSDK-Python's `offboard`): position + velocity setpoints in GUIDED,
streamed along the plan on the slot clock, with the jammer commanded slot by slot."""
from __future__ import annotations

import sys
import time
from typing import Callable

import numpy as np

from . import geo
from .action import Action
from .geo import Home
from .telemetry import SlotClock, TelemetryReader
from .track import plan_track, slot_at
from .transport import mavlink
from ..planfile import Plan

#: Setpoint gaps longer than this (autopilot seconds) are reported.
GAP_S = 2.5
#: SET_POSITION_TARGET type mask: position + velocity, no acceleration, no yaw (auto yaw).
_POS_VEL_MASK = 64 | 128 | 256 | 1024 | 2048


class Offboard:
    """Setpoints to the autopilot of a TelemetryReader's link, about `home`."""

    def __init__(self, reader: TelemetryReader, action: Action, home: Home,
                 progress: Callable[[str], None] | None = None):
        self.rx, self.act, self.home, self.st = reader, action, home, reader.st
        self.progress = progress or (lambda s: sys.stderr.write(s + "\n"))
        #: Spans of the slot clock (start, end) with no setpoint for over GAP_S (the ground
        #: station was starved of CPU); the vehicle coasts on the last one.
        self.setpoint_gaps: list[tuple[float, float]] = []

    def setpoint(self, xy: np.ndarray, v_xy: np.ndarray, alt_m: float) -> None:
        lat, lon, _ = geo.enu_to_geodetic(float(xy[0]), float(xy[1]), alt_m, self.home)
        e7 = geo.deg_to_e7([float(lat), float(lon)])
        self.rx.link.mav.set_position_target_global_int_send(
            max(self.st.time_boot_ms, 0), self.rx.ts, self.rx.tc,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _POS_VEL_MASK, int(e7[0]), int(e7[1]),
            float(alt_m), float(v_xy[1]), float(v_xy[0]), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def goto(self, xy: np.ndarray, alt_m: float, arrive_m: float, arrive_speed_mps: float,
             timeout_s: float = 600.0, near_m: float = 5.0, near_for_s: float = 10.0) -> str:
        """Hold a setpoint at xy (resent at 5 Hz) until the vehicle is within arrive_m and
        slower than arrive_speed_mps, or (gusts that never allow that) has stayed within
        near_m for near_for_s autopilot seconds: then '' or a one-line note saying so.
        FlightError after timeout_s (wall) either way."""
        t_send, near_since = [-1e9], [None]

        def arrived() -> bool:
            if time.monotonic() - t_send[0] > 0.2:
                self.setpoint(xy, np.zeros(2), alt_m)
                t_send[0] = time.monotonic()
            d = float(np.hypot(*(self.st.xy_m - xy)))
            if d <= arrive_m and self.st.speed_mps <= arrive_speed_mps:
                return True
            if d > near_m:
                near_since[0] = None
            elif near_since[0] is None:
                near_since[0] = self.st.time_boot_ms
            return (near_since[0] is not None
                    and self.st.time_boot_ms - near_since[0] >= 1000 * near_for_s)
        self.rx.wait(arrived, timeout_s, "reaching q0")
        d = float(np.hypot(*(self.st.xy_m - xy)))
        if d <= arrive_m and self.st.speed_mps <= arrive_speed_mps:
            return ""
        return (f"q0 best effort: {d:.1f} m off and {self.st.speed_mps:.1f} m/s after "
                f"{near_for_s:g} s within {near_m:g} m (tolerance {arrive_m:g} m)")

    def follow(self, plan: Plan, clock: SlotClock, pwm_per_slot: np.ndarray, servo_channel: int,
               lead_s: float, on_tick: Callable[[float], tuple[Plan, np.ndarray] | None]
               | None = None, hold: tuple[float, float] | None = None) -> None:
        """Stream the plan from the slot clock's start to T: per new position message, the
        setpoint lead_s ahead with its segment's velocity (feed-forward), and the slot's
        jammer PWM. on_tick(t) may return a new (plan, PWM per slot) to follow from then on
        (the closed loop's replanned schedule, same slots). hold = (start, duration): hold
        the vehicle where it is then (a rehearsed lag)."""
        alt = float(plan.scenario.altitude_m)
        knots_t, knots_xy, vel = _knots(plan)
        T = plan.n_slots * plan.slot_s
        last_slot, last_ms, t_last_sp = -1, -1, 0.0
        held: np.ndarray | None = None
        while True:
            m = self.rx.recv(0.5)
            while m is not None:  # drain first: a setpoint for a stale message is worse than none
                m = self.rx.recv(0.0)
            if self.st.time_boot_ms == last_ms:
                continue
            last_ms = self.st.time_boot_ms
            t = clock.now_s()
            if t >= T:
                break
            new = on_tick(t) if on_tick is not None else None
            if new is not None:
                plan, pwm_per_slot = new
                knots_t, knots_xy, vel = _knots(plan)
                last_slot = -1  # the new schedule's PWM now
            n = slot_at(plan, t)
            if n != last_slot:
                self.act.servo(servo_channel, int(pwm_per_slot[n]))
                last_slot = n
                if n % max(1, plan.n_slots // 10) == 0:
                    self.progress(f"fly: slot {n}/{plan.n_slots} t={t:.1f} s")
            if hold is not None and hold[0] <= t < hold[0] + hold[1]:
                held = np.array(self.st.xy_m) if held is None else held
                self.setpoint(held, np.zeros(2), alt)
            else:
                tl = min(t + lead_s, T)
                k = min(int(np.searchsorted(knots_t, tl, side="right")) - 1, len(vel) - 1)
                xy = np.array([np.interp(tl, knots_t, knots_xy[:, 0]),
                               np.interp(tl, knots_t, knots_xy[:, 1])])
                self.setpoint(xy, vel[k], alt)
            if t - t_last_sp > GAP_S:
                self.setpoint_gaps.append((round(t_last_sp, 3), round(t, 3)))
            t_last_sp = t


def _knots(plan: Plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The planned track's knots (t, xy) and each segment's velocity (m/s)."""
    knots_t, knots_xy = plan_track(plan)
    return knots_t, knots_xy, np.diff(knots_xy, axis=0) / np.diff(knots_t)[:, None]
