"""m2diffuser_ros: M2Diffuser whole-body planning for a mobile manipulator, with a ROS 2 adapter.

Layers (see DESIGN.md): robot/ (kinematics), scene/ (observation), data/, diffusion/, guidance/,
train/, eval/, bag/ and ros/ (the only place that imports rclpy).
"""

__version__ = "0.1.0"
