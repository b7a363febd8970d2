"""A fleet of jammers (issue 18 item 5): one planner, one monitor summing every vehicle's
jamming, and one sim_uav (or, autopilot:=sitl, one mavlink_bridge) per vehicle in its
namespace (the scenario's vehicle ids, uav0/, uav1/, ...).

    ros2 launch uavjam_ros fleet.launch.py uavs:=2 time_scale:=20.0
    ros2 launch uavjam_ros fleet.launch.py uavs:=2 autopilot:=sitl sitl_instance_base:=1

The nodes are uavjam_ros.nodes.fleet_stack.fleet_nodes(scenario, ...), which the tests start
as processes; `uavs` must be the scenario's number of vehicles (a check, not a choice). The
SITL instances (ports 5760 + 10 * instance, system ids 1..K) are started by the user (or by
`uavjam demo --uavs K --autopilot sitl`, which starts these nodes too). Each bridge flies its
vehicle's plan on a goal to /<id>/mavlink_bridge/fly_plan; the bridges fly on one slot clock
(they hold at their starts until all are there, slot 0 is one wall time agreed on
/uavjam/fleet_events) and all RTL when one fails.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from uavjam_ros.nodes.fleet_stack import fleet_nodes
from uavjam_ros.objectives import Objective
from uavjam_ros.scenario import load_scenario

PACKAGE = "uavjam_ros"


def _nodes(context, *args, **kwargs):
    share = get_package_share_directory(PACKAGE)
    params_file = os.path.join(share, "config", "nodes.yaml")
    arg = {k: LaunchConfiguration(k).perform(context) for k, _, _ in ARGUMENTS}
    scenario_file = arg["scenario_file"] or os.path.join(share, "config", "scenarios",
                                                         "fleet_short.yaml")
    sc = load_scenario(scenario_file)
    if sc.k != int(arg["uavs"]):
        raise RuntimeError(f"uavs:={arg['uavs']} but {scenario_file} has {sc.k} vehicles")
    extra = {"planner": {"scenario_file": scenario_file, "objective": arg["objective"],
                         "plan_store_path": arg["plan_store_path"]},
             "sim_uav": {"time_scale": float(arg["time_scale"])}}
    return [Node(package=PACKAGE, executable=exe, name=exe, namespace=ns, output="screen",
                 parameters=[params_file, {**params, **extra.get(exe, {})}])
            for exe, ns, params in fleet_nodes(sc, arg["autopilot"],
                                               int(arg["sitl_instance_base"]))]


#: (name, default, description) of every launch argument.
ARGUMENTS = (
    ("uavs", "2", "vehicles, K"),
    ("autopilot", "sim", "sim | sitl"),
    ("scenario_file", "", "fleet scenario YAML; empty = fleet_short.yaml"),
    ("objective", Objective.EXPECTED.value, "expected | known | coverage | straight | hover"),
    ("time_scale", "1.0", "simulated seconds per wall-clock second"),
    ("plan_store_path", "~/.ros/uavjam/fleet_plan.json", "where accepted plans are persisted"),
    ("sitl_instance_base", "1", "SITL instance of the first vehicle (sitl only)"),
)


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in ARGUMENTS] + [OpaqueFunction(function=_nodes)])
