"""``RobotModel``: the 10-DoF mobile manipulator built once from its URDF.

It combines three parts, each in its own module: ``kinematics.Kinematics`` (chains, limits, link
and TCP poses, Jacobian), ``surface.SurfacePoints`` (robot and gripper surface points) and
``spheres.CollisionSpheres`` (self-collision spheres and gripper boxes). The constants and helpers
of those modules are re-exported here, where the rest of the package imports them from.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytorch_kinematics as pk
import torch

from .footprint import footprint_box, footprint_points, place_footprint
from .geometry import Primitive, parse_collision_primitives
from .kinematics import (  # noqa: F401  (re-exported)
    ARM_JOINTS,
    BASE_JOINTS,
    DOF,
    FINGER_SIGN,
    FLANGE_FRAME,
    GRIPPER_LINKS,
    GRIPPER_MAX_OPENING,
    HOME_ARM_DEGREES,
    JOINT_NAMES,
    STEP_LIMITS,
    TCP_FRAME,
    URDF_NAME,
    Kinematics,
    RobotConfig,
    build_exact_chain,
    check_configuration,
    default_urdf_path,
    home_configuration,
    urdf_joint_limits,
)
from .serial_fk import SerialChainFK
from .spheres import CollisionSpheres, gripper_boxes  # noqa: F401  (re-exported)
from .surface import SurfacePoints, frame_runs, points_pullback, transform_points_per_frame  # noqa: F401


class RobotModel(Kinematics, SurfacePoints, CollisionSpheres):
    """Forward kinematics, surface points, gripper points, limits and self-collision spheres.

    Built once from the URDF; the pytorch-kinematics chain is cached per (dtype, device).
    Thread-safe for concurrent queries.
    """

    def __init__(self, config: RobotConfig | None = None):
        self.config = config or RobotConfig()
        path = Path(self.config.urdf_path) if self.config.urdf_path else default_urdf_path()
        if not path.is_file():
            raise ValueError(f"URDF not found: {path}")
        self.urdf_path = path
        self.urdf_text = path.read_text()
        self._chains: dict[tuple[torch.dtype, str], pk.Chain] = {}
        self._tcp_chains: dict[tuple[torch.dtype, str], pk.SerialChain] = {}
        self._serial_fks: dict[tuple[torch.dtype, str], SerialChainFK] = {}
        self._lock = threading.Lock()
        chain = self._chain(torch.float64, torch.device("cpu"))
        names = tuple(chain.get_joint_parameter_names())
        if names != JOINT_NAMES:
            raise ValueError(f"URDF {path} joints {names} differ from the expected order {JOINT_NAMES}")
        self.frame_names: tuple[str, ...] = tuple(chain.idx_to_frame[i] for i in range(len(chain.idx_to_frame)))
        self._frame_index = {n: i for i, n in enumerate(self.frame_names)}
        self.primitives: list[Primitive] = parse_collision_primitives(self.urdf_text)
        for prim in self.primitives:
            if prim.link not in self._frame_index:
                raise ValueError(f"collision link {prim.link!r} is not a frame of the chain")
        lim = chain.get_joint_limits()
        self._limits = np.stack([np.asarray(lim[0]), np.asarray(lim[1])], -1)  # (10, 2)
        self._velocity_limits = np.asarray(chain.get_joint_velocity_limits()[1])
        self._surface_cache: dict = {}  # count -> (points, frames); ("on_base", count) -> mask
        self._tensor_cache: dict[tuple, torch.Tensor] = {}

    # ------------------------------------------------------------------ footprint
    def footprint_points(self, spacing: float = 0.02) -> np.ndarray:
        """(M, 2) base-frame points filling the base body's footprint, ``spacing`` (m) apart (robot/footprint.py)."""
        key = ("footprint", float(spacing))
        if key not in self._surface_cache:
            with self._lock:
                self._surface_cache[key] = footprint_points(*footprint_box(self.primitives), spacing)
        return self._surface_cache[key]

    def footprint_on_floor(self, q: torch.Tensor, spacing: float = 0.02) -> torch.Tensor:
        """Floor points (..., M, 2) of the base footprint at configurations q (..., 10)."""
        local = self._const(f"footprint_{spacing}", lambda: self.footprint_points(spacing), q)
        return place_footprint(q[..., :3], local)
