"""The benchmark on the data package's records: cases with ground truth and the planner's observation,
the expert scoring as it was validated, and the CLI end to end (slow: layout geometry, scans)."""

from pathlib import Path

import numpy as np
import pytest

from m2diffuser_ros.eval import cli
from m2diffuser_ros.eval.cases import DatasetCases
from m2diffuser_ros.eval.collision import scan_collision_model
from m2diffuser_ros.eval.config import MetricsConfig
from m2diffuser_ros.eval.metrics import evaluate_trajectory
from m2diffuser_ros.tasks import GoalTask, GraspTask, PlaceTask

ROOT = Path(__file__).resolve().parent.parent / "datasets"
SAMPLE = ROOT / "sample" / "train"

pytestmark = pytest.mark.slow


def sample_dir(task):
    d = SAMPLE / ("place" if task == "place" else "grasp")
    if not d.is_dir():
        pytest.skip(f"no {d}")
    return d


@pytest.mark.parametrize("task", ["goal", "grasp", "place"])
def test_expert_succeeds_on_the_ground_truth(robot, task):
    cases = DatasetCases("one", task, directory=sample_dir(task), robot=robot, limit=2)
    assert len(cases) >= 1
    for case in cases:
        assert isinstance(case.task, {"goal": GoalTask, "grasp": GraspTask, "place": PlaceTask}[task])
        assert case.expert.shape == (50, 10) and np.allclose(case.expert[0], case.q0)
        assert case.observation.model_points.shape == (4608, 3) and case.observation.sdf is not None
        np.testing.assert_array_equal(case.observation.model_points,
                                      cases.dataset[case.index]["points"].numpy()), "the network sees its training input"
        m = evaluate_trajectory(robot, case.expert, case.task, case.collision, MetricsConfig(), case.object_points, case.expert)
        assert m["success"], {k: v for k, v in m.items() if not k.endswith("curve")}
        # the planner's own (scan) view is coarser; it must at least answer
        evaluate_trajectory(robot, case.expert, case.task, scan_collision_model(case.observation), MetricsConfig())


def test_cli_end_to_end_without_a_model(tmp_path):
    d = sample_dir("goal")
    argv = ["--task", "goal", "--set", "one", "--set-dir", str(d), "--methods", "expert,ompl", "--limit", "1",
            "--out", str(tmp_path), "--no-progress"]
    assert cli.main(argv) == 0
    md = (tmp_path / "results.md").read_text()
    assert "m2diffuser-eval --task goal" in md and "| Test set one (seen layouts) | goal reaching | Expert | 1 | 100.00 |" in md
    assert (tmp_path / "raw" / "one" / "goal" / "one-goal-00000.json").is_file()
    assert (tmp_path / "final_errors_one.png").is_file()
    assert cli.main(["--report-only", "--out", str(tmp_path), "--no-plots"]) == 0


@pytest.mark.skipif(not (ROOT / "test1").is_dir(), reason="test set one not generated yet")
def test_committed_test_set_loads(robot):
    case = DatasetCases("one", "goal", ROOT, robot=robot, limit=1)[0]
    assert case.case_id == "one-goal-00000" and case.collision.source == "ground_truth"
