"""A second, independent formulation of every block step's SCA surrogate, in cvxpy.

Written from MODEL.md sections 3-6 and docs/SOLVER.md ("One iteration"), not from the
solver's code: the channel, the active choice of max(0, .) per (slot, point) and each
block's concave minorant are derived here again, as functions of a backend (numpy to
evaluate a point, cvxpy to optimize), so the value the test compares is the same formula
in both. Units: nats, each point's surrogate divided by N (as S(w) is a mean over slots);
the Q step works in units of 100 m like the solver (a scaling, not a formula: it only
matters for the proximal term both carry).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

EULER_GAMMA = 0.5772156649015329
LN2 = math.log(2.0)
L_M = 100.0        # the Q step's length unit
RHO_Q = 1e-5       # the Q step's proximal weight (solver.ascent.Q_PROXIMAL, a setting)


class NP:
    """numpy backend: evaluate a surrogate at a point."""
    log = staticmethod(np.log)
    mul = staticmethod(np.multiply)
    col = staticmethod(lambda x: np.asarray(x)[:, None])
    sum0 = staticmethod(lambda x: np.sum(x, axis=0))
    sum1 = staticmethod(lambda x: np.sum(x, axis=1))
    sq_rows = staticmethod(lambda x: np.sum(np.square(x), axis=1))


class CP:
    """cvxpy backend: the same surrogate as an expression."""
    log = staticmethod(cp.log)
    mul = staticmethod(cp.multiply)
    col = staticmethod(lambda x: cp.reshape(x, (x.shape[0], 1), order="C"))
    sum0 = staticmethod(lambda x: cp.sum(x, axis=0))
    sum1 = staticmethod(lambda x: cp.sum(x, axis=1))
    sq_rows = staticmethod(lambda x: cp.sum(cp.square(x), axis=1))


@dataclass
class Case:
    """A tiny problem at one iterate: the scenario's numbers, the Eve points and weights."""

    sc: object
    pts: np.ndarray         # M x 2, metres
    pi: np.ndarray          # prior weights on pts (sum 1)
    q: np.ndarray           # N x 2
    pa: np.ndarray
    pu: np.ndarray

    # -- MODEL.md sections 1-3 ----------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.q)

    @property
    def g0(self) -> float:
        return 10.0 ** (self.sc.beta0_db / 10.0)

    def ground_gain(self, xy) -> np.ndarray:
        wa = np.array(self.sc.alice_m[:2])
        dist = np.linalg.norm(np.atleast_2d(xy) - wa, axis=1)
        return self.g0 * dist ** (-self.sc.path_loss_exponent)

    @property
    def c_ab(self) -> float:
        return float(self.ground_gain(self.sc.bob_m[:2])[0])

    @property
    def c_aw(self) -> np.ndarray:
        return self.ground_gain(self.pts)

    @property
    def bob(self) -> np.ndarray:
        return np.array(self.sc.bob_m[:2], float)

    def d_b(self, q) -> np.ndarray:
        return np.sum((q - self.bob) ** 2, axis=1) + self.sc.altitude_m ** 2

    def d_w(self, q) -> np.ndarray:
        return np.sum((q[:, None] - self.pts[None]) ** 2, axis=2) + self.sc.altitude_m ** 2

    def f(self, q, pa, pu) -> np.ndarray:
        """R_b - R_e per (slot, point), nats."""
        sb = math.exp(-EULER_GAMMA) * pa * self.c_ab / (pu * self.g0 / self.d_b(q) + 1.0)
        se = pa[:, None] * self.c_aw[None] / (pu[:, None] * self.g0 / self.d_w(q) + 1.0)
        return np.log1p(sb)[:, None] - np.log1p(se)

    def secrecy_bits(self, q, pa, pu) -> np.ndarray:
        """S(w), MODEL.md section 3."""
        return np.maximum(0.0, self.f(q, pa, pu)).mean(axis=0) / LN2

    def active(self) -> np.ndarray:
        """docs/SOLVER.md: R_b - R_e where it is positive; at P_a = 0 where dR_b/dP_a >
        dR_e/dP_a (Bob's SINR per watt above Eve's)."""
        act = self.f(self.q, self.pa, self.pu) > 0
        for n in np.flatnonzero(self.pa <= 0):
            jb = self.pu[n] * self.g0 / self.d_b(self.q)[n]
            a = math.exp(-EULER_GAMMA) * self.c_ab / (jb + 1)
            b = self.c_aw / (self.pu[n] * self.g0 / self.d_w(self.q)[n] + 1)
            act[n] = a > b
        return act

    # -- each block's minorant per point (nats / N), any backend ----------------------------
    def pa_surrogate(self, p, lib=NP, act=None):
        """Bob's ln(1 + alpha P) kept, Eve's ln(1 + beta P) by its tangent at pa."""
        act = self.active() if act is None else act
        alpha = math.exp(-EULER_GAMMA) * self.c_ab / (self.pu * self.g0 / self.d_b(self.q) + 1)
        beta = self.c_aw[None] / (self.pu[:, None] * self.g0 / self.d_w(self.q) + 1)
        slope = beta / (1 + beta * self.pa[:, None])
        eve0 = np.log1p(beta * self.pa[:, None]) - slope * self.pa[:, None]
        bob = lib.log(1 + lib.mul(alpha, p))
        return (act.T.astype(float) @ bob - (act * eve0).sum(0)
                - (act * slope).T @ p) / self.n

    def pu_surrogate(self, x, lib=NP, act=None):
        """x = P_u / P_u,max. ln(a_b + u_b P) and ln(1 + u_w P) kept, ln(1 + u_b P) and
        ln(a_w + u_w P) by their tangents at pu."""
        act = (self.active() if act is None else act).astype(float)
        pmax = self.sc.uav_power_peak_w
        ub = self.g0 / self.d_b(self.q) * pmax
        uw = self.g0 / self.d_w(self.q) * pmax
        x0 = self.pu / pmax
        ab = 1 + math.exp(-EULER_GAMMA) * self.c_ab * self.pa
        aw = 1 + self.c_aw[None] * self.pa[:, None]
        # the tangents are affine in x: slope times x plus a constant
        tb_s = ub / (1 + ub * x0)
        tw_s = uw / (aw + uw * x0[:, None])
        bob = lib.log(ab + lib.mul(ub, x)) - (np.log1p(ub * x0) - tb_s * x0) - lib.mul(tb_s, x)
        xm = lib.col(x) @ np.ones((1, len(self.pts)))
        eve = (lib.log(1 + lib.mul(uw, xm)) - (np.log(aw + uw * x0[:, None]) - tw_s * x0[:, None])
               - lib.mul(tw_s, xm))
        return (act.T @ bob + lib.sum0(lib.mul(act, eve))) / self.n

    def q_surrogate(self, qs, lib=NP, act=None) -> list:
        """qs: path in units of 100 m. Bob: g(D) = ln((1+A)D + v) - ln(D + v) at D_lin (the
        tangent of D_b, below it), its -ln(D + v) by the tangent; Eve: h(D) = ln(D + v) -
        ln((1+A)D + v) by its tangent in D, -kappa D_w(q). A list, one entry per point."""
        act = (self.active() if act is None else act).astype(float)
        h2 = (self.sc.altitude_m / L_M) ** 2
        qs0, bob_s, pts_s = self.q / L_M, self.bob / L_M, self.pts / L_M
        a_b = math.exp(-EULER_GAMMA) * self.c_ab * self.pa
        v = self.pu * self.g0 / L_M ** 2
        d0 = self.d_b(self.q) / L_M ** 2
        grad = 2 * (qs0 - bob_s)
        dlin = d0 - np.sum(grad * qs0, axis=1) + lib.sum1(lib.mul(grad, qs))
        jam = v > 0
        vj = np.where(jam, v, 1.0)
        bob = lib.mul(jam, lib.log(lib.mul(1 + a_b, dlin) + vj) - np.log(d0 + vj)
                      - lib.mul(1 / (d0 + vj), dlin - d0)) + np.where(jam, 0.0, np.log1p(a_b))
        a_w = self.c_aw[None] * self.pa[:, None]
        dw0 = self.d_w(self.q) / L_M ** 2
        vw = v[:, None]
        h0 = np.log(dw0 + vw) - np.log((1 + a_w) * dw0 + vw)
        kappa = a_w * vw / ((dw0 + vw) * ((1 + a_w) * dw0 + vw))
        out = []
        for w in range(len(self.pts)):
            dw = lib.sq_rows(qs - pts_s[w]) + h2
            eve = h0[:, w] - lib.mul(kappa[:, w], dw - dw0[:, w])
            out.append((act[:, w] @ bob + act[:, w] @ eve) / self.n)
        return out

    # -- the feasible sets (MODEL.md section 1) ------------------------------------------
    def pa_limits(self, p) -> list:
        sc = self.sc
        return [p >= 0, p <= sc.source_power_peak_w, cp.sum(p) <= self.n * sc.source_power_avg_w]

    def pu_limits(self, x) -> list:
        """x = P_u / P_u,max."""
        sc = self.sc
        return [x >= 0, x <= 1, cp.sum(x) <= self.n * sc.uav_power_avg_w / sc.uav_power_peak_w]

    def q_limits(self, qs) -> list:
        sc = self.sc
        step = sc.max_speed_mps * sc.slot_s / L_M
        q0 = np.array(sc.uav_start_m[:2]) / L_M
        prev = cp.vstack([q0[None], qs[:-1]])
        h = sc.altitude_m / L_M
        wa, wb = np.array(sc.alice_m[:2]) / L_M, self.bob / L_M
        cons = [cp.norm(qs - prev, axis=1) <= step, qs[-1] == np.array(sc.uav_end_m[:2]) / L_M]
        for n in range(self.n):
            cons.append(cp.norm(cp.hstack([qs[n] - wa, h])) + cp.norm(cp.hstack([qs[n] - wb, h]))
                        <= 2 * sc.ellipse_a_m / L_M)
        return cons


def risk_objective(kind: str, s_list, pi: np.ndarray, alpha: float = 1.0,
                   impossible: np.ndarray | None = None):
    """The block's objective over the per-point surrogates: `mean` (weighted by pi),
    `min`, or `cvar` (Rockafellar-Uryasev in bits; unprotectable points held at 0).
    Returns (expression, extra constraints)."""
    s = cp.hstack(s_list) if isinstance(s_list, list) else s_list
    if kind == "mean":
        return pi @ s, []
    if kind == "min":
        return cp.min(s), []
    t, u = cp.Variable(), cp.Variable(len(pi), nonneg=True)
    sb = s / LN2
    if impossible is not None and impossible.any():
        keep = np.flatnonzero(~impossible)
        cons = [u[keep] >= t - sb[keep], u[np.flatnonzero(impossible)] >= t]
    else:
        cons = [u >= t - sb]
    return t - (pi @ u) / alpha, cons


def solve_block(case: Case, block: str, kind: str, pi=None, alpha=1.0, impossible=None,
                proximal: float = 0.0):
    """max of the block's surrogate objective over its feasible set: (value, point).

    `proximal` adds -(proximal/2) |qs - qs0|^2 to the Q objective (the solver's Q step
    carries one)."""
    pi = case.pi if pi is None else pi
    if block == "pa":
        x = cp.Variable(case.n)
        s, cons = case.pa_surrogate(x, CP), case.pa_limits(x)
        s_list = [s[i] for i in range(len(case.pts))]
    elif block == "pu":
        x = cp.Variable(case.n)
        s, cons = case.pu_surrogate(x, CP), case.pu_limits(x)
        s_list = [s[i] for i in range(len(case.pts))]
    else:
        x = cp.Variable((case.n, 2))
        s_list, cons = case.q_surrogate(x, CP), case.q_limits(x)
    obj, extra = risk_objective(kind, s_list, pi, alpha, impossible)
    if block == "q" and proximal:
        obj = obj - proximal / 2 * cp.sum_squares(x - case.q / L_M)
    prob = cp.Problem(cp.Maximize(obj), cons + extra)
    for tol in (1e-10, 1e-9, 1e-8):  # tight first; some weightings need a looser stop
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
        if prob.status == cp.OPTIMAL:
            break
    assert prob.status == cp.OPTIMAL, prob.status
    return float(prob.value), np.array(x.value)


def block_value(case: Case, block: str, kind: str, point, pi=None, alpha=1.0,
                impossible=None, proximal: float = 0.0) -> float:
    """The same objective as solve_block, evaluated (numpy) at a point of the block."""
    pi = case.pi if pi is None else pi
    if block == "pa":
        s = case.pa_surrogate(np.asarray(point, float))
    elif block == "pu":
        s = case.pu_surrogate(np.asarray(point, float) / case.sc.uav_power_peak_w)
    else:
        s = np.array(case.q_surrogate(np.asarray(point, float) / L_M))
    if kind == "mean":
        val = float(pi @ s)
    elif kind == "min":
        val = float(s.min())
    else:
        val = cvar_bits_brute(np.where(impossible, 0.0, s / LN2) if impossible is not None
                              else s / LN2, pi, alpha)
    if block == "q" and proximal:
        val -= proximal / 2 * float(np.sum((np.asarray(point) / L_M - case.q / L_M) ** 2))
    return val


def cvar_bits_brute(s: np.ndarray, pi: np.ndarray, alpha: float) -> float:
    """CVaR_alpha by its definition max_t t - E[(t - S)^+] / alpha, over t in the values."""
    return max(t - float(pi @ np.maximum(0.0, t - s)) / alpha for t in s)


def paper_rate_bits_quad(h_b: float, p: float, y_e: float) -> float:
    """MODEL.md section 5 by numerical integration over Eve's Exp(y_e) gain."""
    from scipy.integrate import quad

    if p <= 0:
        return 0.0
    val, _ = quad(lambda h: (math.log1p(h_b * p) - math.log1p(h * p)) * math.exp(-h / y_e) / y_e,
                  0.0, h_b, limit=200, epsabs=1e-13, epsrel=1e-11)
    return val / LN2


def paper_pa_best_slsqp(rate, p0: np.ndarray, sc, n: int) -> float:
    """max of rate(P_a) over the power limits by scipy's SLSQP from p0 (clipped up to 1 mW):
    an independent optimizer for the `paper` P_a step to be compared with."""
    from scipy.optimize import minimize

    budget = n * sc.source_power_avg_w
    res = minimize(lambda p: -rate(p), p0.clip(1e-3), method="SLSQP",
                   bounds=[(0, sc.source_power_peak_w)] * n,
                   constraints=[{"type": "ineq", "fun": lambda p: budget - p.sum()}],
                   options={"ftol": 1e-13, "maxiter": 300})
    return float(-res.fun)
