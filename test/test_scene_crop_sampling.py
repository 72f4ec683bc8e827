"""Crop into the base frame, frame checks, and seeded fixed-size sampling of the model input."""

import math

import numpy as np
import pytest

from m2diffuser_ros.scene.crop import CropConfig, CroppedCloud, crop_to_base
from m2diffuser_ros.scene.labels import (
    LABEL_OBJECT,
    LABEL_PLACEMENT,
    LABEL_SCENE,
    SEGMENT_GOAL,
    SEGMENT_OBJECT,
    SEGMENT_PLACEMENT,
)
from m2diffuser_ros.scene.pose import PlanarPose
from m2diffuser_ros.scene.sampling import SamplingConfig, sample_indices, sample_model_input, voxel_random_indices

POSE = PlanarPose(2.0, 1.0, math.pi / 2, frame_id="world")


def test_crop_transforms_into_the_base_frame_and_keeps_the_box():
    base_points = np.array([[1.0, 0.0, 0.5],     # kept: in front of the robot
                            [2.9, -2.9, 1.9],    # kept: near a corner
                            [3.2, 0.0, 0.5],     # x beyond 3 m
                            [0.0, -3.1, 0.5],    # y beyond -3 m
                            [0.5, 0.5, 0.0],     # floor: below the z minimum
                            [0.5, 0.5, 0.01],    # floor noise
                            [0.5, 0.5, 2.1]])    # above 2 m
    world = POSE.base_to_world(base_points)
    cropped = crop_to_base(world, np.array([0, 1, 0, 0, 0, 0, 2]), POSE, "world", CropConfig())
    np.testing.assert_allclose(cropped.points, base_points[:2], atol=1e-5)
    np.testing.assert_array_equal(cropped.labels, [0, 1])
    assert cropped.n_input == 7 and cropped.points.dtype == np.float32
    # the robot faces +y in the world: a world point 1 m north of the robot is 1 m ahead
    ahead = crop_to_base(np.array([[2.0, 2.0, 1.0]]), None, POSE, "world", CropConfig())
    np.testing.assert_allclose(ahead.points, [[1.0, 0.0, 1.0]], atol=1e-6)
    assert ahead.labels.tolist() == [LABEL_SCENE]


def test_configurable_box():
    box = CropConfig(x_range=(-1, 1), y_range=(-0.5, 0.5), z_range=(-0.1, 0.4))
    world = POSE.base_to_world(np.array([[0.9, 0.4, 0.0], [1.1, 0, 0], [0, 0, 0.5]]))
    assert crop_to_base(world, None, POSE, "world", box).points.shape == (1, 3)
    with pytest.raises(ValueError, match=r"CropConfig.z_range must be finite \(min, max\) with min < max"):
        CropConfig(z_range=(2.0, 0.0))


def test_cloud_in_another_frame_is_refused_with_both_names():
    with pytest.raises(ValueError, match=r"cloud frame 'camera_link' is not the base pose's parent frame 'world'"):
        crop_to_base(np.zeros((3, 3)), None, POSE, "camera_link", CropConfig())


def test_crop_shape_errors():
    with pytest.raises(ValueError, match=r"labels must be shaped \(3,\)"):
        crop_to_base(np.zeros((3, 3)), np.zeros(2, int), POSE, "world", CropConfig())
    with pytest.raises(ValueError, match=r"points_world must be shaped \(N, 3\)"):
        crop_to_base(np.zeros((3, 2)), None, POSE, "world", CropConfig())


def _labelled_cloud(seed=0, n_scene=20000, n_object=800, n_place=600):
    rng = np.random.default_rng(seed)
    scene = rng.uniform([-3, -3, 0.02], [3, 3, 2], size=(n_scene, 3))
    obj = rng.normal([1.0, 0.2, 0.8], 0.03, size=(n_object, 3))
    place = np.column_stack([rng.uniform(0.8, 1.1, n_place), rng.uniform(-0.4, -0.1, n_place), np.full(n_place, 0.75)])
    points = np.concatenate([scene, obj, place]).astype(np.float32)
    labels = np.concatenate([np.zeros(n_scene, int), np.ones(n_object, int), np.full(n_place, 2)])
    return CroppedCloud(points, labels, len(points), CropConfig())


def _rows_in(rows, points):
    """Every row of ``rows`` is a row of ``points``."""
    known = {tuple(p) for p in points.tolist()}
    return all(tuple(r) in known for r in rows.tolist())


@pytest.mark.parametrize("segment, label", [(SEGMENT_OBJECT, LABEL_OBJECT), (SEGMENT_PLACEMENT, LABEL_PLACEMENT)])
def test_model_input_layout_and_classes(segment, label):
    cloud = _labelled_cloud()
    points, segments = sample_model_input(cloud, segment, SamplingConfig(), np.random.default_rng(0))
    assert points.shape == (4608, 3) and points.dtype == np.float32
    assert segments.dtype == np.int64
    assert (segments[:4096] == 0).all() and (segments[4096:] == segment).all()
    assert _rows_in(points[:4096], cloud.points[cloud.labels == LABEL_SCENE])
    assert _rows_in(points[4096:], cloud.points[cloud.labels == label])
    assert len({tuple(p) for p in points[:4096].tolist()}) == 4096  # enough voxels: no repeats


@pytest.mark.parametrize("method", ["voxel_random", "fps"])
def test_sampling_is_reproducible_with_a_seed(method):
    cloud, config = _labelled_cloud(), SamplingConfig(method=method)
    a = sample_model_input(cloud, SEGMENT_OBJECT, config, np.random.default_rng(7))
    b = sample_model_input(cloud, SEGMENT_OBJECT, config, np.random.default_rng(7))
    c = sample_model_input(cloud, SEGMENT_OBJECT, config, np.random.default_rng(8))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_voxel_filter_evens_out_density():
    rng = np.random.default_rng(0)
    dense = rng.normal([0, 0, 1], 0.02, size=(50000, 3))        # a blob near the sensor
    sparse = rng.uniform([-3, -3, 0], [3, 3, 2], size=(5000, 3))  # the rest of the room
    points = np.concatenate([dense, sparse]).astype(np.float32)
    index = sample_indices(points, 2048, np.random.default_rng(0), voxel_size=0.1)
    assert np.unique(index).size == 2048
    from_sparse = (index >= 50000).mean()
    assert from_sparse > 0.9, from_sparse  # plain random choice would give about 5000 / 55000 = 9 %


def test_voxel_random_picks_one_point_per_voxel_and_fallback_agrees():
    rng = np.random.default_rng(3)
    points = rng.uniform(0, 1, size=(3000, 3)).astype(np.float32)
    index = voxel_random_indices(points, 0.1, np.random.default_rng(0))
    cells = np.floor(points / 0.1).astype(int)
    assert len({tuple(c) for c in cells[index].tolist()}) == index.size == len({tuple(c) for c in cells.tolist()})
    # a huge extent at a tiny voxel overflows the packed key and takes np.unique's path
    far = np.concatenate([points, [[1e7, -1e7, 1e7]]]).astype(np.float32)
    index = voxel_random_indices(far, 1e-4, np.random.default_rng(0))
    assert index.size == np.unique(np.floor(far / 1e-4).astype(np.int64), axis=0).shape[0]


def test_fps_spreads_points_better_than_random():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    points = rng.uniform(0, 1, size=(20000, 3)).astype(np.float32)
    fps = points[sample_indices(points, 256, np.random.default_rng(0), 0.01, "fps")]
    rnd = points[rng.choice(20000, 256, replace=False)]
    gap = [cKDTree(p).query(p, k=2)[0][:, 1].min() for p in (fps, rnd)]
    assert gap[0] > 3 * gap[1]


def test_small_classes_repeat_points():
    cloud = _labelled_cloud(n_object=100)
    points, _ = sample_model_input(cloud, SEGMENT_OBJECT, SamplingConfig(), np.random.default_rng(0))
    task = points[4096:]
    assert len({tuple(p) for p in task.tolist()}) == 100  # every object point, then repeats
    assert _rows_in(task, cloud.points[cloud.labels == LABEL_OBJECT])


@pytest.mark.parametrize("segment, name", [(SEGMENT_OBJECT, "object"), (SEGMENT_PLACEMENT, "placement")])
def test_empty_task_class_names_class_and_box(segment, name):
    cloud = _labelled_cloud(n_object=0, n_place=0)
    with pytest.raises(ValueError, match=rf"no {name} points \(label {segment}\) left inside the crop box x \[-3, 3\]"):
        sample_model_input(cloud, segment, SamplingConfig(), np.random.default_rng(0))


def test_empty_scene_class_names_class_and_box():
    cloud = _labelled_cloud(n_scene=0)
    with pytest.raises(ValueError, match=r"no scene points \(label 0\) left inside the crop box .* z \[0.02, 2\] m"):
        sample_model_input(cloud, SEGMENT_OBJECT, SamplingConfig(), np.random.default_rng(0))


def test_goal_reaching_uses_caller_task_points():
    cloud = _labelled_cloud()
    with pytest.raises(ValueError, match="goal reaching needs task_points"):
        sample_model_input(cloud, SEGMENT_GOAL, SamplingConfig(), np.random.default_rng(0))
    gripper = np.random.default_rng(1).normal([0.8, 0, 1.0], 0.04, size=(700, 3)).astype(np.float32)
    points, segments = sample_model_input(cloud, SEGMENT_GOAL, SamplingConfig(), np.random.default_rng(0), gripper)
    assert (segments[4096:] == SEGMENT_GOAL).all() and _rows_in(points[4096:], gripper)
    with pytest.raises(ValueError, match=r"task_points must be shaped \(M >= 1, 3\)"):
        sample_model_input(cloud, SEGMENT_GOAL, SamplingConfig(), np.random.default_rng(0), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="task_segment must be one of"):
        sample_model_input(cloud, 0, SamplingConfig(), np.random.default_rng(0))


def test_sampling_config_validation():
    with pytest.raises(ValueError, match="method must be one of"):
        SamplingConfig(method="random")
    with pytest.raises(ValueError, match="num_task_points must be >= 1"):
        SamplingConfig(num_task_points=0)
    with pytest.raises(ValueError, match="scene_voxel_size must be > 0"):
        SamplingConfig(scene_voxel_size=0.0)
