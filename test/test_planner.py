"""MotionPlanner mechanics with a small untrained network (quality is measured elsewhere):
q0 kept exactly, seeds reproduce plans, failures come back as reasons, bad input raises."""

import json
import re
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from m2diffuser_ros.diffusion.config import DiffusionModelConfig, ModelConfig
from m2diffuser_ros.diffusion.model import DiffusionModel
from m2diffuser_ros.planner import MotionPlanner, PlannerConfig
from m2diffuser_ros.planner.defaults import default_planner_config
from m2diffuser_ros.robot import home_configuration
from m2diffuser_ros.scene.labels import SEGMENT_GOAL, SEGMENT_OBJECT, SEGMENT_SCENE
from m2diffuser_ros.scene.sdf import SceneSDF
from m2diffuser_ros.tasks import GoalTask

VOXEL = 0.05
ORIGIN = np.array([-3.0, -3.0, -0.1])
SHAPE = (121, 121, 44)


def tiny_model() -> DiffusionModel:
    torch.manual_seed(0)
    cfg = ModelConfig(sa_centers=((64, 16), (16, 8)), sa_neighbours=(8, 4), sa_mlps=((16,), (32,)),
                      d_model=32, num_layers=1, num_heads=2, time_dim=32)
    return DiffusionModel(DiffusionModelConfig(model=cfg)).eval()


def box_occupancy(lower, upper):
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in SHAPE], indexing="ij"), -1)
    centres = ORIGIN + idx * VOXEL
    return ((centres >= lower) & (centres <= upper)).all(-1)


def observation(occupancy, robot, goal_pose):
    rng = np.random.default_rng(0)
    scene_pts = rng.uniform([-3, -3, 0], [3, 3, 2], size=(4096, 3)).astype(np.float32)
    goal_pts = robot.gripper_points_at_pose(torch.as_tensor(goal_pose), 512).numpy().astype(np.float32)
    return SimpleNamespace(
        model_points=np.concatenate([scene_pts, goal_pts]),
        model_segments=np.concatenate([np.full(4096, SEGMENT_SCENE), np.full(512, SEGMENT_GOAL)]).astype(np.int64),
        sdf=SceneSDF.from_occupancy(occupancy, ORIGIN, VOXEL),
        base_pose=SimpleNamespace(x=1.0, y=2.0, yaw=0.5),
    )


@pytest.fixture(scope="module")
def planner():
    cfg = PlannerConfig(num_candidates=4)
    cfg = replace(cfg, guidance=replace(cfg.guidance, refine_steps=1, inner_steps=1),
                  polish=replace(cfg.polish, end_iterations=10, trajectory_iterations=2),
                  validity=replace(cfg.validity, surface_points=256), langevin=replace(cfg.langevin, steps=5),
                  fallback=replace(cfg.fallback, repair=False, rrt=False))  # plan B: test_planner_planb.py
    return MotionPlanner(tiny_model(), config=cfg)


@pytest.fixture(scope="module")
def goal(planner):
    q = home_configuration(torch.float64)
    q[:3] = torch.tensor([0.8, 0.3, 0.2], dtype=torch.float64)
    return GoalTask(planner.robot.tcp_pose(q).numpy())


@pytest.fixture(scope="module")
def free_observation(planner, goal):
    floor = box_occupancy([-10, -10, -10], [10, 10, -0.05])
    return observation(floor, planner.robot, goal.goal_pose)


def test_plan_keeps_q0_and_reports_everything(planner, goal, free_observation):
    q0 = home_configuration().numpy()
    result = planner.plan(goal, free_observation, q0, seed=3)
    assert result.trajectory.shape == (50, 10)
    np.testing.assert_array_equal(result.trajectory[0], q0.astype(np.float64))
    assert (result.all_trajectories[:, 0] == q0.astype(np.float64)).all(), "every candidate starts at q0"
    assert len(result.candidates) == 4 and 0 <= result.best < 4
    assert set(result.timings) >= {"scene_encoding", "denoising", "guidance", "polish", "selection", "total"}
    assert result.costs["path_length_steps"] > 0, "the polish reports each path's length in steps"
    assert result.timings["guidance"] > 0
    assert {"total", "goal", "collision", "smoothness", "joint_limits"} <= set(result.costs)
    # world frame: the start is the base pose from motion capture
    np.testing.assert_allclose(result.world_trajectory[0, :3], [1.0, 2.0, 0.5])
    np.testing.assert_allclose(result.world_trajectory[:, 3:], result.trajectory[:, 3:])
    assert isinstance(result.summary(), str) and "candidates valid" in result.summary()


def test_same_seed_same_plan_other_seed_other_plan(planner, goal, free_observation):
    q0 = home_configuration().numpy()
    a = planner.plan(goal, free_observation, q0, seed=7)
    b = planner.plan(goal, free_observation, q0, seed=7)
    c = planner.plan(goal, free_observation, q0, seed=8)
    np.testing.assert_array_equal(a.all_trajectories, b.all_trajectories)
    assert not np.allclose(a.all_trajectories, c.all_trajectories)


def test_blocked_scene_gives_failed_result_with_reason(planner, goal):
    # the robot stands inside a solid block: no free path exists
    blocked = observation(box_occupancy([-1.5, -1.5, -1.0], [1.5, 1.5, 2.5]), planner.robot, goal.goal_pose)
    result = planner.plan(goal, blocked, home_configuration().numpy(), seed=0)
    assert not result.success
    assert "scene collision" in result.reason
    assert result.report.violations[0].constraint == "collision"
    assert result.num_valid == 0


@pytest.mark.parametrize("method", ["unguided", "langevin"])
def test_other_methods_behind_the_same_api(planner, goal, free_observation, method):
    other = planner.with_method(method)
    result = other.plan(goal, free_observation, home_configuration().numpy(), seed=1)
    assert result.method == method and result.trajectory.shape == (50, 10)
    np.testing.assert_array_equal(result.trajectory[0], home_configuration().numpy().astype(np.float64))


def test_bad_inputs_raise(planner, goal, free_observation):
    q0 = home_configuration().numpy()
    with pytest.raises(ValueError, match="robot-centric"):
        planner.plan(goal, free_observation, q0 + np.array([0.5] + [0] * 9, dtype=np.float32))
    with pytest.raises(ValueError, match="q0 must be"):
        planner.plan(goal, free_observation, q0[:9])
    wrong = SimpleNamespace(**{**vars(free_observation), "model_segments": np.concatenate(
        [np.full(4096, SEGMENT_SCENE), np.full(512, SEGMENT_OBJECT)])})
    with pytest.raises(ValueError, match="needs goal task points"):
        planner.plan(goal, wrong, q0)
    with pytest.raises(ValueError, match="needs a diffusion model"):
        MotionPlanner(None, config=PlannerConfig(method="guided"))


def test_grasp_last_waypoint_is_checked_against_the_contact_field(planner, free_observation):
    from m2diffuser_ros.planner.validity import check_candidates
    from m2diffuser_ros.tasks import GraspTask

    robot, q = planner.robot, home_configuration(torch.float64)
    tcp = robot.tcp_pose(q)
    task = GraspTask("box", np.zeros((8, 3)) + tcp[:3, 3].numpy(), tcp[None].numpy())
    start = q + torch.tensor([-0.6, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=torch.float64)
    traj = (start + torch.linspace(0, 1, 50, dtype=torch.float64)[:, None] * (q - start))[None].float()
    centre = torch.as_tensor(tcp[:3, 3], dtype=torch.float32)
    support = SimpleNamespace(query=lambda p: (p - centre.to(p)).norm(dim=-1) - 0.05)  # under the gripper
    config = replace(planner.config.validity, surface_points=256)
    without = check_candidates(robot, traj, free_observation, task, config)[0]
    assert "collision" not in without.reason()  # no contact field: the last waypoint may touch anything
    observed = SimpleNamespace(**vars(free_observation), contact_field=lambda: support)
    report = check_candidates(robot, traj, observed, task, config)[0]
    assert not report.valid and "scene collision" in report.reason()
    first = int(re.search(r"first at waypoint (\d+)", report.reason()).group(1))
    assert first >= 49 - config.approach_contact_waypoints, report.reason()  # the approach and the end, not before


def test_placement_validity_checks_the_held_object_but_not_where_it_rests(planner, free_observation):
    from m2diffuser_ros.planner.validity import check_candidates
    from m2diffuser_ros.tasks import PlaceTask, TargetBox

    robot, q = planner.robot, home_configuration(torch.float64)
    object_from_tcp = np.eye(4)
    object_from_tcp[2, 3] = 0.05  # the TCP 5 cm above the object's base
    points = np.random.default_rng(0).uniform([-0.03, -0.03, 0.0], [0.03, 0.03, 0.1], (200, 3))
    tcp = robot.tcp_pose(q).numpy()
    obj = tcp @ np.linalg.inv(object_from_tcp)
    task = PlaceTask("box", object_from_tcp, points, np.array([0.06, 0.06, 0.1]), points[:50] @ obj[:3, :3].T + obj[:3, 3],
                     TargetBox(obj[:3, 3], np.array([0.06, 0.06, 0.0]), 0.0))
    lowest = (task.points_in_tcp(256) @ tcp[:3, :3].T + tcp[:3, 3]).min(0)[2]
    centre = torch.tensor([*obj[:2, 3], lowest - 0.03], dtype=torch.float32)
    bump = SimpleNamespace(**{**vars(free_observation), "sdf": SimpleNamespace(
        query=lambda p: torch.minimum(free_observation.sdf.query(p), (p - centre.to(p)).norm(dim=-1) - 0.035))})
    config = replace(planner.config.validity, surface_points=256)
    through = torch.as_tensor(q, dtype=torch.float32).repeat(1, 50, 1)  # the object sits in the bump throughout
    report = check_candidates(robot, through, bump, task, config)[0]
    held = [v for v in report.violations if v.constraint == "held_collision"]
    assert held and held[0].waypoint == 0 and "held object in the scene" in held[0].message, report.reason()
    opened = check_candidates(robot, through, bump, task, replace(config, held_collision_tolerance=100.0))[0]
    assert not [v for v in opened.violations if v.constraint == "held_collision"]
    arrives = through.clone()
    arrives[:, :-1, 0] -= 0.6  # only the last waypoint puts the object down there
    report = check_candidates(robot, arrives, bump, task, config)[0]
    assert not [v for v in report.violations if v.constraint == "held_collision"], report.reason()


@pytest.mark.slow
def test_plan_benchmark_reports_json_with_the_requested_threads(capsys):
    """``m2diffuser-bench plan --threads 1`` times its three variants on one torch thread (the planner
    sets torch's threads from its config, so the flag must reach the config)."""
    from m2diffuser_ros.tools.bench import main

    previous = torch.get_num_threads()
    try:
        assert main(["plan", "--threads", "1", "--repeats", "1"]) == 0
    finally:
        torch.set_num_threads(previous)
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["benchmark"] == "plan" and result["threads"] == 1
    assert result["candidates"] == default_planner_config().num_candidates
    assert 0 < result["median_unguided_s"] < result["median_guided_s"]
    assert result["guided_over_unguided"] == pytest.approx(result["median_guided_s"] / result["median_unguided_s"], rel=1e-2)
    assert set(result["guided_phases_s"]) >= {"scene_encoding", "denoising", "guidance", "polish", "selection"}


def test_enough_valid_candidates_skip_the_polish_and_a_spent_budget_says_so(planner, goal, free_observation):
    from m2diffuser_ros.planner.validity import OPEN_THRESHOLDS

    q0 = home_configuration().numpy()
    open_cfg = replace(planner.config, validity=replace(planner.config.validity, **OPEN_THRESHOLDS))
    raw = MotionPlanner(planner.model, planner.robot, replace(open_cfg, polish=replace(open_cfg.polish, enabled=False)))
    early = MotionPlanner(planner.model, planner.robot, replace(open_cfg, enough_valid=1))
    a, b = raw.plan(goal, free_observation, q0, seed=5), early.plan(goal, free_observation, q0, seed=5)
    assert b.note == "4 sampled candidates valid: no polish" and b.success and "no polish" in b.summary()
    np.testing.assert_array_equal(a.all_trajectories, b.all_trajectories)
    strict = MotionPlanner(planner.model, planner.robot, replace(planner.config, enough_valid=1))
    c = strict.plan(goal, free_observation, q0, seed=5)
    assert re.fullmatch(r"[1-4] of 4 candidates polished", c.note), c.note  # the untrained model's samples fail
    budget = MotionPlanner(planner.model, planner.robot, replace(planner.config, time_budget_s=1e-6))
    d = budget.plan(goal, free_observation, q0, seed=5)
    assert d.note == "time budget 1e-06 s spent before the polish" and d.timings["polish"] < 0.05
    with pytest.raises(ValueError, match="time_budget_s"):
        PlannerConfig(time_budget_s=-1.0)
