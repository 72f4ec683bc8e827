"""The floor map, the base route and plan B on hand-made scenes: a thin leg under the base, a wall between
the start and the goal."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from m2diffuser_ros.guidance.config import GuidanceConfig
from m2diffuser_ros.planner.fallback import FallbackConfig, ScanStateChecker, plan_b
from m2diffuser_ros.planner.polish import PolishConfig
from m2diffuser_ros.planner.route import RouteConfig, relay_along, roadmap_of, seed_along_route
from m2diffuser_ros.planner.rrt import available
from m2diffuser_ros.planner.validity import ValidityConfig, base_clearance, check_candidates
from m2diffuser_ros.robot import RobotModel, home_configuration
from m2diffuser_ros.scene.crop import CropConfig
from m2diffuser_ros.scene.floor import FloorConfig, FloorMap
from m2diffuser_ros.scene.sdf import SceneSDF, SDFConfig
from m2diffuser_ros.tasks import GoalTask

CROP = CropConfig()


def box_points(lower, upper, spacing=0.01) -> np.ndarray:
    """Points on a grid filling the box lower..upper (3,)."""
    axes = [np.arange(lo, hi + 1e-9, spacing) for lo, hi in zip(lower, upper)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def scene(points: np.ndarray) -> SimpleNamespace:
    """The parts of a SceneObservation the planner's checks read: the scan SDF and the floor map."""
    return SimpleNamespace(sdf=SceneSDF.from_points(points, SDFConfig(), box=CROP),
                           floor=FloorMap.from_points(points, CROP.lower, CROP.upper, FloorConfig()))


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


def test_the_floor_map_resolves_a_leg_thinner_than_the_sdf_voxels():
    leg = box_points([0.10, 0.10, 0.02], [0.135, 0.135, 0.7], 0.005)  # 3.5 cm square, 70 cm tall
    floor = FloorMap.from_points(leg, CROP.lower, CROP.upper, FloorConfig())
    d = floor.query(torch.tensor([[0.1175, 0.1175], [0.3175, 0.1175], [0.1175, -0.5]]))
    assert d[0] < 0, "the leg's centre is inside"
    assert abs(float(d[1]) - 0.1825) < 0.02 and abs(float(d[2]) - 0.5925) < 0.02
    high = box_points([0.10, 0.10, 0.5], [0.135, 0.135, 0.7], 0.005)  # above the base: not on the floor map
    assert not FloorMap.from_points(high, CROP.lower, CROP.upper, FloorConfig()).occupied.any()


def test_validity_refuses_a_base_standing_over_a_thin_leg(robot):
    leg = box_points([0.05, 0.05, 0.02], [0.085, 0.085, 0.25], 0.005)  # under the base body at q = home
    obs = scene(leg)
    q = home_configuration(torch.float32)[None, None].repeat(1, 3, 1)
    config = ValidityConfig(surface_points=256)
    clearance = base_clearance(robot, obs, q, config)
    assert clearance.shape == (1, 3) and (clearance < 0).all()
    report = check_candidates(robot, q, obs, GoalTask(robot.tcp_pose(q[0, -1]).numpy()), config)[0]
    assert any(v.constraint == "footprint" for v in report.violations), report.reason()
    assert "base footprint on the floor map" in report.reason()
    moved = q.clone()
    moved[..., 0] = 1.5  # 1.5 m ahead, the leg far behind
    assert base_clearance(robot, obs, moved, config).min() > 0.5


def wall_scene():
    """A wall 1.2 m wide and 1.2 m tall across x = 1 m, between the start and a goal 2 m ahead."""
    return scene(box_points([0.95, -0.6, 0.02], [1.05, 0.6, 1.2], 0.02))


def straight(q0: torch.Tensor, q1: torch.Tensor, horizon: int = 50) -> torch.Tensor:
    s = torch.linspace(0, 1, horizon, dtype=q0.dtype)[:, None]
    return q0 + s * (q1 - q0)


def test_the_route_goes_around_the_wall_and_relays_a_candidate_at_its_pace(robot):
    obs = wall_scene()
    config = RouteConfig()
    roadmap = roadmap_of(obs, config)
    route = roadmap.paths_from(np.zeros(2), np.array([[2.0, 0.0]]))[0]
    assert route is not None and np.abs(route[:, 1]).max() > 0.6 + config.radius - 0.05, "around the wall, not through it"
    xy = np.stack([np.linspace(0, 2, 50), np.zeros(50)], -1)
    relaid = relay_along(xy, route)
    np.testing.assert_allclose(relaid[[0, -1]], xy[[0, -1]], atol=0.05)
    q0 = home_configuration(torch.float32)
    q1 = q0.clone()
    q1[0] = 2.0
    trajs = torch.stack([straight(q0, q1), straight(q0, q0)])  # through the wall; standing still
    out, seeded, note = seed_along_route(robot, trajs, obs, config)
    assert seeded == [0] and "re-laid" in note
    before = base_clearance(robot, obs, trajs[:1], ValidityConfig()).min()
    after = base_clearance(robot, obs, out[:1], ValidityConfig()).min()
    assert before < 0 < after, (before, after)
    torch.testing.assert_close(out[:, [0, -1]], trajs[:, [0, -1]])
    torch.testing.assert_close(out[1], trajs[1])
    torch.testing.assert_close(out[:, :, 2:], trajs[:, :, 2:])


@pytest.mark.slow
@pytest.mark.skipif(not available(), reason="the OMPL bindings are not installed")
def test_plan_b_finds_the_way_around_the_wall_when_every_candidate_goes_through_it(robot):
    obs = wall_scene()
    q0 = home_configuration(torch.float32)
    q1 = q0.clone()
    q1[0] = 2.0
    task = GoalTask(robot.tcp_pose(q1.double()).numpy())
    validity = ValidityConfig(surface_points=256)
    trajs = straight(q0, q1)[None].repeat(2, 1, 1)
    reports = check_candidates(robot, trajs, obs, task, validity)
    assert not any(r.valid for r in reports)
    assert ScanStateChecker(robot, obs, task, validity)(torch.stack([q0, q1]).double()).all()
    config = FallbackConfig(repair=False, time_limit_s=20.0, budget_s=40.0)
    outcome = plan_b(robot, GuidanceConfig(), PolishConfig(), config, trajs, reports, [0.0, 1.0], obs, task,
                     validity, seed=0)
    assert outcome.path == "fallback", outcome.notes
    valid = [b for b, r in enumerate(outcome.reports) if r.valid]
    path = outcome.trajectories[valid[0]]
    assert path.shape == (50, 10)
    torch.testing.assert_close(path[0], q0)
    torch.testing.assert_close(path[-1], q1)
    assert path[:, 1].abs().max() > 0.6, "around the wall"
    assert "RRTConnect" in outcome.notes[-1] and "valid" in outcome.notes[-1]


def test_plan_b_says_why_it_failed_when_the_goal_is_inside_the_wall(robot):
    obs = wall_scene()
    q0 = home_configuration(torch.float32)
    q1 = q0.clone()
    q1[0] = 1.0  # the base inside the wall
    task = GoalTask(robot.tcp_pose(q1.double()).numpy())
    validity = ValidityConfig(surface_points=256)
    trajs = straight(q0, q1)[None]
    reports = check_candidates(robot, trajs, obs, task, validity)
    config = replace(FallbackConfig(), repair_iterations=2, time_limit_s=0.5, budget_s=30.0)
    outcome = plan_b(robot, GuidanceConfig(), PolishConfig(), config, trajs, reports, [0.0], obs, task, validity,
                     seed=0)
    assert outcome.path == ""
    assert outcome.notes[0].startswith("repair: 0 of 1 valid")
    if available():
        assert any("its end is not free" in n for n in outcome.notes), outcome.notes


def test_the_exact_check_sees_scan_points_nearer_than_the_clearance_and_spares_the_grasped_target(robot):
    from m2diffuser_ros.planner.validity import exact_violation
    from m2diffuser_ros.tasks import GraspTask

    q = home_configuration(torch.float32)[None].repeat(3, 1)
    tip = robot.surface_points(q[-1], 1024)[0].double().numpy()  # a point on the robot's surface
    near = tip + np.array([0.0, 0.0, 0.003])  # one scan point 3 mm from it
    obs = SimpleNamespace(points=near[None], labels=np.array([0]), obstacle_labels=(0, 1))
    config = ValidityConfig(surface_points=1024)
    goal = GoalTask(robot.tcp_pose(q[-1].double()).numpy())
    violation = exact_violation(robot, q, obs, goal, config)
    assert violation is not None and violation.constraint == "exact_collision" and violation.waypoint == 0
    assert "cm from the robot" in violation.message
    far = SimpleNamespace(points=(tip + np.array([0.0, 0.0, 0.5]))[None], labels=np.array([0]), obstacle_labels=(0, 1))
    assert exact_violation(robot, q, far, goal, config) is None
    assert exact_violation(robot, q, obs, goal, replace(config, exact_clearance=None)) is None
    # a grasp: the target's points may touch the last waypoint and come near its approach, not the waypoints before
    grasp = GraspTask("target", near[None], robot.tcp_pose(q[-1:].double()).numpy())
    target = SimpleNamespace(points=near[None], labels=np.array([1]), obstacle_labels=(0, 1))
    assert exact_violation(robot, q[-1:], target, grasp, config) is None
    assert exact_violation(robot, q, target, grasp, replace(config, approach_contact_waypoints=1)).waypoint == 0
    assert exact_violation(robot, q, target, grasp, replace(config, approach_contact_waypoints=2)) is None
