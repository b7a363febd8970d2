"""The fleet's path step (issue 18 items 2 and 7) against an independent cvxpy formulation of
its SCA program, written from docs/SOLVER.md ("A fleet") and MODEL.md section 8, not from
solver/fleet.py: the conic layout the solver builds (cone scaling, which separation rows it
keeps) may change for speed, the optimum of the program may not.

Per (slot n, point w) where max(0, R_b - R_e) takes its argument, at the current point with
J0 = sum_k v_k / D0_k (v_k = P_u,k gamma0):
- Bob: chi(J) = ln(a_b + J) - ln(1 + J) is convex and decreasing, so
  chi(J0) + chi'(J0) (sum_k v_k / D_lin,k(q) - J0), D_lin,k the tangent of D_k,b in q;
- Eve: psi(J) = ln(1 + J) - ln(a_w + J) as a function of (D_1..D_K) is jointly convex, so
  psi(J0) - sum_k kappa_k (D_k,w(q) - D0_k,w), kappa_k = psi'(J0) v_k / D0_k,w^2;
- the separation by the tangent of |q_k - q_j|^2 at d0 = q_k - q_j, kept above the margin;
- each vehicle's speed limit, end point and ellipse, and the proximal term of the step.
Tolerances as in test_block_steps.py (the solver stops at Clarabel gaps of 1e-8, cvxpy here
at 1e-10).
"""
import math

import cvxpy as cp
import numpy as np
import pytest

import blockref as br
from uavjam_ros import baselines
from uavjam_ros.planfile import check_fleet_constraints
from uavjam_ros.scenario import Scenario
from uavjam_ros.solver.fleet import SEP_MARGIN_M, FleetData, q_step_fleet
from uavjam_ros.solver.problem import Phase

TOL_ABS, TOL_REL = 1e-9, 1e-7
#: N = 6 slots of 40 s on the Table I geometry, two vehicles 60 m apart at different heights.
SC = Scenario().replace(flight_time_s=240.0, slot_s=40.0, opt_sample_points=8, separation_m=45.0,
                        uavs=[{"uav_start_m": [-100.0, 100.0], "uav_end_m": [500.0, 100.0]},
                              {"uav_start_m": [-100.0, 160.0], "uav_end_m": [500.0, 160.0],
                               "altitude_m": 80.0}])
#: N = 16 slots of 10 s (30 m a slot), vehicles 200 m apart at the ends and 40 m in the
#: middle: the separation rows of the first and last two slots hold wherever the vehicles can
#: reach, and the path step leaves them out (rows of the middle bind).
SC_FAR = Scenario().replace(flight_time_s=160.0, slot_s=10.0, opt_sample_points=8,
                            separation_m=44.0,
                            uavs=[{"uav_start_m": [0.0, 100.0], "uav_end_m": [300.0, 100.0]},
                                  {"uav_start_m": [0.0, 300.0], "uav_end_m": [300.0, 300.0],
                                   "altitude_m": 80.0}])
EVE = (300.0, 70.0)
#: id: (scenario, lateral bends of the two vehicles towards each other (m), objective, Eve)
CASES = {"table1-expected": (SC, (10.0, 8.0), "expected", None),
         "table1-known": (SC, (10.0, 8.0), "known", EVE),
         "far-apart-expected": (SC_FAR, (80.0, 80.0), "expected", None)}


def iterate(sc, bends):
    """A feasible, generic iterate: bent paths closing in on each other, uneven powers."""
    n = sc.n_slots
    bend = np.sin(np.pi * np.arange(1, n) / n)
    q = np.stack([baselines.straight_path(sc.vehicle(k)) for k in range(sc.k)])
    q[0, :-1, 1] += bends[0] * bend
    q[1, :-1, 1] -= bends[1] * bend
    pa = 1.0 + 0.4 * np.sin(1.7 * np.arange(n))
    pa *= sc.source_power_avg_w / pa.mean()
    pu = 1e-3 * np.array([1.0 + np.cos(1.3 * np.arange(n)), 1.0 + np.sin(0.9 * np.arange(n))])
    pu[0, n // 2 + 1] = pu[1, 2] = 0.0  # one silent slot each
    rep = check_fleet_constraints(sc, q, pa, pu)
    assert rep.ok, rep.violations
    return q, pa, pu


class FleetCase:
    """The program of one path step at an iterate, from the scenario's numbers."""

    def __init__(self, sc, points, pi, q, pa, pu) -> None:
        self.sc, self.pts, self.pi, self.q, self.pa, self.pu = sc, points, pi, q, pa, pu
        self.k, self.n = q.shape[0], q.shape[1]
        self.cases = [br.Case(sc.vehicle(k), points, pi, q[k], pa, pu[k]) for k in range(self.k)]
        c = self.cases[0]
        self.g0, self.bob, self.c_ab, self.c_aw = c.g0, c.bob, c.c_ab, c.c_aw
        self.h_s = np.array([u.altitude_m for u in sc.fleet]) / br.L_M
        L2 = br.L_M ** 2
        self.v = pu * self.g0 / L2                                          # (K, N)
        self.d0_b = np.stack([c.d_b(c.q) for c in self.cases]) / L2          # (K, N)
        self.d0_w = np.stack([c.d_w(c.q) for c in self.cases]) / L2          # (K, N, M)
        self.j_b = (self.v / self.d0_b).sum(axis=0)
        self.j_w = (self.v[:, :, None] / self.d0_w).sum(axis=0)
        self.a_b = 1.0 + math.exp(-br.EULER_GAMMA) * self.c_ab * pa
        self.a_w = 1.0 + self.c_aw[None] * pa[:, None]

    def active(self) -> np.ndarray:
        """(slot, point) where R_b - R_e > 0 with the jamming summed (Alice never silent)."""
        assert np.all(self.pa > 0)
        r_b = np.log(self.a_b + self.j_b) - np.log1p(self.j_b)
        r_e = np.log(self.a_w + self.j_w) - np.log1p(self.j_w)
        return r_b[:, None] - r_e > 0

    def value(self, qs, lib=br.NP, act=None) -> list:
        """Per point w: sum_n over its active slots of Bob's and Eve's minorants, / N."""
        act = (self.active() if act is None else act).astype(float)
        chi0 = np.log(self.a_b + self.j_b) - np.log1p(self.j_b)
        dchi = 1.0 / (self.a_b + self.j_b) - 1.0 / (1.0 + self.j_b)          # < 0
        bob = chi0 - dchi * self.j_b
        for k in range(self.k):
            g = 2.0 * (self.q[k] / br.L_M - self.bob / br.L_M)
            d_lin = self.d0_b[k] + lib.sum1(lib.mul(g, qs[k] - self.q[k] / br.L_M))
            jam = self.v[k] > 0
            inv = cp.inv_pos(d_lin) if lib is br.CP else 1.0 / d_lin
            bob = bob + lib.mul(np.where(jam, dchi * self.v[k], 0.0), inv)
        psi0 = np.log1p(self.j_w) - np.log(self.a_w + self.j_w)
        dpsi = 1.0 / (1.0 + self.j_w) - 1.0 / (self.a_w + self.j_w)           # > 0
        out = []
        for w in range(len(self.pts)):
            eve = psi0[:, w]
            for k in range(self.k):
                kappa = dpsi[:, w] * self.v[k] / self.d0_w[k][:, w] ** 2
                dw = lib.sq_rows(qs[k] - self.pts[w] / br.L_M) + self.h_s[k] ** 2
                eve = eve - lib.mul(kappa, dw - self.d0_w[k][:, w])
            out.append((act[:, w] @ bob + act[:, w] @ eve) / self.n)
        return out

    def separation(self, qs) -> list:
        """2 d0 . (q_i - q_j) - |d0|^2 >= (d_sep + margin)^2 - dz^2 in every slot but the
        end (fixed, and separated by the scenario), for an iterate kept above the margin."""
        cons = []
        for i in range(self.k):
            for j in range(i):
                dz2 = (self.h_s[i] - self.h_s[j]) ** 2
                need = (self.sc.separation_m + SEP_MARGIN_M) ** 2 / br.L_M ** 2 - dz2
                d0 = (self.q[i] - self.q[j])[:-1] / br.L_M
                assert np.all((d0 ** 2).sum(axis=1) >= need)
                for n in range(self.n - 1):
                    cons.append(2 * d0[n] @ (qs[i][n] - qs[j][n]) - d0[n] @ d0[n] >= need)
        return cons

    def objective(self, qs, lib=br.NP):
        """The weighted mean of the per-point values, with the step's proximal term."""
        s = self.value(qs, lib)
        prox = br.RHO_Q / self.n / 2
        if lib is br.CP:
            return self.pi @ cp.hstack(s) - prox * sum(
                cp.sum_squares(qs[k] - self.q[k] / br.L_M) for k in range(self.k))
        return float(self.pi @ np.array(s)) - prox * float(
            sum(np.sum((qs[k] - self.q[k] / br.L_M) ** 2) for k in range(self.k)))

    def solve(self, separated: bool = True) -> float:
        qs = [cp.Variable((self.n, 2)) for _ in range(self.k)]
        cons = [c for k in range(self.k) for c in self.cases[k].q_limits(qs[k])]
        if separated:
            cons += self.separation(qs)
        prob = cp.Problem(cp.Maximize(self.objective(qs, br.CP)), cons)
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
        assert prob.status == cp.OPTIMAL, prob.status
        return float(prob.value)


def close(a, b):
    return abs(a - b) <= TOL_ABS + TOL_REL * max(abs(a), abs(b))


@pytest.mark.parametrize("case", CASES)
def test_path_step_reaches_the_cvxpy_optimum_of_its_program(case):
    """The step's paths are feasible and score, by the reference, cvxpy's optimum of the
    same program; the separation binds on these cases (without it the optimum is higher), so a
    separation row dropped that can bind, or a cone mis-scaled, fails here."""
    sc, bends, objective, eve = CASES[case]
    d = FleetData(sc, objective, eve)
    q, pa, pu = iterate(sc, bends)
    c = FleetCase(sc, d.points.copy(), d.prior_weights.copy(), q, pa, pu)
    assert np.array_equal(c.active(), d.active(d.state(q, pa, pu), pa, pu, Phase.TRUE))
    new = q_step_fleet(d, q, pa, pu, br.RHO_Q, Phase.TRUE)
    assert check_fleet_constraints(sc, new, pa, pu).ok
    got = c.objective(new / br.L_M)
    opt = c.solve()
    assert close(got, opt), (got, opt, got - opt)
    assert got > c.objective(q / br.L_M) + 1e-6  # a real step
    assert c.solve(separated=False) > opt + 1e-6  # and the separation matters
