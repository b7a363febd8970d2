"""Secrecy figures of a plan over Eve's region, with the consistent model (MODEL.md section 3).

`SecrecyEvaluator` precomputes what does not depend on the UAV (grid points, Alice's gains),
so the monitor can update at hundreds of hertz and `evaluate_plan` can sweep N x M slots by
points in chunks that bound memory.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from . import models, prior, risk
from .errors import PlanFileError
from .planfile import Plan
from .region import RegionGeometry
from .scenario import Scenario

#: Pairs per chunk of the N x M sums: small enough that a chunk's temporaries stay in the
#: core's cache (chunks of 2 M pairs took 3.5x as long: page faults and memory traffic).
_CHUNK_ELEMS = 65_536
#: A bound term is left out where Eve's SINR is this much (relative) above the SINR at which
#: her bound rate reaches Bob's: log2(1 + SINR) then exceeds R_b beyond any rounding (by
#: ~1e-9 / ln(SINR) relative), so the term is 0 to the bit.
_PRUNE_MARGIN = 1e-9
#: The relative slack of the SINR bounds that sort the pairs (metrics._secure_sum): far
#: above the few roundings of a SINR, so a pair is left out only when provably 0.
_BOUND_SLACK = 1e-12


def _field(d: Any, key: str, where: str) -> Any:
    if not isinstance(d, Mapping) or key not in d:
        raise PlanFileError(f"{where}.{key}: missing")
    return d[key]


def _number(d: Any, key: str, where: str) -> float:
    v = _field(d, key, where)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise PlanFileError(f"{where}.{key}: must be a finite number, got {v!r}")
    return float(v)


def _text(d: Any, key: str, where: str) -> str:
    v = _field(d, key, where)
    if not isinstance(v, str):
        raise PlanFileError(f"{where}.{key}: must be a string, got {type(v).__name__}")
    return v


@dataclass(frozen=True)
class CandidateSecrecy:
    """The plan's average secrecy S at one Eve candidate of the scenario."""

    eve_m: tuple[float, float, float]
    secrecy_bps_hz: float

    @classmethod
    def from_dict(cls, d: Any, where: str) -> "CandidateSecrecy":
        e = _field(d, "eve_m", where)
        if not isinstance(e, list) or len(e) != 3:
            raise PlanFileError(f"{where}.eve_m: must be [x, y, z], got {e!r}")
        xyz = tuple(_number(dict(enumerate(e)), i, f"{where}.eve_m") for i in range(3))
        return cls(xyz, _number(d, "secrecy_bps_hz", where))  # type: ignore[arg-type]


@dataclass(frozen=True)
class EvaluationSet:
    """The points the figures are taken over: the evaluation grid, under the prior."""

    points: int
    spacing_m: float
    prior: str
    name: str = "evaluation grid"

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "points": self.points, "spacing_m": self.spacing_m,
                "prior": self.prior}

    @classmethod
    def from_dict(cls, d: Any, where: str) -> "EvaluationSet":
        n = _field(d, "points", where)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise PlanFileError(f"{where}.points: must be a whole number >= 1, got {n!r}")
        return cls(n, _number(d, "spacing_m", where), _text(d, "prior", where),
                   _text(d, "name", where))


@dataclass(frozen=True)
class ExactErgodic:
    """The same figures with exact ergodic rates (not bounds; not comparable with them)."""

    expected_bps_hz: float
    worst_bps_hz: float
    cvar_bps_hz: float
    coverage: float
    bob_rate_mean_bps_hz: float
    note: str = "exact ergodic rates, not bounds; not comparable with the figures above"

    def to_dict(self) -> dict[str, Any]:
        return {"note": self.note, **{k: getattr(self, k) for k in _EXACT_NUMBERS}}

    @classmethod
    def from_dict(cls, d: Any, where: str) -> "ExactErgodic":
        return cls(*(_number(d, k, where) for k in _EXACT_NUMBERS), note=_text(d, "note", where))


_EXACT_NUMBERS = ("expected_bps_hz", "worst_bps_hz", "cvar_bps_hz", "coverage",
                  "bob_rate_mean_bps_hz")
#: The plain numbers of Metrics, in the plan file's order (after objective_bps_hz).
_NUMBERS = ("expected_bps_hz", "worst_bps_hz", "cvar_bps_hz", "coverage", "alpha", "s_min",
            "positive_share", "unprotectable_share", "bob_rate_mean_bps_hz",
            "paper_model_bps_hz")
MODEL_NOTE = "consistent (Bob: Euler lower bound, Eve: Jensen upper bound)"


@dataclass(frozen=True)
class Metrics:
    """What `evaluate_plan` returns: the plan file's `metrics` (MODEL.md section 7).

    Secrecy figures of the plan's per-point average secrecy S over the evaluation grid under
    the prior; `cvar_bps_hz` at `alpha`, `coverage` the share with S >= `s_min`;
    `objective_bps_hz` as `objectives.objective_bps_hz` defines it (None: not known).
    `to_dict()` is the file's JSON, key for key; `from_dict` reads it back (PlanFileError)."""

    objective_bps_hz: float | None
    expected_bps_hz: float
    worst_bps_hz: float
    cvar_bps_hz: float
    coverage: float
    alpha: float
    s_min: float
    positive_share: float
    unprotectable_share: float
    bob_rate_mean_bps_hz: float
    paper_model_bps_hz: float
    at_candidates: tuple[CandidateSecrecy, ...]
    evaluation_set: EvaluationSet
    model: str = MODEL_NOTE
    exact_ergodic: ExactErgodic | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"objective_bps_hz": self.objective_bps_hz,
                               **{k: getattr(self, k) for k in _NUMBERS}}
        out["at_candidates"] = [{"eve_m": list(c.eve_m), "secrecy_bps_hz": c.secrecy_bps_hz}
                                for c in self.at_candidates]
        out["evaluation_set"] = self.evaluation_set.to_dict()
        out["model"] = self.model
        if self.exact_ergodic is not None:
            out["exact_ergodic"] = self.exact_ergodic.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: Any, where: str = "metrics") -> "Metrics":
        """The Metrics of a plan file's `metrics` object; PlanFileError naming the key."""
        if not isinstance(d, Mapping):
            raise PlanFileError(f"{where}: must be an object, got {type(d).__name__}")
        obj = d.get("objective_bps_hz")
        cands = _field(d, "at_candidates", where)
        if not isinstance(cands, list):
            raise PlanFileError(f"{where}.at_candidates: must be a list")
        ex = d.get("exact_ergodic")
        return cls(
            None if obj is None else _number(d, "objective_bps_hz", where),
            *(_number(d, k, where) for k in _NUMBERS),
            at_candidates=tuple(CandidateSecrecy.from_dict(c, f"{where}.at_candidates[{i}]")
                                for i, c in enumerate(cands)),
            evaluation_set=EvaluationSet.from_dict(_field(d, "evaluation_set", where),
                                                   f"{where}.evaluation_set"),
            model=_text(d, "model", where),
            exact_ergodic=None if ex is None else ExactErgodic.from_dict(
                ex, f"{where}.exact_ergodic"))

    def replace(self, **changes: Any) -> "Metrics":
        return dataclasses.replace(self, **changes)


@dataclass
class SlotFigures:
    """The figures of one slot, or their flight averages (what the monitor publishes).

    The secrecy figures are of a per-point secrecy S over the evaluation grid: this slot's,
    or the per-point flight average (as the plan reports them); `secrecy_mean_bps_hz` and
    `positive_share` are under the prior, `cvar_bps_hz` at the scenario's `alpha`,
    `coverage` the share (under the prior) with S >= `s_min`."""

    bob_rate_bps_hz: float
    eve_rate_worst_bps_hz: float
    eve_rate_mean_bps_hz: float
    secrecy_worst_bps_hz: float
    secrecy_mean_bps_hz: float
    positive_share: float
    cvar_bps_hz: float
    coverage: float
    secrecy_at_candidates_bps_hz: np.ndarray


class SecrecyEvaluator:
    """Rates and secrecy for UAV states against a fixed set of Eve points."""

    def __init__(self, sc: Scenario, points_xy_m: np.ndarray | None = None,
                 candidates_xy_m: np.ndarray | None = None) -> None:
        self.sc = sc
        geo = RegionGeometry.of(sc)
        if points_xy_m is None:
            self.points_xy_m = geo.evaluation_grid(sc.eval_grid_spacing_m)
            #: The grid's spacing (the requested one, refined to reach MIN_EVAL_POINTS).
            self.spacing_m: float | None = geo.evaluation_spacing_m(sc.eval_grid_spacing_m)
        else:
            self.points_xy_m = np.asarray(points_xy_m, float)
            self.spacing_m = None
        cand = (np.array([e[:2] for e in sc.eve_candidates_m], float).reshape(-1, 2)
                if candidates_xy_m is None else np.asarray(candidates_xy_m, float).reshape(-1, 2))
        self.candidates_xy_m = cand
        self.channel = ch = models.Channel.of(sc)
        self.alice_xy = np.array(ch.alice_xy_m)
        self.bob_xy = np.array(ch.bob_xy_m)
        self.c_ab = ch.c_ab
        self.c_aw = ch.c_aw(self.points_xy_m)
        self.c_ac = ch.c_aw(cand)
        #: The prior's weight on each point (MODEL.md section 4.1); sums to 1.
        self.weights = prior.weights(sc, self.points_xy_m)

    def adopt(self, sc: Scenario) -> None:
        """Take another scenario with the same physics: its prior, alpha and s_min."""
        if {k: getattr(sc, k) for k in prior.KEYS} != {k: getattr(self.sc, k) for k in prior.KEYS}:
            self.weights = prior.weights(sc, self.points_xy_m)
        self.sc = sc

    def figures(self, rates: tuple[float, float, float], s: np.ndarray,
                s_cand: np.ndarray) -> SlotFigures:
        """SlotFigures of Bob's and Eve's (worst, mean) rates and a per-point secrecy `s`."""
        w, sc = self.weights, self.sc
        return SlotFigures(float(rates[0]), float(rates[1]), float(rates[2]), float(s.min()),
                           risk.weighted_mean(w, s), risk.weighted_mean(w, s > 0),
                           risk.cvar_bits(s, w, sc.alpha), risk.coverage_share(s, w, sc.s_min),
                           s_cand)

    def impossible(self) -> np.ndarray:
        """True at the grid points where no plan can make S positive
        (models.secrecy_impossible)."""
        return models.secrecy_impossible(self.c_aw, self.c_ab,
                                         models.ground_dist_m(self.points_xy_m, self.bob_xy),
                                         self.sc.altitude_m)

    # -- rates ---------------------------------------------------------------------------
    def bob_rate(self, q_xy: np.ndarray, p_a: np.ndarray, p_u: np.ndarray) -> np.ndarray:
        """R_b[n]; a fleet's q_xy (K, N, 2) and p_u (K, N) jam Bob together."""
        if np.ndim(q_xy) == 3:
            return models.rate_bits(models.bob_sinr(p_a, self.fleet_jam_bob(q_xy, p_u), 1.0,
                                                    self.c_ab, 1.0))
        d_b = models.uav_sq_dist_m2(q_xy, self.bob_xy, self.sc.altitude_m)
        return models.rate_bits(models.bob_sinr(p_a, p_u, d_b, self.c_ab, self.sc.gamma0))

    # ---- fleet (MODEL.md section 8) -----------------------------------------------------
    def _altitudes(self, k: int) -> np.ndarray:
        """(K, 1) altitudes of the fleet's vehicles (the scenario's, in order)."""
        fleet = self.sc.fleet
        if len(fleet) != k:
            raise ValueError(f"a fleet state of {k} vehicles, the scenario has {len(fleet)}")
        return np.array([u.altitude_m for u in fleet], float)[:, None]

    def fleet_jam_bob(self, q_xy: np.ndarray, p_u: np.ndarray) -> np.ndarray:
        """J_b[n] of a fleet state q_xy (K, N, 2), p_u (K, N)."""
        q = np.asarray(q_xy, float)
        d = ((q - self.bob_xy) ** 2).sum(axis=-1) + self._altitudes(len(q)) ** 2
        return models.fleet_jamming(p_u, d, self.sc.gamma0)

    def fleet_jam_points(self, q_xy: np.ndarray, p_u: np.ndarray, pts: np.ndarray
                         ) -> np.ndarray:
        """J_w[n] (N, M) of a fleet state at ground points pts (M, 2)."""
        q = np.asarray(q_xy, float)
        h2 = (self._altitudes(len(q)) ** 2)[:, :, None]
        d = ((q[:, :, None, :] - pts[None, None]) ** 2).sum(axis=-1) + h2
        return models.fleet_jamming(np.asarray(p_u, float)[:, :, None], d, self.sc.gamma0)

    def _fleet_secure_sum(self, q, pa, pu, w, rb, pts, caw, rate) -> np.ndarray:
        """_secure_sum for a fleet: the jamming at each point summed over the vehicles."""
        acc = np.zeros(len(pts))
        step = max(1, _CHUNK_ELEMS // max(1, len(pts) * len(q)))
        for i in range(0, q.shape[1], step):
            sl = slice(i, i + step)
            jam = self.fleet_jam_points(q[:, sl], pu[:, sl], pts)
            re = rate(models.eve_sinr(pa[sl, None], jam, 1.0, caw[None], 1.0))
            acc += w[sl] @ models.secrecy_bits(rb[sl, None], re)
        return acc

    def fleet_paper_bob_gain(self, q_xy: np.ndarray, p_u: np.ndarray) -> np.ndarray:
        """The paper's h_b[n] with the fleet's jamming at Bob."""
        return models.paper_bob_gain(self.fleet_jam_bob(q_xy, p_u), 1.0, self.c_ab, 1.0)
    # ---- end fleet ----------------------------------------------------------------------

    def eve_rate(self, q_xy: np.ndarray, p_a: np.ndarray, p_u: np.ndarray,
                 points_xy: np.ndarray, c_aw: np.ndarray) -> np.ndarray:
        """R_e[n](w), shape (len(q), len(points))."""
        q = np.atleast_2d(q_xy)
        d_w = models.uav_sq_dist_m2(q[:, None, :], points_xy[None, :, :], self.sc.altitude_m)
        sinr = models.eve_sinr(np.atleast_1d(p_a)[:, None], np.atleast_1d(p_u)[:, None],
                               d_w, c_aw[None, :], self.sc.gamma0)
        return models.rate_bits(sinr)

    def slot(self, q_xy: np.ndarray, p_a_w: float, p_u_w: float) -> tuple[SlotFigures, np.ndarray]:
        """Figures for one UAV state, and the per-point secrecy (for flight averages)."""
        q = np.asarray(q_xy, float).reshape(1, 2)
        pa, pu = np.array([p_a_w], float), np.array([p_u_w], float)
        rb = float(self.bob_rate(q, pa, pu)[0])
        re = self.eve_rate(q, pa, pu, self.points_xy_m, self.c_aw)[0]
        s = models.secrecy_bits(rb, re)
        re_c = self.eve_rate(q, pa, pu, self.candidates_xy_m, self.c_ac)[0]
        sc_c = models.secrecy_bits(rb, re_c)
        rates = (rb, float(re.max()), risk.weighted_mean(self.weights, re))
        return self.figures(rates, s, sc_c), s

    def secrecy_per_point(self, q_xy: np.ndarray, p_a: np.ndarray, p_u: np.ndarray,
                          points_xy: np.ndarray | None = None, c_aw: np.ndarray | None = None,
                          weights: np.ndarray | None = None) -> np.ndarray:
        """S(w) = (1/N) sum_n max(0, R_b[n] - R_e[n](w)) for every point w; `weights[n]`
        counts how many slots state n stands for (see `distinct_states`)."""
        pts = self.points_xy_m if points_xy is None else points_xy
        caw = self.c_aw if c_aw is None else c_aw
        if np.ndim(q_xy) == 3:  # a fleet: q_xy (K, N, 2), p_u (K, N)
            q, pa, pu = np.asarray(q_xy, float), np.atleast_1d(p_a), np.asarray(p_u, float)
            w = np.ones(q.shape[1]) if weights is None else np.asarray(weights, float)
            rb = self.bob_rate(q, pa, pu)
            return self._fleet_secure_sum(q, pa, pu, w, rb, pts, caw, models.rate_bits) / w.sum()
        q, pa, pu = np.atleast_2d(q_xy), np.atleast_1d(p_a), np.atleast_1d(p_u)
        w = np.ones(len(q)) if weights is None else np.asarray(weights, float)
        rb = self.bob_rate(q, pa, pu)
        (acc,) = self._secure_sum(q, pa, pu, w, pts, caw, ((rb, False),))
        return acc / w.sum()

    def exact_secrecy_per_point(self, q_xy: np.ndarray, p_a: np.ndarray, p_u: np.ndarray,
                                weights: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Same average with exact ergodic rates (not a bound); also Bob's mean exact rate."""
        s_x, rb_x, _ = self.both_secrecy_per_point(q_xy, p_a, p_u, weights, bound=False)
        return s_x, rb_x

    def both_secrecy_per_point(self, q_xy: np.ndarray, p_a: np.ndarray, p_u: np.ndarray,
                               weights: np.ndarray | None = None, bound: bool = True
                               ) -> tuple[np.ndarray, float, np.ndarray | None]:
        """`exact_secrecy_per_point` and (with `bound`) `secrecy_per_point` on the grid in
        one pass: the distances and SINRs are computed once for both rates.
        Returns (exact S(w), Bob's mean exact rate, bound S(w) or None)."""
        if np.ndim(q_xy) == 3:  # a fleet: q_xy (K, N, 2), p_u (K, N)
            q, pa, pu = np.asarray(q_xy, float), np.atleast_1d(p_a), np.asarray(p_u, float)
            w = np.ones(q.shape[1]) if weights is None else np.asarray(weights, float)
            rb = models.exact_bob_rate_bits(pa, self.fleet_jam_bob(q, pu), 1.0, self.c_ab, 1.0)
            acc = self._fleet_secure_sum(q, pa, pu, w, rb, self.points_xy_m, self.c_aw,
                                         models.ergodic_rate_bits)
            s_b = self.secrecy_per_point(q, pa, pu, weights=w) if bound else None
            return acc / w.sum(), float(w @ rb / w.sum()), s_b
        q, pa, pu = np.atleast_2d(q_xy), np.atleast_1d(p_a), np.atleast_1d(p_u)
        w = np.ones(len(q)) if weights is None else np.asarray(weights, float)
        d_b = models.uav_sq_dist_m2(q, self.bob_xy, self.sc.altitude_m)
        rb_x = models.exact_bob_rate_bits(pa, pu, d_b, self.c_ab, self.sc.gamma0)
        rates = ((rb_x, True),) + (((self.bob_rate(q, pa, pu), False),) if bound else ())
        accs = self._secure_sum(q, pa, pu, w, self.points_xy_m, self.c_aw, rates)
        return (accs[0] / w.sum(), float(w @ rb_x / w.sum()),
                accs[1] / w.sum() if bound else None)

    def _secure_sum(self, q, pa, pu, w, pts, caw, rates) -> list[np.ndarray]:
        """For each (rb, exact) of `rates`: sum_n w[n] max(0, rb[n] - R_e[n](w)) for every
        point w, R_e the exact ergodic rate (`exact`: only where SINR_e[n](w) is below
        models.exact_rate_reached_sinr(rb[n]); from there on the term is 0) or the bound
        log2(1 + SINR_e). One distance and SINR block per chunk of slots for all.

        Pairs whose every term is provably 0 are not computed: SINR_e[n](w) is at least its
        value at the least distance D = H^2 (and at most P_a c_aw), both increasing in c_aw,
        so with the points sorted by c_aw (largest first) the pairs at or above every
        entry's zero SINR are a prefix of each slot's points, and the pairs whose exact rate
        must be computed (below the skip SINR) a suffix that needs no mask."""
        m = len(pts)
        accs = [np.zeros(m) for _ in rates]
        if m == 0 or len(q) == 0:
            return accs
        h_m, g0 = self.sc.altitude_m, self.sc.gamma0
        perm = np.argsort(-caw, kind="stable")
        pts_s, caw_s = pts[perm], caw[perm]
        neg_caw = -caw_s  # ascending, for searchsorted
        ones = np.ones(1)
        # the SINR per watt of P_a c_aw at the least distance, and at no jamming: its bounds
        lo_gain = models.eve_sinr(ones, pu, h_m ** 2, ones, g0)
        live = pa > 0

        def prefix(sinr_thr, gain, margin, undefined):
            """Per slot, how many sorted points have c_aw >= sinr_thr / (P_a gain) x margin
            (`undefined` where that is 0/0); every point for a silent slot."""
            with np.errstate(divide="ignore", invalid="ignore"):
                c_thr = sinr_thr / (pa * gain) * margin
            k = np.searchsorted(neg_caw, -c_thr, side="right")
            return np.where(live, np.where(np.isnan(c_thr), undefined, k), m)

        zero_from, k_zero, k_low = [], [], []
        for rb, exact in rates:
            thr = (models.exact_rate_reached_sinr(rb) if exact
                   else models.rate_reached_sinr(rb) * (1.0 + _PRUNE_MARGIN))
            zero_from.append(thr)
            k_zero.append(prefix(thr, lo_gain, 1.0 + _BOUND_SLACK, 0))  # before it: >= thr
            # from here on every pair is < thr (exact entries: no mask needed)
            k_low.append(prefix(thr, ones, 1.0 - _BOUND_SLACK, m) if exact else None)
        k_all = np.minimum.reduce(k_zero)
        order = np.argsort(-k_all, kind="stable")
        order = order[k_all[order] < m]  # a slot all of whose pairs are 0 adds nothing
        i = 0
        while i < len(order):
            j = min(len(order), i + max(1, _CHUNK_ELEMS // (m - k_all[order[i]])))
            while j - i > 1 and (j - i) * (m - k_all[order[j - 1]]) > 2 * _CHUNK_ELEMS:
                j = i + max(1, (j - i) // 2)
            rows = order[i:j]
            i = j
            k = int(k_all[rows].min())
            d_w = models.uav_sq_dist_m2(q[rows, None, :], pts_s[None, k:], h_m)
            sinr = models.eve_sinr(pa[rows, None], pu[rows, None], d_w, caw_s[None, k:], g0)
            wr = w[rows]
            for acc, (rb, exact), thr, kz, kl in zip(accs, rates, zero_from, k_zero, k_low):
                ka = int(kz[rows].min())
                rbr = rb[rows, None]
                if not exact:
                    acc[ka:] += wr @ models.secrecy_bits(
                        rbr, models.rate_bits(sinr[:, ka - k:]))
                    continue
                kb = max(ka, int(kl[rows].max()))  # from kb on every pair is below thr
                if kb > ka:  # the exact rate costs ~10 bound rates: only where it may count
                    blk = sinr[:, ka - k:kb - k]
                    low = blk < thr[rows, None]
                    s = np.zeros_like(blk)
                    s[low] = models.secrecy_bits(np.broadcast_to(rbr, blk.shape)[low],
                                                 models.ergodic_rate_bits(blk[low]))
                    acc[ka:kb] += wr @ s
                if kb < m:
                    acc[kb:] += wr @ models.secrecy_bits(
                        rbr, models.ergodic_rate_bits(sinr[:, kb - k:]))
        out = []
        for acc in accs:
            a = np.empty(m)
            a[perm] = acc
            out.append(a)
        return out


def distinct_states(q_xy: np.ndarray, p_a: np.ndarray, p_u: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The distinct (q, P_a, P_u) of a plan and how many slots have each, in O(N log N):
    a hovering UAV repeats its state, and the N x M sums need each state only once."""
    x = np.column_stack([np.asarray(q_xy, float).reshape(-1, 2), np.asarray(p_a, float),
                         np.asarray(p_u, float)])
    # Runs of equal consecutive slots first (O(N): a hover is one run), then a lexsort of
    # the runs; np.unique(axis=0) sorts byte strings, 5x slower at 1e6 rows.
    starts = np.flatnonzero(np.r_[True, np.any(x[1:] != x[:-1], axis=1)])
    runs, run_len = x[starts], np.diff(np.r_[starts, len(x)])
    order = np.lexsort(runs.T[::-1])
    runs, run_len = runs[order], run_len[order]
    first = np.flatnonzero(np.r_[True, np.any(runs[1:] != runs[:-1], axis=1)])
    u, counts = runs[first], np.add.reduceat(run_len, first)
    return u[:, :2], u[:, 2], u[:, 3], counts.astype(float)


class RunningSecrecy:
    """Flight averages so far; after the last slot they equal `evaluate_plan`'s numbers."""

    def __init__(self, evaluator: SecrecyEvaluator) -> None:
        self.ev = evaluator
        self.reset()

    def reset(self) -> None:
        m = len(self.ev.points_xy_m)
        self.n = 0
        self.sum_point = np.zeros(m)
        self.sum_cand = np.zeros(len(self.ev.candidates_xy_m))
        #: Sums of Bob's rate and Eve's worst and mean rates (the rate figures average over
        #: slots; the secrecy figures come from the per-point averages).
        self.sum_rates = np.zeros(3)

    def add(self, q_xy: np.ndarray, p_a_w: float, p_u_w: float) -> tuple[SlotFigures, SlotFigures]:
        """Add one slot; return (this slot's figures, flight-average figures)."""
        fig, s = self.ev.slot(q_xy, p_a_w, p_u_w)
        self.n += 1
        self.sum_point += s
        self.sum_cand += fig.secrecy_at_candidates_bps_hz
        self.sum_rates += [fig.bob_rate_bps_hz, fig.eve_rate_worst_bps_hz,
                           fig.eve_rate_mean_bps_hz]
        avg = self.ev.figures(tuple(self.sum_rates / self.n), self.sum_point / self.n,
                              self.sum_cand / self.n)
        return fig, avg


def evaluate_plan(plan: Plan, *, exact: bool = True) -> Metrics:
    """The plan file's `metrics` (MODEL.md section 7), on the evaluation grid."""
    sc = plan.scenario
    ev = SecrecyEvaluator(sc)
    q, pa, pu = plan.q_xy_m, plan.source_power_w, plan.jam_power_w
    if plan.k > 1:  # a fleet (MODEL.md section 8): every slot is its own state
        uq, upa, upu, count = q, pa, pu, np.ones(plan.n_slots)
        h_b = ev.fleet_paper_bob_gain(q, pu)
    else:
        uq, upa, upu, count = distinct_states(q, pa, pu)
        # c_ab = gamma0 d_ab^-psi is also the paper's h_b numerator (it has no Euler factor).
        h_b = models.paper_bob_gain(pu, models.uav_sq_dist_m2(q, ev.bob_xy, sc.altitude_m),
                                    ev.c_ab, sc.gamma0)
    if exact:  # one pass for both rates
        s_x, rb_x, s = ev.both_secrecy_per_point(uq, upa, upu, weights=count)
    else:
        s = ev.secrecy_per_point(uq, upa, upu, weights=count)
    s_c = ev.secrecy_per_point(uq, upa, upu, ev.candidates_xy_m, ev.c_ac, weights=count)
    rb = ev.bob_rate(q, pa, pu)
    exact_ergodic = None
    if exact:
        exact_ergodic = ExactErgodic(
            expected_bps_hz=risk.weighted_mean(ev.weights, s_x), worst_bps_hz=float(s_x.min()),
            cvar_bps_hz=risk.cvar_bits(s_x, ev.weights, sc.alpha),
            coverage=risk.coverage_share(s_x, ev.weights, sc.s_min), bob_rate_mean_bps_hz=rb_x)
    objective = plan.metrics.get("objective_bps_hz") if plan.metrics else None
    return Metrics(
        objective_bps_hz=objective,
        expected_bps_hz=risk.weighted_mean(ev.weights, s),
        worst_bps_hz=float(s.min()),
        cvar_bps_hz=risk.cvar_bits(s, ev.weights, sc.alpha),
        coverage=risk.coverage_share(s, ev.weights, sc.s_min),
        alpha=sc.alpha, s_min=sc.s_min,
        positive_share=risk.weighted_mean(ev.weights, s > 0),
        unprotectable_share=risk.weighted_mean(ev.weights, ev.impossible()),
        bob_rate_mean_bps_hz=float(rb.mean()),
        paper_model_bps_hz=float(models.paper_rate_bits(h_b, pa, sc.eve_mean_gain).mean()),
        at_candidates=tuple(CandidateSecrecy((float(c[0]), float(c[1]), 0.0), float(v))
                            for c, v in zip(ev.candidates_xy_m, s_c)),
        evaluation_set=EvaluationSet(points=int(len(ev.points_xy_m)),
                                     spacing_m=float(ev.spacing_m), prior=prior.describe(sc)),
        exact_ergodic=exact_ergodic)
