"""Targets from a detector's loose boxes: the object segmented out of its support and neighbours, the place
box's support surface without what stands on it, and the refusals that name the problem."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from m2diffuser_ros.scene.labels import LABEL_OBJECT, LABEL_PLACEMENT
from m2diffuser_ros.scene.segment import Box, BoxSegmentConfig, find_support
from m2diffuser_ros.scene.synthetic import Box as Prim
from m2diffuser_ros.service.targets import TargetError, grasp_candidates, label_box, placement_target

TOP = 0.75  # the table's surface
OBJECT = ((0.0, 0.0), (0.057, 0.123, 0.15))  # centre xy, size: graspable across its 5.7 cm
YAW = 0.6  # the oriented scenes are turned by this about z


def scene(objects=(OBJECT,), noise=0.0, yaw=0.0, seed=0, slab=0.04):
    """World points (N, 3), the index of each object's points (N,) (-1: table, floor), and the world <- local
    rotation. A table top ``slab`` thick (every face scanned, underside included, at the scan's density of the
    test sets), objects standing on it scanned denser (no bottom face), a floor."""
    rng = np.random.default_rng(seed)
    prims = [Prim((0.0, 0.0, TOP - slab / 2), (1.2, 0.8, slab), density=2500.0),
             Prim((0.0, 0.0, -0.01), (3.0, 3.0, 0.02), faces="top", density=300.0)]
    owner = [-1, -1]
    for k, ((x, y), size) in enumerate(objects):
        prims.append(Prim((x, y, TOP + size[2] / 2), size, faces="no_bottom", density=25000.0))
        owner.append(k)
    parts = [p.sample(rng) for p in prims]
    points = np.concatenate(parts)
    who = np.concatenate([np.full(len(x), o) for x, o in zip(parts, owner)])
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    points = points @ R.T + rng.normal(0.0, noise, points.shape)
    return points, who, R


def box_around(points, margin, R=None):
    """A detector's box: the points' box along R's axes (None: the world's), grown by ``margin`` on every side."""
    R = np.eye(3) if R is None else R
    local = points @ R
    lo, hi = local.min(0) - margin, local.max(0) + margin
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, R @ ((lo + hi) / 2)
    return Box(T, hi - lo)


@pytest.mark.parametrize("oriented", [False, True], ids=["axis-aligned", "oriented"])
@pytest.mark.parametrize("margin", [0.0, 0.03, 0.05])
def test_the_object_is_segmented_from_a_loose_box_and_graspable(margin, oriented):
    points, who, R = scene(objects=(OBJECT, ((0.0, 0.19), (0.08, 0.08, 0.1))), yaw=YAW)  # a neighbour 6 cm away
    box = box_around(points[who == 0], margin, R if oriented else np.eye(3))
    labels, segment = label_box(points, None, box, LABEL_OBJECT, margin=0.01)
    got = labels == LABEL_OBJECT
    assert np.all(who[got] == 0), "only the object's points are the object: not the table, not the neighbour"
    assert got.sum() >= 0.9 * (who == 0).sum()
    assert segment.support is not None and abs(segment.support.height - TOP) < 0.003
    poses = grasp_candidates(points[got])  # graspable from its own points, whatever the box's size
    assert len(poses) > 0 and np.all(poses[:, 2, 3] > TOP + 0.02)


def test_a_tall_margin_into_a_thin_shelf_board_finds_its_top():
    points, who, _ = scene(slab=0.02)  # the board's underside, 2 cm below its top, lies inside the box
    support = find_support(points, box_around(points[who == 0], 0.05), margin=0.01)
    assert support is not None and abs(support.height - TOP) < 0.003


def test_a_noisy_scan_still_gives_the_object_alone():
    points, who, _ = scene(noise=0.003, seed=3)
    labels, segment = label_box(points, None, box_around(points[who == 0], 0.03), LABEL_OBJECT, margin=0.01)
    got = labels == LABEL_OBJECT
    assert np.mean(who[got] == 0) > 0.99 and got.sum() >= 0.8 * (who == 0).sum()
    assert segment.support.spread < 0.005


def test_a_neighbour_reaching_into_the_box_stays_scene():
    points, who, _ = scene(objects=(OBJECT, ((0.09, 0.0), (0.08, 0.2, 0.12))))  # 3.2 cm away, inside the 5 cm margin
    labels, segment = label_box(points, None, box_around(points[who == 0], 0.05), LABEL_OBJECT, margin=0.01)
    got = labels == LABEL_OBJECT
    assert np.all(who[got] == 0) and segment.clusters_left == 1


def test_a_box_holding_two_objects_is_refused():
    points, who, _ = scene(objects=(((0.0, -0.06), (0.06, 0.06, 0.12)), ((0.0, 0.06), (0.06, 0.06, 0.12))))
    with pytest.raises(TargetError, match="the box holds two objects"):
        label_box(points, None, box_around(points[who >= 0], 0.03), LABEL_OBJECT, margin=0.01)


def test_a_small_thing_beside_the_object_is_not_a_second_object():
    points, who, _ = scene(objects=(OBJECT, ((0.0, 0.1), (0.02, 0.02, 0.02))))
    labels, _ = label_box(points, None, box_around(points[who >= 0], 0.03), LABEL_OBJECT, margin=0.01)
    assert np.all(who[labels == LABEL_OBJECT] == 0)


def test_the_refusals_name_the_problem():
    points, who, _ = scene()
    lifted = box_around(points[who == 0], 0.02)
    lifted.pose[2, 3] += 2.0  # in the air
    with pytest.raises(TargetError, match="holds no scan point"):
        label_box(points, None, lifted, LABEL_OBJECT, margin=0.01)
    bare = Box(np.eye(4), np.array([0.1, 0.1, 0.06]))
    bare.pose[:3, 3] = [0.3, -0.25, TOP]  # a patch of bare table
    with pytest.raises(TargetError, match="nothing stands in the box above the surface it is on"):
        label_box(points, None, bare, LABEL_OBJECT, margin=0.01)
    wall = Prim((0.0, 0.5, 1.0), (1.0, 0.02, 1.0), density=4000.0).sample(np.random.default_rng(1))
    on_wall = Box(np.eye(4), np.array([0.3, 0.1, 0.3]))
    on_wall.pose[:3, 3] = [0.0, 0.5, 1.2]
    with pytest.raises(TargetError, match="no surface to place on"):
        label_box(wall, None, on_wall, LABEL_PLACEMENT, margin=0.01)


@pytest.mark.parametrize("oriented", [False, True], ids=["axis-aligned", "oriented"])
def test_the_place_box_is_the_support_surface_not_what_stands_on_it(oriented):
    mug = ((0.02, 0.03), (0.08, 0.08, 0.1))
    points, who, R = scene(objects=(mug,), yaw=YAW if oriented else 0.0)
    area = Box(np.eye(4), np.array([0.3, 0.25, 0.2]))  # an area of the table with a mug standing in it
    area.pose[:3, :3] = R
    area.pose[:3, 3] = [0.0, 0.0, TOP + 0.05]
    labels, segment = label_box(points, None, area, LABEL_PLACEMENT, margin=0.01)
    got = labels == LABEL_PLACEMENT
    assert np.all(np.abs(points[got, 2] - TOP) < 0.01), "only the table's surface"
    assert not np.any(got & (points[:, 2] > TOP + 0.01)), "the mug stays scene"
    target = placement_target(points[got])
    assert abs(target.center[2] - TOP) < 0.003
    np.testing.assert_allclose(sorted(target.size[:2]), [0.27, 0.32], atol=0.02)  # the box's area, its margin in


def test_segmentation_config_is_validated():
    with pytest.raises(ValueError, match="cluster_distance_m"):
        BoxSegmentConfig(cluster_distance_m=0.0)
    with pytest.raises(ValueError, match="second_object_ratio"):
        BoxSegmentConfig(second_object_ratio=1.5)


def _cloud_and_pose(points):
    from m2diffuser_ros.bag import messages as m
    from m2diffuser_ros.scene.pointcloud import encode_pointcloud2
    from m2diffuser_ros.scene.pose import PlanarPose

    return m.cloud_message(encode_pointcloud2(points.astype(np.float32), None, "world")), \
        PlanarPose(-1.0, 0.0, 0.0, frame_id="world")


def _marker(box: Box, frame: str):
    from m2diffuser_ros.bag import messages as m
    from m2diffuser_ros.service.targets import MARKER_CUBE, matrix_quaternion

    w, x, y, z = matrix_quaternion(box.pose[:3, :3])
    p = box.pose[:3, 3]
    return m.make(m.MARKER, header=m.header(frame, 0), type=MARKER_CUBE,
                  pose=m.make("geometry_msgs/msg/Pose", position=m.make("geometry_msgs/msg/Point", x=p[0], y=p[1], z=p[2]),
                              orientation=m.make("geometry_msgs/msg/Quaternion", w=w, x=x, y=y, z=z)),
                  scale=m.make("geometry_msgs/msg/Vector3", x=box.size[0], y=box.size[1], z=box.size[2]))


def test_the_request_path_labels_a_bare_scan_from_a_base_frame_box_and_refuses_two_objects():
    from m2diffuser_ros.robot import RobotModel
    from m2diffuser_ros.service.request_core import PlanRefused, RequestSession

    session = RequestSession(SimpleNamespace(robot=RobotModel()))
    points, who, R = scene(objects=(OBJECT, ((0.0, 0.19), (0.08, 0.08, 0.1))), yaw=YAW)
    cloud, pose = _cloud_and_pose(points)
    world_box = box_around(points[who == 0], 0.03, R)
    base_box = Box(np.linalg.inv(pose.to_matrix()) @ world_box.pose, world_box.size)  # the detector's base frame
    box = session.target_box("grasp", lambda kind: _marker(base_box, "base_link"), pose)
    np.testing.assert_allclose(box.pose, world_box.pose, atol=1e-9)
    observation, notes = session.build_observation("grasp", cloud, pose, None, box)
    assert (observation.labels == LABEL_OBJECT).sum() > 0
    assert notes[0].startswith("target from ~/target_box: ") and "are the object (support at z = 0.750 m" in notes[0]

    two, both, _ = scene(objects=(((0.0, -0.06), (0.06, 0.06, 0.12)), ((0.0, 0.06), (0.06, 0.06, 0.12))))
    cloud, pose = _cloud_and_pose(two)
    with pytest.raises(PlanRefused, match="bad target box on ~/target_box: the box holds two objects"):
        session.build_observation("grasp", cloud, pose, None, box_around(two[both >= 0], 0.03))
