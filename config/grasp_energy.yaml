# The learned grasp energy (m2diffuser_ros.grasping.config.GraspEnergyRecipe): data, network, training.
# m2diffuser-train-grasp --config config/grasp_energy.yaml   (see models/grasp_energy/README.md)
data:
  train_instances: 24          # per category (12 categories); seeds 900000000 + i
  heldout_instances: 4         # per category; seeds 950000000 + i, never trained on
  train_seed_offset: 900000000
  heldout_seed_offset: 950000000
  stored_points: 2048          # surface points kept per instance (512 drawn per use)
  max_good: 300                # good grasps per instance (analytic antipodal generator, verified)
  bad_per_instance: 300        # verified bad poses per instance (evaluation and ranking loss)
  antipodal_samples: 500
  collision_tolerance: 0.002
  min_points_between: 3
model:
  points: 512                  # object points encoded (object frame: their centroid)
  gripper_points: 24           # query points on the open gripper
  region_points: 6             # query points between the fingers
  neighbours: 8
  feature_dim: 48
  hidden: 256
  time_dim: 32
  translation_scale: 0.1       # m per tangent unit
  sigma_min: 0.05              # tangent units: 5 mm / 0.05 rad
  sigma_max: 1.0               # 10 cm / 1 rad
train:
  data_dir: data/grasp_energy
  out_dir: runs/grasp_energy
  steps: 6000
  objects_per_batch: 8
  grasps_per_object: 16
  lr: 0.001
  rank_weight: 0.3             # auxiliary softplus(E(good) - E(bad)); 0 = pure denoising score matching
  rank_pairs: batch            # object: pairs within an object | batch: all pairs (energies comparable across objects)
  grad_clip: 1.0
  threads: 1
  seed: 0
  log_every: 50
  eval_every: 250
  max_minutes: 22.0
