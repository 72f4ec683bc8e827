"""Antipodal grasp candidates."""

import numpy as np
import torch

from m2diffuser_ros.data.grasps import grasp_candidates, object_sdf
from m2diffuser_ros.data.objects import CATEGORIES, make_object


def test_candidates_are_rigid_collision_free_and_antipodal(robot):
    spec = make_object("can", 3)
    T = grasp_candidates(spec)
    assert T.ndim == 3 and T.shape[1:] == (4, 4) and len(T) > 20
    R = T[:, :3, :3]
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-6)
    z = R[:, :, 2]
    top, side = z[:, 2] < -0.7, np.abs(z[:, 2]) < 0.3
    assert top.any() and side.any() and (top | side).all()
    g = robot.gripper_points_at_pose(torch.as_tensor(T, dtype=torch.float32), 256)
    assert (object_sdf("can", 3).query(g).amin(-1) > 0.003).all()  # the filter's own check
    dense = robot.gripper_points_at_pose(torch.as_tensor(T, dtype=torch.float32), 1024)
    assert (object_sdf("can", 3).query(dense).amin(-1) > -0.0025).all()  # denser: within half a fine voxel
    # the fingers straddle the can: its centre axis lies between the finger pads
    centre = T[:, :3, 3] - 0.025 * z
    assert (np.linalg.norm(centre[:, :2], axis=1) < 0.035).mean() > 0.5


def test_every_category_is_graspable():
    for category in CATEGORIES:
        assert len(grasp_candidates(make_object(category, 0))) > 0, category
