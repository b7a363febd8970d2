"""Eve's uncertainty region E (MODEL.md section 1) and its two point sets (section 4).

E is the ground ellipse |p - w_a| + |p - w_b| <= 2a minus guard discs around Alice and Bob.
The optimizer uses a small stratified sample; every reported number uses the evaluation
grid (>= 10,000 points, or 5 m spacing).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # a type only: scenario.py imports this module (arrows point down)
    from .scenario import Scenario

#: Fixed seed: the optimization sample is part of the result, so it must be reproducible.
SAMPLE_SEED = 20190601
MIN_EVAL_POINTS = 10_000
#: Most lattice points (over the ellipse's bounding box) one grid may have: about 64 MB of
#: coordinates; a finer grid is refused by scenario validation before anything is allocated.
MAX_LATTICE_POINTS = 4_000_000
#: Eve's region must keep at least this share of the ellipse (guards may not swallow it).
MIN_REGION_SHARE = 0.01
#: Refinements of the evaluation grid's spacing (each / 1.25) before giving up.
_MAX_REFINEMENTS = 60


@dataclass(frozen=True)
class RegionGeometry:
    alice_xy: tuple[float, float]
    bob_xy: tuple[float, float]
    a_m: float
    guard_alice_m: float
    guard_bob_m: float

    @classmethod
    def of(cls, sc: Scenario) -> "RegionGeometry":
        return cls(tuple(sc.alice_m[:2]), tuple(sc.bob_m[:2]), sc.ellipse_a_m,
                   sc.guard_alice_m, sc.guard_bob_m)

    def contains(self, p_xy: np.ndarray) -> np.ndarray:
        """True where a ground point lies in E (inside the ellipse, outside both guards)."""
        p = np.asarray(p_xy, float)
        da = np.linalg.norm(p - np.array(self.alice_xy), axis=-1)
        db = np.linalg.norm(p - np.array(self.bob_xy), axis=-1)
        return (da + db <= 2.0 * self.a_m) & (da >= self.guard_alice_m) & (db >= self.guard_bob_m)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        """Center, unit major axis, semi-axes (a, b) and the axis angle of the ellipse."""
        fa, fb = np.array(self.alice_xy), np.array(self.bob_xy)
        c = 0.5 * (fa + fb)
        f = 0.5 * np.linalg.norm(fb - fa)
        u = (fb - fa) / (2 * f) if f > 0 else np.array([1.0, 0.0])
        b = float(np.sqrt(self.a_m ** 2 - f ** 2))
        return c, u, self.a_m, b, float(np.arctan2(u[1], u[0]))

    def ellipse_outline(self, n: int = 361) -> np.ndarray:
        """Closed outline of the ground ellipse, shape (n, 2)."""
        c, u, a, b, _ = self.bounding_box()
        v = np.array([-u[1], u[0]])
        t = np.linspace(0, 2 * np.pi, n)
        return c + np.outer(a * np.cos(t), u) + np.outer(b * np.sin(t), v)

    def lattice_size(self, spacing_m: float) -> float:
        """How many points a lattice of this spacing has over the ellipse's bounding box."""
        _, _, a, b, _ = self.bounding_box()
        return math.ceil(2 * a / spacing_m) * math.ceil(2 * b / spacing_m)

    def region_share(self, n: int = 160) -> float:
        """Share of the ellipse left in E by the guard discs (an n x n lattice over its box)."""
        return _region_share_cached(self, int(n))

    def _region_share(self, n: int) -> float:
        c, u, a, b, _ = self.bounding_box()
        v = np.array([-u[1], u[0]])
        t = (np.arange(n) + 0.5) / n * 2 - 1
        gx, gy = np.meshgrid(a * t, b * t, indexing="xy")
        inside = (gx / a) ** 2 + (gy / b) ** 2 <= 1.0 if b > 0 else np.zeros_like(gx, bool)
        pts = c + gx[inside][:, None] * u + gy[inside][:, None] * v
        return float(self.contains(pts).sum() / max(1, inside.sum()))

    def _lattice(self, spacing_m: float, jitter: np.random.Generator | None) -> np.ndarray:
        size = self.lattice_size(spacing_m)
        if not size <= MAX_LATTICE_POINTS:
            raise ValueError(f"a {spacing_m:g} m lattice over Eve's region needs {size:.3g} "
                             "points "
                             f"(at most {MAX_LATTICE_POINTS} fit)")
        c, u, a, b, _ = self.bounding_box()
        v = np.array([-u[1], u[0]])
        xs = np.arange(-a + spacing_m / 2, a, spacing_m)
        ys = np.arange(-b + spacing_m / 2, b, spacing_m)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        local = np.stack([gx.ravel(), gy.ravel()], axis=1)
        if jitter is not None:
            local = local + jitter.uniform(-0.5, 0.5, local.shape) * spacing_m
        pts = c + local[:, :1] * u + local[:, 1:] * v
        return pts[self.contains(pts)]

    def evaluation_grid(self, spacing_m: float = 5.0) -> np.ndarray:
        """Regular grid of cell centres inside E, refined until it has >= 10,000 points."""
        return _eval_grid_cached(self, float(spacing_m))

    def evaluation_spacing_m(self, spacing_m: float = 5.0) -> float:
        """The spacing evaluation_grid(spacing_m) uses: refined until >= 10,000 points."""
        return _spacing_cached(self, float(spacing_m))

    def optimization_sample(self, n_points: int) -> np.ndarray:
        """Stratified sample: one jittered point per lattice cell, about n_points in all."""
        return _opt_sample_cached(self, int(n_points))


def _spacing_used(geo: RegionGeometry, spacing_m: float) -> float:
    """The requested spacing, refined until the grid has MIN_EVAL_POINTS."""
    s = spacing_m
    for _ in range(_MAX_REFINEMENTS):
        if len(geo._lattice(s, None)) >= MIN_EVAL_POINTS:
            return s
        s /= 1.25
    raise ValueError(f"Eve's region holds fewer than {MIN_EVAL_POINTS} grid points even at "
                     f"{s:.3g} m spacing (is it empty?)")


@lru_cache(maxsize=256)
def _region_share_cached(geo: RegionGeometry, n: int) -> float:
    return geo._region_share(n)


@lru_cache(maxsize=16)
def _spacing_cached(geo: RegionGeometry, spacing_m: float) -> float:
    return _spacing_used(geo, spacing_m)


@lru_cache(maxsize=16)
def _eval_grid_cached(geo: RegionGeometry, spacing_m: float) -> np.ndarray:
    pts = geo._lattice(_spacing_cached(geo, spacing_m), None)
    pts.setflags(write=False)
    return pts


@lru_cache(maxsize=16)
def _opt_sample_cached(geo: RegionGeometry, n_points: int) -> np.ndarray:
    c, u, a, b, _ = geo.bounding_box()
    # Choose the cell size from the area so the count lands near n_points.
    est_area = np.pi * a * b
    spacing = float(np.sqrt(est_area / max(n_points, 1)))
    for _ in range(30):
        pts = geo._lattice(spacing, np.random.default_rng(SAMPLE_SEED))
        if len(pts) >= n_points or spacing < 1e-3:
            break
        spacing *= 0.97
    pts.setflags(write=False)
    return pts
