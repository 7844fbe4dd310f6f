"""Symbolic forward kinematics for excitation design: link poses, collision spheres, tool point.

Poses come from the same joint description as the dynamics (:func:`ident.dynamics.newton_euler.link_pose`),
as functions of the free coordinates (:attr:`ident.models.robot.Robot.free_names`: the actuated joints,
and for a mechanism with loops the passive joints the loops determine, solved numerically by the
caller), linearly coupled joints resolved. Collision shapes are capsules
in link frames; each is covered by a chain of spheres (spacing ``s``, radius
``sqrt(r² + (s/2)²)`` so the chain contains the capsule), which makes every clearance a smooth
function of the joint positions. Links without shapes get capsules from their origin to each
child's origin (to the tool point, and to the points where loops close on them) with
:data:`DEFAULT_RADIUS`; the design reports this. Massless links without shapes (virtual links,
e.g. between a platform's pose coordinates) are not covered.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import tree_frames
from ident.models.robot import Capsule, Robot, Tool

#: Radius of the capsules assumed for links without collision shapes, m.
DEFAULT_RADIUS = 0.06
#: Largest spacing between the spheres covering a capsule, as a fraction of its radius.
_SPACING = 1.0


@dataclass(frozen=True)
class Spheres:
    """Collision spheres: per sphere the link index, centre in the link frame and radius."""

    link: tuple[int, ...]
    center: NDArray[np.float64]
    radius: NDArray[np.float64]
    defaulted: tuple[str, ...]


def link_frames(robot: Robot, q: cs.SX) -> list[tuple[cs.SX, cs.SX]]:
    """Rotation and origin of every link frame in the base frame, from the free coordinates ``q``
    (linearly coupled joints resolved; the tree's poses are :func:`ident.dynamics.closure.tree_frames`)."""
    g, c = robot.coupling_matrix
    return tree_frames(robot, cs.mtimes(cs.SX(g), q) + cs.SX(c))


def _cover(capsule: Capsule) -> list[tuple[NDArray[np.float64], float]]:
    a, b = np.asarray(capsule.a), np.asarray(capsule.b)
    length = float(np.linalg.norm(b - a))
    n = max(1, int(np.ceil(length / (_SPACING * capsule.radius)))) if length > 0 else 0
    if n == 0:
        return [(a, capsule.radius)]
    spacing = length / n
    radius = float(np.hypot(capsule.radius, spacing / 2))
    return [(a + (b - a) * (i / n), radius) for i in range(n + 1)]


def tool_point(robot: Robot) -> Tool:
    """The point whose speed ``--tool-speed`` limits: the model's ``tool``; by default the
    platform's origin for a model written as a platform and legs, otherwise the origin of the
    link farthest from the base (:attr:`ident.models.robot.Robot.tool_point`)."""
    if robot.tool is None and robot.platform:
        return Tool(robot.joint_names.index(robot.platform[-1]))
    return robot.tool_point


def collision_spheres(robot: Robot) -> Spheres:
    """Spheres covering every moving link's shapes (or default capsules, see module docstring;
    the points where loops close on a link are ends of its default capsules too, and massless
    links without shapes, such as those between a platform's pose coordinates, get none)."""
    links, centers, radii, defaulted = [], [], [], []
    tool = tool_point(robot)
    for k, joint in enumerate(robot.joints):
        shapes = list(joint.shapes)
        if not shapes and joint.massless:
            continue
        if not shapes:
            ends = [j.translation for j in robot.joints if j.parent == k]
            ends += [f.translation for loop in robot.loops for f in (loop.a, loop.b) if f.joint == k]
            if tool.joint == k and np.linalg.norm(tool.point) > 0:
                ends.append(np.asarray(tool.point))
            shapes = [Capsule((0.0, 0.0, 0.0), tuple(map(float, e)), DEFAULT_RADIUS) for e in ends]  # type: ignore[misc]
            shapes = shapes or [Capsule((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), DEFAULT_RADIUS)]
            defaulted.append(joint.name)
        for cap in shapes:
            for center, radius in _cover(cap):
                links.append(k)
                centers.append(center)
                radii.append(radius)
    return Spheres(tuple(links), np.array(centers), np.array(radii), tuple(defaulted))


def kinematics_function(robot: Robot, spheres: Spheres) -> cs.Function:
    """``Function(q, dq) -> [centres (3, n_spheres), tool position (3,), tool speed (1,)]`` of the
    free coordinates and their velocities."""
    n = len(robot.free_names)
    q, dq = cs.SX.sym("q", n), cs.SX.sym("dq", n)
    frames = link_frames(robot, q)
    cols = [frames[k][1] + cs.mtimes(frames[k][0], cs.SX(c)) for k, c in zip(spheres.link, spheres.center)]
    tool = tool_point(robot)
    rot, pos = frames[tool.joint]
    p_tool = pos + cs.mtimes(rot, cs.SX(np.asarray(tool.point)))
    v_tool = cs.jtimes(p_tool, q, dq)
    speed = cs.sqrt(cs.sumsqr(v_tool) + 1e-12)
    return cs.Function("kin", [q, dq], [cs.horzcat(*cols), p_tool, speed], ["q", "dq"], ["centers", "tool", "speed"])
