"""Baselines of MODEL.md section 4: no optimization, constant powers."""
from __future__ import annotations

import numpy as np

from .objectives import Objective
from .planfile import Plan
from .scenario import Scenario


def straight_path(sc: Scenario) -> np.ndarray:
    """q[n] on the straight line q0 -> qf at constant speed |qf - q0| / T."""
    n = sc.n_slots
    frac = np.arange(1, n + 1) / n
    return sc.q0_m + frac[:, None] * (sc.qf_m - sc.q0_m)


def hover_path(sc: Scenario, target_xy_m: np.ndarray) -> np.ndarray:
    """Fly straight at V to above `target`, hover, then fly straight to qf, arriving at T.

    When the time does not allow the detour, the target is pulled toward the q0-qf segment
    until it does. Whether the UAV may hover there (the ellipse) is the caller's concern.
    """
    n, step = sc.n_slots, sc.step_m
    q0, qf = sc.q0_m, sc.qf_m
    p = np.asarray(target_xy_m, float)[:2]
    d1, d2 = np.linalg.norm(p - q0), np.linalg.norm(qf - p)
    budget = n * step
    if d1 + d2 > budget:
        # Shrink the detour: move p toward the q0-qf segment until the path fits.
        lo, hi = 0.0, 1.0
        t = np.clip(np.dot(p - q0, qf - q0) / max(np.dot(qf - q0, qf - q0), 1e-12), 0, 1)
        base = q0 + t * (qf - q0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            pm = base + mid * (p - base)
            if np.linalg.norm(pm - q0) + np.linalg.norm(qf - pm) <= budget * (1 - 1e-9):
                lo = mid
            else:
                hi = mid
        p = base + lo * (p - base)
        d1, d2 = np.linalg.norm(p - q0), np.linalg.norm(qf - p)
    # Arc length along q0 -> p -> qf: full speed to p, hover for the spare time, full speed
    # on. Sampling s(t) at slot ends keeps every step within V*delta (a chord is never
    # longer than its arc), and s(T) lands exactly on qf.
    v = sc.max_speed_mps
    t = sc.slot_s * np.arange(1, n + 1)
    t_hover = max(0.0, sc.flight_time_s - (d1 + d2) / v)
    s_arc = np.where(t * v <= d1, t * v, d1 + np.clip((t - d1 / v - t_hover) * v, 0.0, d2))
    s_arc[-1] = d1 + d2
    out = np.empty((n, 2))
    first = s_arc <= d1
    rest = ~first
    f1 = s_arc[first] / d1 if d1 > 0 else np.zeros(first.sum())
    f2 = (s_arc[rest] - d1) / d2 if d2 > 0 else np.ones(rest.sum())
    out[first] = q0 + (p - q0) * f1[:, None]
    out[rest] = p + (qf - p) * f2[:, None]
    return out


def constant_powers(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """P_a and P_u at their average limits in every slot."""
    n = sc.n_slots
    return np.full(n, sc.source_power_avg_w), np.full(n, sc.uav_power_avg_w)


def straight(sc: Scenario) -> Plan:
    """Every vehicle straight from its start to its end, at its average powers."""
    if sc.k > 1:
        return _fleet(sc, Objective.STRAIGHT.value, [straight_path(sc.vehicle(k))
                                                     for k in range(sc.k)])
    pa, pu = constant_powers(sc)
    return Plan(sc, Objective.STRAIGHT.value, straight_path(sc), pa, pu)


def hover(sc: Scenario, eve_xy_m: np.ndarray) -> Plan:
    """Every vehicle hovers above Eve as long as its time allows (one UAV: as before). For
    K > 1, vehicle k aims at a point offset from Eve by k * separation_m along y, so the
    hover points are separated."""
    extra = {"eve_m": [float(eve_xy_m[0]), float(eve_xy_m[1]), 0.0]}
    if sc.k > 1:
        eve = np.asarray(eve_xy_m, float)[:2]
        paths = [hover_path(sc.vehicle(k), eve + np.array([0.0, k * sc.separation_m]))
                 for k in range(sc.k)]
        return _fleet(sc, Objective.HOVER.value, paths, extra)
    pa, pu = constant_powers(sc)
    return Plan(sc, Objective.HOVER.value, hover_path(sc, eve_xy_m), pa, pu, extra=extra)


def _fleet(sc: Scenario, objective: str, paths: list, extra: dict | None = None) -> Plan:
    """A fleet baseline: the given paths, P_a and each vehicle's P_u at their averages."""
    pa = constant_powers(sc)[0]
    pu = np.stack([constant_powers(sc.vehicle(k))[1] for k in range(sc.k)])
    return Plan(sc, objective, np.stack(paths), pa, pu, extra=extra or {})
