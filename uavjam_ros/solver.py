"""Algorithm 1 (MODEL.md section 6): block coordinate ascent with successive convex
approximation over Alice's power P_a, the UAV's jamming power P_u and its path Q.

API (stable; others build on it):
    solve(sc, objective="expected", *, eve_xy_m=None, init=None, progress=None,
          should_stop=None) -> SolveResult
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .planfile import Plan
from .scenario import Scenario

from .objectives import BASELINES, SOLVED as OBJECTIVES, ObjectiveError


@dataclass
class IterationInfo:
    """What `progress` receives after every iteration."""

    iteration: int
    objective_bps_hz: float
    rel_change: float
    step_times_s: dict[str, float]
    start: str = ""


@dataclass
class SolveResult:
    """scipy.optimize-style result: `x` is the plan, `fun` the objective it reached."""

    plan: Plan
    fun: float
    nit: int
    success: bool
    converged: bool
    message: str
    history: list[float] = field(default_factory=list)
    step_times_s: dict[str, list[float]] = field(default_factory=dict)
    solve_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def x(self) -> Plan:
        return self.plan


ProgressFn = Callable[[IterationInfo], None]


# ======================================================================================
# Implementation
# ======================================================================================
import math  # noqa: E402


from . import baselines, models  # noqa: E402
from .errors import UsageError  # noqa: E402
from .conic import ConicError, ConicProblem, solve_with_retries  # noqa: E402
from .planfile import POS_TOL_M, check_constraints  # noqa: E402
from .region import RegionGeometry  # noqa: E402

#: Length scale of the conic Q step: 100 m keeps distances and D ~ O(1) (MODEL.md section 6).
LENGTH_SCALE_M = 100.0
#: Margins that keep interior-point round-off inside the 1e-6 m tolerance of a plan.
STEP_MARGIN = 1e-9
ELLIPSE_MARGIN_M = 1e-5
#: A block step may not lower the true objective by more than this (solver round-off).
MONOTONE_TOL = 1e-12
VERSION = "bca-sca/1"
#: The worst objective's phase 1 (see _Data.clip) gives up after this many iterations.
PHASE1_MAX_ITERATIONS = 40


class _Data:
    """Everything fixed during one solve: the scenario in arrays, and the Eve point set."""

    def __init__(self, sc: Scenario, objective: str, eve_xy_m: np.ndarray | None) -> None:
        if objective not in OBJECTIVES:
            raise ObjectiveError(f"objective: must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
        self.sc = sc
        self.objective = objective
        self.n = sc.n_slots
        self.g0 = sc.gamma0
        self.h_m = sc.altitude_m
        self.alice = np.array(sc.alice_m[:2])
        self.bob = np.array(sc.bob_m[:2])
        self.q0 = sc.q0_m
        self.qf = sc.qf_m
        psi = sc.path_loss_exponent
        self.c_ab = float(models.ground_gain(np.linalg.norm(self.bob - self.alice), self.g0, psi))
        if objective == "known":
            if eve_xy_m is None:
                raise ObjectiveError("eve: the known objective needs an Eve position X,Y")
            self.points = np.asarray(eve_xy_m, float).reshape(1, 2)[:, :2]
            self.point_set = "the given Eve position"
        else:
            geo = RegionGeometry.of(sc)
            self.points = np.asarray(geo.optimization_sample(sc.opt_sample_points))
            self.point_set = f"stratified optimization sample ({len(self.points)} points)"
        self.c_aw = models.ground_gain(np.linalg.norm(self.points - self.alice, axis=1), self.g0, psi)
        impossible = models.secrecy_impossible(self.c_aw, self.c_ab,
                                               np.linalg.norm(self.points - self.bob, axis=1), self.h_m)
        #: Points where no plan can give positive secrecy (models.secrecy_impossible).
        self.n_impossible = int(impossible.sum())
        self.n_sample = len(self.points)
        if objective == "worst" and self.n_impossible:
            # min over E is then 0 for every plan: every plan is optimal, and we break the
            # tie by the worst case over the points that can be protected.
            keep = ~impossible
            if not np.any(keep):
                raise ValueError("worst: no point of Eve's region can be given positive secrecy "
                                 "by any plan in this scenario")
            self.points, self.c_aw = self.points[keep], self.c_aw[keep]
            self.point_set += (f", of which {self.n_impossible} can never have positive secrecy "
                               f"(kept out: the optimized worst case is over the other {keep.sum()})")
        self.weights = np.full(len(self.points), 1.0 / len(self.points))
        #: False in a first phase, from a start whose objective is 0: there max(0, .) is
        #: flat, so points with no secure slot yet use a lower bound (_phase1_active).
        self.clip = True
        self._memo: list = []
        #: Clarabel's stop statuses in the Q steps, counted (retries show as soft stops).
        self.conic_statuses: dict[str, int] = {}
        self.pa_max, self.pa_avg = sc.source_power_peak_w, sc.source_power_avg_w
        self.pu_max, self.pu_avg = sc.uav_power_peak_w, sc.uav_power_avg_w

    # -- channel quantities of the current iterate ----------------------------------------
    def state(self, q, pa, pu) -> dict[str, np.ndarray]:
        """Distances and rates (nats) of an iterate; the last few are memoized because each
        block step and each objective check asks for the same ones."""
        for key, val in self._memo:
            if all(np.array_equal(a, b) for a, b in zip(key, (q, pa, pu))):
                return val
        val = self._state(q, pa, pu)
        self._memo = [((q.copy(), pa.copy(), pu.copy()), val)] + self._memo[:2]
        return val

    def _state(self, q, pa, pu) -> dict[str, np.ndarray]:
        d_b = models.uav_sq_dist_m2(q, self.bob, self.h_m)
        d_w = models.uav_sq_dist_m2(q[:, None, :], self.points[None], self.h_m)
        rb = models.rate_nats(models.bob_sinr(pa, pu, d_b, self.c_ab, self.g0))
        re = models.rate_nats(models.eve_sinr(pa[:, None], pu[:, None], d_w, self.c_aw[None], self.g0))
        return {"d_b": d_b, "d_w": d_w, "rb": rb, "re": re, "f": rb[:, None] - re}

    def objective_value(self, q, pa, pu) -> float:
        """The true objective (with the per-slot max(0, .)), bits/s/Hz."""
        if self.objective == "paper":
            d_b = models.uav_sq_dist_m2(q, self.bob, self.h_m)
            h_b = models.paper_bob_gain(pu, d_b, self.c_ab, self.g0)
            return float(models.paper_rate_bits(h_b, pa, self.sc.eve_mean_gain).mean())
        f = self.state(q, pa, pu)["f"]
        if self.clip:
            s_w = np.maximum(0.0, f).mean(axis=0) / models.LN2
        else:
            s_w = np.where(self._phase1_active(f), f, 0.0).sum(axis=0) / (self.n * models.LN2)
        if self.objective == "worst":
            return float(s_w.min())
        return float(self.weights @ s_w)

    def _phase1_active(self, f: np.ndarray) -> np.ndarray:
        """Phase 1: a point with no secure slot takes its best N/20 slots, whose sum of
        R_b - R_e (a lower bound of its S) the steps then push up."""
        act = f > 0
        dead = ~act.any(axis=0)
        if np.any(dead):
            k = max(1, self.n // 20)
            top = np.argpartition(-f[:, dead], k - 1, axis=0)[:k]
            sub = np.zeros((self.n, int(dead.sum())), bool)
            np.put_along_axis(sub, top, True, axis=0)
            act[:, dead] = sub
        return act

    def active(self, st, pa, pu) -> np.ndarray:
        """Per (slot, point): use f (not 0) as the minorant of max(0, f).

        Both are tight where f = 0; at P_a = 0 we pick f for the points where a little
        power favours Bob (dR_b/dP_a > dR_e/dP_a), so idle slots can come back to life.
        """
        f = st["f"]
        if not self.clip:
            return self._phase1_active(f)
        act = f > 0
        idle = pa <= 0
        if np.any(idle):
            alpha = models.BOB_BOUND_FACTOR * self.c_ab / (pu[idle] * self.g0 / st["d_b"][idle] + 1.0)
            beta = self.c_aw[None] / (pu[idle, None] * self.g0 / st["d_w"][idle] + 1.0)
            act[idle] = alpha[:, None] > beta
        return act


# ---- separable power steps -----------------------------------------------------------------
def _budget_split(x_of_lam: Callable[[float], tuple[np.ndarray, np.ndarray]], budget: float,
                  lam_hi: float) -> np.ndarray:
    """max sum f_n(x_n) s.t. sum x <= budget, through the multiplier lam of the budget.

    x_of_lam(lam) returns x(lam) (non-increasing) and dx/dlam; the root of
    sum x(lam) = budget is found by Newton's method kept inside a bisection bracket.
    """
    x, _ = x_of_lam(0.0)
    if x.sum() <= budget:
        return x
    lo, hi = 0.0, max(lam_hi, 1e-300)
    while x_of_lam(hi)[0].sum() > budget:
        lo, hi = hi, hi * 4.0
    lam = 0.5 * (lo + hi)
    for _ in range(200):
        x, dx = x_of_lam(lam)
        f = x.sum() - budget
        if abs(f) <= 1e-12 * budget:
            break
        if f > 0:
            lo = lam
        else:
            hi = lam
        slope = dx.sum()
        nxt = lam - f / slope if slope < 0 else 0.5 * (lo + hi)
        if not (lo < nxt < hi):
            nxt = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * hi:
            break
        lam = nxt
    if x.sum() > budget:  # the last point may sit on the wrong side by round-off
        x = x * (budget / x.sum())
    return x


def _root_decreasing(grad, hess, hi: np.ndarray, lam: float, iters: int = 100
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Per slot, the x in [0, hi] where the decreasing grad(x, idx) equals lam.

    Safeguarded Newton (bisection when a Newton step leaves the bracket), on the slots not
    yet converged only, to a tolerance of 1e-12 of the upper bound. The gradients here are
    convex as well as decreasing, so Newton started at the left end climbs to the root
    without overshooting.
    """
    n = len(hi)
    x = np.zeros(n)
    dx = np.zeros(n)
    all_idx = np.arange(n)
    g_hi = grad(hi.copy(), all_idx) - lam
    # Strict: a slot whose gradient is 0 everywhere (no term depends on it) takes 0, so
    # x(lam) has no jump at lam = 0 and unused budget stays unused.
    x[g_hi > 0] = hi[g_hi > 0]
    g_lo = grad(np.zeros(n), all_idx) - lam
    idx = np.flatnonzero((g_lo > 0) & (g_hi <= 0))
    lo_b, hi_b = np.zeros(idx.size), hi[idx].copy()
    xi = lo_b.copy() if hess is not None else 0.5 * (lo_b + hi_b)
    tol = 1e-12 * hi[idx]
    for _ in range(iters):
        if idx.size == 0:
            break
        g = grad(xi, idx) - lam
        up = g > 0
        lo_b = np.where(up, xi, lo_b)
        hi_b = np.where(up, hi_b, xi)
        if hess is not None:
            h = hess(xi, idx)
            with np.errstate(divide="ignore", invalid="ignore"):
                xn = xi - g / h
                dxi = 1.0 / h
            bad = ~np.isfinite(xn) | (xn < lo_b) | (xn > hi_b)
            xn[bad] = 0.5 * (lo_b[bad] + hi_b[bad])
        else:
            xn = 0.5 * (lo_b + hi_b)
            dxi = np.zeros_like(xn)
        done = (np.abs(xn - xi) <= tol) | (hi_b - lo_b <= tol)
        x[idx[done]] = xn[done]
        dx[idx[done]] = np.where(np.isfinite(dxi[done]), dxi[done], 0.0)
        keep = ~done
        idx, xi, lo_b, hi_b, tol = idx[keep], xn[keep], lo_b[keep], hi_b[keep], tol[keep]
    if idx.size:
        x[idx] = xi
    return x, dx


def _pa_step(d: _Data, q, pa, pu) -> np.ndarray:
    if d.objective == "paper":
        d_b = models.uav_sq_dist_m2(q, d.bob, d.h_m)
        h_b = models.paper_bob_gain(pu, d_b, d.c_ab, d.g0)
        y_e = d.sc.eve_mean_gain
        hi = np.full(d.n, d.pa_max)
        grad = lambda x, idx: models.paper_rate_dp(h_b[idx], x, y_e)  # concave in P_a
        lam_hi = float(grad(np.zeros(d.n), np.arange(d.n)).max())
        return _budget_split(lambda lam: _root_decreasing(grad, None, hi, lam, iters=60),
                             d.n * d.pa_avg, lam_hi)
    st = d.state(q, pa, pu)
    wmat = d.weights[None] * d.active(st, pa, pu)
    alpha = models.BOB_BOUND_FACTOR * d.c_ab / (pu * d.g0 / st["d_b"] + 1.0)
    beta = d.c_aw[None] / (pu[:, None] * d.g0 / st["d_w"] + 1.0)
    k = wmat.sum(axis=1)
    # Eve's rate ln(1 + beta P) is concave in P: its tangent is an upper bound.
    s = (wmat * beta / (1.0 + beta * pa[:, None])).sum(axis=1)
    live = k > 0

    def x_of(lam: float) -> tuple[np.ndarray, np.ndarray]:
        x = np.zeros(d.n)
        dx = np.zeros(d.n)
        with np.errstate(divide="ignore"):
            x[live] = k[live] / (s[live] + lam) - 1.0 / alpha[live]
            dx[live] = -k[live] / (s[live] + lam) ** 2
        inside = (x > 0) & (x < d.pa_max)
        return np.clip(x, 0.0, d.pa_max), np.where(inside, dx, 0.0)

    lam_hi = float(np.max(k * alpha - s)) if np.any(live) else 1.0
    return _budget_split(x_of, d.n * d.pa_avg, lam_hi)


def _pu_step(d: _Data, q, pa, pu) -> np.ndarray:
    hi = np.full(d.n, d.pu_max)
    if d.objective == "paper":
        # The true per-slot objective; its exact gradient (chain rule through h_b).
        d_b = models.uav_sq_dist_m2(q, d.bob, d.h_m)
        u_b = d.g0 / d_b
        y_e = d.sc.eve_mean_gain

        def grad(x, idx):
            h_b = models.paper_bob_gain(x, d_b[idx], d.c_ab, d.g0)
            dh = -d.c_ab * u_b[idx] / (x * u_b[idx] + 1.0) ** 2
            return models.paper_rate_dhb(h_b, pa[idx], y_e) * dh

        lam_hi = max(float(grad(np.zeros(d.n), np.arange(d.n)).max()), 1e-12)
        return _budget_split(lambda lam: _root_decreasing(grad, None, hi, lam, iters=60),
                             d.n * d.pu_avg, lam_hi)
    st = d.state(q, pa, pu)
    wmat = d.weights[None] * d.active(st, pa, pu)
    u_b = d.g0 / st["d_b"]
    u_w = d.g0 / st["d_w"]
    a_b = 1.0 + models.BOB_BOUND_FACTOR * d.c_ab * pa
    a_w = 1.0 + d.c_aw[None] * pa[:, None]
    k = wmat.sum(axis=1)
    # ln(1 + u_b P) and ln(a_w + u_w P) enter with a minus sign: tangents bound them above.
    s = k * u_b / (1.0 + u_b * pu) + (wmat * u_w / (a_w + u_w * pu[:, None])).sum(axis=1)

    # The kept Eve terms as a list of active (slot, point) pairs: work per Newton step is
    # proportional to the pairs, not to N x M dense temporaries.
    ps, pw = np.nonzero(wmat)
    pu_w, pweight = u_w[ps, pw], wmat[ps, pw]
    x_full = np.zeros(d.n)

    def _pairs(x, idx, power):
        x_full[idx] = x
        if len(idx) < d.n:
            member = np.zeros(d.n, bool)
            member[idx] = True
            sel = member[ps]
        else:
            sel = slice(None)
        sl, uu, ww = ps[sel], pu_w[sel], pweight[sel]
        val = ww * (uu / (1.0 + uu * x_full[sl])) ** power
        return np.bincount(sl, val, minlength=d.n)[idx]

    def grad(x, idx):
        return k[idx] * u_b[idx] / (a_b[idx] + u_b[idx] * x) + _pairs(x, idx, 1) - s[idx]

    def hess(x, idx):
        return -k[idx] * (u_b[idx] / (a_b[idx] + u_b[idx] * x)) ** 2 - _pairs(x, idx, 2)

    lam_hi = max(float(grad(np.zeros(d.n), np.arange(d.n)).max()), 1e-12)
    return _budget_split(lambda lam: _root_decreasing(grad, hess, hi, lam), d.n * d.pu_avg, lam_hi)


# ---- the trajectory step (conic, Clarabel) -------------------------------------------------
class _QLayout:
    """Variables of a Q step: scaled q (2N), ellipse radii r_a, r_b for the watched slots,
    then the step's own extras."""

    def __init__(self, n: int, n_extra: int, ell: np.ndarray) -> None:
        self.n = n
        self.ell = np.asarray(ell, np.int64)
        m = len(self.ell)
        self.ra = 2 * n
        self.rb = 2 * n + m
        self.extra = 2 * n + 2 * m
        self.size = self.extra + n_extra


#: Slots closer than this to the ellipse get its constraint; the others are checked after
#: the solve and added if they cross it (the constraint is rarely active, and it is 60% of
#: the rows of a Q step).
ELLIPSE_WATCH_M = 30.0


def _ellipse_slack_m(d: _Data, q: np.ndarray) -> np.ndarray:
    h2 = d.h_m ** 2
    return 2 * d.sc.ellipse_a_m - (np.sqrt(np.sum((q - d.alice) ** 2, axis=1) + h2)
                                   + np.sqrt(np.sum((q - d.bob) ** 2, axis=1) + h2))


def _q_constraints(d: _Data, prob: ConicProblem, lay: _QLayout) -> None:
    """Mobility, end point and ellipse (MODEL.md section 1), in units of LENGTH_SCALE_M."""
    n, L = d.n, LENGTH_SCALE_M
    step = d.sc.step_m / L * (1.0 - STEP_MARGIN)
    q0, qf = d.q0 / L, d.qf / L
    idx = np.arange(n)
    # |q[n] - q[n-1]| <= V delta, q[-1] = q0: rows (3n, 3n+1, 3n+2) = (step, dx, dy).
    rows = np.concatenate([3 * idx + 1, 3 * idx + 2, 3 * idx[1:] + 1, 3 * idx[1:] + 2])
    cols = np.concatenate([2 * idx, 2 * idx + 1, 2 * idx[1:] - 2, 2 * idx[1:] - 1])
    vals = np.concatenate([-np.ones(2 * n), np.ones(2 * (n - 1))])
    b = np.zeros(3 * n)
    b[3 * idx] = step
    b[1], b[2] = -q0[0], -q0[1]
    prob.soc(n, 3, rows, cols, vals, b)
    # q[N] = qf
    prob.zero([0, 1], [2 * n - 2, 2 * n - 1], [1.0, 1.0], qf)
    # |(q, H) - w_a| <= r_a, |(q, H) - w_b| <= r_b, r_a + r_b <= 2a, for the watched slots.
    e = lay.ell
    m = len(e)
    if m == 0:
        return
    j = np.arange(m)
    h = d.h_m / L
    for focus, off in ((d.alice / L, lay.ra), (d.bob / L, lay.rb)):
        rows = np.concatenate([4 * j, 4 * j + 1, 4 * j + 2])
        cols = np.concatenate([off + j, 2 * e, 2 * e + 1])
        b = np.zeros(4 * m)
        b[4 * j + 1], b[4 * j + 2], b[4 * j + 3] = -focus[0], -focus[1], h
        prob.soc(m, 4, rows, cols, -np.ones(3 * m), b)
    two_a = (2 * d.sc.ellipse_a_m - ELLIPSE_MARGIN_M) / L
    prob.nonneg(np.concatenate([j, j]), np.concatenate([lay.ra + j, lay.rb + j]),
                np.ones(2 * m), np.full(m, two_a))


def _mobility_ok(d: _Data, q: np.ndarray) -> bool:
    steps = np.linalg.norm(np.diff(np.vstack([d.q0, q]), axis=0), axis=1)
    return bool(np.all(np.isfinite(q)) and steps.max() <= d.sc.step_m + 0.5 * POS_TOL_M)


def _solve_q(d: _Data, q_cur: np.ndarray, n_extra: int, fill, solve_once=None):
    """Solve a Q-step conic problem, watching the ellipse only where it may bind.

    `fill(prob, lay)` adds the step's objective and extra blocks. Returns (x, layout) of a
    solution whose path meets every constraint, or (None, layout)."""
    ell = np.flatnonzero(_ellipse_slack_m(d, q_cur) < ELLIPSE_WATCH_M)
    lay = _QLayout(d.n, n_extra, ell)
    for _ in range(8):
        lay = _QLayout(d.n, n_extra, ell)

        def build(lay=lay) -> ConicProblem:
            prob = ConicProblem(lay.size)
            _q_constraints(d, prob, lay)
            fill(prob, lay)
            return prob

        def path(x):
            qn = x[: 2 * d.n].reshape(d.n, 2) * LENGTH_SCALE_M
            qn[-1] = d.qf
            return qn

        if solve_once is None:
            x, statuses = solve_with_retries(build, lambda x: _mobility_ok(d, path(x)))
            for st in statuses:  # how often Clarabel needed a retry, for the plan's record
                d.conic_statuses[st] = d.conic_statuses.get(st, 0) + 1
        else:
            x = solve_once(build)
        if x is None:
            return None, lay
        slack = _ellipse_slack_m(d, path(x))
        if np.all(slack >= -0.5 * POS_TOL_M):
            return x, lay
        ell = np.union1d(ell, np.flatnonzero(slack < ELLIPSE_WATCH_M))
    return None, lay


def _bob_q_terms(d: _Data, q, pa, pu, st):
    """Bob's concave minorant in q per slot: t_n + lin_n . q_n + const_n, with t_n <= ln z_n(q).

    g(D) = ln((1+A)D + v) - ln(D + v) increases with D, and D_b >= its tangent D_lin (D is
    convex in q); -ln(D + v) is convex, so its tangent bounds it below.
    """
    L = LENGTH_SCALE_M
    qs = q / L
    a_b = models.BOB_BOUND_FACTOR * d.c_ab * pa
    v = pu * d.g0 / L ** 2
    d0 = st["d_b"] / L ** 2
    gb = 2.0 * (qs - d.bob / L)                       # gradient of D_lin in scaled q
    z0 = (1.0 + a_b) * d0 + v
    zg = ((1.0 + a_b) / z0)[:, None] * gb             # z(q) = z_c + zg . q, z(q0) = 1
    z_c = 1.0 - np.einsum("ij,ij->i", zg, qs)
    lin = -gb / (d0 + v)[:, None]
    const = np.log(z0) - np.log(d0 + v) - np.einsum("ij,ij->i", lin, qs)
    jam = v > 0
    return {"zg": zg, "z_c": z_c, "lin": lin, "const": const, "jam": jam,
            "flat": np.log1p(a_b)}                   # the value where v = 0 (no q dependence)


def _eve_q_terms(d: _Data, pa, pu, st):
    """Eve's minorant per (slot, point): h(D0) + kappa D0 - kappa D(q).

    h(D) = ln(D + v) - ln((1+A)D + v) is convex and decreasing in D, so its tangent in D is
    a lower bound, and -kappa D(q) is concave in q since D is convex.
    """
    L = LENGTH_SCALE_M
    a_w = d.c_aw[None] * pa[:, None]
    v = (pu * d.g0 / L ** 2)[:, None]
    d0 = st["d_w"] / L ** 2
    h0 = np.log(d0 + v) - np.log((1.0 + a_w) * d0 + v)
    kappa = a_w * v / ((d0 + v) * ((1.0 + a_w) * d0 + v))
    return {"kappa": kappa, "const": h0 + kappa * (d0 - (d.h_m / L) ** 2)}


def _q_surrogate_all(d: _Data, q_new, bob, eve, act) -> np.ndarray:
    """The per-point minorant sum_n (Bob_n + Eve_nw) over active slots at q_new (nats, /N)."""
    L = LENGTH_SCALE_M
    qs = q_new / L
    z = bob["z_c"] + np.einsum("ij,ij->i", bob["zg"], qs)
    with np.errstate(divide="ignore", invalid="ignore"):
        bob_val = np.where(bob["jam"], np.log(np.maximum(z, 1e-300)) + np.einsum("ij,ij->i", bob["lin"], qs)
                           + bob["const"], bob["flat"])
    dq = ((qs[:, None, :] - d.points[None] / L) ** 2).sum(axis=2)
    eve_val = eve["const"] - eve["kappa"] * dq
    return ((bob_val[:, None] + eve_val) * act).sum(axis=0) / d.n


def _q_step(d: _Data, q, pa, pu, rho: float) -> np.ndarray | None:
    """One SCA step on Q; returns the new path or None (keep the current one)."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu)
    L, n = LENGTH_SCALE_M, d.n
    qs = q / L
    bob = _bob_q_terms(d, q, pa, pu, st)
    eve = _eve_q_terms(d, pa, pu, st)
    if d.objective == "paper":
        return _q_step_paper(d, q, pa, pu, rho)
    if d.objective == "worst":
        return _q_step_worst(d, q, pa, pu, rho, st, act, bob, eve)
    wmat = d.weights[None] * act
    k = wmat.sum(axis=1)
    use = bob["jam"] & (k > 0)
    slots = np.flatnonzero(use)

    def fill(prob: ConicProblem, lay: _QLayout) -> None:
        j = np.arange(len(slots))
        t = lay.extra + j
        rows = np.concatenate([3 * j, 3 * j + 2, 3 * j + 2])
        cols = np.concatenate([t, 2 * slots, 2 * slots + 1])
        vals = np.concatenate([-np.ones(len(slots)), -bob["zg"][slots, 0], -bob["zg"][slots, 1]])
        b = np.zeros(3 * len(slots))
        b[3 * j + 1] = 1.0
        b[3 * j + 2] = bob["z_c"][slots]
        prob.exp(len(slots), rows, cols, vals, b)
        # minimize -(sum_n k_n (t_n + lin_n q_n) - sum_w W kappa |q_n - w|^2) + rho/2 |q - q0|^2
        prob.c[t] = -k[slots]
        cq = -(k[:, None] * bob["lin"]) * use[:, None]
        kk = (wmat * eve["kappa"]).sum(axis=1)
        beta = (wmat * eve["kappa"]) @ (d.points / L)
        cq += -2.0 * beta
        cq += -rho * qs
        prob.c[: 2 * n] = cq.ravel()
        prob.p_diag[: 2 * n] = np.repeat(2.0 * kk + rho, 2)

    x, _ = _solve_q(d, q, len(slots), fill)
    if x is None:
        return None
    q_new = x[: 2 * n].reshape(n, 2) * L
    q_new[-1] = d.qf
    return q_new


def _feasible(d: _Data, q, pa, pu) -> bool:
    return check_constraints(d.sc, q, pa, pu).ok


def _q_step_paper(d: _Data, q, pa, pu, rho: float) -> np.ndarray | None:
    """Paper model: R depends on q only through D_b, increasingly. Ascend the tangent of the
    true objective in D_lin within the feasible set (a conic step), then backtrack on the
    segment to the current point (feasible by convexity) until the true objective rises."""
    L, n = LENGTH_SCALE_M, d.n
    d_b = models.uav_sq_dist_m2(q, d.bob, d.h_m)
    u_b = d.g0 / d_b
    h_b = models.paper_bob_gain(pu, d_b, d.c_ab, d.g0)
    # dR/dD_b = dR/dh_b * dh_b/dD_b, dh_b/dD_b = c_ab P_u u_b / (D_b (P_u u_b + 1)^2)
    dr_dd = models.paper_rate_dhb(h_b, pa, d.sc.eve_mean_gain) * d.c_ab * pu * u_b / (
        d_b * (pu * u_b + 1.0) ** 2) * L ** 2
    if not np.any(dr_dd > 0):
        return None  # the objective does not depend on the path (P_u = 0): keep it
    qs = q / L
    gb = 2.0 * (qs - d.bob / L)

    def fill(prob: ConicProblem, lay: _QLayout) -> None:
        prob.c[: 2 * n] = (-(dr_dd[:, None] * gb) - rho * qs).ravel()
        prob.p_diag[: 2 * n] = rho

    x, _ = _solve_q(d, q, 0, fill)
    if x is None:
        return None
    cand = x[: 2 * n].reshape(n, 2) * L
    f0 = d.objective_value(q, pa, pu)
    for frac in 0.5 ** np.arange(0, 20):
        qt = q + frac * (cand - q)
        qt[-1] = d.qf
        if d.objective_value(qt, pa, pu) > f0:
            return qt
    return None


# ---- Algorithm 1 ------------------------------------------------------------------------------
class StartError(UsageError):
    """A start (`--init`) that is not `straight` or `hover:X,Y`, with an optional suffix."""


@dataclass(frozen=True)
class Start:
    """A parsed start: the path (`straight`, or hover above `hover_xy_m`) and the jamming
    power of every slot (None: the average)."""

    text: str
    hover_xy_m: tuple[float, float] | None
    jam_w: float | None


def parse_start(sc: Scenario, text: str) -> Start:
    """`straight` or `hover:X,Y`, optionally `/jam=W` (0 <= W <= average) or `/nojam`."""
    if not isinstance(text, str):
        raise StartError(f"init: must be a string like straight or hover:X,Y, got {text!r}")
    path, _, flag = text.partition("/")
    jam: float | None = None
    if flag == "nojam":
        jam = 0.0
    elif flag.startswith("jam="):
        try:
            jam = float(flag[4:])
        except ValueError:
            jam = math.nan
        if not (0.0 <= jam <= sc.uav_power_avg_w):
            raise StartError(f"init: /jam=W needs 0 <= W <= {sc.uav_power_avg_w:g} W, got {text!r}")
    elif flag:
        raise StartError(f"init: the suffix must be /jam=W or /nojam, got {text!r}")
    if path == "straight":
        return Start(text, None, jam)
    if path.startswith("hover:"):
        try:
            x, y = (float(v) for v in path.split(":", 1)[1].split(","))
        except ValueError:
            raise StartError(f"init: expected hover:X,Y with two numbers, got {text!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise StartError(f"init: expected hover:X,Y with finite numbers, got {text!r}")
        return Start(text, (x, y), jam)
    raise StartError(f"init: must be 'straight' or 'hover:X,Y' (optionally /jam=W or /nojam), "
                     f"got {text!r}")


def initial_point(d: _Data, init: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feasible starts: `straight` (MODEL.md section 6) or `hover:X,Y` (fly there, hover,
    fly on in time), with average powers; a suffix `/jam=W` starts with P_u = W in every
    slot instead (0 <= W <= the average), `/nojam` with P_u = 0."""
    sc = d.sc
    start = parse_start(sc, init)
    pa, pu = baselines.constant_powers(sc)
    if start.jam_w is not None:
        pu = np.full_like(pu, start.jam_w)
    if start.hover_xy_m is None:
        return baselines.straight_path(sc), pa, pu
    q = baselines.hover_path(sc, _inside_ellipse(d, np.array(start.hover_xy_m)))
    return q, pa, pu


def _inside_ellipse(d: _Data, p: np.ndarray) -> np.ndarray:
    """Pull a hover point toward the ellipse centre until the UAV may hover there."""
    c = 0.5 * (d.alice + d.bob)
    h2 = d.h_m ** 2
    lim = 2 * d.sc.ellipse_a_m - 1e-3

    def inside(x):
        return np.sqrt(np.sum((x - d.alice) ** 2) + h2) + np.sqrt(np.sum((x - d.bob) ** 2) + h2) <= lim

    if inside(p):
        return p
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inside(c + mid * (p - c)) else (lo, mid)
    return c + lo * (p - c)


def best_hover_start(d: _Data, grid_m: float = 20.0, levels: int = 24) -> tuple[str, float]:
    """Where one slot of jamming helps most: brute force over UAV positions (a grid inside
    the ellipse) and jamming levels, with P_a at its average, of the slot's objective on the
    optimizer's points. Returns (`hover:X,Y/jam=W`, that slot's objective in bits)."""
    sc = d.sc
    c = 0.5 * (d.alice + d.bob)
    a = sc.ellipse_a_m
    xs = np.arange(c[0] - a, c[0] + a + grid_m, grid_m)
    ys = np.arange(c[1] - a, c[1] + a + grid_m, grid_m)
    q = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    q = q[_ellipse_slack_m(d, q) > ELLIPSE_WATCH_M]
    pa = np.full(len(q), d.pa_avg)
    best = (-1.0, q[0], 0.0)
    for pu_w in np.concatenate([[0.0], np.geomspace(1e-4 * d.pu_avg, d.pu_max, levels)]):
        pu = np.full(len(q), pu_w)
        s = np.maximum(0.0, d._state(q, pa, pu)["f"])
        val = s.min(axis=1) if d.objective == "worst" else s @ d.weights
        i = int(np.argmax(val))
        if val[i] > best[0]:
            best = (float(val[i]), q[i], float(min(pu_w, d.pu_avg)))
    v, p, w = best
    return f"hover:{p[0]:.6g},{p[1]:.6g}/jam={w:.6g}", v / models.LN2


def default_inits(d: _Data) -> list[str]:
    """Several feasible starts (the start decides a lot; MODEL.md section 6): the paper's
    straight line at average powers, and starts that hover where jamming helps most with
    little jamming (the optimum jams very sparingly: it reaches Bob too)."""
    if d.objective == "paper":
        return ["straight"]
    low = f"/jam={0.005 * d.pu_avg:.6g}"
    hover, _ = best_hover_start(d)
    if d.objective == "known":
        e = d.points[0]
        return [hover, f"hover:{e[0]:.6g},{e[1]:.6g}", "straight"]
    return [hover, "straight" + low, "straight"]


def _ascent(d: _Data, init: str | tuple, progress: ProgressFn | None, should_stop, label: str,
            max_iterations: int | None = None) -> dict[str, Any]:
    if isinstance(init, tuple):
        init_name, (q, pa, pu) = init[0], init[1]
        init = init_name
    else:
        q, pa, pu = initial_point(d, init)
    d.clip = True
    f_true = d.objective_value(q, pa, pu)
    history = [f_true]
    # A start with zero secrecy is flat for max(0, .): climb a lower bound first (see clip).
    phase1 = d.objective != "paper" and f_true <= 0.0
    if phase1:
        d.clip = False
    f = d.objective_value(q, pa, pu)
    times: dict[str, list[float]] = {"source_power": [], "jam_power": [], "trajectory": []}
    converged, message, it = False, "", 0
    sc = d.sc
    rho = 1e-5
    f_prev = f
    max_it = sc.max_iterations if max_iterations is None else max_iterations
    for it in range(1, max_it + 1):
        if should_stop is not None and should_stop():
            message = "stopped on request"
            break
        step_t: dict[str, float] = {}
        for name, step in (("source_power", "pa"), ("jam_power", "pu"), ("trajectory", "q")):
            t0 = time.perf_counter()
            if step == "pa" and phase1:
                cand = None  # phase 1 keeps Alice on: with P_a = 0 every proxy is 0, a dead end
            elif step == "pa":
                cand = (q, _pa_step(d, q, pa, pu) if d.objective != "worst" else _pa_step_worst(d, q, pa, pu), pu)
            elif step == "pu":
                cand = (q, pa, _pu_step(d, q, pa, pu) if d.objective != "worst" else _pu_step_worst(d, q, pa, pu))
            else:
                qn = _q_step(d, q, pa, pu, rho)
                cand = None if qn is None else (qn, pa, pu)
            if cand is not None and cand[2] is None or cand is not None and cand[1] is None:
                cand = None
            if cand is not None and not _feasible(d, *cand):
                cand = None  # never step to a point that breaks a constraint
            if cand is not None:
                fc = d.objective_value(*cand)
                # Each step maximizes a minorant that is tight at the current point, so the
                # true objective cannot fall; if round-off says otherwise, keep the iterate.
                if fc >= f - MONOTONE_TOL * max(1.0, abs(f)):
                    q, pa, pu = cand
                    f = max(fc, f) if fc >= f else fc
            dt = time.perf_counter() - t0
            times[name].append(dt)
            step_t[name] = dt
        if phase1:
            d.clip = True
            f_true = d.objective_value(q, pa, pu)
            proxy_rel = abs(f - f_prev) / max(abs(f), 1e-300)
            if f_true > 0.0 or proxy_rel < sc.rel_tol or it >= PHASE1_MAX_ITERATIONS:
                phase1 = False  # secure everywhere protectable (or stuck): climb the true min
                f = f_true
            else:
                d.clip = False
        else:
            f_true = f
        prev = history[-1]
        history.append(f_true)
        rel = abs(f_true - prev) / max(abs(f_true), 1e-300) if f_true != 0 else (0.0 if prev == 0 else math.inf)
        if progress is not None:
            progress(IterationInfo(it, f_true, rel, step_t, label))
        if rel < sc.rel_tol and not phase1:
            converged = True
            message = f"relative change {rel:.2e} < rel_tol {sc.rel_tol:g}"
            break
        f_prev = f
    else:
        message = f"reached max_iterations = {max_it}"
    d.clip = True
    f = d.objective_value(q, pa, pu)
    return {"q": q, "pa": pa, "pu": pu, "f": f, "history": history, "times": times,
            "converged": converged, "message": message, "nit": it, "init": init}


def solve(sc: Scenario, objective: str = "expected", *, eve_xy_m=None, init: str | list[str] | None = None,
          progress: ProgressFn | None = None, should_stop: Callable[[], bool] | None = None
          ) -> SolveResult:
    """Run Algorithm 1 from one or several feasible starts and keep the best plan.

    The returned plan satisfies every constraint (checked); `history` holds the true
    objective after each iteration of the best start and never decreases.
    """
    t0 = time.perf_counter()
    d = _Data(sc, objective, None if eve_xy_m is None else np.asarray(eve_xy_m, float)[:2])
    if objective == "worst":
        runs = _solve_worst(sc, d, init, progress, should_stop)
    else:
        inits = [init] if isinstance(init, str) else (list(init) if init else default_inits(d))
        for text in inits:  # a bad start is an input error before any work is done
            parse_start(sc, text)
        runs = _multistart(d, inits, progress, should_stop)
    if not runs:
        raise RuntimeError("solve was stopped before it started")
    best = max(runs, key=lambda r: (r["f"], r.get("tiebreak", 0.0)))
    plan = Plan(sc, objective, best["q"], best["pa"], best["pu"],
                history=[{"iteration": i, "objective_bps_hz": v} for i, v in enumerate(best["history"])],
                converged=best["converged"], iterations=best["nit"])
    rep = check_constraints(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w)
    # Acceptable stops: converged, or the iteration budget of the scenario spent (the plan is
    # then feasible and no worse than its start); a stop on request is not a success.
    stop_ok = best["converged"] or best["message"].startswith("reached max_iterations")
    success = bool(rep.ok and stop_ok)
    message = best["message"] if rep.ok else f"plan violates constraints: {rep}"
    solve_s = time.perf_counter() - t0
    plan.solve_s = solve_s
    plan.metrics = {"objective_bps_hz": best["f"]}
    plan.extra = {
        "solver": {"version": VERSION, "init": best["init"], "point_set": d.point_set,
                   "conic_statuses": dict(d.conic_statuses),
                   "starts": [{"init": r["init"], "objective_bps_hz": r["f"], "iterations": r["nit"],
                               "converged": r["converged"],
                               "screened_only": bool(r.get("screened_only", False))} for r in runs],
                   "step_times_s": {k: float(np.sum(v)) for k, v in best["times"].items()}},
    }
    if eve_xy_m is not None:
        e = np.asarray(eve_xy_m, float)
        plan.extra["eve_m"] = [float(e[0]), float(e[1]), 0.0]
    return SolveResult(plan=plan, fun=best["f"], nit=best["nit"], success=success,
                       converged=best["converged"], message=message,
                       history=best["history"], step_times_s=best["times"], solve_s=solve_s,
                       info={"starts": plan.extra["solver"]["starts"]})


# ---- the worst-case objective: an epigraph over Eve points, grown by cutting planes ------
#: Eve points in the first round and added per round; only a few are ever active.
CUT_START, CUT_ADD, CUT_ROUNDS = 8, 8, 25


def _cutting_plane(surr_all: Callable[[Any], np.ndarray], solve_for: Callable[[np.ndarray], Any],
                   start_scores: np.ndarray) -> Any:
    """max_x min_w surr_w(x) with constraints for a growing set of points W.

    `solve_for(W)` returns (x, tau) maximizing min over W, or None; `surr_all(x)` gives every
    point's minorant. Stops when no point outside W lies below tau (1e-9 relative).
    """
    m = len(start_scores)
    work = list(np.argsort(start_scores, kind="stable")[: min(CUT_START, m)])
    best = None
    for _ in range(CUT_ROUNDS):
        out = solve_for(np.array(work))
        if out is None:
            break
        x, tau = out
        vals = surr_all(x)
        best = x
        viol = np.flatnonzero(vals < tau - 1e-9 * max(1.0, abs(tau)))
        viol = viol[~np.isin(viol, work)]
        if viol.size == 0:
            break
        work.extend(viol[np.argsort(vals[viol], kind="stable")][:CUT_ADD].tolist())
    return best


def _power_limits(prob: ConicProblem, n: int, peak: float, budget: float) -> None:
    """0 <= x_n <= peak and sum x <= budget on the first n variables."""
    idx = np.arange(n)
    prob.nonneg(np.concatenate([idx, n + idx, np.full(n, 2 * n)]), np.concatenate([idx, idx, idx]),
                np.concatenate([-np.ones(n), np.ones(n), np.ones(n)]),
                np.concatenate([np.zeros(n), np.full(n, peak), [budget]]))


def _solve_power_epigraph(prob: ConicProblem, n: int, itau: int, x0: np.ndarray, peak: float,
                          budget: float):
    """Maximize tau (a tiny proximal term keeps slots no constraint sees where they are);
    return (x, tau) pulled exactly inside the limits, or None."""
    prob.c[itau] = -1.0
    rho = 1e-9
    prob.p_diag[:n] = rho
    prob.c[:n] = -rho * x0
    try:
        sol = prob.solve()
    except ConicError:
        return None
    x = np.clip(sol.x[:n], 0.0, peak)
    if x.sum() > budget:
        x *= budget / x.sum()
    return x, float(sol.x[itau])


def _worst_scores(d: _Data, st) -> np.ndarray:
    return np.maximum(0.0, st["f"]).mean(axis=0)


#: Iterations each start gets before only the best one goes on (the ranking after this many
#: iterations matched the final ranking in every Table I run we made; see docs/SOLVER.md).
SCREEN_ITERATIONS = 12


def _multistart(d: _Data, inits: list[str], progress, should_stop) -> list[dict[str, Any]]:
    """Screen every start for SCREEN_ITERATIONS, then continue the best to convergence."""
    if len(inits) == 1:
        return [_ascent(d, inits[0], progress, should_stop, f"start 1/1 ({inits[0]})")]
    screened = []
    for i, ini in enumerate(inits):
        if should_stop is not None and should_stop():
            break
        screened.append(_ascent(d, ini, progress, should_stop,
                                f"screen {i + 1}/{len(inits)} ({ini})", SCREEN_ITERATIONS))
    if not screened:
        return []
    lead = max(screened, key=lambda r: r["f"])
    if lead["converged"] or lead["message"].startswith("stopped"):
        return screened
    more = _ascent(d, (lead["init"], (lead["q"], lead["pa"], lead["pu"])), progress, should_stop,
                   f"best start ({lead['init']})", d.sc.max_iterations - lead["nit"])
    more["history"] = lead["history"] + more["history"][1:]
    more["times"] = {k: lead["times"][k] + v for k, v in more["times"].items()}
    more["nit"] += lead["nit"]
    if more["message"].startswith("reached max_iterations"):
        more["message"] = f"reached max_iterations = {d.sc.max_iterations}"
    for r in screened:
        r["screened_only"] = r is not lead
    return [more] + [r for r in screened if r is not lead]


def _solve_worst(sc: Scenario, d: _Data, init, progress, should_stop) -> list[dict[str, Any]]:
    """Lexicographic: maximize the worst case; among plans with the same worst case (often
    all 0), prefer the larger expected secrecy. So start from the `expected` optimum and
    climb the worst case from there; if it stays at 0, the expected optimum is the answer."""
    exp = solve(sc, "expected", init=init, progress=progress, should_stop=should_stop)
    p = exp.plan
    de = _Data(sc, "expected", None)
    start = (f"expected optimum ({exp.plan.extra['solver']['init']})",
             (p.q_xy_m.copy(), p.source_power_w.copy(), p.jam_power_w.copy()))
    f_exp = d.objective_value(*start[1])
    run = _ascent(d, start, progress, should_stop, "worst case from the expected optimum")
    run["tiebreak"] = de.objective_value(run["q"], run["pa"], run["pu"])
    keep = {"q": start[1][0], "pa": start[1][1], "pu": start[1][2], "f": f_exp,
            "history": [f_exp], "times": run["times"], "converged": True, "nit": 0,
            "init": start[0], "tiebreak": exp.fun,
            "message": "the worst case did not rise above the expected optimum's; kept that plan"}
    return [run, keep]


def _pa_step_worst(d: _Data, q, pa, pu) -> np.ndarray:
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu)
    n = d.n
    alpha = models.BOB_BOUND_FACTOR * d.c_ab / (pu * d.g0 / st["d_b"] + 1.0)
    beta = d.c_aw[None] / (pu[:, None] * d.g0 / st["d_w"] + 1.0)
    bhat = beta / (1.0 + beta * pa[:, None])
    eve0 = np.log1p(beta * pa[:, None]) - bhat * pa[:, None]   # tangent: eve0 + bhat P

    def surr_all(p):
        return ((np.log1p(alpha * p)[:, None] - eve0 - bhat * p[:, None]) * act).sum(axis=0) / n

    def solve_for(work):
        a_w = act[:, work]
        slots = np.flatnonzero(a_w.any(axis=1))
        ns, nw = len(slots), len(work)
        iy, itau = n, n + ns           # variables: P (n), y (ns), tau
        prob = ConicProblem(n + ns + 1)
        j = np.arange(ns)
        prob.exp(ns, np.concatenate([3 * j, 3 * j + 2]), np.concatenate([iy + j, slots]),
                 np.concatenate([-np.ones(ns), -alpha[slots]]),
                 np.tile([0.0, 1.0, 1.0], ns))
        _power_limits(prob, n, d.pa_max, n * d.pa_avg)
        pos = {s_: k for k, s_ in enumerate(slots)}
        rows, cols, vals, rhs = [], [], [], []
        for r, w in enumerate(work):
            sl = np.flatnonzero(act[:, w])
            rows += [r] * (1 + 2 * len(sl))
            cols += [itau] + [iy + pos[s_] for s_ in sl] + sl.tolist()
            vals += [float(n)] + [-1.0] * len(sl) + bhat[sl, w].tolist()
            rhs.append(float(-eve0[sl, w].sum()))
        prob.nonneg(rows, cols, vals, rhs)
        return _solve_power_epigraph(prob, n, itau, pa, d.pa_max, n * d.pa_avg)

    return _cutting_plane(surr_all, solve_for, _worst_scores(d, st))


def _pu_step_worst(d: _Data, q, pa, pu) -> np.ndarray:
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu)
    n = d.n
    scale = d.pu_max
    ub = d.g0 / st["d_b"] * scale                     # per unit of scaled power
    uw = d.g0 / st["d_w"] * scale
    x0 = pu / scale
    a_b = 1.0 + models.BOB_BOUND_FACTOR * d.c_ab * pa
    a_w = 1.0 + d.c_aw[None] * pa[:, None]
    zb0 = a_b + ub * x0
    ze0 = 1.0 + uw * x0[:, None]
    # affine part per (n, w): const + slope * x
    slope = -ub[:, None] / (1.0 + ub * x0)[:, None] - uw / (a_w + uw * x0[:, None])
    const = (np.log(zb0)[:, None] + np.log(ze0) - np.log1p(ub * x0)[:, None]
             - np.log(a_w + uw * x0[:, None]) - slope * x0[:, None])

    def surr_all(x):
        val = (np.log((a_b + ub * x) / zb0)[:, None] + np.log((1.0 + uw * x[:, None]) / ze0)
               + const + slope * x[:, None])
        return (val * act).sum(axis=0) / n

    def solve_for(work):
        a_w_ = act[:, work]
        slots = np.flatnonzero(a_w_.any(axis=1))
        ns = len(slots)
        pairs = [(s_, r) for r, w in enumerate(work) for s_ in np.flatnonzero(act[:, w])]
        npairs = len(pairs)
        iy, ie, itau = n, n + ns, n + ns + npairs
        prob = ConicProblem(itau + 1)
        j = np.arange(ns)
        prob.exp(ns, np.concatenate([3 * j, 3 * j + 2]), np.concatenate([iy + j, slots]),
                 np.concatenate([-np.ones(ns), -ub[slots] / zb0[slots]]),
                 np.column_stack([np.zeros(ns), np.ones(ns), a_b[slots] / zb0[slots]]).ravel())
        if npairs:
            ps = np.array([p_[0] for p_ in pairs])
            pw = np.array([work[p_[1]] for p_ in pairs])
            k = np.arange(npairs)
            prob.exp(npairs, np.concatenate([3 * k, 3 * k + 2]), np.concatenate([ie + k, ps]),
                     np.concatenate([-np.ones(npairs), -uw[ps, pw] / ze0[ps, pw]]),
                     np.column_stack([np.zeros(npairs), np.ones(npairs), 1.0 / ze0[ps, pw]]).ravel())
        _power_limits(prob, n, 1.0, n * d.pu_avg / scale)
        pos = {s_: k for k, s_ in enumerate(slots)}
        rows, cols, vals, rhs = [], [], [], []
        kpair = 0
        for r, w in enumerate(work):
            sl = np.flatnonzero(act[:, w])
            m = len(sl)
            rows += [r] * (1 + 3 * m)
            cols += ([itau] + [iy + pos[s_] for s_ in sl] + list(range(ie + kpair, ie + kpair + m))
                     + sl.tolist())
            vals += [float(n)] + [-1.0] * m + [-1.0] * m + (-slope[sl, w]).tolist()
            rhs.append(float(const[sl, w].sum()))
            kpair += m
        prob.nonneg(rows, cols, vals, rhs)
        return _solve_power_epigraph(prob, n, itau, x0, 1.0, n * d.pu_avg / scale)

    x = _cutting_plane(surr_all, solve_for, _worst_scores(d, st))
    return None if x is None else x * scale


def _q_step_worst(d: _Data, q, pa, pu, rho, st, act, bob, eve) -> np.ndarray | None:
    L, n = LENGTH_SCALE_M, d.n
    qs0 = q / L
    jam = bob["jam"]
    kappa = eve["kappa"]
    pts = d.points / L

    def surr_all(qn):
        return _q_surrogate_all(d, qn, bob, eve, act)

    def solve_for(work):
        slots = np.flatnonzero(act[:, work].any(axis=1) & jam)
        ns, nw = len(slots), len(work)
        x, lay = _solve_q(d, q, ns + 1 + nw, lambda prob, lay: fill(prob, lay, work, slots),
                          solve_once=_solve_once)
        if x is None:
            return None
        qn = x[: 2 * n].reshape(n, 2) * L
        qn[-1] = d.qf
        return qn, float(x[lay.extra + ns])

    def _solve_once(build):
        try:
            return build().solve().x
        except ConicError:
            return None

    def fill(prob, lay, work, slots):
        ns = len(slots)
        it, itau, isw = lay.extra, lay.extra + ns, lay.extra + ns + 1
        j = np.arange(ns)
        rows = np.concatenate([3 * j, 3 * j + 2, 3 * j + 2])
        cols = np.concatenate([it + j, 2 * slots, 2 * slots + 1])
        vals = np.concatenate([-np.ones(ns), -bob["zg"][slots, 0], -bob["zg"][slots, 1]])
        b = np.zeros(3 * ns)
        b[3 * j + 1] = 1.0
        b[3 * j + 2] = bob["z_c"][slots]
        prob.exp(ns, rows, cols, vals, b)
        pos = {s_: k for k, s_ in enumerate(slots)}
        rows, cols, vals, rhs = [], [], [], []
        for r, w in enumerate(work):
            sl = np.flatnonzero(act[:, w])
            sj = sl[jam[sl]]
            rows += [r] * (2 + 3 * len(sj))
            cols += [itau, isw + r] + [it + pos[s_] for s_ in sj] + (2 * sj).tolist() + (2 * sj + 1).tolist()
            vals += ([float(n), 1.0] + [-1.0] * len(sj) + (-bob["lin"][sj, 0]).tolist()
                     + (-bob["lin"][sj, 1]).tolist())
            bob_c = np.where(jam[sl], bob["const"][sl], bob["flat"][sl]).sum()
            rhs.append(float(bob_c + eve["const"][sl, w].sum()))
        prob.nonneg(rows, cols, vals, rhs)
        # s_w >= sum_n kappa |q_n - w|^2  as  ||(2 sqrt(kappa)(q - w), s - 1)|| <= s + 1
        for r, w in enumerate(work):
            sl = np.flatnonzero(act[:, w] & (kappa[:, w] > 0))
            m = len(sl)
            sq = 2.0 * np.sqrt(kappa[sl, w])
            rws = np.concatenate([[0, 1], 2 + 2 * np.arange(m), 3 + 2 * np.arange(m)])
            cls = np.concatenate([[isw + r, isw + r], 2 * sl, 2 * sl + 1])
            vls = np.concatenate([[-1.0, -1.0], -sq, -sq])
            bb = np.zeros(2 + 2 * m)
            bb[0], bb[1] = 1.0, -1.0
            bb[2::2] = -sq * pts[w, 0]
            bb[3::2] = -sq * pts[w, 1]
            prob.soc(1, 2 + 2 * m, rws, cls, vls, bb)
        prob.c[itau] = -1.0
        prob.c[: 2 * n] = -rho * qs0.ravel()
        prob.p_diag[: 2 * n] = rho

    return _cutting_plane(surr_all, solve_for, _worst_scores(d, st))
