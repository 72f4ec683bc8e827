"""SceneObservation end to end: demo scan -> crop -> model input + SDF; config, features, asset, demo, bench."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from m2diffuser_ros.config import load_config
from m2diffuser_ros.resources import config_dir, package_file
from m2diffuser_ros.scene import (
    NUM_SEGMENTS,
    SEGMENT_GOAL,
    SEGMENT_OBJECT,
    SEGMENT_PLACEMENT,
    CropConfig,
    PlanarPose,
    SceneConfig,
    SDFConfig,
    build_observation,
    build_observation_from_cloud,
    decode_pointcloud2,
    encode_pointcloud2,
    fill_message,
    load_scene_config,
    model_input_features,
    observation_from_messages,
)
from m2diffuser_ros.scene.cloud_file import load_pointcloud2, save_pointcloud2
from m2diffuser_ros.scene.labels import SEGMENT_FOR_TASK_TYPE
from m2diffuser_ros.scene.synthetic import DEMO_POSE, make_demo_scene
from m2diffuser_ros.tasks import TaskType

CABINET_WORLD = np.array([[0.2, 2.2, 0.45]])


@pytest.fixture(scope="module")
def scan():
    return make_demo_scene(seed=0)


@pytest.fixture(scope="module")
def grasp(scan):
    points, labels = scan
    return build_observation(points, labels, DEMO_POSE, SEGMENT_OBJECT, SceneConfig(), seed=3, cloud_frame_id="world")


def test_observation_contents(grasp):
    obs = grasp
    assert obs.model_points.shape == (4608, 3) and obs.model_points.dtype == np.float32
    assert obs.model_segments.shape == (4608,) and obs.model_segments.dtype == np.int64
    assert (obs.model_segments[:4096] == 0).all() and (obs.model_segments[4096:] == SEGMENT_OBJECT).all()
    assert obs.points.dtype == np.float32 and obs.labels.dtype == np.int64 and len(obs.points) == len(obs.labels)
    assert (obs.world_frame_id, obs.base_frame_id, obs.stamp_ns) == ("world", "base_link", DEMO_POSE.stamp_ns)
    assert obs.base_pose == DEMO_POSE and obs.obstacle_labels == (0, 1)
    assert set(obs.class_counts()) == {"scene", "object", "placement"} and min(obs.class_counts().values()) > 400
    lo, hi = obs.crop_box.lower, obs.crop_box.upper
    assert ((obs.points >= lo) & (obs.points <= hi)).all()
    # the task points are the object: about 10 cm around its base-frame centre
    object_base = DEMO_POSE.world_to_base(np.array([[2.25, 1.05, 0.85]]))[0]
    assert np.abs(obs.model_points[4096:] - object_base).max() < 0.11
    assert set(obs.timings_ms) == {"crop_ms", "sample_ms", "sdf_ms", "floor_ms", "contact_sdf_ms"}
    assert "task segment 1 (object)" in obs.summary()


def test_grasping_contact_field_keeps_the_support_and_drops_the_target(grasp, scan):
    centre = torch.from_numpy(DEMO_POSE.world_to_base(np.array([[2.25, 1.05, 0.85]])))  # inside the object
    table = torch.from_numpy(DEMO_POSE.world_to_base(np.array([[2.25, 1.05, 0.745]])))  # the table top below it
    contact, field = grasp.contact_sdf, grasp.contact_field()
    assert grasp.sdf.query(centre).item() < 0.03 and contact.query(centre).item() > 0.06
    assert abs(contact.query(table).item()) < 0.03 and field.query(table).item() == contact.query(table).item()
    far = torch.tensor([[0.0, 0.0, 0.5]], dtype=torch.float64)  # outside the contact box: the scene SDF
    assert field.query(far).item() == grasp.sdf.query(far).item()
    assert (contact.upper - contact.lower).max().item() < 1.3 and contact.lower[2].item() < 0.05
    points, labels = scan
    placement = build_observation(points, labels, DEMO_POSE, SEGMENT_PLACEMENT, cloud_frame_id="world")
    assert placement.contact_sdf is None and placement.contact_field() is None


def test_sdf_is_in_the_base_frame(grasp):
    cabinet = torch.from_numpy(DEMO_POSE.world_to_base(CABINET_WORLD))
    assert grasp.sdf.query(cabinet).item() < -0.1  # closed on the cropped floor
    robot = torch.tensor([[0.0, 0.0, 0.5]])
    assert grasp.sdf.query(robot).item() > 0.5
    obj = torch.from_numpy(DEMO_POSE.world_to_base(np.array([[2.25, 1.05, 0.99]])))  # 1 cm above the object's top
    assert abs(grasp.sdf.query(obj).item()) < 0.04


def test_placement_excludes_the_held_object_from_obstacles(scan):
    points, labels = scan
    obs = build_observation(points, labels, DEMO_POSE, SEGMENT_PLACEMENT, SceneConfig(), 0, cloud_frame_id="world")
    assert obs.obstacle_labels == (0, 2) and (obs.model_segments[4096:] == SEGMENT_PLACEMENT).all()
    obj = torch.from_numpy(DEMO_POSE.world_to_base(np.array([[2.25, 1.05, 0.99]])))
    assert obs.sdf.query(obj).item() > 0.15  # the object is not an obstacle; the table top 24 cm below is
    placement = obs.points[obs.labels == 2]
    assert np.abs(placement[:, 2] - 0.75).max() < 0.01
    assert np.isin(obs.model_points[4096:], placement).all()


def test_goal_reaching_needs_caller_points(scan):
    points, labels = scan
    with pytest.raises(ValueError, match="goal reaching needs task_points"):
        build_observation(points, labels, DEMO_POSE, SEGMENT_GOAL, cloud_frame_id="world")
    gripper = np.random.default_rng(0).normal([0.9, 0.1, 1.0], 0.03, size=(300, 3))
    obs = build_observation(points, labels, DEMO_POSE, SEGMENT_GOAL, task_points=gripper, cloud_frame_id="world")
    assert (obs.model_segments[4096:] == SEGMENT_GOAL).all() and obs.obstacle_labels == (0, 1, 2)


def test_reproducible_with_a_seed(scan):
    points, labels = scan
    a, b, c = (build_observation(points, labels, DEMO_POSE, SEGMENT_OBJECT, seed=s, cloud_frame_id="world")
               for s in (11, 11, 12))
    np.testing.assert_array_equal(a.model_points, b.model_points)
    torch.testing.assert_close(a.sdf.values, b.sdf.values)
    assert not np.array_equal(a.model_points, c.model_points)


def test_frame_and_label_checks(scan):
    points, labels = scan
    with pytest.raises(ValueError, match="cloud frame 'map' is not the base pose's parent frame 'world'"):
        build_observation(points, labels, DEMO_POSE, SEGMENT_OBJECT, cloud_frame_id="map")
    bad = labels.astype(np.int64).copy()
    bad[:3] = 9
    with pytest.raises(ValueError, match=r"known classes \[0, 1, 2\]: 9 \(3 points\)"):
        build_observation(points, bad, DEMO_POSE, SEGMENT_OBJECT, cloud_frame_id="world")
    with pytest.raises(ValueError, match="labels must be integers"):
        build_observation(points, labels.astype(float), DEMO_POSE, SEGMENT_OBJECT, cloud_frame_id="world")
    far = PlanarPose(40.0, 40.0, 0.0, frame_id="world")
    with pytest.raises(ValueError, match=r"no scene points \(label 0\) left inside the crop box"):
        build_observation(points, labels, far, SEGMENT_OBJECT, cloud_frame_id="world")
    assert SEGMENT_FOR_TASK_TYPE[TaskType.PLACE] == SEGMENT_PLACEMENT


def test_model_input_features_torch_and_numpy(grasp):
    features = grasp.model_features()
    assert features.shape == (4608, 3 + NUM_SEGMENTS) and features.dtype == torch.float32
    torch.testing.assert_close(features[:, :3], torch.from_numpy(grasp.model_points))
    assert (features[:4096, 3] == 1).all() and (features[4096:, 3 + SEGMENT_OBJECT] == 1).all()
    assert (features[:, 3:].sum(-1) == 1).all()
    batch = torch.randn(2, 5, 4608, 3, dtype=torch.float64)
    segments = torch.from_numpy(grasp.model_segments).expand(2, 5, -1)
    out = model_input_features(batch, segments)
    assert out.shape == (2, 5, 4608, 7) and out.dtype == torch.float64
    np.testing.assert_array_equal(model_input_features(grasp.model_points, grasp.model_segments), features.numpy())
    with pytest.raises(ValueError, match=r"segments must be in \[0, 4\)"):
        model_input_features(torch.zeros(3, 3), torch.tensor([0, 1, 4]))
    with pytest.raises(ValueError, match="disagree"):
        model_input_features(np.zeros((3, 3)), np.zeros(4, int))


def test_from_rclpy_messages_in_one_call(scan):
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2, PointField

    points, labels = scan
    cloud = fill_message(encode_pointcloud2(points, labels, "world", 42), PointCloud2(), PointField)
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = "world", "base_link"
    odom.pose.pose.position.x, odom.pose.pose.position.y = DEMO_POSE.x, DEMO_POSE.y
    odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(DEMO_POSE.yaw / 2), math.cos(DEMO_POSE.yaw / 2)
    obs = observation_from_messages(cloud, odom, SEGMENT_OBJECT, seed=3)
    assert obs.stamp_ns == 42 and "decode_ms" in obs.timings_ms
    direct = build_observation(points, labels, DEMO_POSE, SEGMENT_OBJECT, seed=3, cloud_frame_id="world")
    np.testing.assert_allclose(obs.model_points, direct.model_points, atol=1e-5)


def test_config_file_matches_the_dataclass_defaults():
    assert load_scene_config() == SceneConfig()
    assert load_config(SceneConfig, config_dir() / "scene.yaml", "scene").sdf.obstacle_labels(SEGMENT_GOAL) == (0, 1, 2)


def test_config_validation(tmp_path):
    path = tmp_path / "scene.yaml"
    path.write_text("scene:\n  crop:\n    x_range: [-1, 1]\n  sdf:\n    voxel_size: 0.02\n")
    config = load_scene_config(path)
    assert config.crop.x_range == (-1.0, 1.0) and config.sdf.voxel_size == 0.02
    path.write_text("scene:\n  sdf:\n    voxel: 0.02\n")
    with pytest.raises(ValueError, match=r"SDFConfig: unknown keys \['voxel'\]"):
        load_scene_config(path)
    with pytest.raises(ValueError, match="max_tilt_deg must be in"):
        SceneConfig(max_tilt_deg=-1)
    with pytest.raises(ValueError, match="SceneConfig.sdf must be a SDFConfig"):
        SceneConfig(sdf={"voxel_size": 0.02})
    assert SceneConfig(crop=CropConfig(), sdf=SDFConfig(voxel_size=0.05)).sdf.voxel_size == 0.05


def test_bundled_scan_asset():
    path = package_file("assets", "demo_scan.npz")
    assert path.stat().st_size < 2_000_000
    message = load_pointcloud2(path)
    assert message.is_dense is False and message.frame_id == "world"
    cloud = decode_pointcloud2(message)
    assert cloud.n_dropped_nonfinite == 150 and len(cloud) > 40000
    assert set(np.unique(cloud.labels).tolist()) == {0, 1, 2}
    obs = build_observation_from_cloud(cloud, DEMO_POSE, SEGMENT_OBJECT)
    assert obs.stamp_ns == message.stamp_ns and obs.model_points.shape == (4608, 3)


def test_cloud_file_round_trip(tmp_path):
    points, labels = make_demo_scene(n_points=2000, seed=1, n_nonfinite=5)
    data = encode_pointcloud2(points, labels, "odom", 7, height=1, big_endian=True, row_padding=3)
    save_pointcloud2(tmp_path / "c.npz", data)
    assert load_pointcloud2(tmp_path / "c.npz") == data
    np.save(tmp_path / "other.npy", np.zeros(3))
    np.savez(tmp_path / "other.npz", meta=np.array('{"format": "x"}'), data=np.zeros(1, np.uint8))
    with pytest.raises(ValueError, match="not a m2diffuser_ros/PointCloud2/1 file"):
        load_pointcloud2(tmp_path / "other.npz")


def test_demo_step_prints_what_the_planner_sees(capsys):
    from m2diffuser_ros.tools.demo.scene import demo_step

    ctx = {"seed": 0}
    demo_step(ctx)
    out = capsys.readouterr().out
    assert "150 NaN/Inf dropped" in out and "model input: scene 4096, object 512" in out
    assert "sdf: (150, 150, 50) voxels of 4 cm" in out and "cabinet centre -" in out
    assert ctx["scene_observation"].model_points.shape == (4608, 3)


@pytest.mark.slow
def test_bench_reports_every_figure():
    from m2diffuser_ros.tools.bench.scene import run

    result = run(SimpleNamespace(device="cpu", repeats=1))
    for key in ("median_decode_ms", "median_crop_plus_sample_ms", "median_sdf_build_4cm_ms", "median_sdf_build_2cm_ms",
                "median_query_grad_float32_ms", "median_query_grad_float64_ms"):
        assert result[key] > 0
    assert abs(result["decode_points"] - 300_000) < 1000 and result["sdf_shape_4cm"] == [150, 150, 50]
