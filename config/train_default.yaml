# m2diffuser-train --config config/train_default.yaml   (CPU; see models/README.md for the shipped recipe)
model: model_default.yaml
diffusion:              # paper and its code: T = 50, linear beta 1e-4 -> 1e-2, epsilon-prediction
  num_steps: 50
  beta_start: 1.0e-4
  beta_end: 1.0e-2
  beta_schedule: linear
  clip_denoised: true
  inpaint_q0_in_training: true
# Joint ranges mapped to [-1, 1]: the kinematics.md limits, except base x/y: +-3.5 m instead of +-6 m.
# Why (measured with python -m m2diffuser_ros.train.stats on the shard of docs/notes/issue-5.md, 610
# samples): base x in [-1.58, 2.96] m, y in [-2.87, 3.35] m (the observation crop is +-3 m; a base may
# stop just beyond it when the target is near the edge). +-3.5 m covers all of it with a margin and
# gives the base joints a normalised std of 0.16-0.23 (+-6 m: 0.10-0.13; the arm joints: 0.07-0.30).
# With clip_denoised the sampled base stays within +-3.5 m.
normalization:
  lower: [-3.5, -3.5, -3.141592653589793, -3.141592653589793, -2.24, -3.141592653589793, -2.57, -3.141592653589793, -2.09, -3.141592653589793]
  upper: [3.5, 3.5, 3.141592653589793, 3.141592653589793, 2.24, 3.141592653589793, 2.57, 3.141592653589793, 2.09, 3.141592653589793]
tasks: [goal, grasp, place]   # one model for all three: the task is the segment id of the 512 task points
data:
  factory: m2diffuser_ros.data.dataset:DemonstrationDataset   # the data package's loader
  train: {paths: data/train}          # generated training split (m2diffuser_ros.data.generate)
  val: {}
  val_fraction: 0.05
  cache_grouping: true
  grouping_cache_dir: runs/default/grouping   # FPS/kNN per sample on disk (~20 kB each): a resumed run skips it
  num_workers: 0
train:
  out_dir: runs/default
  max_steps: 20000
  batch_size: 32
  lr: 1.0e-4
  weight_decay: 0.0
  grad_clip: 1.0
  ema_decay: 0.999
  log_every: 25
  val_every: 250
  val_batches: 8
  ckpt_every: 250
  keep_checkpoints: 3
  seed: 0
  device: auto
  torch_threads: 1
  progress: true
