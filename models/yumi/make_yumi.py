"""Write yumi.urdf: an ABB YuMi (IRB 14000) of primitive shapes, from the numbers of
shared/yumi_facts.md (joint origins, axes and limits of ORU's description, §2-§4; masses
split as in §5; geometry sizes of §8). Run ``python models/yumi/make_yumi.py`` after
changing a number; a test fails when yumi.urdf is out of date.

Inertias are computed from the primitives (capsules as solid cylinders of the capsule's
full length, boxes as solid boxes), so the robot is plausible: 38 kg in all.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

PI = math.pi
HERE = Path(__file__).resolve().parent

# §2: where each arm's joint 1 sits on yumi_body (the two triples are not exact mirrors).
ARM_BASES = {
    "r": ((0.05355, -0.07250, 0.41492), (-0.9795, -0.5682, -2.3155)),
    "l": ((0.05355, 0.07250, 0.41492), (0.9781, -0.5716, 2.3180)),
}
# §3, physical order: (ABB axis, origin in the parent link, rpy, lower, upper, velocity).
ARM_CHAIN = [
    (1, None, None, -2.94088, 2.94088, 3.14159),
    (2, (0.030, 0.0, 0.100), (PI / 2, 0, 0), -2.50455, 0.75922, 3.14159),
    (7, (-0.030, 0.17283, 0.0), (-PI / 2, 0, 0), -2.94088, 2.94088, 3.14159),
    (3, (-0.04188, 0.0, 0.07873), (PI / 2, -PI / 2, 0), -2.15548, 1.39626, 3.14159),
    (4, (0.0405, 0.16461, 0.0), (-PI / 2, 0, 0), -5.06145, 5.06145, 6.98132),
    (5, (-0.027, 0.0, 0.10039), (PI / 2, 0, 0), -1.53589, 2.40855, 6.98132),
    (6, (0.027, 0.029, 0.0), (-PI / 2, 0, 0), -3.99680, 3.99680, 6.98132),
]
FLANGE = ((0.0, 0.0, 0.007), (0.0, 0.0, PI))
LINK_MASSES = [1.2, 1.2, 1.0, 0.9, 0.7, 0.5, 0.3]      # §5, links 1..7 in physical order
LINK_RADII = [0.05, 0.05, 0.05, 0.048, 0.045, 0.04, 0.0315]
# Torques are not published; §3 estimates 25-30 N m (1, 2, 7, 3) and 5-8 N m (4, 5, 6).
EFFORT = {1: 30.0, 2: 30.0, 7: 30.0, 3: 30.0, 4: 8.0, 5: 8.0, 6: 8.0}
GRIPPER_MASS, FINGER_MASS = 0.2, 0.015
FINGER_TRAVEL, FINGER_FORCE, FINGER_SPEED = 0.025, 20.0, 0.025   # §4
TCP_OFFSET = 0.1142                                              # §4, in gripper_*_base
BODY_MASS = 26.0
# §8: body boxes (x range, y range, z range) in yumi_body.
BODY_BOXES = [((-0.36, 0.00), (-0.20, 0.20), (-0.10, 0.10)),
              ((0.00, 0.135), (0.09, 0.19), (-0.015, 0.06)),
              ((0.00, 0.135), (-0.19, -0.09), (-0.015, 0.06)),
              ((-0.36, -0.12), (-0.112, 0.112), (0.10, 0.30)),
              ((-0.36, 0.09), (-0.13, 0.13), (0.30, 0.47))]

GREY, LIGHT, DARK = "0.55 0.57 0.60 1", "0.86 0.87 0.88 1", "0.25 0.26 0.28 1"


def _f(values) -> str:
    return " ".join(f"{v:.6g}" if abs(v) > 1e-12 else "0" for v in values)


def _rotation_to(direction) -> tuple[float, float, float]:
    """rpy that turns +z onto ``direction`` (roll 0)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return 0.0, math.atan2(math.hypot(d[0], d[1]), d[2]), math.atan2(d[1], d[0])


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _cylinder_inertia(mass, radius, length) -> np.ndarray:
    side = mass * (3 * radius ** 2 + length ** 2) / 12
    return np.diag([side, side, mass * radius ** 2 / 2])


def _box_inertia(mass, size) -> np.ndarray:
    x, y, z = size
    return mass / 12 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


def _inertial(mass, com, inertia) -> str:
    i = inertia
    return (f'    <inertial>\n      <origin xyz="{_f(com)}" rpy="0 0 0"/>\n'
            f'      <mass value="{mass:.6g}"/>\n'
            f'      <inertia ixx="{i[0, 0]:.6g}" ixy="{i[0, 1]:.6g}" ixz="{i[0, 2]:.6g}" '
            f'iyy="{i[1, 1]:.6g}" iyz="{i[1, 2]:.6g}" izz="{i[2, 2]:.6g}"/>\n    </inertial>\n')


def _shape(kind, name, xyz, rpy, geometry, colour=None) -> str:
    material = (f'      <material name="{name}_colour"><color rgba="{colour}"/></material>\n'
                if colour else "")
    return (f'    <{kind} name="{name}">\n      <origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>\n'
            f'      <geometry>{geometry}</geometry>\n{material}    </{kind}>\n')


def _link(name, mass, com, inertia, shapes) -> str:
    return f'  <link name="{name}">\n' + _inertial(mass, com, inertia) + "".join(shapes) + "  </link>\n"


def _joint(name, kind, parent, child, xyz, rpy, axis=None, limits=None, damping=None) -> str:
    text = (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n'
            f'    <child link="{child}"/>\n    <origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>\n')
    if axis is not None:
        text += f'    <axis xyz="{_f(axis)}"/>\n'
    if limits is not None:
        lower, upper, effort, velocity = limits
        text += (f'    <limit lower="{lower:.6g}" upper="{upper:.6g}" effort="{effort:.6g}" '
                 f'velocity="{velocity:.6g}"/>\n')
    if damping is not None:
        text += f'    <dynamics damping="{damping}"/>\n'
    return text + "  </joint>\n"


def _transmission(joint) -> str:
    return (f'  <transmission name="{joint}_transmission">\n'
            f'    <type>transmission_interface/SimpleTransmission</type>\n'
            f'    <joint name="{joint}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>\n'
            f'    <actuator name="{joint}_motor"><mechanicalReduction>1</mechanicalReduction></actuator>\n'
            f'  </transmission>\n')


def _body() -> str:
    volumes = [np.prod([hi - lo for lo, hi in box]) for box in BODY_BOXES]
    masses = [BODY_MASS * v / sum(volumes) for v in volumes]
    centres = [np.array([(lo + hi) / 2 for lo, hi in box]) for box in BODY_BOXES]
    com = sum(m * c for m, c in zip(masses, centres)) / BODY_MASS
    inertia = np.zeros((3, 3))
    shapes = []
    for k, (box, m, c) in enumerate(zip(BODY_BOXES, masses, centres)):
        size = [hi - lo for lo, hi in box]
        d = c - com
        inertia += _box_inertia(m, size) + m * (d @ d * np.eye(3) - np.outer(d, d))
        geometry = f'<box size="{_f(size)}"/>'
        shapes.append(_shape("visual", f"body_{k}", c, (0, 0, 0), geometry, LIGHT))
        shapes.append(_shape("collision", f"body_{k}", c, (0, 0, 0), geometry))
    return _link("yumi_body", BODY_MASS, com, inertia, shapes)


def _arm(side: str) -> str:
    text = ""
    parent = "yumi_body"
    origins = [ARM_BASES[side]] + [(xyz, rpy) for _, xyz, rpy, *_ in ARM_CHAIN[1:]] + [FLANGE]
    for k, (axis_number, _, _, lower, upper, velocity) in enumerate(ARM_CHAIN):
        link = f"yumi_link_{k + 1}_{side}"
        segment = np.array(origins[k + 1][0])          # to the next joint (or the flange)
        radius, mass = LINK_RADII[k], LINK_MASSES[k]
        shapes = []
        if k < 6:
            length = float(np.linalg.norm(segment))
            rpy = _rotation_to(segment)
            geometry = f'<capsule radius="{radius}" length="{length:.6g}"/>'
            shapes.append(_shape("visual", f"{link}_tube", segment / 2, rpy, geometry,
                                 GREY if k % 2 else LIGHT))
            # Collision capsules are a little thinner so neighbours two joints apart
            # do not touch in ordinary poses (adjacent links are filtered by the plant).
            shapes.append(_shape("collision", f"{link}_tube", segment / 2, rpy,
                                 f'<capsule radius="{0.8 * radius:.4g}" length="{length:.6g}"/>'))
            rotation = _rpy_matrix(rpy)
            inertia = rotation @ _cylinder_inertia(mass, radius, length + 2 * radius) @ rotation.T
            com = segment / 2
            if k == 0:  # the shoulder housing
                shapes.append(_shape("visual", f"{link}_housing", (0, 0, 0.05), (0, 0, 0),
                                     '<cylinder radius="0.05" length="0.10"/>', LIGHT))
        else:
            geometry = '<cylinder radius="0.0315" length="0.0235"/>'
            shapes.append(_shape("visual", f"{link}_flange", (0, 0, 0.001), (0, 0, 0), geometry, DARK))
            shapes.append(_shape("collision", f"{link}_flange", (0, 0, 0.001), (0, 0, 0), geometry))
            inertia, com = _cylinder_inertia(mass, 0.0315, 0.0235), np.array([0, 0, 0.001])
        text += _link(link, mass, com, inertia, shapes)
        xyz, rpy = origins[k]
        joint = f"yumi_joint_{axis_number}_{side}"
        text += _joint(joint, "revolute", parent, link, xyz, rpy, (0, 0, 1),
                       (lower, upper, EFFORT[axis_number], velocity), damping=0.5)
        text += _transmission(joint)
        parent = link
    text += _gripper(side, parent)
    return text


def _gripper(side: str, flange_link: str) -> str:
    base = f"gripper_{side}_base"
    size, centre = (0.083, 0.069, 0.093), (0, 0, 0.0466)
    geometry = f'<box size="{_f(size)}"/>'
    text = _link(base, GRIPPER_MASS, centre, _box_inertia(GRIPPER_MASS, size),
                 [_shape("visual", f"{base}_body", centre, (0, 0, 0), geometry, DARK),
                  _shape("collision", f"{base}_body", centre, (0, 0, 0), geometry)])
    text += _joint(f"yumi_link_7_{side}_joint", "fixed", flange_link, base, *FLANGE)
    finger_size, finger_centre = (0.0109, 0.0212, 0.0522), (-0.00545, 0.0061, 0.0261)
    for finger, joint, y, yaw in (("finger_r", "joint", -0.0065, 0.0), ("finger_l", "joint_m", 0.0065, PI)):
        link = f"gripper_{side}_{finger}"
        geometry = f'<box size="{_f(finger_size)}"/>'
        text += _link(link, FINGER_MASS, finger_centre, _box_inertia(FINGER_MASS, finger_size),
                      [_shape("visual", f"{link}_pad", finger_centre, (0, 0, 0), geometry, GREY),
                       _shape("collision", f"{link}_pad", finger_centre, (0, 0, 0), geometry)])
        name = f"gripper_{side}_{joint}"
        text += _joint(name, "prismatic", base, link, (0, y, 0.0837), (0, 0, yaw), (-1, 0, 0),
                       (0.0, FINGER_TRAVEL, FINGER_FORCE, FINGER_SPEED), damping=1.0)
        text += _transmission(name)
    text += (f'  <frame name="tcp_{side}" link="{base}" xyz="0 0 {TCP_OFFSET}" rpy="0 0 0"/>\n')
    return text


def _filter_groups(side: str) -> str:
    """Links whose housings interleave on the real robot, so their primitives overlap
    although the metal does not: the shoulder (body, links 1-2) and the wrist (links 5-7
    and the gripper). Like an SRDF's disabled pairs, they do not collide with each other."""
    groups = {"shoulder": ["yumi_body", f"yumi_link_1_{side}", f"yumi_link_2_{side}"],
              "wrist": [f"yumi_link_5_{side}", f"yumi_link_6_{side}", f"yumi_link_7_{side}",
                        f"gripper_{side}_base", f"gripper_{side}_finger_r",
                        f"gripper_{side}_finger_l"]}
    text = ""
    for name, links in groups.items():
        group = f"{side}_{name}"
        text += f'  <drake:collision_filter_group name="{group}">\n'
        text += "".join(f'    <drake:member link="{link}"/>\n' for link in links)
        text += f'    <drake:ignored_collision_filter_group name="{group}"/>\n'
        text += "  </drake:collision_filter_group>\n"
    return text


def urdf() -> str:
    return ('<?xml version="1.0"?>\n'
            "<!-- Generated by models/yumi/make_yumi.py from the numbers in yumi_facts.md;"
            " edit the generator, not this file. -->\n"
            '<robot name="yumi" xmlns:drake="http://drake.mit.edu">\n'
            + _body() + _arm("r") + _arm("l") + _filter_groups("r") + _filter_groups("l")
            + "</robot>\n")


if __name__ == "__main__":
    (HERE / "yumi.urdf").write_text(urdf())
    print(f"wrote {HERE / 'yumi.urdf'}")
