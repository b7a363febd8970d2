"""The separable power steps (MODEL.md section 6): Alice's P_a and the UAV's P_u, each the
maximizer of a concave minorant under peak and average limits, found through the budget's
multiplier (no conic solver)."""
from __future__ import annotations

from typing import Callable

import numpy as np

from .. import models
from ..objectives import Objective
from .problem import Phase, ProblemData


def budget_split(x_of_lam: Callable[[float], tuple[np.ndarray, np.ndarray]], budget: float,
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


def roots_of(grad, hess, hi: np.ndarray, iters: int = 100):
    """x(lam) = root_decreasing(grad, hess, hi, lam, iters, ends) for the many lam that
    budget_split tries, with the gradients at the two ends of [0, hi] (they do not depend on
    lam) computed once. Returns (x_of_lam, the gradient at 0 over all slots)."""
    all_idx = np.arange(len(hi))
    ends = (grad(hi.copy(), all_idx), grad(np.zeros(len(hi)), all_idx))
    return (lambda lam: root_decreasing(grad, hess, hi, lam, iters, ends)), ends[1]


def root_decreasing(grad, hess, hi: np.ndarray, lam: float, iters: int = 100,
                    ends: tuple[np.ndarray, np.ndarray] | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Per slot, the x in [0, hi] where the decreasing grad(x, idx) equals lam.

    Safeguarded Newton (bisection when a Newton step leaves the bracket), on the slots not
    yet converged only, to a tolerance of 1e-12 of the upper bound. The gradients here are
    convex as well as decreasing, so Newton started at the left end climbs to the root
    without overshooting. `ends`: grad at hi and at 0 over all slots, if known (roots_of).
    """
    n = len(hi)
    x = np.zeros(n)
    dx = np.zeros(n)
    all_idx = np.arange(n)
    if ends is None:
        ends = (grad(hi.copy(), all_idx), grad(np.zeros(n), all_idx))
    g_hi = ends[0] - lam
    # Strict: a slot whose gradient is 0 everywhere (no term depends on it) takes 0, so
    # x(lam) has no jump at lam = 0 and unused budget stays unused.
    x[g_hi > 0] = hi[g_hi > 0]
    g_lo = ends[1] - lam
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


def silence_jam(pa: np.ndarray, pu: np.ndarray) -> np.ndarray:
    """`pu` with 0 wherever Alice is silent: with P_a = 0 both rates are 0 whatever P_u, so
    jamming there only spends the budget (docs/SOLVER.md, "Silent slots")."""
    return np.where(pa > 0, pu, 0.0)


def pa_step(d: ProblemData, q, pa, pu, phase: Phase) -> np.ndarray:
    """Alice's powers: the concave minorant's maximizer under the power limits."""
    if d.objective == Objective.PAPER:
        h_b = d.paper_bob_gain(q, pu)
        y_e = d.sc.eve_mean_gain
        hi = np.full(d.n, d.pa_max)

        def grad(x, idx):
            return models.paper_rate_dp(h_b[idx], x, y_e)  # concave in P_a

        x_of, g0 = roots_of(grad, None, hi, iters=60)
        return budget_split(x_of, d.n * d.pa_avg, float(g0.max()))
    st = d.state(q, pa, pu)
    wmat = d.weights[None] * d.active(st, pa, pu, phase)

    def terms():
        beta = d.eve_beta(pu, st["d_w"])
        return d.bob_alpha(pu, st["d_b"]), beta, 1.0 + beta * pa[:, None]

    alpha, beta, den = d.state_terms(st, "pa_step", terms)
    k = wmat.sum(axis=1)
    # Eve's rate ln(1 + beta P) is concave in P: its tangent is an upper bound.
    s = (wmat * beta / den).sum(axis=1)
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
    return budget_split(x_of, d.n * d.pa_avg, lam_hi)


def pu_step(d: ProblemData, q, pa, pu, phase: Phase) -> np.ndarray:
    """The UAV's jamming powers: the concave minorant's maximizer under the power limits."""
    hi = np.full(d.n, d.pu_max)
    if d.objective == Objective.PAPER:
        return paper_jam_step(d, d.bob_sq_dist_m2(q), np.zeros(d.n), pa, hi, d.n * d.pu_avg)
    st = d.state(q, pa, pu)
    wmat = d.weights[None] * d.active(st, pa, pu, phase)

    def terms():
        u_w = d.g0 / st["d_w"]
        return d.g0 / st["d_b"], u_w, 1.0 + d.c_aw[None] * pa[:, None] + u_w * pu[:, None]

    u_b, u_w, den_w = d.state_terms(st, "pu_step", terms)  # den_w: a_w + u_w P_u
    a_b = 1.0 + models.BOB_BOUND_FACTOR * d.c_ab * pa
    k = wmat.sum(axis=1)
    # ln(1 + u_b P) and ln(a_w + u_w P) enter with a minus sign: tangents bound them above.
    s = k * u_b / (1.0 + u_b * pu) + (wmat * u_w / den_w).sum(axis=1)

    # The kept Eve terms as a list of active (slot, point) pairs: work per Newton step is
    # proportional to the pairs, not to N x M dense temporaries.
    pairs = _PairSums(d.n, wmat, u_w)

    def grad(x, idx):
        return k[idx] * u_b[idx] / (a_b[idx] + u_b[idx] * x) + pairs(x, idx)[0] - s[idx]

    def hess(x, idx):
        return -k[idx] * (u_b[idx] / (a_b[idx] + u_b[idx] * x)) ** 2 - pairs(x, idx)[1]

    x_of, g0 = roots_of(grad, hess, hi)
    return budget_split(x_of, d.n * d.pu_avg, max(float(g0.max()), 1e-12))


def paper_jam_step(d: ProblemData, d_b, jam_other, pa, hi, budget: float) -> np.ndarray:
    """The `paper` objective's jamming of one vehicle (distances `d_b` to Bob), the others'
    jamming at Bob `jam_other` fixed (0 for one UAV): the true per-slot objective maximized
    with its exact gradient (chain rule through h_b), under the peak `hi` and the `budget`."""
    u_b = d.g0 / d_b
    y_e = d.sc.eve_mean_gain

    def grad(x, idx):
        h_b = models.paper_bob_gain(x * d.g0 / d_b[idx] + jam_other[idx], 1.0, d.c_ab, 1.0)
        dh = -d.c_ab * u_b[idx] / (x * u_b[idx] + jam_other[idx] + 1.0) ** 2
        return models.paper_rate_dhb(h_b, pa[idx], y_e) * dh

    x_of, g0 = roots_of(grad, None, hi, iters=60)
    return budget_split(x_of, budget, max(float(g0.max()), 1e-12))


class _PairSums:
    """Per slot n in `idx`, sum over its active pairs of w u/(1 + u x_n) and of w (u/(1 + u x_n))^2
    (the P_u step's Eve terms and their slopes). The pairs are stored by slot (CSR), so a call
    costs the pairs of `idx` only, and the two sums of one (x, idx) are computed once, for the
    gradient and the Hessian that root_decreasing asks for at the same point."""

    def __init__(self, n: int, wmat: np.ndarray, u_w: np.ndarray) -> None:
        # the pairs row-major (sorted by slot), as np.nonzero lists them, by a mask (faster)
        live = wmat != 0
        counts = np.count_nonzero(live, axis=1)
        ps = np.repeat(np.arange(len(counts)), counts)
        self.n, self.ps, self.u, self.w = n, ps, u_w[live], wmat[live]
        self.ptr = np.searchsorted(ps, np.arange(n + 1))
        self._last: tuple | None = None

    def __call__(self, x: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        last = self._last
        if last is not None and np.array_equal(last[0], idx) and np.array_equal(last[1], x):
            return last[2]
        if len(idx) < self.n:
            cnt = self.ptr[idx + 1] - self.ptr[idx]
            first = np.repeat(self.ptr[idx] - np.cumsum(cnt) + cnt, cnt)
            sel = first + np.arange(int(cnt.sum()))
        else:
            sel = slice(None)
        x_full = np.zeros(self.n)
        x_full[idx] = x
        sl, uu, ww = self.ps[sel], self.u[sel], self.w[sel]
        r = uu / (1.0 + uu * x_full[sl])
        out = (np.bincount(sl, ww * r, minlength=self.n)[idx],
               np.bincount(sl, ww * r ** 2, minlength=self.n)[idx])
        self._last = (idx.copy(), np.array(x, copy=True), out)
        return out


def at_points(a: np.ndarray, cols: np.ndarray | None) -> np.ndarray:
    """`a`'s columns (last axis) `cols`, C-ordered (a fancy index of the last axis is not,
    and a sum over slots of a non-C array may take another order); all of `a` for None."""
    return a if cols is None else np.take(a, cols, axis=-1)


def scatter_points(vals: np.ndarray, cols: np.ndarray | None, m: int) -> np.ndarray:
    """Per-point values at `cols` into all m points, 0 at the others (all for None)."""
    if cols is None:
        return vals
    out = np.zeros(m)
    out[cols] = vals
    return out


def pa_minorant(d: ProblemData, st, pa, pu, act, cols: np.ndarray | None = None):
    """The P_a step's minorant per Eve point (nats, summed over the active slots, / N) as a
    function of P_a, tight at `pa`: Bob's ln(1 + alpha P) kept, Eve's by its tangent.
    Returns the function and its terms (alpha, bhat, eve0): Eve's tangent is eve0 + bhat P.

    `cols` (one UAV; ascending, at least 2; cvar.live_points): the minorant at these points
    only, the same operations per point, 0 at the others (the terms are these points')."""
    n = d.n
    alpha = d.bob_alpha(pu, st["d_b"])
    if cols is None:
        beta = d.eve_beta(pu, st["d_w"])
    else:
        beta = models.eve_gain_per_w(pu[:, None], at_points(st["d_w"], cols),
                                     d.c_aw[cols][None], d.g0,
                                     den=at_points(d.eve_den(pu, st["d_w"]), cols))
    act = at_points(act, cols).astype(float)  # 1.0 / 0.0, once, not cast in every call
    bp = beta * pa[:, None]
    bhat = beta / (1.0 + bp)
    eve0 = np.log1p(bp) - bhat * pa[:, None]
    m = d.c_aw.shape[-1]

    def surr_all(p):
        val = np.log1p(alpha * p)[:, None] - eve0
        val -= bhat * p[:, None]
        val *= act
        return scatter_points(val.sum(axis=0) / n, cols, m)

    return surr_all, (alpha, bhat, eve0)


def pu_minorant(d: ProblemData, st, pa, pu, act, cols: np.ndarray | None = None):
    """The P_u step's minorant per Eve point (nats, / N) as a function of x = P_u / P_u,max,
    (K, N) for K vehicles (one UAV: K = 1), tight at `pu`: ln(a_b + J_b) and ln(1 + J_w)
    kept, the other two logs by tangents, with J the jamming summed over the vehicles
    (MODEL.md section 8; J = u x for one UAV). Returns the function (of x shaped (K, N) or
    like `pu`) and its terms (ub, uw, x0, a_b, zb0, ze0, slope, const): ub and x0 (K, N), uw
    and slope (K, N, M), the others per slot or per (slot, point). `cols`: as in
    pa_minorant (M is then their number)."""
    n, k = d.n, d.k
    scale = d.pu_max_k[:, None]
    ub = d.g0 / np.reshape(st["d_b"], (k, n)) * scale   # per unit of scaled power
    uw = d.g0 / at_points(np.reshape(st["d_w"], (k, n, -1)), cols) * scale[:, :, None]
    x0 = np.reshape(pu, (k, n)) / scale
    a_b = 1.0 + models.BOB_BOUND_FACTOR * d.c_ab * pa
    a_w = 1.0 + at_points(d.c_aw, cols)[None] * pa[:, None]
    act = at_points(act, cols).astype(float)  # 1.0 / 0.0, once, not cast in every call
    m = d.c_aw.shape[-1]
    jb0 = (ub * x0).sum(axis=0)
    jw0 = (uw * x0[:, :, None]).sum(axis=0)
    zb0 = a_b + jb0
    ze0 = 1.0 + jw0
    # affine part per (n, w): const + sum_k slope_k * x_k
    slope = -ub[:, :, None] / (1.0 + jb0)[None, :, None] - uw / (a_w + jw0)[None]
    const = (np.log(zb0)[:, None] + np.log(ze0) - np.log1p(jb0)[:, None]
             - np.log(a_w + jw0) - (slope * x0[:, :, None]).sum(axis=0))

    def over_k(a):
        return a[0] if k == 1 else a.sum(axis=0)  # one vehicle: the sum is its term

    def surr_all(x):
        # in place, the same operations as log(b)[:, None] + log((1 + J_w) / ze0) + const
        # + sum_k slope_k x_k, in that order
        x = np.reshape(x, (k, n))
        val = over_k(uw * x[:, :, None])
        val += 1.0
        val /= ze0
        np.log(val, out=val)
        val += np.log((a_b + (ub * x).sum(axis=0)) / zb0)[:, None]
        val += const
        val += over_k(slope * x[:, :, None])
        val *= act
        return scatter_points(val.sum(axis=0) / n, cols, m)

    return surr_all, (ub, uw, x0, a_b, zb0, ze0, slope, const)
