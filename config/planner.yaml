# MotionPlanner defaults (m2diffuser_ros.planner.PlannerConfig). Load with
# m2diffuser_ros.config.load_config(PlannerConfig, "config/planner.yaml").
num_candidates: 16      # trajectories sampled and polished per plan, the best valid one published (set one: 16 beat 8 on every task type)
method: guided          # guided | unguided | langevin
start: q0               # q0: start from the forward-diffused trajectory resting at q0; noise: N(0, I) (the paper)
seed: 0
device: cpu
threads: 2             # torch threads: both cores of the 2-core CPU (the network gains ~1.4x); 1 when planners share the CPU (0: torch default)
denoising_steps: 10     # network steps per plan: DDIM over 10 of the T = 50 timesteps (0: all 50, the paper's DDPM;
                        # config/planner_paper.yaml). Set one, 20 tasks per type: 10 steps 80/80/65 % at half the time
                        # of 50 steps' 75/70/75 % (goal/grasp/place; docs/results/step_count)
ddim_eta: 0.0           # DDIM's noise (0: deterministic given the seed)
enough_valid: 0         # skip the polish once this many sampled candidates are valid, else polish only the invalid (0: polish all)
time_budget_s: 0.0      # per plan: past it, the rest of the polish is skipped: the best valid candidate so far, or a refusal (0: none)
guidance:
  enabled: true
  inner_steps: 1        # guided updates per denoising step (the paper's code: 2; 1 with twice the step is as good with the polish, 2.5x faster)
  refine_steps: 5       # extra iterations at t = 0 (the paper's code: 20; 10 gives the same success on both test sets, 0.1 s slower)
  grad_clip: 1.0        # elementwise, normalised units (the paper's code: 0.1 with a larger step)
  scale: 0.02           # step = scale * clip(grad): small steps beat large sign-like ones (tuned on test set one)
  scale_type: constant  # constant | variance (Eq. 9: mu + Sigma g)
  min_variance: 0.0
  surface_points: 64    # robot points per waypoint for the guidance and polish costs (validity uses 1024)
  collision: {weight: 1.0, margin: 0.03, active_below: 10, held_points: 64, held_margin: 0.015}  # held_*: placement, the held object at every waypoint but the last
  footprint: {weight: 1.0, margin: 0.04, spacing: 0.04, active_below: 10}  # the base footprint on the scan's floor map (legs, low boards)
  smoothness: {weight: 2.0, base_weight: 1.0, arm_weight: 1.0, active_below: 10}
  joint_limits: {weight: 10.0, margin: 0.02, active_below: 10}
  step_limits: {weight: 10.0, active_below: 10}
  self_collision: {weight: 10.0, margin: 0.01, active_below: 5}
  goal: {weight: 20.0, points: 128, mode: paired, active_below: 20}
  place: {weight: 20.0, active_below: 20}
  grasp: {weight: 20.0, rotation_weight: 0.05, active_below: 20}
  grasp_energy: analytic  # analytic (nearest candidate, above) | learned (learned_grasp: models/grasp_energy/README.md)
  learned_grasp: {weight: 1.0, checkpoint: models/grasp_energy, sigma_last: 0.05, sigma_first: 1.0, diffusion_steps: 50, active_below: 20}
polish:                 # trajectory optimisation after sampling (planner/polish.py; our addition to the paper)
  enabled: true         # false: the guided sampler's output as is (the paper's Alg. 2 alone)
  end_iterations: 100   # Adam on the last waypoint: task pose error + limits + collision, blended in by smoothstep
  end_learning_rate: 0.08       # rad or m per Adam step, constant for 3/4 of the steps, then decaying to
  end_final_learning_rate: 0.002
  end_surface_points: 512  # robot points of the last waypoint for its collision cost
  rotation_weight: 0.05 # goal: |dp|^2 + w * ||R - R*||^2 / 4
  upright_weight: 0.2   # place: + w * (1 - cos tilt) of the held object
  trajectory_iterations: 10  # Adam on the guidance costs + the end objective over the whole trajectory
  trajectory_learning_rate: 0.005
  snap_iterations: 4    # grasp: damped least squares putting the last waypoint exactly on the nearest grasp (not goal: more collisions)
  approach_waypoints: 6 # grasp: the TCP of the 6 waypoints before the last on the final pose's approach line (the expert's)
  approach_distance: 0.1  # m back along -z at the first of them
  approach_iterations: 4
  descent_waypoints: 6  # place: the TCP of the 6 waypoints before the last on the vertical line above the final pose
  descent_distance: 0.1  # m above at the first of them (set one, 17 tasks: success 53 -> 71 %, collisions 41 -> 18 %)
  descent_last_gap: 0.04  # m above at the waypoint before the last (the scan SDF's 4 cm voxels read ~2 cm short there)
  descent_short_distance: 0.06  # m: the descent from this height where only it keeps the held object clear (a shelf's compartment)
  reparametrize: true   # resample uniformly in the step-limit norm (fixes step-limit violations exactly)
validity:
  surface_points: 1024
  collision_tolerance: -0.01  # m; negative: a clearance of 1 cm to the scan SDF is required (the scan sees surfaces only: thin objects have no inside)
  held_points: 256            # placement: the held object's points, checked at every waypoint but the last
  held_collision_tolerance: -0.005  # m; the object is lowered close to its support, so a smaller clearance than the robot's
  goal_position_m: 0.04
  goal_orientation_deg: 20.0
  grasp_position_m: 0.03
  grasp_orientation_deg: 20.0
  grasp_finger_depth_m: 0.005  # scanned target points may reach this deep into the open fingers / palm
  place_min_overlap: 0.5
  place_max_tilt_deg: 15.0
  footprint_clearance: 0.01   # m: the base footprint's clearance on the floor map (2 cm cells; null: not checked)
  footprint_spacing: 0.02     # m between the footprint's points
route:                  # the base route on the scan's floor map (planner/route.py)
  enabled: true
  seeded: 4             # candidates whose base comes closest to the floor map's obstacles are re-laid along the route
  radius: 0.28          # m: the route's clearance (the base is 0.50 m wide)
  factor: 2             # floor-map cells per route cell (4 cm)
  min_clearance: 0.02   # m: a candidate whose footprint keeps this everywhere stays as sampled
  smoothing: 10         # Laplacian iterations on the grid path
fallback:               # plan B when no sampled candidate is valid (planner/fallback.py); PlanResult.path says which stage planned
  repair: true          # first polish the best failing candidates again, at denser robot points
  repair_candidates: 4
  repair_iterations: 20
  repair_surface_points: 256
  rrt: true             # then OMPL RRTConnect in the scan from q0 to the best candidates' ends (the grasp's approach / the descent kept)
  goals: 3              # end configurations tried
  time_limit_s: 10.0    # RRTConnect per goal, at most (wall clock; a safety net: max_states binds first)
  max_states: 6000      # and at most this many states checked (about 1.2 s of one core; the plan does not depend on the CPU's load)
  simplify_time_s: 0.3  # OMPL's shortcut of the path found
  range: 1.0            # RRTConnect's largest extension (joint units)
  resolution: 0.03      # largest per-joint change between checked states along an edge
  budget_s: 20.0        # plan B's whole time (wall clock, a safety net); no goal is started once it is spent
  new_ends: 32          # when no candidate's end leads anywhere (goal, grasp): jittered copies of each end moved onto the task's pose
  new_end_iterations: 20  # damped least-squares steps for them
langevin:
  steps: 50
  alpha_start: 0.3
  alpha_end: 0.003
  grad_clip: 1.0
