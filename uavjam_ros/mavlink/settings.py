"""Bridge settings: one flat set of keys shared by `config/mavlink.yaml` (the node's
parameters), the CLI options and the library's MissionOptions, so the three cannot drift."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..errors import HomeError, MissionBuildError
from ..resources import default_file
from .geo import CMAC, Home
from .mission import MissionOptions

#: Key -> default. Sentinels: power_full_scale_w <= 0 means the scenario's peak UAV power;
#: power_step_w < 0 means 5 % of full scale.
DEFAULTS: dict[str, Any] = {
    "home_lat_deg": CMAC.lat_deg,
    "home_lon_deg": CMAC.lon_deg,
    "home_alt_m": CMAC.alt_m,
    "autopilot": "ardupilot",
    "end_action": "rtl",
    "tolerance_m": 1.0,
    "servo_channel": 9,
    "pwm_min_us": 1000,
    "pwm_max_us": 2000,
    "power_full_scale_w": 0.0,
    "power_step_w": -1.0,
    "max_items": 700,
}

#: Power-encoding keys (issue 10), optional everywhere: the bridge node's parameter list is
#: DEFAULTS, and a caller that does not pass these gets the defaults. pwm_floor_us <= 0: a
#: tenth of the PWM span above pwm_min_us.
ENCODING_DEFAULTS: dict[str, Any] = {
    "power_encoding": "dbm",
    "pwm_floor_us": 0,
    "power_floor_db": 60.0,
    "power_step_db": 0.25,
}

DEFAULT_CONFIG_PATH = default_file("mavlink.yaml")


def mission_options(values: Mapping[str, Any]) -> MissionOptions:
    """MissionOptions from flat keys (missing keys take DEFAULTS). Raises HomeError or
    MissionBuildError with a one-line message."""
    known = {**DEFAULTS, **ENCODING_DEFAULTS}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise MissionBuildError(f"{unknown[0]}: unknown mission setting (known: "
                                f"{', '.join(known)})")
    v = {**known, **{k: x for k, x in values.items() if x is not None}}
    for k in ("home_lat_deg", "home_lon_deg", "home_alt_m", "tolerance_m", "power_full_scale_w",
              "power_step_w", "power_floor_db", "power_step_db"):
        x = v[k]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            err = HomeError if k.startswith("home_") else MissionBuildError
            raise err(f"{k}: must be a finite number, got {x!r}")
    home = Home(float(v["home_lat_deg"]), float(v["home_lon_deg"]), float(v["home_alt_m"]))
    full = float(v["power_full_scale_w"])
    step = float(v["power_step_w"])
    return MissionOptions(
        autopilot=str(v["autopilot"]), home=home, tolerance_m=float(v["tolerance_m"]),
        end_action=str(v["end_action"]), servo_channel=_whole("servo_channel", v["servo_channel"]),
        pwm_min_us=_whole("pwm_min_us", v["pwm_min_us"]), pwm_max_us=_whole("pwm_max_us",
                                                                            v["pwm_max_us"]),
        power_full_scale_w=full if full > 0 else None, power_step_w=step if step >= 0 else None,
        max_items=_whole("max_items", v["max_items"]), power_encoding=str(v["power_encoding"]),
        pwm_floor_us=floor_us if (floor_us := _whole("pwm_floor_us",
                                                     v["pwm_floor_us"])) > 0 else None,
        power_floor_db=float(v["power_floor_db"]), power_step_db=float(v["power_step_db"]))


def _whole(name: str, x: Any) -> int:
    if isinstance(x, bool) or not isinstance(x, (int,
                                                 float)) or not math.isfinite(x) or x != int(x):
        raise MissionBuildError(f"{name}: must be a whole number, got {x!r}")
    return int(x)


def load_config(path: str | Path, node_name: str = "mavlink_bridge") -> dict[str, Any]:
    """The `ros__parameters` of `node_name` in a ROS parameter file, as a flat dict."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except FileNotFoundError:
        raise MissionBuildError(f"config: file not found: {p}") from None
    except (OSError, yaml.YAMLError) as e:
        raise MissionBuildError(f"config: cannot read {p}: {str(e).splitlines()[0]}") from None
    node = data.get(node_name, data.get("/" + node_name)) if isinstance(data, dict) else None
    params = node.get("ros__parameters") if isinstance(node, dict) else None
    if not isinstance(params, dict):
        raise MissionBuildError(f"config: {p} has no {node_name}.ros__parameters mapping")
    return dict(params)


def load_encoding_config(path: str | Path) -> dict[str, Any]:
    """The `uavjam_mission` block of a parameter file (encoding keys); {} when absent."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return {}  # load_config has already reported an unreadable file
    node = data.get("uavjam_mission") if isinstance(data, dict) else None
    params = node.get("ros__parameters") if isinstance(node, dict) else None
    if not isinstance(params, dict):
        return {}
    unknown = sorted(set(params) - set(ENCODING_DEFAULTS))
    if unknown:
        raise MissionBuildError(f"config: {path}: uavjam_mission: unknown key {unknown[0]!r} "
                                f"(known: {', '.join(ENCODING_DEFAULTS)})")
    return dict(params)
