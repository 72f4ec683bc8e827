"""The ROS 2 adapter: the only layer that imports rclpy and ROS message classes.

Nodes: ``planner_node`` (PlannerNode), ``vicon_standin`` (ViconStandin), ``scan_publisher``
(ScanPublisher); ``cli`` holds their console scripts and ``m2diffuser-sim``. Plain, unit-testable
pieces: ``trajectory`` (JointTrajectory building and the controller rules), ``markers``,
``params`` (config dataclass <-> parameters), ``targets`` (grasp / placement / goal targets from
points), ``base_motion`` (the simulated base), ``observation_cache``. Importing this package is
cheap: nothing here imports rclpy until a node module is imported.
"""
