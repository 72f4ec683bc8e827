"""Benchmark: the paper's metrics (metrics.py), the compared methods (methods.py, ompl_baseline.py),
test-set cases with ground-truth geometry (cases.py, collision.py), the run loop (runner.py), what a
robot sees of a plan (outcome.py: published, published success, planner path, failure reason), the
tables and plots (report.py), the failure breakdown (breakdown.py) and ``m2diffuser-eval`` (cli.py).
Pure Python, no rclpy."""

from .collision import CollisionModel, scan_collision_model
from .config import EvalConfig, MetricsConfig, OMPLConfig, SparcConfig, load_eval_config
from .metrics import aggregate, evaluate_trajectory, is_smooth, sparc

__all__ = ["CollisionModel", "EvalConfig", "MetricsConfig", "OMPLConfig", "SparcConfig", "aggregate",
           "evaluate_trajectory", "is_smooth", "load_eval_config", "scan_collision_model", "sparc"]
