"""The worst-case objective's steps (MODEL.md section 6): max over the plan of the minimum
over Eve points, as an epigraph whose point set W grows by cutting planes (only a few points
are ever active)."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..conic import ConicProblem
from ..errors import ConicError
from . import fleet
from .power import pa_minorant, pu_minorant
from .problem import LENGTH_SCALE_M, Phase, ProblemData
from .trajectory import bob_q_terms, eve_q_terms, q_surrogate_all, solve_plain, solve_q


#: Eve points in the first round and added per round; only a few are ever active.
CUT_START, CUT_ADD, CUT_ROUNDS = 8, 8, 25
#: A point outside W is a cut only if it lies this far (relative) below tau: 10x the conic
#: solver's tolerance (1e-8), so points tied with the optimum up to its round-off do not
#: start another, degenerate and much slower, round (docs/SOLVER.md, "The worst case").
CUT_TOL = 1e-7


def cutting_plane(surr_all: Callable[[Any], np.ndarray], solve_for: Callable[[np.ndarray], Any],
                   x_cur: Any) -> Any:
    """max_x min_w surr_w(x) with constraints for a growing set of points W.

    `solve_for(W)` returns (x, tau) maximizing min over W, or None; `surr_all(x)` gives every
    point's minorant. W starts with the points lowest at the current point `x_cur` (where
    the minorant is tight: the likely bottlenecks, so one or two rounds usually suffice).
    Stops when no point outside W lies below tau (CUT_TOL relative).
    """
    start_scores = surr_all(x_cur)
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
        viol = np.flatnonzero(vals < tau - CUT_TOL * max(1.0, abs(tau)))
        viol = viol[~np.isin(viol, work)]
        if viol.size == 0:
            break
        work.extend(viol[np.argsort(vals[viol], kind="stable")][:CUT_ADD].tolist())
    return best


def power_limits(prob: ConicProblem, n: int, peak, budget: float, col: int = 0) -> None:
    """0 <= x_n <= peak (a number, or one per slot) and sum x <= budget on the n variables
    from column `col`."""
    idx = np.arange(n)
    prob.nonneg(np.concatenate([idx, n + idx, np.full(n, 2 * n)]),
                np.concatenate([idx, idx, idx]) + col,
                np.concatenate([-np.ones(n), np.ones(n), np.ones(n)]),
                np.concatenate([np.zeros(n), np.broadcast_to(peak, (n,)), [budget]]))


def solve_power_epigraph(prob: ConicProblem, n: int, itau: int, x0: np.ndarray, peak,
                          budget):
    """Maximize tau (a tiny proximal term keeps slots no constraint sees where they are);
    return (x, tau) pulled exactly inside the limits, or None. The first n variables are
    x0's, shaped like it: one row (P_a, one UAV's P_u) or one per vehicle, each row with its
    own `budget`."""
    prob.c[itau] = -1.0
    rho = 1e-9
    prob.p_diag[:n] = rho
    prob.c[:n] = -rho * np.ravel(x0)
    try:
        sol = prob.solve()
    except ConicError:
        return None
    x = np.clip(sol.x[:n], 0.0, peak).reshape(np.shape(x0))
    rows = x.reshape(-1, x.shape[-1])
    for row, cap in zip(rows, np.broadcast_to(budget, (len(rows),))):
        if row.sum() > cap:
            row *= cap / row.sum()
    return x, float(sol.x[itau])


def pa_step_worst(d: ProblemData, q, pa, pu, phase: Phase) -> np.ndarray:
    """Alice's powers for the worst case: an epigraph over a growing set of points (the
    current powers when no solve succeeds)."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    n = d.n
    surr_all, (alpha, bhat, eve0) = pa_minorant(d, st, pa, pu, act)

    def solve_for(work):
        a_w = act[:, work]
        slots = np.flatnonzero(a_w.any(axis=1))
        ns = len(slots)
        iy, itau = n, n + ns           # variables: P (n), y (ns), tau
        prob = ConicProblem(n + ns + 1)
        j = np.arange(ns)
        prob.exp(ns, np.concatenate([3 * j, 3 * j + 2]), np.concatenate([iy + j, slots]),
                 np.concatenate([-np.ones(ns), -alpha[slots]]),
                 np.tile([0.0, 1.0, 1.0], ns))
        power_limits(prob, n, d.pa_max, n * d.pa_avg)
        pos = {s_: k for k, s_ in enumerate(slots)}
        rows, cols, vals, rhs = [], [], [], []
        for r, w in enumerate(work):
            sl = np.flatnonzero(act[:, w])
            rows += [r] * (1 + 2 * len(sl))
            cols += [itau] + [iy + pos[s_] for s_ in sl] + sl.tolist()
            vals += [float(n)] + [-1.0] * len(sl) + bhat[sl, w].tolist()
            rhs.append(float(-eve0[sl, w].sum()))
        prob.nonneg(rows, cols, vals, rhs)
        return solve_power_epigraph(prob, n, itau, pa, d.pa_max, n * d.pa_avg)

    x = cutting_plane(surr_all, solve_for, pa)
    return pa if x is None else x


def pu_step_worst(d: ProblemData, q, pa, pu, phase: Phase) -> np.ndarray:
    """The jamming powers for the worst case (every vehicle's in one epigraph: K x N
    variables): an epigraph over a growing set of points (the current powers when no solve
    succeeds)."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    n = d.n
    surr_all, (ub, uw, x0, a_b, zb0, ze0, slope, const) = pu_minorant(d, st, pa, pu, act)

    terms = (ub, uw, a_b, zb0, ze0, slope, const)
    budget = n * d.pu_avg_k / d.pu_max_k

    def solve_for(work):
        seen = act[:, work].any(axis=1)
        slots = np.flatnonzero(seen)
        # Slots no point of W sees are flat for tau: with the budget slack their optimum is
        # x0 exactly (the proximal term), so solve over the seen slots only and keep x0 in
        # the others; an interior-point solve would let them drift within its tolerance,
        # and the drift is what pushed points outside W below tau (extra, slow rounds).
        rest = budget - x0[:, ~seen].sum(axis=1)
        if slots.size < n and np.all(rest > 0):
            out = _pu_epigraph(n, act, work, terms, slots, rest, x0)
            if out is not None and np.all(out[0].sum(axis=1) < rest - 1e-6 * budget):
                x = x0.copy()
                x[:, slots] = out[0]
                return x, out[1]
        return _pu_epigraph(n, act, work, terms, np.arange(n), budget, x0)

    x = cutting_plane(surr_all, solve_for, x0)
    return pu if x is None else np.reshape(x * d.pu_max_k[:, None], np.shape(pu))


def q_step_worst(d: ProblemData, q, pa, pu, rho: float, phase: Phase) -> np.ndarray:
    """The Q step of the worst case: max tau with one minorant constraint per point in W
    (the `expected` Q step's per-point minorant, `trajectory.q_surrogate_all`), N tau <= its
    Bob terms + Eve constants - s_w and s_w >= sum_n kappa_nw |q_n - w|^2 as one
    second-order cone per point. Returns the current path when no solve succeeds."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    bob = bob_q_terms(d, q, pa, pu, st)
    eve = eve_q_terms(d, pa, pu, st)
    n = d.n

    def solve_for(work):
        slots = np.flatnonzero(act[:, work].any(axis=1) & bob["jam"])
        ns, nw = len(slots), len(work)
        x, lay = solve_q(d, q, ns + 1 + nw,
                         lambda prob, lay: _q_worst_fill(d, prob, lay, q, rho, act, bob, eve,
                                                         work, slots),
                         solve_once=solve_plain)
        if x is None:
            return None
        qn = x[: 2 * n].reshape(n, 2) * LENGTH_SCALE_M
        qn[-1] = d.qf
        return qn, float(x[lay.extra + ns])

    out = cutting_plane(lambda qn: q_surrogate_all(d, qn, bob, eve, act), solve_for, q)
    return q if out is None else out


def q_step_worst_fleet(d, q, pa, pu, rho: float, phase: Phase) -> np.ndarray:
    """The worst case's path step for a fleet (all paths in one program, the separation as
    its tangent: fleet.solve_paths): max tau with, per point w in W, N tau <= its minorant
    (fleet.q_surrogate_all) summed over its active slots, as
    N tau + s_w + sum_n -chi'_n sum_k v_kn t_kn <= sum_n (R_b + -chi' J_b - R_e
    + sum_k kappa_knw (D0_knw - H_k^2)), t_kn D_lin,kn >= 1 (fleet.bob_cones: its columns
    hold D0_kn t_kn) and
    s_w >= sum_(k, n) kappa_knw |q_kn - w|^2 (sq_dist_cone). The current paths when no solve
    succeeds."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    t = fleet.q_terms(d, q, pa, pu, st)
    kappa = fleet.eve_kappa(t)                                   # (K, N, M)
    L, n, kk = LENGTH_SCALE_M, d.n, d.k
    h2 = (d.heights_m / L) ** 2
    pts = d.points / L
    # The constant of each (slot, point): Bob's R_b - chi' J_b, Eve's -R_e + sum_k kappa D0
    # less the kappa H^2 that s_w's |q - w|^2 leaves out.
    const = ((t["rb"] + t["dchi"] * t["j_b"])[:, None] - t["re"]
             + (kappa * (t["d0_w"] - h2[:, None, None])).sum(axis=0))

    def solve_for(work):
        seen = act[:, work].any(axis=1)
        pick = [np.flatnonzero(seen & (t["v"][i] > 0) & (t["dchi"] > 0)) for i in range(kk)]
        n_t, nw = sum(len(p) for p in pick), len(work)

        def fill(prob: ConicProblem, lay) -> None:
            tcols = fleet.bob_cones(prob, lay, t, pick)
            itau, isw = lay.extra + n_t, lay.extra + n_t + 1
            rows, cols, vals = [], [], []
            for r, w in enumerate(work):
                a_w = act[:, w]
                rows.append(np.full(2, r))
                cols.append(np.array([itau, isw + r]))
                vals.append(np.array([float(n), 1.0]))
                for i in range(kk):
                    on = a_w[pick[i]]
                    rows.append(np.full(int(on.sum()), r))
                    cols.append(tcols[i][on])
                    vals.append((t["dchi"] * t["v"][i] / t["d0_b"][i])[pick[i]][on])
            prob.nonneg(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
                        [float(const[act[:, w], w].sum()) for w in work])
            for r, w in enumerate(work):
                kv, sl = np.nonzero(act[None, :, w] & (kappa[:, :, w] > 0))
                sq_dist_cone(prob, isw + r, np.array([lay.q[i] for i in kv], np.int64) + 2 * sl,
                             2.0 * np.sqrt(kappa[kv, sl, w]), pts[w])
            prob.c[itau] = -1.0
            prob.c[: 2 * n * kk] = -rho * t["qs"].ravel()
            prob.p_diag[: 2 * n * kk] = rho

        x, lay = fleet.solve_paths(d, q, n_t + 1 + nw, fill, solve_once=solve_plain)
        if x is None:
            return None
        return fleet.paths_of(d, x), float(x[lay.extra + n_t])

    out = cutting_plane(lambda qn: fleet.q_surrogate_all(d, qn, t, act), solve_for, q)
    return q if out is None else out


def _q_worst_fill(d: ProblemData, prob: ConicProblem, lay, q, rho: float, act, bob, eve,
                  work, slots) -> None:
    """The worst-case Q step's objective and blocks: variables t (one per jamming slot,
    t <= ln z_n(q) as an exponential cone), tau, and s_w per point of `work`."""
    L, n = LENGTH_SCALE_M, d.n
    jam, kappa, pts = bob["jam"], eve["kappa"], d.points / L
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
    # N tau + s_w - sum_n (t_n + lin_n . q_n) <= sum_n (Bob's and Eve's constants)
    pos = {s_: k for k, s_ in enumerate(slots)}
    rows, cols, vals, rhs = [], [], [], []
    for r, w in enumerate(work):
        sl = np.flatnonzero(act[:, w])
        sj = sl[jam[sl]]
        rows += [r] * (2 + 3 * len(sj))
        cols += ([itau, isw + r] + [it + pos[s_] for s_ in sj] + (2 * sj).tolist()
                 + (2 * sj + 1).tolist())
        vals += ([float(n), 1.0] + [-1.0] * len(sj) + (-bob["lin"][sj, 0]).tolist()
                 + (-bob["lin"][sj, 1]).tolist())
        bob_c = np.where(jam[sl], bob["const"][sl], bob["flat"][sl]).sum()
        rhs.append(float(bob_c + eve["const"][sl, w].sum()))
    prob.nonneg(rows, cols, vals, rhs)
    # s_w >= sum_n kappa |q_n - w|^2, one second-order cone per point
    for r, w in enumerate(work):
        sl = np.flatnonzero(act[:, w] & (kappa[:, w] > 0))
        sq_dist_cone(prob, isw + r, 2 * sl, 2.0 * np.sqrt(kappa[sl, w]), pts[w])
    prob.c[itau] = -1.0
    prob.c[: 2 * n] = -rho * (q / L).ravel()
    prob.p_diag[: 2 * n] = rho


def sq_dist_cone(prob: ConicProblem, s_col: int, x_cols, sq, pt) -> None:
    """s >= sum_j kappa_j |q_j - w|^2 as ||(2 sqrt(kappa_j) (q_j - w), s - 1)|| <= s + 1:
    q_j's x at column x_cols[j] (y next to it), sq = 2 sqrt(kappa), w = pt (scaled units)."""
    m = len(x_cols)
    rws = np.concatenate([[0, 1], 2 + 2 * np.arange(m), 3 + 2 * np.arange(m)])
    cls = np.concatenate([[s_col, s_col], x_cols, x_cols + 1])
    vls = np.concatenate([[-1.0, -1.0], -sq, -sq])
    bb = np.zeros(2 + 2 * m)
    bb[0], bb[1] = 1.0, -1.0
    bb[2::2] = -sq * pt[0]
    bb[3::2] = -sq * pt[1]
    prob.soc(1, 2 + 2 * m, rws, cls, vls, bb)


def _pu_epigraph(n: int, act, work, terms, var, budget, x0):
    """The P_u step's epigraph over the points `work` with variables for the slots `var`
    (every slot any point of `work` sees, or all) of each of the K vehicles: x (K x var), y
    per seen slot (Bob's y <= ln(z_b / zb0), an exponential cone; z_b = a_b + J_b), e per
    active (slot, point) pair (Eve's e <= ln(z_e / ze0), z_e = 1 + J_w), tau. Returns
    (x (K, var), tau) or None."""
    ub, uw, a_b, zb0, ze0, slope, const = terms
    kk, nv = len(ub), len(var)
    col = np.full(n, -1)
    col[var] = np.arange(nv)
    slots = np.flatnonzero(act[:, work].any(axis=1))
    ns = len(slots)
    ypos = np.zeros(n, np.int64)
    ypos[slots] = np.arange(ns)
    pr, ps = np.nonzero(act[:, work].T)           # pairs point-major, slots ascending
    pw = np.asarray(work)[pr]
    npairs = len(ps)
    iy, ie, itau = kk * nv, kk * nv + ns, kk * nv + ns + npairs
    prob = ConicProblem(itau + 1)
    j = np.arange(ns)
    prob.exp(ns, np.concatenate([3 * j] + [3 * j + 2] * kk),
             np.concatenate([iy + j] + [i * nv + col[slots] for i in range(kk)]),
             np.concatenate([-np.ones(ns)] + [-ub[i][slots] / zb0[slots] for i in range(kk)]),
             np.column_stack([np.zeros(ns), np.ones(ns), a_b[slots] / zb0[slots]]).ravel())
    if npairs:
        k = np.arange(npairs)
        prob.exp(npairs, np.concatenate([3 * k] + [3 * k + 2] * kk),
                 np.concatenate([ie + k] + [i * nv + col[ps] for i in range(kk)]),
                 np.concatenate([-np.ones(npairs)]
                                + [-uw[i][ps, pw] / ze0[ps, pw] for i in range(kk)]),
                 np.column_stack([np.zeros(npairs), np.ones(npairs),
                                  1.0 / ze0[ps, pw]]).ravel())
    budget = np.broadcast_to(budget, (kk,))
    for i in range(kk):
        power_limits(prob, nv, 1.0, budget[i], col=i * nv)
    # N tau - sum_n (y_n + e_nw + sum_k slope_knw x_kn) <= sum_n const_nw, one row per point
    nw = len(work)
    prob.nonneg(np.concatenate([np.arange(nw), pr, pr] + [pr] * kk),
                np.concatenate([np.full(nw, itau), iy + ypos[ps], ie + np.arange(npairs)]
                               + [i * nv + col[ps] for i in range(kk)]),
                np.concatenate([np.full(nw, float(n)), -np.ones(2 * npairs)]
                               + [-slope[i][ps, pw] for i in range(kk)]),
                [float(const[act[:, w], w].sum()) for w in work])
    return solve_power_epigraph(prob, kk * nv, itau, x0[:, var], 1.0, budget)
