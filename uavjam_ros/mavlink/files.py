"""Mission files: QGC WPL 110 `.waypoints`, QGroundControl `.plan`, and the power sidecar.

Every format is rendered in memory first, then all files are written into a temporary folder
beside the destination and moved into place, so that a failure leaves no partial file and
`--format all` leaves all of them or none of the new ones.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..errors import ExportError
from . import mission as mm
from .mission import Mission, MissionItem
from ..planfile import Plan

FORMATS = ("waypoints", "plan")
SIDECAR_SCHEMA = "uavjam.mission-power/1"
#: QGC `.plan` firmwareType values (MAV_AUTOPILOT): ArduPilot 3, PX4 12.
FIRMWARE_TYPE = {"ardupilot": 3, "px4": 12}
VEHICLE_TYPE_QUADROTOR = 2
#: Files store the float-coordinate frames; the INT frames are a wire-format detail.
_FILE_FRAME = {mm.MAV_FRAME_GLOBAL_INT: mm.MAV_FRAME_GLOBAL,
               mm.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mm.MAV_FRAME_GLOBAL_RELATIVE_ALT,
               11: 10}  # GLOBAL_TERRAIN_ALT_INT -> GLOBAL_TERRAIN_ALT
_COORD_FRAMES = {mm.MAV_FRAME_GLOBAL, mm.MAV_FRAME_GLOBAL_RELATIVE_ALT, 10}


def file_frame(frame: int) -> int:
    return _FILE_FRAME.get(int(frame), int(frame))


def _num(v: float) -> str:
    """A float32 value in text that reads back to the same float32 (9 significant digits)."""
    if isinstance(v, float) and math.isnan(v):
        return "NaN"
    s = f"{float(v):.9g}"
    return s if any(c in s for c in ".en") else s + ".0"


def _deg(e7: int) -> str:
    """degE7 as decimal degrees, exactly (seven decimals)."""
    sign = "-" if e7 < 0 else ""
    a = abs(int(e7))
    return f"{sign}{a // 10_000_000}.{a % 10_000_000:07d}"


def waypoints_text(mission: Mission) -> str:
    """QGC WPL 110: a header line, then `seq current frame command p1 p2 p3 p4 lat lon alt
    autocontinue`, tab separated; line 0 is home (Mission Planner's convention)."""
    lines = ["QGC WPL 110"]
    for it in mission.items_with_home():
        current = 1 if it.seq == 0 else 0
        lines.append("\t".join([
            str(it.seq), str(current), str(file_frame(it.frame)), str(it.command),
            _num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
            _deg(it.x), _deg(it.y), _num(it.z), str(it.autocontinue)]))
    return "\n".join(lines) + "\n"


def _json_num(v: float) -> float | None:
    return None if isinstance(v, float) and math.isnan(v) else v


def plan_document(mission: Mission) -> dict[str, Any]:
    """A QGroundControl plan: fileType Plan, version 1, mission version 2. Home goes in
    plannedHomePosition, not in the items (QGC adds it itself when uploading to ArduPilot)."""
    items = []
    ardupilot = mission.options.autopilot == "ardupilot"
    body = [it for it in mission.items if not (ardupilot and it.seq == 0)]
    for n, it in enumerate(body, start=1):
        frame = file_frame(it.frame)
        coord = frame in _COORD_FRAMES
        lat = it.x / 1e7 if coord else 0.0
        lon = it.y / 1e7 if coord else 0.0
        entry: dict[str, Any] = {
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": n,
            "frame": frame,
            "params": [_json_num(it.param1), _json_num(it.param2), _json_num(it.param3),
                       _json_num(it.param4), lat, lon, _json_num(it.z)],
            "type": "SimpleItem",
        }
        if coord:
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": _json_num(it.z),
                          "AltitudeMode": 1})  # 1: relative to home
        items.append(entry)
    speeds = [it.param2 for it in mission.items if it.command == mm.MAV_CMD_DO_CHANGE_SPEED]
    cruise = float(max(speeds)) if speeds else 5.0
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "uavjam",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_TYPE[mission.options.autopilot],
            "vehicleType": VEHICLE_TYPE_QUADROTOR,
            "cruiseSpeed": cruise,
            "hoverSpeed": cruise,
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": mission.home.as_list(),
            "items": items,
        },
    }


def plan_text(mission: Mission) -> str:
    return json.dumps(plan_document(mission), indent=4, allow_nan=False) + "\n"


def sidecar_document(plan: Plan, mission: Mission) -> dict[str, Any]:
    """The exact per-slot power schedule, and what the mission does with it."""
    o = mission.options
    step = 0.05 * mission.power_full_scale_w if o.power_step_w is None else o.power_step_w
    return {
        "schema": SIDECAR_SCHEMA,
        "plan_id": mission.plan_id,
        "objective": plan.objective,
        "autopilot": o.autopilot,
        "home": {"lat_deg": o.home.lat_deg, "lon_deg": o.home.lon_deg, "alt_m": o.home.alt_m},
        "slot_s": float(plan.slot_s),
        "servo": {"channel": o.servo_channel, "pwm_min_us": o.pwm_min_us,
                  "pwm_max_us": o.pwm_max_us,
                  "power_full_scale_w": mission.power_full_scale_w, "power_step_w": float(step),
                  "power_encoding": o.power_encoding, "pwm_floor_us": o.floor_pwm_us,
                  "power_floor_db": o.power_floor_db, "power_step_db": o.power_step_db},
        "slots": {
            "t_s": plan.t_s.tolist(),
            "x_m": plan.q_xy_m[:, 0].tolist(),
            "y_m": plan.q_xy_m[:, 1].tolist(),
            "jam_power_w": np.asarray(plan.jam_power_w, float).tolist(),
            "source_power_w": np.asarray(plan.source_power_w, float).tolist(),
            "pwm_us": mission.pwm_per_slot_us,
            "pwm_power_w": mission.power_per_slot_w,
        },
        "servo_events": mission.servo_events,
        "waypoint_slots": [{"seq": s, "slot": k} for s, k in mission.waypoint_slots],
        "merge": mission.report(),
    }


def sidecar_text(plan: Plan, mission: Mission) -> str:
    return json.dumps(sidecar_document(plan, mission), indent=1, allow_nan=False) + "\n"


def render(plan: Plan, mission: Mission, formats: Iterable[str], stem: str) -> dict[str, str]:
    """File name -> content for the asked formats, plus the power sidecar."""
    wanted = list(formats)
    bad = [f for f in wanted if f not in FORMATS]
    if bad:
        raise ExportError(f"format: must be waypoints, plan or all, got {bad[0]!r}")
    out: dict[str, str] = {}
    if "waypoints" in wanted:
        out[f"{stem}.waypoints"] = waypoints_text(mission)
    if "plan" in wanted:
        out[f"{stem}.plan"] = plan_text(mission)
    out[f"{stem}.power.json"] = sidecar_text(plan, mission)
    return out


def write_all(out_dir: str | Path, files: dict[str, str]) -> list[Path]:
    """Write every file or none: stage them in a temporary folder inside `out_dir`, fsync,
    then rename each into place (renames within one file system do not fail half-way)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ExportError(f"out: {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".uavjam-export.", dir=out))
    except OSError as e:
        raise ExportError(f"out: cannot write to {out}: {e.strerror or e}") from None
    written: list[Path] = []
    try:
        for name, text in files.items():
            with open(stage / name, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        for name in files:
            os.replace(stage / name, out / name)
            written.append(out / name)
    except OSError as e:
        raise ExportError(f"out: cannot write to {out}: {e.strerror or e}") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return written


def export(plan: Plan, mission: Mission, out_dir: str | Path, formats: Iterable[str] = FORMATS,
           stem: str = "mission") -> list[Path]:
    """Render and write the mission files; returns their paths."""
    return write_all(out_dir, render(plan, mission, formats, stem))


# ---- readers (for checks: what a ground station would load back) -------------------------
def read_plan_items(path: str | Path) -> tuple[list[float], list[dict[str, Any]]]:
    """plannedHomePosition and items of a `.plan` file."""
    d = json.loads(Path(path).read_text())
    if d.get("fileType") != "Plan" or d.get("version") != 1 or d["mission"].get("version") != 2:
        raise ExportError(f"{path}: not a QGroundControl plan "
                          "(fileType Plan, version 1, mission 2)")
    return d["mission"]["plannedHomePosition"], d["mission"]["items"]


def item_from_plan_entry(seq: int, e: dict[str, Any]) -> MissionItem:
    """A `.plan` SimpleItem back to a MissionItem on the wire (INT frame, degE7)."""
    inv = {v: k for k, v in _FILE_FRAME.items()}
    p = [math.nan if v is None else float(v) for v in e["params"]]
    frame = int(e["frame"])
    coord = frame in _COORD_FRAMES
    return MissionItem.make(seq, inv.get(frame, frame), int(e["command"]), (p[0], p[1], p[2],
                                                                            p[3]),
                            int(round(p[4] * 1e7)) if coord else 0,
                            int(round(p[5] * 1e7)) if coord else 0, p[6],
                            autocontinue=int(bool(e.get("autoContinue", True))))
