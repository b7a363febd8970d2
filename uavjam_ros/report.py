"""docs/RESULTS.md: each claim of the paper's abstract and Section V against our measurements.

Every claim gets a verdict (`confirmed`, `contradicted`, `not testable`), the numbers behind
it, which model and point set they come from, and how they were measured. The numbers are
computed here from the same sweep directory the figures were drawn from.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from . import geometry, models
from .baselines import straight_path
from .figures import FigureOut, SweepData, _eve_label, own_measure
from .metrics import SecrecyEvaluator
from .objectives import Objective
from .planfile import atomic_write_text, check_constraints
from .prior import describe
from .region import RegionGeometry
from .errors import UsageError
from .sweep import read_runs

#: The solved methods of the headline group that the report compares with the baselines.
_HEADLINE_SOLVED = (Objective.EXPECTED, Objective.WORST, Objective.KNOWN, Objective.PAPER)

CONFIRMED, CONTRADICTED, UNTESTABLE = "confirmed", "contradicted", "not testable"
GRID = "consistent model, evaluation grid"


@dataclass
class Claim:
    ident: str
    where: str               # abstract / Section V / MODEL.md
    text: str                # the paper's claim, paraphrased
    verdict: str
    evidence: str            # the numbers
    how: str                 # how they were measured
    figure: str = ""


def g(x: Any, digits: int = 4) -> str:
    """A number for the text (None -> 'n/a')."""
    if x is None:
        return "n/a"
    x = float(x)
    if x == 0:
        return "0"
    if not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}"


def _spearman(x: Sequence[float], y: Sequence[float]) -> float | None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 3 or np.all(y == y[0]) or np.all(x == x[0]):
        return None
    rx = np.argsort(np.argsort(x)).astype(float)
    ry = np.argsort(np.argsort(y)).astype(float)
    return float(np.corrcoef(rx, ry)[0, 1])


def _r2(x: np.ndarray, y: np.ndarray) -> float | None:
    if len(x) < 3 or np.allclose(y, y[0]):
        return None
    A = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    return float(1 - np.sum(res ** 2) / np.sum((y - y.mean()) ** 2))


def _series(d: SweepData, group: str, method: str, col: str, metric: str = "expected_bps_hz"):
    rs = [r for r in d.group(group, method) if r[metric] is not None and r[col] is not None]
    rs.sort(key=lambda r: r[col])
    return np.array([r[col] for r in rs], float), np.array([r[metric] for r in rs], float)


def _pairs(xs, ys, unit: str, digits: int = 4) -> str:
    return ", ".join(f"{g(x)} {unit}: {g(y, digits)}" for x, y in zip(xs, ys))


# ---- the claims ---------------------------------------------------------------------------------
def claim_beats_straight(d: SweepData) -> Claim:
    text = ("The optimized flight path gives a better secrecy rate than the direct (straight) "
            "flight path; Straight performs the worst (Fig. 3).")
    how = ("Every optimized plan against the baselines at the same inputs, each on the measure "
           "it was optimized for: `expected` on the mean over E, `worst` on the minimum over E "
           "(" + GRID + "), `known` for candidate i on the secrecy at i, `paper` on the paper "
           "model. Baselines: `straight` (q0 to qf, constant powers) and `hover` for candidate i "
           "(straight to above Eve, hover, on to qf: what the paper calls Straight). Headline "
           "point and every flight time of the `flight_time` group.")
    parts, wins, total, ties = [], 0, 0, 0
    for grp, axis in (("headline", None), ("flight_time", "flight_time_s")):
        st_rows = {r[axis] if axis else None: r for r in d.group(grp, Objective.STRAIGHT)}
        hv_rows = {(r[axis] if axis else None, r["eve_index"]): r
                   for r in d.group(grp, Objective.HOVER)}
        for r in d.group(grp):
            if r["method"] not in _HEADLINE_SOLVED:
                continue
            col, what = own_measure(r)
            x = r[axis] if axis else None
            bases = []
            if x in st_rows:
                bases.append((Objective.STRAIGHT.value, st_rows[x]))
            if r["method"] == Objective.KNOWN and (x, r["eve_index"]) in hv_rows:
                bases.append((f"hover Eve {r['eve_index']}", hv_rows[(x, r["eve_index"])]))
            for bname, b in bases:
                if r[col] is None or b[col] is None:
                    continue
                if r[col] == 0 and b[col] == 0:
                    ties += 1  # both zero: nothing to compare (not counted)
                    continue
                total += 1
                wins += r[col] > b[col]
                if r[col] <= b[col]:
                    where = "headline" if axis is None else f"T = {g(x)} s"
                    eve = '' if r['eve_index'] is None else ' Eve ' + str(r['eve_index'])
                    parts.append(f"{where}: {r['method']}{eve} "
                                 f"{g(r[col])} <= {bname} {g(b[col])} ({what})")
    if total == 0:
        return Claim("beats-straight", "abstract, Fig. 3", text, UNTESTABLE,
                     "the sweep has no optimized and baseline plans at the same inputs", how,
                     "fig03")
    ex = d.one("headline", Objective.EXPECTED)
    st = d.one("headline", Objective.STRAIGHT)
    head = ""
    if ex and st:
        ratio = (g(ex['expected_bps_hz'] / st['expected_bps_hz'], 3) if st['expected_bps_hz']
                 else 'inf')
        head = (f"Headline: `expected` {g(ex['expected_bps_hz'])} vs straight "
                f"{g(st['expected_bps_hz'])} bits/s/Hz expected over E ({ratio}x). ")
    verdict = CONFIRMED if wins == total else CONTRADICTED
    ev = (head + f"Optimized above the baseline in {wins} of {total} comparisons"
          + (f"; {ties} more where both are exactly 0 are not counted" if ties else "")
          + (": exceptions: " + "; ".join(parts) if parts else "")
          + ".")
    return Claim("beats-straight", "abstract, Fig. 3", text, verdict, ev, how, "fig03")


def claim_comparable_known(d: SweepData) -> Claim:
    text = ("Even with Eve's location unknown, the secrecy rate is comparable to that when "
            "Eve's location is known (ProW versus JT&P).")
    how = ("At each Eve candidate i of the headline point: secrecy against Eve at i of the "
           "unknown-Eve plan (`expected`, and `worst` if present) versus the plan optimized "
           "for a known Eve at i (`known`), both with the " + GRID.split(",")[0] + " at that "
           "single point. 'Comparable' is read as a ratio of at least 0.5.")
    exp = d.one("headline", Objective.EXPECTED)
    ks = [r for r in d.group("headline", Objective.KNOWN)]
    if not exp or not ks:
        return Claim("comparable-known", "abstract, Fig. 3", text, UNTESTABLE,
                     "no headline `expected` and `known` plans", how, "fig03")
    parts, ratios, loose = [], [], []
    for k in sorted(ks, key=lambda r: r["eve_index"]):
        i = k["eve_index"]
        col = f"secrecy_at_eve{i}_bps_hz"
        a, b = exp[col], k[col]
        if a == 0 and b == 0:
            parts.append(f"Eve {i} ({g(k['eve_x_m'])}, {g(k['eve_y_m'])}): 0 for both plans")
            loose.append(f"Eve {i}: known {g(b)}")
            continue
        ratio = (a / b) if b else math.inf
        ratios.append(ratio)
        loose.append(f"Eve {i}: known {g(b)}")
        w = d.one("headline", Objective.WORST)
        wtxt = f", worst-case plan {g(w[col])}" if w and w[col] is not None else ""
        conv = "" if k["converged"] else f" (known solve not converged: {k['message']})"
        parts.append(f"Eve {i} ({g(k['eve_x_m'])}, {g(k['eve_y_m'])}): expected plan {g(a)}"
                     f"{wtxt}, known-Eve plan {g(b)} bits/s/Hz, ratio {g(ratio, 3)}{conv}")
    ok = all(r >= 0.5 for r in ratios)
    ev = ("Same Eve position: " + "; ".join(parts) + ". The paper's own plot instead sets the "
          f"unknown-Eve plan's average over the whole region ({g(exp['expected_bps_hz'])} "
          "bits/s/Hz, expected over E) beside the known-Eve values at their points ("
          + ", ".join(loose) + "); that compares different quantities, so the verdict uses the "
          "same-position comparison.")
    return Claim("comparable-known", "abstract, Fig. 3", text, CONFIRMED if ok else CONTRADICTED,
                 ev, how, "fig03")


def claim_proximity_alice(d: SweepData) -> Claim:
    text = ("The average secrecy rate with the unknown Eve location varies with Eve's "
            "proximity to the transmitter (Alice).")
    how = ("S(w) of the headline `expected` plan at every point w of the evaluation grid "
           "(" + GRID + "), against |w - w_a|: Spearman rank correlation and the mean of S "
           "in distance bands.")
    r = d.one("headline", Objective.EXPECTED)
    if not r:
        return Claim("proximity-alice", "abstract", text, UNTESTABLE, "no headline `expected` "
                     "plan",
                     how, "fig10")
    p = d.plan(r)
    ev = SecrecyEvaluator(p.scenario)
    s = ev.secrecy_per_point(p.q_xy_m, p.source_power_w, p.jam_power_w)
    dist = geometry.ground_dist_m(ev.points_xy_m, p.scenario.alice_m[:2])
    rho = _spearman(dist, s)
    edges = [0, 100, 200, 300, 400, 500, 1e9]
    bands = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (dist >= lo) & (dist < hi)
        if m.any():
            bands.append(f"{lo:g}-{'' if hi > 1e8 else f'{hi:g}'} m: {g(s[m].mean())}")
    verdict = CONFIRMED if rho is not None and abs(rho) >= 0.3 else CONTRADICTED
    ev_txt = (f"Spearman rho(S, distance to Alice) = {g(rho, 3)} over {len(s)} grid points; "
              f"mean S by distance from Alice: {'; '.join(bands)} bits/s/Hz. Secrecy "
              f"{'grows' if (rho or 0) > 0 else 'falls'} as Eve is farther from Alice.")
    return Claim("proximity-alice", "abstract, Fig. 10", text, verdict, ev_txt, how, "fig10")


def claim_ye_stabilizes(d: SweepData) -> Claim:
    text = ("Due to the UAV's jamming, the average secrecy rate stabilizes even as Eve's average "
            "received envelope power y_e increases (Fig. 5: it decreases, then the decrease "
            "becomes negligible).")
    how = ("`eve_gain` group: the paper's model (P1) value `paper_model_bps_hz` of the plan "
           "optimized with the `paper` objective, versus y_e. 'Stabilizes' is read as levelling "
           "off at a positive floor: the last step changes the rate by less than 10 % of its "
           "value. (In absolute terms any rate that tends to 0 has steps that become small; "
           "both numbers are given.) The consistent model has no y_e (Eve's gain follows from "
           "her position), so there it cannot be tested.")
    xs, ys = _series(d, "eve_gain", Objective.PAPER, "eve_mean_gain_db", "paper_model_bps_hz")
    if len(xs) < 3:
        return Claim("ye-stabilizes", "abstract, Fig. 5", text, UNTESTABLE,
                     "fewer than three y_e values with a `paper` plan", how, "fig05")
    steps = np.diff(ys)
    rel_last = abs(steps[-1]) / ys[-2] if ys[-2] else None
    floor = rel_last is not None and rel_last < 0.1
    pu = [r["jam_power_max_w"] for r in d.group("eve_gain", Objective.PAPER)]
    slope = None
    if np.all(ys > 0) and len(xs) >= 2:
        slope = float(np.polyfit(xs / 10.0, np.log10(ys), 1)[0])
    verdict = CONFIRMED if floor else CONTRADICTED
    ev = (f"paper model, `paper` plans: {_pairs(xs, ys, 'dB')} bits/s/Hz; first step "
          f"{g(steps[0])}, last step {g(steps[-1])} (absolute steps shrink), but the last step "
          f"is {g(None if rel_last is None else 100 * rel_last, 3)} % of the rate"
          + (f", and the rate falls by a factor 10^{g(-slope, 3)} per 10 dB of y_e"
             if slope is not None else "")
          + ": it tends to 0 and does not level off. These plans jam with at most "
          f"{g(max(pu) if pu else None)} W, so nothing here is due to jamming (see the MODEL.md "
          "section 5 finding below).")
    return Claim("ye-stabilizes", "abstract, Fig. 5", text, verdict, ev, how, "fig05")


def claim_flight_time(d: SweepData) -> Claim:
    text = ("The secrecy rate improves with a longer UAV flight time (Figs. 3 and 5; the "
            "conclusion names flight duration among the main parameters).")
    how = "`flight_time` group: `expected_bps_hz` (" + GRID + ") of the `expected` plans versus T."
    xs, ys = _series(d, "flight_time", Objective.EXPECTED, "flight_time_s")
    if len(xs) < 2:
        return Claim("flight-time", "Section V", text, UNTESTABLE, "fewer than two flight times",
                     how, "fig03")
    rho = _spearman(xs, ys)
    inc = bool(np.all(np.diff(ys) > 0))
    rel = (ys[-1] - ys[0]) / ys[0] if ys[0] else None
    verdict = CONFIRMED if inc else CONTRADICTED
    ev = (f"expected plans: {_pairs(xs, ys, 's')} bits/s/Hz; change over the range "
          f"{g(None if rel is None else 100 * rel, 3)} %; Spearman {g(rho, 3)}.")
    return Claim("flight-time", "Section V, Fig. 3", text, verdict, ev, how, "fig03")


def _rel_spread(ys: np.ndarray) -> float | None:
    return float((ys.max() - ys.min()) / ys.mean()) if len(ys) and ys.mean() else None


def claim_altitude_vs_time(d: SweepData) -> Claim:
    text = ("Flying higher has a minimal impact on the average secrecy rate compared with "
            "flying longer.")
    how = ("Relative spread (max - min) / mean of `expected_bps_hz` (" + GRID + ") of the "
           "`expected` plans over the feasible altitudes of the `altitude` group and over the "
           "flight times of the `flight_time` group (each group at its own slot length).")
    xa, ya = _series(d, "altitude", Objective.EXPECTED, "altitude_m")
    xt, yt = _series(d, "flight_time", Objective.EXPECTED, "flight_time_s")
    if len(ya) < 2 or len(yt) < 2:
        return Claim("altitude-vs-time", "Section V, Fig. 6", text, UNTESTABLE,
                     "altitude or flight-time group missing", how, "fig06")
    sa, st = _rel_spread(ya), _rel_spread(yt)
    verdict = CONFIRMED if sa is not None and st is not None and sa < st else CONTRADICTED
    ev = (f"altitude {g(xa.min())}-{g(xa.max())} m: spread {g(100 * sa, 3)} %; flight time "
          f"{g(xt.min())}-{g(xt.max())} s: spread {g(100 * st, 3)} %.")
    return Claim("altitude-vs-time", "Section V, Fig. 6", text, verdict, ev, how, "fig06")


def claim_altitude_increases(d: SweepData) -> Claim:
    text = "The average secrecy rate increases with the UAV altitude (Fig. 6)."
    how = "`altitude` group: `expected_bps_hz` (" + GRID + ") of the `expected` plans versus H."
    xs, ys = _series(d, "altitude", Objective.EXPECTED, "altitude_m")
    if len(xs) < 2:
        return Claim("altitude-increases", "Section V, Fig. 6", text, UNTESTABLE,
                     "fewer than two feasible altitudes", how, "fig06")
    inc = bool(np.all(np.diff(ys) > 0))
    dec = bool(np.all(np.diff(ys) < 0))
    verdict = CONFIRMED if inc else CONTRADICTED
    shape = "increases" if inc else ("decreases" if dec else "is not monotone")
    ev = (f"expected plans: {_pairs(xs, ys, 'm')} bits/s/Hz: secrecy {shape} with altitude; "
          f"Spearman {g(_spearman(xs, ys), 3)}.")
    return Claim("altitude-increases", "Section V, Fig. 6", text, verdict, ev, how, "fig06")


def claim_altitude_infeasible(d: SweepData) -> Claim:
    text = "For large altitudes the trajectory problem (P4) becomes infeasible."
    how = ("`altitude` group: points whose inputs fail the scenario checks (MODEL.md "
           "section 1) or whose solve failed.")
    rows = d.group("altitude", status=None)
    if not rows:
        return Claim("altitude-infeasible", "Section V, Fig. 6", text, UNTESTABLE,
                     "no altitude group", how, "fig06")
    ok = sorted({r["altitude_m"] for r in rows if r["status"] == "ok"})
    bad = sorted({r["altitude_m"] for r in rows if r["status"] != "ok"})
    if not bad:
        return Claim("altitude-infeasible", "Section V, Fig. 6", text, CONTRADICTED,
                     f"every altitude swept ({', '.join(g(a) for a in ok)} m) gave a feasible "
                     "plan",
                     how, "fig06")
    msgs = sorted({r["message"] for r in rows if r["status"] != "ok"})
    ev = (f"feasible: {', '.join(g(a) for a in ok)} m; infeasible: "
          f"{', '.join(g(a) for a in bad)} m"
          f" ({'; '.join(m[:160] for m in msgs[:2])}). The reason is geometric: with 3-D "
          f"distances in the ellipse constraint, the fixed start/end points at altitude H leave "
          f"the ellipse |q - w_a| + |q - w_b| <= 2a once H is large enough, so no trajectory "
          f"exists (not a failure of the solver).")
    return Claim("altitude-infeasible", "Section V, Fig. 6", text, CONFIRMED, ev, how, "fig06")


def _log_fit(xs, ys) -> tuple[float | None, float | None]:
    xs = np.asarray(xs, float)
    if len(xs) < 3 or np.any(xs <= 0):
        return None, None
    return _r2(np.log(xs), ys), _r2(xs, ys)


def claim_speed_snr(d: SweepData) -> list[Claim]:
    how_s = ("`speed` group and `beta0` group: `expected_bps_hz` (" + GRID + ") of the "
             "`expected` plans. 'Logarithmic' is tested by comparing R^2 of a fit "
             "a + b ln(x) with R^2 of a straight line a + b x (x = V in m/s; x = beta0 in dB, "
             "the unit the paper plots); the rate of increase by the relative gain over each "
             "swept range and per doubling of V (or per 3 dB of beta0).")
    xv, yv = _series(d, "speed", Objective.EXPECTED, "max_speed_mps")
    xb, yb = _series(d, "beta0", Objective.EXPECTED, "beta0_db")
    out = []
    text1 = ("Increasing the UAV speed increases the average secrecy rate, along a logarithmic "
             "path (Fig. 7).")
    text2 = ("Increasing the ground nodes' SNR increases the average secrecy rate, along a "
             "logarithmic path (Fig. 8).")
    for ident, text, xs, ys, unit, fig in (("speed", text1, xv, yv, "m/s", "fig07"),
                                           ("snr", text2, xb, yb, "dB", "fig08")):
        if len(xs) < 3:
            out.append(Claim(ident, "Section V", text, UNTESTABLE, "fewer than three values",
                             how_s, fig))
            continue
        inc = bool(np.all(np.diff(ys) > 0))
        r2log, r2lin = _log_fit(xs, ys)
        shape = (f"R^2 log fit {g(r2log, 3)} vs linear fit {g(r2lin, 3)}"
                 if r2log is not None else "no fit")
        logish = r2log is not None and r2lin is not None and r2log >= r2lin
        verdict = CONFIRMED if inc and logish else CONTRADICTED
        ev = (f"expected plans: {_pairs(xs, ys, unit)} bits/s/Hz; "
              f"{'increasing' if inc else 'not increasing'} at every step; {shape}. "
              f"The increase is {'confirmed' if inc else 'not confirmed'}; the logarithmic "
              "shape is " + ("confirmed (the log fit is at least as good)" if logish
                             else "not (a straight line fits better over this range)") + ".")
        out.append(Claim(ident, "Section V, " + ("Fig. 7" if ident == "speed" else "Fig. 8"), text,
                         verdict, ev, how_s, fig))
    text3 = "The rate of increase is higher with the UAV speed than with the SNR."
    if len(xv) >= 2 and len(yb) >= 2 and yv[0] and yb[0]:
        gv = (yv[-1] - yv[0]) / yv[0]
        gb = (yb[-1] - yb[0]) / yb[0]
        per_dbl = gv / math.log2(xv[-1] / xv[0]) if xv[-1] > xv[0] > 0 else None
        per_3db = gb / ((xb[-1] - xb[0]) / 3.0) if xb[-1] > xb[0] else None
        verdict = (CONFIRMED if per_dbl is not None and per_3db is not None and per_dbl > per_3db
                   else CONTRADICTED)
        ev = (f"speed {g(xv[0])}-{g(xv[-1])} m/s: {g(100 * gv, 3)} % in all, "
              f"{g(None if per_dbl is None else 100 * per_dbl, 3)} % per doubling of V; beta0 "
              f"{g(xb[0])}-{g(xb[-1])} dB: {g(100 * gb, 3)} % in all, "
              f"{g(None if per_3db is None else 100 * per_3db, 3)} % per 3 dB (a doubling of "
              f"gamma0). Compared per doubling of the physical quantity.")
        out.append(Claim("speed-vs-snr", "Section V, Figs. 7-8", text3, verdict, ev, how_s,
                         "fig07"))
    else:
        out.append(Claim("speed-vs-snr", "Section V, Figs. 7-8", text3, UNTESTABLE,
                         "speed or beta0 group missing", how_s, "fig07"))
    return out


def claim_power(d: SweepData) -> Claim:
    text = ("Alice transmits at her maximum power when the UAV is close to Bob, while the UAV "
            "transmits minimum jamming power (Fig. 9).")
    how = ("Headline `expected` plan: slots split by the UAV's 3-D distance to Bob into the "
           "nearest quarter and the rest; mean P_a (as a share of the peak) and mean P_u in "
           "each, the share of near slots with P_a within 1 % of the peak, and rank "
           "correlations over all slots.")
    r = d.one("headline", Objective.EXPECTED)
    if not r:
        return Claim("power", "Section V, Fig. 9", text, UNTESTABLE, "no headline `expected` plan",
                     how, "fig09")
    p = d.plan(r)
    sc = p.scenario
    dist = np.sqrt(np.sum((p.q_xy_m - np.array(sc.bob_m[:2])) ** 2, axis=1) + sc.altitude_m ** 2)
    near = dist <= np.quantile(dist, 0.25)
    pa, pu = np.asarray(p.source_power_w), np.asarray(p.jam_power_w)
    pa_near = pa[near].mean() / sc.source_power_peak_w
    pa_far = pa[~near].mean() / sc.source_power_peak_w
    pu_near, pu_far = pu[near].mean(), pu[~near].mean()
    at_peak = float(np.mean(pa[near] >= 0.99 * sc.source_power_peak_w))
    ok = pa_near > pa_far and pu_near < pu_far
    rho_a, rho_u = _spearman(dist, pa), _spearman(dist, pu)
    ev = (f"near Bob (distance <= {g(np.quantile(dist, 0.25))} m, {int(near.sum())} slots): mean "
          f"P_a {g(100 * pa_near, 3)} % of peak, {g(100 * at_peak, 3)} % of these slots at peak, "
          f"mean P_u {g(pu_near)} W; other slots: P_a {g(100 * pa_far, 3)} % of peak, P_u "
          f"{g(pu_far)} W. Over the flight: P_u = 0 in {g(100 * float(np.mean(pu <= 1e-9)), 3)} % "
          f"of slots, max P_u {g(pu.max())} W (peak {g(sc.uav_power_peak_w)} W); max P_a "
          f"{g(pa.max())} W (peak {g(sc.source_power_peak_w)} W). Spearman over slots with the "
          f"UAV-Bob distance: P_a {g(rho_a, 3)}, P_u {g(rho_u, 3)}. Read as: more P_a and less "
          "P_u "
          f"near Bob than elsewhere; 'maximum' as the peak limit is reported, not required.")
    return Claim("power", "Section V, Fig. 9", text, CONFIRMED if ok else CONTRADICTED, ev, how,
                 "fig09")


def claim_convergence(d: SweepData) -> Claim:
    text = "Algorithm 1 converges fast for different flight times (Fig. 2)."
    how = ("Iterations until the stopping rule (relative change < rel_tol) held, and until the "
           "true objective first came within 1 % of its final value, for the `expected` "
           "solves of the `flight_time` group and every solve of the headline point; the "
           "history is the true objective after each iteration (non-decreasing).")
    rows = [r for r in d.group("flight_time", Objective.EXPECTED)] + [
        r for r in d.group("headline") if r["method"] in _HEADLINE_SOLVED]
    if not rows:
        return Claim("convergence", "Section V, Fig. 2", text, UNTESTABLE, "no solver runs", how,
                     "fig02")
    parts, exp_ok, mono = [], True, True
    for r in rows:
        h = np.array([x["objective_bps_hz"] for x in (d.plan_dict(r).get("history") or [])], float)
        if h.size == 0:
            continue
        within = int(np.argmax(h >= h[-1] - 0.01 * abs(h[-1]))) if h[-1] else 0
        drops = float(np.min(np.diff(h))) if h.size > 1 else 0.0
        mono &= drops >= -1e-9 * max(1.0, abs(h[-1]))
        name = r["point_id"].split("/")[1] + (f" T={g(r['flight_time_s'])} s"
                                              if r["group"] == "flight_time" else " (headline)")
        parts.append(f"{name}: {r['iterations']} iterations"
                     f"{'' if r['converged'] else ' (not converged: ' + str(r['message']) + ')'}, "
                     f"within 1 % after {within}")
        if r["method"] == Objective.EXPECTED and not r["converged"]:
            exp_ok = False
    verdict = CONFIRMED if exp_ok else CONTRADICTED
    ev = "; ".join(parts) + f". Histories non-decreasing: {'yes' if mono else 'NO'}."
    return Claim("convergence", "Section V, Fig. 2", text, verdict, ev, how, "fig02")


def claim_known_bob(d: SweepData) -> Claim:
    text = ("With a known Eve (JT&P), the secrecy rate is near zero when Eve is at Bob's "
            "location and increases as Eve moves away from Bob (Fig. 3).")
    how = ("Headline `known` plans: secrecy at their own candidate (" + GRID.split(",")[0] +
           ") against the candidate's distance to Bob.")
    ks = d.group("headline", Objective.KNOWN)
    if len(ks) < 2:
        return Claim("known-bob", "Section V, Fig. 3", text, UNTESTABLE,
                     "fewer than two known-Eve plans", how, "fig03")
    bob = d.plan(ks[0]).scenario.bob_m
    pts = []
    for k in ks:
        i = k["eve_index"]
        dist = float(geometry.ground_dist_m((k["eve_x_m"], k["eve_y_m"]), bob[:2]))
        pts.append((dist, k[f"secrecy_at_eve{i}_bps_hz"], i))
    pts.sort()
    rho = _spearman([p[0] for p in pts], [p[1] for p in pts])
    inc = all(b[1] >= a[1] for a, b in zip(pts, pts[1:]))
    ev = "; ".join(f"Eve {i} at {g(dd)} m from Bob: {g(s)} bits/s/Hz" for dd, s, i in pts)
    ev += f"; Spearman {g(rho, 3)}."
    breaks = [f"Eve {a[2]} ({g(a[0])} m) > Eve {b[2]} ({g(b[0])} m)"
              for a, b in zip(pts, pts[1:]) if b[1] < a[1]]
    if breaks:
        ev += " Not monotone: " + "; ".join(breaks) + "."
    nc = [f"Eve {k['eve_index']}" for k in ks if not k["converged"]]
    if nc:
        ev += f" Known-Eve solves that hit max_iterations: {', '.join(nc)}."
    return Claim("known-bob", "Section V, Fig. 3", text, CONFIRMED if inc else CONTRADICTED, ev,
                 how, "fig03")


def claim_trajectory(d: SweepData) -> Claim:
    text = ("The UAV trajectory stays within Eve's uncertainty region (the ellipse) and, in 3-D, "
            "moves away from Bob while still delivering jamming to all of the region (Fig. 4).")
    how = ("Constraint check of the headline `expected` plan (every plan file is checked before "
           "it is written), its mean 3-D UAV-Bob distance against the straight line's, and the "
           "share of the evaluation grid whose secrecy its jamming raises (the same plan with "
           "P_u = 0 as the reference). Confirmed when the plan is inside the ellipse, farther "
           "from Bob on average than the straight line, and its jamming raises S(w) somewhere "
           "in every quarter of E (by angle around the ellipse centre).")
    r, st = d.one("headline", Objective.EXPECTED), d.one("headline", Objective.STRAIGHT)
    if not r or not st:
        return Claim("trajectory", "Section V, Fig. 4", text, UNTESTABLE, "no headline plans",
                     how, "fig04")
    p, q = d.plan(r), d.plan(st)
    sc = p.scenario
    rep = check_constraints(sc, p.q_xy_m, p.source_power_w, p.jam_power_w)

    def mean_db(pl):
        return float(np.mean(geometry.uav_dist_m(pl.q_xy_m, pl.scenario.bob_m[:2],
                                                 pl.scenario.altitude_m)))

    ev = SecrecyEvaluator(sc)
    pa, pu = np.asarray(p.source_power_w), np.asarray(p.jam_power_w)
    helped = (ev.secrecy_per_point(p.q_xy_m, pa, pu)
              > ev.secrecy_per_point(p.q_xy_m, pa, np.zeros_like(pu)) + 1e-12)
    centre = 0.5 * (np.asarray(sc.alice_m[:2]) + np.asarray(sc.bob_m[:2]))
    rel = ev.points_xy_m - centre
    quarter = ((np.arctan2(rel[:, 1], rel[:, 0]) + np.pi) // (np.pi / 2)).astype(int) % 4
    shares = [float(helped[quarter == k].mean()) if np.any(quarter == k) else 0.0
              for k in range(4)]
    farther = mean_db(p) > mean_db(q)
    ok = rep.ok and farther and min(shares) > 0.0
    ev_txt = (f"constraints of the expected plan: {rep}; largest ellipse excess "
              f"{g(rep.max_ellipse_excess_m)} m (negative = inside). Mean UAV-Bob distance: "
              f"expected {g(mean_db(p))} m vs straight {g(mean_db(q))} m. Share of grid points "
              f"whose secrecy the jamming raises, per quarter of E: "
              + ", ".join(f"{g(100 * v, 3)} %" for v in shares) + ".")
    return Claim("trajectory", "Section V, Fig. 4", text, CONFIRMED if ok else CONTRADICTED,
                 ev_txt, how, "fig04")


def finding_paper_model(d: SweepData) -> Claim:
    text = ("MODEL.md section 5: in the seed's own model (`paper`) any jamming lowers the "
            "secrecy rate, so the optimum is P_u = 0 in every slot and the trajectory has no "
            "effect.")
    how = ("Headline `paper` plan: its largest P_u; its paper-model rate; the same powers on "
           "the straight path (trajectory changed); the same P_a with P_u at the average limit "
           "in every slot (jamming added); and its rate in the consistent model.")
    r = d.one("headline", Objective.PAPER)
    if not r:
        return Claim("model-5", "MODEL.md section 5", text, UNTESTABLE, "no headline `paper` plan",
                     how, "fig05")
    p = d.plan(r)
    sc = p.scenario
    ch = models.Channel.of(sc)

    def rate(q, pa, pu):
        hb = models.paper_bob_gain(pu, ch.d_b_m2(q), ch.c_ab, ch.gamma0)
        return float(models.paper_rate_bits(hb, pa, sc.eve_mean_gain).mean())

    pa, pu = np.asarray(p.source_power_w), np.asarray(p.jam_power_w)
    r0 = rate(p.q_xy_m, pa, pu)
    r_path = rate(straight_path(sc), pa, pu)
    r_jam = rate(p.q_xy_m, pa, np.full_like(pu, sc.uav_power_avg_w))
    st = d.one("headline", Objective.STRAIGHT)
    ok = pu.max() <= 1e-9 and abs(r_path - r0) <= 1e-12 * max(1.0, abs(r0)) and r_jam < r0
    ev = (f"max P_u of the `paper` plan {g(pu.max())} W; paper-model rate {g(r0, 6)} bits/s/Hz; "
          f"same powers on the straight path {g(r_path, 6)} (difference {g(r_path - r0)}); with "
          f"P_u = {g(sc.uav_power_avg_w)} W in every slot {g(r_jam, 6)}"
          + (f"; straight baseline (P_u at average) {g(st['paper_model_bps_hz'], 6)}"
             if st else "")
          + f". In the consistent model the same `paper` plan gives {g(r['expected_bps_hz'])} "
          f"bits/s/Hz expected over E (worst {g(r['worst_bps_hz'])}), against "
          f"{g((d.one('headline', Objective.EXPECTED) or {}).get('expected_bps_hz'))} "
          "for the `expected` plan.")
    return Claim("model-5", "MODEL.md section 5", text, CONFIRMED if ok else CONTRADICTED, ev,
                 how, "fig05")


def claim_jamming_helps(d: SweepData) -> Claim:
    text = ("UAV-aided jamming raises the secrecy rate (the premise of the scheme: 'this "
            "essentially demonstrates the effectiveness of the proposed scheme').")
    how = ("Headline scenario, " + GRID + ": the `expected` plan as optimized, the same plan "
           "with its jamming switched off (P_u = 0, same path and P_a), and a no-jamming "
           "reference (straight path, P_a at its average, P_u = 0).")
    r = d.one("headline", Objective.EXPECTED)
    if not r:
        return Claim("jamming-helps", "abstract, Section V", text, UNTESTABLE,
                     "no headline `expected` plan", how, "fig10")
    p = d.plan(r)
    sc = p.scenario
    ev = SecrecyEvaluator(sc)
    pa, pu = np.asarray(p.source_power_w), np.asarray(p.jam_power_w)
    s_opt = ev.secrecy_per_point(p.q_xy_m, pa, pu)
    s_off = ev.secrecy_per_point(p.q_xy_m, pa, np.zeros_like(pu))
    s_ref = ev.secrecy_per_point(straight_path(sc), np.full_like(pa, sc.source_power_avg_w),
                                 np.zeros_like(pu))
    gain = s_opt.mean() - s_off.mean()
    helped = float(np.mean(s_opt > s_off + 1e-12))
    verdict = CONFIRMED if gain > 0 and s_opt.mean() >= s_ref.mean() else CONTRADICTED
    ev_txt = (f"expected over E: optimized plan {g(s_opt.mean())}, same plan without jamming "
              f"{g(s_off.mean())} (jamming adds {g(gain)}; it raises S(w) at "
              f"{g(100 * helped, 3)} % of the grid points), no-jamming reference "
              f"{g(s_ref.mean())} bits/s/Hz.")
    if s_ref.mean() > s_opt.mean():
        ev_txt += (" The no-jamming reference beats the optimized plan on the optimized "
                   "measure itself, so the `expected` solve stopped at a poor local optimum "
                   "(MODEL.md section 6 warns the start decides a lot); this run cannot show "
                   "that jamming is worth its cost to Bob.")
    return Claim("jamming-helps", "abstract, Section V", text, verdict, ev_txt, how, "fig10")


def all_claims(d: SweepData) -> list[Claim]:
    out = [claim_beats_straight(d), claim_comparable_known(d), claim_proximity_alice(d),
           claim_ye_stabilizes(d), claim_flight_time(d), claim_known_bob(d), claim_trajectory(d),
           claim_altitude_vs_time(d), claim_altitude_increases(d), claim_altitude_infeasible(d)]
    out += claim_speed_snr(d)
    out += [claim_power(d), claim_convergence(d), claim_jamming_helps(d), finding_paper_model(d)]
    return out


# ---- the document -------------------------------------------------------------------------------
def _headline_scenario(d: SweepData):
    """The scenario of the headline group (else of any plan), or None."""
    for r in d.group("headline") or d.rows:
        p = d.plan(r) if r.get("status") == "ok" else None
        if p is not None:
            return p.scenario
    return None


def region_prose(d: SweepData) -> str:
    """E as the headline scenario defines it, e.g. 'the ellipse (a = 450 m) minus 50 m guard
    discs around Alice and Bob'."""
    sc = _headline_scenario(d)
    if sc is None:
        return "the ellipse minus the guard discs"
    if sc.guard_alice_m == sc.guard_bob_m:
        guards = f"{g(sc.guard_alice_m)} m guard discs around Alice and Bob"
    else:
        guards = (f"guard discs of {g(sc.guard_alice_m)} m around Alice and "
                  f"{g(sc.guard_bob_m)} m around Bob")
    return f"the ellipse (a = {g(sc.ellipse_a_m)} m) minus {guards}"


def prior_prose(d: SweepData) -> str:
    """The prior over Eve's position the headline scenario weights E by (MODEL.md 4.1)."""
    sc = _headline_scenario(d)
    return describe(sc) if sc is not None else "uniform over E"


def candidates_prose(d: SweepData) -> str:
    """Which Eve candidates of the headline scenario lie outside E, and why."""
    sc = _headline_scenario(d)
    if sc is None:
        return ""
    geo = RegionGeometry.of(sc)
    notes = []
    for i, e in enumerate(sc.eve_candidates_m):
        w = np.array(e[:2])
        if geo.contains(w):
            continue
        d_a = float(geometry.ground_dist_m(w, sc.alice_m[:2]))
        d_b = float(geometry.ground_dist_m(w, sc.bob_m[:2]))
        why = ("inside Bob's guard disc" if d_b < sc.guard_bob_m else
               "inside Alice's guard disc" if d_a < sc.guard_alice_m else "outside the ellipse")
        notes.append(f"candidate {i} at ({g(e[0])}, {g(e[1])}) lies {why}")
    if not notes:
        return " (every candidate lies in E)"
    so = ", so it is" if len(notes) == 1 else ", so they are"
    return " (" + "; ".join(notes) + so + " outside E)"



def _md_escape(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def _run_table(runs: Sequence[Mapping[str, Any]]) -> str:
    lines = ["| finished (UTC) | backend | workers | points computed | from cache | failed | "
             "wall (s) | compute summed over points (s) | load avg at end | rows.csv sha256 |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        t = time.strftime("%Y-%m-%d %H:%M", time.gmtime(r.get("finished_unix", 0)))
        lines.append(f"| {t} | {r.get('backend')} | {r.get('workers') or 'cluster'} | "
                     f"{r.get('computed')} | {r.get('cached')} | {r.get('failed')} | "
                     f"{r.get('wall_s')} | {r.get('compute_s_this_run')} | "
                     f"{r.get('load_avg_1min', 'n/a')} | `{r.get('rows_sha256', 'n/a')}` |")
    return "\n".join(lines)


def _pct(x: Any) -> str:
    return "n/a" if x is None else f"{100.0 * float(x):.1f} %"


def _prior_ratio(d: SweepData, gname: str) -> float | None:
    """S at candidate i of the expected plan under the prior around i, over the known plan's."""
    i = int(gname[len("prior_eve"):])
    e, k = d.one(gname, Objective.EXPECTED), d.one(gname, Objective.KNOWN, i)
    se = e and e.get(f"secrecy_at_eve{i}_bps_hz")
    sk = k and k.get(f"secrecy_at_eve{i}_bps_hz")
    return se / sk if se is not None and sk else None


def bound_section(d: SweepData) -> list[str]:
    """How close each plan of the groups with certified bounds (`bound: true`, issue 17) is
    to the optimum: its value, the bound, the share; empty without such rows."""
    rows = [r for r in d.rows if r.get("bound_bps_hz") is not None]
    if not rows:
        return []
    L = ["## How close the plans are to the optimum (certified bounds)", "",
         "For each plan of the groups that ask for it: a certified upper bound on the best "
         "value of the plan's objective that *any* feasible plan can reach on the same "
         "scenario, on the same point set (`uavjam_ros/bound.py`, docs/SOLVER.md, 'Optimality "
         "certificate'), and the share of it the plan reaches. A baseline is certified as the "
         "objective it stands in for (straight and paper as `expected`, hover as `known`). A "
         "share well below 100 % means the plan, the bound, or both are loose; the bound says "
         "nothing about which.",
         "", "| point | certified as | plan | bound (bits/s/Hz) | plan reaches |",
         "|---|---|---|---|---|"]
    col = {Objective.EXPECTED.value: "expected_bps_hz", Objective.WORST.value: "worst_bps_hz",
           Objective.CVAR.value: "cvar_bps_hz", Objective.COVERAGE.value: "coverage"}
    for r in rows:
        obj = r["bound_objective"]
        val = (r["bound_share"] * r["bound_bps_hz"] if obj not in col else r[col[obj]])
        L.append(f"| `{r['point_id']}` | {obj} | {g(val)} | {g(r['bound_bps_hz'])} | "
                 f"{_pct(r['bound_share'])} |")
    L.append("")
    return L


def risk_section(d: SweepData) -> list[str]:
    """What `cvar`, `coverage` and a prior buy on Table I (MODEL.md section 4.1, issue 12),
    from the groups risk_alpha, risk_coverage and prior_eve*; empty without them."""
    L: list[str] = []
    al = {(r["method"], r["alpha"]): r for r in d.group("risk_alpha")}
    cv = {(r["method"], r["s_min"]): r for r in d.group("risk_coverage")}
    pri = list(dict.fromkeys(r["group"] for r in d.rows if r["group"].startswith("prior_eve")))
    if not (al or cv or pri):
        return L
    L.append("## What each risk measure buys on Table I")
    L.append("")
    L.append("MODEL.md section 4.1; evaluation grid, uniform prior unless a line says otherwise. "
             "`CVaR_alpha` is the mean secrecy over the worst `alpha` share of E, `coverage` the "
             "share of E with S >= s_min. Each plan is a local optimum of its own objective "
             "(default starts). Figures 11 to 13 draw these rows.")
    L.append("")
    unprot = next((r["unprotectable_share"] for r in d.rows
                   if r["group"] in ("risk_alpha", "risk_coverage")
                   and r["status"] == "ok" and r["unprotectable_share"] is not None), None)
    L += _alpha_lines(al, unprot)
    L += _coverage_lines(cv, unprot)
    L += _prior_lines(d, pri)
    return L


def _alpha_lines(al: Mapping[tuple[str, float], Mapping[str, Any]], unprot: float | None
                 ) -> list[str]:
    """The risk_alpha table and its reading (cvar against expected plans, per alpha)."""
    L: list[str] = []
    if al:
        alphas = sorted({a for _, a in al})
        L.append("| alpha | cvar plan: CVaR_alpha | expected plan: CVaR_alpha | cvar plan: "
                 "expected "
                 "| expected plan: expected | cvar plan: worst | cvar plan: S > 0 | "
                 "expected plan: S > 0 |")
        L.append("|---|---|---|---|---|---|---|---|")
        for a in alphas:
            c, e = al.get((Objective.CVAR, a)), al.get((Objective.EXPECTED, a))
            L.append(f"| {a:g} | {g(c and c['cvar_bps_hz'])} | {g(e and e['cvar_bps_hz'])} | "
                     f"{g(c and c['expected_bps_hz'])} | {g(e and e['expected_bps_hz'])} | "
                     f"{g(c and c['worst_bps_hz'])} | {_pct(c and c['positive_share'])} | "
                     f"{_pct(e and e['positive_share'])} |")
        L.append("")
        c, e = al.get((Objective.CVAR, 0.5)), al.get((Objective.EXPECTED, 0.5))
        if c and e:
            loss = (1.0 - c["expected_bps_hz"] / e["expected_bps_hz"] if e["expected_bps_hz"]
                    else None)
            L.append(f"**The worst half (alpha = 0.5).** The expected plan's CVaR_0.5 is "
                     f"{g(e['cvar_bps_hz'])} bit/s/Hz ({_pct(1 - e['positive_share'])} of E at "
                     f"S = 0, {_pct(unprot)} unprotectable); the cvar plan lifts it to "
                     f"{g(c['cvar_bps_hz'])} bit/s/Hz and gives S > 0 on "
                     f"{_pct(c['positive_share'])} of E (expected plan: "
                     f"{_pct(e['positive_share'])}), at {_pct(loss)} less expected secrecy "
                     f"({g(c['expected_bps_hz'])} against {g(e['expected_bps_hz'])}). The worst "
                     f"case stays {g(c['worst_bps_hz'])}: the unprotectable share is at 0 under "
                     "every plan.")
            L.append("")
        zero = [a for a in alphas
                if (r := al.get((Objective.CVAR, a))) and r["cvar_bps_hz"] == 0.0]
        if zero:
            L.append(f"At alpha = {', '.join(f'{a:g}' for a in zero)} the cvar plan's CVaR is 0: "
                     f"at alpha <= {_pct(unprot)} every plan has CVaR 0, and above it a plan "
                     "needs S > 0 on every protectable point of the worst share, which no plan "
                     "found has (the first phase climbs a lower bound of S and stops there).")
            L.append("")
    return L


def _coverage_lines(cv: Mapping[tuple[str, float], Mapping[str, Any]], unprot: float | None
                    ) -> list[str]:
    """The risk_coverage table and its reading (coverage against expected plans, per s_min)."""
    L: list[str] = []
    if cv:
        smins = sorted({s_ for _, s_ in cv})
        L.append("| s_min (bit/s/Hz) | coverage plan: covered | expected plan: covered | "
                 "coverage plan: expected | expected plan: expected | coverage plan: CVaR_0.5 |")
        L.append("|---|---|---|---|---|---|")
        for s_ in smins:
            c, e = cv.get((Objective.COVERAGE, s_)), cv.get((Objective.EXPECTED, s_))
            L.append(f"| {s_:g} | {_pct(c and c['coverage'])} | {_pct(e and e['coverage'])} | "
                     f"{g(c and c['expected_bps_hz'])} | {g(e and e['expected_bps_hz'])} | "
                     f"{g(c and c['cvar_bps_hz'])} |")
        L.append("")
        c, e = cv.get((Objective.COVERAGE, 0.05)), cv.get((Objective.EXPECTED, 0.05))
        if c and e:
            L.append(f"**Coverage at s_min = 0.05.** The coverage plan covers "
                     f"{_pct(c['coverage'])} of E against {_pct(e['coverage'])} for the expected "
                     f"plan; at most {_pct(None if unprot is None else 1 - unprot)} can be "
                     "covered (where some plan makes S > 0). It climbs a smooth surrogate of the "
                     "share, and the ascent is local.")
            L.append("")
    return L


def _prior_lines(d: SweepData, pri: Sequence[str]) -> list[str]:
    """The prior_eve* table: a Gaussian prior on a candidate against the known plan there."""
    L: list[str] = []
    if pri:
        L.append("| Eve candidate | expected plan, Gaussian prior (sigma 30 m) there: S at the "
                 "candidate | known plan: S at the candidate | prior plan / known | prior plan: "
                 "expected under the prior |")
        L.append("|---|---|---|---|---|")
        for gname in pri:
            i = int(gname[len("prior_eve"):])
            e, k = d.one(gname, Objective.EXPECTED), d.one(gname, Objective.KNOWN, i)
            r = _prior_ratio(d, gname)
            L.append(f"| {_eve_label(None, i, d.rows)} | "
                     f"{g(e and e.get(f'secrecy_at_eve{i}_bps_hz'))} | "
                     f"{g(k and k.get(f'secrecy_at_eve{i}_bps_hz'))} | "
                     f"{'n/a' if r is None else f'{r:.2f}'} | {g(e and e['expected_bps_hz'])} |")
        L.append("")
        ratios = [r for gname in pri if (r := _prior_ratio(d, gname)) is not None]
        if ratios:
            L.append(f"A Gaussian prior centred on a candidate gives {min(ratios):.2f} to "
                     f"{max(ratios):.2f} times the known plan's secrecy there, without betting "
                     "the "
                     "plan on one point. Candidates without a row lie outside E (a prior's centre "
                     "must be in E; (300, 20) is inside Bob's guard disc).")
            L.append("")
    return L


# ---- a fleet of K jammers (issue 18): the group `fleet`, its own section ----------------------
#: The fleet section sits between these lines, so `uavjam figures --only fleet --report` can
#: rewrite it alone (update_sections) and a full report writes it in the same form.
SECTION_BEGIN = "<!-- generated section: {name} (uavjam figures --only {name} rewrites it) -->"
SECTION_END = "<!-- end of generated section: {name} -->"
#: A fleet helps when it adds at least this share of one UAV's value and FLEET_HELP_ABS_BPS_HZ.
FLEET_HELP_REL = 0.01
FLEET_HELP_ABS = 1e-4
#: A vehicle "jams" in a slot when its power is above this share of the plan's largest P_u
#: (optimal plans jam at microwatts, far below the peak).
JAM_ON_SHARE = 1e-3


@dataclass
class VehicleStats:
    """Where one vehicle of a plan flies and when it jams (from the plan's slots)."""

    id: str
    jam_share: float | None          # its share of the fleet's jamming energy
    jam_mean_w: float                # mean P_u over the flight
    jam_slots_share: float           # share of slots it jams in (above JAM_ON_SHARE of peak)
    bob_mean_m: float                # mean 3-D distance to Bob
    bob_jam_m: float | None          # jamming-weighted mean 3-D distance to Bob
    eve_mean_m: float | None         # mean 3-D distance to Eve (see vehicle_stats)
    eve_jam_m: float | None          # jamming-weighted mean 3-D distance to Eve


def vehicle_stats(plan, eve_xy_m: Sequence[Sequence[float]]) -> list[VehicleStats]:
    """Per vehicle of `plan`: its jamming and its distances to Bob and to Eve, where the
    distance to Eve is the mean over the positions `eve_xy_m` (one for a known Eve)."""
    sc = plan.scenario
    total = float(sum(np.sum(v.jam_power_w) for v in plan.vehicles))
    top = max(float(np.max(v.jam_power_w)) for v in plan.vehicles)
    eves = np.asarray(eve_xy_m, float).reshape(-1, 2)
    out = []
    for v in plan.vehicles:
        pu = np.asarray(v.jam_power_w, float)
        d_b = geometry.uav_dist_m(v.q_xy_m, np.asarray(sc.bob_m[:2], float), v.altitude_m)
        d_e = (np.mean([geometry.uav_dist_m(v.q_xy_m, e, v.altitude_m) for e in eves], axis=0)
               if len(eves) else None)
        e_pu = float(np.sum(pu))
        out.append(VehicleStats(
            v.id, e_pu / total if total > 0 else None, float(np.mean(pu)),
            float(np.mean(pu > JAM_ON_SHARE * top)) if top > 0 else 0.0, float(np.mean(d_b)),
            float(np.sum(pu * d_b) / e_pu) if e_pu > 0 else None,
            None if d_e is None else float(np.mean(d_e)),
            float(np.sum(pu * d_e) / e_pu) if e_pu > 0 and d_e is not None else None))
    return out


def _fleet_eves(d: SweepData, r: Mapping[str, Any], plan) -> list[list[float]]:
    """Eve for the distances: a known plan's own candidate, else every candidate in E."""
    if r["eve_index"] is not None:
        return [[r["eve_x_m"], r["eve_y_m"]]]
    geo = RegionGeometry.of(plan.scenario)
    return [list(e[:2]) for e in plan.scenario.eve_candidates_m if geo.contains(np.array(e[:2]))]


def _fleet_name(r: Mapping[str, Any]) -> str:
    """`expected`, ..., or `known, Eve i (x, y)`."""
    i = r["eve_index"]
    return r["method"] if i is None else f"{r['method']}, {_eve_label(None, i, [r])}"


def _fleet_cell(r: Mapping[str, Any] | None) -> str:
    if r is None:
        return "n/a"
    col = own_measure(r)[0]
    return _pct(r[col]) if col == "coverage" else g(r[col])


def _helps(base: float | None, v: float | None) -> bool | None:
    if base is None or v is None:
        return None
    gain = v - base
    return gain >= FLEET_HELP_ABS and gain >= FLEET_HELP_REL * abs(base)


def _gain_text(base: float | None, v: float | None, coverage: bool) -> str:
    if base is None or v is None:
        return "n/a"
    gain = v - base
    rel = f" ({100 * gain / base:+.1f} %)" if base else ""
    return (f"{100 * gain:+.1f} points of E" if coverage else f"{gain:+.4g} bits/s/Hz") + rel


def fleet_section(d: SweepData, figure: FigureOut | None = None,
                  out_md: Path | None = None) -> list[str]:
    """When a 2nd and a 3rd UAV help, by how much and why (where they fly, who jams when),
    from the rows and plans of the group `fleet`; empty without it."""
    from .figures import FLEET_GROUP, FLEET_METHODS, FLEET_POWER_LABEL, fleet_lines

    rows = d.group(FLEET_GROUP)
    every = d.group(FLEET_GROUP, status=None)
    if not every:
        return []
    name = FLEET_GROUP
    L = [SECTION_BEGIN.format(name=name), "## When a second and a third UAV help (fleet group)",
         ""]
    meta = next((gr for gr in d.meta.get("groups", []) if gr.get("name") == name), {})
    fl = meta.get("fleet") or {}
    ks = sorted({r["n_uavs"] for r in rows if r.get("n_uavs")})
    powers = [p for p in (fl.get("power") or FLEET_POWER_LABEL) if p in FLEET_POWER_LABEL]
    sc = next((d.plan(r).scenario for r in rows if r.get("n_uavs") == 1), None)
    base = ("" if sc is None else
            f" on the base scenario (T = {g(sc.flight_time_s)} s, slot {g(sc.slot_s)} s, "
            f"{sc.n_slots} slots, UAV at {g(sc.altitude_m)} m, {g(1e3 * sc.uav_power_avg_w)} mW "
            f"average and {g(1e3 * sc.uav_power_peak_w)} mW peak jamming)")
    big = next((d.plan(r).scenario for r in rows if r.get("n_uavs") == max(ks or [1])), None)
    sep = "" if big is None or big.k == 1 else f", separation_m {g(big.separation_m)} m"
    L.append(f"MODEL.md section 8, issue 18. K = {', '.join(map(str, ks))} jammers{base}: vehicle "
             f"0 flies the UAV's own start and end, the others lines offset "
             f"{g(fl.get('spacing_m'))} m to either side (`scenario.fleet_from_base`{sep}), with "
             "the fleet's total jamming power held at the one UAV's (`same_total`: each vehicle "
             "at 1/K of its average and peak power) or at K times it (`k_times`). Each plan is "
             "its own objective's local optimum from the fleet solver's starts (each vehicle's "
             "single-UAV optimum with the others silent, and all straight: docs/SOLVER.md, 'A "
             "fleet'), measured on the evaluation grid (consistent model) by its own "
             "objective: `expected` by the expected secrecy over E, `cvar` by CVaR_alpha, "
             "`coverage` by the share of E with S >= s_min, `known` by S at its candidate.")
    L.append("")
    methods = list(dict.fromkeys(r["method"] for r in every))
    if Objective.CVAR.value not in methods:
        L.append("`cvar` is not among this group's methods: it has no cvar plans.")
        L.append("")
    lines = fleet_lines(d)
    cols = [(1, None)] + [(k, p) for k in ks if k > 1 for p in powers]
    head = ["objective (measure)"] + [
        "K = 1" if k == 1 else f"K = {k}, {'same total' if p == 'same_total' else 'K x'}"
        for k, p in cols]
    L.append("| " + " | ".join(head) + " |")
    L.append("|" + "---|" * len(head))
    keys = sorted({(m, i) for m, i, _ in lines},
                  key=lambda mi: (FLEET_METHODS.index(mi[0]), mi[1] if mi[1] is not None else -1))

    def at(m, i, k, p):
        for pp in ([p] if p else powers):
            for r in lines.get((m, i, pp), []):
                if r["n_uavs"] == k:
                    return r
        return None

    for m, i in keys:
        first = at(m, i, 1, None) or next(r for p in powers for r in lines.get((m, i, p), []))
        cells = " | ".join(_fleet_cell(at(m, i, k, p)) for k, p in cols)
        what = "S at the candidate" if i is not None else own_measure(first)[1]
        L.append(f"| {_fleet_name(first)} ({what}) | {cells} |")
    L.append("")
    L += _fleet_reading(d, keys, ks, powers, at)
    L += _fleet_vehicle_lines(d, rows)
    if figure is not None:
        rel_base = (out_md or Path("docs/RESULTS.md")).resolve().parent
        png = os.path.relpath(figure.png.resolve(), rel_base)
        csvp = os.path.relpath(figure.csv.resolve(), rel_base)
        L += [f"<a id=\"{figure.name.split('_')[0]}\"></a>", f"![{figure.title}]({png})", "",
              f"{figure.caption} Data: [{os.path.basename(csvp)}]({csvp}) ({figure.rows} rows, "
              f"{len(figure.series)} series).", ""]
    bad = [r for r in every if r["status"] != "ok"]
    if bad:
        L.append("Points without a plan: " + "; ".join(
            f"`{r['point_id']}` ({r['status']}: {_md_escape(str(r['message']))[:200]})"
            for r in bad) + ".")
        L.append("")
    L += _fleet_cost_lines(d, every)
    L.append(f"This section alone is regenerated by `uavjam figures --config "
             f"{d.meta.get('name', 'paper')} --only {name} --out docs/figures --report "
             "docs/RESULTS.md --workers 2` (the other groups' figures and numbers are left as "
             "they are).")
    L.append("")
    L.append(SECTION_END.format(name=name))
    L.append("")
    return L


def _fleet_reading(d: SweepData, keys, ks, powers, at) -> list[str]:
    """Per objective: what the 2nd and the 3rd vehicle add, at each power rule."""
    L: list[str] = []
    for m, i in keys:
        r1 = at(m, i, 1, None)
        if r1 is None:
            continue
        col = own_measure(r1)[0]
        cov = col == "coverage"
        parts = []
        for p in powers:
            prev = r1
            for k in [k for k in ks if k > 1]:
                r = at(m, i, k, p)
                if r is None or r[col] is None:
                    continue
                word = {True: "helps", False: "does not help", None: "n/a"}[
                    _helps(prev[col], r[col])]
                nth = {2: "a second UAV", 3: "a third UAV"}.get(k, f"UAV number {k}")
                parts.append(f"{nth} at {'the same total' if p == 'same_total' else 'K x the'} "
                             f"power {word} ({_gain_text(prev[col], r[col], cov)} over K = "
                             f"{prev['n_uavs']})")
                prev = r
        if parts:
            L.append(f"- **{_fleet_name(r1)}**: " + "; ".join(parts) + ".")
    if L:
        L = ["What each added vehicle buys (it helps when it adds at least "
             f"{100 * FLEET_HELP_REL:g} % and {FLEET_HELP_ABS:g} of the measure; a later UAV is "
             "compared with the fleet one smaller at the same power rule):", ""] + L + [""]
    return L


def _fleet_vehicle_lines(d: SweepData, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Who jams when and where: each vehicle's share of the jamming and its distances."""
    L = ["Where the vehicles go and who jams (from the plans' slots): each vehicle's share of "
         "the fleet's jamming energy, its mean jamming power, the share of slots it jams in "
         f"(above {JAM_ON_SHARE:g} of the plan's largest P_u), and its mean 3-D distance to "
         "Bob and to Eve (a known plan's candidate; for the other objectives the mean over the "
         "candidates in E), over the flight and weighted by its jamming power (where it jams).",
         "",
         "| plan | K, power | vehicle | share of the jamming | mean P_u (uW) | jams in | to Bob, "
         "mean (m) | to Bob, where it jams (m) | to Eve, mean (m) | to Eve, where it jams (m) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    why: list[tuple[Mapping[str, Any], VehicleStats, list[VehicleStats], float]] = []
    alone: dict[tuple[str, Any], VehicleStats] = {}
    for r in sorted(rows, key=lambda r: (r["method"], r["eve_index"] if r["eve_index"]
                                         is not None else -1, r["n_uavs"], r["fleet_power"])):
        if r["n_uavs"] == 1 and r["fleet_power"] != rows[0]["fleet_power"]:
            continue  # one UAV is the same under every rule: one line
        p = d.plan(r)
        st = vehicle_stats(p, _fleet_eves(d, r, p))
        kp = "1" if r["n_uavs"] == 1 else (
            f"{r['n_uavs']}, {'same total' if r['fleet_power'] == 'same_total' else 'K x'}")
        for v in st:
            L.append(f"| {_fleet_name(r)} | {kp} | {v.id} | {_pct(v.jam_share)} | "
                     f"{g(1e6 * v.jam_mean_w)} | {_pct(v.jam_slots_share)} | {g(v.bob_mean_m)} | "
                     f"{g(v.bob_jam_m)} | {g(v.eve_mean_m)} | {g(v.eve_jam_m)} |")
        if r["n_uavs"] == 1:
            alone[(r["method"], r["eve_index"])] = st[0]
        else:
            lead = max(st, key=lambda v: v.jam_share or 0.0)
            gap = float(np.min(geometry.fleet_separation_m(
                p.fleet_q_xy_m, [v.altitude_m for v in p.vehicles])))
            if lead.jam_share:
                why.append((r, lead, st, gap))
    L.append("")
    L += _fleet_why(d, why, alone)
    for r, lead, st, gap in why:
        others = [v for v in st if v is not lead]
        silent = [v.id for v in others if not v.jam_share or v.jam_share < 0.01]
        one = alone.get((r["method"], r["eve_index"]))
        ref = ("" if one is None else
               "; the one UAV jams not at all" if one.bob_jam_m is None else
               f"; the one UAV jams at {g(one.bob_jam_m)} m from Bob and {g(one.eve_jam_m)} m "
               "from Eve")
        rest = (f"; {', '.join(silent)} {'stays' if len(silent) == 1 else 'stay'} silent "
                "(under 1 %)" if len(silent) == len(others) else
                "; " + ", ".join(f"{v.id} {_pct(v.jam_share)}" for v in others))
        L.append(f"- `{r['point_id']}`: {lead.id} carries {_pct(lead.jam_share)} of the jamming, "
                 f"at {g(lead.bob_jam_m)} m from Bob and {g(lead.eve_jam_m)} m from Eve where it "
                 f"jams{rest}{ref}; the vehicles come within {g(gap)} m of each other.")
    if why:
        L.append("")
    elif rows:
        L.append("No fleet plan jams at all: every vehicle stays silent (jamming that reaches "
                 "Eve reaches Bob too), and what a fleet adds comes from Alice's power and the "
                 "paths alone.")
        L.append("")
    return L


def _fleet_why(d: SweepData, why, alone: Mapping[tuple[str, Any], VehicleStats]) -> list[str]:
    """The pattern over every fleet plan that jams: how much of the jamming one vehicle
    carries, and how much of its average limit it uses (why the power rule hardly matters)."""
    if not why:
        return []
    one = [x for x in why if (x[1].jam_share or 0.0) >= 0.95]
    use = []
    for r, lead, _, _ in why:
        p = d.plan(r)
        k = [v.id for v in p.vehicles].index(lead.id)
        use.append(lead.jam_mean_w / p.scenario.vehicle(k).uav_power_avg_w)
    moved = [(r, lead) for r, lead, _, _ in why if lead.id != "uav0"]
    ref = [(lead, alone.get((r["method"], r["eve_index"]))) for r, lead in moved]
    ref = [(v, a) for v, a in ref if a is not None and a.bob_jam_m is not None
           and v.bob_jam_m is not None]
    far = sum(1 for v, a in ref if v.bob_jam_m > a.bob_jam_m)
    near = sum(1 for v, a in ref if v.eve_jam_m < a.eve_jam_m)
    return [f"**Why.** In {len(one)} of the {len(why)} fleet plans that jam, one vehicle carries "
            f"at least 95 % of the jamming; in {len(moved)} of them it is not vehicle 0 (on the "
            "one UAV's line) but a vehicle on a line to the side, and of those (against the one "
            f"UAV of the same objective) {far} jam farther from Bob and {near} nearer Eve. The "
            "jamming vehicle uses at most "
            f"{_pct(max(use))} of its average power limit (mean P_u over the limit): jamming "
            "that reaches Eve reaches Bob too, so the power budget does not bind, and holding "
            "the total power at one UAV's (1/K each) changes little against K x the power.", ""]


def _fleet_cost_lines(d: SweepData, every: Sequence[Mapping[str, Any]]) -> list[str]:
    """The group's compute time (timings.csv of the sweep directory)."""
    import csv

    path = d.dir / "timings.csv"
    if not path.exists():
        return []
    keys = {r["key"] for r in every}
    with open(path, newline="") as f:
        t = {r["key"]: float(r["compute_s"] or 0.0) for r in csv.DictReader(f) if r["key"] in keys}
    if not t:
        return []
    return [f"Cost: {len(every)} points, {len(t)} distinct runs, {sum(t.values()):.0f} s of "
            f"compute summed over them (longest {max(t.values()):.0f} s; `timings.csv`).", ""]


def check_sections(groups: Sequence[str]) -> None:
    """Every group of `groups` has a section of its own (SECTIONS), or a UsageError."""
    for name in groups:
        if name not in SECTIONS:
            raise UsageError(f"--only {name}: that group has no section of its own in the report "
                             f"(groups with one: {', '.join(SECTIONS)}); run without --report")


def update_sections(sweep_dir: str | Path, figures: Sequence[FigureOut], out_md: str | Path,
                    groups: Sequence[str]) -> None:
    """Rewrite only the generated sections of `groups` in an existing report (the rest of
    it, and every other group's numbers, untouched); a section not there yet goes before
    the certified bounds (or the finding of MODEL.md section 5, or the end)."""
    out_md = Path(out_md)
    d = SweepData(sweep_dir, groups)
    try:
        text = out_md.read_text()
    except FileNotFoundError:
        raise UsageError(f"--report: {out_md} does not exist; --only rewrites sections of an "
                         "existing report (write a whole one without --only)") from None
    check_sections(groups)
    for name in groups:
        maker = SECTIONS[name]
        fig = next((f for f in figures if f.name == SECTION_FIGURES.get(name)), None)
        new = "\n".join(maker(d, fig, out_md))
        begin, end = SECTION_BEGIN.format(name=name), SECTION_END.format(name=name)
        if begin in text and end in text:
            a, b = text.index(begin), text.index(end) + len(end)
            text = text[:a] + new.rstrip("\n") + text[b:]
        else:
            at = next((text.index(h) for h in ("## How close the plans are",
                                               "## The finding of MODEL.md section 5")
                       if h in text), len(text))
            text = text[:at] + new + "\n" + text[at:]
    atomic_write_text(out_md, text)


#: Groups with a section of their own (update_sections), and the figure it shows.
SECTIONS = {"fleet": fleet_section}
SECTION_FIGURES = {"fleet": "fig14_fleet"}


def _runtime_lines(meta: Mapping[str, Any], runs: list[Mapping[str, Any]],
                   total_wall_s: float, figures_wall_s: float) -> list[str]:
    """The report's run-time paragraph and its table of runs (this code version only)."""
    L: list[str] = []
    code = (meta.get("fingerprint") or {}).get("code")
    # A run record without a code version is from before versions were recorded: older.
    older = [r for r in runs if r.get("code") != code]
    runs = [r for r in runs if r.get("code") == code]
    last = runs[-1] if runs else {}
    cold = [r for r in runs if r.get("cached") == 0 and r.get("missing", 0) == 0
            and r.get("computed", 0) > 0]
    L.append(f"**Run time.** This invocation took {total_wall_s:.1f} s wall: the sweep "
             f"{last.get('wall_s', 'n/a')} s ({last.get('computed')} points computed, "
             f"{last.get('cached')} from the cache, backend `{last.get('backend')}`), then the "
             f"figures and this report {figures_wall_s:.1f} s, on a {os.cpu_count()}-core machine "
             "that others were using too (see the load column).")
    if cold:
        best: dict[tuple[str, int], Mapping[str, Any]] = {}
        for r in cold:
            best[(r["backend"], r.get("workers") or 0)] = r
        parts = [f"{r.get('workers') or 'cluster'} "
                 f"worker{'s' if (r.get('workers') or 2) > 1 else ''} "
                 f"({b}): {r['wall_s']:.1f} s"
                 for (b, _), r in sorted(best.items(), key=lambda kv: kv[0][1])]
        L.append(" With every point computed (none from the cache), the sweep took: "
                 + "; ".join(parts) + ".")
        one = [r for r in cold if r.get("workers") == 1]
        two = [r for r in cold if r.get("workers") == 2]
        if one and two:
            L.append(f" Two workers ran {one[-1]['wall_s'] / two[-1]['wall_s']:.2f}x as fast as "
                     "one "
                     "(the sum of per-point compute times was "
                     f"{one[-1]['compute_s_this_run']:.0f} s "
                     f"and {two[-1]['compute_s_this_run']:.0f} s).")
        shas = {r.get("rows_sha256") for r in cold}
        if len(shas) == 1:
            L.append(f" All of them wrote the same rows (rows.csv sha256 `{shas.pop()}`).")
    L.append("")
    L.append("Every run recorded in the sweep directory with this code version"
             + (f" ({len(older)} older runs of other code versions are left out)" if older else "")
             + ":")
    L.append("")
    L.append(_run_table(runs))
    L.append("")
    L.append("A run with every point computed (none from the cache) is the cost of the full "
             "figure run; the rows it produces are identical whatever the backend or the "
             "number of workers (tested: serial, process pool, Dask LocalCluster).")
    L.append("")
    return L


def _method_lines(d: SweepData) -> list[str]:
    """How the numbers are measured, the grid table and the points without a plan."""
    meta, rows = d.meta, d.rows
    L: list[str] = []
    L.append("## How the numbers are measured")
    L.append("")
    L.append("- **Model.** Unless a line says otherwise, secrecy is the *consistent* model of "
             "MODEL.md section 3 (Bob: Euler lower bound, Eve: Jensen upper bound, so a "
             "guaranteed average secrecy rate), in bits/s/Hz, averaged over the flight. "
             "'Paper model' is the seed's model (P1) of MODEL.md section 5, which is the only "
             "one that uses y_e.")
    L.append("- **Point set.** 'Expected over E' and 'worst case over E' are the mean and the "
             "minimum of S(w) over the *evaluation grid* (at least 10,000 points of Eve's "
             f"region E, {region_prose(d)}). The optimizer used a smaller "
             "stratified sample (`opt_sample_points`); its objective values (Fig. 2) are on "
             "that sample and are not comparable with grid numbers. 'At candidate i' is S at "
             f"that single point{candidates_prose(d)}. Means, CVaR and coverage weight the grid "
             f"by the prior over Eve's position: {prior_prose(d)} (a group that sets "
             "another prior says so in its inputs).")
    L.append("- **Grid.** Each group of the sweep file sets its own inputs; the slot length "
             "of every number is in the CSV next to each figure and in `rows.csv`:")
    L.append("")
    L.append("| group | what it varies | inputs set | methods |")
    L.append("|---|---|---|---|")
    for gr in meta.get("groups", []):
        vary = ", ".join(f"{k} = {', '.join(map(str, v))}" for k, v in gr["vary"].items())
        if gr.get("fleet"):  # issue 18: K vehicles made from the base
            fl = gr["fleet"]
            vary = "; ".join(x for x in (vary, f"K = {', '.join(map(str, fl['k']))} vehicles "
                                         f"({', '.join(fl['power'])}; lines "
                                         f"{g(fl['spacing_m'])} m apart)") if x)
        vary = vary or "-"
        sets = ", ".join(f"{k} = {v}" for k, v in {**meta.get("base", {}), **gr["set"]}.items()
                         ) or "Table I"
        L.append(f"| `{gr['name']}` | {_md_escape(vary)} | {_md_escape(sets)} | "
                 f"{', '.join(gr['methods'])} |")
    L.append("")
    bad = [r for r in rows if r["status"] not in ("ok",)]
    if bad:
        L.append("Points without a plan (they appear as red crosses where a figure's axis has "
                 "them):")
        L.append("")
        for r in bad:
            L.append(f"- `{r['point_id']}`: {r['status']}: {_md_escape(str(r['message']))[:300]}")
        L.append("")
    nc = [r for r in rows if r["status"] == "ok" and r["converged"] is False]
    if nc:
        L.append("Solves that stopped at `max_iterations` before the stopping rule held "
                 "(their plans are feasible and are used as they are): " +
                 ", ".join(f"`{r['point_id']}` ({r['iterations']})" for r in nc) + ".")
        L.append("")
    return L


def _claim_lines(claims: Sequence[Claim]) -> list[str]:
    """Read this first, the verdict table and each claim."""
    counts = {v: sum(c.verdict == v for c in claims)
              for v in (CONFIRMED, CONTRADICTED, UNTESTABLE)}
    L: list[str] = []
    L.append("## Read this first")
    L.append("")
    by = {c.ident: c for c in claims}
    for ident, lead in (("beats-straight", "Optimized versus straight"),
                        ("jamming-helps", "Does the jamming help"),
                        ("comparable-known", "Unknown versus known Eve"),
                        ("model-5", "The paper's own model")):
        c = by.get(ident)
        if c is not None:
            L.append(f"- **{lead}** ({c.verdict}): {c.evidence}")
    L.append("")
    L.append(f"## Verdicts: {counts[CONFIRMED]} confirmed, {counts[CONTRADICTED]} contradicted, "
             f"{counts[UNTESTABLE]} not testable")
    L.append("")
    L.append("| # | claim (where) | verdict | key numbers |")
    L.append("|---|---|---|---|")
    for k, c in enumerate(claims, 1):
        L.append(f"| {k} | {_md_escape(c.text)} ({c.where}) | **{c.verdict}** | "
                 f"{_md_escape(c.evidence[:220])}{'...' if len(c.evidence) > 220 else ''} |")
    L.append("")
    L.append("## Each claim")
    L.append("")
    for k, c in enumerate(claims, 1):
        L.append(f"### {k}. {c.text}")
        L.append("")
        L.append(f"*{c.where}* -- **{c.verdict}**")
        L.append("")
        L.append(f"- Measured: {c.evidence}")
        L.append(f"- How: {c.how}")
        if c.figure:
            L.append(f"- Figure: [{c.figure}](#{c.figure})")
        L.append("")
    return L


def _figure_lines(figures: Sequence[FigureOut], out_md: Path, skipped: Sequence[str]
                  ) -> list[str]:
    """The figures section: each PNG with its CSV."""
    L: list[str] = []
    L.append("## Figures")
    L.append("")
    L.append("Each PNG has a CSV of exactly its plotted series beside it (long format: one row "
             "per plotted point; `series` names the line; units are in the column names).")
    L.append("")
    rel_base = out_md.resolve().parent
    in_sections = set(SECTION_FIGURES.values())
    for f in figures:
        if f.name in in_sections:  # shown in its group's own section
            L.append(f"- [{f.title}](#{f.name.split('_')[0]}): in its section above.")
            L.append("")
            continue
        png = os.path.relpath(f.png.resolve(), rel_base)
        csvp = os.path.relpath(f.csv.resolve(), rel_base)
        L.append(f"<a id=\"{f.name.split('_')[0]}\"></a>")
        L.append(f"### {f.title}")
        L.append("")
        L.append(f"![{f.title}]({png})")
        L.append("")
        L.append(f"{f.caption} Data: [{os.path.basename(csvp)}]({csvp}) ({f.rows} rows, "
                 f"{len(f.series)} series).")
        L.append("")
    if skipped:
        L.append("Not drawn (their sweep group is missing): " + ", ".join(skipped) + ".")
        L.append("")
    return L


def write_report(sweep_dir: str | Path, figures: Sequence[FigureOut], out_md: str | Path, *,
                 command: str, figures_wall_s: float, total_wall_s: float,
                 skipped: Sequence[str] = ()) -> list[Claim]:
    """Write the report; return its claims."""
    d = SweepData(sweep_dir)
    out_md = Path(out_md)
    claims = all_claims(d)
    meta = d.meta
    rows = d.rows
    n_ok = sum(r["status"] == "ok" for r in rows)
    L: list[str] = []
    L.append("# Results: the paper's Section V, remeasured")
    L.append("")
    source = os.path.relpath(meta.get('source', ''), Path.cwd()) if meta.get('source') else ''
    L.append(f"Generated by `uavjam_ros/report.py` from the sweep `{meta.get('name')}` "
             f"(`{source}`), "
             f"{len(rows)} points ({n_ok} with a plan). **Do not edit by hand**: regenerate with")
    L.append("")
    L.append("```")
    L.append(command)
    L.append("```")
    L.append("")
    L += _runtime_lines(meta, read_runs(sweep_dir), total_wall_s, figures_wall_s)
    L += _method_lines(d)
    L += _claim_lines(claims)
    L.extend(risk_section(d))
    L.extend(fleet_section(d, next((f for f in figures if f.name == SECTION_FIGURES["fleet"]),
                                   None), out_md))
    L.extend(bound_section(d))
    L.append("## The finding of MODEL.md section 5")
    L.append("")
    f5 = next(c for c in claims if c.ident == "model-5")
    L.append("In the seed's model, dR_paper/dh_b = P(1 - exp(-h_b/y_e)) / ((1 + h_b P) ln 2) >= 0 "
             "and jamming only lowers Bob's gain h_b, so any jamming lowers the secrecy rate: the "
             "optimum is P_u = 0 in every slot and the UAV's path has no effect. A figure in "
             "which "
             "the UAV's path or jamming changes the secrecy rate therefore cannot show optima of "
             "that model; the consistent model is where the UAV can matter. Measured "
             f"({f5.verdict}): {f5.evidence}")
    L.append("")
    L += _figure_lines(figures, out_md, skipped)
    L.append("## What this does not show")
    L.append("")
    L.append("- The optimum is local: Algorithm 1 is a block ascent from a fixed start "
             "(MODEL.md section 6), and the start decides a lot; other starts can give other "
             "numbers.")
    L.append("- The parameter sweeps use longer slots than Table I (see the grid table) to fit "
             "the run into minutes; their absolute values are not the Table I ones, the trends "
             "are what they test.")
    L.append("- Exact ergodic rates (not bounds) are in the plan files' `metrics.exact_ergodic` "
             "where a group asks for them; the verdicts use the bounds.")
    L.append("")
    atomic_write_text(out_md, "\n".join(L) + "\n")
    return claims
