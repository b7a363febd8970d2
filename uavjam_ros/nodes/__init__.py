"""ROS 2 nodes: thin adapters over the uavjam_ros library.

Each node module keeps its logic in a plain class (``PlannerCore``, ``SimCore``,
``MonitorCore``) that is tested without a ROS graph, and a small ``rclpy`` node around it.
``convert`` holds the Plan <-> message conversions and the QoS profiles every node uses.
"""
