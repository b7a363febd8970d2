"""MAVLink: mission items from a plan, mission files, upload and verify, and flying a plan.

One concern per module (as MAVSDK-Python splits by capability): `geo` (local metres <->
WGS84), `mission` (the items, pymavlink mavwp's role, and `MissionBuilder`), `files`
(`.waypoints`, `.plan`, the power sidecar), `transport` (connect, heartbeats, send, receive,
signing), `mission_protocol` (the upload/download/verify exchange over a transport, MAVProxy
mission_item_protocol's role), `telemetry` (the autopilot's state), `action` (commands,
modes, arming, take-off), `param`, `offboard` (setpoint streaming), `track` (the planned
track on the slot clock), `report` (flight.csv/json/png and the scoring), `flight` (the
sequence and `fly()`), `sitl` and `fakepeer` (autopilots for tests). Nothing here imports
rclpy; the errors are in `uavjam_ros.errors`.
"""
from __future__ import annotations

import os

# pymavlink picks MAVLink 1 or 2 when it is first imported; every module of this package
# imports pymavlink only after this line has run.
os.environ.setdefault("MAVLINK20", "1")
