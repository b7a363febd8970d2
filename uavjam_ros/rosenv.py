"""Environment for spawning ROS 2 node processes: what `scripts/env.sh` sets, for Python.

`ros_environment(domain_id)` returns a copy of `os.environ` with the repo's venv (the ament
prefix of the ROS 2 PyPI wheels) and the built messages (`.ros_ws/install`) on the paths,
`RMW_IMPLEMENTATION=rmw_fastrtps_cpp`, and DDS discovery confined to loopback. Paths are
derived from this file's location (the repo checkout), never hard-coded. When there is no
`.venv` next to the package (e.g. a colcon install on a full ROS 2 system) only the ROS_*
and RMW variables are set and the paths are left as the sourced ROS set-up made them.

This module must not import rclpy: it is used to build the environment rclpy needs.
"""
from __future__ import annotations

import os
from pathlib import Path

#: Domain used when neither the caller nor the environment chooses one.
DEFAULT_DOMAIN_ID = 42
#: The largest ROS_DOMAIN_ID Fast DDS accepts (its ports overflow beyond it).
MAX_DOMAIN_ID = 232
#: Domains picked automatically (demo, tests) come from 1..AUTO_DOMAIN_MAX, which keeps
#: Fast DDS ports (7400 + 250 * id + ...) below the Linux ephemeral range (32768 up).
AUTO_DOMAIN_MAX = 101

REPO_ROOT = Path(__file__).resolve().parent.parent
#: UAVJAM_ROS_DISTRO -> (venv, workspace) folders in the repo, as scripts/setup.sh makes them.
DISTRO_DIRS = {"kilted": (".venv", ".ros_ws"), "jazzy": (".venv-jazzy", ".ros_ws-jazzy")}


def _distro_dirs() -> tuple[str, str]:
    return DISTRO_DIRS.get(os.environ.get("UAVJAM_ROS_DISTRO", "kilted"), DISTRO_DIRS["kilted"])


def _venv_dir() -> Path | None:
    venv = Path(os.environ.get("UAVJAM_VENV", REPO_ROOT / _distro_dirs()[0]))
    return venv if (venv / "bin" / "python").exists() else None


def _site_packages(prefix: Path) -> Path | None:
    found = sorted(prefix.glob("lib/python3.*/site-packages"))
    return found[-1] if found else None


def _prepend(value: str | None, parts: list[str]) -> str:
    old = [p for p in (value or "").split(os.pathsep) if p]
    return os.pathsep.join(parts + [p for p in old if p not in parts])


def ros_paths() -> dict[str, Path]:
    """The prefixes env.sh uses: `venv`, `workspace` (`.ros_ws/install`), if present."""
    paths: dict[str, Path] = {}
    venv = _venv_dir()
    if venv is not None:
        paths["venv"] = venv
    ws = REPO_ROOT / _distro_dirs()[1] / "install"
    if ws.is_dir():
        paths["workspace"] = ws
    return paths


def ros_environment(domain_id: int | None = None) -> dict[str, str]:
    """`os.environ` plus the ROS 2 variables for a node process (see module doc).

    `domain_id` sets ROS_DOMAIN_ID (0..101); None keeps the environment's or uses 42.
    """
    env = dict(os.environ)
    paths = ros_paths()
    venv, ws = paths.get("venv"), paths.get("workspace")
    if venv is not None:
        prefixes = [str(p) for p in (ws, venv) if p is not None]
        env["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes)
        env["CMAKE_PREFIX_PATH"] = os.pathsep.join(prefixes)
        env["VIRTUAL_ENV"] = str(venv)
        env["PATH"] = _prepend(env.get("PATH"), [str(venv / "bin")])
        ld = [str(ws / "lib")] if ws is not None else []
        ld.append(str(venv / "lib"))
        sp = _site_packages(venv)
        if sp is not None:
            ld += [str(d) for d in sorted(sp.glob("ros_*.libs")) if d.is_dir()]
        env["LD_LIBRARY_PATH"] = _prepend(env.get("LD_LIBRARY_PATH"), ld)
        # the wheels' bootstrapper would re-exec every Python to set LD_LIBRARY_PATH
        env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] = "1"
        ws_sp = _site_packages(ws) if ws is not None else None
        if ws_sp is not None:
            env["PYTHONPATH"] = _prepend(env.get("PYTHONPATH"), [str(ws_sp)])
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_STATIC_PEERS"] = ""
    if domain_id is not None:
        if not 0 <= int(domain_id) <= MAX_DOMAIN_ID:
            raise ValueError(f"ROS domain id {domain_id} outside 0..{MAX_DOMAIN_ID}")
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    else:
        env.setdefault("ROS_DOMAIN_ID", str(DEFAULT_DOMAIN_ID))
    return env
