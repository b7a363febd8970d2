"""The problem data of one solve (MODEL.md section 6): the scenario in arrays, the Eve
point set, and the objective and its minorants' active sets, with an explicit phase."""
from __future__ import annotations

import enum

import numpy as np

from .. import models, prior, risk
from ..errors import ObjectiveError
from ..objectives import SOLVED, Objective
from ..planfile import check_constraints
from ..region import RegionGeometry
from ..scenario import Scenario, ScenarioError

#: Length scale of the conic Q step: 100 m keeps distances and D ~ O(1) (MODEL.md section 6).
LENGTH_SCALE_M = 100.0
#: Margins that keep interior-point round-off inside the 1e-6 m tolerance of a plan.
STEP_MARGIN = 1e-9
ELLIPSE_MARGIN_M = 1e-5
#: A block step may not lower the true objective by more than this (solver round-off).
MONOTONE_TOL = 1e-12
#: Phase.LOWER_BOUND gives up after this many iterations.
PHASE1_MAX_ITERATIONS = 40
#: Slots closer than this to the ellipse get its constraint in a Q step; the others are
#: checked after the solve and added if they cross it (the constraint is rarely active, and
#: it is 60% of the rows of a Q step). Hover starts keep this far inside it.
ELLIPSE_WATCH_M = 30.0


#: The risk objectives (MODEL.md section 4.1).
RISK = ("cvar", "coverage")
#: Objectives whose steps re-weight the points at each iterate (`set_step_weights`); `cvar`
#: steps solve the Rockafellar-Uryasev form instead (solver/cvar.py).
REWEIGHTED = ("coverage",)


class Phase(enum.Enum):
    """Which objective the steps climb.

    TRUE: the objective itself, with the per-slot max(0, .).
    LOWER_BOUND: from a start whose objective is 0, where max(0, .) is flat: points with no
    secure slot yet use the sum of R_b - R_e over their best N/20 slots (a lower bound of
    their S), so the steps can push them up (`ProblemData.phase1_active`).
    """

    TRUE = "true"
    LOWER_BOUND = "lower bound"


class ProblemData:
    """Everything fixed during one solve: the scenario in arrays, and the Eve point set."""

    #: Vehicles (solver/fleet.py's FleetData has K > 1), and the slots' axis of P_u and D.
    k = 1
    slot_axis = 0

    def __init__(self, sc: Scenario, objective: str, eve_xy_m: np.ndarray | None) -> None:
        if objective not in SOLVED:
            raise ObjectiveError(f"objective: must be one of {', '.join(SOLVED)}, "
                                 f"got {objective!r}")
        self.sc = sc
        self.objective = objective
        self.n = sc.n_slots
        self.channel = ch = models.Channel.of(sc)
        self.g0 = ch.gamma0
        self.h_m = ch.altitude_m
        self.c_ab = ch.c_ab
        self.alice = np.array(ch.alice_xy_m)
        self.bob = np.array(ch.bob_xy_m)
        self.q0 = sc.q0_m
        self.qf = sc.qf_m
        if objective == Objective.KNOWN:
            if eve_xy_m is None:
                raise ObjectiveError("eve: the known objective needs an Eve position X,Y")
            self.points = np.asarray(eve_xy_m, float).reshape(1, 2)[:, :2]
            self.point_set = "the given Eve position"
        else:
            geo = RegionGeometry.of(sc)
            self.points = np.asarray(geo.optimization_sample(sc.opt_sample_points))
            self.point_set = f"stratified optimization sample ({len(self.points)} points)"
        self.c_aw = ch.c_aw(self.points)
        impossible = models.secrecy_impossible(
            self.c_aw, self.c_ab, models.ground_dist_m(self.points, self.bob),
            self.lowest_altitude_m(sc))
        #: Points where no plan can give positive secrecy (models.secrecy_impossible).
        self.n_impossible = int(impossible.sum())
        self.impossible = impossible
        self.n_sample = len(self.points)
        if objective == Objective.WORST and self.n_impossible:
            # min over E is then 0 for every plan: every plan is optimal, and we break the
            # tie by the worst case over the points that can be protected.
            keep = ~impossible
            if not np.any(keep):
                raise ScenarioError("worst: no point of Eve's region can be given positive "
                                    "secrecy by any plan in this scenario")
            self.points, self.c_aw = self.points[keep], self.c_aw[keep]
            self.point_set += (f", of which {self.n_impossible} can never have positive "
                               f"secrecy (kept out: the optimized worst case is over the other "
                               f"{keep.sum()})")
        #: The prior's weights on the point set (MODEL.md section 4.1); one point for `known`.
        self.weights = (np.ones(1) if objective == Objective.KNOWN
                        else prior.weights(sc, self.points))
        if objective != Objective.KNOWN and sc.eve_prior != "uniform":
            self.point_set += f", weighted by the prior: {prior.describe(sc)}"
        #: The prior's weights; `weights` are what the block steps use, which `coverage` sets
        #: before each step (`set_step_weights`) and `cvar` to its master's duals (cvar.py).
        self.prior_weights = self.weights.copy()
        self._memo: list = []
        self._dist_memo: tuple | None = None
        self._den_memo: tuple | None = None
        #: Clarabel's stop statuses in the Q steps, counted (retries show as soft stops).
        self.conic_statuses: dict[str, int] = {}
        self.pa_max, self.pa_avg = sc.source_power_peak_w, sc.source_power_avg_w
        self.pu_max, self.pu_avg = sc.uav_power_peak_w, sc.uav_power_avg_w
        #: Each vehicle's peak and average jamming power (K,): one UAV's here.
        self.pu_max_k = np.array([self.pu_max])
        self.pu_avg_k = np.array([self.pu_avg])

    def lowest_altitude_m(self, sc: Scenario) -> float:
        """The altitude that decides which points no plan can protect: no plan protects a
        point the lowest vehicle cannot (models.secrecy_impossible's bound falls with the
        altitude); one UAV's own."""
        return self.h_m

    def bob_sq_dist_m2(self, q) -> np.ndarray:
        """D_b per slot (N,); (K, N) for a fleet."""
        return models.uav_sq_dist_m2(q, self.bob, self.h_m)

    def paper_bob_gain(self, q, pu) -> np.ndarray:
        """The `paper` model's h_b per slot (MODEL.md section 5), with all the jamming at Bob."""
        return models.paper_bob_gain(pu, self.bob_sq_dist_m2(q), self.c_ab, self.g0)

    def feasible(self, q, pa, pu) -> bool:
        """Whether an iterate meets every constraint (planfile.check_constraints)."""
        return check_constraints(self.sc, q, pa, pu).ok

    # -- channel quantities of the current iterate ----------------------------------------
    def state(self, q, pa, pu) -> dict[str, np.ndarray]:
        """Distances and rates (nats) of an iterate; the last few are memoized because each
        block step and each objective check asks for the same ones."""
        for key, val in self._memo:
            if all(np.array_equal(a, b) for a, b in zip(key, (q, pa, pu))):
                return val
        val = self.rates(q, pa, pu)
        self._memo = [((q.copy(), pa.copy(), pu.copy()), val)] + self._memo[:2]
        return val

    def state_terms(self, st: dict, name: str, make):
        """`make()` once per state `st` (a dict from `state`, held in its memo): a block
        step's terms that do not depend on the step's weights, which the cvar step's columns
        (the same step under other weights) ask for again."""
        terms = st.get(name)
        if terms is None:
            terms = st[name] = make()
        return terms

    def distances(self, q) -> tuple[np.ndarray, np.ndarray]:
        """d_b (N) and d_w (N x M) of a path; the last path's are kept, since the power steps
        and the multistart's screening change the powers only (read-only arrays)."""
        memo = self._dist_memo
        if memo is not None and memo[0].shape == q.shape and np.array_equal(memo[0], q):
            return memo[1], memo[2]
        d_b = models.uav_sq_dist_m2(q, self.bob, self.h_m)
        d_w = models.uav_sq_dist_m2(q[:, None, :], self.points[None], self.h_m)
        d_b.flags.writeable = d_w.flags.writeable = False
        self._dist_memo = (np.array(q, copy=True), d_b, d_w)
        return d_b, d_w

    def rates(self, q, pa, pu) -> dict[str, np.ndarray]:
        """d_b (N), d_w (N x M), R_b, R_e and f = R_b - R_e in nats (not memoized)."""
        d_b, d_w = self.distances(q)
        rb = models.rate_nats(models.bob_sinr(pa, pu, d_b, self.c_ab, self.g0))
        re = models.rate_nats(models.eve_sinr(pa[:, None], pu[:, None], d_w, self.c_aw[None],
                                              self.g0, den=self.eve_den(pu, d_w)))
        return {"d_b": d_b, "d_w": d_w, "rb": rb, "re": re, "f": rb[:, None] - re}

    def eve_den(self, pu, d_w) -> np.ndarray:
        """models.eve_jam_den per (slot, point) for the jamming `pu` and a path's d_w (from
        `distances`, read-only, so the same object means the same values): the last one is
        kept, since the P_a step and its candidates change only P_a (read-only)."""
        memo = self._den_memo
        if memo is not None and memo[0] is d_w and np.array_equal(memo[1], pu):
            return memo[2]
        den = models.eve_jam_den(pu[:, None], d_w, self.g0)
        den.flags.writeable = False
        self._den_memo = (d_w, np.array(pu, copy=True), den)
        return den

    def bob_alpha(self, pu, d_b) -> np.ndarray:
        """Bob's SINR per watt of P_a in each slot (models.bob_gain_per_w)."""
        return models.bob_gain_per_w(pu, d_b, self.c_ab, self.g0)

    def eve_beta(self, pu, d_w) -> np.ndarray:
        """Eve's SINR per watt of P_a per (slot, point) (models.eve_gain_per_w)."""
        # a path's own d_w (read-only, from `distances`) shares the kept denominator; a
        # subset (the idle slots' in `active`) computes its own
        den = None if d_w.flags.writeable else self.eve_den(pu, d_w)
        return models.eve_gain_per_w(pu[:, None], d_w, self.c_aw[None], self.g0, den=den)

    def objective_value(self, q, pa, pu, phase: Phase = Phase.TRUE) -> float:
        """The objective in bits/s/Hz: the true one (Phase.TRUE, with the per-slot
        max(0, .)), or the lower bound that Phase.LOWER_BOUND climbs."""
        if self.objective == Objective.PAPER:
            h_b = self.paper_bob_gain(q, pu)
            return float(models.paper_rate_bits(h_b, pa, self.sc.eve_mean_gain).mean())
        f = self.state(q, pa, pu)["f"]
        if phase is Phase.TRUE:
            s_w = np.maximum(0.0, f).mean(axis=0) / models.LN2
        else:
            s_w = np.where(self.phase1_active(f), f, 0.0).sum(axis=0) / (self.n * models.LN2)
        if self.objective == Objective.WORST:
            return float(s_w.min())
        if self.objective in RISK:
            return self.risk_value(s_w, phase)
        return float(self.weights @ s_w)

    # -- the risk objectives (MODEL.md section 4.1) -----------------------------------------
    def risk_value(self, s_w: np.ndarray, phase: Phase = Phase.TRUE) -> float:
        """`cvar`: CVaR_alpha of the per-point values; `coverage`: the logistic surrogate."""
        if phase is Phase.LOWER_BOUND:
            # Unprotectable points have S = 0 under every plan: 0 is their tight lower bound.
            s_w = np.where(self.impossible, 0.0, s_w)
        if self.objective == Objective.CVAR:
            return risk.cvar_bits(s_w, self.prior_weights, self.sc.alpha)
        return float(self.prior_weights @ risk.coverage_surrogate(s_w, self.sc.s_min))

    def set_step_weights(self, q, pa, pu, phase: Phase) -> None:
        """The weights the `coverage` steps maximize the weighted secrecy with: the slope of
        the logistic surrogate in S at this iterate, times the prior."""
        f = self.state(q, pa, pu)["f"]
        if phase is Phase.TRUE:
            s_w = np.maximum(0.0, f).mean(axis=0) / models.LN2
        else:
            s_w = np.where(self.phase1_active(f), f, 0.0).sum(axis=0) / (self.n * models.LN2)
            s_w = np.where(self.impossible, 0.0, s_w)
        w = self.prior_weights * risk.coverage_surrogate_slope(s_w, self.sc.s_min)
        w = np.where(self.impossible, 0.0, w)  # S is 0 there whatever the step does
        total = w.sum()
        self.weights = w / total if total > 0 else self.prior_weights.copy()

    def phase1_active(self, f: np.ndarray) -> np.ndarray:
        """Phase.LOWER_BOUND: a point with no secure slot takes its best N/20 slots, whose sum
        of R_b - R_e (a lower bound of its S) the steps then push up."""
        act = f > 0
        dead = ~act.any(axis=0)
        if np.any(dead):
            k = max(1, self.n // 20)
            top = np.argpartition(-f[:, dead], k - 1, axis=0)[:k]
            sub = np.zeros((self.n, int(dead.sum())), bool)
            np.put_along_axis(sub, top, True, axis=0)
            act[:, dead] = sub
        return act

    def active(self, st, pa, pu, phase: Phase) -> np.ndarray:
        """Per (slot, point): use f (not 0) as the minorant of max(0, f).

        Both are tight where f = 0; at P_a = 0 we pick f for the points where a little
        power favours Bob (dR_b/dP_a > dR_e/dP_a), so idle slots can come back to life.
        """
        key = ("active", phase)  # once per state: every step and column asks again
        act = st.get(key)
        if act is not None:
            return act
        f = st["f"]
        if phase is Phase.LOWER_BOUND:
            act = self.phase1_active(f)
        else:
            act = f > 0
            idle = pa <= 0
            if np.any(idle):
                ax = self.slot_axis
                alpha = self.bob_alpha(np.compress(idle, pu, ax),
                                       np.compress(idle, st["d_b"], ax))
                beta = self.eve_beta(np.compress(idle, pu, ax), np.compress(idle, st["d_w"], ax))
                act[idle] = alpha[:, None] > beta
        act.flags.writeable = False  # shared by the callers of this state
        st[key] = act
        return act
