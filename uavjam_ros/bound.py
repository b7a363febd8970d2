"""A certified upper bound on the best value any feasible plan can reach (issue 17, item 3).

`expected` and `known` are (1/N) sum_n f_n, f_n = sum_w pi_w max(0, R_b[n] - R_e[n](w)) on a
fixed point set (the evaluation grid, or the one Eve). For multipliers lam_a, lam_u >= 0 of
the average power budgets (Lagrangian dual; every lam gives a valid bound)

    bound(lam) = lam_a Pbar_a + lam_u Pbar_u + (1/N) sum_n max_{q in reach_n, P_a, P_u}
                 [f_n(q, P_a, P_u) - lam_a P_a - lam_u P_u],

where the mobility limit is relaxed to slot n's reachable set (disc of radius V delta (n+1)
around q0, disc of radius V delta (N-n-1) around qf, the ellipse). Each slot's maximum is
proven by branch and bound over boxes in (x, y, P_u), each bounded by the least of
- the monotone bound: on a box, Bob's gain per watt is at most its value at the farthest
  corner from Bob and the lowest P_u, Eve's at least its value at the nearest point to her and
  the highest P_u; each clipped term increases with Bob's gain and decreases with Eve's, and
  for fixed gains the sum is concave in P_a, so its maximum over P_a is bounded by tangents
  (gap linear in the box's size);
- the quadratic-gap bound (on a small point set, `_FEW_POINTS`, every box; on a large one the
  boxes up to `_QUAD_M`): the value at the centre with its best P_a, a mean-value term from
  intervals of the partial derivatives over the box, and the most the concave P_a dependence
  can rise from there given its slope interval and its curvature (`SlotProblem.box_bounds`;
  gap quadratic in the box's size).
A batch of boxes is bounded in one pass over its (box, point) pairs, each box on its own
point set (the points its parent left: a point that adds 0 in a box adds 0 in its sub-boxes).
The leaves are shared by all slots; on a large point set they are refined for every slot at
once (`_refine_slots`), on a small one for runs of slots (`_group_search`), where a leaf
crossing the edge of a slot's reachable set is then bounded again over its part inside
(`_Leaves.clipped_upper`). lam_a is chosen on a sampled estimate of the dual (every lam
gives a valid bound; the least found is reported). The cvar, coverage and worst bounds
follow from the expected one and the points no plan can protect (`relaxed_bound`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from . import models, risk
from .errors import BoundError
from .geometry import scenario_ellipse_slack_m, uav_dist_m
from .objectives import Objective
from .planfile import POS_TOL_M, POW_TOL_W

METHOD_DUAL = ("Lagrangian dual of the average power budgets, mobility relaxed to each slot's "
               "reachable set, per-slot branch and bound over (x, y, P_u), P_a by concavity")
#: Bisection steps of the concave P_a maximization before the tangent bound closes it.
_PA_STEPS = 8
#: Tangents added where the envelope of the ones so far is highest (each one more pass).
_PA_TANGENTS = 0
_BATCH = 24
#: (box, point) pairs per batch of box bounds (measured on Table I: 50k 1.8x faster than 400k,
#: the temporaries stay in cache; 12-25k slower again).
_PAIRS = 50_000
#: Boxes up to this side (m) get the quadratic-gap bound on a large point set.
_QUAD_M = 20.0
#: New boxes larger than that per refinement step whose centre value (a lower bound that
#: steers the refinement) is computed.
_LOW_PER_ADD = 8
#: Leaves halved per step of `_refine_slots`.
_SPLIT_BATCH = 96
#: Up to this many points a batch of boxes over every point beats one box at a time over its
#: own points (numpy's per-call cost).
_FEW_POINTS = 2000
#: Metres of box side worth one halving of P_u when choosing the side to split.
_SPLIT_M = 100.0
#: Share of the work cap (in boxes) spent bounding leaves on the edge of a slot's reachable
#: set over their part inside it (`_Leaves.slot_upper`), after the search; on a small point
#: set only (on a large one a box costs ~4 ms and the cap is spent on the search).
_CLIP_SHARE = 0.5
#: Boxes bounded again over their part inside a slot's set on a large point set.
_CLIP_LARGE = 0
#: Share of the work cap spent on the whole ellipse before the slot groups.
_FULL_SHARE = 0.6


@dataclass(frozen=True)
class Bound:
    """An upper bound on the objective's value over all feasible plans (bit/s/Hz)."""

    objective: str
    upper_bps_hz: float
    method: str
    lam_a: float = 0.0
    lam_u: float = 0.0
    boxes: int = 0
    time_s: float = 0.0

    def as_json(self, plan_value: float) -> dict:
        """The `"bound"` entry of a plan's metrics."""
        return {"objective": self.objective, "upper_bps_hz": self.upper_bps_hz,
                "plan_share": share(plan_value, self.upper_bps_hz), "method": self.method}


def share(value: float, upper: float) -> float:
    """value / upper (1 when both are 0: a bound of 0 is reached by every plan)."""
    return 1.0 if upper <= 0.0 else float(value) / upper


def sentence(b: dict) -> str:
    """'this plan reaches X % of a certified bound of Y' for a metrics `bound` entry."""
    return (f"this plan reaches {100 * b['plan_share']:.1f} % of a certified bound of "
            f"{b['upper_bps_hz']:.6f} bps/Hz ({b['objective']})")


class _Segs:
    """Per-box sums of per-pair values, the pairs sorted by box (seg: each pair's box)."""

    def __init__(self, seg: np.ndarray, k: int) -> None:
        self.counts = np.bincount(seg, minlength=k)
        self.k, self.nz = k, self.counts > 0
        self.starts = (np.cumsum(self.counts) - self.counts)[self.nz]

    def sum(self, v: np.ndarray) -> np.ndarray:
        out = np.zeros(self.k)
        if len(self.starts):  # reduceat: ~30x bincount with weights
            out[self.nz] = np.add.reduceat(v, self.starts)
        return out


def _concave_max_flat(a, b, pi, seg, k: int, lam: float, pmax: float):
    """max over 0 <= P <= pmax of H_k(P) = sum_w pi_w [log2(1+a_k P) - log2(1+b_w P)]^+ - lam P
    for k boxes from (box, point) pairs: a (k,) per box, b, pi (m,) per pair, seg (m,) each
    pair's box (sorted); returns (upper, lower, P at the lower), each (k,).

    A pair with b >= a is 0 for every P; the others are concave and increasing, so H is
    concave and lies below its tangents at any points: max H <= the maximum over [0, pmax]
    of their minimum, which is at 0, pmax or a crossing of two of them. The tangents are at
    l and r from a bisection on a strided subsample of each box's points (cheap), and at the
    maximum of those two's minimum (where the subsample's bisection missed the full sum's
    maximum, that tangent closes the gap); the bound holds wherever they are."""
    on = b < a[seg]
    piw, bw = np.where(on, pi, 0.0), np.where(on, b, 0.0)
    full = _Segs(seg, k)
    s_on = full.sum(piw)
    stride = np.maximum(1, full.counts // 1500)
    starts = np.cumsum(full.counts) - full.counts
    sub = np.flatnonzero((np.arange(len(seg)) - starts[seg]) % stride[seg] == 0)
    seg_s, pw_s, bw_s = seg[sub], piw[sub] * stride[seg[sub]], bw[sub]
    part = _Segs(seg_s, k)
    s_s = part.sum(pw_s)

    def h_dh(p, sg, pw, bb, s):
        x = bb * p[sg]
        segs = full if sg is seg else part
        e = segs.sum(pw * np.log1p(x))
        t = segs.sum(pw * bb / (1.0 + x))
        return ((s * np.log1p(a * p) - e) / models.LN2 - lam * p,
                (s * a / (1.0 + a * p) - t) / models.LN2 - lam)

    def slope_s(p):  # h_dh's slope on the subsample, all the bisection needs (no logs)
        t = part.sum(pw_s * bw_s / (1.0 + bw_s * p[seg_s]))
        return (s_s * a / (1.0 + a * p) - t) / models.LN2 - lam

    lo, hi = np.zeros(k), np.full(k, float(pmax))
    for _ in range(_PA_STEPS):
        mid = 0.5 * (lo + hi)
        up = slope_s(mid) > 0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    ps = [lo, np.where(hi - lo < 1e-3, np.minimum(lo + 1e-3, pmax), hi)]
    tans = [h_dh(p, seg, piw, bw, s_on) for p in ps]
    zero, top = np.zeros(k), np.full(k, float(pmax))

    def env(p):
        return np.min([h + d * (p - q) for q, (h, d) in zip(ps, tans)], axis=0)

    def crossing(i, j):
        (h_i, d_i), (h_j, d_j) = tans[i], tans[j]
        den = d_i - d_j
        ok = np.abs(den) > 1e-300
        x = (h_j - h_i + d_i * ps[i] - d_j * ps[j]) / np.where(ok, den, 1.0)
        return np.clip(np.where(ok, x, 0.0), 0.0, pmax)

    def best():
        cand = [zero, top] + [crossing(i, j) for i in range(len(ps))
                              for j in range(i + 1, len(ps))]
        vals = np.array([env(c) for c in cand])
        return vals.max(axis=0), np.array(cand)[vals.argmax(axis=0), np.arange(k)]

    # the secant root of the full sum's slope between l and r (near the maximum, where the
    # tangent is nearly flat), then tangents where the envelope so far is highest
    (_, d_l), (_, d_r) = tans
    den = d_r - d_l
    sec = ps[0] - d_l * (ps[1] - ps[0]) / np.where(den < 0, den, -1.0)
    ps.append(np.clip(np.where(den < 0, sec, best()[1]), 0.0, pmax))
    tans.append(h_dh(ps[-1], seg, piw, bw, s_on))
    for _ in range(_PA_TANGENTS):
        ps.append(best()[1])
        tans.append(h_dh(ps[-1], seg, piw, bw, s_on))
    upper = best()[0]
    hs = np.array([h for h, _ in tans])
    j = hs.argmax(axis=0)
    lower = hs[j, np.arange(k)]
    upper = np.maximum(upper, lower)
    upper = upper + 1e-12 + 1e-9 * np.abs(upper)  # round-off of the sums
    return upper, lower, np.array(ps)[j, np.arange(k)]


def _concave_max(a: np.ndarray, b: np.ndarray, pi: np.ndarray, lam: float, pmax: float):
    """`_concave_max_flat` row by row (a: (K,), b: (K, M), pi: (M,))."""
    k, m = b.shape
    return _concave_max_flat(a, b.ravel(), np.tile(pi, k), np.repeat(np.arange(k), m), k,
                             lam, pmax)


def _signed_times(s_lo, s_hi, p_lo, p_hi):
    """The interval of s P for s in [s_lo, s_hi] and P in [p_lo, p_hi], p_lo >= 0."""
    return (np.where(s_lo < 0, s_lo * p_hi, s_lo * p_lo),
            np.where(s_hi > 0, s_hi * p_hi, s_hi * p_lo))


def _gain_range(c, gamma0, h2, sx, sy, u):
    """D = dx^2 + dy^2 + H^2 and g = c D / (D + gamma0 P_u) at their lowest and highest over
    a box (dx = x - the node's x in [sx[0], sx[1]], dy likewise, P_u in [u[0], u[1]]):
    (d_lo, d_hi, g_lo, g_hi); g rises with D and falls with P_u."""
    (sxl, sxh), (syl, syh), (u0, u1) = sx, sy, u
    d_lo, d_hi = [], []
    for lo, hi in ((sxl, sxh), (syl, syh)):
        near = np.maximum(np.maximum(lo, -hi), 0.0)  # 0 when the box holds the node
        far = np.maximum(-lo, hi)
        d_lo.append(near * near)
        d_hi.append(far * far)
    d_lo, d_hi = d_lo[0] + d_lo[1] + h2, d_hi[0] + d_hi[1] + h2
    return d_lo, d_hi, c * d_lo / (d_lo + gamma0 * u1), c * d_hi / (d_hi + gamma0 * u0)


def _rate_slopes(c, gamma0, h2, sx, sy, u, p_a, ranges=None):
    """For R = log2(1 + g P_a), g = c D / (D + gamma0 P_u) (Bob's or Eve's gain per watt),
    D = dx^2 + dy^2 + H^2 over a box (dx = x - the node's x in [sx[0], sx[1]], dy likewise,
    P_u in [u[0], u[1]]) at a fixed P_a: the interval of g over the box, and those of
    dR/dx, dR/dy, dR/dP_u and dR/dP_a. Every factor is monotone in D, P_u and g
    (dR/dg = P_a / (1 + g P_a) / ln2, dg/dD = c gamma0 P_u / (D + gamma0 P_u)^2,
    dg/dP_u = -c gamma0 D / (D + gamma0 P_u)^2, dR/dP_a = g / (1 + g P_a) / ln2), so each
    interval is a product of end values. `ranges`: `_gain_range` of the same box, if known."""
    (sxl, sxh), (syl, syh), (u0, u1) = sx, sy, u
    d_lo, d_hi, g_lo, g_hi = ranges or _gain_range(c, gamma0, h2, sx, sy, u)
    ln2 = models.LN2
    dr_dp = (g_lo / (1.0 + g_lo * p_a) / ln2, g_hi / (1.0 + g_hi * p_a) / ln2)
    dr_dg = (p_a / (1.0 + g_hi * p_a) / ln2, p_a / (1.0 + g_lo * p_a) / ln2)
    den_lo, den_hi = (d_hi + gamma0 * u1) ** 2, (d_lo + gamma0 * u0) ** 2
    dr_dd = (dr_dg[0] * c * gamma0 * u0 / den_lo, dr_dg[1] * c * gamma0 * u1 / den_hi)
    dr_dx = _signed_times(2.0 * sxl, 2.0 * sxh, *dr_dd)
    dr_dy = _signed_times(2.0 * syl, 2.0 * syh, *dr_dd)
    dr_du = (-dr_dg[1] * c * gamma0 * d_hi / den_hi, -dr_dg[0] * c * gamma0 * d_lo / den_lo)
    return (g_lo, g_hi), (dr_dx, dr_dy, dr_du, dr_dp)


def _concave_rise(d_lo, d_hi, kappa, left, right):
    """max over -left <= t <= right and d_lo <= d <= d_hi of d t - kappa t^2 / 2 (kappa >= 0,
    left, right >= 0): the most a concave function whose slope at t = 0 is in [d_lo, d_hi]
    and whose curvature is at most -kappa rises."""
    k = np.maximum(kappa, 1e-300)
    tr = np.where(d_hi > 0, np.minimum(np.maximum(d_hi, 0.0) / k, right), 0.0)
    tl = np.where(d_lo < 0, np.minimum(np.maximum(-d_lo, 0.0) / k, left), 0.0)
    return np.maximum(np.maximum(d_hi * tr - 0.5 * kappa * tr * tr,
                                 -d_lo * tl - 0.5 * kappa * tl * tl), 0.0)


@dataclass
class SlotProblem:
    """The per-slot term f - lam_a P_a - lam_u P_u on a weighted point set, and its bounds."""

    sc: object
    points_xy_m: np.ndarray
    weights: np.ndarray
    lam_a: float = 0.0
    lam_u: float = 0.0

    def __post_init__(self) -> None:
        ch = models.Channel.of(self.sc)
        self.ch = ch
        self.pts = np.asarray(self.points_xy_m, float).reshape(-1, 2)
        self.c_aw = ch.c_aw(self.pts)
        self.pi = np.asarray(self.weights, float).ravel()
        self.h2 = float(self.sc.altitude_m) ** 2
        self.bob = np.array(ch.bob_xy_m)

    def _max_pa(self, a, b, pu_lo, pi=None):
        pi = self.pi if pi is None else pi
        up, low, p = _concave_max(a, b, pi, self.lam_a, self.sc.source_power_peak_w)
        return up - self.lam_u * pu_lo, low - self.lam_u * pu_lo, p

    def _max_pa_flat(self, a, b, pid, seg, pu_lo):
        up, low, p = _concave_max_flat(a, b, self.pi[pid], seg, len(a), self.lam_a,
                                       self.sc.source_power_peak_w)
        return up - self.lam_u * pu_lo, low - self.lam_u * pu_lo, p

    def box_bounds(self, boxes: np.ndarray, idx: np.ndarray | None = None,
                   quadratic: bool = True, sets: list | None = None):
        """Bounds of the term over boxes [x0, x1, y0, y1, u0, u1] (K x 6: position and P_u;
        every 0 <= P_a <= peak) from the points idx (all when None; the others must add 0 in
        the boxes), or box k from the points sets[k] (its own). Returns (upper (K,), the value
        at each box's centre with its best P_a found (K,), the quadratic-gap slack per side
        (K x 3: x, y, P_u; NaN where the monotone bound is the lower), each box's points that
        may add more than 0 (a list of K index arrays): Eve's lowest gain below Bob's
        highest).

        upper is the least of two bounds:
        - monotone: Bob's gain per watt at its highest over the box, Eve's at its lowest, and
          P_a by concavity (`_concave_max_flat`); its gap shrinks linearly with the box;
        - quadratic gap: with P_c the best P_a found at the centre c and f(s, P) the term at
          state s and P_a = P, (1) f(s, P_c) <= f(c, P_c) + sum_i max(HI_i r_i, -LO_i r_i)
          (mean value: r_i the half sides, [LO_i, HI_i] an interval of df/ds_i over the box
          at P_c); (2) f(s, .) is concave (each point's term is 0 or log2(1+aP) -
          log2(1+bP) with a > b), its slope at P_c lies in an interval [D_lo, D_hi] and its
          curvature is at most -kappa, kappa from the points whose term is positive on the
          whole box (Bob's lowest gain >= Eve's highest) at P_a = peak (a^2/(1+aP)^2 -
          b^2/(1+bP)^2 falls with P, rises with a, falls with b), so max_P f(s, P) <=
          f(s, P_c) + `_concave_rise`. Per point the slopes of [R_b - R_e]^+ lie in
          [dR_b] - [dR_e] (`_rate_slopes`) where the term is positive on the whole box, in
          their hull with 0 where it may change sign, and are 0 where it is 0 on the whole
          box; less lam_a, lam_u. The slope intervals shrink with the box, and the gap of (2)
          is quadratic in D_hi - D_lo, so this gap shrinks quadratically.
        quadratic=False: the monotone bound only (centre -inf, slack NaN), at a third of the
        cost. The boxes' (box, point) pairs are computed flat, per-box sums by bincount, so a
        batch of boxes on sets of any sizes costs one pass."""
        bx = np.atleast_2d(np.asarray(boxes, float))
        k = len(bx)
        if sets is None:
            base = np.arange(len(self.pi)) if idx is None else np.asarray(idx, int)
            sets = [base] * k
        counts = np.array([len(s) for s in sets], int)
        seg = np.repeat(np.arange(k), counts)
        pid = np.concatenate(sets).astype(int) if k else np.empty(0, int)
        g0, h2, pmax = self.sc.gamma0, self.h2, float(self.sc.source_power_peak_w)
        c_aw, pi = self.c_aw[pid], self.pi[pid]
        x0, x1, y0, y1, u0, u1 = bx.T
        bob = models.BOB_BOUND_FACTOR * self.ch.c_ab
        px, py = self.pts[pid, 0], self.pts[pid, 1]
        side_b = ((x0 - self.bob[0], x1 - self.bob[0]), (y0 - self.bob[1], y1 - self.bob[1]))
        side_e = ((x0[seg] - px, x1[seg] - px), (y0[seg] - py, y1[seg] - py))
        ue = (u0[seg], u1[seg])
        bob_r = _gain_range(bob, g0, h2, *side_b, (u0, u1))
        eve_r = _gain_range(c_aw, g0, h2, *side_e, ue) if quadratic else None
        a_top = bob_r[3]
        if quadratic:
            e_low = eve_r[2]
        else:  # Eve's lowest gain only: at her nearest point of the box and the highest P_u
            d_lo = h2
            for lo, hi in side_e:
                near = np.maximum(np.maximum(lo, -hi), 0.0)
                d_lo = d_lo + near * near
            e_low = c_aw * d_lo / (d_lo + g0 * ue[1])
        on = e_low < a_top[seg]
        kept = np.split(pid[on], np.cumsum(np.bincount(seg[on], minlength=k))[:-1])
        monotone = self._max_pa_flat(a_top, e_low, pid, seg, u0)[0]
        if not quadratic:
            return monotone, np.full(k, -np.inf), np.full((k, 3), np.nan), kept
        cq = np.column_stack([x0 + x1, y0 + y1]) / 2.0
        centre, p_c = self._state_flat(cq, (u0 + u1) / 2.0, pid, seg)
        (a_lo, a_hi), d_b = _rate_slopes(bob, g0, h2, *side_b, (u0, u1), p_c, bob_r)
        (e_lo, e_hi), d_e = _rate_slopes(c_aw, g0, h2, *side_e, ue, p_c[seg], eve_r)
        sure = a_lo[seg] >= e_hi
        segs = _Segs(seg, k)
        half = 0.5 * (bx[:, 1::2] - bx[:, 0::2])
        slack = np.empty((k, 3))
        for i, lam in enumerate((0.0, 0.0, self.lam_u, self.lam_a)):
            lo, hi = d_b[i][0][seg] - d_e[i][1], d_b[i][1][seg] - d_e[i][0]
            lo = segs.sum(np.where(on, np.where(sure, lo, np.minimum(lo, 0.0)), 0.0) * pi) - lam
            hi = segs.sum(np.where(on, np.where(sure, hi, np.maximum(hi, 0.0)), 0.0) * pi) - lam
            if i < 3:
                slack[:, i] = np.maximum(hi * half[:, i], -lo * half[:, i])
        u_b, u_e = a_lo / (1.0 + a_lo * pmax), e_hi / (1.0 + e_hi * pmax)
        kappa = segs.sum(np.where(sure, u_b[seg] ** 2 - u_e * u_e, 0.0) * pi) / models.LN2
        quad = centre + slack.sum(axis=1) + _concave_rise(lo, hi, kappa, p_c, pmax - p_c)
        quad = quad + 1e-12 + 1e-9 * np.abs(quad)  # round-off of the sums
        return (np.minimum(monotone, quad), centre,
                np.where((quad < monotone)[:, None], slack, np.nan), kept)

    def box_upper(self, boxes: np.ndarray) -> np.ndarray:
        """An upper bound of the term over each box [x0, x1, y0, y1, u0, u1] (K x 6) and all
        0 <= P_a <= peak (`box_bounds`)."""
        return self.box_bounds(boxes)[0]

    def box_upper_on(self, box: np.ndarray, idx: np.ndarray):
        """box_upper of one box from the points idx only (the others are known to add 0 in
        it: a sub-box of a box where they add 0), and the points that may add more than 0
        (Eve's lowest gain below Bob's highest); every point of a sub-box's set is in it."""
        ub, _, _, kept = self.box_bounds(box, idx)
        return float(ub[0]), kept[0]

    def _state_flat(self, q, pu, pid, seg):
        """state_value at K states from (state, point) pairs (pid, seg: each pair's point and
        state)."""
        a = models.bob_gain_per_w(pu, self.ch.d_b_m2(q), self.ch.c_ab, self.sc.gamma0)
        d_w = models.uav_sq_dist_m2(q[seg], self.pts[pid], self.sc.altitude_m)
        b = models.eve_gain_per_w(pu[seg], d_w, self.c_aw[pid], self.sc.gamma0)
        _, low, p = self._max_pa_flat(a, b, pid, seg, pu)
        return low, p

    def state_value(self, q_xy: np.ndarray, pu: np.ndarray, idx: np.ndarray | None = None):
        """The term's maximum over P_a at states (q, P_u), from below (a value some P_a
        reaches), and that P_a; from the points idx only (exact when the others add 0)."""
        q = np.atleast_2d(np.asarray(q_xy, float))
        pu = np.broadcast_to(np.atleast_1d(np.asarray(pu, float)), (len(q),))
        base = np.arange(len(self.pi)) if idx is None else np.asarray(idx, int)
        low, p = np.empty(len(q)), np.empty(len(q))
        step = max(1, _PAIRS // max(1, len(base)))  # in batches of about _PAIRS pairs
        for i in range(0, len(q), step):
            k = len(q[i:i + step])
            low[i:i + k], p[i:i + k] = self._state_flat(
                q[i:i + k], pu[i:i + k], np.tile(base, k), np.repeat(np.arange(k), len(base)))
        return low, p

    def value(self, q_xy, pa, pu) -> np.ndarray:
        """The term itself at states (q, P_a, P_u) (for tests)."""
        q = np.atleast_2d(q_xy)
        pa, pu = np.atleast_1d(pa), np.atleast_1d(pu)
        g0 = self.sc.gamma0
        rb = models.rate_bits(models.bob_sinr(pa, pu, self.ch.d_b_m2(q), self.ch.c_ab, g0))
        d_w = models.uav_sq_dist_m2(q[:, None, :], self.pts[None], self.sc.altitude_m)
        re = models.rate_bits(models.eve_sinr(pa[:, None], pu[:, None], d_w, self.c_aw[None], g0))
        return models.secrecy_bits(rb[:, None], re) @ self.pi - self.lam_a * pa - self.lam_u * pu


@dataclass(frozen=True)
class Reach:
    """Slot n's reachable set: two discs (q0, r0) and (qf, rf) and the UAV's ellipse."""

    r0_m: float
    rf_m: float


def slot_reaches(sc) -> list[Reach]:
    """Reach of every slot: |q[n] - q0| <= V delta (n+1), |q[n] - qf| <= V delta (N-1-n)."""
    n = sc.n_slots
    return [Reach(sc.step_m * (i + 1) + POS_TOL_M, sc.step_m * (n - 1 - i) + POS_TOL_M)
            for i in range(n)]


def _ellipse_box(sc) -> tuple[np.ndarray, np.ndarray]:
    """Corners (lo, hi) of a box holding the UAV's 3-D ellipse (inside the ground ellipse's)."""
    from .region import RegionGeometry

    c, u, a, b, _ = RegionGeometry.of(sc).bounding_box()
    ext = np.abs(u) * a + np.abs(u[::-1]) * b
    return c - ext, c + ext


class _Leaves:
    """The branch-and-bound leaves over (x, y, P_u), shared by every slot."""

    def __init__(self, sp: SlotProblem, cell_m: float) -> None:
        sc = self.sc = sp.sc
        self.sp = sp
        self.q0, self.qf = sc.q0_m, sc.qf_m
        self.alice, self.bob = np.array(sc.alice_m[:2], float), np.array(sc.bob_m[:2], float)
        lo, hi = _ellipse_box(sc)
        nx = max(1, int(math.ceil((hi[0] - lo[0]) / cell_m)))
        ny = max(1, int(math.ceil((hi[1] - lo[1]) / cell_m)))
        xs, ys = np.linspace(lo[0], hi[0], nx + 1), np.linspace(lo[1], hi[1], ny + 1)
        #: P_u scale: the power that makes the jamming at distance H equal to the noise.
        self.pu_ref = self.sp.h2 / sc.gamma0
        edges = [0.0] + [e for e in self.pu_ref * 8.0 ** np.arange(-2, 8)
                         if e < sc.uav_power_peak_w] + [sc.uav_power_peak_w]
        boxes = [[xs[i], xs[i + 1], ys[j], ys[j + 1], edges[k], edges[k + 1]]
                 for i in range(nx) for j in range(ny) for k in range(len(edges) - 1)]
        bx = np.array(boxes, float)
        bx = bx[self._meets_ellipse(bx)]
        self.box = np.empty((0, 6))
        self.ub = np.empty(0)
        self.cval = np.empty(0)
        self.centre = np.empty((0, 2))
        self.side = np.empty(0, int)  # the side to halve (-1: the widest, `split`)
        self.act: list[np.ndarray] = []  # each leaf's packed set of points that may add
        self.new = np.empty(0, int)  # the leaves the last `_add` made
        self.evaluated = 0
        self._add(bx)

    def _box_dist(self, bx, p):
        dx = np.maximum(np.maximum(bx[:, 0] - p[0], p[0] - bx[:, 1]), 0.0)
        dy = np.maximum(np.maximum(bx[:, 2] - p[1], p[1] - bx[:, 3]), 0.0)
        return np.hypot(dx, dy)

    def _meets_ellipse(self, bx):
        """False only where no point of the box is in the UAV's ellipse."""
        h = self.sc.altitude_m
        da = np.hypot(self._box_dist(bx, self.alice), h)
        db = np.hypot(self._box_dist(bx, self.bob), h)
        return da + db <= 2.0 * self.sc.ellipse_a_m + POS_TOL_M

    def _sets(self, packed: list) -> list:
        m = len(self.sp.pi)
        return [np.flatnonzero(np.unpackbits(p, count=m)) for p in packed]

    def _bound_on_sets(self, bx: np.ndarray, sets: list, quadratic: np.ndarray | None = None):
        """box_bounds of the boxes, each on its own point set, in batches of about `_PAIRS`
        (box, point) pairs (memory); the quadratic-gap bound where `quadratic` (all when
        None), elsewhere the monotone one only (centre -inf)."""
        k = len(bx)
        quad = np.ones(k, bool) if quadratic is None else np.asarray(quadratic, bool)
        ub, cv, slack, kept = np.empty(k), np.empty(k), np.empty((k, 3)), [None] * k
        for q in (True, False):
            ids = np.flatnonzero(quad == q)
            i = 0
            while i < len(ids):
                j, tot = i + 1, len(sets[ids[i]])
                while j < len(ids) and tot + len(sets[ids[j]]) <= _PAIRS:
                    tot += len(sets[ids[j]])
                    j += 1
                part = ids[i:j]
                ub[part], cv[part], slack[part], kk = self.sp.box_bounds(
                    bx[part], sets=[sets[t] for t in part], quadratic=q)
                for t, s in zip(part, kk):
                    kept[t] = s
                i = j
        return ub, cv, slack, kept

    def _add(self, bx: np.ndarray, parents: list | None = None) -> None:
        """Bound the boxes bx; `parents`: each box's parent's packed point set (None: every
        point), so a box works only on the points that may add to its term."""
        if not len(bx):
            return
        m = len(self.sp.pi)
        c = np.column_stack([bx[:, :2].mean(axis=1), bx[:, 2:4].mean(axis=1)])
        sets = [np.arange(m)] * len(bx) if parents is None else self._sets(parents)
        # the quadratic-gap bound costs ~3x the monotone one and is the lower only on small
        # boxes (measured: rarely above 20 m on Table I's grid); a lower bound only steers the
        # refinement, so big boxes get a centre value only for the best few
        small = np.maximum(bx[:, 1] - bx[:, 0], bx[:, 3] - bx[:, 2]) <= _QUAD_M
        ub, cv, slack, kept = self._bound_on_sets(bx, sets, small | (m <= _FEW_POINTS))
        big = np.flatnonzero(cv == -np.inf)
        big = big[np.argsort(-ub[big])[:_LOW_PER_ADD]]
        if len(big):
            cv[big] = self.sp._state_flat(
                c[big], 0.5 * (bx[big, 4] + bx[big, 5]), np.concatenate([sets[i] for i in big]),
                np.repeat(np.arange(len(big)), [len(sets[i]) for i in big]))[0]
        act = []
        for s in kept:
            keep = np.zeros(m, bool)
            keep[s] = True
            act.append(np.packbits(keep))
        # where the quadratic-gap bound is the lower, halve the side of its largest slack
        side = np.where(np.isnan(slack).any(axis=1), -1,
                        np.argmax(np.nan_to_num(slack, nan=-1.0), axis=1))
        self.box = np.vstack([self.box, bx])
        self.ub = np.concatenate([self.ub, ub])
        self.cval = np.concatenate([self.cval, cv])
        self.centre = np.vstack([self.centre, c])
        self.side = np.concatenate([self.side, side])
        self.act += act
        self.evaluated += len(bx)
        self.new = np.arange(len(self.ub) - len(bx), len(self.ub))

    def meets(self, r: Reach) -> np.ndarray:
        """Leaves that may hold a point of the slot's reachable set."""
        return ((self._box_dist(self.box, self.q0) <= r.r0_m)
                & (self._box_dist(self.box, self.qf) <= r.rf_m))

    def _far(self, p) -> np.ndarray:
        """Each leaf's farthest distance to the point p (in the plane)."""
        fx = np.maximum(np.abs(self.box[:, 0] - p[0]), np.abs(self.box[:, 1] - p[0]))
        fy = np.maximum(np.abs(self.box[:, 2] - p[1]), np.abs(self.box[:, 3] - p[1]))
        return np.hypot(fx, fy)

    def clipped_upper(self, leaves: np.ndarray, r: Reach) -> np.ndarray:
        """Upper bounds of the leaves over their part inside the reachable set: each leaf
        shrunk to the bounding box of its part inside both discs (twice over: each disc's
        chord across the box's other side), then bounded (`box_bounds`, on the leaf's own
        points); -inf where that part is empty."""
        bx = self.box[leaves].copy()
        for c, rad in ((self.q0, r.r0_m), (self.qf, r.rf_m)) * 2:
            for k in (0, 1):  # x from the y range, then y from the new x range
                o = 2 * (1 - k)
                d = np.maximum(np.maximum(bx[:, o] - c[1 - k], c[1 - k] - bx[:, o + 1]), 0.0)
                w = np.sqrt(np.maximum(rad * rad - d * d, 0.0))
                w = np.where(d <= rad, w, -np.inf)
                bx[:, 2 * k] = np.maximum(bx[:, 2 * k], c[k] - w)
                bx[:, 2 * k + 1] = np.minimum(bx[:, 2 * k + 1], c[k] + w)
        ok = (bx[:, 0] <= bx[:, 1]) & (bx[:, 2] <= bx[:, 3])
        out = np.full(len(bx), -np.inf)
        if ok.any():
            sel = np.flatnonzero(ok)
            out[sel] = self._bound_on_sets(bx[sel], self._sets([self.act[leaves[i]]
                                                                 for i in sel]))[0]
        return np.minimum(out, self.ub[leaves])  # the shrunk box lies inside the leaf

    def slot_upper(self, reach: list[Reach], floor: float, clip_budget: int = 0) -> np.ndarray:
        """Each slot's bound from the leaves as they are (the group runs only chose what to
        refine): the largest bound over the leaves that meet its reachable set, a leaf that
        crosses the set's edge bounded over its part inside (`clipped_upper`, in order of
        its own bound while that may beat the best so far) until `clip_budget` such boxes
        were bounded (the others keep their own bound)."""
        d0, df = self._box_dist(self.box, self.q0), self._box_dist(self.box, self.qf)
        f0, ff = self._far(self.q0), self._far(self.qf)
        out = np.full(len(reach), floor)
        spent = 0
        for n, r in enumerate(reach):
            meets = (d0 <= r.r0_m) & (df <= r.rf_m)
            inside = meets & (f0 <= r.r0_m) & (ff <= r.rf_m)
            best = max(floor, float(self.ub[inside].max(initial=-np.inf)))
            cand = np.flatnonzero(meets & ~inside & (self.ub > best))
            cand = cand[np.argsort(-self.ub[cand])]
            for k in range(0, len(cand), _BATCH):
                part = cand[k:k + _BATCH]
                part = part[self.ub[part] > best]
                if not len(part):
                    break
                if spent >= clip_budget:
                    best = max(best, float(self.ub[part].max()))
                    break
                spent += len(part)
                best = max(best, float(self.clipped_upper(part, r).max()))
            out[n] = best
        return out

    def centre_inside(self, r: Reach) -> np.ndarray:
        c = self.centre
        sc = self.sc
        ok = ((np.linalg.norm(c - self.q0, axis=1) <= r.r0_m)
              & (np.linalg.norm(c - self.qf, axis=1) <= r.rf_m))
        slack = 2 * sc.ellipse_a_m - (uav_dist_m(c, self.alice, sc.altitude_m)
                                      + uav_dist_m(c, self.bob, sc.altitude_m))
        return ok & (slack >= 0)

    def split(self, idx: np.ndarray) -> None:
        """Halve the leaves idx: along the side of the quadratic-gap bound's largest slack
        where that bound is the lower, else along the widest side (P_u measured on a log
        scale)."""
        bx = self.box[idx]
        w_pos = np.maximum(bx[:, 1] - bx[:, 0], bx[:, 3] - bx[:, 2]) / _SPLIT_M
        eps = self.pu_ref / 64.0
        w_pu = np.log2((bx[:, 5] + eps) / (bx[:, 4] + eps))
        self.new = np.empty(0, int)
        kids, par = [], []
        for i, b, wp, wu in zip(idx, bx, w_pos, w_pu):
            b1, b2 = b.copy(), b.copy()
            side = self.side[i]
            if side < 0:
                side = 2 if wu > wp else (0 if b[1] - b[0] >= b[3] - b[2] else 1)
            if side == 2:
                m = math.sqrt((b[4] + eps) * (b[5] + eps)) - eps
            else:
                m = 0.5 * (b[2 * side] + b[2 * side + 1])
            b1[2 * side + 1] = b2[2 * side] = m
            kids += [b1, b2]
            par += [self.act[i], self.act[i]]
        keep = np.ones(len(self.box), bool)
        keep[idx] = False
        self.box, self.ub = self.box[keep], self.ub[keep]
        self.cval, self.centre = self.cval[keep], self.centre[keep]
        self.side = self.side[keep]
        self.act = [a for a, k in zip(self.act, keep) if k]
        kb = np.array(kids)
        inside = self._meets_ellipse(kb)
        self._add(kb[inside], [a for a, k in zip(par, inside) if k])


def _slot_max(leaves: _Leaves, r: Reach, floor: float, tol: float, max_boxes: int) -> float:
    """A proven upper bound of the slot's maximum over its reachable set."""
    while True:
        meets = leaves.meets(r)
        inside = meets & leaves.centre_inside(r)
        lb = max(floor, float(leaves.cval[inside].max()) if inside.any() else floor)
        open_ = np.flatnonzero(meets & (leaves.ub > lb + tol))
        if not len(open_) or leaves.evaluated >= max_boxes:
            return float(leaves.ub[meets].max()) if meets.any() else floor
        top = open_[np.argsort(-leaves.ub[open_])[:_BATCH // 2]]
        leaves.split(top)


def _reach_range(r0: np.ndarray, rf: np.ndarray, d0: np.ndarray, df: np.ndarray):
    """The first and last slot whose discs reach distances d0 from q0 and df from qf (r0
    rises with the slot, rf falls); first > last where none does."""
    return (np.searchsorted(r0, d0, "left"),
            len(rf) - 1 - np.searchsorted(rf[::-1], df, "left"))


def _range_min(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """min of v[lo..hi] for each pair lo <= hi (a sparse table)."""
    tab = [v]
    while 2 ** len(tab) <= len(v):
        s = 2 ** (len(tab) - 1)
        tab.append(np.minimum(tab[-1][:-s], tab[-1][s:]))
    k = np.floor(np.log2(np.maximum(hi - lo + 1, 1))).astype(int)
    out = np.empty(len(lo))
    for j in np.unique(k):
        sel = k == j
        out[sel] = np.minimum(tab[j][lo[sel]], tab[j][hi[sel] - 2 ** j + 1])
    return out


def _refine_slots(leaves: _Leaves, reach: list[Reach], floor: float, tol: float,
                  max_boxes: int) -> None:
    """Refine the leaves for every slot at once: a leaf meets a run of consecutive slots
    [lo, hi] (the discs' radii are monotone in the slot); L_n, slot n's best value found (box
    centres inside its set, at least `floor`), and a leaf matters while its bound exceeds
    the least L over its run: the leaves with the largest such excess are halved first,
    until none exceeds it by more than tol or the work cap is spent. Only the choice of
    leaves depends on L; the bound is read off the leaves (`_Leaves.slot_upper`)."""
    r0 = np.array([r.r0_m for r in reach])
    rf = np.array([r.rf_m for r in reach])
    best = np.full(len(reach), floor)
    sc = leaves.sc

    def paint(ids: np.ndarray) -> None:
        c = leaves.centre[ids]
        ell = (uav_dist_m(c, leaves.alice, sc.altitude_m)
               + uav_dist_m(c, leaves.bob, sc.altitude_m)) <= 2 * sc.ellipse_a_m
        lo, hi = _reach_range(r0, rf, np.linalg.norm(c - leaves.q0, axis=1),
                              np.linalg.norm(c - leaves.qf, axis=1))
        for i, a, b, e in zip(ids, lo, hi, ell):
            if e and a <= b and leaves.cval[i] > -np.inf:
                best[a:b + 1] = np.maximum(best[a:b + 1], leaves.cval[i])

    paint(np.arange(len(leaves.ub)))
    while leaves.evaluated < max_boxes:
        lo, hi = _reach_range(r0, rf, leaves._box_dist(leaves.box, leaves.q0),
                              leaves._box_dist(leaves.box, leaves.qf))
        meets = np.flatnonzero(lo <= hi)
        excess = leaves.ub[meets] - _range_min(best, lo[meets], hi[meets])
        open_ = np.flatnonzero(excess > tol)
        if not len(open_):
            return
        top = meets[open_[np.argsort(-excess[open_])[:_SPLIT_BATCH]]]
        leaves.split(top)
        paint(leaves.new)


def _group_search(leaves: _Leaves, reach: list[Reach], floor: float, tol: float,
                  max_boxes: int, groups: int) -> None:
    """Refine the leaves for `groups` runs of consecutive slots, each over the union of its
    slots' reachable sets: the whole ellipse first on `_FULL_SHARE` of the work cap (its
    maximum bounds every slot), then each group on an equal share of the rest."""
    sc, n = leaves.sc, len(reach)
    cuts = np.unique(np.linspace(0, n, min(n, max(1, groups)) + 1).round().astype(int))
    far = 4.0 * sc.ellipse_a_m + float(np.linalg.norm(sc.q0_m - sc.qf_m))
    # the whole ellipse first: its maximum bounds every slot, and refining it where the best
    # states are spends the work cap where every group gains (a group's own search below only
    # lowers its leaves further)
    _slot_max(leaves, Reach(far, far), floor, tol, int(_FULL_SHARE * max_boxes))
    runs = list(zip(cuts[:-1], cuts[1:]))
    for k, (i0, i1) in enumerate(runs):
        key = Reach(min(max(r.r0_m for r in reach[i0:i1]), far),
                    min(max(r.rf_m for r in reach[i0:i1]), far))
        # the rest of the work cap in equal shares over the groups still to bound
        cap = leaves.evaluated + (max_boxes - leaves.evaluated) // (len(runs) - k)
        _slot_max(leaves, key, floor, tol, cap)


def dual_bound(sc, points_xy_m, weights, lam_a: float, lam_u: float = 0.0, *,
               tol_bps_hz: float = 2e-3, cell_m: float = 150.0, max_boxes: int = 4000,
               groups: int = 24) -> tuple[float, int]:
    """bound(lam) of the module docstring on a point set, and the boxes it evaluated.

    On a large point set the leaves are refined for all slots at once (`_refine_slots`), on a
    small one for `groups` runs of consecutive slots (`_group_search`); each slot's bound is
    then read off the leaves meeting its own set (`_Leaves.slot_upper`). `max_boxes` caps the
    work (the bound stays valid, only looser)."""
    sp = SlotProblem(sc, points_xy_m, weights, lam_a, lam_u)
    leaves = _Leaves(sp, cell_m)
    # P_u = 0 is reachable in every slot and there the term does not depend on q
    floor = float(sp.state_value(sc.q0_m, 0.0)[0][0])
    reach = slot_reaches(sc)
    n = len(reach)
    if len(sp.pi) > _FEW_POINTS:
        _refine_slots(leaves, reach, floor, tol_bps_hz, max_boxes)
    else:
        _group_search(leaves, reach, floor, tol_bps_hz, max_boxes, groups)
    clip = int(_CLIP_SHARE * max_boxes) if len(sp.pi) <= _FEW_POINTS else _CLIP_LARGE
    total = float(np.sum(leaves.slot_upper(reach, floor, clip)))
    budget = (lam_a * (sc.source_power_avg_w + POW_TOL_W)
              + lam_u * (sc.uav_power_avg_w + POW_TOL_W))
    return budget + total / n, leaves.evaluated


def _start_lam_a(sc, points_xy_m, weights) -> float:
    """H'(Pbar_a) with no jamming: the multiplier that makes a slot without jamming spend
    exactly the average power (the jamming slots want a little more)."""
    sp = SlotProblem(sc, points_xy_m, weights)
    p = sc.source_power_avg_w
    a = models.bob_gain_per_w(0.0, 1.0, sp.ch.c_ab, sc.gamma0)
    b = sp.c_aw
    on = b < a
    return float(np.sum(sp.pi[on] * (a / (1 + a * p) - b[on] / (1 + b[on] * p))) / models.LN2)


#: Spacing of the sampled positions and number of jamming levels of the lam_a estimate.
_EST_CELL_M = 10.0
_EST_PU_LEVELS = 24
#: The lam_a search on the estimate: a log grid lam0 / 16 x 4^k, k < _EST_GRID, then a golden
#: section of `_EST_STEPS` steps between the best one's neighbours.
_EST_GRID = 12
_EST_STEPS = 10
#: Multiples of the estimate's least lam_a the branch and bound is run at (the least kept).
_EST_AROUND = (0.5, 1.0, 2.0, 4.0)


def dual_estimate(sc, points_xy_m, weights, cell_m: float = _EST_CELL_M,
                  pu_levels: int = _EST_PU_LEVELS):
    """lam_a -> an estimate of bound(lam_a, lam_u = 0) from below: each slot's maximum over
    sampled states (positions on a `_EST_CELL_M` grid inside its reachable set and the
    ellipse, `_EST_PU_LEVELS` jamming levels, P_a by the bisection) instead of the proven one.
    It only chooses lam_a (every lam_a gives a valid bound); a maximum of functions affine in
    lam_a up to the bisection, so nearly convex and a golden section finds its least."""
    lo, hi = _ellipse_box(sc)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], cell_m), np.arange(lo[1], hi[1], cell_m))
    q = np.column_stack([gx.ravel(), gy.ravel()])
    q = q[scenario_ellipse_slack_m(sc, q) >= 0]
    reach = slot_reaches(sc)
    d0 = np.linalg.norm(q - sc.q0_m, axis=1)
    df = np.linalg.norm(q - sc.qf_m, axis=1)
    meets = ((d0[None] <= np.array([r.r0_m for r in reach])[:, None])
             & (df[None] <= np.array([r.rf_m for r in reach])[:, None]))
    h2 = float(sc.altitude_m) ** 2
    levels = np.r_[0.0, np.geomspace(h2 / sc.gamma0 / 64.0, sc.uav_power_peak_w, pu_levels)]

    def at(lam_a: float) -> float:
        sp = SlotProblem(sc, points_xy_m, weights, lam_a)
        g = np.full(len(q), -np.inf)
        for pu in levels:
            g = np.maximum(g, sp.state_value(q, np.full(len(q), pu))[0])
        floor = float(sp.state_value(sc.q0_m, 0.0)[0][0])
        per = np.where(meets, g[None], -np.inf).max(axis=1, initial=-np.inf)
        return lam_a * (sc.source_power_avg_w + POW_TOL_W) + float(np.maximum(per, floor).mean())

    return at


def _golden_least(f, lo: float, hi: float, steps: int) -> float:
    """The least of f found by a golden section of log lam over [lo, hi] (`steps` shrinks
    after the first two points; f is evaluated once per lam); returns that lam."""
    tried: dict[float, float] = {}

    def at(x: float) -> float:
        lam = math.exp(x)
        if lam not in tried:
            tried[lam] = f(lam)
        return tried[lam]

    lo, hi = math.log(lo), math.log(hi)
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    for _ in range(steps):
        if at(x1) <= at(x2):  # the minimum lies in [lo, x2]
            hi, x2, x1 = x2, x1, x2 - g * (x2 - lo)
        else:  # in [x1, hi]
            lo, x1, x2 = x1, x2, x1 + g * (hi - x1)
    return min(tried, key=tried.get)


#: Work cap of one dual_bound, in box x point evaluations (Table I expected: `_MAX_BOXES`).
MAX_WORK = 8.1e8
#: The lam_a estimate on a large point set: this many points, positions this far apart, this
#: many jamming levels (~0.6 s per lam_a on Table I), on the grid lam0 x _LARGE_EST_GRID.
_LARGE_EST_POINTS = 800
_LARGE_EST_CELL_M = 25.0
_LARGE_EST_LEVELS = 10
_LARGE_EST_GRID = (0.85, 1.0, 1.15, 1.3, 1.6)
#: At most this many boxes per run.
_MAX_BOXES = 42_000
#: Golden-section steps of the coarse-run lam_a search on a few points (one run each, + 1).
_GOLDEN_STEPS = 2


def point_set_bound(sc, points_xy_m, weights, *, lam_a: float | None = None,
                    **kw) -> tuple[float, float, int]:
    """min over lam_a of dual_bound (lam_u = 0: the optimum jams far below its budget);
    returns (bound, lam_a, boxes). Every evaluated lam_a gives a valid bound and the least
    is returned. On a few points (cheap states) lam_a is the least of `dual_estimate` on a
    log grid from lam0 / 16 (lam0 = H'(Pbar_a) without jamming, at least 1e-3), refined by a
    golden section between the best grid value's neighbours (the estimate follows the dual's
    shape; coarse runs of the branch and bound mostly measure their own resolution, and chose
    a lam_a 4.5x too small for `known` on Table I), full runs at 0.5-4x it, and also at the
    best of a golden section of log lam_a over [lam0, 2.5 lam0] on coarse runs (an eighth of
    the boxes, twice the gap tolerance), the least of all kept.
    On a large point set lam_a is the least of `dual_estimate` on a random subsample of the
    points with coarser states (`_LARGE_EST_*`), on the grid lam0 x `_LARGE_EST_GRID` and a
    golden section, and the branch and bound is run once there. `kw` go to dual_bound."""
    m = len(np.atleast_2d(points_xy_m))
    kw.setdefault("max_boxes", int(min(_MAX_BOXES, max(2000, MAX_WORK / m))))
    lam0 = _start_lam_a(sc, points_xy_m, weights) if lam_a is None else lam_a
    if lam_a is not None:
        v, nb = dual_bound(sc, points_xy_m, weights, lam0, **kw)
        return v, lam0, nb
    base = max(lam0, 1e-3)
    if m <= 100:
        est = dual_estimate(sc, points_xy_m, weights)
        grid = base / 16.0 * 4.0 ** np.arange(_EST_GRID)
        vals = [est(lam) for lam in grid]
        k = int(np.argmin(vals))
        best = _golden_least(est, grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)],
                             _EST_STEPS)
        best = best if est(best) <= vals[k] else float(grid[k])
        # the estimate sees the relaxation, not the boxes' resolution, which also depends on
        # lam_a (coarse runs mostly measure their own): full runs at a few multiples of it
        runs = {float(lam): dual_bound(sc, points_xy_m, weights, lam, **kw)
                for lam in best * np.array(_EST_AROUND)}
        # and the golden section of coarse runs over [lam0, 2.5 lam0] (the earlier choice):
        # at some points it was the tighter one (flight time 210 s, Eve 3: 0.0806 against
        # 0.0998), and every lam_a gives a valid bound, so the least of both is kept
        coarse = dict(kw, max_boxes=max(200, kw["max_boxes"] // 8),
                      tol_bps_hz=2 * kw.get("tol_bps_hz", 2e-3))
        tried: dict[float, float] = {}

        def at(lam: float) -> float:
            tried[lam] = dual_bound(sc, points_xy_m, weights, lam, **coarse)[0]
            return tried[lam]

        gold = _golden_least(at, base, 2.5 * base, _GOLDEN_STEPS)
        if gold not in runs:
            runs[gold] = dual_bound(sc, points_xy_m, weights, gold, **kw)
        for lam, v in tried.items():  # the coarse runs are valid bounds too
            runs[lam] = min(runs.get(lam, (np.inf, 0)), (v, coarse["max_boxes"]))
        best = min(runs, key=lambda lam: runs[lam][0])
        return runs[best][0], best, runs[best][1]
    # a large point set: the estimate on a random subsample of the points (reweighted to the
    # same total), coarser states; on Table I its least lam_a (1.09 lam0) is where full runs
    # are least (measured at 30,000 boxes: 0.2698, 0.2696, 0.2696, 0.2708 at 1.04, 1.09,
    # 1.13, 1.27 lam0), while coarse runs of the branch and bound had chosen 1.40 lam0
    sub = np.random.default_rng(0).choice(m, min(m, _LARGE_EST_POINTS), replace=False)
    w = np.asarray(weights, float).ravel()
    est = dual_estimate(sc, np.atleast_2d(points_xy_m)[sub], w[sub] * w.sum() / w[sub].sum(),
                        _LARGE_EST_CELL_M, _LARGE_EST_LEVELS)
    grid = base * np.array(_LARGE_EST_GRID)
    vals = [est(lam) for lam in grid]
    k = int(np.argmin(vals))
    best = _golden_least(est, grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)], 3)
    best = best if est(best) <= vals[k] else float(grid[k])
    v, nb = dual_bound(sc, points_xy_m, weights, best, **kw)
    return v, best, nb


def _protectable(ev) -> tuple[np.ndarray, np.ndarray, float]:
    """The grid points some plan might protect, their weights, and the unprotectable share."""
    imp = ev.impossible()
    return ev.points_xy_m[~imp], ev.weights[~imp], risk.weighted_mean(ev.weights, imp)


def certify(sc, objective: str, eve_xy_m=None, **kw) -> Bound:
    """The certified bound of `objective` on scenario `sc`, for the plan's metrics' grid."""
    from .metrics import SecrecyEvaluator

    t0 = time.perf_counter()
    obj = Objective(objective)
    if getattr(sc, "k", 1) > 1:  # every relaxation here is of one UAV's constraints
        raise BoundError(f"bound: no certified bound for a fleet of {sc.k} UAVs")
    if obj is Objective.KNOWN:
        if eve_xy_m is None:
            raise BoundError("bound: the known objective needs Eve's position")
        pts, w = np.asarray(eve_xy_m, float).ravel()[:2].reshape(1, 2), np.ones(1)
        up, lam, nb = point_set_bound(sc, pts, w, **kw)
        return Bound(obj.value, up, METHOD_DUAL + ", at Eve's position", lam, 0.0, nb,
                     time.perf_counter() - t0)
    if obj not in (Objective.EXPECTED, Objective.CVAR, Objective.COVERAGE, Objective.WORST):
        raise BoundError(f"bound: no certified bound for objective {obj.value}")
    ev = SecrecyEvaluator(sc)
    pts, w, z = _protectable(ev)
    if obj is Objective.COVERAGE or (obj is Objective.WORST and z > 0):  # without B
        return relaxed_bound(None, obj, sc, z)
    up, lam, nb = point_set_bound(sc, pts, w, **kw) if len(pts) else (0.0, 0.0, 0)
    b = Bound(Objective.EXPECTED.value, float(up), METHOD_DUAL + ", evaluation grid", lam, 0.0,
              nb, time.perf_counter() - t0)
    return b if obj is Objective.EXPECTED else relaxed_bound(b, obj, sc, z)


def relaxed_bound(expected: Bound | None, obj: Objective, sc, z: float) -> Bound:
    """cvar, coverage and worst from the expected bound B and the unprotectable share z
    (where S = 0 for every plan):
    - coverage <= 1 - z (S >= s_min > 0 needs a protectable point);
    - CVaR_alpha <= (alpha - z)^+ / (alpha (1 - z)) B: the worst alpha share holds the z
      zeros and the lowest (alpha - z) of the rest, whose mean is at most the rest's mean,
      E[S] / (1 - z) <= B / (1 - z);
    - worst <= 0 if z > 0, else worst <= E[S] <= B.
    `expected` may be None where B is not needed (coverage; worst with z > 0)."""
    if obj is Objective.COVERAGE:
        up, how = 1.0 - z, "the share of the grid where S can be positive (not a rate)"
    elif obj is Objective.WORST and z > 0:
        up, how = 0.0, "0: a grid point is unprotectable (S = 0 there for every plan)"
    elif obj is Objective.CVAR:
        a = sc.alpha
        up = max(0.0, a - z) / (a * (1.0 - z)) * expected.upper_bps_hz if z < 1 else 0.0
        how = "CVaR <= (alpha - z)/(alpha (1 - z)) x the expected bound, z = unprotectable share"
    else:
        up, how = expected.upper_bps_hz, "no unprotectable grid point: the expected bound"
    if expected is None:
        return Bound(obj.value, float(up), how)
    return Bound(obj.value, float(up), how + "; expected bound: " + expected.method,
                 expected.lam_a, 0.0, expected.boxes, expected.time_s)


def plan_value(metrics: dict, objective: str, eve_xy_m=None) -> float:
    """The plan's value of the objective on the metrics' evaluation grid (`metrics`: the plan
    file's dict or a `metrics.Metrics`)."""
    obj = Objective(objective)
    if not isinstance(metrics, dict):
        metrics = metrics.to_dict()
    if obj is Objective.KNOWN:
        e = np.asarray(eve_xy_m, float).ravel()[:2]
        for c in metrics["at_candidates"]:
            if np.allclose(c["eve_m"][:2], e):
                return float(c["secrecy_bps_hz"])
        raise BoundError("bound: Eve's position is not among the plan's candidates")
    return float(metrics[{Objective.EXPECTED: "expected_bps_hz", Objective.CVAR: "cvar_bps_hz",
                          Objective.COVERAGE: "coverage",
                          Objective.WORST: "worst_bps_hz"}[obj]])



def _bound_objective(objective: str) -> str:
    """The objective a plan is certified as: a baseline as the objective it stands in for
    (`paper` plans are scored on the evaluation grid as `expected` ones)."""
    return {Objective.STRAIGHT.value: Objective.EXPECTED.value,
            Objective.PAPER.value: Objective.EXPECTED.value,
            Objective.HOVER.value: Objective.KNOWN.value}.get(objective, objective)


def attach(plan, metrics: dict, certify_fn=None) -> dict:
    """Certify the plan's objective on its scenario and put the `"bound"` entry into
    `metrics` when it is the plan file's dict; returns the entry."""
    eve = plan.extra.get("eve_m") if plan.extra else None
    obj = _bound_objective(plan.objective)
    b = (certify_fn or certify)(plan.scenario, obj, eve)
    entry = b.as_json(plan_value(metrics, obj, eve))
    if isinstance(metrics, dict):  # a frozen Metrics carries no bound: the caller adds it
        metrics["bound"] = entry
    return entry


_MEMO: dict[str, Bound] = {}


def _certify_memo(sc, objective: str, eve_xy_m=None) -> Bound:
    """certify, once per (scenario, objective, Eve) in this process (a sweep certifies the
    same scenario for several methods)."""
    import json

    e = None if eve_xy_m is None else [float(v) for v in np.ravel(eve_xy_m)[:2]]
    key = json.dumps([sc.to_dict(), objective, e], sort_keys=True, default=str)
    if key in _MEMO:
        return _MEMO[key]
    obj = Objective(objective)
    if obj is Objective.CVAR:  # from the expected one
        from .metrics import SecrecyEvaluator

        b = relaxed_bound(_certify_memo(sc, Objective.EXPECTED.value), obj, sc,
                          _protectable(SecrecyEvaluator(sc))[2])
    else:
        b = certify(sc, objective, eve_xy_m)
    _MEMO[key] = b
    return b


def attach_cached(plan, metrics: dict) -> dict:
    """attach, with the bound computed once per scenario, objective and Eve in the process."""
    return attach(plan, metrics, _certify_memo)
