"""Immutable robot models: joints, links, drives, friction, springs and couplings.

A :class:`Robot` is a kinematic tree of moving joints (fixed joints are merged into their
parent body when a model is loaded). Each joint ``j`` moves the frame of link ``j`` relative to
the frame of its antecedent by a fixed transform followed by a motion about (revolute) or along
(prismatic) a unit axis expressed in the link frame::

    T_{a(j), j}(q_j) = [R_j, p_j; 0, 1] @ Motion(axis_j, q_j)

This covers modified Denavit–Hartenberg tables (axis = z) and URDF joints (any axis) alike.
Passive joints whose coordinate is a linear function of actuated ones (parallelograms, URDF
``<mimic>``, tendons) carry a :class:`Coupling`; the actuated coordinates are the others.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ident.defaults import FRICTION_TERMS, STRIBECK_EXPONENT, STRIBECK_SPEED
from ident.errors import ModelError
from ident.models.spatial import INERTIAL_NAMES

JointType = Literal["revolute", "prismatic"]


@dataclass(frozen=True)
class Limits:
    """Symmetric magnitude limits and a position range; ``None`` where unknown."""

    position: tuple[float, float] | None = None
    velocity: float | None = None
    acceleration: float | None = None
    torque: float | None = None


@dataclass(frozen=True)
class Drive:
    """Drive train of one joint.

    Attributes
    ----------
    gear_ratio
        ``R`` such that joint torque = ``R * torque_constant * effort`` when a log holds motor
        quantities (Teodorescu et al., "A fast pick-and-place prototype
        robot: design and control", CCA 2016: ``Y theta = R tau_m``).
    torque_constant
        Motor torque per unit of logged effort (N·m/A for currents, 1 for motor torques).
    torque_constant_given
        Whether the model file gives ``torque_constant`` (without it, what a log's effort is,
        motor current, motor torque or joint torque, is unknown: ``--effort-gain model`` refuses).
    rotor_inertia
        Nominal rotor inertia reflected to the joint side, ``Ia`` (kg·m² or kg).
    model_rotor_inertia
        Whether the ``Ia`` column is part of the regressor.
    """

    gear_ratio: float = 1.0
    torque_constant: float = 1.0
    rotor_inertia: float = 0.0
    model_rotor_inertia: bool = False
    torque_constant_given: bool = False

    @property
    def effort_scale(self) -> float:
        """Factor from logged effort to joint torque."""
        return self.gear_ratio * self.torque_constant


@dataclass(frozen=True)
class Friction:
    """Friction terms modelled at one joint with their nominal values.

    ``terms`` maps names of :data:`FRICTION_TERMS` to nominal values; a term absent from the
    mapping is not modelled. ``coulomb`` (symmetric) and ``coulomb_positive``/``coulomb_negative``
    (asymmetric) exclude each other. ``stribeck`` (nominal value: the excess ``Fst = Fs − Fc`` of
    the static friction ``Fs`` over the Coulomb level) has a shape: its speed ``stribeck_speed``
    (vs; ``None``: chosen by ``ident fit``'s search, :mod:`ident.estimation.stribeck`) and
    exponent ``stribeck_exponent`` (δ), see :func:`ident.dynamics.regressor.stribeck_shape`.
    """

    terms: dict[str, float] = field(default_factory=dict)
    stribeck_speed: float | None = None
    stribeck_exponent: float = STRIBECK_EXPONENT

    @property
    def speed(self) -> float:
        """The Stribeck speed the regressor uses: the given one, else :data:`ident.defaults.STRIBECK_SPEED`."""
        return STRIBECK_SPEED if self.stribeck_speed is None else self.stribeck_speed


@dataclass(frozen=True)
class Spring:
    """Linear spring at a joint: torque ``stiffness * (q - rest)``."""

    stiffness: float
    rest: float = 0.0


@dataclass(frozen=True)
class Coupling:
    """Passive joint coordinate as a linear function of actuated joints.

    ``q = sum(coefficients[name] * q[name]) + offset``.
    """

    coefficients: dict[str, float]
    offset: float = 0.0


@dataclass(frozen=True)
class Capsule:
    """Collision shape in a link frame: points within ``radius`` of the segment ``a``–``b``.

    A sphere is a capsule with ``a == b``.
    """

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class InertialBounds:
    """Bounds on a link's inertial parameters for physically consistent fits (``bounds:`` in a
    model file; see :mod:`ident.estimation.physical`).

    Attributes
    ----------
    mass_percent
        The mass stays within ± this percentage of the nominal (CAD) mass, or ``None``.
    com_min, com_max
        The centre of mass stays inside this box (m, link frame), or ``None``.
    """

    mass_percent: float | None = None
    com_min: tuple[float, float, float] | None = None
    com_max: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Tool:
    """Tool point: ``point`` (m) in the frame of the link moved by joint index ``joint``."""

    joint: int
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Joint:
    """One moving joint and the link it carries.

    Attributes
    ----------
    name
        Unique joint name.
    parent
        Index of the antecedent joint in :attr:`Robot.joints`, ``-1`` for the base.
    type
        ``"revolute"`` or ``"prismatic"``.
    rotation, translation
        Fixed pose of the pre-motion frame in the antecedent's link frame.
    axis
        Unit motion axis in the link frame.
    inertia
        Nominal (CAD) standard parameters of the link, Khalil order, about the link-frame origin.
    passive
        Not driven: its position follows from the actuated joints through loop closures
        (:attr:`Robot.loops`). Coupled joints are passive too (see :attr:`actuated`).
    home
        Position (rad or m) in the reference configuration of a closed-chain mechanism, where
        every loop closes; the start of every passive-joint solve.
    compensator
        Nominal mass (kg) of a gravity compensator on a prismatic axis ("Enhancing
        tracking performances of parallel kinematic machines", eq. 4), or
        ``None``.
    massless
        The link carries no body (a virtual link, e.g. between a platform's pose coordinates):
        it has no inertial parameters.
    bounds
        Bounds on the link's inertial parameters for physically consistent fits, or ``None``.
    """

    name: str
    parent: int
    type: JointType
    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]
    axis: NDArray[np.float64]
    inertia: NDArray[np.float64]
    limits: Limits = Limits()
    drive: Drive = Drive()
    friction: Friction = Friction()
    spring: Spring | None = None
    coupling: Coupling | None = None
    shapes: tuple[Capsule, ...] = ()
    passive: bool = False
    home: float = 0.0
    compensator: float | None = None
    massless: bool = False
    bounds: InertialBounds | None = None

    @property
    def actuated(self) -> bool:
        """True unless the joint is coupled to others or a passive joint of a loop."""
        return self.coupling is None and not self.passive

    @property
    def free(self) -> bool:
        """Not coupled: a coordinate of its own (actuated, or passive in a loop)."""
        return self.coupling is None


#: Loop-closure kinds and the number of equations each imposes.
LOOP_EQUATIONS = {"point": 3, "planar": 2, "revolute": 5, "frame": 6}


@dataclass(frozen=True)
class LoopFrame:
    """A frame fixed to a body: ``(rotation, translation)`` in the link frame of joint index
    ``joint`` (``-1``: the base frame)."""

    joint: int
    rotation: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    translation: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class Cone:
    """The range of a ball (point) cut joint: the angle between the direction ``axis_a`` of frame
    ``a`` and ``axis_b`` of frame ``b`` (unit vectors in those frames) stays at most ``angle``
    (rad). Only ``ident design`` enforces it (like the passive joints' position limits)."""

    angle: float
    axis_a: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    axis_b: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))


@dataclass(frozen=True)
class Loop:
    """A loop closure (cut joint): two frames on two bodies that must coincide.

    ``kind`` says how: ``point`` (origins coincide, 3 equations: a spherical or universal cut
    joint), ``planar`` (origins coincide in the xy plane of frame ``a``, 2 equations: planar
    mechanisms), ``revolute`` (origins coincide and the z axes are parallel, 5 equations) or
    ``frame`` (the frames coincide, 6 equations: a rigid cut). A ``point`` loop may limit the
    angle of its ball joint (``cone``).
    """

    name: str
    kind: str
    a: LoopFrame
    b: LoopFrame
    cone: Cone | None = None

    @property
    def equations(self) -> int:
        """Number of scalar constraint equations."""
        return LOOP_EQUATIONS[self.kind]


#: What a :class:`ShareGroup` can make its chains share: the bodies' ten inertial parameters,
#: the rotor inertia ``Ia``, the friction terms, the spring ``K`` and the compensator ``Mcomp``.
SHARE_TERMS = ("inertia", "drive", "friction", "spring", "compensator")


@dataclass(frozen=True)
class ShareGroup:
    """Identical sub-chains (a parallel robot's legs) whose corresponding joints share parameters
    (``share:`` in a model file, :mod:`ident.models.sharing`).

    ``chains`` lists each chain's joint names, base to tip, all of one length; the ``k``-th joints
    of all chains share the parameters of ``terms`` (names of :data:`SHARE_TERMS`), each
    expressed in its own link frame, and the first chain's parameters stand for all of them.
    """

    name: str
    chains: tuple[tuple[str, ...], ...]
    terms: frozenset[str]


@dataclass(frozen=True)
class Robot:
    """A robot model: a tree of joints, loop closures (closed chains), gravity and where it came from.

    ``platform`` names the passive joints that are a parallel robot's platform pose coordinates
    (task space), when the model was written as a platform and legs. ``share`` declares
    identical sub-chains whose parameters are one set (:class:`ShareGroup`).
    """

    name: str
    joints: tuple[Joint, ...]
    gravity: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    source: str = ""
    tool: Tool | None = None
    notes: tuple[str, ...] = ()
    loops: tuple[Loop, ...] = ()
    platform: tuple[str, ...] = ()
    share: tuple[ShareGroup, ...] = ()

    def __post_init__(self) -> None:
        names = [j.name for j in self.joints]
        for name in names:
            if not name.isprintable() or name != name.strip() or not name:
                raise ModelError(f"{self.source or self.name}: joint name {name!r} has control characters, line breaks "
                                 "or surrounding blanks; use printable names (they go into logs and terminals)")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ModelError(f"{self.source or self.name}: duplicate joint names {dup}; names must be unique")
        for i, joint in enumerate(self.joints):
            if joint.massless and np.any(joint.inertia != 0):
                raise ModelError(f"{self.source or self.name}: joint '{joint.name}' is massless but has inertial values")
            arrays = (joint.rotation, joint.translation, joint.axis, joint.inertia)
            if not all(np.all(np.isfinite(a)) for a in arrays):
                raise ModelError(
                    f"{self.source or self.name}: joint '{joint.name}': geometry or inertia overflows to non-finite "
                    "values; check the units (SI: m, kg, kg·m²)"
                )
            if not -1 <= joint.parent < i:
                raise ModelError(
                    f"{self.source or self.name}: joint '{joint.name}' has antecedent index {joint.parent}; "
                    "antecedents must come earlier in the joint list"
                )
        _ = self.coupling_matrix  # resolves (and so validates) the couplings now
        self._check_loops()
        if self.tool is not None and not 0 <= self.tool.joint < len(self.joints):
            raise ModelError(f"{self.source or self.name}: tool joint index {self.tool.joint} out of range")

    def _check_loops(self) -> None:
        """Structural checks of the loop closures (the numeric ones are in :mod:`ident.dynamics.closure`)."""
        where = self.source or self.name
        names = [loop.name for loop in self.loops]
        if len(set(names)) != len(names):
            raise ModelError(f"{where}: loop names repeat {sorted({n for n in names if names.count(n) > 1})}")
        for loop in self.loops:
            for frame in (loop.a, loop.b):
                if not -1 <= frame.joint < len(self.joints):
                    raise ModelError(f"{where}: loop '{loop.name}' refers to joint index {frame.joint}, out of range")
            if loop.kind not in LOOP_EQUATIONS:
                raise ModelError(f"{where}: loop '{loop.name}': kind {loop.kind!r}; choose one of {list(LOOP_EQUATIONS)}")
            if loop.a.joint == loop.b.joint:
                raise ModelError(f"{where}: loop '{loop.name}' joins a body to itself; its two frames must be on "
                                 "different bodies")
        unknown = sorted(set(self.platform) - {j.name for j in self.joints if j.passive})
        if unknown:
            raise ModelError(f"{where}: platform coordinates {unknown} are not passive joints of the model")
        passive = [j.name for j in self.joints if j.passive]
        if passive and not self.loops:
            raise ModelError(f"{where}: joints {passive} are passive but the model has no loops; add the loop "
                             "closures that determine them, or remove 'passive'")
        if self.loops and not self.actuated_names:
            raise ModelError(f"{where}: a mechanism with loops needs at least one actuated joint")

    @property
    def tool_point(self) -> Tool:
        """The tool point, by default the origin of the link farthest from the base (the last
        such link in model order)."""
        if self.tool is not None:
            return self.tool
        depth: list[int] = []
        for joint in self.joints:
            depth.append(0 if joint.parent < 0 else depth[joint.parent] + 1)
        deepest = max(depth)
        return Tool(max(k for k, d in enumerate(depth) if d == deepest))

    # -- joint sets ---------------------------------------------------------------------------
    @property
    def dof(self) -> int:
        """Number of actuated (independent) coordinates."""
        return len(self.actuated_names)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of all moving joints, in model order."""
        return tuple(j.name for j in self.joints)

    @property
    def actuated_names(self) -> tuple[str, ...]:
        """Names of the actuated joints, in model order."""
        return tuple(j.name for j in self.joints if j.actuated)

    @property
    def actuated_joints(self) -> tuple[Joint, ...]:
        """The actuated joints, in model order."""
        return tuple(j for j in self.joints if j.actuated)

    @property
    def free_names(self) -> tuple[str, ...]:
        """Joints with a coordinate of their own (not coupled): the actuated ones, and the passive
        joints of loops; equal to :attr:`actuated_names` for a mechanism without loops."""
        return tuple(j.name for j in self.joints if j.free)

    @property
    def coupling_matrix(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(G, c)`` with ``q_all = G @ q_free + c`` (linear couplings resolved), ``q_free`` the
        coordinates of :attr:`free_names` (the actuated joints when the model has no loops)."""
        index = {name: k for k, name in enumerate(self.free_names)}
        where = self.source or self.name
        n_all, n_act = len(self.joints), len(index)
        rows: dict[str, tuple[NDArray[np.float64], float]] = {}

        def resolve(name: str, chain: tuple[str, ...]) -> tuple[NDArray[np.float64], float]:
            if name in rows:
                return rows[name]
            if name in chain:
                raise ModelError(f"{where}: coupled joints form a cycle {' -> '.join(chain + (name,))}")
            joint = next((j for j in self.joints if j.name == name), None)
            if joint is None:
                raise ModelError(
                    f"{where}: coupling of '{chain[-1]}' refers to unknown joint '{name}'; "
                    f"joints are {list(self.joint_names)}"
                )
            if joint.coupling is None:
                row = np.zeros(n_act)
                row[index[name]] = 1.0
                rows[name] = (row, 0.0)
                return rows[name]
            row, offset = np.zeros(n_act), joint.coupling.offset
            for ref, coef in joint.coupling.coefficients.items():
                ref_row, ref_offset = resolve(ref, chain + (name,))
                row = row + coef * ref_row
                offset += coef * ref_offset
            rows[name] = (row, offset)
            return rows[name]

        g = np.zeros((n_all, n_act))
        c = np.zeros(n_all)
        for k, joint in enumerate(self.joints):
            g[k], c[k] = resolve(joint.name, ())
        return g, c

    def sampling_bounds(self) -> tuple[list[tuple[float, float]], list[float], list[float]]:
        """Per actuated joint: position range, velocity and acceleration bounds for sampling.

        Limits missing from the model default to ±pi rad / ±0.5 m, 2 rad/s (m/s) and
        10 rad/s² (m/s²).
        """
        pos, vel, acc = [], [], []
        for joint in self.actuated_joints:
            lim = joint.limits
            default = (-np.pi, np.pi) if joint.type == "revolute" else (-0.5, 0.5)
            pos.append(lim.position or default)
            vel.append(lim.velocity or 2.0)
            acc.append(lim.acceleration or 10.0)
        return pos, vel, acc

    # -- parameters ---------------------------------------------------------------------------
    @property
    def effort_scale(self) -> NDArray[np.float64]:
        """Per actuated joint, the factor from logged effort to joint torque."""
        return np.array([j.drive.effort_scale for j in self.actuated_joints])

    def with_drive_terms(
        self, friction: frozenset[str] | None = None, rotor_inertia: bool | None = None
    ) -> Robot:
        """Return a copy whose actuated joints model the given terms.

        Parameters
        ----------
        friction
            Friction terms (subset of :data:`FRICTION_TERMS`) for every actuated joint; nominal
            values already in the model are kept, new terms start at 0. ``None`` keeps the model's.
        rotor_inertia
            Whether every actuated joint gets an ``Ia`` column. ``None`` keeps the model's.
        """
        unknown = set(friction or ()) - set(FRICTION_TERMS)
        if unknown:
            raise ModelError(f"unknown friction terms {sorted(unknown)}; choose from {list(FRICTION_TERMS)}")
        if friction and "coulomb" in friction and friction & {"coulomb_positive", "coulomb_negative"}:
            raise ModelError("friction: 'coulomb' excludes 'coulomb_positive'/'coulomb_negative'; choose one")
        joints = []
        for joint in self.joints:
            if joint.actuated:
                if friction is not None:
                    terms = {t: joint.friction.terms.get(t, 0.0) for t in FRICTION_TERMS if t in friction}
                    joint = dataclasses.replace(joint, friction=dataclasses.replace(joint.friction, terms=terms))
                if rotor_inertia is not None:
                    joint = dataclasses.replace(
                        joint, drive=dataclasses.replace(joint.drive, model_rotor_inertia=rotor_inertia)
                    )
            joints.append(joint)
        return dataclasses.replace(self, joints=tuple(joints))


    @property
    def stribeck_joints(self) -> tuple[str, ...]:
        """Joints whose Stribeck speed is ``auto`` (chosen by ``ident fit``, :mod:`ident.estimation.stribeck`)."""
        return tuple(j.name for j in self.joints if "stribeck" in j.friction.terms and j.friction.stribeck_speed is None)

    def with_stribeck_speeds(self, speeds: dict[str, float]) -> Robot:
        """A copy whose joints named in ``speeds`` have those Stribeck speeds (rad/s or m/s).

        Raises
        ------
        ModelError
            A joint without a Stribeck term, or a speed that is not > 0.
        """
        modelled = {j.name for j in self.joints if "stribeck" in j.friction.terms}
        bad = [f"{n} ({v:g})" for n, v in speeds.items() if n not in modelled or not v > 0]
        if bad:
            raise ModelError(f"Stribeck speeds for {', '.join(bad)}: need a joint with a stribeck term and a speed > 0; "
                             f"joints with the term: {sorted(modelled)}")
        return dataclasses.replace(self, joints=tuple(
            dataclasses.replace(j, friction=dataclasses.replace(j.friction, stribeck_speed=float(speeds[j.name])))
            if j.name in speeds else j for j in self.joints))


def standard_names(index: int) -> list[str]:
    """Names of the ten inertial parameters of link ``index`` (1-based), e.g. ``ZZ2``."""
    return [f"{n}{index}" for n in INERTIAL_NAMES]


def move_shapes(shapes: tuple[Capsule, ...], rot: np.ndarray, pos: np.ndarray) -> tuple[Capsule, ...]:
    """Shapes expressed in the frame where a frame at ``(rot, pos)`` sits."""
    def move(p: tuple[float, float, float]) -> tuple[float, float, float]:
        x, y, z = rot @ np.asarray(p) + pos
        return float(x), float(y), float(z)
    return tuple(Capsule(move(c.a), move(c.b), c.radius) for c in shapes)
