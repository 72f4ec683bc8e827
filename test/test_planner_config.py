"""config/planner.yaml and the PlannerConfig defaults describe the same planner."""

from m2diffuser_ros.config import load_config
from m2diffuser_ros.planner import PlannerConfig
from m2diffuser_ros.resources import config_dir


def test_planner_yaml_matches_dataclass_defaults():
    assert load_config(PlannerConfig, config_dir() / "planner.yaml") == PlannerConfig()


def test_the_paper_preset_is_the_default_with_ddpm_and_no_polish_route_or_plan_b():
    from dataclasses import replace

    paper = load_config(PlannerConfig, config_dir() / "planner_paper.yaml")
    default = PlannerConfig()
    assert paper.denoising_steps == 0 and not paper.polish.enabled
    assert paper == replace(default, denoising_steps=0, polish=replace(default.polish, enabled=False),
                            route=replace(default.route, enabled=False),
                            fallback=replace(default.fallback, repair=False, rrt=False))


def test_the_raw_eval_methods_run_the_paper_sampler_whatever_the_default(tmp_path):
    from m2diffuser_ros.diffusion.checkpoint import load_checkpoint
    from m2diffuser_ros.eval.config import EvalConfig
    from m2diffuser_ros.eval.methods import build_methods
    from m2diffuser_ros.robot import RobotModel
    from m2diffuser_ros.tools.fixtures import tiny_checkpoint

    methods = build_methods(["guided", "guided-raw", "unguided-raw"], EvalConfig(), PlannerConfig(), RobotModel(),
                            model=load_checkpoint(tiny_checkpoint(tmp_path / "tiny")))
    configs = {m.name: m.planner.config for m in methods}
    assert configs["guided"].denoising_steps == PlannerConfig().denoising_steps and configs["guided"].polish.enabled
    for name in ("guided-raw", "unguided-raw"):
        assert configs[name].denoising_steps == 0 and not configs[name].polish.enabled, name
        assert not configs[name].route.enabled and not configs[name].fallback.repair and not configs[name].fallback.rrt
    assert configs["guided"].route.enabled and configs["guided"].fallback.repair and configs["guided"].fallback.rrt
