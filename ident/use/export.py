"""The identified model as a URDF: ``ident export``.

A physically consistent fit (``ident fit --estimator physical``) records its standard
parameters (``standard_parameters`` of ``ident.fit/1``: every body's ten inertial parameters
about its link-frame origin, then the drive and friction terms). :func:`export_urdf` writes
them into the robot's URDF:

* each moving joint's child link gets the identified body as its ``<inertial>`` (mass, centre
  of mass as the ``<origin xyz>`` with ``rpy="0 0 0"``, inertia tensor about the centre of mass
  in the link's axes, URDF's convention: ``ixy`` is the tensor element ``-∫xy dm``);
* links rigidly attached to it (fixed joints, joints the model locks, moving joints the model
  does not have below it) were identified together with it, as one body: their ``<inertial>``
  is replaced by a comment naming the link that now carries it (bodies rigidly attached to the
  base have no effect on the torques and keep theirs);
* each joint whose friction was identified gets ``<dynamics damping="Fv" friction="Fc"/>``
  (an attribute the fit did not identify keeps its value); terms URDF has no field for (rotor
  inertia as ``armature``, asymmetric Coulomb, offset, spring, compensator, the Stribeck term)
  are written as a comment inside the joint, ``<!-- ident: armature 0.0123 kg·m² (...) -->``.
  URDF has no Stribeck friction: its ``friction`` is the Coulomb level ``Fc``, the excess ``Fst``
  with its speed and exponent goes into the comment and :class:`StribeckNotExportedWarning`
  says that a simulator reading the file leaves it out.

Everything else is copied byte for byte (:mod:`ident.models.urdf_edit`). The URDF must describe the
fit's model: the same moving joints (names, types, parents, pre-motion frames and axes within
1e-9), read with ident's URDF reader; so a model built from that URDF (bare or with a YAML
file over it) always matches, and a modified Denavit–Hartenberg model matches a URDF whose
link frames are its MDH frames (``datasets/kuka_kr15/model.urdf`` from ``model.yaml``). Other
frames are refused; so are mechanisms with loops, which URDF (a tree) cannot describe.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.base import BaseParameters
from ident.defaults import PHYSICAL_TOLERANCE
from ident.errors import IdentWarning, ModelError
from ident.estimation.result import FitResult
from ident.models.robot import Robot
from ident.dynamics.regressor import Regressor, column_kind
from ident.models.spatial import INERTIAL_NAMES, inertia_matrix, pseudo_inertia, skew
from ident.models.urdf import read_urdf
from ident.models.urdf_edit import Document, Element, comment, locate, splice
from ident.use.validate import check_base_names

#: Joint frames of the URDF and of the fit's model must agree within this (m, and rotation entries).
FRAME_TOLERANCE = 1e-9
#: Terms that must not be negative in a physical model.
_NON_NEGATIVE = ("Ia", "Fv", "Fc", "Fcp", "Fcn", "Fst")
_MOVING = ("revolute", "continuous", "prismatic")
#: What each drive term is, for the comment of terms URDF has no field for.
_NOTE = {"Ia": "armature", "Fcp": "coulomb_positive", "Fcn": "coulomb_negative", "Fo": "offset", "K": "spring",
         "Mcomp": "compensator", "Fst": "stribeck"}
_WHY = {"Ia": "identified rotor inertia reflected to the joint; URDF has no field for it",
        "Fcp": "Coulomb friction for dq > 0; URDF friction is symmetric", "Fcn": "Coulomb friction for dq < 0",
        "Fo": "constant torque offset", "K": "spring K·(q − rest)", "Mcomp": "gravity compensator mass",
        "Fst": "Stribeck excess Fs − Fc, friction (Fc + Fst·exp(−|dq/vs|^δ))·sign(dq) with vs {0:g}, δ {1:g}; "
               "URDF has no Stribeck friction, its friction is Fc"}


class StribeckNotExportedWarning(IdentWarning):
    """The exported URDF leaves out a Stribeck term (written as a comment only)."""


class ExportError(ValueError):
    """A fit cannot be exported (no or inconsistent standard parameters), or the URDF does not
    describe the fit's model."""


@dataclass(frozen=True)
class StandardParameters:
    """The ``standard_parameters`` of a physically consistent fit, in regressor column order."""

    names: tuple[str, ...]
    values: NDArray[np.float64]
    nominal: NDArray[np.float64]
    units: tuple[str, ...]

    def value(self, name: str) -> float:
        """The value of one parameter."""
        return float(self.values[self.names.index(name)])


def read_standard_parameters(result: FitResult) -> StandardParameters:
    """The standard parameters a fit records (read by :meth:`ident.estimation.result.FitResult.from_dict`).

    Raises
    ------
    ExportError
        The fit has none (e.g. an OLS or WLS fit).
    """
    if not result.standard_parameters:
        raise ExportError(f"the fit ({result.estimator}) has no standard parameters, only base parameters, which do "
                          "not determine the links' inertials; fit with --estimator physical")
    rows = result.standard_parameters
    return StandardParameters(tuple(r.name for r in rows), np.array([r.value for r in rows]),
                              np.array([r.nominal for r in rows]), tuple(r.unit for r in rows))


def check_physical(regressor: Regressor, base: BaseParameters, result: FitResult, standard: StandardParameters,
                   tolerance: float = PHYSICAL_TOLERANCE) -> dict[str, float]:
    """Check that a fit's standard parameters are a physical model of the fit's robot.

    Returns
    -------
    dict
        Per body (joint name), the smallest eigenvalue of its pseudo-inertia relative to its largest.

    Raises
    ------
    ExportError
        Names other than the regressor's columns, values that do not imply the fit's base parameters, a pseudo-inertia that is not positive semidefinite
        within ``tolerance``, or a negative rotor inertia or friction coefficient.
    """
    if standard.names != regressor.names:
        diff = next((f"{a!r} where the model has {b!r}" for a, b in zip(standard.names, regressor.names) if a != b),
                    f"{len(standard.names)} parameters where the model has {len(regressor.names)}")
        raise ExportError(f"standard_parameters do not match the model's parameters ({diff}); export with the model "
                          "the fit was made with")
    check_base_names(base, result, "export")
    implied, recorded = base.beta(standard.values), result.values
    off = np.abs(implied - recorded) > 1e-6 * np.maximum(np.abs(recorded), 1e-6 * np.abs(recorded).max())
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise ExportError(f"standard_parameters imply {base.names[i]} = {implied[i]:.6g}, the fit records "
                          f"{recorded[i]:.6g}: the file mixes two fits or was edited; fit again")
    margins = {}
    bad = []
    for joint, params in body_parameters(regressor, standard).items():
        eig = np.linalg.eigvalsh(pseudo_inertia(params))
        scale = float(np.max(np.abs(eig)))
        margins[joint] = float(eig[0] / scale) if scale > 0 else 0.0
        if margins[joint] < -tolerance:
            bad.append(f"{joint} (smallest pseudo-inertia eigenvalue {eig[0]:.3g}, {margins[joint]:.2g} of the largest)")
    if bad:
        raise ExportError(f"standard parameters not physically consistent: {', '.join(bad)}: no mass distribution has "
                          "them; export needs a fit with --estimator physical")
    for kind in _NON_NEGATIVE:
        values = {n: v for n, v in zip(standard.names, standard.values) if column_kind(n) == kind}
        scale = max((abs(v) for v in values.values()), default=0.0) or 1.0
        negative = [f"{n} = {v:.3g}" for n, v in values.items() if v < -tolerance * scale]
        if negative:
            raise ExportError(f"negative {', '.join(negative)}: not a physical model; fit with --estimator physical")
    return margins


def body_parameters(regressor: Regressor, standard: StandardParameters) -> dict[str, NDArray[np.float64]]:
    """Each body's ten standard parameters (Khalil order), by the name of the joint moving it."""
    value = dict(zip(standard.names, standard.values))
    bodies: dict[str, dict[str, float]] = {}
    for column in regressor.columns:
        for joint in (column.joint, *column.also) if column_kind(column.name) in INERTIAL_NAMES else ():  # also: share:
            bodies.setdefault(joint, {})[column_kind(column.name)] = value[column.name]
    return {joint: np.array([p[n] for n in INERTIAL_NAMES]) for joint, p in bodies.items()}


def export_urdf(robot: Robot, regressor: Regressor, standard: StandardParameters, urdf: str | Path,
                provenance: str) -> bytes:
    """The URDF ``urdf`` with the identified inertials and joint dynamics (see the module notes).

    Parameters
    ----------
    robot, regressor
        The fit's model.
    standard
        Its consistent standard parameters (checked with :func:`check_physical`).
    urdf
        The robot's URDF (its frames must be the model's).
    provenance
        Where the parameters come from, for the comment at the top of the output.

    Raises
    ------
    ExportError
        The model has loops, or the URDF does not describe the model (the message names the
        first joint that differs).
    ModelError
        The URDF cannot be read.
    """
    file = str(urdf)
    if robot.loops:
        raise ExportError(f"{robot.source or robot.name} has loop closures; a URDF describes a tree only, so export "
                          "supports serial, branched and coupled (mimic) models")
    try:
        data = Path(urdf).read_bytes()
    except OSError as exc:
        raise ModelError(f"{file}: cannot read the file ({exc.strerror})") from None
    doc = locate(data, file)
    moving = [n for n, j in doc.joints.items() if j.attributes.get("type") in _MOVING]
    missing = [n for n in robot.joint_names if n not in moving]
    if missing:
        raise ExportError(f"{file} has no moving joint(s) {missing} of the fit's model; its moving joints are "
                          f"{moving}: give the URDF of the robot the fit was made with")
    extra = [n for n in moving if n not in robot.joint_names]
    _check_frames(robot, read_urdf(file, locked=dict.fromkeys(extra, 0.0)), file, extra)
    owner = _link_bodies(doc, set(robot.joint_names))
    bodies = body_parameters(regressor, standard)
    edits = [_header(doc, provenance, file)]
    carriers = {joint.name: doc.joint_links(joint.name)[1] for joint in robot.joints}
    for joint in robot.joints:
        link = doc.links[carriers[joint.name]]
        lines = _inertial(bodies.get(joint.name, np.zeros(10)))
        inertial = link.child("inertial")
        edits.append(doc.replace(inertial, lines) if inertial is not None else doc.append(link, lines))
        edits += _dynamics(doc, doc.joints[joint.name], regressor, standard, joint.name)
    for name, joint_name in owner.items():
        inertial = doc.links[name].child("inertial")
        if name != carriers[joint_name] and inertial is not None:
            edits.append(doc.replace(inertial, [comment(
                f"ident export: this link's inertial is part of the body identified with link '{carriers[joint_name]}' "
                "(rigidly attached to it in the fit's model) and written there")]))
    return splice(data, edits)


def _check_frames(robot: Robot, urdf: Robot, file: str, extra: Sequence[str]) -> None:
    """Refuse a URDF whose moving joints differ from the model's (``urdf`` read with the joints
    ``extra``, which the model does not move, fixed at 0)."""
    theirs = {j.name: j for j in urdf.joints}
    for joint in robot.joints:
        other = theirs[joint.name]
        parent = robot.joints[joint.parent].name if joint.parent >= 0 else "the base"
        other_parent = urdf.joints[other.parent].name if other.parent >= 0 else "the base"
        what = None
        if other.type != joint.type:
            what = f"is {other.type} in the URDF, {joint.type} in the model"
        elif other_parent != parent:
            what = f"follows {other_parent} in the URDF, {parent} in the model"
        elif not all(np.allclose(a, b, rtol=0, atol=FRAME_TOLERANCE) for a, b in (
                (other.rotation, joint.rotation), (other.translation, joint.translation), (other.axis, joint.axis))):
            what = ("has another pre-motion frame or axis in the URDF than in the model, so its link frame differs "
                    "and the identified inertials would be in the wrong frame"
                    + (f" (the URDF's joints {list(extra)}, which the model does not move, are read at 0)" if extra else ""))
        elif (other.coupling is None) != (joint.coupling is None) or (
                joint.coupling is not None and other.coupling != joint.coupling):
            what = "is coupled (mimic) differently in the URDF and in the model"
        if what is not None:
            raise ExportError(f"{file}: joint '{joint.name}' {what}; give the URDF of the robot the fit was made with")


def _link_bodies(doc: Document, moving: set[str]) -> dict[str, str]:
    """For every link that moves with a joint of the model, the name of that joint (links
    rigidly attached to the base are left out)."""
    parent_joint = {doc.joint_links(name)[1]: name for name in doc.joints}
    owner: dict[str, str] = {}
    for link in doc.links:
        at = link
        while at in parent_joint and parent_joint[at] not in moving:
            at = doc.joint_links(parent_joint[at])[0]
        if at in parent_joint:
            owner[link] = parent_joint[at]
    return owner


def xml_number(value: float) -> str:
    """Shortest text that reads back as the same float."""
    return repr(float(value)) if value != 0 else "0"


def _inertial(params: Sequence[float]) -> list[str]:
    """``<inertial>`` lines of a body's standard parameters (about the link origin)."""
    p = np.asarray(params, dtype=float)
    mass = p[9]
    com = p[6:9] / mass if mass > 0 else np.zeros(3)
    i_com = inertia_matrix(p) + mass * skew(com) @ skew(com)
    xyz = " ".join(xml_number(c) for c in com)
    tensor = " ".join(f'{k}="{xml_number(i_com[a, b])}"' for k, (a, b) in (
        ("ixx", (0, 0)), ("ixy", (0, 1)), ("ixz", (0, 2)), ("iyy", (1, 1)), ("iyz", (1, 2)), ("izz", (2, 2))))
    return ["<inertial>", f'  <origin xyz="{xyz}" rpy="0 0 0"/>', f'  <mass value="{xml_number(mass)}"/>',
            f"  <inertia {tensor}/>", "</inertial>"]


def _dynamics(doc: Document, element: Element, regressor: Regressor, standard: StandardParameters,
              joint: str) -> list[tuple[int, int, bytes]]:
    """Edits writing a joint's identified friction as ``<dynamics>`` and its other drive terms as a comment."""
    terms = {column_kind(c.name): (c.name, standard.value(c.name), c.unit) for c in regressor.columns
             if joint in (c.joint, *c.also) and column_kind(c.name) not in INERTIAL_NAMES}
    old = element.child("dynamics")
    friction = [(kind, attr) for kind, attr in (("Fv", "damping"), ("Fc", "friction")) if kind in terms]
    lines = []
    if friction:
        attributes = dict(old.attributes) if old is not None else {}
        attributes.update({attr: xml_number(terms[kind][1]) for kind, attr in friction})
        lines.append("<dynamics " + " ".join(f'{k}="{v}"' for k, v in attributes.items()) + "/>")
    shapes = {c.name: c.stribeck for c in regressor.columns if c.stribeck is not None}
    lines += [comment(f"ident: {_NOTE[kind]} {xml_number(value)} {unit} ({name}: {_WHY[kind].format(*shapes.get(name, ()))})")
              for kind, (name, value, unit) in terms.items() if kind in _NOTE]
    if "Fst" in terms:
        warnings.warn(f"joint {joint}: URDF has no Stribeck friction; {terms['Fst'][0]} = {xml_number(terms['Fst'][1])} "
                      f"{terms['Fst'][2]} is written as a comment only, <dynamics friction> holds the Coulomb level",
                      StribeckNotExportedWarning, stacklevel=3)
    if not lines:
        return []
    return [doc.replace(old, lines) if old is not None and friction else doc.append(element, lines)]


def _header(doc: Document, provenance: str, file: str) -> tuple[int, int, bytes]:
    """The comment saying where the inertials and dynamics come from, first inside ``<robot>``."""
    robot = doc.robot
    text = comment(f"ident export: link inertials and joint dynamics identified by {provenance}; "
                   f"everything else as in {Path(file).name}")
    first = min((c for children in robot.children.values() for c in children), key=lambda c: c.start, default=None)
    indent = None if first is None else doc.indent(first.start)
    return robot.tag_end, robot.tag_end, doc.newline + (indent if indent is not None else b"  ") + text.encode()
