"""A naive reference implementation of Algorithm 1 (MODEL.md section 6), for issue 2's benchmark.

It is what a direct port of the paper's CVX code would do: every block step (P_a, P_u, Q)
is a cvxpy problem built from scratch at every step, with every active (slot, region point)
term written out explicitly, compiled by cvxpy and solved by Clarabel. It runs the same
algorithm as `uavjam_ros.solver` (same point set, start, minorants, acceptance test and
stopping rule), but everything is written here from MODEL.md, sharing no code with the
solver: the channel constants, the objective, the active set of max(0, .), the straight
start and every minorant coefficient. Agreement of the two objective histories is a
cross-check of both (test/test_bench_reference.py). From the package it uses only the
scenario, the region's optimization sample (the point set is an input of both) and the plan
constraint check.

    naive_solve(sc, objective="expected", init="straight") -> dict

Only the `expected` and `known` objectives (weighted sums over Eve points) are implemented.

The minorants (nats; W_w the point weights, act[n, w] the active set of max(0, .)):
- P_a: sum_{(n,w) active} W_w [ln(1 + alpha_n P_n) - (ln(1 + beta_nw P0_n) + bhat_nw (P_n - P0_n))]
  (Eve's concave rate replaced by its tangent);
- P_u: sum_{(n,w)} W_w [ln(a_b,n + u_b,n P_n) - tangent of ln(1 + u_b,n P_n)
                        + ln(1 + u_nw P_n) - tangent of ln(a_nw + u_nw P_n)];
- Q (scaled units of 100 m): sum_{(n,w)} W_w [ln z_n(q_n) + lin_n . q_n + c_n
                        + h0_nw + kappa_nw D0_nw - kappa_nw D_nw(q_n)]  - rho/2 |q - q_cur|^2.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable

import cvxpy as cp
import numpy as np

from uavjam_ros.planfile import check_constraints
from uavjam_ros.region import RegionGeometry
from uavjam_ros.scenario import Scenario

#: Constants of MODEL.md section 6, as the solver uses them (written here, not imported).
L = 100.0                       # length scale of the Q step, metres
RHO = 1e-5                      # the proximal weight of the Q step
STEP_MARGIN = 1e-9              # mobility and ellipse margins against interior-point round-off
ELLIPSE_MARGIN_M = 1e-5
MONOTONE_TOL = 1e-12            # a step may not lower the objective by more than this
EULER_FACTOR = math.exp(-0.5772156649015329)   # Bob's bound: E ln(1 + c z) >= ln(1 + c e^-gamma)
SOLVER_OPTS = dict(tol_gap_abs=1e-9, tol_gap_rel=1e-9, tol_feas=1e-9, max_iter=200)


class Problem:
    """The scenario in arrays (MODEL.md sections 1-3), for the reference only."""

    def __init__(self, sc: Scenario, objective: str, eve_xy_m) -> None:
        def watts(dbm: float) -> float:
            return 10.0 ** (dbm / 10.0) / 1000.0

        self.sc = sc
        self.n = int(round(sc.flight_time_s / sc.slot_s))
        self.g0 = 10.0 ** (sc.beta0_db / 10.0)
        psi = sc.path_loss_exponent
        self.h_m = sc.altitude_m
        self.alice = np.array(sc.alice_m[:2], float)
        self.bob = np.array(sc.bob_m[:2], float)
        self.q0 = np.array(sc.uav_start_m, float)
        self.qf = np.array(sc.uav_end_m, float)
        if objective == "known":
            self.points = np.asarray(eve_xy_m, float).reshape(1, 2)
        else:
            self.points = np.array(RegionGeometry.of(sc).optimization_sample(sc.opt_sample_points))
        self.c_ab = self.g0 * math.hypot(*(self.bob - self.alice)) ** -psi
        self.c_aw = self.g0 * np.hypot(*(self.points - self.alice).T) ** -psi
        self.weights = np.full(len(self.points), 1.0 / len(self.points))
        self.pa_max, self.pa_avg = watts(sc.source_power_peak_dbm), watts(sc.source_power_avg_dbm)
        self.pu_max, self.pu_avg = watts(sc.uav_power_peak_dbm), watts(sc.uav_power_avg_dbm)

    def straight_start(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """MODEL.md section 6: the straight line q0 -> qf at constant speed, average powers."""
        frac = np.arange(1, self.n + 1) / self.n
        q = self.q0 + frac[:, None] * (self.qf - self.q0)
        return q, np.full(self.n, self.pa_avg), np.full(self.n, self.pu_avg)

    def objective(self, q, pa, pu) -> float:
        """sum_w W_w (1/N) sum_n max(0, R_b[n] - R_e[n](w)), bits/s/Hz (MODEL.md section 3)."""
        f = _channels(self, q, pa, pu)["f"]
        return float(self.weights @ (np.maximum(0.0, f).sum(axis=0) / self.n) / math.log(2.0))


class StepStats:
    """Where a reference step's time goes: building the cvxpy problem, cvxpy's compilation
    (canonicalization to conic form), and Clarabel itself."""

    def __init__(self) -> None:
        self.build_s = 0.0
        self.compile_s = 0.0
        self.solve_s = 0.0
        self.n_pairs = 0

    def as_dict(self) -> dict[str, float]:
        return {"build_s": self.build_s, "compile_s": self.compile_s, "solve_s": self.solve_s}


def _solve(prob: cp.Problem, stats: StepStats) -> bool:
    t0 = time.perf_counter()
    try:
        prob.solve(solver=cp.CLARABEL, **SOLVER_OPTS)
    except (cp.error.SolverError, ValueError, ArithmeticError):
        stats.solve_s += time.perf_counter() - t0
        return False
    total = time.perf_counter() - t0
    comp = float(getattr(prob, "compilation_time", 0.0) or 0.0)
    st = prob.solver_stats
    inner = float(st.solve_time) if st is not None and st.solve_time is not None else total - comp
    stats.compile_s += max(0.0, total - inner)
    stats.solve_s += inner
    return prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


# ---- channel quantities, written out from MODEL.md section 3 ----------------------------------
def _channels(d, q, pa, pu) -> dict[str, np.ndarray]:
    h2 = d.h_m ** 2
    d_b = ((q - d.bob) ** 2).sum(axis=1) + h2                                   # (N,)
    d_w = ((q[:, None, :] - d.points[None, :, :]) ** 2).sum(axis=2) + h2         # (N, M)
    ub = d.g0 / d_b
    uw = d.g0 / d_w
    sinr_b = EULER_FACTOR * d.c_ab * pa / (pu * ub + 1.0)
    sinr_e = d.c_aw[None, :] * pa[:, None] / (pu[:, None] * uw + 1.0)
    f = np.log1p(sinr_b)[:, None] - np.log1p(sinr_e)
    return {"d_b": d_b, "d_w": d_w, "ub": ub, "uw": uw, "f": f}


def _active_pairs(d, ch, pa, pu) -> tuple[np.ndarray, np.ndarray]:
    """The (slot, point) pairs whose term f (not 0) minorizes max(0, f): f > 0, and at
    P_a = 0 the points where a little power favours Bob."""
    act = ch["f"] > 0
    for n in np.flatnonzero(pa <= 0):
        alpha = EULER_FACTOR * d.c_ab / (pu[n] * ch["ub"][n] + 1.0)
        beta = d.c_aw / (pu[n] * ch["uw"][n] + 1.0)
        act[n] = alpha > beta
    return np.nonzero(act)


def _tidy_power(x: np.ndarray, used: np.ndarray, peak: float, budget: float) -> np.ndarray:
    """Solver output to a feasible power: clip to [0, peak], a slot no term depends on takes
    0 (as the fast solver does), and round-off above the budget is scaled away."""
    x = np.clip(np.asarray(x, float), 0.0, peak)
    x[~used] = 0.0
    if x.sum() > budget:
        x *= budget / x.sum()
    return x


# ---- block steps ----------------------------------------------------------------------------
def _power_problem(obj, x, ns, n: int, peak: float, avg: float, stats: StepStats, t0: float
                   ) -> np.ndarray | None:
    """Maximize `obj` over x = P / peak in [0, 1] with the average-power budget; solve the
    freshly built cvxpy problem and return P (zeros when no pair is active)."""
    prob = cp.Problem(cp.Maximize(obj), [x >= 0, x <= 1, cp.sum(x) <= n * avg / peak])
    stats.build_s += time.perf_counter() - t0
    if len(ns) == 0:
        return np.zeros(n)
    if not _solve(prob, stats) or x.value is None:
        return None
    used = np.bincount(ns, minlength=n) > 0
    return _tidy_power(x.value * peak, used, peak, n * avg)


def pa_step(d, q, pa, pu, stats: StepStats) -> np.ndarray | None:
    t0 = time.perf_counter()
    ch = _channels(d, q, pa, pu)
    ns, ws = _active_pairs(d, ch, pa, pu)
    stats.n_pairs = len(ns)
    n = d.n
    alpha = EULER_FACTOR * d.c_ab / (pu * ch["ub"] + 1.0)
    beta = d.c_aw[None, :] / (pu[:, None] * ch["uw"] + 1.0)
    beta_p = beta[ns, ws]
    bhat_p = beta_p / (1.0 + beta_p * pa[ns])
    wt = d.weights[ws]
    scale = d.pa_max
    x = cp.Variable(n)                      # P_a / peak
    bob = cp.log(1.0 + cp.multiply(alpha * scale, x))
    # one linearized Eve term per active pair
    eve = (np.log1p(beta_p * pa[ns]) - bhat_p * pa[ns]) + cp.multiply(bhat_p * scale, x[ns])
    obj = cp.sum(cp.multiply(wt, bob[ns] - eve))
    return _power_problem(obj, x, ns, n, scale, d.pa_avg, stats, t0)


def pu_step(d, q, pa, pu, stats: StepStats) -> np.ndarray | None:
    t0 = time.perf_counter()
    ch = _channels(d, q, pa, pu)
    ns, ws = _active_pairs(d, ch, pa, pu)
    stats.n_pairs = len(ns)
    n = d.n
    scale = d.pu_max
    ub = ch["ub"] * scale                                  # per unit of scaled power
    uw_p = ch["uw"][ns, ws] * scale
    x0 = pu / scale
    a_b = 1.0 + EULER_FACTOR * d.c_ab * pa
    a_p = 1.0 + d.c_aw[ws] * pa[ns]
    wt = d.weights[ws]
    x = cp.Variable(n)                      # P_u / peak
    bob_log = cp.log(a_b + cp.multiply(ub, x))
    # tangents of the convex parts, -ln(1 + u_b P) and -ln(a_w + u_w P)
    bob_tan = -(np.log1p(ub * x0) + cp.multiply(ub / (1.0 + ub * x0), x - x0))
    g_p = uw_p / (a_p + uw_p * x0[ns])
    eve_tan = -(np.log(a_p + uw_p * x0[ns]) + cp.multiply(g_p, x[ns] - x0[ns]))
    # one cp.log(1 + u_w P) per active pair
    eve_log = cp.log(1.0 + cp.multiply(uw_p, x[ns]))
    obj = cp.sum(cp.multiply(wt, bob_log[ns] + bob_tan[ns] + eve_log + eve_tan))
    return _power_problem(obj, x, ns, n, scale, d.pu_avg, stats, t0)


def q_step(d, q, pa, pu, stats: StepStats) -> np.ndarray | None:
    t0 = time.perf_counter()
    ch = _channels(d, q, pa, pu)
    ns, ws = _active_pairs(d, ch, pa, pu)
    stats.n_pairs = len(ns)
    n = d.n
    sc = d.sc
    qs = q / L
    pts = d.points / L
    h = d.h_m / L
    v = pu * d.g0 / L ** 2                                 # jamming term, scaled
    wt = d.weights[ws]
    s = cp.Variable((n, 2))                               # q / L
    obj = 0
    # Bob, per pair through its slot: ln z_n(q) + lin_n . q_n (for slots with jamming)
    jam_p = v[ns] > 0
    if np.any(jam_p):
        nj = ns[jam_p]
        a_b = EULER_FACTOR * d.c_ab * pa[nj]
        d0 = ch["d_b"][nj] / L ** 2
        gb = 2.0 * (qs[nj] - d.bob / L)
        z0 = (1.0 + a_b) * d0 + v[nj]
        dq = s[nj, :] - qs[nj]
        z = 1.0 + cp.sum(cp.multiply(((1.0 + a_b) / z0)[:, None] * gb, dq), axis=1)
        lin = -cp.sum(cp.multiply(gb / (d0 + v[nj])[:, None], dq), axis=1)
        obj = obj + cp.sum(cp.multiply(wt[jam_p], cp.log(z) + lin))
    # Eve, one -kappa |q_n - w|^2 per active pair
    a_w = d.c_aw[ws] * pa[ns]
    vp = v[ns]
    d0w = ch["d_w"][ns, ws] / L ** 2
    kappa = a_w * vp / ((d0w + vp) * ((1.0 + a_w) * d0w + vp))
    kp = kappa > 0
    if np.any(kp):
        diff = s[ns[kp], :] - pts[ws[kp]]
        obj = obj - cp.sum(cp.multiply((wt[kp] * kappa[kp])[:, None], cp.square(diff)))
    obj = obj - 0.5 * RHO * cp.sum_squares(s - qs)
    step = sc.step_m / L * (1.0 - STEP_MARGIN)
    prev = cp.vstack([np.reshape(d.q0 / L, (1, 2)), s[:-1, :]])
    hcol = np.full((n, 1), h)
    two_a = (2 * sc.ellipse_a_m - ELLIPSE_MARGIN_M) / L
    cons = [cp.norm(s - prev, 2, axis=1) <= step,
            s[n - 1, :] == d.qf / L,
            cp.norm(cp.hstack([s - d.alice / L, hcol]), 2, axis=1)
            + cp.norm(cp.hstack([s - d.bob / L, hcol]), 2, axis=1) <= two_a]
    prob = cp.Problem(cp.Maximize(obj), cons)
    stats.build_s += time.perf_counter() - t0
    if not _solve(prob, stats) or s.value is None:
        return None
    q_new = np.asarray(s.value, float) * L
    q_new[-1] = d.qf
    if not check_constraints(sc, q_new, np.zeros(n), np.zeros(n)).ok:
        return None
    return q_new


# ---- Algorithm 1 ------------------------------------------------------------------------------
def naive_solve(sc: Scenario, objective: str = "expected", *, eve_xy_m=None,
                init: str = "straight",
                progress: Callable[[int, float, dict[str, float]], None] | None = None
                ) -> dict[str, Any]:
    """Block coordinate ascent with cvxpy steps; the same acceptance test and stopping rule
    as the solver's ascent. Returns q, pa, pu, f, history, times (per step name, per iteration),
    breakdown (build/compile/solve seconds per step name), nit, converged, solve_s."""
    if objective not in ("expected", "known"):
        raise ValueError(f"the naive reference implements expected and known, not {objective!r}")
    t_start = time.perf_counter()
    if init != "straight":
        raise ValueError(f"the naive reference starts from the straight line only, not {init!r}")
    d = Problem(sc, objective, None if eve_xy_m is None else np.asarray(eve_xy_m, float)[:2])
    q, pa, pu = d.straight_start()
    f = d.objective(q, pa, pu)
    history = [f]
    steps = (("source_power", pa_step), ("jam_power", pu_step), ("trajectory", q_step))
    times: dict[str, list[float]] = {name: [] for name, _ in steps}
    breakdown = {name: StepStats() for name, _ in steps}
    pairs: dict[str, list[int]] = {name: [] for name, _ in steps}
    converged, it = False, 0
    message = ""
    for it in range(1, sc.max_iterations + 1):
        step_t = {}
        for name, fn in steps:
            t0 = time.perf_counter()
            out = fn(d, q, pa, pu, breakdown[name])
            pairs[name].append(breakdown[name].n_pairs)
            if out is not None:
                cand = {"source_power": (q, out, pu), "jam_power": (q, pa, out),
                        "trajectory": (out, pa, pu)}[name]
                fc = d.objective(*cand)
                if fc >= f - MONOTONE_TOL * max(1.0, abs(f)):
                    q, pa, pu = cand
                    f = fc
            dt = time.perf_counter() - t0
            times[name].append(dt)
            step_t[name] = dt
        prev = history[-1]
        history.append(f)
        rel = abs(f - prev) / max(abs(f), 1e-300) if f != 0 else (0.0 if prev == 0 else math.inf)
        if progress is not None:
            progress(it, f, step_t)
        if rel < sc.rel_tol:
            converged = True
            message = f"relative change {rel:.2e} < rel_tol {sc.rel_tol:g}"
            break
    else:
        message = f"reached max_iterations = {sc.max_iterations}"
    # the solver's plans never jam where Alice is silent (cvxpy leaves up to ~1e-8 W for
    # its 0, so below 1e-6 of the average counts as silent)
    pu = np.where(pa > 1e-6 * d.pa_avg, pu, 0.0)
    return {"q": q, "pa": pa, "pu": pu, "f": d.objective(q, pa, pu), "history": history,
            "times": times, "breakdown": {k: v.as_dict() for k, v in breakdown.items()},
            "pairs": pairs, "nit": it, "converged": converged, "message": message,
            "solve_s": time.perf_counter() - t_start}
