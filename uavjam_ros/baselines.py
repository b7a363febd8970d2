"""Baselines of MODEL.md section 4: no optimization, constant powers."""
from __future__ import annotations

import numpy as np

from .planfile import Plan
from .scenario import Scenario


def straight_path(sc: Scenario) -> np.ndarray:
    """q[n] on the straight line q0 -> qf at constant speed |qf - q0| / T."""
    n = sc.n_slots
    frac = np.arange(1, n + 1) / n
    return sc.q0_m + frac[:, None] * (sc.qf_m - sc.q0_m)


def hover_path(sc: Scenario, target_xy_m: np.ndarray) -> np.ndarray:
    """Fly straight at V to above `target`, hover, then fly straight to qf, arriving at T.

    The target is pulled back along the q0 -> target -> qf detour when the time does not
    allow reaching it (the point is then the farthest reachable one on the way), and onto the
    ellipse-feasible side is the caller's concern: the target is taken as given.
    """
    n, step = sc.n_slots, sc.step_m
    q0, qf = sc.q0_m, sc.qf_m
    p = np.asarray(target_xy_m, float)[:2]
    d1, d2 = np.linalg.norm(p - q0), np.linalg.norm(qf - p)
    budget = n * step
    if d1 + d2 > budget:
        # Shrink the detour: move p toward the q0-qf segment until the path fits.
        lo, hi = 0.0, 1.0
        base = q0 + np.clip(np.dot(p - q0, qf - q0) / max(np.dot(qf - q0, qf - q0), 1e-12), 0, 1) * (qf - q0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            pm = base + mid * (p - base)
            if np.linalg.norm(pm - q0) + np.linalg.norm(qf - pm) <= budget * (1 - 1e-9):
                lo = mid
            else:
                hi = mid
        p = base + lo * (p - base)
        d1, d2 = np.linalg.norm(p - q0), np.linalg.norm(qf - p)
    # Arc length s(t) along the polyline q0 -> p -> qf; hover at p for the spare time.
    n1 = int(np.ceil(d1 / step - 1e-12))
    n2 = int(np.ceil(d2 / step - 1e-12))
    n_hover = n - n1 - n2
    if n_hover < 0:  # only when d1 + d2 is within a slot of the budget: split evenly
        n1 = int(np.floor(n * d1 / (d1 + d2)))
        n2 = n - n1
        n_hover = 0
    out = np.empty((n, 2))
    for k in range(n1):
        out[k] = q0 + (p - q0) * min(1.0, (k + 1) / n1)
    out[n1:n1 + n_hover] = p
    for k in range(n2):
        out[n1 + n_hover + k] = p + (qf - p) * (k + 1) / n2
    return out


def constant_powers(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """P_a and P_u at their average limits in every slot."""
    n = sc.n_slots
    return np.full(n, sc.source_power_avg_w), np.full(n, sc.uav_power_avg_w)


def straight(sc: Scenario) -> Plan:
    pa, pu = constant_powers(sc)
    return Plan(sc, "straight", straight_path(sc), pa, pu)


def hover(sc: Scenario, eve_xy_m: np.ndarray) -> Plan:
    pa, pu = constant_powers(sc)
    return Plan(sc, "hover", hover_path(sc, eve_xy_m), pa, pu,
                extra={"eve_m": [float(eve_xy_m[0]), float(eve_xy_m[1]), 0.0]})
