"""Default files shipped with the package (scenarios, sweeps, node and MAVLink parameters).

They are package data: ``uavjam_ros/config`` (in the source tree a link to the repo's
``config/``) is installed inside the package by ``pip install``, a wheel and ``colcon build``
alike, so ``importlib.resources`` finds them wherever the package was imported from. colcon
also installs them to ``share/uavjam_ros/config`` for ROS tools (``ros2 launch``).
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

PACKAGE = "uavjam_ros"


def default_file(*parts: str) -> Path:
    """Path of a shipped file under config/, e.g. ``default_file("scenarios", "table1.yaml")``.

    Not checked for existence: whoever reads it reports a missing file in one line, naming
    this path.
    """
    root = resources.files(PACKAGE) / "config"
    if not isinstance(root, Path):  # e.g. a zipped install: there is no file to name
        raise FileNotFoundError(f"{PACKAGE}: package data is not on the file system ({root})")
    return root.joinpath(*parts)
