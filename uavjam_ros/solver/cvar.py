"""The `cvar` objective's block steps (MODEL.md section 4.1) in the Rockafellar-Uryasev form.

A block step maximizes, over its variables x (P_a, P_u or Q) in their convex feasible set,

    t - (1/alpha) sum_i pi_i u_i,   u_i >= t - s_i(x),  u_i >= 0   (one t, one u_i per point)

where s_i is point i's concave minorant of its clipped secrecy S_i (bits; per slot max(0, .)
replaced by the active choice, `ProblemData.active`), the one the `expected` step of that
block uses (power.pa_minorant, power.pu_minorant, trajectory.q_surrogate_all), tight at the
current iterate. For fixed x the optimum over (t, u) is CVaR_alpha(s(x)) with t = VaR_alpha
(risk.cvar_bits computes it exactly), and its duals nu (0 <= nu_i <= pi_i / alpha,
sum nu = 1: risk.cvar_weights) are the supergradient in s.

The step is solved by column generation over x: from the current point x_b, the `expected`
block step with weights nu gives a column x_k (the maximizer of nu . s, the RU Lagrangian);
the RU program restricted to the segment [x_b, x_k], with s((1-th) x_b + th x_k) bounded
below by (1-th) s(x_b) + th s(x_k) (concavity), is a concave piecewise-linear function of th,
maximized by a zooming grid (to ~1e-5 in th); x_b moves there and nu is recomputed. The current
iterate is the first x_b, so the step's value is never below the current CVaR: CVaR is
non-decreasing in every S_i and s <= S with equality at the iterate, hence
CVaR(S(x_new)) >= CVaR(s(x_new)) >= CVaR(s(x_cur)) = CVaR(S(x_cur)) (no backtracking).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .. import models, risk
from . import fleet
from .power import at_points, pa_minorant, pa_step, pu_minorant, pu_step
from .problem import Phase, ProblemData
from .trajectory import q_step, q_surrogate_all, q_terms

#: Columns (weighted `expected` block steps) per cvar block step at most. Each costs one
#: `expected` step; bench/bench_planner.py section (c) holds the total to <= 2x per iteration.
RU_COLUMNS = 2
#: A column that lifts the step's RU value by less than this (relative) is the last.
RU_REL_GAIN = 1e-9
#: The segment search: grid points per round, rounds (cells shrink 16x a round).
SEGMENT_GRID, SEGMENT_ROUNDS = 33, 4
#: Values of the segment search this close (relative) count as equal.
SEGMENT_TIE = 1e-13


def segment_max(s0: np.ndarray, s1: np.ndarray, w: np.ndarray, alpha: float
                ) -> tuple[float, float, np.ndarray]:
    """max over th in [0, 1] of CVaR_alpha((1 - th) s0 + th s1), concave in th (CVaR is
    concave in s): a grid of SEGMENT_GRID points, zoomed SEGMENT_ROUNDS times into the two
    cells around its best (th to ~1e-5). Returns (th, the value, the RU duals nu there).

    nu mixes the supergradients at the two ends of the last bracket so that its slope along
    the segment is 0 (Dantzig-Wolfe's master dual): the next column is then not pulled back
    along the segment already searched (a bare vertex of the superdifferential at the kink
    makes the steps stall)."""
    dv = s1 - s0
    lo, hi = 0.0, 1.0
    best_th, best = 0.0, risk.cvar_bits(s0, w, alpha)
    for _ in range(SEGMENT_ROUNDS):
        ths = np.linspace(lo, hi, SEGMENT_GRID)
        vals = risk.cvar_rows(s0[None] + ths[:, None] * dv[None], w, alpha)
        # ties (to round-off: a linear g, as at alpha = 1, has no exact ties): the largest th
        tie = vals.max() - SEGMENT_TIE * max(1.0, abs(float(vals.max())))
        j = int(np.flatnonzero(vals >= tie)[-1])
        if vals[j] > best or (vals[j] >= best - SEGMENT_TIE * max(1.0, abs(best))
                              and ths[j] > best_th):
            best_th, best = float(ths[j]), float(vals[j])
        lo, hi = ths[max(j - 1, 0)], ths[min(j + 1, SEGMENT_GRID - 1)]
    nu_dn = risk.cvar_weights(s0 + lo * dv, w, alpha)   # slope >= 0 left of the optimum
    nu_up = risk.cvar_weights(s0 + hi * dv, w, alpha)   # slope <= 0 right of it
    dn, up = float(nu_dn @ dv), float(nu_up @ dv)
    if best_th >= 1.0 or up >= 0.0 or dn <= up:
        nu = risk.cvar_weights(s0 + best_th * dv, w, alpha)
    else:
        mu = max(0.0, -up) / (max(dn, 0.0) - up)
        nu = mu * nu_dn + (1.0 - mu) * nu_up
    return best_th, best, nu


def ru_step(d: ProblemData, x_cur, surrogate: Callable[[object], np.ndarray],
            oracle: Callable[[], object], columns: int | None = None):
    """Column generation for one block (module docstring). `surrogate(x)` gives every point's
    minorant in nats / N; `oracle()` is the block's `expected` step for the weights it finds
    in d.weights (set here to the RU duals), asked once per weights (a repeat is the last
    column). Returns (the new block value or None, the step's RU value CVaR_alpha(s(x)) in
    bits, s(x) in bits)."""
    w, alpha = d.prior_weights, d.sc.alpha
    # At alpha = 1 the RU program is the weighted mean: the first column is its optimum.
    columns = (RU_COLUMNS if columns is None else columns) if alpha < 1.0 else 1

    def bits(x):
        # S is 0 at unprotectable points under every plan: 0 is their tight minorant (and
        # their lower bound in Phase.LOWER_BOUND, as in ProblemData.risk_value).
        return np.where(d.impossible, 0.0, surrogate(x) / models.LN2)

    x_b = x_cur
    s_b = s_cur = bits(x_cur)
    value = value0 = risk.cvar_bits(s_b, w, alpha)
    nu = risk.cvar_weights(s_b, w, alpha)
    moved = False
    if alpha >= 1.0:
        nu = w  # the duals are the prior itself: the steps are `expected`'s, to the bit
    last: tuple | None = None  # (weights, column) of the last oracle call
    try:
        for _ in range(columns):
            # Unprotectable points' S does not move: no pull. Not renormalized, so that at
            # alpha = 1 (nu = pi) the steps are the `expected` steps exactly.
            step_w = np.where(d.impossible, 0.0, nu)
            if step_w.sum() <= 0:
                break  # the worst alpha share is all unprotectable: CVaR is 0 for every plan
            if last is not None and np.array_equal(last[0], step_w):
                # The oracle is a deterministic function of the iterate (fixed here) and the
                # weights: the same weights give the same column, without its solve.
                x_k = last[1]
            else:
                d.weights = step_w
                x_k = oracle()
                last = (step_w, x_k)
            if x_k is None or np.array_equal(x_k, x_b):
                break  # the weighted step could not improve: no column
            s_k = bits(x_k)
            th, val, nu_k = segment_max(s_b, s_k, w, alpha)
            nu = w if alpha >= 1.0 else nu_k
            if th <= 0.0 or val < value:
                break
            if th >= 1.0:
                x_b, s_b = x_k, s_k
            else:
                x_b = (1.0 - th) * np.asarray(x_b) + th * np.asarray(x_k)
                s_b = bits(x_b)  # >= the segment's bound (concavity): the RU value only rises
            gain = risk.cvar_bits(s_b, w, alpha) - value
            value, moved = value + gain, True
            if gain <= RU_REL_GAIN * max(abs(value), 1e-12):
                break  # no progress: another column would be the same
    finally:
        d.weights = d.prior_weights.copy()
    if not moved or value < value0:
        return None, value0, s_cur
    return x_b, value, s_b


def live_points(d: ProblemData, act: np.ndarray) -> np.ndarray | None:
    """The points whose minorant a step must evaluate (one UAV): protectable ones with an
    active slot. ru_step sets the unprotectable ones' to 0, and a point with no active slot
    has the sum of its terms times 0, i.e. 0 (its terms are finite), so the minorants
    compute these points only (power.pa_minorant's `cols`): about a third less of the N x M
    work on Table I, every value the same (a zero may lose its sign, which no comparison
    or later sum sees). None (all points) for a fleet, or when fewer than 2 are left (a
    sum over slots of one column may run in another order)."""
    if d.k > 1:
        return None
    cols = np.flatnonzero(~d.impossible & act.any(axis=0))
    return cols if 2 <= len(cols) < act.shape[1] else None


def pa_step_cvar(d: ProblemData, q, pa, pu, phase: Phase) -> np.ndarray:
    """Alice's powers for `cvar`: the RU form over the P_a step's minorant (the current
    powers when no column helps)."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    surr, _ = pa_minorant(d, st, pa, pu, act, live_points(d, act))
    x = ru_step(d, pa, surr, lambda: pa_step(d, q, pa, pu, phase))[0]
    return pa if x is None else x


def pu_step_cvar(d: ProblemData, q, pa, pu, phase: Phase) -> np.ndarray:
    """The jamming powers for `cvar` (a fleet's K x N in one block): the RU form over the
    P_u step's minorant, with the `expected` jamming step (fleet.pu_step_fleet for K > 1,
    fleet.RU_PU_SWEEPS sweeps) as the oracle (the current powers when no column helps)."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    surr, _ = pu_minorant(d, st, pa, pu, act, live_points(d, act))
    if d.k > 1:
        scale = d.pu_max_k[:, None]

        def oracle():
            return fleet.pu_step_fleet(d, q, pa, pu, phase, sweeps=fleet.RU_PU_SWEEPS)
    else:
        scale = d.pu_max

        def oracle():
            return pu_step(d, q, pa, pu, phase)
    x = ru_step(d, pu, lambda x: surr(x / scale), oracle)[0]
    return pu if x is None else x


def q_step_cvar(d: ProblemData, q, pa, pu, rho: float, phase: Phase) -> np.ndarray:
    """The path for `cvar` (a fleet's K paths in one block): the RU form over the Q step's
    minorant (a convex combination of feasible paths is feasible: the mobility, end-point
    and ellipse sets are convex, and so is the fleet's tangent separation, which both ends
    of a segment meet); the current path when no column helps."""
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, phase)
    if d.k > 1:
        terms = fleet.q_terms(d, q, pa, pu, st)

        def surr(qn):
            return fleet.q_surrogate_all(d, qn, terms, act)

        oracle = fleet.q_step_fleet
    else:
        bob, eve = q_terms(d, q, pa, pu, st)
        cols = live_points(d, act)
        eve_c = {k: at_points(v, cols) for k, v in eve.items()}
        act_c = at_points(act, cols).astype(float)  # 1.0 / 0.0: not cast in every call

        def surr(qn):
            return q_surrogate_all(d, qn, bob, eve_c, act_c, cols)

        oracle = q_step
    out = ru_step(d, q, surr, lambda: oracle(d, q, pa, pu, rho, phase))[0]
    if out is None:
        return q
    out = np.array(out)
    out[..., -1, :] = d.qf
    return out
