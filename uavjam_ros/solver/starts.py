"""Starts of Algorithm 1 (MODEL.md section 6): the `--init` forms, parsed once, and the
default starts (the straight line, and hovering where one slot of jamming helps most)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import baselines, geometry, models
from ..errors import StartError
from ..objectives import Objective
from ..scenario import Scenario
from .problem import ELLIPSE_WATCH_M, ProblemData


@dataclass(frozen=True)
class Start:
    """A parsed start: the path (`straight`, or hover above `hover_xy_m`) and the jamming
    power of every slot (None: the average)."""

    text: str
    hover_xy_m: tuple[float, float] | None
    jam_w: float | None


def parse_start(sc: Scenario, text: str) -> Start:
    """`straight` or `hover:X,Y`, optionally `/jam=W` (0 <= W <= average) or `/nojam`."""
    if not isinstance(text, str):
        raise StartError(f"init: must be a string like straight or hover:X,Y, got {text!r}")
    path, _, flag = text.partition("/")
    jam: float | None = None
    if flag == "nojam":
        jam = 0.0
    elif flag.startswith("jam="):
        try:
            jam = float(flag[4:])
        except ValueError:
            jam = math.nan
        if not (0.0 <= jam <= sc.uav_power_avg_w):
            raise StartError(f"init: /jam=W needs 0 <= W <= {sc.uav_power_avg_w:g} W, "
                             f"got {text!r}")
    elif flag:
        raise StartError(f"init: the suffix must be /jam=W or /nojam, got {text!r}")
    if path == "straight":
        return Start(text, None, jam)
    if path.startswith("hover:"):
        try:
            x, y = (float(v) for v in path.split(":", 1)[1].split(","))
        except ValueError:
            raise StartError(f"init: expected hover:X,Y with two numbers, got {text!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise StartError(f"init: expected hover:X,Y with finite numbers, got {text!r}")
        return Start(text, (x, y), jam)
    raise StartError(f"init: must be 'straight' or 'hover:X,Y' (optionally /jam=W or /nojam), "
                     f"got {text!r}")


def initial_point(d: ProblemData, init: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feasible starts: `straight` (MODEL.md section 6) or `hover:X,Y` (fly there, hover,
    fly on in time), with average powers; a suffix `/jam=W` starts with P_u = W in every
    slot instead (0 <= W <= the average), `/nojam` with P_u = 0."""
    sc = d.sc
    start = parse_start(sc, init)
    pa, pu = baselines.constant_powers(sc)
    if start.jam_w is not None:
        pu = np.full_like(pu, start.jam_w)
    if start.hover_xy_m is None:
        return baselines.straight_path(sc), pa, pu
    q = baselines.hover_path(sc, inside_ellipse(d, np.array(start.hover_xy_m)))
    return q, pa, pu


def inside_ellipse(d: ProblemData, p: np.ndarray) -> np.ndarray:
    """Pull a hover point toward the ellipse centre until the UAV may hover there."""
    c = 0.5 * (d.alice + d.bob)

    def inside(x):
        return geometry.ellipse_slack_m(x, d.alice, d.bob, d.sc.ellipse_a_m, d.h_m) >= 1e-3

    if inside(p):
        return p
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inside(c + mid * (p - c)) else (lo, mid)
    return c + lo * (p - c)


#: best_hover_start's brute force: UAV positions on this grid, and this many jamming levels.
HOVER_GRID_M = 20.0
HOVER_LEVELS = 24


def best_hover_start(d: ProblemData, grid_m: float = HOVER_GRID_M, levels: int = HOVER_LEVELS
                     ) -> tuple[str, float]:
    """Where one slot of jamming helps most: brute force over UAV positions (a grid inside
    the ellipse) and jamming levels, with P_a at its average, of the slot's objective on the
    optimizer's points. Returns (`hover:X,Y/jam=W`, that slot's objective in bits)."""
    sc = d.sc
    c = 0.5 * (d.alice + d.bob)
    a = sc.ellipse_a_m
    xs = np.arange(c[0] - a, c[0] + a + grid_m, grid_m)
    ys = np.arange(c[1] - a, c[1] + a + grid_m, grid_m)
    q = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    q = q[geometry.ellipse_slack_m(q, d.alice, d.bob, a, d.h_m) > ELLIPSE_WATCH_M]
    pa = np.full(len(q), d.pa_avg)
    best = (-1.0, q[0], 0.0)
    for pu_w in np.concatenate([[0.0], np.geomspace(1e-4 * d.pu_avg, d.pu_max, levels)]):
        pu = np.full(len(q), pu_w)
        s = np.maximum(0.0, d.rates(q, pa, pu)["f"])
        val = s.min(axis=1) if d.objective == Objective.WORST else s @ d.weights
        i = int(np.argmax(val))
        if val[i] > best[0]:
            best = (float(val[i]), q[i], float(min(pu_w, d.pu_avg)))
    v, p, w = best
    return f"hover:{p[0]:.6g},{p[1]:.6g}/jam={w:.6g}", v / models.LN2


def default_inits(d: ProblemData) -> list[str]:
    """Several feasible starts (the start decides a lot; MODEL.md section 6): the paper's
    straight line at average powers, and starts that hover where jamming helps most with
    little jamming (the optimum jams very sparingly: it reaches Bob too)."""
    if d.objective == Objective.PAPER:
        return ["straight"]
    low = f"/jam={0.005 * d.pu_avg:.6g}"
    hover, _ = best_hover_start(d)
    if d.objective == Objective.KNOWN:
        e = d.points[0]
        return [hover, f"hover:{e[0]:.6g},{e[1]:.6g}", "straight"]
    return [hover, "straight" + low, "straight"]
