# base_follower (m2diffuser_ros.service.config.BaseFollowerConfig): velocity commands along the plan's base
# trajectory, closed by motion capture. Defaults: the Clearpath Dingo-O's limits (its driver's omni config).
#   ros2 run m2diffuser_ros base_follower --ros-args --params-file <share>/config/base_follower.yaml
base_follower:
  ros__parameters:
    trajectory_topic: /base_controller/joint_trajectory   # planner_node's base part (world frame)
    pose:
      topic: /vicon/robot/odom
      type: odometry                    # odometry | pose_stamped | transform_stamped
      reliability: best_effort
      depth: 5
      max_age_s: 0.1                    # stop when the motion-capture pose is older than this
    cmd_topic: /cmd_vel
    command_type: twist                 # twist | twist_stamped
    base_frame: base_link
    rate_hz: 50.0
    status_topic: ~/status              # diagnostic_msgs/DiagnosticStatus
    status_rate_hz: 10.0
    max_linear_speed: 1.3               # m/s per body axis
    max_linear_accel: 0.6               # m/s^2
    max_angular_speed: 4.0              # rad/s
    max_angular_accel: 2.0              # rad/s^2
    kp_linear: 2.0
    kp_angular: 2.0
    max_tracking_error_m: 0.25
    max_tracking_error_rad: 0.5
    # holding at the trajectory's end: the error to the final pose is low-pass filtered; within the tolerance
    # the base holds (zero command), beyond the drift threshold it corrects slowly, back to the tolerance.
    # Size the tolerance to the filtered motion-capture noise (5 mm / 0.3 deg filter to ~1 mm / 0.05 deg).
    hold_tolerance_m: 0.004             # status "holding" within this (m)
    hold_tolerance_rad: 0.005
    hold_drift_m: 0.008                 # status "correcting" beyond this, until within the tolerance again (m)
    hold_drift_rad: 0.01
    hold_filter_s: 0.5                  # filter time constant (s)
    hold_max_linear_speed: 0.005        # correction speed limit (m/s)
    hold_max_angular_speed: 0.02        # rad/s
