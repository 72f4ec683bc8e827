# The paper's method as published (M2Diffuser's Alg. 2): the T = 50-step DDPM with the cost guidance at every
# step, and no polish; every other setting is config/planner.yaml's (the dataclass defaults). It is what
# m2diffuser-eval's `guided-raw` runs (`--planner-config config/planner_paper.yaml` makes it the `guided` row too).
# For the node: ros2 run m2diffuser_ros planner_node --ros-args -p planner.denoising_steps:=0 \
#   -p planner.polish.enabled:=false
denoising_steps: 0      # all T timesteps (DDPM)
polish:
  enabled: false
route: {enabled: false}  # no base route
fallback:               # no plan B: the sampler's candidates alone
  repair: false
  rrt: false
