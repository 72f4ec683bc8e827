# The long run of the default prior (issue: >= 70 epochs of the full split): config/train_cpu.yaml continued
# from its committed state (models/training/m2diffuser_cpu, step 12,000) to 121,000 steps. The training part
# of the split holds 27,558 samples (29,008 less the 5 % held out); 16 per step make 1,722 steps an epoch,
# so step 121,000 has seen 1,936,000 samples: 70.25 epochs. Resume it in the background with
#   nice -n 19 .venv/bin/m2diffuser-train --config config/train_cpu_long.yaml
# The learning-rate schedule is a function of the step and this file alone: a state past train_cpu.yaml's
# decay (step 9,000 to 12,000) resumes at the constant lr here, after the warm-up that a state without
# Adam's moments gets (200 steps from the state's step).
base: train_cpu.yaml
train:
  out_dir: runs/cpu_long
  state_dir: models/training/m2diffuser_cpu   # the same committed state: read on start, rewritten as it goes
  state_every_min: 20       # a state at the first checkpoint after 20 min; Ctrl-C / SIGINT / SIGTERM write one too
  max_steps: 121000         # 70.25 epochs
  lr: 3.0e-4
  lr_decay_start: 100000    # constant lr to here, then a cosine down to lr_final at max_steps
  lr_final: 3.0e-5
  ckpt_every: 250           # local checkpoints (with Adam's moments, about 30 MB each) every 250 steps ...
  keep_checkpoints: 40      # ... the last 40 kept (10,000 steps)
