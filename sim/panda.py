"""The Panda as a trajectory optimiser sees it: its kinematic chain and collision spheres,
both read from the URDF and meshes PyBullet loads (pybullet_data's franka_panda, files only:
PyBullet itself is not imported), so the optimiser and the simulator agree on the robot.
`panda_model()` is the robot CHOMP plans for (learners/motion/chomp.py RobotModel).

Spheres: each link's collision mesh is cut into slices along its longest axis (about
SPHERE_SPACING apart); each slice gets the sphere around its centre that holds all of the
slice's vertices. Every vertex of the mesh is then inside a sphere of its link (a test checks
it), so the spheres cover the robot, a little generously.
"""

from __future__ import annotations

import functools
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pybullet_data

from learners.motion.chomp import RobotModel
from learners.motion.kinematics import Chain, Joint
from learners.motion.limits import JointLimits

URDF = "franka_panda/panda.urdf"
ARM_LINKS = tuple(f"panda_link{k}" for k in range(1, 8))
SPHERE_LINKS = (*ARM_LINKS, "panda_hand")  # the fingers ride inside the hand's spheres
GRASP_LINK_NAME = "panda_grasptarget"  # the point between the fingertips
SPHERE_SPACING = 0.06
REST_POSTURE = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])  # a comfortable posture
NEIGHBOURS = 3  # spheres on links this close in the chain may touch
# The arm's limits, in one table, from Franka's datasheet: "Robot and interface
# specifications", Franka Control Interface documentation (Franka Emika Panda; libfranka's
# rate_limiting.h holds the same numbers). The joints' positions (rad) are tighter than the
# URDF's on every joint, their velocities (rad/s) the same; the URDF has no acceleration or
# jerk. The hand's speed is capped lower than the datasheet's 1.7 m/s, by the robot service
# (sim/world.py MAX_HAND_SPEED). Franka's controller refuses motion past any of these.
DATASHEET_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
DATASHEET_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
DATASHEET_VELOCITY = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
DATASHEET_ACCELERATION = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])  # rad/s^2
DATASHEET_JERK = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])  # rad/s^3
# the end effector: translation (m/s, m/s^2, m/s^3) and rotation (rad/s, rad/s^2, rad/s^3)
DATASHEET_HAND_VELOCITY = (1.7, 2.5)
DATASHEET_HAND_ACCELERATION = (13.0, 25.0)
DATASHEET_HAND_JERK = (6500.0, 12500.0)


def _transform(xyz: str, rpy: str) -> np.ndarray:
    x, y, z = (float(v) for v in xyz.split())
    roll, pitch, yaw = (float(v) for v in rpy.split())
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    out = np.eye(4)
    out[:3, :3] = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    out[:3, 3] = (x, y, z)
    return out


def _urdf() -> ET.Element:
    return ET.parse(os.path.join(pybullet_data.getDataPath(), URDF)).getroot()


@functools.cache
def panda_chain() -> Chain:
    """Base (panda_link0) to the grasp point: 7 revolute joints and the fixed ones after,
    each within the URDF's limits narrowed to the datasheet's (as the world's joints are:
    what the arm's model plans and plays, the robot then takes)."""
    joints = {j.find("child").get("link"): j for j in _urdf().findall("joint")}
    order, link = [], GRASP_LINK_NAME
    while link in joints:
        order.append(joints[link])
        link = joints[link].find("parent").get("link")
    chain = []
    for element in reversed(order):
        origin = element.find("origin")
        transform = _transform(origin.get("xyz", "0 0 0"), origin.get("rpy", "0 0 0"))
        child = element.find("child").get("link")
        if element.get("type") == "revolute":
            axis = np.array([float(v) for v in element.find("axis").get("xyz").split()])
            limit, index = element.find("limit"), sum(j.axis is not None for j in chain)
            chain.append(
                Joint(
                    element.get("name"),
                    child,
                    transform,
                    axis / np.linalg.norm(axis),
                    max(float(limit.get("lower")), float(DATASHEET_LOWER[index])),
                    min(float(limit.get("upper")), float(DATASHEET_UPPER[index])),
                )
            )
        else:
            chain.append(Joint(element.get("name"), child, transform))
    return Chain(chain)


@functools.cache
def panda_limits() -> JointLimits:
    """The arm's seven joints' limits: the URDF's narrowed to the datasheet's, with the
    datasheet's acceleration and jerk (what the world's rate limiter holds, and what motion
    made before it is played is checked against)."""
    revolute = [j for j in _urdf().findall("joint") if j.get("type") == "revolute"]
    limits = [j.find("limit") for j in revolute[: len(DATASHEET_LOWER)]]
    return JointLimits(
        lower=np.maximum([float(x.get("lower")) for x in limits], DATASHEET_LOWER),
        upper=np.minimum([float(x.get("upper")) for x in limits], DATASHEET_UPPER),
        velocity=np.minimum([float(x.get("velocity")) for x in limits], DATASHEET_VELOCITY),
        acceleration=DATASHEET_ACCELERATION.copy(),
        jerk=DATASHEET_JERK.copy(),
    )


def _mesh_vertices(link: str) -> np.ndarray:
    element = next(e for e in _urdf().findall("link") if e.get("name") == link)
    filename = element.find("collision/geometry/mesh").get("filename")
    path = os.path.join(
        pybullet_data.getDataPath(), "franka_panda", filename.replace("package://", "")
    )
    with open(path) as f:
        rows = [line.split()[1:4] for line in f if line.startswith("v ")]
    return np.array(rows, dtype=float)


@dataclass(frozen=True)
class Spheres:
    """Collision spheres: the link index (in panda_chain().links) each rides on, its centre
    in that link's frame, its radius."""

    links: np.ndarray
    centers: np.ndarray
    radii: np.ndarray

    def __len__(self) -> int:
        return len(self.radii)


def fit_spheres(vertices: np.ndarray, spacing: float = SPHERE_SPACING):
    """Centres and radii of spheres covering a vertex cloud, in slices along its long axis."""
    middle = vertices.mean(axis=0)
    _, _, axes = np.linalg.svd(vertices - middle, full_matrices=False)
    along = (vertices - middle) @ axes[0]
    count = max(1, int(np.ceil((along.max() - along.min()) / spacing)))
    edges = np.linspace(along.min(), along.max(), count + 1)
    slot = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, count - 1)
    centers, radii = [], []
    for k in range(count):
        members = vertices[slot == k]
        if len(members) == 0:
            continue
        center = 0.5 * (members.min(axis=0) + members.max(axis=0))
        centers.append(center)
        radii.append(float(np.linalg.norm(members - center, axis=1).max()))
    return np.array(centers), np.array(radii)


@functools.cache
def panda_spheres(spacing: float = SPHERE_SPACING) -> Spheres:
    chain = panda_chain()
    links, centers, radii = [], [], []
    for link in SPHERE_LINKS:
        c, r = fit_spheres(_mesh_vertices(link), spacing)
        links += [chain.link(link)] * len(r)
        centers.append(c)
        radii.append(r)
    return Spheres(np.array(links), np.vstack(centers), np.concatenate(radii))


@functools.cache
def panda_model() -> RobotModel:
    """The Panda's chain and spheres, and the sphere pairs that must keep apart: on links
    more than NEIGHBOURS apart and clear of each other in the rest posture (the spheres are
    generous, so some pairs of a folded wrist always overlap; those are left out)."""
    chain = panda_chain()
    spheres = panda_spheres()
    points, _ = chain.points(REST_POSTURE[None], spheres.links, spheres.centers, jacobians=False)
    pairs = []
    for a in range(len(spheres)):
        for b in range(a + 1, len(spheres)):
            if abs(int(spheres.links[a]) - int(spheres.links[b])) <= NEIGHBOURS:
                continue
            gap = np.linalg.norm(points[0, a] - points[0, b]) - spheres.radii[a] - spheres.radii[b]
            if gap > 0:
                pairs.append((a, b))
    return RobotModel(
        chain,
        spheres.links,
        spheres.centers,
        spheres.radii,
        np.array(pairs, dtype=int).reshape(-1, 2),
        chain.link(GRASP_LINK_NAME),
    )
