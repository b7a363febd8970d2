"""The planned track on the slot clock: where the plan is at t, which slot runs, what it asks
of the vehicle. The slot clock starts (t = 0) when the UAV leaves q0; slot n ends at
(n + 1) slot_s at q[n]."""
from __future__ import annotations

import math

import numpy as np

from ..planfile import Plan


def plan_track(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Knots (t, xy) of the planned track: q0 at t = 0, q[n] at (n + 1) slot_s."""
    t = np.concatenate([[0.0], plan.t_s])
    xy = np.vstack([np.asarray(plan.scenario.q0_m, float)[None, :], plan.q_xy_m])
    return t, xy


def plan_xy_at(plan: Plan, t_s: np.ndarray) -> np.ndarray:
    """The planned position (x, y) at slot-clock times t_s (linear between knots)."""
    t, xy = plan_track(plan)
    return np.column_stack([np.interp(t_s, t, xy[:, 0]), np.interp(t_s, t, xy[:, 1])])


def slot_at(plan: Plan, t_s: float) -> int:
    """The slot running at slot-clock time t_s (clipped to the flight)."""
    return int(min(max(math.floor(t_s / plan.slot_s), 0), plan.n_slots - 1))


def plan_limits(plan: Plan) -> tuple[float, float]:
    """Largest speed and acceleration the plan asks for (m/s, m/s^2), q0 included."""
    t, xy = plan_track(plan)
    v = np.diff(xy, axis=0) / np.diff(t)[:, None]
    speed = float(np.max(np.hypot(v[:, 0], v[:, 1]))) if len(v) else 0.0
    acc = float(np.max(np.hypot(*(np.diff(v, axis=0) / plan.slot_s).T))) if len(v) > 1 else 0.0
    return max(speed, plan.scenario.max_speed_mps), acc


def along_track_s(knots_t_s: np.ndarray, knots_xy_m: np.ndarray, xy_m: np.ndarray,
                  t_s: float, window_s: float) -> float:
    """The slot-clock time tau in [t_s - window_s, t_s + window_s] at which the planned track
    passes closest to xy_m (ties, as on a hover, go to the tau nearest t_s). The lateness of
    a vehicle at xy_m at t_s is t_s - tau: positive when it is behind the plan."""
    t, xy = knots_t_s, knots_xy_m
    lo = max(int(np.searchsorted(t, t_s - window_s, side="right")) - 1, 0)
    hi = min(int(np.searchsorted(t, t_s + window_s, side="left")) + 1, len(t) - 1)
    if hi <= lo:
        return float(min(max(t_s, t[0]), t[-1]))
    a, b = xy[lo:hi], xy[lo + 1:hi + 1]
    ta, tb = t[lo:hi], t[lo + 1:hi + 1]
    d = b - a
    len2 = np.einsum("ij,ij->i", d, d)
    f_pos = np.einsum("ij,ij->i", np.asarray(xy_m, float) - a, d) / np.where(len2 > 0, len2, 1.0)
    f_hover = (t_s - ta) / np.maximum(tb - ta, 1e-12)  # a still segment: every f is as close
    f = np.clip(np.where(len2 > 0, f_pos, f_hover), 0.0, 1.0)
    tau = ta + f * (tb - ta)
    dist = np.hypot(*(a + f[:, None] * d - xy_m).T)
    near = dist <= dist.min() + 1e-9
    k = np.flatnonzero(near)[int(np.argmin(np.abs(tau[near] - t_s)))]
    return float(tau[k])
