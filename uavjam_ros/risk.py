"""The risk measures of secrecy over Eve's region under a prior (MODEL.md section 4.1).

`S` is the per-point secrecy, `w` the prior's weights on the same points (summing to 1).
"""
from __future__ import annotations

import numpy as np


def weighted_mean(w: np.ndarray, x: np.ndarray) -> float:
    """sum w x by numpy's pairwise sum, not a BLAS dot: the same bits whatever the thread
    count (sweep rows must not depend on which worker computed them)."""
    return float(np.sum(np.asarray(w, float) * np.asarray(x, float)))


def cvar_bits(s: np.ndarray, w: np.ndarray, alpha: float) -> float:
    """CVaR_alpha(S): the mean of S over the worst `alpha` share of E under the prior, exact on
    a weighted point set (sorted values; the point where the share reaches `alpha` counts
    only with the part of its weight that fits, the fractional atom)."""
    s, w = np.asarray(s, float).ravel(), np.asarray(w, float).ravel()
    if alpha < 1.0 and s.size and w.max() == w.min():
        # equal weights (the uniform prior; the monitor calls this twice per slot): the worst
        # k = alpha M points by selection, O(M), instead of a sort
        k = alpha * s.size
        j = int(np.floor(k))
        part = np.partition(s, j)
        return float((np.sum(part[:j]) + (k - j) * part[j]) / k)
    return weighted_mean(cvar_weights(s, w, alpha), s)


def cvar_weights(s: np.ndarray, w: np.ndarray, alpha: float) -> np.ndarray:
    """The weights nu with CVaR_alpha(S) = nu @ S: w / alpha on the worst alpha share (the
    dual optimum, a supergradient of CVaR in S)."""
    s, w = np.asarray(s, float).ravel(), np.asarray(w, float).ravel()
    if alpha >= 1.0:
        return w / w.sum()  # the mean, without the sorted sum's round-off
    order = np.argsort(s, kind="stable")
    ws = w[order] / w.sum()
    before = np.concatenate([[0.0], np.cumsum(ws)[:-1]])
    nu = np.empty_like(ws)
    nu[order] = np.clip(alpha - before, 0.0, ws) / alpha
    return nu


def cvar_rows(s_rows: np.ndarray, w: np.ndarray, alpha: float) -> np.ndarray:
    """cvar_bits of every row of s_rows (K x M) at once, by the same sorted-atom rule (a
    segment search in the cvar steps evaluates many points of a segment at a time)."""
    s_rows = np.atleast_2d(np.asarray(s_rows, float))
    w = np.asarray(w, float).ravel()
    if w.size and w.max() == w.min():
        # equal weights (the uniform prior): every row's sorted weights and their cumulative
        # sums are the same, so `take` is one row, and the sorted values need no argsort (a
        # tie has one value whichever point comes first): the same operations, ~10x faster
        ws = w / w.sum()
        take = np.clip(alpha - (np.cumsum(ws) - ws), 0.0, ws)
        return np.sum(take * np.sort(s_rows, axis=1), axis=1) / alpha
    order = np.argsort(s_rows, axis=1, kind="stable")
    ws = w[order] / w.sum()
    before = np.cumsum(ws, axis=1) - ws
    take = np.clip(alpha - before, 0.0, ws)
    return np.sum(take * np.take_along_axis(s_rows, order, axis=1), axis=1) / alpha


#: Width of the coverage surrogate's logistic, as a share of s_min.
COVERAGE_SOFTNESS = 0.25


def coverage_surrogate(s: np.ndarray, s_min: float) -> np.ndarray:
    """Smooth stand-in for [S >= s_min]: a logistic in (S - s_min) / (COVERAGE_SOFTNESS s_min)."""
    z = (np.asarray(s, float) - s_min) / (COVERAGE_SOFTNESS * s_min)
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def coverage_surrogate_slope(s: np.ndarray, s_min: float) -> np.ndarray:
    """d coverage_surrogate / dS."""
    g = coverage_surrogate(s, s_min)
    return g * (1.0 - g) / (COVERAGE_SOFTNESS * s_min)


def coverage_share(s: np.ndarray, w: np.ndarray, s_min: float) -> float:
    """P_pi(S >= s_min): the share of E, under the prior, with secrecy at least s_min."""
    w = np.asarray(w, float)
    return weighted_mean(w, np.asarray(s) >= s_min) / float(np.sum(w))
