"""Independent re-check of stored expert trajectories.

For every record: regenerate the layout from its seed, rebuild the privileged geometry from
scratch, rebuild the task's collision terms (target object removed for grasps, held object attached
for placements) and run ``validate.validate_trajectory`` on the stored trajectory and goal.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..robot.model import RobotModel
from .config import DataConfig
from .grasps import object_sdf
from .layouts import generate_layout
from .objects import make_object
from .problems import planar_matrix
from .records import read_unit, unit_files
from .validate import Validation, validate_trajectory
from .voxels import LayoutGeometry


def verify_unit(path: Path, robot: RobotModel, config: DataConfig) -> list[Validation]:
    data, stats = read_unit(path)
    if not data:
        return []
    layout = generate_layout(int(stats["layout_seed"]))
    geo = LayoutGeometry.build(layout, config.layouts.sdf_pitch, config.layouts.sdf_z_max,
                               fine_pitch=config.layouts.object_pitch)
    out = []
    for i in range(len(data["task"])):
        target = held = None
        if int(data["task"][i]) == 1:
            obj = layout.object(str(data["object_id"][i]))
            obstacles = geo.without_object(obj.object_id).query
            osdf = object_sdf(obj.spec.category, obj.spec.seed)
            target = (lambda o, s: (lambda p: s.query_world(p, o.pose)))(obj, osdf)
        else:
            obstacles = geo.obstacles().query
            spec = make_object(str(data["object_category"][i]), int(data["object_seed"][i]))
            tcp_from_object = np.linalg.inv(data["object_from_tcp"][i])
            pts = spec.mesh.sample(1024, seed=1)
            held = pts @ tcp_from_object[:3, :3].T + tcp_from_object[:3, 3]
        out.append(validate_trajectory(robot, data["trajectory"][i], data["q0"][i], data["goal_pose"][i],
                                       planar_matrix(*data["start"][i]), obstacles, target, held, config.expert))
    return out


def verify_directory(directory: str | Path, limit: int | None = None, config: DataConfig | None = None) -> dict:
    """Re-check every record under ``directory``; returns counts by outcome."""
    config = config or DataConfig()
    robot = RobotModel()
    files = unit_files(directory, recursive=True)[:limit]
    outcome = Counter()
    worst = float("inf")
    for f in tqdm(files, desc="verify", unit="unit"):
        for v in verify_unit(f, robot, config):
            outcome[v.reason] += 1
            worst = min(worst, v.min_clearance)
    total = sum(outcome.values())
    return {"units": len(files), "records": total, "passed": outcome.get("ok", 0),
            "failed": total - outcome.get("ok", 0), "by_reason": dict(outcome), "min_clearance": worst}
