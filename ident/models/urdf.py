"""URDF reader: joints with origin and arbitrary axis, inertials, limits, fixed joints, mimic.

Meshes are never opened: only ``<joint>``, ``<link>/<inertial>`` and ``<mimic>`` are read, so
``package://`` paths that do not resolve are fine. Bodies on fixed joints are merged into the
nearest moving ancestor (their inertia expressed in its frame); bodies rigidly attached to the
root carry no dynamics and are dropped. Each moving joint's link frame is the URDF child-link
frame, as in pinocchio.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ident.errors import ModelError
from ident.files.typed_yaml import to_number
from ident.models.robot import Capsule, Coupling, Joint, Limits, Robot, move_shapes
from ident.models.spatial import axis_rotation, from_com, rpy_matrix, snap, transform

_MOVING = ("revolute", "continuous", "prismatic")


@dataclass
class _Frame:
    """Pose of a URDF link in the frame of its nearest moving ancestor (``body``, -1 = base)."""

    body: int
    rotation: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    translation: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))


def _floats(element: ET.Element | None, attr: str, n: int, file: str, where: str, default: float = 0.0) -> NDArray[np.float64]:
    if element is None or element.get(attr) is None:
        return np.full(n, default)
    parts = element.get(attr, "").split()
    if len(parts) != n:
        raise ModelError(f"{file}: {where} {attr}=\"{element.get(attr)}\": expected {n} numbers separated by spaces")
    return np.array([to_number(p, file, f"{where} {attr}", "SI units") for p in parts])


def _origin(element: ET.Element, file: str, where: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    origin = element.find("origin")
    xyz = _floats(origin, "xyz", 3, file, f"{where} <origin>")
    rpy = _floats(origin, "rpy", 3, file, f"{where} <origin>")
    return rpy_matrix(rpy), xyz


def _link_inertia(link: ET.Element, file: str) -> NDArray[np.float64]:
    """Standard parameters of a link about its frame origin, from ``<inertial>``."""
    inertial = link.find("inertial")
    where = f"link '{link.get('name')}' <inertial>"
    if inertial is None:
        return np.zeros(10)
    mass_el = inertial.find("mass")
    mass = 0.0 if mass_el is None else to_number(mass_el.get("value"), file, f"{where} <mass value>", "kg")
    if mass < 0:
        raise ModelError(f"{file}: {where} <mass value>: must be ≥ 0 kg, got {mass:g}")
    rot, com = _origin(inertial, file, where)
    inertia_el = inertial.find("inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    vals = {k: 0.0 for k in keys}
    if inertia_el is not None:
        for k in keys:
            if inertia_el.get(k) is not None:
                vals[k] = to_number(inertia_el.get(k), file, f"{where} <inertia {k}>", "kg·m²")
    i_c = np.array(
        [[vals["ixx"], vals["ixy"], vals["ixz"]], [vals["ixy"], vals["iyy"], vals["iyz"]], [vals["ixz"], vals["iyz"], vals["izz"]]]
    )
    if np.linalg.eigvalsh(i_c).min() < -1e-12 * max(1.0, np.abs(i_c).max()):
        raise ModelError(f"{file}: {where} <inertia>: tensor is not positive semi-definite; check the signs of ixy/ixz/iyz")
    params = from_com(mass, com, rot @ i_c @ rot.T)
    if not np.all(np.isfinite(params)):
        raise ModelError(f"{file}: {where}: mass, origin or inertia so large that the parameters overflow; check units (SI)")
    return params


def read_urdf(path: str | Path, locked: Mapping[str, float] | None = None) -> Robot:
    """Load a URDF file into a :class:`Robot` (no friction or drive terms modelled).

    Parameters
    ----------
    path
        The URDF file.
    locked
        Moving joints to treat as fixed at the given position (rad or m), e.g. gripper fingers.

    Raises
    ------
    ModelError
        Unreadable XML, a missing attribute, an unsupported joint type, a link structure that is
        not one tree (several roots, a loop, a missing link).
    """
    file = str(path)
    try:
        root = ET.parse(file).getroot()
    except (ET.ParseError, LookupError, ValueError) as exc:  # LookupError: unknown encoding declaration
        raise ModelError(f"{file}: not valid URDF XML ({' '.join(str(exc).split())}); fix the file or export it again") from None
    except OSError as exc:
        raise ModelError(f"{file}: cannot read the file ({exc.strerror})") from None
    if root.tag != "robot":
        raise ModelError(f"{file}: top element is <{root.tag}>; a URDF starts with <robot>")
    if any(el.tag.startswith("{") and "xacro" in el.tag.partition("}")[0] for el in root.iter()):
        raise ModelError(f"{file}: has xacro macros (<xacro:...> elements), which are not URDF; expand them first "
                         "with ROS's xacro (xacro FILE > robot.urdf) and give the URDF it writes")

    links, root_link, children = _tree(root, file)

    locked = dict(locked or {})
    seen = {el.get("name") for el in root.findall("joint") if el.get("type") in _MOVING}
    joints: list[Joint] = []
    mimics: dict[int, ET.Element] = {}
    frames = {root_link: _Frame(body=-1)}
    inertia: list[NDArray[np.float64]] = []
    shapes: list[tuple[Capsule, ...]] = []
    mesh_links: list[str] = []
    stack = [root_link]
    while stack:
        link_name = stack.pop(0)
        frame = frames[link_name]
        for el in children.get(link_name, []):
            name = el.get("name") or "?"
            kind = el.get("type")
            where = f"joint '{name}'"
            child = el.find("child").get("link")  # type: ignore[union-attr]
            rot, pos = _origin(el, file, where)
            if kind in _MOVING and name in locked:
                axis = _axis(el, file, where)
                if kind == "prismatic":
                    pos = pos + rot @ axis * locked[name]
                else:
                    rot = snap(rot @ axis_rotation(axis, locked[name]))
                kind = "fixed"
            rot_b, pos_b = snap(frame.rotation @ rot), frame.rotation @ pos + frame.translation
            if kind == "fixed":
                frames[child] = _Frame(frame.body, rot_b, pos_b)
            elif kind in _MOVING:
                joints.append(
                    Joint(name, frame.body, "prismatic" if kind == "prismatic" else "revolute", rot_b, pos_b,
                          _axis(el, file, where), np.zeros(10), _limits(el, kind, file, where))
                )
                inertia.append(np.zeros(10))
                shapes.append(())
                if el.find("mimic") is not None:
                    mimics[len(joints) - 1] = el.find("mimic")  # type: ignore[assignment]
                frames[child] = _Frame(len(joints) - 1)
            else:
                raise ModelError(
                    f"{file}: {where} type=\"{kind}\": unsupported; use revolute, continuous, prismatic or fixed"
                )
            stack.append(child)
            body = frames[child]
            if body.body >= 0:
                inertia[body.body] = inertia[body.body] + transform(
                    _link_inertia(links[child], file), body.rotation, body.translation
                )
                found, meshes = _link_shapes(links[child], file)
                shapes[body.body] += move_shapes(found, body.rotation, body.translation)
                if meshes:
                    mesh_links.append(child)
    missing = sorted(set(locked) - seen)
    if missing:
        raise ModelError(f"{file}: locked joints {missing} are not moving joints of this URDF")
    if not joints:
        raise ModelError(f"{file}: no moving (revolute, continuous or prismatic) joint{' that is not locked' if locked else ''}; "
                         "nothing to identify")
    names = {j.name for j in joints}
    result = []
    for k, joint in enumerate(joints):
        coupling = None
        if k in mimics:
            m = mimics[k]
            ref = m.get("joint", "")
            if ref not in names:
                raise ModelError(f"{file}: joint '{joint.name}' <mimic joint=\"{ref}\">: no moving joint of that name")
            mult = to_number(m.get("multiplier", "1"), file, f"joint '{joint.name}' <mimic multiplier>", "-")
            off = to_number(m.get("offset", "0"), file, f"joint '{joint.name}' <mimic offset>", "rad or m")
            coupling = Coupling({ref: mult}, off)
        result.append(Joint(joint.name, joint.parent, joint.type, joint.rotation, joint.translation, joint.axis,
                            inertia[k], joint.limits, coupling=coupling, shapes=shapes[k]))
    name = root.get("name") or Path(file).stem
    notes = (f"mesh collision geometry of {len(mesh_links)} link(s) ({', '.join(mesh_links[:4])}"
             f"{', ...' if len(mesh_links) > 4 else ''}) is not read; primitives only",) if mesh_links else ()
    return Robot(name, tuple(result), source=file, notes=notes)


#: How to write a closed chain, for the errors about loops in a URDF.
_LOOP_FIX = ("URDF describes trees only: cut one joint of each loop and write the cut as a loop closure in a YAML "
             "overlay ('urdf:' plus 'loops:', README 'URDF, and YAML on top of a URDF', datasets/five_bar/urdf_overlay.yaml)")


def _names(names: list[str], most: int = 8) -> str:
    quoted = [f"'{n}'" for n in names[:most]]
    return ", ".join(quoted) + (f" and {len(names) - most} more" if len(names) > most else "")


def _tree(root: ET.Element, file: str) -> tuple[dict[str, ET.Element], str, dict[str, list[ET.Element]]]:
    """The links by name, the root link and each link's child joints of a URDF that is one tree.

    Raises
    ------
    ModelError
        No link, a nameless or doubly named link or joint, a joint whose parent or child link is
        missing, a link that is the child of two joints, joints that form a loop, several roots.
    """
    links: dict[str, ET.Element] = {}
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise ModelError(f"{file}: a <link> has no name attribute; give every link a unique name")
        if name in links:
            raise ModelError(f"{file}: two <link> elements named '{name}'; link names must be unique")
        links[name] = link
    if not links:
        raise ModelError(f"{file}: no <link> element; a URDF describes a tree of links connected by joints")
    children: dict[str, list[ET.Element]] = {}
    parent_joint: dict[str, ET.Element] = {}
    joint_names: set[str] = set()
    for el in root.findall("joint"):
        name = el.get("name")
        if not name:
            raise ModelError(f"{file}: a <joint> has no name attribute; give every joint a unique name")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise ModelError(f"{file}: joint '{name}': needs <parent link=...> and <child link=...>")
        p, c = parent.get("link", ""), child.get("link", "")
        for role, lk in (("parent", p), ("child", c)):
            if lk not in links:
                raise ModelError(f"{file}: joint '{name}' <{role} link=\"{lk}\">: no <link> of that name (links: "
                                 f"{_names(sorted(links))}); correct the name or add the link")
        if p == c:
            raise ModelError(f"{file}: joint '{name}' connects link '{c}' to itself; its parent and child must differ")
        if name in joint_names:
            raise ModelError(f"{file}: two <joint> elements named '{name}'; joint names must be unique")
        joint_names.add(name)
        if c in parent_joint:
            first = parent_joint[c]
            raise ModelError(
                f"{file}: link '{c}' is the child of two joints, '{first.get('name')}' (parent link "
                f"'{first.find('parent').get('link')}') and '{name}' (parent link '{p}'): a closed chain; {_LOOP_FIX}"  # type: ignore[union-attr]
            )
        parent_joint[c] = el
        children.setdefault(p, []).append(el)
    for start in parent_joint:
        path = [start]
        while path[-1] in parent_joint and len(path) <= len(links):
            path.append(parent_joint[path[-1]].find("parent").get("link", ""))  # type: ignore[union-attr]
            if path[-1] == start:
                loop = path[::-1]
                joints = [parent_joint[c].get("name", "") for c in loop[1:]]
                raise ModelError(f"{file}: joints {_names(joints)} form a loop (links {' → '.join(loop)}); {_LOOP_FIX}")
    roots = [n for n in links if n not in parent_joint]
    if len(roots) > 1:
        raise ModelError(
            f"{file}: {len(roots)} root links (the child of no joint): {_names(roots)}; a URDF is one tree: connect "
            "each extra root to the tree with a joint (type=\"fixed\" if rigid) or delete it"
        )
    return links, roots[0], children


def _link_shapes(link: ET.Element, file: str) -> tuple[tuple[Capsule, ...], int]:
    """Capsules covering a link's ``<collision>`` primitives, in the link frame, and the mesh count.

    A cylinder becomes the capsule on its axis with its radius; a sphere stays a sphere; a box
    becomes the capsule along its longest edge whose radius is half the diagonal of the other
    two edges. Each capsule contains its primitive.
    """
    out: list[Capsule] = []
    meshes = 0
    for k, col in enumerate(link.findall("collision")):
        where = f"link '{link.get('name')}' <collision> {k + 1}"
        rot, pos = _origin(col, file, where)
        geom = col.find("geometry")
        shape = None if geom is None or len(geom) == 0 else geom[0]
        if shape is None or shape.tag == "mesh":
            meshes += 1
            continue
        if shape.tag == "sphere":
            r = to_number(shape.get("radius"), file, f"{where} <sphere radius>", "m")
            half, radius = np.zeros(3), r
        elif shape.tag == "cylinder":
            r = to_number(shape.get("radius"), file, f"{where} <cylinder radius>", "m")
            length = to_number(shape.get("length"), file, f"{where} <cylinder length>", "m")
            half, radius = np.array([0.0, 0.0, length / 2]), r
        elif shape.tag == "box":
            size = _floats(shape, "size", 3, file, f"{where} <box>")
            axis = int(np.argmax(size))
            others = np.delete(size, axis)
            half = np.zeros(3)
            half[axis] = size[axis] / 2
            radius = float(np.linalg.norm(others) / 2)
        else:
            raise ModelError(f"{file}: {where}: unknown geometry <{shape.tag}>; use box, cylinder, sphere or mesh")
        if radius < 0:
            raise ModelError(f"{file}: {where}: negative size; sizes are in m")
        a, b = pos - rot @ half, pos + rot @ half
        out.append(Capsule(tuple(map(float, a)), tuple(map(float, b)), float(radius)))  # type: ignore[arg-type]
    return tuple(out), meshes


def _axis(el: ET.Element, file: str, where: str) -> NDArray[np.float64]:
    """Unit joint axis (URDF default x)."""
    axis = _floats(el.find("axis"), "xyz", 3, file, f"{where} <axis>", default=np.nan)
    if np.isnan(axis).any():
        axis = np.array([1.0, 0.0, 0.0])
    norm = np.linalg.norm(axis)
    if norm < 1e-9:
        raise ModelError(f"{file}: {where} <axis xyz>: zero vector; give the joint's unit axis")
    return snap(axis / norm)


def _limits(el: ET.Element, kind: str | None, file: str, where: str) -> Limits:
    limit = el.find("limit")
    if limit is None:
        return Limits()
    def get(attr: str, unit: str) -> float | None:
        value = limit.get(attr)
        return None if value is None else to_number(value, file, f"{where} <limit {attr}>", unit)
    lower, upper = get("lower", "rad or m"), get("upper", "rad or m")
    position = None
    if kind != "continuous" and lower is not None and upper is not None:
        if upper < lower:
            raise ModelError(f"{file}: {where} <limit lower=\"{lower:g}\" upper=\"{upper:g}\">: lower > upper; swap them "
                             "(equal values: no position limit)")
        if upper > lower:
            position = (lower, upper)
    velocity, effort = get("velocity", "rad/s or m/s"), get("effort", "N·m or N")
    for attr, value in (("velocity", velocity), ("effort", effort)):
        if value is not None and value < 0:
            raise ModelError(f"{file}: {where} <limit {attr}=\"{value:g}\">: must be ≥ 0 (0: no limit)")
    return Limits(position, velocity if velocity and velocity > 0 else None, None, effort if effort and effort > 0 else None)
