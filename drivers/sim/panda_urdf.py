"""Writes the cell's Panda URDF: pybullet_data's Panda with box-primitive fingers, the asymmetric pads
(a soft DIGIT gel on the left finger, a flat high-friction pad on the right), a TCP link and a wrist
camera link.

Why rewrite the URDF: the stock finger meshes keep a ~1 mm collision margin whatever changeDynamics
says, which jams sub-millimetre clearances, and the stock visual meshes add ~20 ms to every camera
render; boxes fix both.
"""
from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET

import numpy as np
import pybullet_data
from scipy.spatial.transform import Rotation

from drivers.sim.config import GripperConfig

#: Where the TCP (F_G origin) lies in the hand frame: pybullet_data's panda_grasptarget offset.
HAND_TO_TCP_Z_M = 0.105
#: Where the finger joints sit in the hand frame.
HAND_TO_FINGER_Z_M = 0.0584
#: Link names the cell looks up.
TCP_LINK = "panda_grasptarget"
GEL_LINK = "tactile_gel"
FLAT_PAD_LINK = "flat_pad"
CAMERA_LINK = "wrist_camera"
LEFT_FINGER_JOINT = "panda_finger_joint1"
RIGHT_FINGER_JOINT = "panda_finger_joint2"
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))

_FINGER_BODY_HALF_X_M = 0.011
_GEL_FINGER_BODY_THICKNESS_M = 0.012  # the DIGIT housing behind the gel
_FLAT_FINGER_BODY_THICKNESS_M = 0.006


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def _box_element(tag: str, size, xyz, rgba=None) -> ET.Element:
    el = ET.Element(tag)
    ET.SubElement(el, "origin", xyz=_fmt(xyz), rpy="0 0 0")
    geom = ET.SubElement(el, "geometry")
    ET.SubElement(geom, "box", size=_fmt(size))
    if rgba is not None:
        mat = ET.SubElement(el, "material", name=f"m{abs(hash(tuple(rgba))) % 10**8}")
        ET.SubElement(mat, "color", rgba=_fmt(rgba))
    return el


def _inertial(mass, xyz=(0, 0, 0), inertia=1e-5) -> ET.Element:
    el = ET.Element("inertial")
    ET.SubElement(el, "origin", xyz=_fmt(xyz), rpy="0 0 0")
    ET.SubElement(el, "mass", value=f"{mass:g}")
    ET.SubElement(el, "inertia", ixx=f"{inertia:g}", ixy="0", ixz="0", iyy=f"{inertia:g}", iyz="0", izz=f"{inertia:g}")
    return el


def _fixed_joint(name, parent, child, xyz, rpy=(0, 0, 0)) -> ET.Element:
    j = ET.Element("joint", name=name, type="fixed")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    ET.SubElement(j, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))
    return j


def _replace_geometry(link: ET.Element, visuals, collisions) -> None:
    for tag in ("visual", "collision", "contact"):
        for el in link.findall(tag):
            link.remove(el)
    for el in visuals + collisions:
        link.append(el)


def write_panda_urdf(gripper: GripperConfig, T_G_C: np.ndarray, keep_arm_visuals: bool) -> str:
    """Write the URDF into this process's temporary folder (see _process_dir) and return its path."""
    src = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
    tree = ET.parse(src)
    robot = tree.getroot()
    mesh_dir = os.path.join(pybullet_data.getDataPath(), "franka_panda")
    for mesh in robot.iter("mesh"):
        mesh.set("filename", os.path.join(mesh_dir, mesh.get("filename").replace("package://", "")))
    links = {l.get("name"): l for l in robot.findall("link")}

    if not keep_arm_visuals:  # the wrist camera never sees the arm; its meshes only cost render time
        for name in [f"panda_link{i}" for i in range(8)]:
            for el in links[name].findall("visual"):
                links[name].remove(el)

    hand = links["panda_hand"]
    _replace_geometry(
        hand,
        [_box_element("visual", (0.05, 0.2, 0.06), (0, 0, 0.03), (0.9, 0.9, 0.9, 1))],
        [_box_element("collision", (0.05, 0.2, 0.06), (0, 0, 0.03))],
    )

    # Finger frames: origin at the finger joint; the pad's contact surface lies at y = 0 of its finger,
    # so that the opening between the pads is the sum of the two joint positions.
    tcp_z_in_finger = HAND_TO_TCP_Z_M - HAND_TO_FINGER_Z_M
    tip_z = tcp_z_in_finger + gripper.pad_height_m / 2
    body_len = tip_z
    for finger, body_t, pad_t in (
        ("panda_leftfinger", _GEL_FINGER_BODY_THICKNESS_M, gripper.gel_thickness_m),
        ("panda_rightfinger", _FLAT_FINGER_BODY_THICKNESS_M, gripper.flat_pad_thickness_m),
    ):
        sign = 1.0 if finger == "panda_leftfinger" else -1.0  # right finger's y runs along -y of the hand
        size = (2 * _FINGER_BODY_HALF_X_M, body_t, body_len)
        xyz = (0, sign * (pad_t + body_t / 2), body_len / 2)
        _replace_geometry(
            links[finger],
            [_box_element("visual", size, xyz, (0.25, 0.25, 0.28, 1))],
            [_box_element("collision", size, xyz)],
        )
        for el in links[finger].findall("inertial"):
            links[finger].remove(el)
        links[finger].insert(0, _inertial(0.1, xyz, 1e-4))
    # The right finger's URDF joint axis is -y: keep it, the geometry above is already mirrored.

    pad_size_gel = (gripper.pad_width_m, gripper.gel_thickness_m, gripper.pad_height_m)
    pad_size_flat = (gripper.pad_width_m, gripper.flat_pad_thickness_m, gripper.pad_height_m)
    gel = ET.SubElement(robot, "link", name=GEL_LINK)
    gel.append(_inertial(0.005))
    gel.append(_box_element("visual", pad_size_gel, (0, 0, 0), (0.75, 0.75, 0.8, 1)))
    # The collision boxes reach pad_collision_depth_m from the contact face into the finger (the visuals do not).
    back, thickest = gripper.pad_collision_depth_m, max(gripper.gel_thickness_m, gripper.flat_pad_thickness_m)
    if back < thickest:
        raise ValueError(f"gripper.pad_collision_depth_m: expected at least the pads' thickness ({thickest} m), "
                         f"got {back}")
    gel.append(_box_element("collision", (pad_size_gel[0], back, pad_size_gel[2]),
                            (0, back / 2 - gripper.gel_thickness_m / 2, 0)))
    robot.append(_fixed_joint("tactile_gel_joint", "panda_leftfinger", GEL_LINK,
                              (0, gripper.gel_thickness_m / 2, tcp_z_in_finger)))
    flat = ET.SubElement(robot, "link", name=FLAT_PAD_LINK)
    flat.append(_inertial(0.005))
    flat.append(_box_element("visual", pad_size_flat, (0, 0, 0), (0.35, 0.3, 0.25, 1)))
    flat.append(_box_element("collision", (pad_size_flat[0], back, pad_size_flat[2]),
                             (0, gripper.flat_pad_thickness_m / 2 - back / 2, 0)))
    robot.append(_fixed_joint("flat_pad_joint", "panda_rightfinger", FLAT_PAD_LINK,
                              (0, -gripper.flat_pad_thickness_m / 2, tcp_z_in_finger)))

    cam = ET.SubElement(robot, "link", name=CAMERA_LINK)
    cam.append(_inertial(0.01))
    cam.append(_box_element("visual", (0.01, 0.01, 0.01), (0, 0, -0.008), (0.1, 0.1, 0.1, 1)))
    T_hand_C = np.eye(4)
    T_hand_C[2, 3] = HAND_TO_TCP_Z_M
    T_hand_C = T_hand_C @ T_G_C
    rpy = Rotation.from_matrix(T_hand_C[:3, :3]).as_euler("xyz")
    robot.append(_fixed_joint("wrist_camera_joint", "panda_hand", CAMERA_LINK, T_hand_C[:3, 3], rpy))

    data = ET.tostring(tree.getroot())  # the bytes tree.write gave before
    path = os.path.join(_process_dir(), f"panda_{hashlib.sha256(data).hexdigest()[:16]}.urdf")
    if not os.path.exists(path):  # one file per distinct URDF and process: every cell of a run reuses it
        tmp = path + ".tmp"
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    return path


_DIR: list = []  # this process's folder of URDFs (made on first use)


def _process_dir() -> str:
    """This process's folder for the URDFs in the system temp folder (``vtinsert_panda_<pid>_*``), removed with
    its files when the process exits (atexit: a normal exit, an exception, Ctrl-C or a handled SIGTERM)."""
    if not _DIR or _DIR[0][0] != os.getpid() or not os.path.isdir(_DIR[0][1]):  # a forked child makes its own
        d = tempfile.mkdtemp(prefix=f"vtinsert_panda_{os.getpid()}_")
        _DIR[:] = [(os.getpid(), d)]
        atexit.register(_remove_dir, os.getpid(), d)
    return _DIR[0][1]


def _remove_dir(pid: int, d: str) -> None:
    if os.getpid() == pid:  # never a parent's folder from a forked child
        shutil.rmtree(d, ignore_errors=True)
