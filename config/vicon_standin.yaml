# vicon_standin (m2diffuser_ros.ros.config.ViconStandinConfig): the motion-capture stand-in.
vicon_standin:
  ros__parameters:
    odom_topic: /vicon/robot/odom
    rate_hz: 50.0
    reliability: reliable
    frame_id: world
    child_frame_id: base_link
    initial_pose: [1.0, 0.4, 0.3]        # x, y, yaw: the pose of the bundled demo scan
    trajectory_topic: /base_controller/joint_trajectory
    playback_rate: 1.0
    position_noise_m: 0.0
    yaw_noise_rad: 0.0
    latency_s: 0.0
    seed: 0
    publish_transform: false
    transform_topic: /vicon/robot/transform
    publish_tf: false                    # needs tf2_msgs
