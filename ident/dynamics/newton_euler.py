"""Symbolic Newton–Euler derivation of the joint-torque regressor (CasADi SX).

This is the one derivation of the dynamics in the toolkit: the same expression graph is
compiled for batched numeric evaluation (:mod:`ident.runtime.compiled`) and embedded in CasADi
problems that need exact derivatives (excitation design).

For link ``k`` with standard parameters ``phi_k`` (Khalil order), the Newton–Euler wrench
about the link-frame origin, in the link frame, is linear in ``phi_k``::

    f_k = M v̇_k + (ω̇_k× + ω_k×ω_k×) MS_k
    n_k = J_k ω̇_k + ω_k × J_k ω_k + MS_k × v̇_k

with ``v̇_k`` the acceleration of the origin including gravity (``v̇_0 = -g``). Propagating
the 6x10 block of each link towards the base and projecting on the joint axes gives the
regressor columns of that link (Khalil & Dombre, *Modeling, Identification and Control of
Robots*, ch. 9; the book chapter on uniform model-based control of serial and parallel
industrial robots, section 2). Instead of moving each 6x10 block up the chain, each
ancestor joint's axis is carried down to the link as a screw, which needs fewer operations.
"""

from __future__ import annotations

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.models.robot import Joint, Robot


def _cross(a: cs.SX, b: cs.SX) -> cs.SX:
    return cs.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _skew(v: cs.SX) -> cs.SX:
    return cs.vertcat(
        cs.horzcat(0, -v[2], v[1]),
        cs.horzcat(v[2], 0, -v[0]),
        cs.horzcat(-v[1], v[0], 0),
    )


def _motion_rotation(axis: NDArray[np.float64], angle: cs.SX) -> cs.SX:
    """Rotation by a symbolic angle about a numeric unit axis, sparse for coordinate axes."""
    c, s = cs.cos(angle), cs.sin(angle)
    k = np.flatnonzero(axis)
    if len(k) == 1:  # ±x, ±y or ±z: write the matrix directly so the graph stays small
        i = int(k[0])
        sign = float(np.sign(axis[i]))
        j, l = (i + 1) % 3, (i + 2) % 3
        rot = cs.SX.eye(3)
        rot[j, j], rot[l, l] = c, c
        rot[j, l], rot[l, j] = -sign * s, sign * s
        return rot
    kx = cs.SX(_skew_numeric(axis))
    return cs.SX.eye(3) + s * kx + (1 - c) * cs.mtimes(kx, kx)


def _skew_numeric(v: NDArray[np.float64]) -> NDArray[np.float64]:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _inertia_operator(w: cs.SX) -> cs.SX:
    """``L(w)`` with ``J @ w == L(w) @ [XX, XY, XZ, YY, YZ, ZZ]``."""
    z = cs.SX(0)
    return cs.vertcat(
        cs.horzcat(w[0], w[1], w[2], z, z, z),
        cs.horzcat(z, w[0], z, w[1], w[2], z),
        cs.horzcat(z, z, w[0], z, w[1], w[2]),
    )


def link_pose(joint: Joint, q: cs.SX) -> tuple[cs.SX, cs.SX]:
    """Rotation and origin of the link frame in the antecedent frame."""
    fixed_rot = cs.SX(joint.rotation)
    fixed_pos = cs.SX(joint.translation)
    if joint.type == "revolute":
        return cs.mtimes(fixed_rot, _motion_rotation(joint.axis, q)), fixed_pos
    return fixed_rot, fixed_pos + cs.mtimes(fixed_rot, cs.SX(joint.axis)) * q


def rigid_body_regressor(robot: Robot, q: cs.SX, dq: cs.SX, ddq: cs.SX) -> cs.SX:
    """Regressor of the rigid-body dynamics in all joint coordinates.

    Parameters
    ----------
    robot
        The model.
    q, dq, ddq
        Column vectors of every moving joint's position, velocity and acceleration.

    Returns
    -------
    casadi.SX
        ``(n_joints, 10 * n_joints)`` matrix; columns are link 1's ten standard parameters,
        then link 2's, and so on.
    """
    n = len(robot.joints)
    omega, domega, accel, poses = [], [], [], []
    for k, joint in enumerate(robot.joints):
        rot, pos = link_pose(joint, q[k])
        if joint.parent < 0:
            w_p, dw_p, a_p = cs.SX.zeros(3), cs.SX.zeros(3), cs.SX(-robot.gravity)
        else:
            w_p, dw_p, a_p = omega[joint.parent], domega[joint.parent], accel[joint.parent]
        axis = cs.SX(joint.axis)
        a_origin = a_p + _cross(dw_p, pos) + _cross(w_p, _cross(w_p, pos))
        w_in = cs.mtimes(rot.T, w_p)
        dw_in = cs.mtimes(rot.T, dw_p)
        a_in = cs.mtimes(rot.T, a_origin)
        if joint.type == "revolute":
            w = w_in + axis * dq[k]
            dw = dw_in + axis * ddq[k] + _cross(w_in, axis * dq[k])
            a = a_in
        else:
            w, dw = w_in, dw_in
            a = a_in + 2 * _cross(w, axis * dq[k]) + axis * ddq[k]
        omega.append(w)
        domega.append(dw)
        accel.append(a)
        poses.append((rot, pos))

    # Joint i's torque from link k's wrench (f_k, n_k at O_k, frame k) is u·n_k + w·f_k, with
    # u = axis_i in frame k and w = u × (O_k - O_i) (revolute), or u·f_k (prismatic). (u, w)
    # are carried from frame i down the tree: u_c = R^T u, w_c = R^T (w + u × p).
    y = cs.SX.zeros(n, 10 * n)
    screws: dict[tuple[int, int], tuple[cs.SX, cs.SX]] = {}
    for k in range(n):
        rot, pos = poses[k]
        parent = robot.joints[k].parent
        for i in _ancestors(robot, parent):
            u, w = screws[(i, parent)]
            screws[(i, k)] = (cs.mtimes(rot.T, u), cs.mtimes(rot.T, w + _cross(u, pos)))
        screws[(k, k)] = (cs.SX(robot.joints[k].axis), cs.SX.zeros(3))
        w_k, dw, a = omega[k], domega[k], accel[k]
        sw = _skew(w_k)
        force = cs.horzcat(cs.SX.zeros(3, 6), _skew(dw) + cs.mtimes(sw, sw), a)
        moment = cs.horzcat(
            _inertia_operator(dw) + cs.mtimes(sw, _inertia_operator(w_k)), -_skew(a), cs.SX.zeros(3, 1)
        )
        for i in [k, *_ancestors(robot, parent)]:
            u, w = screws[(i, k)]
            if robot.joints[i].type == "revolute":
                row = cs.mtimes(u.T, moment) + cs.mtimes(w.T, force)
            else:
                row = cs.mtimes(u.T, force)
            y[i, 10 * k : 10 * k + 10] = row
    return y


def _ancestors(robot: Robot, start: int) -> list[int]:
    """``start`` and its antecedents up to the base (empty for the base, -1)."""
    chain = []
    while start >= 0:
        chain.append(start)
        start = robot.joints[start].parent
    return chain
