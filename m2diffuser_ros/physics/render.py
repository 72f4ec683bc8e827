"""PNG strips of a simulated grasp or placement: one picture per snapshot of the protocol.

Offscreen rendering with MuJoCo's own renderer needs an OpenGL context: this module opens one
itself, EGL first (Mesa's software driver is enough, no GPU or display needed), then OSMesa. Where
neither is available the fallback draws the geoms (boxes, cylinders, meshes' convex hulls) with
matplotlib's 3D polygons, so a strip is always produced; the strip's title says which was used.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .mjcf import PIECE_GROUP
from .protocols import Simulation

SIZE = (320, 260)


FOCUS_LABELS = ("at the grasp", "before release")


def _camera_params(sim: Simulation, frames) -> tuple[np.ndarray, float, float, float]:
    """(lookat (3,), distance, azimuth deg, elevation deg) shared by a strip: the object where the
    gripper closes or releases, seen from the robot's side."""
    _pose(sim, next((f for f in frames if f.label in FOCUS_LABELS), frames[-1]).qpos)
    look = sim.data.xpos[sim.h.object_body].copy()
    base = sim.data.xpos[sim.model.body("base_link").id]
    heading = math.degrees(math.atan2(look[1] - base[1], look[0] - base[0]))
    return look, 1.0, heading + 35.0, -30.0  # from behind the robot's shoulder, looking down


def _pose(sim: Simulation, qpos: np.ndarray) -> None:
    sim.data.qpos[:] = qpos
    sim.mj.mj_forward(sim.model, sim.data)


def _gl_context(width: int, height: int):
    """An offscreen OpenGL context: EGL, else OSMesa (independent of MUJOCO_GL and import order)."""
    errors = []
    for name in ("egl", "osmesa"):
        try:
            module = __import__(f"mujoco.{name}", fromlist=["GLContext"])
            ctx = module.GLContext(width, height)
            ctx.make_current()
            return ctx
        except Exception as exc:  # no such driver here: try the next one
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    raise RuntimeError("no offscreen OpenGL context (" + "; ".join(errors) + ")")


def render_mujoco(sim: Simulation, frames) -> list[np.ndarray]:
    """RGB images (H, W, 3) of the frames with MuJoCo's offscreen renderer (raises without GL)."""
    mj = sim.mj
    w, h = SIZE
    ctx = _gl_context(w, h)
    try:
        con = mj.MjrContext(sim.model, mj.mjtFontScale.mjFONTSCALE_100)
        mj.mjr_setBuffer(mj.mjtFramebuffer.mjFB_OFFSCREEN, con)
        scene, option, cam = mj.MjvScene(sim.model, maxgeom=4000), mj.MjvOption(), mj.MjvCamera()
        viewport = mj.MjrRect(0, 0, w, h)
        images = []
        look, dist, az, el = _camera_params(sim, frames)
        for f in frames:
            _pose(sim, f.qpos)
            cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = look, dist, az, el
            mj.mjv_updateScene(sim.model, sim.data, option, None, cam, mj.mjtCatBit.mjCAT_ALL, scene)
            mj.mjr_render(viewport, scene, con)
            rgb = np.empty((h, w, 3), np.uint8)
            mj.mjr_readPixels(rgb, None, viewport, con)
            images.append(np.flipud(rgb).copy())
        con.free()
        return images
    finally:
        ctx.free()


def _geom_polys(sim: Simulation, g: int) -> list[np.ndarray]:
    """World-frame polygons (each (k, 3)) approximating geom g."""
    m, d = sim.model, sim.data
    R, p = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
    kind, size = m.geom_type[g], m.geom_size[g]
    T = sim.mj.mjtGeom
    if kind == T.mjGEOM_BOX:
        c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size
        faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
        v = c @ R.T + p
        return [v[f] for f in faces]
    if kind in (T.mjGEOM_CYLINDER, T.mjGEOM_CAPSULE, T.mjGEOM_SPHERE):
        r, h = size[0], (size[1] if kind != T.mjGEOM_SPHERE else size[0])
        a = np.linspace(0, 2 * np.pi, 13)[:-1]
        ring = np.stack([r * np.cos(a), r * np.sin(a)], -1)
        top = np.column_stack([ring, np.full(12, h)]) @ R.T + p
        bot = np.column_stack([ring, np.full(12, -h)]) @ R.T + p
        return [top, bot] + [np.stack([bot[i], bot[(i + 1) % 12], top[(i + 1) % 12], top[i]]) for i in range(12)]
    if kind == T.mjGEOM_MESH:
        mid = m.geom_dataid[g]
        va, vn = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        fa, fn = m.mesh_faceadr[mid], m.mesh_facenum[mid]
        v = m.mesh_vert[va:va + vn] @ R.T + p
        return [v[f] for f in m.mesh_face[fa:fa + fn]]
    return []


def render_matplotlib(sim: Simulation, frames) -> list[np.ndarray]:
    """RGB images of the frames drawn with matplotlib (no OpenGL needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    images = []
    look, dist, az, el = _camera_params(sim, frames)
    for f in frames:
        _pose(sim, f.qpos)
        fig = plt.figure(figsize=(SIZE[0] / 80, SIZE[1] / 80), dpi=80)
        ax = fig.add_subplot(projection="3d")
        polys, colours = [], []
        for g in range(sim.model.ngeom):
            if (np.linalg.norm(sim.data.geom_xpos[g] - look) > 0.8 or sim.model.geom_group[g] >= PIECE_GROUP
                    or sim.model.geom_type[g] == sim.mj.mjtGeom.mjGEOM_PLANE):
                continue
            p = _geom_polys(sim, g)
            polys += p
            colours += [sim.model.geom_rgba[g]] * len(p)
        if polys:  # one collection: matplotlib depth-sorts polygons within a collection only
            ax.add_collection3d(Poly3DCollection(polys, facecolors=colours, edgecolor=(0, 0, 0, 0.15), linewidth=0.3))
        half = 0.22
        ax.set_xlim(look[0] - half, look[0] + half)
        ax.set_ylim(look[1] - half, look[1] + half)
        ax.set_zlim(look[2] - half, look[2] + half)
        ax.view_init(elev=-el, azim=az - 180.0)
        ax.set_axis_off()
        fig.tight_layout(pad=0)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    return images


def render_frames(sim: Simulation, frames=None, backend: str = "auto") -> tuple[list[np.ndarray], str]:
    """(images, backend used): "mujoco" (offscreen GL) or "matplotlib"; ``auto`` tries mujoco first."""
    frames = sim.frames if frames is None else frames
    if not frames:
        raise ValueError("nothing to render: the simulation has no snapshots (run grasp() or place() first)")
    if backend not in ("auto", "mujoco", "matplotlib"):
        raise ValueError(f"backend must be auto, mujoco or matplotlib, got {backend!r}")
    if backend in ("auto", "mujoco"):
        try:
            return render_mujoco(sim, frames), "mujoco"
        except Exception:
            if backend == "mujoco":
                raise
    return render_matplotlib(sim, frames), "matplotlib"


def save_strip(sim: Simulation, path: str | Path, title: str = "", backend: str = "auto") -> Path:
    """Write a PNG strip of the simulation's snapshots (labels and times under each) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images, used = render_frames(sim, backend=backend)
    frames = sim.frames
    fig, axes = plt.subplots(1, len(images), figsize=(3.2 * len(images), 3.0), squeeze=False)
    for ax, img, f in zip(axes[0], images, frames):
        ax.imshow(img)
        ax.set_title(f"{f.label} (t = {f.time:.2f} s)", fontsize=8)
        ax.set_axis_off()
    fig.suptitle(f"{title} [{'MuJoCo offscreen' if used == 'mujoco' else 'matplotlib fallback (no OpenGL)'}]", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
