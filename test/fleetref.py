"""A second, independent formulation of the fleet's block surrogates (K jammer UAVs), in cvxpy.

Written from MODEL.md section 8 and docs/SOLVER.md ("A fleet"), not from the solver's code,
like test/blockref.py for one UAV (whose backends, risk objectives and CVaR brute force it
reuses): the jamming of all vehicles adds up at every receiver, J_X = sum_k P_u,k gamma0 /
D_k,X; each block's concave minorant of max(0, R_b - R_e) per (slot, point), with the active
choice of docs/SOLVER.md ("One iteration"), is derived again here:

- P_a: Bob's ln(1 + alpha P) kept, Eve's ln(1 + beta P) by its tangent (alpha, beta with the
  summed jamming);
- all P_u (K x N, scaled by each vehicle's peak): ln(a_b + J_b) and ln(1 + J_w) kept,
  -ln(1 + J_b) and -ln(a_w + J_w) by their tangents;
- all paths: Bob's R_b = chi(J_b) = ln(a_b + J) - ln(1 + J) by its tangent in J, with
  J <= sum_k v_k / D_lin,k (D_lin,k the tangent of D_b,k, 1/D_lin convex); Eve's -R_e as a
  function of (D_1..D_K) by its tangent in D, -kappa_k D_k(q) concave; the separation
  |q_k - q_j|^2 >= d_sep^2 - dz^2 by the tangent of |q_k - q_j|^2 at the current point.

Units as in blockref: nats, each point's surrogate / N, paths in units of 100 m.
"""
from __future__ import annotations

import math
import cvxpy as cp
import numpy as np

from blockref import CP, EULER_GAMMA, L_M, LN2, NP, Case, cvar_bits_brute, risk_objective

#: The solver keeps the vehicles this far above separation_m (SEP_MARGIN_M, a setting).
SEP_MARGIN_M = 1e-4


class FleetCase(Case):
    """A tiny fleet problem at one iterate: q (K, N, 2), pa (N,), pu (K, N); the ground
    channels (g0, c_ab, c_aw, Bob) are blockref.Case's."""

    # -- MODEL.md sections 3 and 8 --------------------------------------------------------
    @property
    def k(self) -> int:
        return len(self.q)

    @property
    def n(self) -> int:
        return self.q.shape[1]

    @property
    def h(self) -> np.ndarray:
        return np.array([u.altitude_m for u in self.sc.fleet], float)

    def vehicle(self, k: int):
        return self.sc.vehicle(k)

    def d_b(self, q) -> np.ndarray:
        """(K, N) squared 3-D distances to Bob."""
        return np.sum((q - self.bob) ** 2, axis=2) + self.h[:, None] ** 2

    def d_w(self, q) -> np.ndarray:
        """(K, N, M) squared 3-D distances to each point."""
        return (np.sum((q[:, :, None] - self.pts[None, None]) ** 2, axis=3)
                + self.h[:, None, None] ** 2)

    def j_b(self, q, pu) -> np.ndarray:
        return np.sum(pu * self.g0 / self.d_b(q), axis=0)

    def j_w(self, q, pu) -> np.ndarray:
        return np.sum(pu[:, :, None] * self.g0 / self.d_w(q), axis=0)

    def f(self, q, pa, pu) -> np.ndarray:
        sb = math.exp(-EULER_GAMMA) * pa * self.c_ab / (self.j_b(q, pu) + 1.0)
        se = pa[:, None] * self.c_aw[None] / (self.j_w(q, pu) + 1.0)
        return np.log1p(sb)[:, None] - np.log1p(se)

    def secrecy_bits(self, q, pa, pu) -> np.ndarray:
        return np.maximum(0.0, self.f(q, pa, pu)).mean(axis=0) / LN2

    def active(self) -> np.ndarray:
        act = self.f(self.q, self.pa, self.pu) > 0
        jb, jw = self.j_b(self.q, self.pu), self.j_w(self.q, self.pu)
        for n in np.flatnonzero(self.pa <= 0):
            act[n] = math.exp(-EULER_GAMMA) * self.c_ab / (jb[n] + 1) > self.c_aw / (jw[n] + 1)
        return act

    # -- the minorants, per point (nats / N) ---------------------------------------------------
    def pa_surrogate(self, p, lib=NP):
        act = self.active().astype(float)
        alpha = math.exp(-EULER_GAMMA) * self.c_ab / (self.j_b(self.q, self.pu) + 1)
        beta = self.c_aw[None] / (self.j_w(self.q, self.pu) + 1)
        slope = beta / (1 + beta * self.pa[:, None])
        eve0 = np.log1p(beta * self.pa[:, None]) - slope * self.pa[:, None]
        return (act.T @ lib.log(1 + lib.mul(alpha, p)) - (act * eve0).sum(0)
                - (act * slope).T @ p) / self.n

    def peaks(self) -> np.ndarray:
        return np.array([self.vehicle(k).uav_power_peak_w for k in range(self.k)])

    def pu_surrogate(self, x, lib=NP):
        """x (K, N) = P_u,k / P_u,max,k."""
        act = self.active().astype(float)
        pk = self.peaks()
        ub = self.g0 / self.d_b(self.q) * pk[:, None]                  # (K, N)
        uw = self.g0 / self.d_w(self.q) * pk[:, None, None]            # (K, N, M)
        x0 = self.pu / pk[:, None]
        jb0, jw0 = np.sum(ub * x0, 0), np.sum(uw * x0[:, :, None], 0)
        ab = 1 + math.exp(-EULER_GAMMA) * self.c_ab * self.pa
        aw = 1 + self.c_aw[None] * self.pa[:, None]
        m = len(self.pts)
        jb = sum(lib.mul(ub[k], x[k]) for k in range(self.k))
        jw = sum(lib.mul(uw[k], lib.col(x[k]) @ np.ones((1, m))) for k in range(self.k))
        bob = lib.log(ab + jb) - np.log1p(jb0) - lib.mul(1 / (1 + jb0), jb - jb0)
        eve = (lib.log(1 + jw) - np.log(aw + jw0) - lib.mul(1 / (aw + jw0), jw - jw0))
        return (act.T @ bob + lib.sum0(lib.mul(act, eve))) / self.n

    def q_surrogate(self, qs, lib=NP) -> list:
        """qs: K paths (N, 2) in units of 100 m (a list of cvxpy variables, or an array)."""
        act = self.active().astype(float)
        h2 = (self.h / L_M) ** 2
        q0s, bob_s, pts = self.q / L_M, self.bob / L_M, self.pts / L_M
        v = self.pu * self.g0 / L_M ** 2                                # (K, N)
        jb0, jw0 = self.j_b(self.q, self.pu), self.j_w(self.q, self.pu)
        ab = 1 + math.exp(-EULER_GAMMA) * self.c_ab * self.pa
        aw = 1 + self.c_aw[None] * self.pa[:, None]
        chi0 = np.log(ab + jb0) - np.log1p(jb0)
        dchi = 1 / (1 + jb0) - 1 / (ab + jb0)                           # -chi'(J0)
        psi0 = np.log1p(jw0) - np.log(aw + jw0)
        dpsi = 1 / (1 + jw0) - 1 / (aw + jw0)
        d0b, d0w = self.d_b(self.q) / L_M ** 2, self.d_w(self.q) / L_M ** 2
        j_lin = 0
        for k in range(self.k):
            jam = np.flatnonzero(v[k] > 0)  # the slots where vehicle k's D_b matters
            if not jam.size:
                continue
            grad = 2 * (q0s[k] - bob_s)[jam]
            dlin = (d0b[k][jam] - np.sum(grad * q0s[k][jam], axis=1)
                    + lib.sum1(lib.mul(grad, np.eye(self.n)[jam] @ qs[k])))
            inv = cp.inv_pos(dlin) if lib is CP else 1.0 / dlin
            j_lin = j_lin + np.eye(self.n)[:, jam] @ lib.mul(v[k][jam], inv)
        bob = chi0 - lib.mul(dchi, j_lin - jb0)
        out = []
        for w in range(len(self.pts)):
            eve = psi0[:, w]
            for k in range(self.k):
                kappa = dpsi[:, w] * v[k] / d0w[k, :, w] ** 2
                dw = lib.sq_rows(qs[k] - pts[w]) + h2[k]
                eve = eve - lib.mul(kappa, dw - d0w[k, :, w])
            out.append((act[:, w] @ bob + act[:, w] @ eve) / self.n)
        return out

    # -- the feasible sets (P_a's: blockref.Case's) ----------------------------------------
    def pu_limits(self, x) -> list:
        cons = [x >= 0, x <= 1]
        for k in range(self.k):
            v = self.vehicle(k)
            cons.append(cp.sum(x[k]) <= self.n * v.uav_power_avg_w / v.uav_power_peak_w)
        return cons

    def q_limits(self, qs) -> list:
        cons = []
        wa = np.array(self.sc.alice_m[:2]) / L_M
        for k in range(self.k):
            v = self.vehicle(k)
            step = v.max_speed_mps * v.slot_s / L_M
            q0 = np.array(v.uav_start_m[:2]) / L_M
            prev = cp.vstack([q0[None], qs[k][:-1]])
            hk = v.altitude_m / L_M
            cons += [cp.norm(qs[k] - prev, axis=1) <= step,
                     qs[k][-1] == np.array(v.uav_end_m[:2]) / L_M]
            for n in range(self.n):
                cons.append(cp.norm(cp.hstack([qs[k][n] - wa, hk]))
                            + cp.norm(cp.hstack([qs[k][n] - self.bob / L_M, hk]))
                            <= 2 * v.ellipse_a_m / L_M)
        # The separation's tangent at the current point, every slot but the (fixed) last.
        for k in range(self.k):
            for j in range(k):
                dz2 = ((self.h[k] - self.h[j]) / L_M) ** 2
                need = ((self.sc.separation_m + SEP_MARGIN_M) / L_M) ** 2 - dz2
                for n in range(self.n - 1):
                    d0 = (self.q[k, n] - self.q[j, n]) / L_M
                    cons.append(2 * d0 @ (qs[k][n] - qs[j][n]) - d0 @ d0 >= need)
        return cons


def solve_block(case: FleetCase, block: str, kind: str, alpha=1.0, impossible=None,
                proximal: float = 0.0):
    """max of the block's surrogate objective (`mean`, `min` or `cvar`, blockref's
    risk_objective) over its feasible set: (value, point in the solver's units: W, W, m)."""
    if block == "pa":
        x = cp.Variable(case.n)
        s, cons = case.pa_surrogate(x, CP), case.pa_limits(x)
        s_list = [s[i] for i in range(len(case.pts))]
    elif block == "pu":
        x = cp.Variable((case.k, case.n))
        s, cons = case.pu_surrogate(x, CP), case.pu_limits(x)
        s_list = [s[i] for i in range(len(case.pts))]
    else:
        x = [cp.Variable((case.n, 2)) for _ in range(case.k)]
        s_list, cons = case.q_surrogate(x, CP), case.q_limits(x)
    obj, extra = risk_objective(kind, s_list, case.pi, alpha, impossible)
    if block == "q" and proximal:
        obj = obj - proximal / 2 * sum(cp.sum_squares(x[k] - case.q[k] / L_M)
                                       for k in range(case.k))
    prob = cp.Problem(cp.Maximize(obj), cons + extra)
    for tol in (1e-10, 1e-9, 1e-8):
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
        if prob.status == cp.OPTIMAL:
            break
    assert prob.status == cp.OPTIMAL, prob.status
    if block == "q":
        return float(prob.value), np.stack([v.value for v in x]) * L_M
    point = np.array(x.value)
    return float(prob.value), point * case.peaks()[:, None] if block == "pu" else point


def block_value(case: FleetCase, block: str, kind: str, point, alpha=1.0, impossible=None,
                proximal: float = 0.0) -> float:
    """The same objective as solve_block, evaluated (numpy) at a point of the block."""
    point = np.asarray(point, float)
    if block == "pa":
        s = case.pa_surrogate(point)
    elif block == "pu":
        s = case.pu_surrogate(point / case.peaks()[:, None])
    else:
        s = np.array(case.q_surrogate(point / L_M))
    if kind == "mean":
        val = float(case.pi @ s)
    elif kind == "min":
        val = float(s.min())
    else:
        sb = s / LN2 if impossible is None else np.where(impossible, 0.0, s / LN2)
        val = cvar_bits_brute(sb, case.pi, alpha)
    if block == "q" and proximal:
        val -= proximal / 2 * float(np.sum((point / L_M - case.q / L_M) ** 2))
    return val
