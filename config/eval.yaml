# Benchmark settings (m2diffuser_ros.eval.config.EvalConfig); `m2diffuser-eval --config` overrides.
metrics:
  dt: 0.08                  # s between waypoints (MπNets convention); SPARC sample rate 12.5 Hz
  surface_points: 1024      # dense robot points per waypoint for collision checks
  floor_height: 0.0         # floor plane z (base frame) for points off the base body
  collision_tolerance: 0.0  # m of penetration of the ground truth still counted as free
  self_collision_tolerance: 0.0
  limit_tolerance: 1.0e-6
  held_points: 256          # points of a held object (placement) checked against the scene
  sparc: {padlevel: 4, cutoff_hz: 10.0, amplitude_threshold: 0.05}   # cut-off capped at Nyquist (6.25 Hz)
  smooth_threshold: -1.6    # smooth: both SPARC >= -1.6 (nearer 0 is smoother; see eval/metrics.py)
  goal_position_m: 0.04     # goal reaching: 4 cm / 20 deg (the paper)
  goal_orientation_deg: 20.0
  grasp_min_points_between: 3      # object points in the closing region of the open fingers
  grasp_finger_tolerance: 0.002    # m the fingers / palm may touch the object
  grasp_gripper_points: 512
  place_min_overlap: 0.5           # footprint overlap ratio with the target area (the paper)
  place_height_band_m: [-0.01, 0.04]  # object base above the support at release
  place_max_tilt_deg: 15.0
  path_samples: 21                 # cumulative end-effector path stored at this many normalised steps
ompl:                       # methods ompl (the planner's scan collision model) and ompl-gt (ground truth)
  time_limit_s: 10.0
  simplify_time_s: 1.0
  range: 1.0
  resolution: 0.02          # rad/m per joint between checked states along an edge
  surface_points: 0         # 0: the planner's validity.surface_points
  collision_tolerance: null # null: the planner's validity.collision_tolerance (ompl-gt: the metrics')
  self_collision_tolerance: 0.0
seed: 0
langevin_steps: [50]        # Table V: 50, 500, 1000, 2000 (about 65 ms per step per task on 2 CPU cores)
planner_config: planner.yaml
data_root: datasets
threads: 1
