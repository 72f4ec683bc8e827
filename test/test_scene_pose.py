"""Planar base pose from Odometry / PoseStamped / TransformStamped (rclpy and rosbags messages)."""

import math

import numpy as np
import pytest

from m2diffuser_ros.scene.pose import PlanarPose, planar_pose_from_message


def _quaternion(roll, pitch, yaw):
    """(w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def _set_orientation(q, wxyz):
    q.w, q.x, q.y, q.z = wxyz


def _odometry(x, y, z, wxyz):
    from nav_msgs.msg import Odometry

    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    p = msg.pose.pose.position
    p.x, p.y, p.z = x, y, z
    _set_orientation(msg.pose.pose.orientation, wxyz)
    return msg


def _pose_stamped(x, y, z, wxyz):
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    _set_orientation(msg.pose.orientation, wxyz)
    return msg


def _transform_stamped(x, y, z, wxyz):
    from geometry_msgs.msg import TransformStamped

    msg = TransformStamped()
    msg.header.frame_id, msg.child_frame_id = "world", "mocap_base"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    t = msg.transform.translation
    t.x, t.y, t.z = x, y, z
    _set_orientation(msg.transform.rotation, wxyz)
    return msg


MESSAGES = {"odometry": (_odometry, "base_link"), "pose_stamped": (_pose_stamped, "base_link"),
            "transform_stamped": (_transform_stamped, "mocap_base")}


@pytest.mark.parametrize("kind", sorted(MESSAGES))
def test_planar_pose_from_each_message_shape(kind):
    build, child = MESSAGES[kind]
    msg = build(1.25, -0.5, 0.03, _quaternion(math.radians(1.5), math.radians(-2.0), 2.6))
    pose = planar_pose_from_message(msg)
    assert pose.x == pytest.approx(1.25) and pose.y == pytest.approx(-0.5)
    assert pose.yaw == pytest.approx(2.6, abs=1e-3)  # small tilt barely moves the heading
    assert (pose.frame_id, pose.child_frame_id, pose.stamp_ns) == ("world", child, 12_000_000_345)


@pytest.mark.parametrize("kind", sorted(MESSAGES))
def test_tilt_beyond_tolerance_is_an_error(kind):
    build, _ = MESSAGES[kind]
    msg = build(0.0, 0.0, 0.0, _quaternion(math.radians(6.0), 0.0, 0.4))
    with pytest.raises(ValueError, match=r"tilt 6\.00 deg \(roll 6\.00, pitch 0\.00\) exceeds max_tilt_deg 5\.0"):
        planar_pose_from_message(msg)
    assert planar_pose_from_message(msg, max_tilt_deg=7.0).yaw == pytest.approx(0.4, abs=1e-3)
    upside_down = build(0.0, 0.0, 0.0, _quaternion(math.pi, 0.0, 0.0))
    with pytest.raises(ValueError, match="tilt 180.00 deg"):
        planar_pose_from_message(upside_down, max_tilt_deg=90.0)


def test_quaternion_is_normalised_and_a_zero_quaternion_refused():
    w, x, y, z = _quaternion(0.0, 0.0, -1.1)
    assert planar_pose_from_message(_odometry(0, 0, 0, (3 * w, 3 * x, 3 * y, 3 * z))).yaw == pytest.approx(-1.1)
    with pytest.raises(ValueError, match="not a valid quaternion"):
        planar_pose_from_message(_odometry(0, 0, 0, (0.0, 0.0, 0.0, 0.0)))


def test_pose_stamped_and_empty_child_frame_use_the_default_base_name():
    assert planar_pose_from_message(_pose_stamped(0, 0, 0, (1, 0, 0, 0)), child_frame_id="base").child_frame_id == "base"
    msg = _odometry(0, 0, 0, (1, 0, 0, 0))
    msg.child_frame_id = ""
    assert planar_pose_from_message(msg).child_frame_id == "base_link"


def test_unknown_message_is_refused():
    from std_msgs.msg import Header

    with pytest.raises(ValueError, match="cannot read a pose from Header"):
        planar_pose_from_message(Header())


def test_rosbags_odometry():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    w, x, y, z = _quaternion(0.0, 0.0, 0.9)
    msg = T["nav_msgs/msg/Odometry"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=3, nanosec=4), frame_id="odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=2.0, y=3.0, z=0.0),
                                             orientation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)),
            covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                               angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36)))
    pose = planar_pose_from_message(msg)
    assert (pose.x, pose.y, pose.frame_id, pose.stamp_ns) == (2.0, 3.0, "odom", 3_000_000_004)
    assert pose.yaw == pytest.approx(0.9)


def test_matrix_and_point_transforms_agree():
    pose = PlanarPose(1.0, -2.0, 0.7)
    T = pose.to_matrix()
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    base = np.random.default_rng(0).normal(size=(10, 3))
    world = base @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(pose.base_to_world(base), world, atol=1e-12)
    np.testing.assert_allclose(pose.world_to_base(world), base, atol=1e-5)
    # the base x axis points along yaw in the world
    np.testing.assert_allclose(pose.base_to_world(np.array([[1.0, 0, 0]]))[0], [1 + math.cos(0.7), -2 + math.sin(0.7), 0])


def test_non_finite_pose_is_refused():
    with pytest.raises(ValueError, match="PlanarPose.yaw must be finite"):
        PlanarPose(0.0, 0.0, float("nan"))
