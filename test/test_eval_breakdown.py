"""The honest headline and the failure breakdown: published success on constructed rows (a refused plan
never counts, however the ground truth judges it), the planner-path shares, the first collision's
body part on hand-made geometry, the breakdown's counts, and a tiny eval with the untrained checkpoint
whose breakdown one command regenerates."""

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from support.handmade_eval import box_sdf, goal_case, observation_for_goal, straight_line, union

from m2diffuser_ros.eval import breakdown
from m2diffuser_ros.eval.collision import CollisionModel
from m2diffuser_ros.eval.config import EvalConfig, MetricsConfig
from m2diffuser_ros.eval.methods import ExpertMethod, PlannerMethod
from m2diffuser_ros.eval.metrics import aggregate, evaluate_trajectory
from m2diffuser_ros.eval.outcome import failure_reason, plan_path, published, published_success
from m2diffuser_ros.eval.report import CSV_FIELDS, summarize, write_report
from m2diffuser_ros.eval.runner import CaseList, load_results, run
from m2diffuser_ros.planner import MotionPlanner, PlannerConfig
from m2diffuser_ros.robot import home_configuration
from m2diffuser_ros.scene.sdf import SceneSDF
from m2diffuser_ros.tasks import GoalTask, PlaceTask, TargetBox
from m2diffuser_ros.tools.fixtures import tiny_checkpoint

CFG = MetricsConfig(surface_points=512)


def row(success=True, valid=True, path=None, collide=False, part="", waypoint=-1, self_only=False, task_ok=True,
        physics=None, support="table", method="guided", case="c", error=None, planner=True):
    """One constructed record: ``valid`` is the planner's verdict, the metrics the ground truth's."""
    info = {"planner_valid": valid} if planner else {}
    if path is not None:
        info["path"] = path
    m = None
    if error is None:
        m = {"success": success, "scene_collision": collide and not self_only, "self_collision": self_only,
             "collision_part": part, "collision_waypoint": waypoint if collide and not self_only else -1,
             "first_violation_waypoint": waypoint, "joint_limit_violation": False, "task_ok": task_ok,
             "collision_depth_m": 0.02 * collide, "config_sparc": -1.5, "ee_sparc": -1.5, "smooth": True,
             "smooth_paper": False, "step_limit_ratio": 0.5, "ee_path_m": 1.0, "ee_path_deg": 10.0,
             "final_position_error_m": 0.01, "final_orientation_error_deg": 1.0}
        if physics is not None:
            m.update(physics={"physics_ok": physics}, geometric_task_ok=task_ok, task_ok=physics)
    return {"set": "one", "task": "grasp", "method": method, "category": "mug", "support": support, "case_id": case,
            "metrics": m, "info": info, "solve_time_s": 1.0, "error": error}


def test_a_refused_plan_never_counts_as_a_published_success():
    refused_but_fine = row(success=True, valid=False)
    assert not published(refused_but_fine) and not published_success(refused_but_fine)
    assert failure_reason(refused_but_fine) == "refused"
    rs = [row(), row(path="repaired"), row(path="fallback"), refused_but_fine, row(success=False, valid=False, collide=True),
          row(success=False, collide=True, part="base", waypoint=12)]
    a = aggregate(rs)
    assert a["success_pct"] == pytest.approx(400 / 6), "today's figure: the ground truth alone"
    assert a["published_success_pct"] == pytest.approx(300 / 6), "the headline: published and successful"
    assert a["published_success_pct"] <= a["success_pct"] and a["published_pct"] == pytest.approx(400 / 6)
    # the four published plans: two sampled (one has no path: a planner without the field), one repaired, one fallback
    assert (a["path_sampled_pct"], a["path_repaired_pct"], a["path_fallback_pct"]) == pytest.approx((50.0, 25.0, 25.0))
    assert plan_path(refused_but_fine) == "" and plan_path(row()) == "sampled"
    expert = aggregate([row(planner=False, method="expert")])
    assert expert["published_success_pct"] == 100.0 and np.isnan(expert["path_sampled_pct"]), "no planner, no paths"


def test_the_headline_leads_the_csv_and_table_ii(tmp_path):
    assert CSV_FIELDS.index("published_success_pct") < CSV_FIELDS.index("success_pct")
    assert {"path_sampled_pct", "path_repaired_pct", "path_fallback_pct"} <= set(CSV_FIELDS)
    md = write_report([row(), row(success=True, valid=False, case="d")], tmp_path, plots=False).read_text()
    assert "| Tasks | Published & successful (%) ↑ | Success (%) |" in md
    assert "| 2 | 50.00 | 100.00 |" in md and "failures.md" in md
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert list(rows[0])[8:10] == ["published_success_pct", "success_pct"]
    assert (float(rows[0]["published_success_pct"]), float(rows[0]["success_pct"])) == (50.0, 100.0)


def test_breakdown_counts_constructed_failures():
    rs = [row(case="ok"),
          row(success=True, valid=False, case="r1"),  # refused, would have succeeded
          row(success=False, valid=False, collide=True, part="base", waypoint=23, case="r2"),  # refused, colliding
          row(success=False, collide=True, part="base", waypoint=27, support="shelf", case="p1"),
          row(success=False, collide=True, part="held_object", waypoint=41, case="p2"),
          row(success=False, collide=True, self_only=True, waypoint=3, support="shelf", case="p3"),
          row(success=False, task_ok=False, support="desk", case="t1"),
          row(success=False, task_ok=True, physics=False, case="f1"),  # geometry fine, physics not
          row(success=False, task_ok=False, physics=False, case="f2"),  # the pose already fails the task check
          row(error="RuntimeError: boom", support="", case="e1")]
    g = breakdown.breakdown(rs)["groups"][0]
    assert (g["n"], g["published"], g["published_success"], g["success"], g["failures"]) == (10, 7, 1, 2, 9)
    assert g["by_reason"] == {"refused": 2, "collision": 3, "joint_limits": 0, "task": 2, "physics": 1, "error": 1}
    assert (g["refused_gt_success"], g["refused_gt_colliding"]) == (1, 1)
    assert g["colliding"] == 4 and g["by_part"] == {"base": 2, "arm": 0, "gripper": 0, "held_object": 1, "self": 1,
                                                    "unknown": 0}
    assert g["by_part_reason"]["refused"]["base"] == 1 and g["by_part_reason"]["collision"]["base"] == 1
    assert g["by_support"] == {"desk": {"tasks": 1, "failures": 1}, "shelf": {"tasks": 2, "failures": 2},
                               "table": {"tasks": 6, "failures": 5}, "unknown": {"tasks": 1, "failures": 1}}
    assert g["by_waypoint"] == {"0-9": 1, "20-29": 2, "40-49": 1} and g["violating"] == 4
    assert g["cases"]["refused"] == ["r1", "r2"] and g["cases"]["physics"] == ["f1"]
    md = "\n".join(breakdown.markdown({"waypoint_bin": 10, "groups": [g]}))
    for title in ("By reason", "By body part", "By support furniture", "By waypoint"):
        assert f"## {title}" in md
    assert "| 2 / 2 |" in md and "2 (50 %)" in md


def test_first_collision_body_part(robot):
    home = home_configuration(torch.float64).numpy()
    ahead = home.copy()
    ahead[0] = 1.0
    q = straight_line(home, ahead, profile="linear")
    board = CollisionModel(box_sdf([1.0, 0.0, 0.06], [0.2, 3.0, 0.04]), None, 0.0)  # a low board ahead of the base
    m = evaluate_trajectory(robot, q, GoalTask(np.eye(4)), board, CFG)
    assert m["scene_collision"] and m["collision_part"] == "base" and 0 < m["collision_waypoint"] < 49
    assert m["first_violation_waypoint"] == m["collision_waypoint"]
    tcp = robot.tcp_pose(torch.as_tensor(q[-1])).numpy()[:3, 3]
    ball = CollisionModel(lambda p: (p - torch.as_tensor(tcp).to(p)).norm(dim=-1) - 0.09, None, 0.0)
    m = evaluate_trajectory(robot, q, GoalTask(np.eye(4)), ball, CFG)
    assert m["collision_part"] == "gripper" and m["collision_waypoint"] >= 45
    free = evaluate_trajectory(robot, q, GoalTask(np.eye(4)), CollisionModel(union(), None, 0.0), CFG)
    assert free["collision_part"] == "" and free["first_violation_waypoint"] == -1
    # a held cube 8 cm ahead of the fingertips meets a block at the first waypoint
    T = robot.tcp_pose(torch.as_tensor(home)).numpy()
    obj = np.eye(4)
    obj[:3, 3] = T[:3, 3] + [0.08, 0.0, -0.03]
    pts = np.random.default_rng(0).uniform(-0.03, 0.03, (300, 3))
    task = PlaceTask("box", np.linalg.inv(obj) @ T, pts, np.full(3, 0.06), pts[:10] + obj[:3, 3],
                     TargetBox(obj[:3, 3] + [1.0, 0, 0], np.full(3, 0.1)))
    block = CollisionModel(box_sdf(obj[:3, 3] + [0.0, 0.0, -0.03], [0.08, 0.08, 0.02]), None, 0.0)
    m = evaluate_trajectory(robot, q, task, block, CFG)
    assert m["collision_part"] == "held_object" and m["collision_waypoint"] == 0


@pytest.fixture(scope="module")
def tiny_eval(robot, tmp_path_factory):
    """Expert and the untrained tiny checkpoint's planner on two hand-made goal cases."""
    out = tmp_path_factory.mktemp("tiny-eval")
    floor = np.zeros((20, 20, 4), bool)
    floor[:, :, 0] = True
    sdf = SceneSDF.from_occupancy(floor, [-2.0, -2.0, -0.15], 0.2)
    cases = []
    for i, dx in enumerate((1.0, 1.5)):
        q0 = home_configuration(torch.float64).numpy()
        goal = q0.copy()
        goal[:3] = [dx, 0.3, 0.2]
        c = goal_case(robot, q0, goal, union(), case_id=f"hand-goal-{i:05d}", expert=straight_line(q0, goal), index=i)
        c.observation, c.support = observation_for_goal(robot, c.task.goal_pose, sdf), "table"
        cases.append(c)
    pc = PlannerConfig(num_candidates=2, denoising_steps=2)
    pc = replace(pc, guidance=replace(pc.guidance, refine_steps=0, inner_steps=1, surface_points=32),
                 polish=replace(pc.polish, enabled=False), validity=replace(pc.validity, surface_points=128))
    if hasattr(pc, "fallback"):  # the planner's plan B: off, this test is about the eval's bookkeeping
        pc = replace(pc, fallback=replace(pc.fallback, repair=False, rrt=False))
    planner = MotionPlanner.from_checkpoint(tiny_checkpoint(out / "tiny"), pc, robot)
    config = EvalConfig(metrics=MetricsConfig(surface_points=256))
    run([CaseList(cases)], [ExpertMethod(), PlannerMethod("guided", planner)], robot, config, out / "eval", progress=False)
    write_report(load_results(out / "eval"), out / "eval", plots=False)
    return out / "eval"


def test_tiny_eval_writes_the_headline_and_the_breakdown(tiny_eval, tmp_path):
    records = load_results(tiny_eval)
    guided = [r for r in records if r["method"] == "guided"]
    assert len(guided) == 2 and all(r["support"] == "table" and "path" in r["info"] for r in guided)
    assert all("first_violation_waypoint" in r["metrics"] and "collision_part" in r["metrics"] for r in guided)
    rows = {r["method"]: r for r in csv.DictReader(open(tiny_eval / "results.csv"))}
    g = rows["guided"]
    assert float(g["published_success_pct"]) == pytest.approx(50.0 * sum(map(published_success, guided)))
    assert float(g["published_success_pct"]) <= float(g["success_pct"])
    assert float(rows["expert"]["published_success_pct"]) == 100.0 and rows["expert"]["path_sampled_pct"] == ""
    stored = json.loads((tiny_eval / "failures.json").read_text())
    by = {x["method"]: x for x in stored["groups"]}
    assert by["expert"]["failures"] == 0 and sum(by["guided"]["by_reason"].values()) == by["guided"]["failures"]
    assert summarize(records)[0]["method"] == "expert"
    # one command regenerates the breakdown from the folder, planning nothing
    assert breakdown.main([str(tiny_eval), "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "failures.json").read_text()) == stored
    assert "## By reason" in (tmp_path / "failures.md").read_text()
    assert breakdown.main([str(tmp_path / "nothing")]) == 1
