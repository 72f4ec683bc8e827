"""The trajectory polish (planner/polish.py): step-limit re-parametrisation, the smoothstep blend, and
the end-waypoint optimisation pulling a missed goal back within tolerance without moving q0."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from m2diffuser_ros.guidance.config import GuidanceConfig
from m2diffuser_ros.planner.polish import (
    PolishConfig,
    approach_line,
    nearest_grasp_pose,
    polish,
    reach_tcp_poses,
    reparametrize_head,
    reparametrize_uniform,
    smoothstep_blend,
)
from m2diffuser_ros.robot import RobotModel, home_configuration
from m2diffuser_ros.scene.sdf import SceneSDF
from m2diffuser_ros.task_error import goal_errors
from m2diffuser_ros.tasks import GoalTask

STEP_LIMITS = RobotModel().step_limits(torch.float64)


def test_reparametrization_meets_step_limits_and_keeps_the_path():
    gen = torch.Generator().manual_seed(0)
    # a path with uneven steps: most tiny, a few far beyond the limits; 20 limit-steps long in all
    steps = torch.rand((3, 49, 10), generator=gen, dtype=torch.float64) * 0.05 * STEP_LIMITS
    steps[:, 10] = 6.0 * STEP_LIMITS
    steps[:, 30] = -5.0 * STEP_LIMITS
    q = torch.cat([torch.zeros(3, 1, 10, dtype=torch.float64), steps.cumsum(1)], 1)
    assert ((q[:, 1:] - q[:, :-1]).abs() > STEP_LIMITS).any(), "the input violates the limits"
    out, length = reparametrize_uniform(q, STEP_LIMITS)
    assert out.shape == q.shape
    torch.testing.assert_close(out[:, 0], q[:, 0], rtol=0, atol=0)
    torch.testing.assert_close(out[:, -1], q[:, -1], rtol=0, atol=0)
    assert (length < 49).all()
    ratio = ((out[:, 1:] - out[:, :-1]).abs() / STEP_LIMITS).amax(-1)
    assert (ratio <= 1.0 + 1e-9).all()
    # every step is at most length / 49 (a chord is never longer than its arc; equal on straight parts)
    assert (ratio <= (length / 49)[:, None] + 1e-9).all()
    assert (ratio.amax(-1) >= 0.9 * length / 49).all()


def test_reparametrization_of_a_uniform_straight_line_is_the_identity():
    line = torch.linspace(0, 1, 50, dtype=torch.float64)[None, :, None] * (10 * STEP_LIMITS)
    out, length = reparametrize_uniform(line, STEP_LIMITS)
    torch.testing.assert_close(out, line)
    assert length.item() == pytest.approx(10.0)


def test_reparametrizing_the_head_keeps_the_approach_waypoints_and_counts_their_length():
    """The line's evenly spaced waypoints must not be crowded onto the final pose by the resampling."""
    gen = torch.Generator().manual_seed(3)
    steps = torch.rand((2, 49, 10), generator=gen, dtype=torch.float64) * 0.3 * STEP_LIMITS
    steps[:, 5] = 4.0 * STEP_LIMITS  # the head violates the limits; the last 6 steps are tiny
    steps[:, -6:] = 0.02 * STEP_LIMITS
    q = torch.cat([torch.zeros(2, 1, 10, dtype=torch.float64), steps.cumsum(1)], 1)
    out, length = reparametrize_head(q, STEP_LIMITS, fixed=6)
    torch.testing.assert_close(out[:, -7:], q[:, -7:], rtol=0, atol=0)  # the line's start, its 6 waypoints... and the end
    torch.testing.assert_close(out[:, 0], q[:, 0], rtol=0, atol=0)
    assert (((out[:, 1:-6] - out[:, :-7]).abs() / STEP_LIMITS).amax(-1) <= 1.0 + 1e-9).all()
    _, whole = reparametrize_uniform(q, STEP_LIMITS)
    torch.testing.assert_close(length, whole)  # the same path, the same length
    torch.testing.assert_close(reparametrize_head(q, STEP_LIMITS, fixed=0)[0], reparametrize_uniform(q, STEP_LIMITS)[0])


def test_smoothstep_blend_moves_only_the_end():
    q = torch.zeros(2, 50, 10, dtype=torch.float64)
    delta = torch.ones(2, 10, dtype=torch.float64)
    out = smoothstep_blend(q, delta)
    assert (out[:, 0] == 0).all() and torch.allclose(out[:, -1], delta)
    steps = out[:, 1:] - out[:, :-1]
    assert (steps >= 0).all() and steps[:, 0].abs().max() < steps[:, 24].abs().max()


def test_approach_line_puts_the_last_waypoints_on_the_final_approach_axis():
    robot = RobotModel()
    gen = torch.Generator().manual_seed(1)
    q = home_configuration(torch.float64)[None, None].repeat(2, 50, 1)
    q = q + 0.03 * torch.randn(q.shape, generator=gen, dtype=torch.float64)
    q[..., :2] += torch.linspace(0.0, 1.5, 50, dtype=torch.float64)[None, :, None]
    out = approach_line(robot, q, waypoints=6, distance=0.1, iterations=5)
    torch.testing.assert_close(out[:, :43], q[:, :43], rtol=0, atol=0)  # before the line, and q0
    torch.testing.assert_close(out[:, -1], q[:, -1], rtol=0, atol=0)  # the end pose itself
    tcp = robot.tcp_pose(out)
    final = tcp[:, -1]
    for j in range(1, 7):  # waypoint H-1-j at j/6 of 10 cm back along -z, the final orientation
        want = final[:, :3, 3] - (0.1 * j / 6) * final[:, :3, 2]
        assert (tcp[:, -1 - j, :3, 3] - want).norm(dim=-1).max() < 1e-4
        assert (tcp[:, -1 - j, :3, :3] - final[:, :3, :3]).norm(dim=(-1, -2)).max() < 1e-4
    limits = robot.joint_limits(torch.float64)
    assert ((out >= limits[:, 0]) & (out <= limits[:, 1])).all()
    assert approach_line(robot, q, waypoints=0, distance=0.1, iterations=5) is q


@pytest.fixture(scope="module")
def free_problem():
    robot = RobotModel()
    shape, voxel, origin = (61, 61, 22), 0.1, np.array([-3.0, -3.0, -0.1])
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1)
    floor = (origin + idx * voxel)[..., 2] <= -0.05
    observation = SimpleNamespace(sdf=SceneSDF.from_occupancy(floor, origin, voxel))
    target = home_configuration(torch.float64)
    target[:3] = torch.tensor([0.8, 0.3, 0.2], dtype=torch.float64)
    task = GoalTask(robot.tcp_pose(target).numpy())
    start = home_configuration(torch.float64)
    # a trajectory that ends beside the goal (the arm off by 0.25 rad at three joints)
    missed = target.clone()
    missed[[3, 5, 8]] += 0.25
    s = torch.linspace(0, 1, 50, dtype=torch.float64)[:, None]
    q = (start + s * (missed - start))[None].repeat(2, 1, 1)
    return robot, observation, task, q


def test_polish_reaches_a_missed_goal_without_moving_q0(free_problem):
    robot, observation, task, q = free_problem
    before = goal_errors(robot.tcp_pose(q[:, -1]).numpy(), task)
    assert before["position_error_m"].min() > 0.08
    out, info = polish(robot, GuidanceConfig(), PolishConfig(), q, observation, task)
    after = goal_errors(robot.tcp_pose(out[:, -1]).numpy(), task)
    assert after["position_error_m"].max() < 0.02, after
    assert after["orientation_error_deg"].max() < 5.0, after
    torch.testing.assert_close(out[:, 0], q[:, 0], rtol=0, atol=0)
    assert ((out[:, 1:] - out[:, :-1]).abs() <= STEP_LIMITS + 1e-9).all()
    limits = robot.joint_limits(torch.float64)
    assert ((out >= limits[:, 0]) & (out <= limits[:, 1])).all()
    assert info["path_length_steps"].shape == (2,)


def test_reach_tcp_poses_lands_on_the_goal_and_the_nearest_grasp_is_found(free_problem):
    robot, observation, task, q = free_problem
    goal = torch.as_tensor(task.goal_pose).expand(2, 4, 4)
    reached = reach_tcp_poses(robot, q[:, -1], goal, iterations=4)
    after = goal_errors(robot.tcp_pose(reached).numpy(), task)
    assert after["position_error_m"].max() < 1e-3 and after["orientation_error_deg"].max() < 0.1, after
    limits = robot.joint_limits(torch.float64)
    assert ((reached >= limits[:, 0]) & (reached <= limits[:, 1])).all()
    # the nearest of the candidates, a finger-swapped one counting as the same grasp
    tcp = robot.tcp_pose(q[:, -1])
    near, far = tcp[0].clone(), tcp[0].clone()
    near[:3, 3] += torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)
    near[:3, :2] *= -1.0  # the same grasp with the fingers swapped
    far[:3, 3] += torch.tensor([0.0, 0.4, 0.0], dtype=torch.float64)
    target = nearest_grasp_pose(tcp, torch.stack([far, near]).numpy(), rotation_weight=0.05)
    torch.testing.assert_close(target[:, :3, 3], near[:3, 3].expand(2, 3))
    torch.testing.assert_close(target[0, :3, :3], tcp[0, :3, :3])  # the swap that matches the TCP


def test_the_vertical_line_puts_the_last_waypoints_above_the_final_pose():
    """A placement's descent: the held object comes straight down onto its support."""
    robot = RobotModel()
    gen = torch.Generator().manual_seed(2)
    q = home_configuration(torch.float64)[None, None].repeat(2, 50, 1)
    q = q + 0.03 * torch.randn(q.shape, generator=gen, dtype=torch.float64)
    out = approach_line(robot, q, waypoints=6, distance=0.1, iterations=5, vertical=True)
    torch.testing.assert_close(out[:, :43], q[:, :43], rtol=0, atol=0)
    tcp = robot.tcp_pose(out)
    final = tcp[:, -1]
    for j in range(1, 7):
        want = final[:, :3, 3] + torch.tensor([0.0, 0.0, 0.1 * j / 6], dtype=torch.float64)
        assert (tcp[:, -1 - j, :3, 3] - want).norm(dim=-1).max() < 1e-4
        assert (tcp[:, -1 - j, :3, :3] - final[:, :3, :3]).norm(dim=(-1, -2)).max() < 1e-4


def test_the_descent_stops_its_last_waypoint_a_gap_above_the_support():
    robot = RobotModel()
    gen = torch.Generator().manual_seed(2)
    q = home_configuration(torch.float64)[None, None].repeat(2, 50, 1)
    q = q + 0.03 * torch.randn(q.shape, generator=gen, dtype=torch.float64)
    out = approach_line(robot, q, waypoints=6, distance=0.1, iterations=5, vertical=True, nearest=0.04)
    tcp = robot.tcp_pose(out)
    heights = (tcp[:, -7:-1, 2, 3] - tcp[:, -1:, 2, 3])  # waypoints H-7 .. H-2 above the final pose
    want = torch.linspace(0.1, 0.04, 6, dtype=torch.float64)
    assert (heights - want).abs().max() < 1e-4


def test_polish_disabled_stages_leave_the_trajectory_alone(free_problem):
    robot, observation, task, q = free_problem
    config = PolishConfig(end_iterations=0, trajectory_iterations=0, snap_iterations=0, approach_waypoints=0,
                          descent_waypoints=0, reparametrize=False)
    out, _ = polish(robot, GuidanceConfig(), config, q, observation, task)
    torch.testing.assert_close(out, q)


def test_polish_config_rejects_bad_values():
    with pytest.raises(ValueError, match="iterations"):
        PolishConfig(end_iterations=-1)
    with pytest.raises(ValueError, match="learning rates"):
        PolishConfig(end_learning_rate=0.0)
    with pytest.raises(ValueError, match="approach"):
        PolishConfig(approach_waypoints=-1)
    with pytest.raises(ValueError, match="approach_distance"):
        PolishConfig(approach_distance=0.0)
    with pytest.raises(ValueError, match="descent"):
        PolishConfig(descent_distance=0.0)
    with pytest.raises(ValueError, match="descent_last_gap"):
        PolishConfig(descent_last_gap=0.2)



@pytest.mark.slow
def test_shipped_model_with_polish_plans_the_bundled_goal_and_grasp():
    """End to end with the shipped checkpoint: guided sampling + polish gives a valid plan on the bundled
    scene within three seeds (seed 0 of the grasp fails since its end waypoint now must clear the table
    and keep the object out of the fingers), where the sampler alone (polish disabled) does not."""
    from dataclasses import replace

    from m2diffuser_ros.grasping.candidates import grasp_candidates
    from m2diffuser_ros.planner import MotionPlanner
    from m2diffuser_ros.planner.bundled import goal_problem, grasp_observation
    from m2diffuser_ros.planner.defaults import default_planner_config
    from m2diffuser_ros.resources import DEFAULT_CHECKPOINT, resolve_checkpoint
    from m2diffuser_ros.robot import home_configuration
    from m2diffuser_ros.scene.labels import LABEL_OBJECT
    from m2diffuser_ros.tasks import GraspTask

    planner = MotionPlanner.from_checkpoint(resolve_checkpoint(DEFAULT_CHECKPOINT), default_planner_config())
    q0 = home_configuration().numpy()
    goal, goal_obs = goal_problem(planner.robot, 0)
    obs = grasp_observation(0)
    points = obs.points[obs.labels == LABEL_OBJECT]
    grasp = GraspTask("demo_object", points, grasp_candidates(points))
    for task, observation in ((goal, goal_obs), (grasp, obs)):
        results = [planner.plan(task, observation, q0, seed=seed) for seed in range(3)]  # planning is stochastic
        valid = [r for r in results if r.success]
        assert valid, [r.summary() for r in results]
        assert ((np.abs(np.diff(valid[0].trajectory, axis=0)) <= STEP_LIMITS.numpy() + 1e-9).all())
    raw = MotionPlanner(planner.model, planner.robot, replace(planner.config, polish=PolishConfig(enabled=False),
                        route=replace(planner.config.route, enabled=False),
                        fallback=replace(planner.config.fallback, repair=False, rrt=False)))  # the sampler alone
    assert not raw.plan(grasp, obs, q0, seed=0).success


def _place_task(tilt_deg: float):
    from m2diffuser_ros.tasks import PlaceTask, TargetBox

    # the TCP 10 cm above the object's origin, approach (z) down; object box 6 x 6 x 10 cm
    object_from_tcp = np.eye(4)
    object_from_tcp[:3, :3] = np.diag([1.0, -1.0, -1.0])
    object_from_tcp[2, 3] = 0.10
    points = np.random.default_rng(0).uniform([-0.03, -0.03, 0.0], [0.03, 0.03, 0.1], (200, 3))
    box = TargetBox(np.array([1.0, 0.0, 0.7]), np.array([0.3, 0.3, 0.0]))
    task = PlaceTask("box", object_from_tcp, points, np.array([0.06, 0.06, 0.1]), points[:50] + [1.0, 0.0, 0.7], box)
    a = np.radians(tilt_deg)
    obj = np.eye(4)
    obj[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    obj[:3, 3] = [1.0, 0.0, 0.7]
    return task, obj @ object_from_tcp  # base <- TCP = base <- object @ object <- TCP


def test_placement_tilt_is_measured_penalised_and_refused():
    from m2diffuser_ros.planner.polish import placement_tilt_cost
    from m2diffuser_ros.planner.validity import ValidityConfig, _task_violations
    from m2diffuser_ros.task_error import place_errors

    for tilt, refused in ((0.0, False), (30.0, True)):
        task, tcp = _place_task(tilt)
        err = {k: float(v[0]) for k, v in place_errors(tcp[None], task).items()}
        assert err["tilt_deg"] == pytest.approx(tilt, abs=1e-6)
        cost = placement_tilt_cost(torch.as_tensor(tcp[None]), task)
        assert float(cost[0]) == pytest.approx(1.0 - np.cos(np.radians(tilt)), abs=1e-9)
        names = [v.constraint for v in _task_violations(err, task, ValidityConfig())]
        assert ("place_tilt" in names) == refused, names


@pytest.mark.parametrize("kind", ["goal", "grasp", "place"])
def test_end_objective_gradient_by_hand_matches_autograd(robot, kind):
    """The end stage's chain rule by hand (FK, posed points, the SDF's gradient) gives the value and
    gradient of the autograd objective, with the scene collision active, for every task type."""
    from m2diffuser_ros.planner.polish import _end_objective, _end_objective_and_gradient
    from m2diffuser_ros.scene.sdf import PatchedSDF
    from m2diffuser_ros.tasks import GraspTask, PlaceTask, TargetBox

    q0 = home_configuration(torch.float64)
    tcp = robot.tcp_pose(q0).detach().numpy()
    rng = np.random.default_rng(0)
    plate = rng.uniform([-0.3, -0.3, -0.04], [0.3, 0.3, -0.03], (4000, 3)) + tcp[:3, 3]  # 3-4 cm below the TCP
    sdf = SceneSDF.from_points(plate, box=(tcp[:3, 3] - 0.5, tcp[:3, 3] + 0.5))
    patch = SceneSDF.from_points(plate[:2000], box=(tcp[:3, 3] - 0.2, tcp[:3, 3] + 0.2))
    observation = SimpleNamespace(sdf=sdf, contact_field=lambda: PatchedSDF(sdf, patch))
    goal = tcp.copy()
    goal[:3, 3] += [0.05, -0.02, 0.03]
    if kind == "goal":
        task = GoalTask(goal)
    elif kind == "grasp":
        task = GraspTask("box", tcp[:3, 3] + rng.uniform(-0.02, 0.02, (50, 3)), goal[None])
    else:
        pts = rng.uniform([-0.03, -0.03, 0.0], [0.03, 0.03, 0.1], (200, 3))
        object_from_tcp = np.eye(4)
        object_from_tcp[2, 3] = 0.05
        box = TargetBox(goal[:3, 3] - [0, 0, 0.05], np.array([0.06, 0.06, 0.0]), 0.0)
        task = PlaceTask("box", object_from_tcp, pts, np.array([0.06, 0.06, 0.1]), plate[:300], box)
    guidance, config = GuidanceConfig(), PolishConfig()
    gen = torch.Generator().manual_seed(1)
    last = q0 + 0.05 * torch.randn(6, 10, generator=gen, dtype=torch.float64)
    leaf = last.clone().requires_grad_(True)
    reference = _end_objective(robot, guidance, config, leaf, observation, task)
    reference.sum().backward()
    value, gradient = _end_objective_and_gradient(robot, guidance, config, last, observation, task)
    torch.testing.assert_close(value, reference.detach(), rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(gradient, leaf.grad, rtol=1e-7, atol=1e-7)
    no_collision = GuidanceConfig(collision=replace(guidance.collision, weight=0.0))
    colliding = reference.detach() > _end_objective(robot, no_collision, config, last, observation, task) + 1e-6
    assert colliding.sum() >= 4, "the scene collision must act on most configurations"
