"""Robot-centric scene observation: PointCloud2 codec, base pose, crop, sampling, scene SDF.

Pure Python (numpy / scipy / open3d / torch); the ROS adapter in ``m2diffuser_ros.ros`` feeds it
messages, and every function here also takes rosbags messages or plain arrays.
"""

from .crop import CropConfig, CroppedCloud, check_cloud_frame, crop_to_base
from .labels import (
    LABEL_OBJECT,
    LABEL_PLACEMENT,
    LABEL_SCENE,
    NUM_SEGMENTS,
    SEGMENT_GOAL,
    SEGMENT_OBJECT,
    SEGMENT_PLACEMENT,
    SEGMENT_SCENE,
)
from .observation import (
    SceneConfig,
    SceneObservation,
    build_observation,
    build_observation_from_cloud,
    load_scene_config,
    model_input_features,
    observation_from_messages,
)
from .pointcloud import DecodedCloud, PointCloud2Data, decode_pointcloud2, encode_pointcloud2, fill_message
from .pose import PlanarPose, planar_pose_from_message
from .sampling import SamplingConfig, sample_model_input
from .sdf import SceneSDF, SDFConfig

__all__ = [
    "LABEL_OBJECT", "LABEL_PLACEMENT", "LABEL_SCENE", "NUM_SEGMENTS", "SEGMENT_GOAL", "SEGMENT_OBJECT",
    "SEGMENT_PLACEMENT", "SEGMENT_SCENE", "CropConfig", "CroppedCloud", "DecodedCloud", "PlanarPose",
    "PointCloud2Data", "SDFConfig", "SamplingConfig", "SceneConfig", "SceneObservation", "SceneSDF",
    "build_observation", "build_observation_from_cloud", "check_cloud_frame", "crop_to_base", "decode_pointcloud2",
    "encode_pointcloud2", "fill_message", "load_scene_config", "model_input_features", "observation_from_messages",
    "planar_pose_from_message", "sample_model_input",
]
