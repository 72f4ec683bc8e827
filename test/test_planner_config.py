"""config/planner.yaml and the PlannerConfig defaults describe the same planner."""

from m2diffuser_ros.config import config_dir, load_config
from m2diffuser_ros.planner import PlannerConfig


def test_planner_yaml_matches_dataclass_defaults():
    assert load_config(PlannerConfig, config_dir() / "planner.yaml") == PlannerConfig()
