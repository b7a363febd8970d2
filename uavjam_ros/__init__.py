"""uavjam_ros: UAV-aided jamming against an eavesdropper of unknown position.

The numerics (scenario, models, region, solver, plan files, metrics) import no ROS; the
nodes in `uavjam_ros.nodes` are thin adapters over them.
"""
__version__ = "0.1.0"
