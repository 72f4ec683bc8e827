"""``m2diffuser-demo``: the main job on the bundled default, step by step.

Each layer contributes one step ``demo_step(ctx: dict) -> None`` that prints what it did and may
leave results in ``ctx`` for the next step; STEPS lists them in order.
"""

from __future__ import annotations

import argparse
import importlib
import time

STEPS = [
    "m2diffuser_ros.robot.demo",
    "m2diffuser_ros.scene.demo",
    "m2diffuser_ros.data.demo",
    "m2diffuser_ros.diffusion.demo",  # samples with the shipped model (models/m2diffuser_cpu)
    "m2diffuser_ros.planner.demo",  # guided plans with validity reports
    "m2diffuser_ros.eval.demo",  # a small benchmark table on one test task
    "m2diffuser_ros.ros.demo",  # keep last: the whole ROS loop
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="m2diffuser-demo", description=__doc__)
    parser.add_argument("--seed", type=int, default=0, help="seed for every random choice")
    args = parser.parse_args(argv)
    ctx: dict = {"seed": args.seed}
    for name in STEPS:
        start = time.perf_counter()
        importlib.import_module(name).demo_step(ctx)
        print(f"[{name.split('.')[-2]}] done in {time.perf_counter() - start:.2f} s\n", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
