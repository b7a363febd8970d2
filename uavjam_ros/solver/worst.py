"""The worst-case objective's steps (MODEL.md section 6): max over the plan of the minimum
over Eve points, as an epigraph whose point set W grows by cutting planes (only a few points
are ever active)."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..conic import ConicProblem
from ..errors import ConicError
from .power import pa_minorant, pu_minorant
from .problem import LENGTH_SCALE_M, Phase, ProblemData
from .trajectory import bob_q_terms, eve_q_terms, q_surrogate_all, solve_plain, solve_q


#: Eve points in the first round and added per round; only a few are ever active.
CUT_START, CUT_ADD, CUT_ROUNDS = 8, 8, 25


def cutting_plane(surr_all: Callable[[Any], np.ndarray], solve_for: Callable[[np.ndarray], Any],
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


def power_limits(prob: ConicProblem, n: int, peak, budget: float) -> None:
    """0 <= x_n <= peak (a number, or one per slot) and sum x <= budget on the first n
    variables."""
    idx = np.arange(n)
    prob.nonneg(np.concatenate([idx, n + idx, np.full(n, 2 * n)]), np.concatenate([idx, idx, idx]),
                np.concatenate([-np.ones(n), np.ones(n), np.ones(n)]),
                np.concatenate([np.zeros(n), np.broadcast_to(peak, (n,)), [budget]]))


def solve_power_epigraph(prob: ConicProblem, n: int, itau: int, x0: np.ndarray, peak,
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


def worst_scores(d: ProblemData, st) -> np.ndarray:
    return np.maximum(0.0, st["f"]).mean(axis=0)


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

    x = cutting_plane(surr_all, solve_for, worst_scores(d, st))
    return pa if x is None else x


def pu_step_worst(d: ProblemData, q, pa, pu, phase: Phase) -> np.ndarray:
    """The jamming powers for the worst case: an epigraph over a growing set of points (the
    current powers when no solve succeeds)."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    n = d.n
    scale = d.pu_max
    surr_all, (ub, uw, x0, a_b, zb0, ze0, slope, const) = pu_minorant(d, st, pa, pu, act)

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
                     np.column_stack([np.zeros(npairs), np.ones(npairs),
                                      1.0 / ze0[ps, pw]]).ravel())
        power_limits(prob, n, 1.0, n * d.pu_avg / scale)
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
        return solve_power_epigraph(prob, n, itau, x0, 1.0, n * d.pu_avg / scale)

    x = cutting_plane(surr_all, solve_for, worst_scores(d, st))
    return pu if x is None else x * scale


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

    out = cutting_plane(lambda qn: q_surrogate_all(d, qn, bob, eve, act), solve_for,
                        worst_scores(d, st))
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
    prob.c[: 2 * n] = -rho * (q / L).ravel()
    prob.p_diag[: 2 * n] = rho
