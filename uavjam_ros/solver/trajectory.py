"""The trajectory step (MODEL.md section 6): one SCA step on the path Q, a conic problem
(Clarabel, through conic.py) with the mobility, end-point and 3-D ellipse constraints."""
from __future__ import annotations

import numpy as np

from .. import geometry, models
from ..conic import ConicProblem, solve_with_retries
from ..errors import ConicError
from ..planfile import POS_TOL_M
from .power import scatter_points
from .problem import (ELLIPSE_MARGIN_M, ELLIPSE_WATCH_M, LENGTH_SCALE_M, STEP_MARGIN, Phase,
                      ProblemData)


class QLayout:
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


def ellipse_slack_m(d: ProblemData, q: np.ndarray) -> np.ndarray:
    return geometry.ellipse_slack_m(q, d.alice, d.bob, d.sc.ellipse_a_m, d.h_m)


def q_constraints(d: ProblemData, prob: ConicProblem, lay: QLayout, q_col: int = 0) -> None:
    """Mobility, end point and ellipse (MODEL.md section 1), in units of LENGTH_SCALE_M; the
    path's variables start at column `q_col` (a fleet's vehicle k: solver/fleet.py)."""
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
    prob.soc(n, 3, rows, cols + q_col, vals, b)
    # q[N] = qf
    prob.zero([0, 1], [q_col + 2 * n - 2, q_col + 2 * n - 1], [1.0, 1.0], qf)
    # |(q, H) - w_a| <= r_a, |(q, H) - w_b| <= r_b, r_a + r_b <= 2a, for the watched slots.
    e = lay.ell
    m = len(e)
    if m == 0:
        return
    j = np.arange(m)
    h = d.h_m / L
    for focus, off in ((d.alice / L, lay.ra), (d.bob / L, lay.rb)):
        rows = np.concatenate([4 * j, 4 * j + 1, 4 * j + 2])
        cols = np.concatenate([off + j, q_col + 2 * e, q_col + 2 * e + 1])
        b = np.zeros(4 * m)
        b[4 * j + 1], b[4 * j + 2], b[4 * j + 3] = -focus[0], -focus[1], h
        prob.soc(m, 4, rows, cols, -np.ones(3 * m), b)
    two_a = (2 * d.sc.ellipse_a_m - ELLIPSE_MARGIN_M) / L
    prob.nonneg(np.concatenate([j, j]), np.concatenate([lay.ra + j, lay.rb + j]),
                np.ones(2 * m), np.full(m, two_a))


def mobility_ok(d: ProblemData, q: np.ndarray) -> bool:
    steps = np.linalg.norm(np.diff(np.vstack([d.q0, q]), axis=0), axis=1)
    return bool(np.all(np.isfinite(q)) and steps.max() <= d.sc.step_m + 0.5 * POS_TOL_M)


def solve_q(d: ProblemData, q_cur: np.ndarray, n_extra: int, fill, solve_once=None):
    """Solve a Q-step conic problem, watching the ellipse only where it may bind.

    `fill(prob, lay)` adds the step's objective and extra blocks. Returns (x, layout) of a
    solution whose path meets every constraint, or (None, layout)."""
    ell = np.flatnonzero(ellipse_slack_m(d, q_cur) < ELLIPSE_WATCH_M)
    lay = QLayout(d.n, n_extra, ell)
    for _ in range(8):
        lay = QLayout(d.n, n_extra, ell)

        def build(lay=lay) -> ConicProblem:
            prob = ConicProblem(lay.size)
            q_constraints(d, prob, lay)
            fill(prob, lay)
            return prob

        def path(x):
            qn = x[: 2 * d.n].reshape(d.n, 2) * LENGTH_SCALE_M
            qn[-1] = d.qf
            return qn

        if solve_once is None:
            x, statuses = solve_with_retries(build, lambda x: mobility_ok(d, path(x)))
            for st in statuses:  # how often Clarabel needed a retry, for the plan's record
                d.conic_statuses[st] = d.conic_statuses.get(st, 0) + 1
        else:
            x = solve_once(build)
        if x is None:
            return None, lay
        slack = ellipse_slack_m(d, path(x))
        if np.all(slack >= -0.5 * POS_TOL_M):
            return x, lay
        ell = np.union1d(ell, np.flatnonzero(slack < ELLIPSE_WATCH_M))
    return None, lay


def bob_q_terms(d: ProblemData, q, pa, pu, st):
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


def eve_q_terms(d: ProblemData, pa, pu, st):
    """Eve's minorant per (slot, point): h(D0) + kappa D0 - kappa D(q).

    h(D) = ln(D + v) - ln((1+A)D + v) is convex and decreasing in D, so its tangent in D is
    a lower bound, and -kappa D(q) is concave in q since D is convex.
    """
    L = LENGTH_SCALE_M
    a_w = d.c_aw[None] * pa[:, None]
    v = (pu * d.g0 / L ** 2)[:, None]
    d0 = st["d_w"] / L ** 2
    z_e = d0 + v                                      # D + v and (1 + A) D + v, each once
    z_b = (1.0 + a_w) * d0 + v
    h0 = np.log(z_e) - np.log(z_b)
    kappa = a_w * v / (z_e * z_b)
    return {"kappa": kappa, "const": h0 + kappa * (d0 - (d.h_m / L) ** 2)}


def q_terms(d: ProblemData, q, pa, pu, st):
    """(bob_q_terms, eve_q_terms) of the iterate whose state is `st` (ProblemData.state),
    computed once per state: the cvar and worst steps and the q_step they call as their
    oracle ask for the same ones (the terms do not depend on the step's weights)."""
    memo = getattr(d, "_q_terms_memo", None)
    if memo is not None and memo[0] is st:  # st is held here, so `is` means this iterate
        return memo[1], memo[2]
    bob, eve = bob_q_terms(d, q, pa, pu, st), eve_q_terms(d, pa, pu, st)
    d._q_terms_memo = (st, bob, eve)
    return bob, eve


def q_surrogate_all(d: ProblemData, q_new, bob, eve, act, cols=None) -> np.ndarray:
    """The per-point minorant sum_n (Bob_n + Eve_nw) over active slots at q_new (nats, /N).

    `cols` (ascending, at least 2; cvar.live_points): at these points only, with `eve` and
    `act` already taken at them (power.at_points), 0 at the others."""
    L = LENGTH_SCALE_M
    qs = q_new / L
    z = bob["z_c"] + np.einsum("ij,ij->i", bob["zg"], qs)
    with np.errstate(divide="ignore", invalid="ignore"):
        bob_val = np.where(bob["jam"], np.log(np.maximum(z, 1e-300))
                           + np.einsum("ij,ij->i", bob["lin"], qs) + bob["const"], bob["flat"])
    # |q - w|^2 coordinate by coordinate, then const - kappa |q - w|^2 + Bob's term, in
    # place: the same operations as on an (N, M, 2) block, without it
    pts = (d.points if cols is None else d.points[cols]) / L
    val = np.subtract.outer(qs[:, 0], pts[:, 0])
    val *= val
    dy = np.subtract.outer(qs[:, 1], pts[:, 1])
    dy *= dy
    val += dy
    val *= eve["kappa"]
    np.subtract(eve["const"], val, out=val)
    val += bob_val[:, None]
    val *= act
    return scatter_points(val.sum(axis=0) / d.n, cols, len(d.points))


def q_step(d: ProblemData, q, pa, pu, rho: float, phase: Phase) -> np.ndarray:
    """One SCA step on Q (expected, known); returns the new path, or the current one when
    the conic solve gives nothing acceptable."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    L, n = LENGTH_SCALE_M, d.n
    qs = q / L
    bob, eve = q_terms(d, q, pa, pu, st)
    wmat = d.weights[None] * act
    k = wmat.sum(axis=1)
    use = bob["jam"] & (k > 0)
    slots = np.flatnonzero(use)
    # minimize -(sum_n k_n (t_n + lin_n q_n) - sum_w W kappa |q_n - w|^2) + rho/2 |q - q0|^2;
    # the path's costs do not depend on the layout: once, not per solve_q round or retry
    cq = -(k[:, None] * bob["lin"]) * use[:, None]
    w_kappa = wmat * eve["kappa"]
    kk = w_kappa.sum(axis=1)
    beta = w_kappa @ (d.points / L)
    cq += -2.0 * beta
    cq += -rho * qs
    cq = cq.ravel()
    p_q = np.repeat(2.0 * kk + rho, 2)

    def fill(prob: ConicProblem, lay: QLayout) -> None:
        j = np.arange(len(slots))
        t = lay.extra + j
        rows = np.concatenate([3 * j, 3 * j + 2, 3 * j + 2])
        cols = np.concatenate([t, 2 * slots, 2 * slots + 1])
        vals = np.concatenate([-np.ones(len(slots)), -bob["zg"][slots, 0], -bob["zg"][slots, 1]])
        b = np.zeros(3 * len(slots))
        b[3 * j + 1] = 1.0
        b[3 * j + 2] = bob["z_c"][slots]
        prob.exp(len(slots), rows, cols, vals, b)
        prob.c[t] = -k[slots]
        prob.c[: 2 * n] = cq
        prob.p_diag[: 2 * n] = p_q

    x, _ = solve_q(d, q, len(slots), fill)
    if x is None:
        return q
    q_new = x[: 2 * n].reshape(n, 2) * L
    q_new[-1] = d.qf
    return q_new


def q_step_paper(d: ProblemData, q, pa, pu, rho: float, phase: Phase, solve=None, ok=None
                 ) -> np.ndarray:
    """Paper model: R depends on q only through D_b, increasingly. Ascend the tangent of the
    true objective in D_lin within the feasible set (a conic step), then backtrack on the
    segment to the current point (feasible by convexity) until the true objective rises.

    `solve(fill)` gives the conic step's paths or None, and `ok(paths)` accepts a trial:
    this UAV's by default (solve_q, mobility_ok); a fleet's: fleet.q_step_paper_fleet."""
    dr_dd = paper_d_slope(d, q, pa, pu)
    if not np.any(dr_dd > 0):
        return q  # the objective does not depend on the path (P_u = 0): keep it
    if solve is None:
        def solve(fill):
            # The linear objective puts the solution on the speed limit, where interior-point
            # round-off can exceed mobility_ok's tolerance: take the point as it comes and
            # let the line search below keep only feasible trials.
            x, _ = solve_q(d, q, 0, fill, solve_once=solve_plain)
            return None if x is None else x[: 2 * d.n].reshape(d.n, 2) * LENGTH_SCALE_M

        def ok(qt):
            return mobility_ok(d, qt)
    cand = solve(paper_fill(d, q, dr_dd, rho))
    if cand is None:
        return q
    f0 = d.objective_value(q, pa, pu)
    for frac in 0.5 ** np.arange(0, 20):
        qt = q + frac * (cand - q)
        qt[..., -1, :] = d.qf
        if ok(qt) and d.objective_value(qt, pa, pu) > f0:
            return qt
    return q


def paper_d_slope(d: ProblemData, q, pa, pu) -> np.ndarray:
    """dR_paper/dD_b per slot ((K, N) for a fleet), in units of LENGTH_SCALE_M^2:
    dR/dh_b dh_b/dD_b,k with dh_b/dD_b,k = c_ab P_u,k u_b,k / (D_b,k (J_b + 1)^2),
    u_b = gamma0 / D_b, J_b = sum_k P_u,k u_b,k."""
    d_b = d.bob_sq_dist_m2(q)
    u_b = d.g0 / d_b
    h_b = d.paper_bob_gain(q, pu)
    j_b = np.reshape(pu * u_b, (d.k, d.n)).sum(axis=0)
    return models.paper_rate_dhb(h_b, pa, d.sc.eve_mean_gain) * d.c_ab * pu * u_b / (
        d_b * (j_b + 1.0) ** 2) * LENGTH_SCALE_M ** 2


def paper_fill(d: ProblemData, q, dr_dd, rho: float):
    """The `paper` path step's objective: the tangent of R in D_lin (the paths' first
    variables), and the proximal term."""
    qs = q / LENGTH_SCALE_M
    gb = 2.0 * (qs - d.bob / LENGTH_SCALE_M)

    def fill(prob: ConicProblem, lay) -> None:
        prob.c[: q.size] = (-(dr_dd[..., None] * gb) - rho * qs).ravel()
        prob.p_diag[: q.size] = rho

    return fill


def solve_plain(build):
    """One conic solve, no retries; None when Clarabel gives nothing."""
    try:
        return build().solve().x
    except ConicError:
        return None
