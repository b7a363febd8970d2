"""A fleet of jammers (issue 18 item 5): one planner, one monitor summing every vehicle's
jamming, and one sim_uav (or, autopilot:=sitl, one mavlink_bridge) per vehicle in its
namespace (the scenario's vehicle ids, uav0/, uav1/, ...).

    ros2 launch uavjam_ros fleet.launch.py uavs:=2 time_scale:=20.0
    ros2 launch uavjam_ros fleet.launch.py uavs:=2 autopilot:=sitl sitl_instance_base:=1

The nodes are uavjam_ros.nodes.fleet_stack.fleet_nodes(scenario, ...), which the tests start
as processes; `uavs` must be the scenario's number of vehicles (a check, not a choice). The
SITL instances (ports 5760 + 10 * instance, system ids 1..K) are started by the user.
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
    arg = {k: LaunchConfiguration(k).perform(context)
           for k in ("uavs", "autopilot", "scenario_file", "objective", "time_scale",
                     "plan_store_path", "sitl_instance_base")}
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


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("uavs", default_value="2", description="vehicles, K"),
        DeclareLaunchArgument("autopilot", default_value="sim", description="sim | sitl"),
        DeclareLaunchArgument("scenario_file", default_value="",
                              description="fleet scenario YAML; empty = fleet_short.yaml"),
        DeclareLaunchArgument("objective", default_value=Objective.EXPECTED.value,
                              description="expected | known | coverage | straight | hover"),
        DeclareLaunchArgument("time_scale", default_value="1.0",
                              description="simulated seconds per wall-clock second"),
        DeclareLaunchArgument("plan_store_path", default_value="~/.ros/uavjam/fleet_plan.json",
                              description="where accepted plans are persisted"),
        DeclareLaunchArgument("sitl_instance_base", default_value="1",
                              description="SITL instance of the first vehicle (sitl only)"),
        OpaqueFunction(function=_nodes),
    ])
