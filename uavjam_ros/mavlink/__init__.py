"""MAVLink bridge (issue 4): mission items from a plan, mission files, upload and verify.

`geo` converts local metres to WGS84 about a home, `mission` builds the mission items,
`files` writes `.waypoints`, `.plan` and the power sidecar, `protocol` speaks the MAVLink 2
mission protocol. Nothing here imports rclpy.
"""
from __future__ import annotations

import os

# pymavlink picks MAVLink 1 or 2 when it is first imported; every module of this package
# imports pymavlink only after this line has run.
os.environ.setdefault("MAVLINK20", "1")
