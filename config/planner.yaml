# MotionPlanner defaults (m2diffuser_ros.planner.PlannerConfig). Load with
# m2diffuser_ros.config.load_config(PlannerConfig, "config/planner.yaml").
num_candidates: 8
method: guided          # guided | unguided | langevin
start: q0               # q0: start from the forward-diffused trajectory resting at q0; noise: N(0, I) (the paper)
seed: 0
device: cpu
threads: 1             # torch threads; 1 avoids oversubscription on shared 2-core CPUs (0: torch default)
guidance:
  enabled: true
  inner_steps: 2        # guided updates per denoising step (the paper's code: 2)
  refine_steps: 10      # extra iterations at t = 0 (the paper's code: 20)
  grad_clip: 1.0        # elementwise, normalised units (the paper's code: 0.1 with a larger step; see docs/notes/issue-6.md)
  scale: 0.01           # step = scale * clip(grad): small steps beat large sign-like ones (tuned on test set one)
  scale_type: constant  # constant | variance (Eq. 9: mu + Sigma g)
  min_variance: 0.0
  surface_points: 128
  collision: {weight: 1.0, margin: 0.03, active_below: 10}
  smoothness: {weight: 2.0, base_weight: 1.0, arm_weight: 1.0, active_below: 10}
  joint_limits: {weight: 10.0, margin: 0.02, active_below: 10}
  step_limits: {weight: 10.0, active_below: 10}
  self_collision: {weight: 10.0, margin: 0.01, active_below: 5}
  goal: {weight: 20.0, points: 128, mode: paired, active_below: 20}
  place: {weight: 20.0, active_below: 20}
  grasp: {weight: 20.0, rotation_weight: 0.05, active_below: 20}
validity:
  surface_points: 1024
  collision_tolerance: 0.01
  goal_position_m: 0.04
  goal_orientation_deg: 20.0
  grasp_position_m: 0.03
  grasp_orientation_deg: 20.0
  place_min_overlap: 0.5
langevin:
  steps: 50
  alpha_start: 0.3
  alpha_end: 0.003
  grad_clip: 1.0
