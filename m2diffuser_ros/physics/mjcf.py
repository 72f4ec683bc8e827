"""Robot (from our URDF) + PhysicsScene -> one MuJoCo model (MJCF), and the ids the protocols use.

Robot: the URDF's kinematic tree as nested bodies under a virtual vertical ``lift`` slide joint (it
lifts the whole robot for the grasp protocol's 10 cm lift: the TCP goes straight up, its orientation
kept, without inverse kinematics). Every joint is driven by a position servo plus a velocity servo
(PD with the re-timed velocity as feed-forward); robot bodies are gravity-compensated, as the Gen3's
controller is. The two fingers, fixed in the URDF (drawn open), become slide joints along the
flange y axis with force-limited position servos (the squeeze); their pads have rubber friction
and torsional friction (condim 4). Link masses are plausible figures (Gen3 datasheet order).
Robot-robot contacts are off (self-collision is judged geometrically); the base body rides 5 mm
above the floor plane.

Scene: furniture and walls as static boxes, other objects as static convex hulls, the floor as a
plane, the free object with its mesh parts (convex parts as their hulls, hollow ones as convex
pieces, see ``convex``) and an explicit inertia from its watertight parts. Collision bit masks: scene 1, robot 2, object 4.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..robot.model import FINGER_SIGN, GRIPPER_MAX_OPENING, JOINT_NAMES, TCP_FRAME, RobotModel
from .config import PhysicsConfig
from .convex import convex_pieces
from .scene import PhysicsScene

LINK_MASS_KG = {"base_link": 40.0, "arm_base_link": 1.7, "shoulder_link": 1.4, "half_arm_1_link": 1.2,
                "half_arm_2_link": 1.2, "forearm_link": 0.9, "spherical_wrist_1_link": 0.68,
                "spherical_wrist_2_link": 0.68, "bracelet_link": 0.5, "tool_flange": 0.9,
                "left_finger_link": 0.05, "right_finger_link": 0.05}
LIFT_JOINT = "lift"
FINGER_JOINTS = tuple(f"{link}_slide" for link in FINGER_SIGN)
FINGER_TRAVEL = GRIPPER_MAX_OPENING / 2.0  # each finger, from open to touching the other
SCENE_BIT, ROBOT_BIT, OBJECT_BIT = 1, 2, 4
PIECE_GROUP = 3  # convex collision pieces of hollow objects: not drawn (their visual mesh is)
BASE_FLOOR_GAP = 0.005
# Finger pads and objects: stiffer than MuJoCo's default contact (which lets a 40 N squeeze sink
# the light fingers ~5 mm into the object); time constant 2 physics steps of the default timestep.
STIFF_CONTACT = {"solref": "0.004 1", "solimp": "0.95 0.99 0.001"}


def _f(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(values))


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _origin(elem) -> tuple[np.ndarray, np.ndarray]:
    o = elem.find("origin") if elem is not None else None
    xyz = np.fromstring(o.get("xyz", "0 0 0"), sep=" ") if o is not None else np.zeros(3)
    rpy = np.fromstring(o.get("rpy", "0 0 0"), sep=" ") if o is not None else np.zeros(3)
    return xyz, Rotation.from_euler("xyz", rpy).as_matrix()


@dataclass(frozen=True)
class ModelHandles:
    """Indices into the compiled model: qpos addresses and actuators of the 10 planned joints, the
    lift and fingers, the object's free joint, the TCP and object bodies, geom groups, the weld."""

    joint_qpos: np.ndarray
    joint_dof: np.ndarray
    position_actuators: np.ndarray
    velocity_actuators: np.ndarray
    lift_qpos: int
    lift_actuator: int
    finger_qpos: np.ndarray
    finger_actuators: np.ndarray
    object_qpos: int
    object_dof: int
    object_body: int
    tcp_body: int
    robot_geoms: np.ndarray
    object_geoms: np.ndarray
    scene_geoms: np.ndarray
    weld: int


class _Writer:
    def __init__(self, robot: RobotModel, scene: PhysicsScene, config: PhysicsConfig):
        self.robot, self.scene, self.cfg = robot, scene, config
        self.root = ET.Element("mujoco", model="m2diffuser_physics")
        ET.SubElement(self.root, "compiler", angle="radian", autolimits="true")
        option = ET.SubElement(self.root, "option", timestep=f"{config.timestep:g}", integrator="implicitfast",
                               cone="elliptic", impratio="10", gravity="0 0 -9.81")
        ET.SubElement(option, "flag", multiccd="enable")  # several contact points per pad: a patch, not a point
        vis = ET.SubElement(self.root, "visual")
        ET.SubElement(vis, "global", offwidth="640", offheight="480")
        ET.SubElement(vis, "headlight", ambient="0.45 0.45 0.45", diffuse="0.6 0.6 0.6")
        self.asset = ET.SubElement(self.root, "asset")
        self.world = ET.SubElement(self.root, "worldbody")
        self.actuator = ET.SubElement(self.root, "actuator")
        self.equality = ET.SubElement(self.root, "equality")

    # ------------------------------------------------------------------ robot
    def robot_tree(self) -> None:
        urdf = ET.fromstring(self.robot.urdf_text)
        joints = {j.find("child").get("link"): j for j in urdf.findall("joint")}
        links = {link.get("name"): link for link in urdf.findall("link")}
        children: dict[str, list[str]] = {}
        for child, j in joints.items():
            children.setdefault(j.find("parent").get("link"), []).append(child)
        roots = [name for name in links if name not in joints]
        if roots != ["world"]:
            raise ValueError(f"URDF {self.robot.urdf_path} must have the single root link 'world', got {roots}")
        lift = ET.SubElement(self.world, "body", name="lift_link", gravcomp="1")
        ET.SubElement(lift, "inertial", pos="0 0 0", mass="1", diaginertia="0.01 0.01 0.01")
        ET.SubElement(lift, "joint", name=LIFT_JOINT, type="slide", axis="0 0 1", range="-0.05 0.5",
                      armature="1", damping="0")
        self._servo(LIFT_JOINT, self.cfg.base_kp, 2.0 * math.sqrt(self.cfg.base_kp * 50.0))
        for child in children.get("world", []):
            self._body(lift, child, joints, links, children)

    def _body(self, parent_elem, name: str, joints, links, children) -> None:
        j = joints[name]
        xyz, R = _origin(j)
        body = ET.SubElement(parent_elem, "body", name=name, pos=_f(xyz), quat=_f(_quat_wxyz(R)), gravcomp="1")
        jtype = j.get("type")
        if name in FINGER_SIGN:  # fixed in the URDF (drawn open): a slide joint closing along -sign * y
            axis = np.array([0.0, -FINGER_SIGN[name], 0.0])
            ET.SubElement(body, "joint", name=f"{name}_slide", type="slide", axis=_f(axis),
                          range=f"0 {FINGER_TRAVEL:g}", armature="0.01", damping="20")
            act = ET.SubElement(self.actuator, "position", name=f"{name}_slide_pos", joint=f"{name}_slide",
                                kp=f"{self.cfg.grip_force_n / self.cfg.grip_saturation_m:g}", forcerange=f"{-self.cfg.grip_force_n:g} {self.cfg.grip_force_n:g}",
                                ctrlrange=f"0 {FINGER_TRAVEL:g}")
            act.set("forcelimited", "true")
        elif jtype in ("revolute", "prismatic", "continuous"):
            axis = np.fromstring(j.find("axis").get("xyz", "1 0 0"), sep=" ")
            lim = j.find("limit")
            attrs = {"name": j.get("name"), "type": "hinge" if jtype != "prismatic" else "slide", "axis": _f(axis)}
            if lim is not None and jtype != "continuous":
                attrs["range"] = f"{float(lim.get('lower')):.9g} {float(lim.get('upper')):.9g}"
            base = j.get("name") in JOINT_NAMES[:3]
            attrs["armature"] = "1" if base else "0.1"
            ET.SubElement(body, "joint", **attrs)
            kp = self.cfg.base_kp if base else self.cfg.arm_kp
            inertia = {"base_x": 50.0, "base_y": 50.0, "base_theta": 8.0}.get(j.get("name"), 0.3)
            self._servo(j.get("name"), kp, 2.0 * math.sqrt(kp * inertia))
        elif jtype != "fixed":
            raise ValueError(f"URDF joint {j.get('name')!r} has unsupported type {jtype!r}")
        link = links[name]
        geoms = link.findall("collision")
        mass = LINK_MASS_KG.get(name, 0.0)
        if not geoms or mass == 0.0:
            ET.SubElement(body, "inertial", pos="0 0 0", mass=f"{max(mass, 0.2):g}", diaginertia="0.002 0.002 0.002")
        for k, col in enumerate(geoms):
            self._robot_geom(body, f"{name}_{k}", col, mass / max(1, len(geoms)), name)
        if name == TCP_FRAME:
            ET.SubElement(body, "site", name="tcp", size="0.005")
        for child in children.get(name, []):
            self._body(body, child, joints, links, children)

    def _robot_geom(self, body, gname: str, col, mass: float, link: str) -> None:
        xyz, R = _origin(col)
        g = col.find("geometry")[0]
        finger = link in FINGER_SIGN
        attrs = {"name": gname, "pos": _f(xyz), "quat": _f(_quat_wxyz(R)), "contype": str(ROBOT_BIT),
                 "conaffinity": str(SCENE_BIT | OBJECT_BIT), "rgba": "0.25 0.25 0.3 1" if not finger else "0.1 0.1 0.1 1"}
        if g.tag == "box":
            size = np.fromstring(g.get("size"), sep=" ") / 2.0
            if link == "base_link":  # ride above the floor plane (the base is driven, not rolling)
                size[2] -= BASE_FLOOR_GAP / 2.0
                attrs["pos"] = _f(xyz + [0.0, 0.0, BASE_FLOOR_GAP / 2.0])
            attrs.update(type="box", size=_f(size))
        elif g.tag == "cylinder":
            attrs.update(type="cylinder", size=_f([float(g.get("radius")), float(g.get("length")) / 2.0]))
        elif g.tag == "sphere":
            attrs.update(type="sphere", size=_f([float(g.get("radius"))]))
        else:
            raise ValueError(f"URDF link {link!r}: unsupported collision geometry {g.tag!r}")
        if mass > 0:
            attrs["mass"] = f"{mass:.6g}"
        if finger:
            attrs.update(friction=f"{self.cfg.finger_friction:g} 0.02 0.0001", condim="4", **STIFF_CONTACT)
        ET.SubElement(body, "geom", **attrs)

    def _servo(self, joint: str, kp: float, kv: float) -> None:
        ET.SubElement(self.actuator, "position", name=f"{joint}_pos", joint=joint, kp=f"{kp:g}")
        ET.SubElement(self.actuator, "velocity", name=f"{joint}_vel", joint=joint, kv=f"{kv:g}")

    # ------------------------------------------------------------------ scene
    def scene_geoms(self) -> None:
        fr = f"{self.cfg.scene_friction:g} 0.005 0.0001"
        common = {"contype": str(SCENE_BIT), "conaffinity": str(ROBOT_BIT | OBJECT_BIT), "friction": fr}
        if self.scene.floor:
            ET.SubElement(self.world, "geom", name="floor", type="plane", size="0 0 0.05", rgba="0.8 0.8 0.78 1", **common)
        for b in self.scene.boxes:
            R = Rotation.from_euler("z", b.yaw).as_matrix()
            ET.SubElement(self.world, "geom", name=f"scene/{b.name}", type="box", pos=_f(b.center),
                          quat=_f(_quat_wxyz(R)), size=_f(b.size / 2.0),
                          rgba="0.85 0.85 0.8 0.25" if b.name.startswith("wall") else "0.72 0.6 0.45 1", **common)
        for m in self.scene.meshes:
            ET.SubElement(self.asset, "mesh", name=f"mesh/{m.name}", vertex=_f(m.vertices), face=_f(m.faces))
            ET.SubElement(self.world, "geom", name=f"scene/{m.name}", type="mesh", mesh=f"mesh/{m.name}",
                          rgba="0.55 0.65 0.75 1", **common)

    def free_object(self, friction_scale: float, mass_scale: float) -> None:
        obj = self.scene.obj
        body = ET.SubElement(self.world, "body", name="object", pos=_f(obj.pose[:3, 3]), quat=_f(_quat_wxyz(obj.pose[:3, :3])))
        ET.SubElement(body, "freejoint", name="object_free")
        mesh = obj.mesh
        mass = obj.mass * mass_scale
        volume = abs(mesh.volume)
        com = mesh.center_mass if volume > 1e-9 else mesh.bounds.mean(0)
        inertia = mesh.moment_inertia * (mass / volume) if volume > 1e-9 else np.eye(3) * mass * 1e-3
        ET.SubElement(body, "inertial", pos=_f(com), mass=f"{mass:.6g}",
                      fullinertia=_f([inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]))
        fr = f"{self.cfg.object_friction * friction_scale:g} 0.005 0.0001"
        for k, part in enumerate(obj.parts):
            pieces = convex_pieces(part)
            if len(pieces) > 1:  # hollow: drawn as it is, collided as its convex pieces (hidden group)
                ET.SubElement(self.asset, "mesh", name=f"object/{k}", vertex=_f(part.vertices), face=_f(part.faces))
                ET.SubElement(body, "geom", name=f"object/{k}/visual", type="mesh", mesh=f"object/{k}", contype="0",
                              conaffinity="0", group="1", mass="0", rgba="0.85 0.2 0.15 1")
            for n, piece in enumerate(pieces):  # the inertial above is explicit: geoms carry no mass
                name = f"object/{k}/{n}"
                ET.SubElement(self.asset, "mesh", name=name, vertex=_f(piece))
                ET.SubElement(body, "geom", name=name, type="mesh", mesh=name, contype=str(OBJECT_BIT),
                              conaffinity=str(SCENE_BIT | ROBOT_BIT), friction=fr, condim="4", mass="0",
                              group=str(PIECE_GROUP if len(pieces) > 1 else 0), rgba="0.85 0.2 0.15 1", **STIFF_CONTACT)
        relpose = np.eye(4) if self.scene.object_from_tcp is None else np.linalg.inv(self.scene.object_from_tcp)
        ET.SubElement(self.equality, "weld", name="hold", body1=TCP_FRAME, body2="object",
                      relpose=_f(np.concatenate([relpose[:3, 3], _quat_wxyz(relpose[:3, :3])])),
                      active="false", solref="0.01 1")

    def xml(self) -> str:
        ET.indent(self.root)
        return ET.tostring(self.root, encoding="unicode")


def build_mjcf(robot: RobotModel, scene: PhysicsScene, config: PhysicsConfig, friction_scale: float = 1.0,
               mass_scale: float = 1.0) -> str:
    """The MJCF text of robot + scene (object friction and mass scaled by the seeded perturbation)."""
    w = _Writer(robot, scene, config)
    w.robot_tree()
    w.scene_geoms()
    w.free_object(friction_scale, mass_scale)
    return w.xml()


def compile_model(xml: str):
    """(mujoco.MjModel, ModelHandles) of an MJCF text from ``build_mjcf``."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(xml)
    J = mujoco.mjtObj

    def jid(name):
        i = mujoco.mj_name2id(model, J.mjOBJ_JOINT, name)
        if i < 0:
            raise ValueError(f"physics model has no joint {name!r}")
        return i

    def aid(name):
        i = mujoco.mj_name2id(model, J.mjOBJ_ACTUATOR, name)
        if i < 0:
            raise ValueError(f"physics model has no actuator {name!r}")
        return i

    joints = [jid(n) for n in JOINT_NAMES]
    body_of_geom = model.geom_bodyid
    object_body = mujoco.mj_name2id(model, J.mjOBJ_BODY, "object")
    robot_root = mujoco.mj_name2id(model, J.mjOBJ_BODY, "lift_link")
    robot_bodies = {b for b in range(model.nbody) if _has_ancestor(model, b, robot_root)}
    geoms = np.arange(model.ngeom)
    handles = ModelHandles(
        joint_qpos=model.jnt_qposadr[joints].copy(), joint_dof=model.jnt_dofadr[joints].copy(),
        position_actuators=np.array([aid(f"{n}_pos") for n in JOINT_NAMES]),
        velocity_actuators=np.array([aid(f"{n}_vel") for n in JOINT_NAMES]),
        lift_qpos=int(model.jnt_qposadr[jid(LIFT_JOINT)]), lift_actuator=aid(f"{LIFT_JOINT}_pos"),
        finger_qpos=model.jnt_qposadr[[jid(n) for n in FINGER_JOINTS]].copy(),
        finger_actuators=np.array([aid(f"{n}_pos") for n in FINGER_JOINTS]),
        object_qpos=int(model.jnt_qposadr[jid("object_free")]), object_dof=int(model.jnt_dofadr[jid("object_free")]),
        object_body=int(object_body), tcp_body=int(mujoco.mj_name2id(model, J.mjOBJ_BODY, TCP_FRAME)),
        robot_geoms=geoms[np.isin(body_of_geom, list(robot_bodies))],
        object_geoms=geoms[body_of_geom == object_body],
        scene_geoms=geoms[body_of_geom == 0],
        weld=int(mujoco.mj_name2id(model, J.mjOBJ_EQUALITY, "hold")),
    )
    return model, handles


def _has_ancestor(model, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(model.body_parentid[body])
    return body == ancestor
