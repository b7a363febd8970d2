"""The prior pi(w) over Eve's position (MODEL.md section 4.1), as weights on a point set of E.

Kinds (scenario key `eve_prior`): `uniform` (default); `gaussian` (one centre and sigma,
truncated to E); `mixture` (several centres and sigmas, `eve_prior_weights` per component,
default equal); `grid` (a CSV file `x_m,y_m,weight`, each point of E taking the weight of the
nearest file row). Weights are always normalized to sum 1 over the points they are for.

A plan must be self-contained, so loading a scenario copies the grid file's rows into the
scenario key `eve_prior_grid_m` ([x_m, y_m, weight] rows): plan files and Plan messages
carry them, and a monitor on another machine weights by the same prior without the file.
Once the rows are there they are the prior; `eve_prior_file` then only names where they
came from.

`spec` and `parse` write and read the prior as one line ("uniform",
"gaussian(x=150, y=250, sigma=40)", "mixture(3*gaussian(x=..) + 1*gaussian(x=..))",
"grid(FILE)"): the planner node's `prior` parameter and the messages' `prior` field.
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
import stat
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import ScenarioError
from .region import RegionGeometry

if TYPE_CHECKING:  # a type only: scenario.py imports this module (arrows point down)
    from .scenario import Scenario

KINDS = ("uniform", "gaussian", "mixture", "grid")
#: Grid rows a scenario may carry inline (a Plan message must stay below its size limit).
MAX_GRID_ROWS = 10_000
#: Bytes a grid file may hold (MAX_GRID_ROWS rows of three numbers fit many times over); a
#: larger file is refused before it is read, and no read takes more than this.
MAX_GRID_FILE_BYTES = 4 * 1024 * 1024
#: Smallest sigma of a Gaussian term [m]: above it sigma**2 is a normal float and every
#: log-weight finite, so the weights are finite with a positive sum.
MIN_SIGMA_M = 1e-6
#: The scenario keys a prior consists of (`parse` sets every one of them).
KEYS = ("eve_prior", "eve_prior_centres_m", "eve_prior_sigmas_m", "eve_prior_weights",
        "eve_prior_file", "eve_prior_grid_m")


def _error(msg: str) -> Exception:
    return ScenarioError(msg)


def _grid_text(path: str) -> str:
    """The text of a grid file: a regular file of at most MAX_GRID_FILE_BYTES, read with that
    bound (a FIFO, a device or a folder is refused without blocking on it)."""
    where = f"eve_prior_file: {path}"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise _error(f"eve_prior_file: cannot read {path}: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _error(f"{where}: not a regular file")
        if st.st_size > MAX_GRID_FILE_BYTES:
            raise _error(f"{where}: {st.st_size} bytes; at most {MAX_GRID_FILE_BYTES}")
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(MAX_GRID_FILE_BYTES + 1)
    except OSError as e:
        raise _error(f"eve_prior_file: cannot read {path}: {e.strerror or e}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_GRID_FILE_BYTES:
        raise _error(f"{where}: more than {MAX_GRID_FILE_BYTES} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise _error(f"{where}: not a text file (UTF-8)") from None


@lru_cache(maxsize=8)
def _read_grid_cached(path: str, mtime_ns: int) -> tuple[np.ndarray, np.ndarray]:
    where = f"eve_prior_file: {path}"
    try:
        rows = _grid_rows(csv.reader(io.StringIO(_grid_text(path), newline="")), where)
    except csv.Error as e:
        raise _error(f"{where}: not a CSV file ({e})") from None
    if not rows:
        raise _error(f"{where} holds no rows x_m,y_m,weight")
    return _checked_rows(rows, where)


def _grid_rows(records: Any, where: str) -> list[tuple[float, float, float]]:
    rows: list[tuple[float, float, float]] = []
    for i, rec in enumerate(records, start=1):
        if not rec or all(not c.strip() for c in rec):
            continue
        if i == 1 and rec[0].strip() == "x_m":
            continue  # header
        if len(rec) != 3:
            raise _error(f"{where} line {i}: needs 3 columns x_m,y_m,weight, got {len(rec)}")
        try:
            x, y, w = (float(c) for c in rec)
        except ValueError:
            raise _error(f"{where} line {i}: not numbers: {','.join(rec)[:80]!r}") from None
        if not all(math.isfinite(v) for v in (x, y, w)):
            raise _error(f"{where} line {i}: values must be finite")
        if w < 0:
            raise _error(f"{where} line {i}: weight must be >= 0, got {w:g}")
        rows.append((x, y, w))
    return rows


def _checked_rows(rows: object, where: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.array(rows, float).reshape(-1, 3)
    if len(a) > MAX_GRID_ROWS:
        raise _error(f"{where}: {len(a)} rows; at most {MAX_GRID_ROWS} (plans carry them inline)")
    if not np.any(a[:, 2] > 0):
        raise _error(f"{where}: all weights are 0")
    a.setflags(write=False)
    return a[:, :2], a[:, 2]


def grid_rows(sc: "Scenario") -> tuple[np.ndarray, np.ndarray]:
    """The grid prior's (points, weights): the inline rows, else the file's."""
    if sc.eve_prior_grid_m:
        return _checked_rows(sc.eve_prior_grid_m, "eve_prior_grid_m")
    return read_grid(sc.eve_prior_file)


def inline_grid(data: dict) -> None:
    """Copy a grid prior's file rows into `data` (a scenario mapping) unless it has rows."""
    if (data.get("eve_prior") == "grid" and data.get("eve_prior_file")
            and not data.get("eve_prior_grid_m")):
        pts, w = read_grid(data["eve_prior_file"])
        data["eve_prior_grid_m"] = tuple((float(x), float(y), float(v))
                                         for (x, y), v in zip(pts, w))


def read_grid(path: str) -> tuple[np.ndarray, np.ndarray]:
    """The (points, weights) of a weight grid CSV, validated (one-line ScenarioError)."""
    try:
        mtime = Path(path).stat().st_mtime_ns
    except OSError as e:
        raise _error(f"eve_prior_file: cannot read {path}: {e.strerror or e}") from None
    return _read_grid_cached(str(path), mtime)


def validate(sc: "Scenario") -> None:
    """Cross-field rules of the prior keys (called by scenario.validate)."""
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
            raise _error(f"eve_prior_sigmas_m: needs one sigma per centre ({len(cs)}), "
                         f"got {len(ss)}")
        for i, s in enumerate(ss):
            if not s > 0:
                raise _error(f"eve_prior_sigmas_m[{i}]: must be > 0, got {s:g}")
            if not MIN_SIGMA_M <= s < math.inf:  # smaller: the weights are not finite
                raise _error(f"eve_prior_sigmas_m[{i}]: must be finite and >= {MIN_SIGMA_M:g} m "
                             f"(the prior's weights), got {s:g}")
        if ws:
            if len(ws) != len(cs):
                raise _error(f"eve_prior_weights: needs one weight per centre ({len(cs)}), "
                             f"got {len(ws)}")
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
        if not sc.eve_prior_file and not sc.eve_prior_grid_m:
            raise _error("eve_prior_file: the grid prior needs a CSV file x_m,y_m,weight")
        if sc.eve_prior_grid_m:
            for i, r in enumerate(sc.eve_prior_grid_m):
                if len(r) != 3:
                    raise _error(f"eve_prior_grid_m[{i}]: needs [x_m, y_m, weight], "
                                 f"got {list(r)!r}")
                if r[2] < 0:
                    raise _error(f"eve_prior_grid_m[{i}]: weight must be >= 0, got {r[2]:g}")
        grid_rows(sc)
    if kind != "grid" and (sc.eve_prior_file or sc.eve_prior_grid_m):
        key = "eve_prior_file" if sc.eve_prior_file else "eve_prior_grid_m"
        raise _error(f"{key}: only the grid prior reads a file or rows (eve_prior is {kind!r})")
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
        gp, gw = grid_rows(sc)
        from scipy.spatial import cKDTree

        _, idx = cKDTree(gp).query(pts)
        w = gw[idx]
        total = w.sum()
        if not total > 0:
            raise _error(f"eve_prior_file: {sc.eve_prior_file or 'eve_prior_grid_m'}: puts no "
                         "weight on Eve's region")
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
    total = w.sum()
    if not (np.isfinite(top) and np.all(np.isfinite(w)) and total > 0):
        raise _error(f"eve_prior: {spec(sc)}: the weights are not finite numbers with a "
                     "positive sum")
    return w / total


def describe(sc: "Scenario") -> str:
    """The prior's name as plans and reports print it."""
    kind = sc.eve_prior
    if kind == "uniform":
        return "uniform over E"
    if kind == "grid":
        return f"weight grid {sc.eve_prior_file or '(inline rows)'}, truncated to E"
    parts = [f"({c[0]:g}, {c[1]:g}) m sigma {s:g} m" for c, s in
             zip(sc.eve_prior_centres_m, sc.eve_prior_sigmas_m)]
    if kind == "gaussian":
        return f"gaussian at {parts[0]}, truncated to E"
    ws = sc.eve_prior_weights or (1.0,) * len(parts)
    terms = "; ".join(f"{w:g} x {p}" for w, p in zip(ws, parts))
    return f"mixture of {terms}, truncated to E"


def spec(sc: "Scenario") -> str:
    """The prior as one line that `parse` reads back (the `prior` parameter and message field)."""
    kind = sc.eve_prior
    if kind == "uniform":
        return "uniform"
    if kind == "grid":
        return f"grid({sc.eve_prior_file})" if sc.eve_prior_file else \
            f"grid(inline, {len(sc.eve_prior_grid_m)} rows)"
    terms = [f"gaussian(x={c[0]:.17g}, y={c[1]:.17g}, sigma={s:.17g})"
             for c, s in zip(sc.eve_prior_centres_m, sc.eve_prior_sigmas_m)]
    if kind == "gaussian":
        return terms[0]
    ws = sc.eve_prior_weights or (1.0,) * len(terms)
    return "mixture(" + " + ".join(f"{w:.17g}*{t}" for w, t in zip(ws, terms)) + ")"


_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
_GAUSS = re.compile(r"\s*gaussian\(\s*x\s*=\s*" + _NUM + r"\s*,\s*y\s*=\s*" + _NUM
                    + r"\s*,\s*sigma\s*=\s*" + _NUM + r"\s*\)\s*$")
_TERM = re.compile(r"\s*(?:" + _NUM + r"\s*\*)?(.*)$", re.S)


def parse(text: str, key: str = "prior") -> dict:
    """The scenario keys (all of `KEYS`) of a one-line prior; ScenarioError naming `key`.
    The values are checked further (sigma > 0, centre in E) by the scenario's validation."""
    t = text.strip() if isinstance(text, str) else ""
    out: dict = {"eve_prior": "uniform", "eve_prior_centres_m": [], "eve_prior_sigmas_m": [],
                 "eve_prior_weights": [], "eve_prior_file": "", "eve_prior_grid_m": []}
    form = ('"uniform", "gaussian(x=X, y=Y, sigma=S)", "mixture(W*gaussian(...) + ...)" '
            'or "grid(FILE.csv)"')
    if t == "uniform":
        return out
    if t.startswith("grid(") and t.endswith(")") and t[5:-1].strip():
        out.update(eve_prior="grid", eve_prior_file=t[5:-1].strip())
        return out
    if t.startswith("mixture(") and t.endswith(")"):
        out["eve_prior"] = "mixture"
        parts = re.split(r"\)\s*\+", t[8:-1])  # "... sigma=S) + W*gaussian(..."
        terms = [p + ")" for p in parts[:-1]] + parts[-1:]
    else:
        out["eve_prior"] = "gaussian"
        terms = [t]
    for term in terms:
        m = _TERM.match(term)
        g = _GAUSS.match(m.group(2)) if m else None
        if g is None or (out["eve_prior"] == "gaussian" and m.group(1)):
            raise _error(f"{key}: {text!r} is not a prior; write {form}")
        out["eve_prior_centres_m"].append([float(g.group(1)), float(g.group(2))])
        out["eve_prior_sigmas_m"].append(float(g.group(3)))
        if out["eve_prior"] == "mixture":
            out["eve_prior_weights"].append(float(m.group(1)) if m.group(1) else 1.0)
    return out
