"""Writing rosbag2 bags: any message list atomically, and a Scenario as a recorded planning session.

``write_bag`` writes into a hidden sibling directory and renames it into place only once the bag is
closed, so an interrupted or failed write never leaves a bag that looks complete. A scenario is
recorded as a robot would be: the base pose (and the arm's joint states) at ``pose_rate_hz`` over
the whole session, the labelled scan, the goal pose, and one request message per planning request
(the time the service was called). Header stamps equal the receive (log) times.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from ..robot import ARM_JOINTS
from ..scene.pointcloud import FLOAT32, encode_pointcloud2
from . import messages as m
from .scenario import Scenario
from .topics import BagTopics

STORAGES = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
COMPRESSIONS = {"none": CompressionMode.NONE, "message": CompressionMode.MESSAGE, "file": CompressionMode.FILE}
VERSIONS = (8, 9)
POSE_MSGTYPES = {"odometry": m.ODOMETRY, "pose_stamped": m.POSE_STAMPED, "transform_stamped": m.TRANSFORM_STAMPED}
BagMessage = tuple[str, str, int, Any]  # (topic, msgtype, log time ns, message)


@dataclass(frozen=True)
class BagFormat:
    """storage: sqlite3 or mcap; version: rosbag2 metadata version 8 (Humble/Iron) or 9 (Jazzy);
    compression: none, message (zstd per message) or file (zstd of the whole file)."""

    storage: str = "mcap"
    version: int = 9
    compression: str = "none"

    def __post_init__(self):
        if self.storage not in STORAGES:
            raise ValueError(f"storage must be one of {sorted(STORAGES)}, got {self.storage!r}")
        if self.version not in VERSIONS:
            raise ValueError(f"version must be one of {VERSIONS}, got {self.version!r}")
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got {self.compression!r}")


def _partial_dir(path: Path) -> Path:
    return path.parent / f".{path.name}.partial-{os.getpid()}"


def write_bag(path: str | Path, items: Iterable[BagMessage], fmt: BagFormat | None = None,
              overwrite: bool = False) -> Path:
    """Write (topic, msgtype, log_ns, message) items (any order) as a bag directory at ``path``;
    a message may be given as its serialised CDR bytes.

    Atomic: nothing appears at ``path`` unless the whole bag was written. Raises FileExistsError
    if ``path`` exists and ``overwrite`` is False.
    """
    fmt = fmt or BagFormat()
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; choose another output or pass overwrite")
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = _partial_dir(path)
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    tmp = staging / path.name  # the storage file is named after the bag directory
    try:
        writer = Writer(tmp, version=fmt.version, storage_plugin=STORAGES[fmt.storage])
        writer.set_compression(COMPRESSIONS[fmt.compression], CompressionFormat.ZSTD)
        with writer:
            connections: dict[str, Any] = {}
            for topic, msgtype, log_ns, msg in items:
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=m.typestore())
                elif connections[topic].msgtype != msgtype:
                    raise ValueError(f"topic {topic} carries {connections[topic].msgtype}, cannot also write {msgtype}")
                data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else m.serialize(msg)
                writer.write(connections[topic], int(log_ns), data)
        if path.exists():
            shutil.rmtree(path)
        tmp.rename(path)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return path


@dataclass(frozen=True)
class SessionTiming:
    """When things happen in a recorded session (s after ``start_ns``)."""

    start_ns: int = 1_700_000_000_000_000_000
    duration_s: float = 1.5
    pose_rate_hz: float = 20.0
    scan_times_s: tuple[float, ...] = (0.1,)
    goal_time_s: float = 0.2
    request_times_s: tuple[float, ...] = (0.5,)

    def __post_init__(self):
        times = (*self.scan_times_s, self.goal_time_s, *self.request_times_s)
        if not self.pose_rate_hz > 0 or not self.duration_s > 0:
            raise ValueError(f"pose_rate_hz and duration_s must be > 0, got {self.pose_rate_hz}, {self.duration_s}")
        if not self.scan_times_s or not self.request_times_s:
            raise ValueError("a session needs at least one scan and one request")
        if min(times) < 0 or max(times) > self.duration_s:
            raise ValueError(f"scan, goal and request times must be within [0, duration_s = {self.duration_s}], got {times}")
        if min(self.request_times_s) <= min(self.scan_times_s):
            raise ValueError("the first request must come after the first scan")

    def ns(self, seconds: float) -> int:
        return self.start_ns + int(round(seconds * 1e9))


def scenario_messages(scenario: Scenario, timing: SessionTiming | None = None, topics: BagTopics | None = None,
                      pose_type: str = "odometry", xyz_datatype: int = FLOAT32) -> list[BagMessage]:
    """The messages of one recorded session of ``scenario`` (sorted by log time)."""
    timing, topics = timing or SessionTiming(), topics or BagTopics()
    if pose_type not in POSE_MSGTYPES:
        raise ValueError(f"pose_type must be one of {sorted(POSE_MSGTYPES)}, got {pose_type!r}")
    out: list[BagMessage] = [(topics.scenario, m.STRING, timing.start_ns, m.string_message(scenario.metadata_json()))]
    x, y, yaw = scenario.start
    n_poses = int(np.floor(timing.duration_s * timing.pose_rate_hz)) + 1
    for i in range(n_poses):
        t = timing.ns(i / timing.pose_rate_hz)
        out.append((topics.pose, POSE_MSGTYPES[pose_type], t,
                    m.pose_message(POSE_MSGTYPES[pose_type], x, y, yaw, t, scenario.frame_id)))
        out.append((topics.joint_states, m.JOINT_STATE, t, m.joint_state_message(ARM_JOINTS, scenario.arm, t)))
    for s in timing.scan_times_s:
        t = timing.ns(s)
        data = encode_pointcloud2(scenario.points, scenario.labels, scenario.frame_id, t, xyz_datatype=xyz_datatype)
        out.append((topics.scan, m.CLOUD, t, m.cloud_message(data)))
    if scenario.goal_world is not None:
        t = timing.ns(timing.goal_time_s)
        out.append((topics.goal, m.POSE_STAMPED, t, m.goal_message(scenario.goal_world, t, scenario.frame_id)))
    for s in timing.request_times_s:
        out.append((topics.request, m.STRING, timing.ns(s), m.string_message(scenario.kind)))
    out.sort(key=lambda item: item[2])
    return out


def record_scenario(path: str | Path, scenario: Scenario, fmt: BagFormat | None = None,
                    timing: SessionTiming | None = None, topics: BagTopics | None = None, pose_type: str = "odometry",
                    overwrite: bool = False) -> Path:
    """Write ``scenario`` as a bag at ``path`` (see scenario_messages); returns the bag directory."""
    return write_bag(path, scenario_messages(scenario, timing, topics, pose_type), fmt, overwrite)
