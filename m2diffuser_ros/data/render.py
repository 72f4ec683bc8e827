"""PNG pictures of a record: the robot-centric scan, the robot at start and goal, the TCP path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..robot.model import RobotModel

COLORS = {0: "#9a9a9a", 1: "#d62728", 2: "#1f77b4", 3: "#2ca02c"}


def render_sample(points: np.ndarray, segments: np.ndarray, trajectory: np.ndarray, out: str | Path,
                  robot: RobotModel | None = None, title: str = "") -> Path:
    """Top and side views (base frame): points (N, 3) coloured by segment, robot surface points at
    the first (blue) and last (orange) waypoint, and the TCP path (black)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = robot or RobotModel()
    q = torch.as_tensor(np.asarray(trajectory), dtype=torch.float32)
    with torch.no_grad():
        poses = robot.link_poses(q)
        tcp = robot.tcp_pose(q, poses)[:, :3, 3].numpy()
        body = robot.surface_points(q[[0, -1]], 512, poses=poses[[0, -1]]).numpy()
    fig, axes = plt.subplots(1, 2, figsize=(13, 6))
    for ax, (i, j, name) in zip(axes, ((0, 1, "top view (x, y)"), (0, 2, "side view (x, z)"))):
        for s, c in COLORS.items():
            m = segments == s
            if m.any():
                ax.scatter(points[m, i], points[m, j], s=1 if s == 0 else 3, c=c, label=["scene", "object", "placement", "goal"][s])
        ax.scatter(body[0][:, i], body[0][:, j], s=1, c="#4c72b0", label="robot at start")
        ax.scatter(body[1][:, i], body[1][:, j], s=1, c="#ff7f0e", label="robot at goal")
        ax.plot(tcp[:, i], tcp[:, j], "k.-", lw=1, ms=3, label="TCP path")
        ax.set_aspect("equal")
        ax.set_title(name)
        ax.set_xlabel("xyz"[i] + " (m)")
        ax.set_ylabel("xyz"[j] + " (m)")
    axes[0].legend(loc="upper right", fontsize=7, markerscale=4)
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def render_record(path: str | Path, index: int, out: str | Path) -> Path:
    """Render record ``index`` of a unit file (grasp records as grasp samples)."""
    from .dataset import DemonstrationDataset

    ds = DemonstrationDataset(path, tasks=(1, 2))
    s = ds[index]
    name = {1: "grasp", 2: "place"}[int(s["task"])]
    return render_sample(s["points"].numpy(), s["segments"].numpy(), s["trajectory"].numpy(), out, ds.robot,
                         f"{name}: layout {int(s['layout_seed'])}, task {int(s['task_seed'])}")
