"""``m2diffuser-bench NAME``: run one benchmark; the last stdout line is one JSON object.

Each benchmark is a module of this package with ``run(args) -> dict``; register new ones in
``m2diffuser_ros.tools.registry.BENCHMARKS``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import statistics
import sys
import time
from collections.abc import Callable

from m2diffuser_ros.tools.registry import BENCHMARKS


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 2) -> tuple[float, float]:
    """(median, min) wall time of ``fn()`` in ms over ``repeats`` calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times), min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="m2diffuser-bench", description=__doc__)
    parser.add_argument("name", choices=sorted(BENCHMARKS), help="which benchmark to run")
    parser.add_argument("--repeats", type=int, default=20, help="timed repetitions (median reported)")
    parser.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch default)")
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the timed parts (node: the follower)")
    parser.add_argument("--checkpoint", default=None,
                        help="diffusion checkpoint folder (sampler, plan; default: the shipped models/m2diffuser_cpu)")
    parser.add_argument("--config", default=None, help="run config YAML (train_step; default: config/train_cpu.yaml)")
    args = parser.parse_args(argv)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    module = importlib.import_module(BENCHMARKS[args.name])
    result = module.run(args)
    sys.stdout.write(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
