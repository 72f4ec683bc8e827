"""tasks.py: validated task dataclasses."""

import numpy as np
import pytest

from m2diffuser_ros.tasks import GoalTask, GraspTask, PlaceTask, TargetBox, TaskType


def test_task_types_and_goal_task():
    assert (TaskType.GOAL, TaskType.GRASP, TaskType.PLACE) == (0, 1, 2)
    T = np.eye(4)
    T[:3, 3] = [1, 0, 1]
    assert GoalTask(T).type == TaskType.GOAL
    with pytest.raises(ValueError, match="rigid"):
        GoalTask(np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValueError, match="shaped"):
        GoalTask(np.eye(3))


def test_grasp_and_place_tasks_validate():
    pts = np.zeros((10, 3))
    g = GraspTask("can_0", pts, np.stack([np.eye(4)] * 3))
    assert g.grasp_poses.shape == (3, 4, 4) and g.object_points.dtype == np.float32
    with pytest.raises(ValueError, match="grasp_poses"):
        GraspTask("can_0", pts, np.eye(4))
    with pytest.raises(ValueError, match="NaN"):
        GraspTask("can_0", np.full((2, 3), np.nan), np.stack([np.eye(4)]))
    box = TargetBox([1.0, 0.0, 0.7], [0.2, 0.1, 0.1], yaw=np.pi / 2)
    assert np.allclose(np.sort(box.corners_xy()[:, 0]), [0.95, 0.95, 1.05, 1.05])
    o_T_tcp = np.eye(4)
    o_T_tcp[2, 3] = 0.05
    task = PlaceTask("cup_3", o_T_tcp, pts, [0.07, 0.07, 0.1], pts, box)
    tcp = np.eye(4)
    tcp[:3, 3] = [1, 0, 0.8]
    assert np.allclose(task.object_pose(tcp)[:3, 3], [1, 0, 0.75])
    with pytest.raises(ValueError, match="object_extents"):
        PlaceTask("cup_3", o_T_tcp, pts, [0.0, 0.07, 0.1], pts, box)
    with pytest.raises(ValueError, match="TargetBox"):
        TargetBox([0, 0], [1, 1, 1])
