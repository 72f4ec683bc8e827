"""PointCloud2 codec: every layout round-trips, bytes match an independent struct packing, bad input is refused."""

import struct

import numpy as np
import pytest

from m2diffuser_ros.scene.pointcloud import (
    FLOAT32,
    FLOAT64,
    INT8,
    INT16,
    INT32,
    UINT8,
    UINT16,
    UINT32,
    PointCloud2Data,
    PointFieldData,
    decode_pointcloud2,
    encode_pointcloud2,
    fill_message,
    to_pointcloud2_data,
)

STAMP_NS = 1_700_000_123_456_789_012


def _cloud(n=24, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)).astype(np.float32) * 3, rng.integers(0, 3, n).astype(np.uint32)


def _scribble_padding(data: PointCloud2Data, seed=1) -> PointCloud2Data:
    """Fill every byte no field covers (point padding, row padding) with noise the decoder must ignore."""
    covered = np.zeros(data.row_step * data.height, dtype=bool)
    sizes = {INT8: 1, UINT8: 1, INT16: 2, UINT16: 2, INT32: 4, UINT32: 4, FLOAT32: 4, FLOAT64: 8}
    for r in range(data.height):
        for c in range(data.width):
            base = r * data.row_step + c * data.point_step
            for f in data.fields:
                covered[base + f.offset: base + f.offset + sizes[f.datatype]] = True
    buf = np.frombuffer(data.data, np.uint8).copy()
    buf[~covered] = np.random.default_rng(seed).integers(0, 256, int((~covered).sum()))
    data.data = buf.tobytes()
    return data


def _struct_point(data: PointCloud2Data, row: int, col: int) -> dict:
    """Decode one point with the struct module, independently of numpy structured dtypes."""
    codes = {INT8: "b", UINT8: "B", INT16: "h", UINT16: "H", INT32: "i", UINT32: "I", FLOAT32: "f", FLOAT64: "d"}
    order = ">" if data.is_bigendian else "<"
    base = row * data.row_step + col * data.point_step
    return {f.name: struct.unpack_from(order + codes[f.datatype], data.data, base + f.offset)[0] for f in data.fields}


def test_default_layout_is_pcl_point_xyzl_compatible_and_round_trips():
    points, labels = _cloud()
    data = encode_pointcloud2(points, labels, frame_id="world", stamp_ns=STAMP_NS)
    assert [tuple(f) for f in data.fields] == [("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1), ("z", 8, FLOAT32, 1),
                                               ("label", 12, UINT32, 1)]
    assert (data.height, data.width, data.point_step, data.row_step, data.is_dense) == (1, 24, 16, 384, True)
    assert len(data.data) == 384
    cloud = decode_pointcloud2(data)
    np.testing.assert_array_equal(cloud.points, points)
    np.testing.assert_array_equal(cloud.labels, labels)
    assert cloud.labels.dtype == np.int64 and cloud.points.dtype == np.float32
    assert (cloud.frame_id, cloud.stamp_ns, cloud.n_dropped_nonfinite) == ("world", STAMP_NS, 0)
    assert (data.header.stamp.sec, data.header.stamp.nanosec) == (1_700_000_123, 456_789_012)


LAYOUTS = {
    "reordered_with_point_padding": dict(offsets={"label": 0, "z": 4, "x": 12, "y": 20}, point_step=32),
    "pcl_xyzl_32_bytes": dict(offsets={"x": 0, "y": 4, "z": 8, "label": 16}, point_step=32),
    "row_padding": dict(row_padding=13),
    "organised_4_rows": dict(height=4, row_padding=6),
    "big_endian": dict(big_endian=True),
    "big_endian_float64_organised": dict(big_endian=True, xyz_datatype=FLOAT64, height=3, row_padding=5,
                                         offsets={"y": 0, "label": 8, "x": 12, "z": 20}, point_step=36),
    "float64_xyz": dict(xyz_datatype=FLOAT64),
    "int16_label_odd_offsets": dict(label_datatype=INT16, offsets={"x": 3, "y": 7, "z": 11, "label": 1}, point_step=17),
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_every_layout_round_trips_and_matches_struct_packing(layout):
    points, labels = _cloud(24, seed=hash(layout) % 1000)
    data = _scribble_padding(encode_pointcloud2(points, labels, "world", STAMP_NS, **LAYOUTS[layout]))
    assert len(data.data) == data.row_step * data.height
    data.fields = data.fields[::-1]  # the decoder must not rely on the order of fields
    cloud = decode_pointcloud2(data)
    np.testing.assert_array_equal(cloud.points, points)
    np.testing.assert_array_equal(cloud.labels, labels)
    # independent check of the byte layout: organised clouds are row-major
    for index in (0, 7, 23):
        row, col = divmod(index, data.width)
        packed = _struct_point(data, row, col)
        assert [np.float32(packed[a]) for a in "xyz"] == list(points[index])
        assert packed["label"] == labels[index]


def test_big_endian_bytes_are_really_big_endian():
    data = encode_pointcloud2(np.array([[1.0, -2.0, 0.5]], np.float32), np.array([2]), big_endian=True)
    assert data.data == struct.pack(">fffI", 1.0, -2.0, 0.5, 2)
    little = encode_pointcloud2(np.array([[1.0, -2.0, 0.5]], np.float32), np.array([2]))
    assert little.data == struct.pack("<fffI", 1.0, -2.0, 0.5, 2)


def test_hand_packed_big_endian_float64_cloud_decodes():
    # x/y/z float64 + rgb float32 + label uint32 as a driver might publish it, packed by struct
    rows = [struct.pack(">dddfI4x", i * 1.5, -i, i / 4, 0.3, i % 3) for i in range(6)]
    fields = [PointFieldData("x", 0, FLOAT64), PointFieldData("y", 8, FLOAT64), PointFieldData("z", 16, FLOAT64),
              PointFieldData("rgb", 24, FLOAT32), PointFieldData("label", 28, UINT32)]
    from m2diffuser_ros.scene.pointcloud import HeaderData

    data = PointCloud2Data(HeaderData("map"), 2, 3, fields, True, 36, 3 * 36, b"".join(rows), True)
    cloud = decode_pointcloud2(data)
    np.testing.assert_allclose(cloud.points, [[i * 1.5, -i, i / 4] for i in range(6)])
    np.testing.assert_array_equal(cloud.labels, [i % 3 for i in range(6)])


def test_nonfinite_points_are_dropped_and_counted_in_an_organised_cloud():
    points, labels = _cloud(30)
    points[[2, 11, 29], [0, 1, 2]] = [np.nan, np.inf, -np.inf]
    points[17] = np.nan
    data = encode_pointcloud2(points, labels, height=5, big_endian=True, row_padding=3)
    assert data.is_dense is False
    cloud = decode_pointcloud2(data)
    keep = np.setdiff1d(np.arange(30), [2, 11, 17, 29])
    assert cloud.n_dropped_nonfinite == 4 and len(cloud) == 26
    np.testing.assert_array_equal(cloud.points, points[keep])
    np.testing.assert_array_equal(cloud.labels, labels[keep])


@pytest.mark.parametrize("datatype", [UINT32, INT32, UINT8, INT8, UINT16, INT16, FLOAT32, FLOAT64])
def test_label_datatypes(datatype):
    points, labels = _cloud()
    cloud = decode_pointcloud2(encode_pointcloud2(points, labels.astype(np.float64), label_datatype=datatype))
    np.testing.assert_array_equal(cloud.labels, labels)


def test_label_field_name_is_configurable_and_optional():
    points, labels = _cloud()
    data = encode_pointcloud2(points, labels, label_field="semantic")
    assert decode_pointcloud2(data).labels is None
    np.testing.assert_array_equal(decode_pointcloud2(data, label_field="semantic").labels, labels)
    assert decode_pointcloud2(encode_pointcloud2(points)).labels is None
    assert decode_pointcloud2(data, label_field=None).labels is None


def test_labels_outside_the_known_classes_are_refused_unless_allowed():
    points, labels = _cloud()
    labels[5] = 7
    data = encode_pointcloud2(points, labels)
    with pytest.raises(ValueError, match=r"'label'.*known classes \[0, 1, 2\]: 7 \(1 points\)"):
        decode_pointcloud2(data)
    assert decode_pointcloud2(data, known_labels=None).labels[5] == 7
    with pytest.raises(ValueError, match="non-integer"):
        decode_pointcloud2(encode_pointcloud2(points, labels * 0.5, label_datatype=FLOAT32), known_labels=None)


def test_empty_cloud():
    cloud = decode_pointcloud2(encode_pointcloud2(np.empty((0, 3), np.float32), np.empty(0, np.uint32)))
    assert cloud.points.shape == (0, 3) and cloud.labels.shape == (0,)


def _good():
    points, labels = _cloud(8)
    return encode_pointcloud2(points, labels, row_padding=4)


MALFORMED = {
    "short_data": (lambda d: setattr(d, "data", d.data[:-1]), r"data length 131 != row_step 132 x height 1 = 132"),
    "long_data": (lambda d: setattr(d, "data", d.data + b"\0"), r"data length 133 != row_step 132"),
    "height_mismatch": (lambda d: setattr(d, "height", 2), r"data length 132 != row_step 132 x height 2 = 264"),
    "row_step_too_small": (lambda d: setattr(d, "row_step", 100), r"row_step 100 < width 8 x point_step 16 = 128"),
    "no_z": (lambda d: setattr(d, "fields", [f for f in d.fields if f.name != "z"]), r"no field 'z'"),
    "unknown_datatype": (lambda d: setattr(d, "fields", [f._replace(datatype=9) if f.name == "y" else f for f in d.fields]),
                         r"field 'y' has unknown datatype 9"),
    "field_beyond_point_step": (lambda d: setattr(d, "fields", [f._replace(offset=14) if f.name == "label" else f
                                                                for f in d.fields]),
                                r"field 'label' \(UINT32 x 1 at offset 14\) ends at byte 18, beyond point_step 16"),
    "integer_xyz": (lambda d: setattr(d, "fields", [f._replace(datatype=INT32) if f.name == "x" else f for f in d.fields]),
                    r"field 'x' must be one FLOAT32 \(7\) or FLOAT64 \(8\), got INT32 \(5\)"),
    "overlap": (lambda d: setattr(d, "fields", [f._replace(offset=2) if f.name == "y" else f for f in d.fields]),
                r"fields 'x' and 'y' overlap"),
    "duplicate": (lambda d: setattr(d, "fields", d.fields + [d.fields[0]]), r"field 'x' appears twice"),
    "xyz_count": (lambda d: setattr(d, "fields", [f._replace(count=3) if f.name == "x" else f for f in d.fields]),
                  r"ends at byte 12, beyond|must be one FLOAT32"),
    "bad_nanosec": (lambda d: setattr(d.header.stamp, "nanosec", 2_000_000_000), r"nanosec must be in \[0, 1000000000\)"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_input_raises_a_value_error_naming_field_and_numbers(case):
    data = _good()
    decode_pointcloud2(data)  # the unmodified message is fine
    mutate, message = MALFORMED[case]
    mutate(data)
    with pytest.raises(ValueError, match=message):
        decode_pointcloud2(data)


def test_encoder_refuses_bad_arrays():
    points, labels = _cloud(6)
    with pytest.raises(ValueError, match=r"points must be shaped \(N, 3\)"):
        encode_pointcloud2(points[:, :2])
    with pytest.raises(ValueError, match=r"labels must be shaped \(6,\)"):
        encode_pointcloud2(points, labels[:5])
    with pytest.raises(ValueError, match="height 4"):
        encode_pointcloud2(points, height=4)
    with pytest.raises(ValueError, match="do not fit UINT8"):
        encode_pointcloud2(points, np.full(6, 300), label_datatype=UINT8)
    with pytest.raises(ValueError, match="ends at byte 16, beyond point_step 12"):
        encode_pointcloud2(points, labels, point_step=12)


# --- real message classes ---------------------------------------------------------------------

def test_rclpy_message_round_trip():
    from sensor_msgs.msg import PointCloud2, PointField

    points, labels = _cloud(50)
    points[3] = np.nan
    data = encode_pointcloud2(points, labels, "world", STAMP_NS, height=5, big_endian=True, row_padding=2)
    msg = fill_message(data, PointCloud2(), PointField)
    assert isinstance(msg.fields[0], PointField) and msg.header.stamp.nanosec == 456_789_012
    cloud = decode_pointcloud2(msg)
    np.testing.assert_array_equal(cloud.points, np.delete(points, 3, axis=0))
    np.testing.assert_array_equal(cloud.labels, np.delete(labels, 3))
    assert (cloud.frame_id, cloud.stamp_ns, cloud.n_dropped_nonfinite) == ("world", STAMP_NS, 1)
    assert to_pointcloud2_data(msg).data == data.data


def test_rclpy_message_built_by_a_driver_decodes():
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header

    raw = b"".join(struct.pack("<I4xfff", i % 3, i, 2 * i, 3 * i) for i in range(4))  # label first, then padding
    msg = PointCloud2(header=Header(frame_id="odom", stamp=Time(sec=5, nanosec=7)), height=1, width=4,
                      fields=[PointField(name="label", offset=0, datatype=PointField.UINT32, count=1),
                              PointField(name="x", offset=8, datatype=PointField.FLOAT32, count=1),
                              PointField(name="y", offset=12, datatype=PointField.FLOAT32, count=1),
                              PointField(name="z", offset=16, datatype=PointField.FLOAT32, count=1)],
                      is_bigendian=False, point_step=20, row_step=80, data=raw, is_dense=True)
    cloud = decode_pointcloud2(msg)
    np.testing.assert_array_equal(cloud.points, [[i, 2 * i, 3 * i] for i in range(4)])
    np.testing.assert_array_equal(cloud.labels, [0, 1, 2, 0])
    assert cloud.stamp_ns == 5_000_000_007 and cloud.frame_id == "odom"


def test_rosbags_message_round_trip_through_cdr():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    PointCloud2 = store.types["sensor_msgs/msg/PointCloud2"]
    PointField = store.types["sensor_msgs/msg/PointField"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]

    points, labels = _cloud(40)
    points[0, 2] = np.inf
    data = encode_pointcloud2(points, labels, "world", STAMP_NS, xyz_datatype=FLOAT64, height=4, row_padding=8)
    empty = PointCloud2(header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""), height=0, width=0, fields=[],
                        is_bigendian=False, point_step=0, row_step=0, data=np.empty(0, np.uint8), is_dense=True)
    msg = fill_message(data, empty, PointField)
    assert isinstance(msg.data, np.ndarray)
    raw = store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2")
    back = store.deserialize_cdr(raw, "sensor_msgs/msg/PointCloud2")
    cloud = decode_pointcloud2(back)
    np.testing.assert_array_equal(cloud.points, points[1:])
    np.testing.assert_array_equal(cloud.labels, labels[1:])
    assert (cloud.frame_id, cloud.stamp_ns, cloud.n_dropped_nonfinite) == ("world", STAMP_NS, 1)
