"""A fleet of K jammer UAVs (MODEL.md section 8): the problem data with the jamming summed at
every receiver, the jamming-power block (all K x N powers) and the path block (all K paths in
one conic program, the separation as its tangent lower bound), and the fleet's starts.

The P_a step is power.pa_step itself: it sees the fleet only through `bob_alpha`/`eve_beta`,
which FleetData computes from the summed jamming. `cvar` and `worst` (solver/cvar.py,
solver/worst.py) take the path step's per-point minorant (`q_terms`, `q_surrogate_all`),
its Bob cones (`bob_cones`) and its program (`solve_paths`) from here. One UAV never comes
here (K = 1 is the single-UAV code, unchanged).

Minorants (docs/SOLVER.md, "A fleet"), at the current point with J0 = sum_k v_k / D0_k:
- Eve: F(D_1..D_K) = -R_e = psi(J), psi(J) = ln(1 + J) - ln(a_w + J), is jointly convex in
  the D_k (its Hessian psi'' g g' + diag(2 psi' v_k / D_k^3) is PSD iff |psi''| J <= 2 psi',
  the single-UAV condition, which holds for every J), so its tangent in D is a global lower
  bound: F0 - sum_k kappa_k (D_k - D0_k), and -kappa_k D_k(q) is concave: one quadratic per
  (slot, vehicle), whatever the number of points.
- Bob: R_b = chi(J), chi(J) = ln(a_b + J) - ln(1 + J), convex and decreasing in J, so
  chi(J) >= chi(J0) + chi'(J0)(J - J0); J <= sum_k v_k / D_lin,k(q) (D_k >= its tangent
  D_lin,k > 0), and 1/D_lin is convex: a rotated second-order cone per (slot, vehicle).
- Powers: ln(a_b + J_b) and ln(1 + J_w) kept (concave in the powers), -ln(1 + J_b) and
  -ln(a_w + J_w) by their tangents; maximized over all K x N powers by exact coordinate
  maximization over the vehicles (each one the single-UAV separable problem), which climbs
  this one concave minorant.
- Separation: |q_k - q_j|^2 >= |d0|^2 + 2 d0 . ((q_k - q_j) - d0) >= d_sep^2 - dz^2.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .. import baselines, models
from ..conic import ConicProblem, solve_with_retries
from ..geometry import ellipse_slack_m, uav_sq_dist_m2
from ..objectives import Objective
from ..planfile import POS_TOL_M, check_fleet_constraints
from ..scenario import reach_discs
from .power import _PairSums, budget_split, paper_jam_step, roots_of
from .problem import ELLIPSE_WATCH_M, LENGTH_SCALE_M, Phase, ProblemData
from .trajectory import QLayout, mobility_ok, q_constraints, q_step_paper, solve_plain

#: Sweeps over the vehicles in one jamming-power step: each vehicle's exact maximization
#: raises the same minorant; one sweep keeps a K = 2 iteration within 2.5x a K = 1 one.
PU_SWEEPS = 1
#: Sweeps when the jamming step is `cvar`'s column oracle (solver/cvar.py): a column is only
#: as good as the oracle's maximization, and one sweep leaves half of a small case's RU gain
#: (test_fleet_blocks.py); ten reach within 2 % of it. A sweep stops the loop once it moves
#: nothing.
RU_PU_SWEEPS = 10
#: Kept above separation_m by the path step, for the solver's round-off (metres).
SEP_MARGIN_M = 1e-4
#: A separation row is left out of the path step only if it holds with this much to spare
#: (metres) everywhere the two vehicles can reach in its slot (_separation_rows).
REACH_SPARE_M = 1.0


class FleetData(ProblemData):
    """ProblemData of a fleet: iterates are q (K, N, 2), P_a (N,), P_u (K, N)."""

    slot_axis = 1

    def __init__(self, sc, objective: str, eve_xy_m) -> None:
        super().__init__(sc, objective, eve_xy_m)
        self.k = sc.k
        fleet = sc.fleet
        self.heights_m = np.array([u.altitude_m for u in fleet], float)
        self.vehicles = [SimpleNamespace(n=self.n, sc=sc.vehicle(i), q0=sc.vehicle(i).q0_m,
                                         qf=sc.vehicle(i).qf_m, alice=self.alice, bob=self.bob,
                                         h_m=float(u.altitude_m)) for i, u in enumerate(fleet)]
        self.q0 = np.stack([v.q0 for v in self.vehicles])
        self.qf = np.stack([v.qf for v in self.vehicles])
        self.pu_max_k = np.array([v.sc.uav_power_peak_w for v in self.vehicles])
        self.pu_avg_k = np.array([v.sc.uav_power_avg_w for v in self.vehicles])

    def lowest_altitude_m(self, sc) -> float:
        return float(min(u.altitude_m for u in sc.fleet))

    def bob_sq_dist_m2(self, q) -> np.ndarray:
        return np.stack([uav_sq_dist_m2(q[i], self.bob, h) for i, h in enumerate(self.heights_m)])

    def paper_bob_gain(self, q, pu) -> np.ndarray:
        return models.paper_bob_gain(models.fleet_jamming(pu, self.bob_sq_dist_m2(q), self.g0),
                                     1.0, self.c_ab, 1.0)

    def distances(self, q):
        memo = self._dist_memo
        if memo is not None and memo[0].shape == q.shape and np.array_equal(memo[0], q):
            return memo[1], memo[2]
        d_b = self.bob_sq_dist_m2(q)
        d_w = np.stack([uav_sq_dist_m2(q[i][:, None, :], self.points[None], h)
                        for i, h in enumerate(self.heights_m)])
        d_b.flags.writeable = d_w.flags.writeable = False
        self._dist_memo = (np.array(q, copy=True), d_b, d_w)
        return d_b, d_w

    def rates(self, q, pa, pu):
        d_b, d_w = self.distances(q)
        j_b = models.fleet_jamming(pu, d_b, self.g0)
        j_w = models.fleet_jamming(pu[:, :, None], d_w, self.g0)
        rb = models.rate_nats(models.bob_sinr(pa, j_b, 1.0, self.c_ab, 1.0))
        re = models.rate_nats(models.eve_sinr(pa[:, None], j_w, 1.0, self.c_aw[None], 1.0))
        return {"d_b": d_b, "d_w": d_w, "j_b": j_b, "j_w": j_w, "rb": rb, "re": re,
                "f": rb[:, None] - re}

    def bob_alpha(self, pu, d_b):
        return models.bob_gain_per_w(models.fleet_jamming(pu, d_b, self.g0), 1.0, self.c_ab,
                                     1.0)

    def eve_beta(self, pu, d_w):
        jam = models.fleet_jamming(pu[:, :, None], d_w, self.g0)
        return models.eve_gain_per_w(jam, 1.0, self.c_aw[None], 1.0)

    def feasible(self, q, pa, pu) -> bool:
        return check_fleet_constraints(self.sc, q, pa, pu).ok

    def paths_ok(self, q) -> bool:
        """Every vehicle's mobility (the path step's acceptance test)."""
        return all(mobility_ok(v, q[i]) for i, v in enumerate(self.vehicles))


# ---- the jamming powers: all K x N in one block ---------------------------------------------
def pu_step_fleet(d: FleetData, q, pa, pu, phase: Phase, sweeps: int = PU_SWEEPS
                  ) -> np.ndarray:
    """All vehicles' jamming: the maximizer of one concave minorant (tight at `pu`) under
    each vehicle's peak and average limits, by exact maximization vehicle after vehicle.
    `paper`: the true objective, each vehicle's the single-UAV step (power.paper_jam_step)
    with the others' jamming at Bob fixed; jamming only lowers it (MODEL.md section 5), so
    every vehicle's maximizer is 0 whatever the others do, and one sweep is exact."""
    if d.objective == Objective.PAPER:
        d_b = d.bob_sq_dist_m2(q)
        x = np.array(pu, float, copy=True)
        for i in range(d.k):
            others = [j for j in range(d.k) if j != i]
            jam = models.fleet_jamming(x[others], d_b[others], d.g0)
            x[i] = paper_jam_step(d, d_b[i], jam, pa, np.full(d.n, d.pu_max_k[i]),
                                  d.n * d.pu_avg_k[i])
        return x
    st = d.state(q, pa, pu)
    wmat = d.weights[None] * d.active(st, pa, pu, phase)
    k_n = wmat.sum(axis=1)
    u_b = d.g0 / st["d_b"]                                   # (K, N)
    u_w = d.g0 / st["d_w"]                                   # (K, N, M)
    a_b = 1.0 + models.BOB_BOUND_FACTOR * d.c_ab * pa        # (N,)
    a_w = 1.0 + d.c_aw[None] * pa[:, None]                   # (N, M)
    # Tangent slopes of -ln(1 + J_b) and -ln(a_w + J_w) at the current point, per vehicle.
    s = (k_n * u_b / (1.0 + st["j_b"])
         + np.einsum("nm,knm->kn", wmat, u_w / (a_w + st["j_w"])[None]))
    x = np.array(pu, float, copy=True)
    for _ in range(sweeps):
        before = x.copy()
        for i in range(d.k):
            others = [j for j in range(d.k) if j != i]
            cb = a_b + (u_b[others] * x[others]).sum(axis=0)
            cw = 1.0 + np.einsum("knm,kn->nm", u_w[others], x[others])
            x[i] = _one_vehicle(d, i, k_n, u_b[i] / cb, wmat, u_w[i] / cw, s[i])
        if np.max(np.abs(x - before)) <= 1e-12 * d.pu_max_k.max():
            break
    return x


def _one_vehicle(d: FleetData, i: int, k_n, ub, wmat, uw, s) -> np.ndarray:
    """max sum_n k_n ln(1 + ub x) + sum_w W ln(1 + uw x) - s x, 0 <= x <= peak, mean <= avg."""
    hi = np.full(d.n, d.pu_max_k[i])
    pairs = _PairSums(d.n, wmat, uw)

    def grad(x, idx):
        return k_n[idx] * ub[idx] / (1.0 + ub[idx] * x) + pairs(x, idx)[0] - s[idx]

    def hess(x, idx):
        return -k_n[idx] * (ub[idx] / (1.0 + ub[idx] * x)) ** 2 - pairs(x, idx)[1]

    x_of, g0 = roots_of(grad, hess, hi)
    return budget_split(x_of, d.n * d.pu_avg_k[i], max(float(g0.max()), 1e-12))


# ---- the paths: all K in one conic program ---------------------------------------------------
class FleetLayout:
    """Variables: vehicle k's scaled q at [2Nk, 2N(k+1)), then each vehicle's ellipse radii
    (QLayout's, shifted), then Bob's bounds on 1/D_lin for the jamming slots (bob_cones)."""

    def __init__(self, n: int, ells: list[np.ndarray], n_extra: int) -> None:
        self.q = [2 * n * i for i in range(len(ells))]
        self.lays, off = [], 2 * n * len(ells)
        for e in ells:
            lay = QLayout(n, 0, e)
            shift = off - 2 * n
            lay.ra, lay.rb = lay.ra + shift, lay.rb + shift
            self.lays.append(lay)
            off += 2 * len(lay.ell)
        self.extra = off
        self.size = off + n_extra


def q_terms(d: FleetData, q, pa, pu, st) -> dict:
    """The path step's minorant at the current point (module docstring), in units of
    LENGTH_SCALE_M: v = P_u gamma0 (K, N); Bob's R_b, J_b, -chi'(J_b) >= 0 per slot and his
    D_lin = c0 + gb . q per (vehicle, slot); Eve's R_e, D0 and psi'(J_w) >= 0 per (slot,
    point), whose tangent in D has kappa_k = psi' v_k / D0_k^2 (`eve_kappa`)."""
    L = LENGTH_SCALE_M
    qs = q / L
    j_b, j_w = st["j_b"], st["j_w"]
    a_b = 1.0 + models.BOB_BOUND_FACTOR * d.c_ab * pa
    a_w = 1.0 + d.c_aw[None] * pa[:, None]
    d0_b = st["d_b"] / L ** 2
    gb = 2.0 * (qs - d.bob / L)                              # grad of D_lin, (K, N, 2)
    return {"qs": qs, "v": pu * d.g0 / L ** 2, "d0_b": d0_b, "d0_w": st["d_w"] / L ** 2,
            "gb": gb, "c0": d0_b - np.einsum("kni,kni->kn", gb, qs),
            "dchi": 1.0 / (1.0 + j_b) - 1.0 / (a_b + j_b),   # -chi'(J0)
            "dpsi": 1.0 / (1.0 + j_w) - 1.0 / (a_w + j_w),   # psi'(J0)
            "rb": st["rb"], "re": st["re"], "j_b": j_b}


def eve_kappa(t: dict, wmat=None) -> np.ndarray:
    """kappa per (vehicle, slot, point), weighted by `wmat` (slot, point) if given."""
    dpsi = t["dpsi"] if wmat is None else wmat * t["dpsi"]
    return dpsi[None] * t["v"][:, :, None] / t["d0_w"] ** 2


def q_surrogate_all(d: FleetData, q_new, t: dict, act) -> np.ndarray:
    """The path step's per-point minorant at q_new (nats, / N): Bob's
    R_b - chi'(J0) (sum_k v_k / D_lin,k(q) - J0) and Eve's -R_e - sum_k kappa_k (D_k(q) - D0_k)
    over the active slots (a D_lin <= 0 counts as 1e-12: far below any rate)."""
    L = LENGTH_SCALE_M
    qs = q_new / L
    d_lin = t["c0"] + np.einsum("kni,kni->kn", t["gb"], qs)
    j_lin = (t["v"] / np.maximum(d_lin, 1e-12)).sum(axis=0)
    bob = t["rb"] - t["dchi"] * (j_lin - t["j_b"])
    d_w = (((qs[:, :, None, :] - (d.points / L)[None, None]) ** 2).sum(axis=3)
           + (d.heights_m / L)[:, None, None] ** 2)
    eve = -t["re"] - (eve_kappa(t) * (d_w - t["d0_w"])).sum(axis=0)
    return ((bob[:, None] + eve) * act).sum(axis=0) / d.n


def bob_cones(prob: ConicProblem, lay: "FleetLayout", t: dict, pick: list[np.ndarray]
              ) -> list[np.ndarray]:
    """t_(k,n) >= 1 / D_lin,k(q) for the slots `pick[k]` of each vehicle, on the variables
    from lay.extra; returns their columns. Each cone is in the units of its own D0: the column
    holds t' = D0 t, in the second-order cone (t' + D_lin/D0, t' - D_lin/D0, 2), i.e.
    t' D_lin / D0 >= 1 (t' and D_lin/D0 are 1 at the current point), so a coefficient c of t
    is c / D0 on the column (t["d0_b"]). The same program as (t + D_lin, t - D_lin, 2) in half
    of Clarabel's iterations (docs/SOLVER.md, "A fleet", Speed)."""
    off, out = lay.extra, []
    for i, sl in enumerate(pick):
        m = len(sl)
        j = np.arange(m)
        tc = off + j
        out.append(tc)
        off += m
        if not m:
            continue
        qc = lay.q[i] + 2 * sl
        s0 = t["d0_b"][i][sl]
        g = t["gb"][i][sl] / s0[:, None]
        c0 = t["c0"][i][sl] / s0
        rows = np.concatenate([3 * j, 3 * j, 3 * j, 3 * j + 1, 3 * j + 1, 3 * j + 1])
        cols = np.concatenate([tc, qc, qc + 1, tc, qc, qc + 1])
        vals = np.concatenate([-np.ones(m), -g[:, 0], -g[:, 1], -np.ones(m), g[:, 0],
                               g[:, 1]])
        b = np.zeros(3 * m)
        b[3 * j], b[3 * j + 1], b[3 * j + 2] = c0, -c0, 2.0
        prob.soc(m, 3, rows, cols, vals, b)
    return out


def q_step_fleet(d: FleetData, q, pa, pu, rho: float, phase: Phase) -> np.ndarray:
    """One SCA step on all paths; the current paths when the conic solve gives nothing."""
    st = d.state(q, pa, pu)
    wmat = d.weights[None] * d.active(st, pa, pu, phase)
    t = q_terms(d, q, pa, pu, st)
    n, kk = d.n, d.k
    k_n = wmat.sum(axis=1)
    beta_b = k_n * t["dchi"]
    kappa = eve_kappa(t, wmat)                               # (K, N, M)
    pick = [np.flatnonzero((t["v"][i] > 0) & (beta_b > 0)) for i in range(kk)]
    pts = d.points / LENGTH_SCALE_M
    qs = t["qs"]

    def fill(prob: ConicProblem, lay: FleetLayout) -> None:
        for i, tc in enumerate(bob_cones(prob, lay, t, pick)):
            prob.c[tc] = (beta_b * t["v"][i] / t["d0_b"][i])[pick[i]]
            kq = kappa[i].sum(axis=1)
            cq = -2.0 * (kappa[i] @ pts) - rho * qs[i]
            prob.c[lay.q[i]: lay.q[i] + 2 * n] = cq.ravel()
            prob.p_diag[lay.q[i]: lay.q[i] + 2 * n] = np.repeat(2.0 * kq + rho, 2)

    x, _ = solve_paths(d, q, sum(len(p) for p in pick), fill)
    if x is None:
        return q
    return paths_of(d, x)


def q_step_paper_fleet(d: FleetData, q, pa, pu, rho: float, phase: Phase) -> np.ndarray:
    """`paper`: trajectory.q_step_paper on all paths in one program (R depends on each path
    only through its D_b, increasingly), the separation as its tangent; a trial is taken
    only if it meets every constraint (the separation included)."""
    def solve(fill):
        x, _ = solve_paths(d, q, 0, fill, solve_once=solve_plain)
        return None if x is None else paths_of(d, x)

    return q_step_paper(d, q, pa, pu, rho, phase, solve=solve,
                        ok=lambda qt: d.feasible(qt, pa, pu))


def _separation_rows(d: FleetData, prob: ConicProblem, lay: FleetLayout, qs) -> None:
    """2 d0 . (q_k - q_j) >= |d0|^2 + (d_sep^2 - dz^2) - |d0|^2... per pair and slot (the
    last slot is the fixed end, separated by the scenario's check).

    A row is left out where it holds for every position the two vehicles can reach in that
    slot, with REACH_SPARE_M to spare: each vehicle is within its reach disc
    (scenario.reach_discs: its start and end within the speed limit, which the program
    keeps), so the smallest 2 d0 . (q_k - q_j) over the program's points is at least
    2 (d0 . (c_k - c_j) - |d0| (r_k + r_j)). Such a row cannot bind: the optimum is the same."""
    L, n = LENGTH_SCALE_M, d.n
    discs = [reach_discs(u, n, d.sc.slot_s) for u in d.sc.fleet]
    for i in range(d.k):
        for j in range(i):
            dz2 = (d.heights_m[i] - d.heights_m[j]) ** 2
            need = (d.sc.separation_m ** 2 - dz2) / L ** 2
            if need <= 0.0:
                continue
            keep = ((d.sc.separation_m + SEP_MARGIN_M) ** 2 - dz2) / L ** 2
            d0 = (qs[i] - qs[j])[: n - 1]
            d0sq = (d0 ** 2).sum(axis=1)
            rhs = np.maximum(need, np.minimum(keep, d0sq)) + d0sq
            (c_i, r_i), (c_j, r_j) = discs[i], discs[j]
            lowest = 2.0 * (np.einsum("ij,ij->i", d0, (c_i - c_j)[: n - 1] / L)
                            - np.sqrt(d0sq) * ((r_i + r_j)[: n - 1] + REACH_SPARE_M) / L)
            slots = np.flatnonzero(lowest < rhs)
            if not len(slots):
                continue
            d0, rhs = d0[slots], rhs[slots]
            r = np.arange(len(slots))
            rows = np.concatenate([r, r, r, r])
            ci, cj = lay.q[i] + 2 * slots, lay.q[j] + 2 * slots
            cols = np.concatenate([ci, ci + 1, cj, cj + 1])
            vals = np.concatenate([-2 * d0[:, 0], -2 * d0[:, 1], 2 * d0[:, 0], 2 * d0[:, 1]])
            prob.nonneg(rows, cols, vals, -rhs)


def paths_of(d: FleetData, x) -> np.ndarray:
    qn = x[: 2 * d.n * d.k].reshape(d.k, d.n, 2) * LENGTH_SCALE_M
    for i, v in enumerate(d.vehicles):
        qn[i, -1] = v.qf
    return qn


def solve_paths(d: FleetData, q_cur, n_extra: int, fill, solve_once=None):
    """trajectory.solve_q for the fleet: every vehicle's mobility, end and watched-ellipse
    constraints (each ellipse watched where it may bind) and the separation as its tangent
    at `q_cur`, then `fill(prob, lay)`'s objective and blocks. Returns (x, layout) of a
    solution whose paths meet every vehicle's constraints, or (None, layout)."""
    ells = [np.flatnonzero(_slack(v, q_cur[i]) < ELLIPSE_WATCH_M)
            for i, v in enumerate(d.vehicles)]
    qs = q_cur / LENGTH_SCALE_M
    lay = FleetLayout(d.n, ells, n_extra)
    for _ in range(8):
        lay = FleetLayout(d.n, ells, n_extra)

        def build(lay=lay) -> ConicProblem:
            prob = ConicProblem(lay.size)
            for i, v in enumerate(d.vehicles):
                q_constraints(v, prob, lay.lays[i], q_col=lay.q[i])
            _separation_rows(d, prob, lay, qs)
            fill(prob, lay)
            return prob

        if solve_once is None:
            x, statuses = solve_with_retries(build, lambda x: d.paths_ok(paths_of(d, x)))
            for s in statuses:
                d.conic_statuses[s] = d.conic_statuses.get(s, 0) + 1
        else:
            x = solve_once(build)
        if x is None:
            return None, lay
        qn = paths_of(d, x)
        slack = [_slack(v, qn[i]) for i, v in enumerate(d.vehicles)]
        if all(np.all(s >= -0.5 * POS_TOL_M) for s in slack):
            return x, lay
        ells = [np.union1d(e, np.flatnonzero(s < ELLIPSE_WATCH_M)) for e, s in zip(ells, slack)]
    return None, lay



def _slack(v, q) -> np.ndarray:
    return ellipse_slack_m(q, v.alice, v.bob, v.sc.ellipse_a_m, v.h_m)


# ---- starts ---------------------------------------------------------------------------------
#: Parked vehicles hover at points of this grid (inside the ellipse) when flying straight
#: would come too close to the vehicle holding the single-UAV optimum.
PARK_GRID_M = 40.0


def fleet_starts(d: FleetData, singles) -> list[tuple[str, tuple]]:
    """The fleet's starts: for each vehicle k, k on its single-UAV optimum (`singles[k]`, a
    Plan of sc.vehicle(k)) with the others parked (not jamming) on separated paths, so the
    fleet never ends below the best single-UAV plan it can emulate; then every vehicle
    straight at 0.5 % of its average jamming, when the straight paths are separated."""
    sc = d.sc
    pa = baselines.constant_powers(sc)[0]
    straight = np.stack([baselines.straight_path(sc.vehicle(i)) for i in range(d.k)])
    low = np.stack([np.full(d.n, 0.005 * a) for a in d.pu_avg_k])
    out = []
    for k, single in enumerate(singles or ()):
        q = {k: np.asarray(single.q_xy_m, float)}
        for j in range(d.k):
            if j != k:
                park = _parked_path(d, j, [q[i] for i in q], list(q))
                if park is None:
                    break
                q[j] = park
        pu = np.zeros((d.k, d.n))
        pu[k] = single.jam_power_w
        if len(q) == d.k:
            qs = np.stack([q[i] for i in range(d.k)])
            if d.feasible(qs, single.source_power_w, pu):
                out.append((f"{sc.vehicle_ids[k]}'s single-UAV optimum, the others parked",
                            (qs, np.array(single.source_power_w, float), pu)))
    if d.feasible(straight, pa, low):
        out.append(("straight/jam=0.5%", (straight, pa, low)))
    return out


def _parked_path(d: FleetData, j: int, placed: list[np.ndarray], who: list[int]
                 ) -> np.ndarray | None:
    """A path for vehicle j separated (with margin) in every slot from the paths `placed` of
    the vehicles `who`: straight if it is, else the hover path (baselines.hover_path) whose
    smallest distance to them is largest; None if none is separated."""
    v = d.vehicles[j]
    need = d.sc.separation_m + 10 * SEP_MARGIN_M

    def closest(path) -> float:
        gaps = [np.sqrt(((path - p) ** 2).sum(axis=1) + (d.heights_m[j] - d.heights_m[i]) ** 2)
                for i, p in zip(who, placed)]
        return float(np.min(gaps))

    path = baselines.straight_path(v.sc)
    if closest(path) >= need:
        return path
    c, a = 0.5 * (d.alice + d.bob), d.sc.ellipse_a_m
    axis = np.arange(-a, a + PARK_GRID_M, PARK_GRID_M)
    grid = np.stack(np.meshgrid(c[0] + axis, c[1] + axis), -1).reshape(-1, 2)
    grid = np.vstack([v.q0, v.qf, grid[_slack(v, grid) > ELLIPSE_WATCH_M]])  # wait, then fly
    best, best_gap = None, need
    for p in grid:
        path = baselines.hover_path(v.sc, p)
        if np.all(_slack(v, path) >= 0.0):
            gap = closest(path)
            if gap >= best_gap:
                best, best_gap = path, gap
    return best
