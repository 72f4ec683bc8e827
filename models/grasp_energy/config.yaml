format: m2diffuser-grasp-energy
version: 1
model:
  points: 512
  gripper_points: 24
  region_points: 6
  neighbours: 8
  feature_dim: 48
  hidden: 256
  time_dim: 32
  translation_scale: 0.1
  sigma_min: 0.05
  sigma_max: 1.0
