"""RViz outputs of the monitor: the secrecy heat map grid and the marker array."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..metrics import SecrecyEvaluator
from ..region import RegionGeometry
from ..scenario import Scenario
from . import convert
from .convert import FlightPlan, StateSample
from .monitor_core import physics_key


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
        return cls(lo, float(resolution_m), w, h, inside, ev, (physics_key(sc), resolution_m))

    def values(self, s: StateSample, max_bps_hz: float = 0.0) -> tuple[np.ndarray, float]:
        """int8 cells: round(100 * S / scale) inside the region, -1 outside; and the scale."""
        fig, sec = self.evaluator.slot(s.xyz_m[:2], s.source_power_w, s.jam_power_w)
        scale = max_bps_hz if max_bps_hz > 0 else fig.bob_rate_bps_hz
        data = np.full(self.width * self.height, -1, np.int8)
        if scale > 0:
            data[self.inside] = np.clip(np.rint(100.0 * sec / scale), 0, 100).astype(np.int8)
        else:
            data[self.inside] = 0
        return data, float(scale)


# ---- RViz markers ----------------------------------------------------------------------------
def build_markers(sc: Scenario, plan: FlightPlan | None, uav_xyz: np.ndarray | None,
                  stamp: Any = None, jam_power_w: float | None = None) -> Any:
    """MarkerArray: ellipse, guard discs, Alice, Bob, Eve candidates, path, UAV."""
    from geometry_msgs.msg import Pose, Quaternion, Vector3
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    def mk(ns: str, mid: int, mtype: int, rgba: tuple, scale: tuple, xyz=(0.0, 0.0, 0.0)) -> Marker:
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
    ell.points = [convert.point(x, y, 0.0) for x, y in geo.ellipse_outline(181)]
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
    if plan is not None:
        path = mk("path", 0, Marker.LINE_STRIP, (1.0, 1.0, 0.0, 1.0), (1.5, 0, 0))
        path.points = [convert.point(*p) for p in np.vstack([plan.start_xyz_m[None], plan.waypoints_xyz_m])]
        out.markers.append(path)
    if uav_xyz is not None:
        out.markers.append(mk("uav", 0, Marker.SPHERE, (1.0, 0.0, 1.0, 1.0), (10, 10, 4), uav_xyz))
        label = "UAV" if jam_power_w is None else f"UAV {1000 * jam_power_w:.1f} mW"
        out.markers.append(text("uav", 1, label, uav_xyz))
    return out
