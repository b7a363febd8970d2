"""The nodes of a fleet's stack (issue 18 item 5), without ROS: one planner and one monitor at
the root, one sim_uav (or mavlink_bridge) per vehicle in its namespace (its id). The launch
file (launch/fleet.launch.py) and the tests start exactly these."""
from __future__ import annotations

from typing import Any

from ..mavlink.sitl import Sitl
from ..scenario import Scenario

AUTOPILOTS = ("sim", "sitl")


def fleet_nodes(sc: Scenario, autopilot: str = "sim", sitl_instance_base: int = 0
                ) -> list[tuple[str, str, dict[str, Any]]]:
    """(executable, namespace, parameters) of every node; a vehicle's simulator holds at its
    start, a vehicle's bridge talks to SITL instance base + k (its own port; the SITLs are
    started with system ids 1..K by whoever starts them) and flies its plan on a ~/fly_plan
    goal, holding at its start until every bridge's vehicle is at its own: slot 0 is one
    wall time for all (bridge_core.FLEET_TOPIC), and one vehicle's failure sends all to RTL."""
    if autopilot not in AUTOPILOTS:
        raise ValueError(f"autopilot: {autopilot!r} is not one of {', '.join(AUTOPILOTS)}")
    out: list[tuple[str, str, dict[str, Any]]] = [
        ("planner", "", {}), ("monitor", "", {"vehicle_ids": ",".join(sc.vehicle_ids)})]
    for k, u in enumerate(sc.fleet):
        if autopilot == "sitl":
            out.append(("mavlink_bridge", u.id, {"url": Sitl(instance=sitl_instance_base + k).url,
                                                 "fly_mode": "offboard", "vehicle_id": u.id,
                                                 "fleet_vehicles": ",".join(sc.vehicle_ids)}))
        else:
            out.append(("sim_uav", u.id, {"initial_xy_m": [float(x) for x in u.uav_start_m]}))
    return out
