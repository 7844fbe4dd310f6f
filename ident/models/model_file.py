"""Load robot models from YAML model files (MDH tables or URDF + extras) and bare URDFs.

The YAML schema is documented in README.md ("Model files"). A YAML file either lists joints
with a modified Denavit–Hartenberg table (Khalil–Kleinfinger, trees allowed)::

    T_{a(j), j} = RotZ(gamma) TransZ(b) RotX(alpha) TransX(d) RotZ(theta) TransZ(r)

or points to a URDF (``urdf: robot.urdf``) and adds per-joint data URDF lacks (friction,
rotor inertia, springs, drive gains, couplings, limits).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ident.defaults import STRIBECK_EXPONENT
from ident.errors import ImplausibleModelWarning, ModelError
from ident.files.typed_yaml import Fields, read_yaml
from ident.models.robot import (
    FRICTION_TERMS,
    LOOP_EQUATIONS,
    Capsule,
    Coupling,
    Drive,
    Friction,
    InertialBounds,
    Joint,
    Limits,
    Loop,
    LoopFrame,
    Robot,
    Spring,
    move_shapes,
)
from ident.models.spatial import (
    INERTIAL_NAMES,
    from_com,
    physical_margin,
    rot_x,
    rot_z,
    rpy_matrix,
    snap,
    snap_angle,
    transform,
)
from ident.models.model_frames import frame_on, read_cone, read_loops, read_tool
from ident.models.sharing import read_share
from ident.models.urdf import read_urdf

#: Terms a bare URDF models at every actuated joint unless the caller chooses otherwise.
URDF_DEFAULT_FRICTION = frozenset({"viscous", "coulomb"})

_JOINT_KEYS = {"name", "antecedent", "type", "alpha", "d", "theta", "r", "gamma", "b", "origin", "axis", "limits",
               "inertia", "drive", "friction", "spring", "coupled", "collision", "passive", "home", "compensator", "massless",
               "bounds"}
#: MDH fields every joint must write (a forgotten ``d`` must not silently become 0).
_MDH_REQUIRED = ("alpha", "d", "theta", "r")
_EXTRA_KEYS = {"name", "limits", "drive", "friction", "spring", "coupled", "locked", "collision", "passive", "home",
               "compensator", "massless", "bounds"}
_TOP_KEYS = {"name", "description", "source", "gravity", "joints", "urdf", "notes", "tool", "loops", "platform", "legs", "share"}


def load_model(path: str | Path, friction: frozenset[str] | None = None, rotor_inertia: bool | None = None) -> Robot:
    """Load a model file and apply drive-term choices.

    Parameters
    ----------
    path
        A YAML model file or a URDF.
    friction
        Friction terms for every actuated joint (subset of :data:`~ident.models.robot.FRICTION_TERMS`,
        empty for none); ``None`` keeps the file's choice (a bare URDF: viscous + Coulomb).
    rotor_inertia
        Model a rotor inertia ``Ia`` at every actuated joint; ``None`` keeps the file's choice.

    Raises
    ------
    ModelError
        The file is missing, unreadable or invalid; the message names file and field.
    """
    file = str(path)
    if not is_file(file):
        what = "is a directory, not a model file" if os.path.isdir(file) else "no such model file"
        raise ModelError(f"{file}: {what}; give a YAML model file or a URDF")
    if _is_urdf(file):
        robot = read_urdf(file)
        if friction is None:
            friction = URDF_DEFAULT_FRICTION
    else:
        robot = _read_yaml(file)
    if friction is not None or rotor_inertia is not None:
        robot = robot.with_drive_terms(friction, rotor_inertia)
    _warn_implausible(robot)
    return robot


#: Pseudo-inertia eigenvalues below this (relative) are not round-off: the body cannot exist.
_PHYSICAL_TOLERANCE = -1e-9
#: Heavier links are flagged: probably grams or another unit instead of kg.
_HEAVY_KG = 1e5


def _warn_implausible(robot: Robot) -> None:
    """Warn about nominal inertial values no physical body has (Wensing et al. 2017), or that
    are implausibly heavy; identification still runs, but simulation and priors use them."""
    impossible = [j.name for j in robot.joints if physical_margin(j.inertia) < _PHYSICAL_TOLERANCE]
    heavy = [f"{j.name} ({j.inertia[9]:.3g} kg)" for j in robot.joints if j.inertia[9] > _HEAVY_KG]
    where = robot.source or robot.name
    if impossible:
        warnings.warn(f"{where}: nominal inertial values of {', '.join(impossible)} are physically impossible "
                      "(negative mass, or principal moments violating the triangle inequality); check the inertia "
                      "tensor (about the COM or the frame origin, tensor or moment signs)", ImplausibleModelWarning,
                      stacklevel=3)
    if heavy:
        warnings.warn(f"{where}: implausibly heavy links {', '.join(heavy)} (> {_HEAVY_KG:g} kg); check the units "
                      "(SI: kg, m, kg·m²)", ImplausibleModelWarning, stacklevel=3)


def model_inputs(path: str | Path) -> tuple[Path, ...]:
    """The files a model file makes the loader read: itself and, for YAML over a URDF, the URDF.

    Never raises: what cannot be read is reported by :func:`load_model`.
    """
    files = [Path(path)]
    try:
        data = read_yaml(str(path)) if is_file(path) and not _is_urdf(str(path)) else None
    except ModelError:
        data = None
    if isinstance(data, dict) and isinstance(data.get("urdf"), str):
        files.append(Path(path).parent / data["urdf"])
    return tuple(files)


def is_file(path: str | Path) -> bool:
    """Whether ``path`` is an existing file (``False`` for names the OS rejects, e.g. too long)."""
    try:
        return Path(path).is_file()
    except (OSError, ValueError):
        return False


def _is_urdf(file: str) -> bool:
    if file.lower().endswith((".urdf", ".xml")):
        return True
    if file.lower().endswith((".yaml", ".yml")):
        return False
    try:
        with open(file, "rb") as fh:
            head = fh.read(512).lstrip()
    except OSError as exc:
        raise ModelError(f"{file}: cannot read the file ({exc.strerror})") from None
    return head.startswith(b"<")


def _read_yaml(file: str) -> Robot:
    data = read_yaml(file)
    top = Fields(data, file)
    top.unknown(_TOP_KEYS)
    gravity = np.array(top.vector("gravity", 3, "m/s²", default=[0.0, 0.0, -9.81]))
    if top.has("urdf"):
        return _yaml_over_urdf(top, file, gravity)
    tree = _Tree(file)
    legs = top.has("platform") or top.has("legs")
    raw = top.data.get("joints") if legs else top.require("joints", "a list of joints (name, antecedent, type, alpha, d, theta, r, ...)")
    if raw is not None and (not isinstance(raw, list) or not raw):
        top.fail("joints", "expected a non-empty list of joints")
    for k, item in enumerate(raw or []):
        tree.parse(item, f"joints[{k}]")
    loops = list(read_loops(top, tree.index, tree.fixed))
    platform: tuple[str, ...] = ()
    if legs:
        platform, leg_loops = _platform_and_legs(top, tree)
        loops += leg_loops
    joints = _merge_fixed(tree.joints, tree.inertia_of_fixed, tree.shapes_of_fixed)
    if not joints:
        top.fail("joints", "no moving joints; at least one joint must be revolute or prismatic")
    tool = read_tool(top, tree.index, tree.fixed)
    leg_joints = {leg: [n for n in names if n in tree.index] for leg, names in tree.legs.items()}
    return Robot(top.string("name", default=Path(file).stem), tuple(joints), gravity, file, tool, loops=tuple(loops),
                 platform=platform, share=read_share(top, leg_joints, joints))


class _Tree:
    """The joints of a model file as they are read: moving joints, fixed frames, merged bodies."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.joints: list[Joint] = []
        self.index: dict[str, int] = {}
        self.fixed: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
        self.inertia_of_fixed: list[tuple[int, np.ndarray]] = []
        self.shapes_of_fixed: list[tuple[int, tuple[Capsule, ...]]] = []
        self.previous: str | None = None
        self.legs: dict[str, list[str]] = {}  # each leg's joints (fixed ones too), for share:

    def add(self, joint: Joint) -> None:
        """Append a moving joint built elsewhere (e.g. a platform's coordinate)."""
        self.index[joint.name] = len(self.joints)
        self.joints.append(joint)
        self.previous = joint.name

    def parse(self, item: Any, where: str, first_antecedent: str = "base") -> str:
        """Read one joint entry (MDH fields, or ``origin`` + ``axis``); return its name.

        Without an ``antecedent`` field the previous entry is the antecedent, the first one's
        is ``first_antecedent``.
        """
        f = Fields(item, self.file, where)
        name = f.string("name")
        f = Fields(item, self.file, f"{where} ({name})")
        f.unknown(_JOINT_KEYS)
        if name in self.index or name in self.fixed:
            f.fail(f.path("name"), f"duplicate joint name {name!r}; names must be unique")
        kind = f.string("type", default="revolute", choices=("revolute", "prismatic", "fixed"))
        parent, rot0, pos0 = _antecedent(f, self.previous or first_antecedent, self.index, self.fixed)
        self.previous = name
        rot, pos, axis = _joint_frame(f)
        rot, pos = snap(rot0 @ rot), rot0 @ pos + pos0
        inertia = _inertia(f)
        if kind == "fixed":
            for key in ("drive", "friction", "spring", "coupled", "limits", "passive", "home", "compensator", "bounds"):
                if f.has(key):
                    f.fail(f.path(key), "a fixed joint has no drive, friction, spring, coupling, limits, home or bounds "
                                       "(its body merges into the moving link that carries it); remove it")
            self.fixed[name] = (parent, rot, pos)
            if parent >= 0:  # bodies fixed to the base carry no dynamics and cannot collide by moving
                self.inertia_of_fixed.append((parent, transform(inertia, rot, pos)))
                self.shapes_of_fixed.append((parent, move_shapes(_shapes(f), rot, pos)))
            return name
        self.index[name] = len(self.joints)
        self.joints.append(_with_extras(Joint(name, parent, kind, rot, pos, axis, inertia), f))
        return name


def _joint_frame(f: Fields) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed pose of a joint's pre-motion frame in its antecedent's frame, and its motion axis.

    Either the MDH fields ``gamma b alpha d theta r`` (axis z), or ``origin: {xyz, rpy}`` and
    ``axis`` as in URDF (``T = Trans(xyz) RotZ(yaw) RotY(pitch) RotX(roll)``, default axis z).
    """
    mdh = [key for key in (*_MDH_REQUIRED, "gamma", "b") if key in f.data]
    if f.has("origin") or f.has("axis"):
        if mdh:
            f.fail(f.path(mdh[0]), "give either MDH fields (alpha, d, theta, r) or origin/axis, not both")
        origin = f.sub("origin")
        xyz, rpy = [0.0] * 3, [0.0] * 3
        if origin is not None:
            origin.unknown({"xyz", "rpy"})
            xyz, rpy = origin.vector("xyz", 3, "m", default=xyz), origin.vector("rpy", 3, "rad", default=rpy)
        axis = np.array(f.vector("axis", 3, "-", default=[0.0, 0.0, 1.0]))
        if not np.linalg.norm(axis) > 0:
            f.fail(f.path("axis"), "must be a non-zero direction [x, y, z]")
        return rpy_matrix(rpy), np.array(xyz), snap(axis / np.linalg.norm(axis))
    missing = [key for key in _MDH_REQUIRED if key not in f.data]
    if missing:
        f.fail(f.path(missing[0]), f"missing; every joint of an MDH table gives {', '.join(_MDH_REQUIRED)} "
                                   "(write 0 where there is none; gamma and b are optional), or origin/axis")
    rot = snap(rot_z(snap_angle(f.number("gamma", "rad", 0.0))) @ rot_x(snap_angle(f.number("alpha", "rad", 0.0))))
    pos = np.array([0.0, 0.0, f.number("b", "m", 0.0)]) + rot @ np.array([f.number("d", "m", 0.0), 0.0, 0.0])
    theta, r = snap_angle(f.number("theta", "rad", 0.0)), f.number("r", "m", 0.0)
    rot = snap(rot @ rot_z(theta))
    return rot, pos + rot @ np.array([0.0, 0.0, r]), np.array([0.0, 0.0, 1.0])


#: Platform coordinates of a legs-and-platform mechanism, in the order of its virtual chain:
#: translations along the base axes, then yaw (z), pitch (y), roll (x): R = Rz Ry Rx.
PLATFORM_COORDINATES = {"x": ("prismatic", (1.0, 0.0, 0.0)), "y": ("prismatic", (0.0, 1.0, 0.0)),
                        "z": ("prismatic", (0.0, 0.0, 1.0)), "yaw": ("revolute", (0.0, 0.0, 1.0)),
                        "pitch": ("revolute", (0.0, 1.0, 0.0)), "roll": ("revolute", (1.0, 0.0, 0.0))}


def _platform_and_legs(top: Fields, tree: _Tree) -> tuple[tuple[str, ...], list[Loop]]:
    """``platform:`` and ``legs:``: the platform's pose coordinates become a chain of passive
    joints from the base (the last carries the platform's body), each leg a serial chain from
    the base whose last frame meets an anchor on the platform (a loop closure). Returns the
    platform coordinates' joint names and the legs' loops."""
    plat = top.sub("platform")
    if plat is None:
        top.fail("platform", "missing; legs need a platform: {coordinates: [x, y, z, yaw, pitch, roll], home, inertia}")
    assert plat is not None
    plat.unknown({"name", "coordinates", "home", "inertia", "collision"})
    name = plat.string("name", default="platform")
    coords = plat.data.get("coordinates", list(PLATFORM_COORDINATES))
    if not isinstance(coords, list) or not coords or any(c not in PLATFORM_COORDINATES for c in coords) \
            or len(set(coords)) != len(coords):
        plat.fail(plat.path("coordinates"), f"expected distinct names among {list(PLATFORM_COORDINATES)}, got {coords!r}")
    home = plat.sub("home")
    if home is not None:
        home.unknown(set(coords))
    ordered = [c for c in PLATFORM_COORDINATES if c in coords]
    for k, coord in enumerate(ordered):
        kind, axis = PLATFORM_COORDINATES[coord]
        last = k == len(ordered) - 1
        unit = "m" if kind == "prismatic" else "rad"
        tree.add(Joint(f"{name}_{coord}", -1 if k == 0 else tree.index[f"{name}_{ordered[k - 1]}"], kind, np.eye(3),  # type: ignore[arg-type]
                       np.zeros(3), np.array(axis), _inertia(plat) if last else np.zeros(10), passive=True,
                       home=home.number(coord, unit, 0.0) if home is not None else 0.0,
                       shapes=_shapes(plat) if last else (), massless=not last))
    platform_joint = f"{name}_{ordered[-1]}"
    raw = top.require("legs", "a list of legs {name, joints, attach, platform, type}")
    if not isinstance(raw, list) or not raw:
        top.fail("legs", "expected a non-empty list of legs {name, joints, attach, platform, type}")
    loops = []
    for k, item in enumerate(raw):
        leg = Fields(item, top.file, f"legs[{k}]")
        leg.unknown({"name", "joints", "attach", "platform", "type", "cone"})
        leg_name = leg.string("name", default=f"leg{k + 1}")
        joints = leg.require("joints", "a list of the leg's joints, from the base to the platform")
        if not isinstance(joints, list) or not joints:
            leg.fail(leg.path("joints"), "expected a non-empty list of joints")
        tree.previous = None
        last = ""
        for i, item_j in enumerate(joints):
            last = tree.parse(item_j, f"{leg.path('joints')}[{i}]")
            tree.legs.setdefault(leg_name, []).append(last)
        attach = np.array(leg.vector("attach", 3, "m", default=[0.0, 0.0, 0.0]))
        anchor = np.array(leg.vector("platform", 3, "m"))
        kind = leg.string("type", default="point", choices=tuple(LOOP_EQUATIONS))
        end = frame_on(last, np.eye(3), attach, tree.index, tree.fixed)
        assert end is not None  # the leg's own last joint
        loops.append(Loop(leg_name, kind, LoopFrame(tree.index[platform_joint], np.eye(3), anchor), end,
                          read_cone(leg, kind)))
    return tuple(f"{name}_{coord}" for coord in ordered), loops


def _antecedent(f: Fields, previous: str | None, index: dict[str, int],
                fixed: dict[str, tuple[int, np.ndarray, np.ndarray]]) -> tuple[int, np.ndarray, np.ndarray]:
    """Moving joint carrying this one (-1 = base) and the pose of its antecedent frame there.

    Without an ``antecedent`` field the previous joint in the list is the antecedent.
    """
    value = f.data.get("antecedent", previous if previous is not None else "base")
    text = "base" if value in (0, "0", None) else str(value)
    if text == "base":
        return -1, np.eye(3), np.zeros(3)
    if text in fixed:
        return fixed[text]
    if text in index:
        return index[text], np.eye(3), np.zeros(3)
    f.fail(f.path("antecedent"), f"{text!r} is not an earlier joint; expected one of {['base', *index, *fixed]}")


def _inertia(f: Fields) -> np.ndarray:
    sub = f.sub("inertia")
    if sub is None:
        return np.zeros(10)
    if sub.has("mass") or sub.has("com") or sub.has("inertia_com"):
        sub.unknown({"mass", "com", "inertia_com"})
        mass = sub.number("mass", "kg", minimum=0.0)
        com = sub.vector("com", 3, "m", default=[0.0, 0.0, 0.0])
        xx, xy, xz, yy, yz, zz = sub.vector("inertia_com", 6, "kg·m² (Ixx, Ixy, Ixz, Iyy, Iyz, Izz)", default=[0.0] * 6)
        i_c = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        if np.linalg.eigvalsh(i_c).min() < -1e-12 * max(1.0, np.abs(i_c).max()):
            sub.fail(sub.path("inertia_com"), "tensor is not positive semi-definite; check the signs of the products")
        values = from_com(mass, com, i_c)
        if not np.all(np.isfinite(values)):
            sub.fail(sub.where, "mass, com or inertia so large that the parameters overflow; check units (SI)")
        return values
    sub.unknown(set(INERTIAL_NAMES))
    values = np.array([sub.number(n, "kg·m²" if k < 6 else "kg·m" if k < 9 else "kg", 0.0) for k, n in enumerate(INERTIAL_NAMES)])
    if values[9] < 0:
        sub.fail(sub.path("M"), f"mass must be ≥ 0 kg, got {values[9]:g}")
    return values


def _stribeck(fr: Fields, terms: dict[str, float], rev: bool) -> Friction:
    """The friction of ``terms`` plus a ``stribeck: {speed, exponent, excess}`` field if given
    (``speed`` absent or ``auto``: chosen by ``ident fit``)."""
    if "stribeck" in fr.data and not isinstance(fr.data["stribeck"], dict):
        fr.fail(fr.path("stribeck"), "expected a mapping {speed: vs, exponent: δ, excess: Fs − Fc} (speed 'auto' or "
                "absent: chosen by 'ident fit'), e.g. {speed: 0.05, exponent: 2}")
    st = fr.sub("stribeck") if "stribeck" in fr.data else None
    if st is None:
        return Friction(terms)
    st.unknown({"speed", "exponent", "excess"})
    unit = "rad/s" if rev else "m/s"
    auto = st.has("speed") and isinstance(st.data["speed"], str) and st.data["speed"].strip() == "auto"
    speed = None if auto else st.optional_number("speed", unit, positive=True)
    exponent = st.number("exponent", "-", STRIBECK_EXPONENT, positive=True)
    return Friction({**terms, "stribeck": st.number("excess", "N·m" if rev else "N", 0.0)}, speed, exponent)


def _with_extras(joint: Joint, f: Fields) -> Joint:
    """Apply limits, drive, friction, spring and coupling fields to a joint."""
    changes: dict[str, Any] = {}
    rev = joint.type == "revolute"
    lim = f.sub("limits")
    if lim is not None:
        lim.unknown({"position", "velocity", "acceleration", "torque"})
        position = None
        if lim.has("position"):
            lo, hi = lim.vector("position", 2, "rad" if rev else "m")
            if not lo < hi:
                lim.fail(lim.path("position"), f"expected [lower, upper] with lower < upper, got [{lo:g}, {hi:g}]")
            position = (lo, hi)
        changes["limits"] = Limits(
            position,
            lim.optional_number("velocity", "rad/s" if rev else "m/s", positive=True),
            lim.optional_number("acceleration", "rad/s²" if rev else "m/s²", positive=True),
            lim.optional_number("torque", "N·m" if rev else "N", positive=True),
        )
    drv = f.sub("drive")
    if drv is not None:
        drv.unknown({"gear_ratio", "torque_constant", "rotor_inertia", "motor_inertia"})
        ratio = drv.number("gear_ratio", "-", 1.0)
        if ratio == 0:
            drv.fail(drv.path("gear_ratio"), "must be non-zero")
        if drv.has("rotor_inertia") and drv.has("motor_inertia"):
            drv.fail(drv.path("motor_inertia"), "give rotor_inertia (joint side) or motor_inertia (motor side), not both")
        ia = drv.number("rotor_inertia", "kg·m²", 0.0, minimum=0.0)
        if drv.has("motor_inertia"):
            ia = ratio * ratio * drv.number("motor_inertia", "kg·m²", minimum=0.0)  # float * never raises
            if not np.isfinite(ia):
                drv.fail(drv.path("motor_inertia"), "gear_ratio² × motor_inertia overflows; check the units (SI)")
        changes["drive"] = Drive(ratio, drv.number("torque_constant", "N·m per effort unit", 1.0),
                                 ia, drv.has("rotor_inertia") or drv.has("motor_inertia"), drv.has("torque_constant"))
    fr = f.sub("friction")
    if fr is not None:
        fr.unknown(set(FRICTION_TERMS))
        terms = {t: fr.number(t, "SI units", minimum=None) for t in FRICTION_TERMS if fr.has(t) and t != "stribeck"}
        if "coulomb" in terms and {"coulomb_positive", "coulomb_negative"} & set(terms):
            fr.fail(fr.path("coulomb"), "symmetric 'coulomb' excludes 'coulomb_positive'/'coulomb_negative'; keep one")
        changes["friction"] = _stribeck(fr, terms, rev)
    sp = f.sub("spring")
    if sp is not None:
        sp.unknown({"stiffness", "rest"})
        changes["spring"] = Spring(sp.number("stiffness", "N·m/rad" if rev else "N/m"), sp.number("rest", "rad" if rev else "m", 0.0))
    if f.has("collision"):
        changes["shapes"] = joint.shapes + _shapes(f)
    if f.has("passive"):
        changes["passive"] = f.boolean("passive", False)
    if f.has("massless"):
        changes["massless"] = f.boolean("massless", False)
        if changes["massless"] and np.any(joint.inertia != 0):
            f.fail(f.path("massless"), "a massless link has no inertia; remove one of them")
    if f.has("home"):
        changes["home"] = f.number("home", "rad" if rev else "m")
    if f.has("bounds"):
        if changes.get("massless", joint.massless):
            f.fail(f.path("bounds"), "a massless link has no inertial parameters to bound; remove 'bounds'")
        changes["bounds"] = _bounds(f)
    comp = f.sub("compensator")
    if comp is not None:
        comp.unknown({"mass"})
        if rev:
            comp.fail(comp.where, "a gravity compensator (a constant force along the axis) needs a prismatic joint")
        changes["compensator"] = comp.number("mass", "kg")
    cp = f.sub("coupled")
    if cp is not None:
        cp.unknown({"to", "offset"})
        to = cp.sub("to")
        if to is None or not to.data:
            cp.fail(cp.path("to"), "missing; expected a mapping {joint_name: coefficient, ...}")
        assert to is not None
        coefs = {str(name): to.number(str(name), "-") for name in to.data}
        changes["coupling"] = Coupling(coefs, cp.number("offset", "rad" if rev else "m", 0.0))
        if changes.get("passive"):
            f.fail(f.path("passive"), "a coupled joint is passive already; remove 'passive' (or the coupling)")
    return dataclasses.replace(joint, **changes) if changes else joint


def _bounds(f: Fields) -> InertialBounds:
    """``bounds: {mass_percent: X, com_min: [x, y, z], com_max: [x, y, z]}`` (physical fits)."""
    sub = f.sub("bounds")
    assert sub is not None
    sub.unknown({"mass_percent", "com_min", "com_max"})
    if not sub.data:
        f.fail(f.path("bounds"), "empty; give mass_percent and/or com_min with com_max")
    mass = sub.number("mass_percent", "%", minimum=0.0) if sub.has("mass_percent") else None
    if sub.has("com_min") != sub.has("com_max"):
        sub.fail(sub.path("com_max" if sub.has("com_min") else "com_min"), "missing; a COM box needs both com_min and com_max")
    box = None
    if sub.has("com_min"):
        lo, hi = (tuple(sub.vector(key, 3, "m")) for key in ("com_min", "com_max"))
        if not all(a <= b for a, b in zip(lo, hi)):
            sub.fail(sub.path("com_max"), f"expected com_min ≤ com_max in x, y and z, got {list(lo)} and {list(hi)}")
        box = (lo, hi)
    return InertialBounds(mass, *(box or (None, None)))  # type: ignore[arg-type]


def _merge_fixed(joints: list[Joint], inertia: list[tuple[int, np.ndarray]],
                 shapes: list[tuple[int, tuple[Capsule, ...]]]) -> list[Joint]:
    """Add the inertia and collision shapes of bodies on fixed joints to the moving link that carries them."""
    out = list(joints)
    for parent, params in inertia:
        out[parent] = dataclasses.replace(out[parent], inertia=out[parent].inertia + params)
    for parent, extra in shapes:
        out[parent] = dataclasses.replace(out[parent], shapes=out[parent].shapes + extra)
    return out


def _shapes(f: Fields) -> tuple[Capsule, ...]:
    """``collision:`` list of ``{type: capsule, a, b, radius}`` / ``{type: sphere, center, radius}`` (link frame, m)."""
    raw = f.data.get("collision")
    if raw is None:
        return ()
    if not isinstance(raw, list):
        f.fail(f.path("collision"), "expected a list of shapes ({type: capsule, a, b, radius} or {type: sphere, center, radius})")
    out = []
    for k, item in enumerate(raw):
        sh = Fields(item, f.file, f"{f.path('collision')}[{k}]")
        kind = sh.string("type", choices=("capsule", "sphere"))
        radius = sh.number("radius", "m", positive=True)
        if kind == "capsule":
            sh.unknown({"type", "a", "b", "radius"})
            a, b = sh.vector("a", 3, "m"), sh.vector("b", 3, "m")
        else:
            sh.unknown({"type", "center", "radius"})
            a = b = sh.vector("center", 3, "m")
        out.append(Capsule(tuple(a), tuple(b), radius))  # type: ignore[arg-type]
    return tuple(out)


def _yaml_over_urdf(top: Fields, file: str, gravity: np.ndarray) -> Robot:
    """A URDF named by ``urdf:`` (relative to the YAML file) with per-joint extras from YAML."""
    for key in ("platform", "legs"):
        if top.has(key):
            top.fail(key, "a platform and legs are written in an MDH/origin model file, not on top of a URDF; "
                          "use loops: to close chains of a URDF")
    urdf_path = Path(file).parent / top.string("urdf")
    if not is_file(urdf_path):
        top.fail("urdf", f"{str(urdf_path)!r} does not exist; give the URDF path relative to the YAML file")
    raw = top.data.get("joints") or []
    if not isinstance(raw, list):
        top.fail("joints", "expected a list of per-joint additions (name plus limits/drive/friction/spring/coupled/locked)")
    extras: dict[str, Fields] = {}
    locked: dict[str, float] = {}
    for k, item in enumerate(raw):
        f = Fields(item, file, f"joints[{k}]")
        name = f.string("name")
        f = Fields(item, file, f"joints[{k}] ({name})")
        f.unknown(_EXTRA_KEYS)
        if f.has("locked"):
            locked[name] = f.number("locked", "rad or m")
        extras[name] = f
    robot = read_urdf(urdf_path, locked=locked)
    known = set(robot.joint_names) | set(locked)
    for name, f in extras.items():
        if name not in known:
            f.fail(f.path("name"), f"no moving joint {name!r} in {urdf_path.name}; joints are {list(robot.joint_names)}")
    joints = tuple(_with_extras(j, extras[j.name]) if j.name in extras else j for j in robot.joints)
    index = {j.name: k for k, j in enumerate(joints)}
    tool = read_tool(top, index, {})
    return Robot(top.string("name", default=robot.name), joints, gravity, file, tool, robot.notes, read_loops(top, index, {}),
                 share=read_share(top, {}, joints))
