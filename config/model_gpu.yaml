# Larger network for GPU training (gpu_preset(): ~27.6 M parameters, the paper's 4 blocks of width 512).
model:
  horizon: 50
  dof: 10
  num_scene_points: 4096
  num_task_points: 512
  num_segments: 4
  sa_centers: [[768, 128], [192, 64]]   # -> 256 scene tokens
  sa_neighbours: [24, 16]
  sa_mlps: [[64, 128, 256], [256, 512]]
  rel_scale: 10.0
  d_model: 512
  num_layers: 4
  num_heads: 8
  ff_mult: 4
  time_dim: 1024
  dropout: 0.0
