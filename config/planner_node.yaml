# planner_node (m2diffuser_ros.service.config.PlannerNodeConfig). Start with
#   ros2 run m2diffuser_ros planner_node --ros-args --params-file <share>/config/planner_node.yaml
# Besides the keys below, every field of the MotionPlanner config (planner.*, defaults from
# config/planner.yaml) and of the scene observation (scene.*, defaults from config/scene.yaml) is a
# parameter too, e.g. planner.num_candidates or scene.crop.x_range; set them here to override.
planner_node:
  ros__parameters:
    # planner.threads defaults to 1 in the node (config/planner.yaml's 2 is for a CPU of its own): beside the
    # executor's and DDS's threads, two torch threads made plans 2-5x slower (docs/decisions/threads.md)
    checkpoint: models/m2diffuser_cpu   # relative: working dir, source tree, then share/m2diffuser_ros
    warmup: true
    world_frame: world
    base_frame: base_link
    goal_topic: ~/goal_pose             # geometry_msgs/PoseStamped for plan_goal
    sampling_seed: 0
    reseed: true                        # request k plans with seed planner.seed + k
    scan:
      topic: /scene/points
      reliability: reliable             # large scans come in fragments: a reliable reader gets lost ones again;
                                        # best_effort only for a best-effort publisher
      depth: 1
      max_age_s: 5.0
      wait_s: 0.5                       # a request waits this long at most for a scan arriving after it
      first_wait_s: 3.0                 # and this long for the first scan after start-up (DDS discovery)
    pose:
      topic: /vicon/robot/odom
      type: odometry                    # odometry | pose_stamped | transform_stamped
      reliability: best_effort
      depth: 5
      max_age_s: 0.5
    arm_state:
      topic: /joint_states
      max_age_s: 1.0
      fallback: last_plan               # last_plan | home
    target_boxes:                       # a detector's boxes (visualization_msgs/Marker CUBE) instead of scan labels
      grasp_topic: ~/target_box         # the object standing in the box, segmented from the scan
      place_topic: ~/place_box          # the support's surface in the box, not what stands on it
      margin_m: 0.01
      support_clearance_m: 0.01         # grasp boxes: the support's surface is not the object
      max_age_s: 0.0                    # 0: any age
      segmentation:                     # m2diffuser_ros.scene.segment.BoxSegmentConfig
        ring_m: 0.05                    # the ring around the box that helps find the support
        layer_m: 0.008                  # half the thickness of a horizontal layer of points
        cell_m: 0.025                   # grid cell of the layers' coverage and the clusters' sizes
        min_layer_cells: 6              # a support covers at least this many cells ...
        layer_fraction: 0.5             # ... and this fraction of the widest layer's
        cluster_distance_m: 0.02        # closer points form one cluster
        min_cluster_points: 10          # smaller clusters are noise
        merge_overlap: 0.3              # clusters over the object's footprint (a handle, a lid) are part of it
        second_object_ratio: 0.3        # a cluster wholly in the box, this big against the object: two objects
    output:
      trajectory_topic: ~/trajectory    # whole body, transient local
      arm_topic: /arm_controller/joint_trajectory
      base_topic: /base_controller/joint_trajectory
      publish_split: true
      markers_topic: ~/markers
      marker_lifetime_s: 0.0
      start_delay_s: 0.5                # arm and base trajectories share this start stamp (s after publishing)
    timing:                             # toppra re-timing (m2diffuser_ros.robot.timing.TimingConfig)
      velocity_limits: []               # empty: the URDF's limits
      acceleration_limits: [0.3, 0.3, 0.6, 1.5, 1.5, 1.5, 1.5, 2.0, 2.0, 2.0]
      velocity_scale: 1.0
      acceleration_scale: 1.0
      grid_refinement: 4
      min_duration_s: 0.1
    grasp:                              # grasp candidates from the object's scanned points
      max_width_m: 0.075
      top_depth_m: 0.03
      side_min_height_m: 0.03
      min_points: 20
    planner:
      num_candidates: 16                # config/planner.yaml holds every other planner default
      method: guided                    # guided | unguided | langevin
      device: cpu
