"""The prior pi(w) over Eve's position (MODEL.md section 4.1), as weights on a point set of E.

Kinds (scenario key `eve_prior`): `uniform` (default); `gaussian` (one centre and sigma,
truncated to E); `mixture` (several centres and sigmas, `eve_prior_weights` per component,
default equal); `grid` (a CSV file `x_m,y_m,weight`, each point of E taking the weight of the
nearest file row). Weights are always normalized to sum 1 over the points they are for.
"""
from __future__ import annotations

import csv
import math
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .scenario import Scenario

KINDS = ("uniform", "gaussian", "mixture", "grid")


def _error(msg: str) -> Exception:
    from .scenario import ScenarioError

    return ScenarioError(msg)


@lru_cache(maxsize=8)
def _read_grid_cached(path: str, mtime_ns: int) -> tuple[np.ndarray, np.ndarray]:
    rows: list[tuple[float, float, float]] = []
    try:
        with open(path, newline="") as fh:
            for i, rec in enumerate(csv.reader(fh), start=1):
                if not rec or all(not c.strip() for c in rec):
                    continue
                if i == 1 and rec[0].strip() == "x_m":
                    continue  # header
                if len(rec) != 3:
                    raise _error(f"eve_prior_file: {path} line {i}: needs 3 columns x_m,y_m,weight, "
                                 f"got {len(rec)}")
                try:
                    x, y, w = (float(c) for c in rec)
                except ValueError:
                    raise _error(f"eve_prior_file: {path} line {i}: not numbers: {','.join(rec)!r}") from None
                if not all(math.isfinite(v) for v in (x, y, w)):
                    raise _error(f"eve_prior_file: {path} line {i}: values must be finite")
                if w < 0:
                    raise _error(f"eve_prior_file: {path} line {i}: weight must be >= 0, got {w:g}")
                rows.append((x, y, w))
    except OSError as e:
        raise _error(f"eve_prior_file: cannot read {path}: {e.strerror or e}") from None
    if not rows:
        raise _error(f"eve_prior_file: {path} holds no rows x_m,y_m,weight")
    a = np.array(rows, float)
    if not np.any(a[:, 2] > 0):
        raise _error(f"eve_prior_file: {path}: all weights are 0")
    a.setflags(write=False)
    return a[:, :2], a[:, 2]


def read_grid(path: str) -> tuple[np.ndarray, np.ndarray]:
    """The (points, weights) of a weight grid CSV, validated (one-line ScenarioError)."""
    try:
        mtime = Path(path).stat().st_mtime_ns
    except OSError as e:
        raise _error(f"eve_prior_file: cannot read {path}: {e.strerror or e}") from None
    return _read_grid_cached(str(path), mtime)


def validate(sc: "Scenario") -> None:
    """Cross-field rules of the prior keys (called by scenario.validate)."""
    from .region import RegionGeometry

    kind = sc.eve_prior
    if kind not in KINDS:
        raise _error(f"eve_prior: must be one of {', '.join(KINDS)}, got {kind!r}")
    cs, ss, ws = sc.eve_prior_centres_m, sc.eve_prior_sigmas_m, sc.eve_prior_weights
    if kind in ("gaussian", "mixture"):
        if not cs:
            raise _error(f"eve_prior_centres_m: the {kind} prior needs at least one centre [x, y]")
        if kind == "gaussian" and len(cs) != 1:
            raise _error(f"eve_prior_centres_m: the gaussian prior has one centre, got {len(cs)} "
                         "(use eve_prior: mixture)")
        if len(ss) != len(cs):
            raise _error(f"eve_prior_sigmas_m: needs one sigma per centre ({len(cs)}), got {len(ss)}")
        for i, s in enumerate(ss):
            if s <= 0:
                raise _error(f"eve_prior_sigmas_m[{i}]: must be > 0, got {s:g}")
        if ws:
            if len(ws) != len(cs):
                raise _error(f"eve_prior_weights: needs one weight per centre ({len(cs)}), got {len(ws)}")
            for i, w in enumerate(ws):
                if w < 0:
                    raise _error(f"eve_prior_weights[{i}]: must be >= 0, got {w:g}")
            if not any(w > 0 for w in ws):
                raise _error("eve_prior_weights: all weights are 0")
        geo = RegionGeometry.of(sc)
        for i, c in enumerate(cs):
            if not bool(geo.contains(np.array(c, float))):
                raise _error(f"eve_prior_centres_m[{i}]: ({c[0]:g}, {c[1]:g}) lies outside Eve's "
                             "region E (ellipse minus guard discs)")
    elif kind == "grid":
        if not sc.eve_prior_file:
            raise _error("eve_prior_file: the grid prior needs a CSV file x_m,y_m,weight")
        read_grid(sc.eve_prior_file)
    if kind != "grid" and sc.eve_prior_file:
        raise _error(f"eve_prior_file: only the grid prior reads a file (eve_prior is {kind!r})")
    if kind not in ("gaussian", "mixture") and (cs or ss or ws):
        raise _error(f"eve_prior_centres_m: only gaussian and mixture priors take centres, "
                     f"sigmas and weights (eve_prior is {kind!r})")


def weights(sc: "Scenario", points_xy_m: np.ndarray) -> np.ndarray:
    """pi at each point of E (points assumed in E), normalized to sum 1."""
    pts = np.asarray(points_xy_m, float).reshape(-1, 2)
    m = len(pts)
    kind = sc.eve_prior
    if kind == "uniform" or m == 0:
        return np.full(m, 1.0 / max(m, 1))
    if kind == "grid":
        gp, gw = read_grid(sc.eve_prior_file)
        from scipy.spatial import cKDTree

        _, idx = cKDTree(gp).query(pts)
        w = gw[idx]
        total = w.sum()
        if not total > 0:
            raise _error(f"eve_prior_file: {sc.eve_prior_file}: puts no weight on Eve's region")
        return w / total
    cs = np.array(sc.eve_prior_centres_m, float).reshape(-1, 2)
    ss = np.array(sc.eve_prior_sigmas_m, float)
    mix = np.array(sc.eve_prior_weights, float) if sc.eve_prior_weights else np.ones(len(cs))
    # Log-densities, shifted by their max, so a small sigma far from every point cannot
    # underflow every weight to 0 (the truncation renormalizes anyway).
    d2 = ((pts[:, None, :] - cs[None]) ** 2).sum(-1)
    with np.errstate(divide="ignore"):
        logw = np.log(mix)[None] - 2.0 * np.log(ss)[None] - d2 / (2.0 * ss[None] ** 2)
    top = logw.max()
    w = np.exp(logw - top).sum(axis=1)
    return w / w.sum()


def describe(sc: "Scenario") -> str:
    """The prior's name as plans and reports print it."""
    kind = sc.eve_prior
    if kind == "uniform":
        return "uniform over E"
    if kind == "grid":
        return f"weight grid {sc.eve_prior_file}, truncated to E"
    parts = [f"({c[0]:g}, {c[1]:g}) m sigma {s:g} m" for c, s in
             zip(sc.eve_prior_centres_m, sc.eve_prior_sigmas_m)]
    if kind == "gaussian":
        return f"gaussian at {parts[0]}, truncated to E"
    ws = sc.eve_prior_weights or (1.0,) * len(parts)
    return "mixture of " + "; ".join(f"{w:g} x {p}" for w, p in zip(ws, parts)) + ", truncated to E"
