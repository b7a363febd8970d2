"""RViz outputs of the monitor: the secrecy heat map grid and the marker array.

The heat map is weighted by the prior over Eve's position (MODEL.md section 4.1) this way:
a cell of Eve's region where the prior's density is below ``PRIOR_SHOWN_SHARE`` of its
largest value over the region is "unknown" (-1, transparent in RViz), like the cells
outside the region: Eve is not expected there, so its secrecy is not drawn. The other
cells keep their secrecy value unscaled (round(100 S / scale)), so a colour means the
same rate whatever the prior. Under the uniform prior every cell of the region is drawn;
a grid prior's zero-weight cells are never drawn. The markers name the prior (a text
marker, ns "prior") and draw a Gaussian's or a mixture's centres with a 1-sigma and a
2-sigma circle (ns "prior_centres").
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import prior
from ..metrics import SecrecyEvaluator
from ..region import RegionGeometry
from ..scenario import Scenario
from . import convert
from .convert import FlightPlan, StateSample
from .monitor_core import physics_key

#: Cells whose prior density is below this share of the largest are drawn as unknown (-1).
PRIOR_SHOWN_SHARE = 1e-3


@dataclass
class HeatGrid:
    """An axis-aligned cell grid over Eve's region, and an evaluator for its cells."""

    origin_xy_m: np.ndarray
    resolution_m: float
    width: int
    height: int
    inside: np.ndarray               # (height*width,) bool, row-major from the origin
    evaluator: SecrecyEvaluator
    key: tuple = field(default=())
    #: Of the inside cells, those the prior lets through (PRIOR_SHOWN_SHARE).
    shown: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    @staticmethod
    def key_for(sc: Scenario, resolution_m: float) -> tuple:
        """What the grid depends on: rebuild it when this changes."""
        return (physics_key(sc), prior.spec(sc), sc.eve_prior_grid_m, float(resolution_m))

    @classmethod
    def of(cls, sc: Scenario, resolution_m: float) -> "HeatGrid":
        geo = RegionGeometry.of(sc)
        outline = geo.ellipse_outline(721)
        lo = np.floor(outline.min(axis=0) / resolution_m) * resolution_m
        hi = np.ceil(outline.max(axis=0) / resolution_m) * resolution_m
        w = max(1, int(round((hi[0] - lo[0]) / resolution_m)))
        h = max(1, int(round((hi[1] - lo[1]) / resolution_m)))
        xs = lo[0] + (np.arange(w) + 0.5) * resolution_m
        ys = lo[1] + (np.arange(h) + 0.5) * resolution_m
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        cells = np.column_stack([gx.ravel(), gy.ravel()])
        inside = geo.contains(cells)
        ev = SecrecyEvaluator(sc, cells[inside])
        dens = ev.weights
        shown = dens >= PRIOR_SHOWN_SHARE * dens.max() if dens.size else np.zeros(0, bool)
        return cls(lo, float(resolution_m), w, h, inside, ev, cls.key_for(sc, resolution_m), shown)

    def values(self, s: StateSample, max_bps_hz: float = 0.0) -> tuple[np.ndarray, float]:
        """int8 cells: round(100 * S / scale) in the region where the prior is not negligible,
        -1 elsewhere; and the scale."""
        fig, sec = self.evaluator.slot(s.xyz_m[:2], s.source_power_w, s.jam_power_w)
        scale = max_bps_hz if max_bps_hz > 0 else fig.bob_rate_bps_hz
        vals = (np.clip(np.rint(100.0 * sec / scale), 0, 100).astype(np.int8) if scale > 0
                else np.zeros(len(sec), np.int8))
        vals[~self.shown] = -1
        data = np.full(self.width * self.height, -1, np.int8)
        data[self.inside] = vals
        return data, float(scale)


# ---- RViz markers ----------------------------------------------------------------------------
def build_markers(sc: Scenario, plan: FlightPlan | None, uav_xyz: np.ndarray | None,
                  stamp: Any = None, jam_power_w: float | None = None) -> Any:
    """MarkerArray: ellipse, guard discs, Alice, Bob, Eve candidates, path, UAV."""
    from geometry_msgs.msg import Pose, Quaternion, Vector3
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    def mk(ns: str, mid: int, mtype: int, rgba: tuple, scale: tuple,
           xyz=(0.0, 0.0, 0.0)) -> Marker:
        m = Marker()
        m.header = convert.header(stamp)
        m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
        m.pose = Pose(position=convert.point(*xyz), orientation=Quaternion(w=1.0))
        m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
        m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
        return m

    def text(ns: str, mid: int, label: str, xyz) -> Marker:
        t = mk(ns, mid, Marker.TEXT_VIEW_FACING, (1, 1, 1, 1), (0, 0, 12.0),
               (xyz[0], xyz[1], xyz[2] + 15.0))
        t.text = label
        return t

    geo = RegionGeometry.of(sc)
    out = MarkerArray()
    ell = mk("ellipse", 0, Marker.LINE_STRIP, (0.2, 0.6, 1.0, 1.0), (2.0, 0, 0))
    ell_xy = geo.ellipse_outline(181)
    ell.points = [convert.point(x, y, 0.0) for x, y in ell_xy]
    out.markers.append(ell)
    for i, (c, r) in enumerate(((sc.alice_m, sc.guard_alice_m), (sc.bob_m, sc.guard_bob_m))):
        if r > 0:
            out.markers.append(mk("guard_discs", i, Marker.CYLINDER, (1.0, 0.5, 0.0, 0.25),
                                  (2 * r, 2 * r, 0.5), (c[0], c[1], 0.0)))
    for i, (name, c, col) in enumerate((("Alice", sc.alice_m, (0.1, 0.9, 0.1, 1.0)),
                                        ("Bob", sc.bob_m, (0.1, 0.4, 1.0, 1.0)))):
        out.markers.append(mk(name.lower(), 0, Marker.SPHERE, col, (12, 12, 12), c))
        out.markers.append(text(name.lower(), 1, name, c))
    eve = mk("eve_candidates", 0, Marker.SPHERE_LIST, (1.0, 0.1, 0.1, 1.0), (10, 10, 10))
    eve.points = [convert.point(e[0], e[1], 0.0) for e in sc.eve_candidates_m]
    out.markers.append(eve)
    for i, e in enumerate(sc.eve_candidates_m):
        out.markers.append(text("eve_candidates", i + 1, f"Eve {i + 1}", e))
    top = ell_xy[ell_xy[:, 1].argmax()]  # the prior's name above the ellipse
    out.markers.append(text("prior", 0, f"prior: {prior.spec(sc)}", (top[0], top[1] + 20.0, 0.0)))
    for i, (c, sig) in enumerate(zip(sc.eve_prior_centres_m, sc.eve_prior_sigmas_m)):
        out.markers.append(mk("prior_centres", 3 * i, Marker.SPHERE, (1.0, 0.6, 0.9, 1.0),
                              (8, 8, 8), (c[0], c[1], 0.0)))
        for k in (1, 2):
            ring = mk("prior_centres", 3 * i + k, Marker.LINE_STRIP, (1.0, 0.6, 0.9, 0.8 / k),
                      (1.0, 0, 0))
            ang = np.linspace(0.0, 2 * np.pi, 73)
            ring.points = [convert.point(c[0] + k * sig * np.cos(a), c[1] + k * sig * np.sin(a),
                                         0.0)
                           for a in ang]
            out.markers.append(ring)
    if plan is not None:
        path = mk("path", 0, Marker.LINE_STRIP, (1.0, 1.0, 0.0, 1.0), (1.5, 0, 0))
        path.points = _path_points(plan)
        out.markers.append(path)
    if uav_xyz is not None:
        out.markers.append(mk("uav", 0, Marker.SPHERE, (1.0, 0.0, 1.0, 1.0), (10, 10, 4), uav_xyz))
        label = "UAV" if jam_power_w is None else f"UAV {1000 * jam_power_w:.1f} mW"
        out.markers.append(text("uav", 1, label, uav_xyz))
    return out


_path_cache: list = []  # [(plan, points)]: the last plan's path


def _path_points(plan: FlightPlan) -> list:
    """q0, q[0..N-1] as geometry_msgs/Point, built once per plan: the markers go out at
    markers_rate_hz, and a 10,000-slot path rebuilt each time was most of the monitor's CPU."""
    if not _path_cache or _path_cache[0][0] is not plan:
        pts = np.vstack([plan.start_xyz_m[None], plan.waypoints_xyz_m])
        _path_cache[:] = [(plan, [convert.point(*p) for p in pts])]
    return _path_cache[0][1]
