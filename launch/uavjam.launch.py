"""Planner, simulated UAV and monitor with config/nodes.yaml (needs a full ROS 2 install).

    ros2 launch uavjam_ros uavjam.launch.py time_scale:=20.0 objective:=expected
    ros2 launch uavjam_ros uavjam.launch.py namespace:=uav1   # a second stack: uav2

The nodes' topics are relative, so a stack in a namespace talks only among itself
(/uav1/uavjam/plan, ...); config/nodes.yaml's "/**/<node>" sections apply in any namespace.

Launch arguments override the params file. test/test_launch_file.py checks the executables
and parameter names here against setup.py, config/nodes.yaml and the nodes' declarations
(`launch` itself is not installed in the pip-based development environment).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from uavjam_ros.objectives import ALL as OBJECTIVES, Objective

PACKAGE = "uavjam_ros"


def generate_launch_description():
    params_file = os.path.join(get_package_share_directory(PACKAGE), "config", "nodes.yaml")
    # typed explicitly: an empty string or "20" must not be re-typed by YAML
    objective = ParameterValue(LaunchConfiguration("objective"), value_type=str)
    time_scale = ParameterValue(LaunchConfiguration("time_scale"), value_type=float)
    scenario_file = ParameterValue(LaunchConfiguration("scenario_file"), value_type=str)
    plan_store_path = ParameterValue(LaunchConfiguration("plan_store_path"), value_type=str)
    namespace = LaunchConfiguration("namespace")
    return LaunchDescription([
        DeclareLaunchArgument("objective", default_value=Objective.EXPECTED.value,
                              description=" | ".join(OBJECTIVES)),
        DeclareLaunchArgument("time_scale", default_value="1.0",
                              description="simulated seconds per wall-clock second"),
        DeclareLaunchArgument("scenario_file", default_value="",
                              description="scenario YAML; empty = Table I"),
        DeclareLaunchArgument("plan_store_path", default_value="~/.ros/uavjam/plan.json",
                              description="where accepted plans are persisted"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the stack (e.g. uav1); empty = root"),
        Node(package="uavjam_ros", executable="planner", name="planner", output="screen",
             namespace=namespace,
             parameters=[params_file, {"objective": objective,
                                       "scenario_file": scenario_file,
                                       "plan_store_path": plan_store_path}]),
        Node(package="uavjam_ros", executable="sim_uav", name="sim_uav", output="screen",
             namespace=namespace,
             parameters=[params_file, {"time_scale": time_scale}]),
        Node(package="uavjam_ros", executable="monitor", name="monitor", output="screen",
             namespace=namespace,
             parameters=[params_file]),
    ])
