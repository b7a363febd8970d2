"""ament_python package: `colcon build && ros2 run uavjam_ros planner`, or `pip install -e .`."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "uavjam_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/scenarios", glob("config/scenarios/*.yaml")),
        (f"share/{PACKAGE}/config/sweeps", glob("config/sweeps/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    # the default files, found with importlib.resources (uavjam_ros/resources.py);
    # uavjam_ros/config is a link to config/ in the source tree
    package_data={PACKAGE: ["py.typed", "config/*.yaml", "config/*/*.yaml"]},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="uavjam developers",
    maintainer_email="uavjam@example.com",
    description="UAV jamming mission planner, simulator, secrecy monitor and MAVLink bridge",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            # ROS 2 executables (ros2 run uavjam_ros <name>)
            "planner = uavjam_ros.nodes.planner_node:main",
            "sim_uav = uavjam_ros.nodes.sim_uav_node:main",
            "monitor = uavjam_ros.nodes.monitor_node:main",
            "mavlink_bridge = uavjam_ros.nodes.mavlink_bridge_node:main",
            # command-line tool without ROS
            "uavjam = uavjam_ros.cli:main",
        ],
    },
)
