"""URDF of the modelled furniture: a fixed ``body`` link, the moving ``part`` link and one joint.

The joint frame sits on the estimated axis (revolute) or at the part's centre (prismatic) with the
output frame's orientation; joint zero is the most closed observed state; the limits are the observed
range. The part's geometry is its box (visual and collision), placed relative to the joint frame.
Lengths in metres, angles in radians, as URDF requires.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
from scipy.spatial.transform import Rotation


def _fmt(values: np.ndarray | list[float]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def build_urdf(name: str, joint: str, axis_point_mm: np.ndarray, axis_dir: np.ndarray, lower: float,
               upper: float, box_centre_mm: np.ndarray, box_axes: np.ndarray, box_size_mm: np.ndarray,
               frame: str) -> str:
    """URDF text; ``lower``/``upper`` in degrees (revolute) or mm (prismatic)."""
    if joint not in ("revolute", "prismatic"):
        raise ValueError(f"joint must be revolute or prismatic, found {joint!r}")
    robot = ET.Element("robot", name=name)
    robot.append(ET.Comment(f" estimated by headrig's articulated modeler; coordinates in frame {frame!r} "))
    ET.SubElement(robot, "link", name="body")
    part = ET.SubElement(robot, "link", name="part")
    axes = np.asarray(box_axes, float).copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    rpy = Rotation.from_matrix(axes).as_euler("xyz")
    offset_m = (np.asarray(box_centre_mm) - np.asarray(axis_point_mm)) / 1000.0
    for tag in ("visual", "collision"):
        el = ET.SubElement(part, tag)
        ET.SubElement(el, "origin", xyz=_fmt(offset_m), rpy=_fmt(rpy))
        geom = ET.SubElement(el, "geometry")
        ET.SubElement(geom, "box", size=_fmt(np.asarray(box_size_mm) / 1000.0))
    inertial = ET.SubElement(part, "inertial")
    ET.SubElement(inertial, "origin", xyz=_fmt(offset_m), rpy=_fmt(rpy))
    ET.SubElement(inertial, "mass", value="5")
    sx, sy, sz = np.asarray(box_size_mm) / 1000.0
    ET.SubElement(inertial, "inertia", ixx=f"{5 / 12 * (sy ** 2 + sz ** 2):.6g}", ixy="0", ixz="0",
                  iyy=f"{5 / 12 * (sx ** 2 + sz ** 2):.6g}", iyz="0", izz=f"{5 / 12 * (sx ** 2 + sy ** 2):.6g}")
    j = ET.SubElement(robot, "joint", name="part_joint", type=joint)
    ET.SubElement(j, "parent", link="body")
    ET.SubElement(j, "child", link="part")
    ET.SubElement(j, "origin", xyz=_fmt(np.asarray(axis_point_mm) / 1000.0), rpy="0 0 0")
    ET.SubElement(j, "axis", xyz=_fmt(axis_dir))
    if joint == "revolute":
        lo, hi = np.radians(lower), np.radians(upper)
        vel = "1.0"
    else:
        lo, hi = lower / 1000.0, upper / 1000.0
        vel = "0.5"
    ET.SubElement(j, "limit", lower=f"{lo:.6g}", upper=f"{hi:.6g}", effort="50", velocity=vel)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
