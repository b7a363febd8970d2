"""The monitor's parameters; its figures (per-slot and flight-average secrecy of a stream
of UAV states, ``MonitorCore``) are library code in ``uavjam_ros.flown``, re-exported here;
``monitor_node`` is their adapter."""
from __future__ import annotations

from ..flown import PHYSICS_KEYS, MonitorCore, StatusRecord, physics_key
from .params import ParamSpec, settings_type

__all__ = ["NODE_NAME", "PHYSICS_KEYS", "MonitorCore", "MonitorSettings", "StatusRecord",
           "physics_key", "monitor_specs"]

NODE_NAME = "monitor"


def monitor_specs() -> list[ParamSpec]:
    return [
        ParamSpec("heatmap_resolution_m", 10.0, "Cell size of the secrecy heat map [m].",
                  0.5, 1000.0),
        ParamSpec("heatmap_rate_hz", 2.0, "Wall-clock rate of the heat map [Hz]; 0 = off.",
                  0.0, 100.0),
        ParamSpec("heatmap_max_bps_hz", 0.0, "Secrecy rate drawn as 100 in the heat map "
                  "[bit/s/Hz]; 0 = Bob's rate in the slot.", 0.0, 100.0),
        ParamSpec("markers_rate_hz", 2.0, "Wall-clock rate of the RViz markers [Hz]; 0 = "
                  "only when the plan changes.", 0.0, 100.0),
    ]


#: The monitor's frozen settings, one field per row of monitor_specs().
MonitorSettings = settings_type("MonitorSettings", monitor_specs())
