"""The identified model as MuJoCo MJCF: ``ident export --mjcf``.

Unlike a URDF, MJCF describes closed chains, rotor inertia and friction, so every model ident
builds (MDH YAML, URDF, platform and legs) is written from the model itself, not edited into a
file. :func:`export_mjcf` writes a physically consistent fit (:func:`ident.use.export.check_physical`
has accepted it) as:

* one ``<body>`` per link that carries a body, named after its URDF link when the model has one
  (``links``), else after its joint; its pose is the joint's pre-motion frame, so the MuJoCo body
  frame is ident's link frame; ``<inertial>`` holds the identified mass, centre of mass and the
  inertia about it (``fullinertia``, the tensor's elements, link axes);
* a massless link (``massless:`` in a model file, e.g. between a platform's coordinates or the
  two axes of a universal joint) is no MuJoCo body (MuJoCo refuses moving bodies without mass):
  its joint goes into the body of its only child link, placed and oriented in that body's frame
  (MuJoCo applies a body's joints one after the other, each in the frame the previous ones
  moved), which gives the same motion;
* each joint as ``hinge``/``slide`` with its name, axis and range, and the identified drive
  terms MuJoCo has a field for: rotor inertia ``Ia`` as ``armature`` (MuJoCo adds ``armature·q̈``
  at the joint: a rotor inertia reflected to the joint, ident's ``Ia``), viscous ``Fv`` as
  ``damping`` (passive force ``−damping·q̇``), Coulomb ``Fc`` as ``frictionloss`` and a spring
  ``K·(q − rest)`` as ``stiffness``/``springref``. ``frictionloss`` is MuJoCo's constraint-based
  dry friction: it equals ``Fc·sign(q̇)`` wherever the friction constraint saturates, i.e.
  except within the solver's regularisation band around ``q̇ = 0`` (``docs/commands/export.md``);
* terms MuJoCo has no joint field for (asymmetric Coulomb, torque offset, gravity compensator)
  are comments inside the joint; the docs say how to add them as applied forces;
* loop closures as equalities between two sites at the closure frames: ``point`` as
  ``<connect>``, ``frame`` as ``<weld>``; a ``planar`` closure as ``<connect>`` when its third
  (out-of-plane) equation is zero and stays zero to first order at the reference configuration
  (a planar mechanism), else refused; ``revolute`` closures are refused;
* a linear coupling to one joint (URDF ``<mimic>``, ``coupled:`` with one reference) as
  ``<equality><joint polycoef="offset c 0 0 0">`` (``q = c·q_ref + offset``; MuJoCo measures both
  from ``qpos0``, here 0); couplings to several joints are refused;
* one ``<motor>`` (gear 1, control = joint torque in N·m or N, range = the torque limit) per
  actuated joint; passive joints have none;
* a ``home`` key: every joint at the reference configuration (passive joints closed by ident's
  solver), at rest, so that ``mj_resetDataKeyframe`` starts a closed chain closed (MuJoCo's
  ``qpos0``, all zeros, leaves its loops open);
* stiff equality constraints as the file's default (:data:`EQUALITY_SOLIMP`,
  :data:`EQUALITY_SOLREF`) and the time step they were chosen for (:data:`TIMESTEP`).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import loop_residual, tree_frames
from ident.dynamics.regressor import Regressor, column_kind
from ident.models.robot import Joint, LoopFrame, Robot
from ident.models.spatial import INERTIAL_NAMES, inertia_matrix, skew
from ident.models.urdf_edit import locate
from ident.use.export import ExportError, StandardParameters, body_parameters, xml_number

#: A planar closure is written as a point closure when its out-of-plane gap (m) and that gap's
#: derivatives (m/rad, m/m) at the reference configuration are below this.
PLANAR_TOLERANCE = 1e-9
#: MuJoCo refuses inertias without positive principal moments and principal moments that break
#: the triangle inequality; second moments of the mass about the COM (``Σ``) are raised to at
#: least this share of the body's largest (a relative change of the inertia of this order).
SIGMA_FLOOR = 1e-9
#: Softness of the equality constraints (loops, couplings) written as the file's default, and the
#: time step it was chosen for (``bench/mjcf_softness.py``, docs/commands/export.md "Stiff loops"):
#: ``solimp`` impedance d (the same at every violation, so ``width`` does not matter) and
#: ``solref`` time constant and damping ratio. MuJoCo's default (d = 0.9, 0.02 s) lets a motor's
#: acceleration of a closed chain be off by 5-110 %; the error scales with (1 − d)/d.
EQUALITY_SOLIMP = (0.9999, 0.9999, 0.001)
EQUALITY_SOLREF = (0.004, 1.0)
TIMESTEP = 0.002
#: Joint fields for identified drive terms.
_FIELDS = {"Ia": "armature", "Fv": "damping", "Fc": "frictionloss", "K": "stiffness"}
_UNEXPRESSED = {"Fcp": "Coulomb friction for dq > 0 (MuJoCo's frictionloss is symmetric)",
                "Fcn": "Coulomb friction for dq < 0 (MuJoCo's frictionloss is symmetric)",
                "Fo": "constant torque offset (no joint field; add it to qfrc_applied)",
                "Mcomp": "gravity compensator mass (a force Mcomp·(g·axis); add it to qfrc_applied)"}
_Pose = tuple[NDArray[np.float64], NDArray[np.float64]]


def _vec(values: NDArray[np.float64]) -> str:
    return " ".join(xml_number(v) for v in values)


def _compose(a: _Pose, b: _Pose) -> _Pose:
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def _inverse(a: _Pose) -> _Pose:
    return a[0].T, -a[0].T @ a[1]


def _place(element: ET.Element, pose: _Pose) -> None:
    """``pos`` and ``xyaxes`` (the frame's x and y axes in the parent's) of a pose, when not the identity."""
    rot, pos = pose
    if np.any(pos != 0):
        element.set("pos", _vec(pos))
    if np.any(rot != np.eye(3)):
        element.set("xyaxes", _vec(np.concatenate([rot[:, 0], rot[:, 1]])))


def _carriers(robot: Robot) -> list[int]:
    """For every joint, the index of the joint whose MuJoCo body it moves (itself unless massless)."""
    children: dict[int, list[int]] = {}
    for k, joint in enumerate(robot.joints):
        children.setdefault(joint.parent, []).append(k)
    carrier = list(range(len(robot.joints)))
    for k in reversed(range(len(robot.joints))):
        if robot.joints[k].massless:
            below = children.get(k, [])
            if len(below) != 1:
                raise ExportError(f"{robot.source or robot.name}: massless link of joint '{robot.joints[k].name}' has "
                                  f"{len(below)} child links; MuJoCo needs mass in every moving body, so a massless "
                                  "link must have exactly one child to merge with")
            carrier[k] = carrier[below[0]]
    return carrier


def _in_body(robot: Robot, carrier: list[int], k: int) -> _Pose:
    """The pose of joint ``k``'s link frame (at its own zero) in its carrier's body frame at zero."""
    pose: _Pose = (np.eye(3), np.zeros(3))
    at = carrier[k]
    while at != k:  # the pre-motion frames from link k down to the carrier
        joint = robot.joints[at]
        pose = _compose((joint.rotation, joint.translation), pose)
        at = joint.parent
    return _inverse(pose)


def _body_pose(robot: Robot, carrier: list[int], k: int) -> _Pose:
    """A carrier body's pose in its parent body: the pre-motion frames from its first massless joint on."""
    pose: _Pose = (np.eye(3), np.zeros(3))
    at = k
    while True:
        joint = robot.joints[at]
        pose = _compose((joint.rotation, joint.translation), pose)
        if joint.parent < 0 or carrier[joint.parent] != k:
            return pose
        at = joint.parent


def _inertial(params: NDArray[np.float64], joint: str) -> tuple[ET.Element, float]:
    """``<inertial>`` of a body's standard parameters (about the link origin) and the relative
    change :data:`SIGMA_FLOOR` made to its inertia."""
    mass = float(params[9])
    if not mass > 0:
        raise ExportError(f"the body of joint '{joint}' has mass {mass:.3g} kg; MuJoCo needs a positive mass in every "
                          "moving body (fit with mass bounds, or mark the link massless in the model file)")
    com = params[6:9] / mass
    i_com = inertia_matrix(params) + mass * skew(com) @ skew(com)
    sigma = 0.5 * np.trace(i_com) * np.eye(3) - i_com
    values, vectors = np.linalg.eigh(sigma)
    floor = SIGMA_FLOOR * max(float(values[-1]), 0.0)
    change = 0.0
    if values[0] < floor:
        if not floor > 0:
            raise ExportError(f"the body of joint '{joint}' is a point mass (no inertia about its centre of mass); "
                              "MuJoCo needs positive principal moments of inertia")
        raised = vectors @ np.diag(np.maximum(values, floor)) @ vectors.T
        new = np.trace(raised) * np.eye(3) - raised
        change = float(np.abs(new - i_com).max() / np.abs(i_com).max())
        i_com = new
    full = [i_com[0, 0], i_com[1, 1], i_com[2, 2], i_com[0, 1], i_com[0, 2], i_com[1, 2]]
    element = ET.Element("inertial", {"pos": _vec(com), "mass": xml_number(mass), "fullinertia": _vec(np.array(full))})
    return element, change


def _joint(joint: Joint, pose: _Pose, terms: dict[str, tuple[str, float, str]]) -> list[ET.Element]:
    """A joint element (pose: its link frame in the body's frame) and comments of terms without a field."""
    rot, pos = pose
    element = ET.Element("joint", {"name": joint.name, "type": "hinge" if joint.type == "revolute" else "slide",
                                   "axis": _vec(rot @ joint.axis)})
    if np.any(pos != 0):
        element.set("pos", _vec(pos))
    if joint.limits.position is not None:
        element.set("range", _vec(np.array(joint.limits.position)))
    for kind, (_, value, _) in terms.items():
        if kind in _FIELDS:
            element.set(_FIELDS[kind], xml_number(value))
    if "K" in terms and joint.spring is not None:
        element.set("springref", xml_number(joint.spring.rest))
    notes = [ET.Comment(f" ident: {name} = {xml_number(value)} {unit}: {_UNEXPRESSED.get(kind, 'no MuJoCo joint field')} ")
             for kind, (name, value, unit) in terms.items() if kind not in _FIELDS]
    return [element, *notes]


def _planar_is_point(robot: Robot, regressor: Regressor, index: int) -> bool:
    """Whether a planar closure's out-of-plane gap is zero, with its derivatives, at the reference configuration."""
    assert regressor.loops is not None
    loop = dataclasses.replace(robot.loops[index], kind="point")
    gc, c = robot.coupling_matrix
    q = cs.SX.sym("q", gc.shape[1])  # the free coordinates
    gap = loop_residual(loop, tree_frames(robot, cs.mtimes(cs.DM(gc), q) + cs.DM(c)))[2]
    value, slope = cs.Function("gap", [q], [gap, cs.jacobian(gap, q)])(regressor.loops.home)
    return abs(float(value)) <= PLANAR_TOLERANCE and float(np.abs(np.asarray(slope)).max()) <= PLANAR_TOLERANCE


def export_mjcf(robot: Robot, regressor: Regressor, standard: StandardParameters, provenance: str,
                links: Mapping[str, str] | None = None) -> tuple[bytes, dict[str, float]]:
    """The fit as an MJCF model (see the module notes).

    Parameters
    ----------
    robot, regressor
        The fit's model.
    standard
        Its consistent standard parameters (checked with :func:`ident.use.export.check_physical`).
    provenance
        Where the parameters come from, for the comment at the top.
    links
        Body name per joint (the URDF child link); joints not in it name their body.

    Returns
    -------
    bytes, dict
        The MJCF document, and per body whose inertia was moved off MuJoCo's boundary
        (:data:`SIGMA_FLOOR`) the relative change.

    Raises
    ------
    ExportError
        Couplings to several joints, revolute closures, a planar closure of a non-planar mechanism, a
        massless link with other than one child, a body without mass or inertia.
    """
    where = robot.source or robot.name
    coupled = [j.name for j in robot.joints if j.coupling is not None and len(j.coupling.coefficients) != 1]
    if coupled:
        raise ExportError(f"{where}: joints {coupled} follow several joints; MuJoCo's joint equality couples a joint to "
                          "one other, so the MJCF export supports couplings q = c·q_ref + offset only")
    carrier = _carriers(robot)
    bodies = body_parameters(regressor, standard)
    links = dict(links or {})
    name = {k: links.get(j.name, j.name) for k, j in enumerate(robot.joints)}
    root = ET.Element("mujoco", {"model": robot.name})
    root.append(ET.Comment(f" ident export: bodies, joint dynamics and loop closures identified by {provenance} "))
    ET.SubElement(root, "compiler", {"angle": "radian", "autolimits": "true"})
    ET.SubElement(root, "option", {"gravity": _vec(np.asarray(robot.gravity, dtype=float)), "timestep": xml_number(TIMESTEP)})
    if robot.loops or any(j.coupling is not None for j in robot.joints):
        default = ET.SubElement(root, "default")
        default.append(ET.Comment(
            f" ident: stiff equality constraints (MuJoCo's default solimp 0.9 would let the loops give way by "
            f"(1 - d)/d = 11 %: motor accelerations off by 5 % (five-bar) to 110 % (hexapod)); time constant "
            f"{xml_number(EQUALITY_SOLREF[0])} s = {EQUALITY_SOLREF[0] / TIMESTEP:g} time steps, stable with Euler and "
            "implicitfast on every closed-chain dataset (docs/commands/export.md); edit to soften "))
        ET.SubElement(default, "equality", {"solimp": _vec(np.array(EQUALITY_SOLIMP)),
                                            "solref": _vec(np.array(EQUALITY_SOLREF))})
    world = ET.SubElement(root, "worldbody")
    elements: dict[int, ET.Element] = {}
    changes: dict[str, float] = {}
    for k, joint in enumerate(robot.joints):
        if carrier[k] != k:
            continue
        first = k
        while robot.joints[first].parent >= 0 and carrier[robot.joints[first].parent] == k:
            first = robot.joints[first].parent
        parent = robot.joints[first].parent
        body = ET.SubElement(elements[carrier[parent]] if parent >= 0 else world, "body", {"name": name[k]})
        _place(body, _body_pose(robot, carrier, k))
        elements[k] = body
        inertial, change = _inertial(bodies[joint.name], joint.name)
        body.append(inertial)
        if change:
            changes[name[k]] = change
            body.append(ET.Comment(f" ident: second moments about the COM raised to {SIGMA_FLOOR:g} of the largest "
                                   f"for MuJoCo (inertia changed by {change:.2g} relative) "))
    for k, joint in enumerate(robot.joints):  # a body's joints in chain order: massless ones first
        terms = {column_kind(c.name): (c.name, standard.value(c.name), c.unit) for c in regressor.columns
                 if c.joint == joint.name and column_kind(c.name) not in INERTIAL_NAMES}
        body = elements[carrier[k]]
        at = next((i for i, e in enumerate(body) if e.tag != "joint" and not callable(e.tag)), len(body))
        for offset, element in enumerate(_joint(joint, _in_body(robot, carrier, k), terms)):
            body.insert(at + offset, element)
    equality = ET.Element("equality")
    for index, loop in enumerate(robot.loops):
        if loop.kind == "revolute" or (loop.kind == "planar" and not _planar_is_point(robot, regressor, index)):
            raise ExportError(f"{where}: loop '{loop.name}' ({loop.kind}) has no MuJoCo equality; the MJCF export "
                              "writes point (and planar mechanisms'), and frame closures")
        sites = [_site(world if frame.joint < 0 else elements[carrier[frame.joint]], robot, carrier, frame,
                       f"{loop.name}_{side}") for side, frame in (("a", loop.a), ("b", loop.b))]
        ET.SubElement(equality, "weld" if loop.kind == "frame" else "connect",
                      {"name": loop.name, "site1": sites[0], "site2": sites[1]})
    for joint in robot.joints:
        if joint.coupling is not None:
            ((ref, coefficient),) = joint.coupling.coefficients.items()
            label = joint.name if joint.name not in {loop.name for loop in robot.loops} else f"{joint.name}_coupling"
            ET.SubElement(equality, "joint", {"name": label, "joint1": joint.name, "joint2": ref,
                                              "polycoef": _vec(np.array([joint.coupling.offset, coefficient, 0, 0, 0]))})
    if len(equality):
        root.append(equality)
    actuator = ET.SubElement(root, "actuator")
    for joint in robot.actuated_joints:
        motor = ET.SubElement(actuator, "motor", {"name": joint.name, "joint": joint.name, "gear": "1"})
        if joint.limits.torque is not None:
            motor.set("ctrlrange", _vec(np.array([-joint.limits.torque, joint.limits.torque])))
    _keyframe(root, world, robot, regressor)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode").encode() + b"\n", changes


def _keyframe(root: ET.Element, world: ET.Element, robot: Robot, regressor: Regressor) -> None:
    """``<keyframe><key name="home">``: every joint at the model's reference configuration (a
    closed chain's loops closed by ident's solver, :attr:`ident.dynamics.closure.LoopSystem.home`;
    couplings applied), at rest, in MuJoCo's ``qpos`` order. MuJoCo numbers bodies depth-first in
    document order and a body's joints in their order; every joint here is a hinge or a slide (one
    coordinate), so the document order of the joint elements is the ``qpos`` order."""
    gc, c = robot.coupling_matrix
    free = regressor.loops.home if regressor.loops is not None else np.array([j.home for j in robot.joints if j.free])
    home = dict(zip(robot.joint_names, gc @ free + c))
    order = [element.get("name") for element in world.iter("joint")]
    keyframe = ET.SubElement(root, "keyframe")
    ET.SubElement(keyframe, "key", {"name": "home", "qpos": _vec(np.array([home[n] for n in order])),
                                    "qvel": _vec(np.zeros(len(order)))})


def _site(body: ET.Element, robot: Robot, carrier: list[int], frame: LoopFrame, name: str) -> str:
    """Add a site at a closure frame to its body; its name."""
    pose: _Pose = (frame.rotation, frame.translation)
    if frame.joint >= 0:
        pose = _compose(_in_body(robot, carrier, frame.joint), pose)
    site = ET.SubElement(body, "site", {"name": name})
    _place(site, pose)
    return name


def urdf_links(files: tuple[Path, ...], robot: Robot) -> dict[str, str]:
    """The URDF child link of each of the robot's joints, when the model's files (its model file,
    then the URDF under a YAML file) end with a URDF; else none.

    Raises
    ------
    ModelError
        The URDF cannot be read.
    """
    urdf = files[-1]
    if urdf.suffix.lower() not in (".urdf", ".xml"):
        return {}
    doc = locate(urdf.read_bytes(), str(urdf))
    return {name: doc.joint_links(name)[1] for name in robot.joint_names if name in doc.joints}
