"""Evaluation cases: one task, what the planners see, the ground truth it is scored on, the expert.

``dataset_cases`` turns the committed test sets (``datasets/test1`` = set one, seen layouts;
``datasets/test2`` = set two, unseen layouts) into cases through the data package's loader: the
task and the model input of ``DemonstrationDataset``, the simulated scan (the planner's
observation and its scan SDF, built as the planner node builds it), and the layout's privileged
geometry (voxelised meshes, 2 cm, plus the target object's 5 mm SDF) as the collision ground
truth. Cases are built lazily, one at a time; layout geometry is cached for consecutive records.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..data.dataset import RECORD_DIRS, SET_DIRS, TASK_TYPES, set_directory  # noqa: F401  (the CLI's choices)
from ..robot import RobotModel
from ..scene.labels import SEGMENT_GOAL, SEGMENT_OBJECT, SEGMENT_PLACEMENT
from .collision import CollisionModel, WorldQuery


@dataclass
class EvalCase:
    """One benchmark problem.

    case_id: "<set>-<task>-<index>"; task: GoalTask / GraspTask / PlaceTask (robot-centric);
    observation: the SceneObservation the planners get; q0 (10,); collision: the ground truth
    the metrics use; expert: (H, 10) expert trajectory or None; category: object category (the
    grasp target / held object); object_points: dense base-frame points of the grasp target for
    the grasp check (None: the task's own points); support: the kind of furniture the target
    rests on or the object goes onto ("table", "shelf", "counter", ...; "" when unknown); meta: ids
    that regenerate the case.
    """

    case_id: str
    set_name: str
    task_name: str
    index: int
    task: object
    observation: object
    q0: np.ndarray
    collision: CollisionModel
    expert: np.ndarray | None = None
    category: str = ""
    object_points: np.ndarray | None = None
    support: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def goal_configuration(self) -> np.ndarray | None:
        """The expert's final configuration (the OMPL baseline's goal), if there is an expert."""
        return None if self.expert is None else np.asarray(self.expert[-1], np.float64)


@lru_cache(maxsize=2)
def _geometry(layout_seed: int, pitch: float, z_max: float, fine_pitch: float):
    from ..data.layouts import generate_layout
    from ..data.voxels import LayoutGeometry

    return LayoutGeometry.build(generate_layout(layout_seed), pitch, z_max, fine_pitch=fine_pitch)


def _record_geometry(rec: dict, data_config):
    """The (cached) LayoutGeometry of a record's layout."""
    lay = data_config.layouts
    return _geometry(int(rec["layout_seed"]), lay.sdf_pitch, lay.sdf_z_max, lay.object_pitch)


def ground_truth(rec: dict, task_name: str, data_config) -> CollisionModel:
    """The layout's privileged geometry for a record, in its base frame at the start.

    Goal reaching and grasping: the scene without the target object (2 cm occupancy SDF with a
    local patch) and the target's own 5 mm SDF; placement: the whole scene (the held object is a
    new instance, checked as attached points by the metrics).
    """
    from ..data.grasps import object_sdf
    from ..data.problems import planar_matrix

    geo = _record_geometry(rec, data_config)
    world_from_base = planar_matrix(*np.asarray(rec["start"], np.float64))
    if task_name == "place":
        return CollisionModel(WorldQuery(geo.obstacles().query, world_from_base), None, 0.0, "ground_truth")
    object_id = str(rec["object_id"])
    obj = geo.layout.object(object_id)
    osdf = object_sdf(obj.spec.category, obj.spec.seed)
    return CollisionModel(WorldQuery(geo.without_object(object_id).query, world_from_base),
                          WorldQuery(lambda p: osdf.query_world(p, obj.pose), world_from_base), 0.0, "ground_truth")


def furniture_kind(owner: str) -> str:
    """The kind of a furniture id of data/layouts.py ("table_3" -> "table")."""
    return owner.rsplit("_", 1)[0] if "_" in owner else owner


def record_support(rec: dict, layout) -> tuple[str, str]:
    """(kind, support name) of the furniture a record's task is on: the support the grasp target
    (goal reaching, grasping) rests on, or the one whose surface holds the placement's target
    area; ("", "") when none matches."""
    object_id = str(rec.get("object_id", ""))
    if int(rec.get("task", 1)) != 2 and object_id:
        name = layout.object(object_id).support
        return furniture_kind(layout.support(name).owner), name
    centre = np.asarray(rec["target_center"], np.float64)
    best, best_d = None, float("inf")
    for sup in layout.supports:
        if abs(float(sup.center[2]) - centre[2]) > 1e-3:
            continue
        uv = np.abs(sup.local_xy(centre[None, :2])[0])
        if (uv <= sup.size / 2 + 1e-3).all() and float(np.linalg.norm(uv)) < best_d:
            best, best_d = sup, float(np.linalg.norm(uv))
    return (furniture_kind(best.owner), best.name) if best is not None else ("", "")


def target_points(rec: dict, data_config, count: int = 2048) -> np.ndarray:
    """(count, 3) base-frame surface points of a grasp record's target object (ground-truth mesh)."""
    from ..data.problems import planar_matrix

    geo = _record_geometry(rec, data_config)
    pts = geo.layout.object(str(rec["object_id"])).world_mesh.sample(count, seed=int(rec["task_seed"]) % 2**31)
    base_from_world = np.linalg.inv(planar_matrix(*np.asarray(rec["start"], np.float64)))
    return pts @ base_from_world[:3, :3].T + base_from_world[:3, 3]


def observation_for(rec: dict, task_name: str, sample: dict, data_config, scene_config, robot: RobotModel):
    """The planner's SceneObservation of a record: the simulated scan cropped and turned into the
    scan SDF exactly as the planner node does (config/scene.yaml), with the model input of the
    dataset sample (identical to what the network was trained on)."""
    from ..data.generate import target_box_world
    from ..data.scan import simulate_scan
    from ..scene import PlanarPose, build_observation

    start = np.asarray(rec["start"], np.float64)
    seed = int(rec["task_seed"])
    target = {"target_box": target_box_world(rec)} if task_name == "place" else {"target_object": str(rec["object_id"])}
    pw, lab = simulate_scan(_geometry_layout(rec, data_config), start, data_config.scan, seed, **target)
    labels = lab.astype(np.int64)
    segment = {"goal": SEGMENT_GOAL, "grasp": SEGMENT_OBJECT, "place": SEGMENT_PLACEMENT}[task_name]
    task_pts = None
    if task_name == "goal":
        labels = np.zeros_like(labels)  # goal reaching: the target object is part of the scene
        task_pts = sample["points"][4096:].numpy()
    pose = PlanarPose(float(start[0]), float(start[1]), float(start[2]), frame_id="world")
    obs = build_observation(pw, labels, pose, segment, scene_config, seed=seed, task_points=task_pts,
                            cloud_frame_id="world")
    return dataclasses.replace(obs, model_points=sample["points"].numpy().astype(np.float32),
                               model_segments=sample["segments"].numpy().astype(np.int64))


def _geometry_layout(rec: dict, data_config):
    return _record_geometry(rec, data_config).layout


class DatasetCases:
    """The cases of one (set, task) of a test-set directory, built on demand (``len``, ``[i]``, iteration).

    directory: a records directory (e.g. datasets/test1/grasp) or None for <root>/<set dir>/<task>.
    """

    def __init__(self, set_name: str, task_name: str, root: str | Path = "datasets", directory: str | Path | None = None,
                 robot: RobotModel | None = None, data_config=None, scene_config=None, limit: int | None = None):
        from ..data.config import load_data_config
        from ..data.dataset import DemonstrationDataset
        from ..scene import load_scene_config

        self.set_name, self.task_name = set_name, task_name
        self.directory = Path(directory) if directory is not None else set_directory(root, set_name, task_name)
        if not self.directory.is_dir():
            raise FileNotFoundError(f"no test set at {self.directory} (generate it with m2diffuser-datagen, see the data notes)")
        self.robot = robot or RobotModel()
        self.data_config = data_config or load_data_config()
        self.scene_config = scene_config or load_scene_config()
        self.dataset = DemonstrationDataset(self.directory, tasks=(TASK_TYPES[task_name],), config=self.data_config,
                                            robot=self.robot)
        self.size = len(self.dataset) if limit is None else min(int(limit), len(self.dataset))

    def __len__(self) -> int:
        return self.size

    def __iter__(self) -> Iterator[EvalCase]:
        return (self[i] for i in range(self.size))

    def case_id(self, i: int) -> str:
        return f"{self.set_name}-{self.task_name}-{i:05d}"

    def __getitem__(self, i: int) -> EvalCase:
        if not 0 <= i < self.size:
            raise IndexError(i)
        ds = self.dataset
        r, _ = ds.index[i]
        rec = ds.record(r)
        sample = ds[i]
        task = ds.task(i)
        obs = observation_for(rec, self.task_name, sample, self.data_config, self.scene_config, self.robot)
        gt = ground_truth(rec, self.task_name, self.data_config)
        obj_pts = target_points(rec, self.data_config) if self.task_name == "grasp" else None
        support, support_name = record_support(rec, _geometry_layout(rec, self.data_config))
        return EvalCase(
            case_id=self.case_id(i), set_name=self.set_name, task_name=self.task_name, index=i, task=task,
            observation=obs, q0=np.asarray(rec["q0"], np.float64), collision=gt,
            expert=np.asarray(rec["trajectory"], np.float64), category=str(rec["object_category"]),
            object_points=obj_pts, support=support,
            meta={"layout_seed": int(rec["layout_seed"]), "task_seed": int(rec["task_seed"]), "record": int(r),
                  "directory": str(self.directory), "support": support_name},
        )

