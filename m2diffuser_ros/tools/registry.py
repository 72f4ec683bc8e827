"""The one registry of ``m2diffuser-bench`` and ``m2diffuser-demo``: benchmark names and demo steps -> modules.

A benchmark module has ``run(args) -> dict`` (the JSON line it prints); a demo step module has
``demo_step(ctx: dict) -> None`` (it prints what it did and may leave results in ``ctx``).
"""

BENCHMARKS = {
    "kinematics": "m2diffuser_ros.tools.bench.kinematics",
    "node": "m2diffuser_ros.tools.bench.node",
    "scene": "m2diffuser_ros.tools.bench.scene",
    "sampler": "m2diffuser_ros.tools.bench.sampler",
    "plan": "m2diffuser_ros.tools.bench.plan",
    "grasp_energy": "m2diffuser_ros.tools.bench.grasp_energy",
    "physics": "m2diffuser_ros.tools.bench.physics",
    "replay": "m2diffuser_ros.tools.bench.replay",
    "train_step": "m2diffuser_ros.tools.bench.train_step",
}

REPLAY = "m2diffuser_ros.tools.demo.replay"  # the default main job: offline replay of the bundled bags
ROS_LOOP = "m2diffuser_ros.tools.demo.ros"  # the whole ROS loop
DEMO_STEPS = [
    "m2diffuser_ros.tools.demo.robot",
    "m2diffuser_ros.tools.demo.scene",
    "m2diffuser_ros.tools.demo.data",
    "m2diffuser_ros.tools.demo.diffusion",  # samples with the shipped model (models/m2diffuser_cpu)
    "m2diffuser_ros.tools.demo.planner",  # guided plans with validity reports
    "m2diffuser_ros.tools.demo.eval",  # a small benchmark table on one test task
    REPLAY,
    ROS_LOOP,  # keep last: the whole ROS loop
]
