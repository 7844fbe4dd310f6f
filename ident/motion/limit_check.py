"""Where a joint motion leaves the model's limits (``ident simulate``, ``ident torque``, ``ident size``).

A motion given by hand (``ptp:q_start;q_end;duration``, a trajectory CSV, a design.json made
for other limits) can ask for what the robot cannot do: 5 m on a ±0.6 m rail, 489 N from a
300 N axis. The commands still compute what was asked (the numbers are right for that motion)
but say so: one :class:`JointLimitWarning` per kind of limit that is exceeded (position range,
velocity, acceleration, torque), naming every joint that exceeds it, by how much, when it is
worst and for how long it is beyond. Limits the model does not give are not checked; a value
on a limit is within it.

A closed chain has limits beyond its actuated joints' (:class:`ClosureLimits`): the position
limits of its passive joints, the cones of its ball joints and a margin from singularities.
``ident design`` keeps a trajectory within them; ``ident simulate`` checks its log against the
same quantities and thresholds and warns (:class:`ClosureLimitWarning`) once per kind it leaves,
naming the first sample.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ident import defaults
from ident.dynamics.closure import LoopSystem
from ident.errors import IdentWarning
from ident.models.robot import Robot

#: Kinds of limits, with the units of a revolute and of a prismatic joint.
_UNITS = {"position": ("rad", "m"), "velocity": ("rad/s", "m/s"), "acceleration": ("rad/s²", "m/s²"),
          "torque": ("N·m", "N")}


#: Samples of a reference evaluated at once by :func:`warn_reference_limits`.
CHUNK = 1 << 16


class JointLimitWarning(IdentWarning):
    """A motion leaves the model's joint limits (see the message)."""


@dataclass
class _Worst:
    """The worst sample of one joint beyond one limit so far, and how many samples were beyond."""

    excess: float = 0.0
    value: float = 0.0
    time: float = 0.0
    count: int = 0


@dataclass
class _Seen:
    """Samples of one kind seen so far: how many, first and last time."""

    count: int = 0
    first: float = np.inf
    last: float = -np.inf


class LimitScan:
    """The worst excess of every joint over every kind of limit along a motion given in pieces
    (time order within a kind), so that a long motion need not be held whole."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.worst: dict[tuple[str, int], _Worst] = {}
        self.seen: dict[str, _Seen] = {}

    def add(self, t: NDArray[np.float64], q: NDArray[np.float64] | None = None, dq: NDArray[np.float64] | None = None,
            ddq: NDArray[np.float64] | None = None, tau: NDArray[np.float64] | None = None) -> None:
        """Fold samples at times ``t`` (s): ``(N, dof)`` arrays in the robot's actuated-joint order;
        ``None`` skips a kind."""
        t = np.asarray(t, dtype=float)
        for kind, values in (("position", q), ("velocity", dq), ("acceleration", ddq), ("torque", tau)):
            if values is None or not len(t):
                continue
            seen = self.seen.setdefault(kind, _Seen())
            seen.count, seen.first, seen.last = seen.count + len(t), min(seen.first, t[0]), max(seen.last, t[-1])
            for k, joint in enumerate(self.robot.actuated_joints):
                limit = getattr(joint.limits, kind)
                if limit is None:
                    continue
                lo, hi = limit if kind == "position" else (-limit, limit)
                x = np.asarray(values)[:, k]
                excess = np.maximum(x - hi, lo - x)
                beyond = int(np.count_nonzero(excess > 0))
                if not beyond:
                    continue
                worst = self.worst.setdefault((kind, k), _Worst())
                i = int(np.argmax(excess))
                if excess[i] > worst.excess:
                    worst.excess, worst.value, worst.time = float(excess[i]), float(x[i]), float(t[i])
                worst.count += beyond

    def messages(self) -> list[str]:
        """One message per kind of limit exceeded (module docstring)."""
        out = []
        for kind, seen in self.seen.items():
            spacing = (seen.last - seen.first) / max(seen.count - 1, 1)
            parts = []
            for k, joint in enumerate(self.robot.actuated_joints):
                worst = self.worst.get((kind, k))
                if worst is None:
                    continue
                limit = getattr(joint.limits, kind)
                unit = _UNITS[kind][joint.type == "prismatic"]
                bound = f"range [{limit[0]:.4g}, {limit[1]:.4g}] {unit}" if kind == "position" else f"limit ±{limit:.4g} {unit}"
                parts.append(f"{joint.name} {worst.value:.4g} {unit} at t = {worst.time:.4g} s, {worst.excess:.4g} {unit} "
                             f"beyond its {bound} (beyond it for {worst.count * spacing:.3g} s of "
                             f"{seen.last - seen.first:.3g} s)")
            if parts:
                out.append(f"the motion exceeds the model's {kind} limits: " + "; ".join(parts))
        return out

    def warn(self) -> None:
        """Warn (:class:`JointLimitWarning`) once per kind of limit exceeded."""
        for message in self.messages():
            warnings.warn(JointLimitWarning(message), stacklevel=2)


def warn_limits(robot: Robot, t: NDArray[np.float64], q: NDArray[np.float64] | None = None,
                dq: NDArray[np.float64] | None = None, ddq: NDArray[np.float64] | None = None,
                tau: NDArray[np.float64] | None = None) -> None:
    """Warn (:class:`JointLimitWarning`) once per kind of limit a motion held whole exceeds (:class:`LimitScan`)."""
    scan = LimitScan(robot)
    scan.add(t, q, dq, ddq, tau)
    scan.warn()


def warn_reference_limits(robot: Robot, reference: Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], ...]],
                          t: NDArray[np.float64], tau_t: NDArray[np.float64] | None = None,
                          tau: NDArray[np.float64] | None = None, chunk: int = CHUNK,
                          closure: ClosureLimits | None = None) -> list[str]:
    """Warn once per kind of limit that a reference ``t -> (q, dq, ddq)`` exceeds at times ``t``
    (evaluated ``chunk`` samples at a time) or that torques ``tau`` at times ``tau_t`` exceed; with
    ``closure``, also once per closed-chain limit it leaves (:class:`ClosureLimitWarning`, the
    passive joints solved along the reference from the reference configuration). Returns the
    messages.

    Raises
    ------
    ident.dynamics.closure.LoopError
        ``closure``: the loops cannot close along the reference.
    """
    scan = LimitScan(robot)
    loops = closure.loops if closure is not None else None
    solved, first, count = None, {}, dict.fromkeys(("singularity", "passive position", "cone"), 0)
    for start in range(0, len(t), chunk):
        part = t[start:start + chunk]
        motion = reference(part)
        scan.add(part, *motion)
        if loops is not None and closure is not None and len(part):
            q_free = loops.positions(motion[0], solved)
            solved = q_free[-1]
            for kind, (k, j, value, n) in closure.beyond(q_free).items():
                first.setdefault(kind, (start + k, float(part[k]), j, value))
                count[kind] += n
    if tau is not None and tau_t is not None:
        scan.add(tau_t, tau=tau)
    scan.warn()
    closed = [closure.message(kind, *first[kind], count[kind], len(t)) for kind in first] if closure is not None else []
    for message in closed:
        warnings.warn(ClosureLimitWarning(message), stacklevel=2)
    return scan.messages() + closed


class ClosureLimitWarning(IdentWarning):
    """A closed chain's motion leaves a passive joint's limits, a ball joint's cone or the
    singularity margin (see the message)."""


@dataclass(frozen=True)
class ClosureLimits:
    """A closed chain's limits besides its actuated joints' (module docstring).

    Attributes
    ----------
    loops
        The loop system (``None`` for a tree: no limits).
    passive, passive_names, lo, hi
        Indices among the free coordinates, names and position ranges of the passive joints
        with position limits.
    cone_names, cone_max
        The loops whose ball joint has a cone, and the cones' largest angles (rad).
    share, reference, bound
        The lowest singularity measure allowed (:meth:`ident.dynamics.closure.LoopSystem.conditioning`),
        ``bound = share * reference``, ``reference`` the measure at the reference configuration.
    """

    loops: LoopSystem | None
    passive: tuple[int, ...] = ()
    passive_names: tuple[str, ...] = ()
    lo: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    hi: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    cone_names: tuple[str, ...] = ()
    cone_max: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    share: float = defaults.SINGULARITY
    reference: float = 0.0

    @classmethod
    def of(cls, loops: LoopSystem | None, share: float = defaults.SINGULARITY) -> ClosureLimits:
        """The limits of a loop system's model; ``share`` of the reference singularity measure is kept."""
        if loops is None:
            return cls(None, share=share)
        free = [j for j in loops.robot.joints if j.free]
        limited = tuple(i for i in loops.passive if free[i].limits.position)
        lo, hi = np.array([free[i].limits.position for i in limited], dtype=float).reshape(-1, 2).T
        coned = loops.cone_loops
        return cls(loops, limited, tuple(free[i].name for i in limited), lo, hi, tuple(loop.name for loop in coned),
                   np.array([loop.cone.angle for loop in coned if loop.cone is not None]), share,
                   float(loops.conditioning(loops.home[None])[0]))

    @property
    def bound(self) -> float:
        """The lowest singularity measure allowed (0 for a tree)."""
        return self.share * self.reference

    def margins(self, q_free: NDArray[np.float64]) -> dict[str, tuple[tuple[str, ...], NDArray[np.float64]]]:
        """Per kind (``singularity``, ``passive position``, ``cone``, those the model has) the names
        of what is limited and the margins ``(N, n)`` at free coordinates ``q_free`` ``(N, n_free)``
        (negative: beyond; SI units)."""
        if self.loops is None:
            return {}
        measure = np.concatenate([self.loops.conditioning(q_free[k : k + CHUNK]) for k in range(0, len(q_free), CHUNK)])
        out = {"singularity": (("singularity measure",), (measure - self.bound)[:, None])}
        if self.passive:
            q = q_free[:, list(self.passive)]
            out["passive position"] = (self.passive_names, np.minimum(q - self.lo, self.hi - q))
        if self.cone_names:
            out["cone"] = (self.cone_names, self.cone_max - self.loops.cone_angles(q_free))
        return out

    def beyond(self, q_free: NDArray[np.float64]) -> dict[str, tuple[int, int, float, int]]:
        """Per kind of limit the samples ``q_free`` leave: the first sample beyond, the limited
        item most beyond there, its value there (measure, position or angle) and how many samples
        are beyond."""
        out = {}
        for kind, (_, margin) in self.margins(q_free).items():
            rows = np.flatnonzero((margin < 0).any(axis=1))
            if not len(rows):
                continue
            k = int(rows[0])
            j = int(np.argmin(margin[k]))
            if kind == "singularity":
                value = margin[k, 0] + self.bound
            else:
                value = q_free[k, self.passive[j]] if kind == "passive position" else self.cone_max[j] - margin[k, j]
            out[kind] = (k, j, float(value), len(rows))
        return out

    def message(self, kind: str, sample: int, time: float, item: int, value: float, count: int, total: int) -> str:
        """The line saying that a motion leaves a limit (:meth:`beyond`), first at ``sample`` (``time`` s)."""
        where = f"at sample {sample} (t = {time:.6g} s; {count} of {total} samples beyond)"
        if kind == "singularity":
            return (f"the motion comes closer to a singularity than ident design allows {where}: measure {value:.3g} < "
                    f"{self.bound:.3g} ({self.share:g} of its value {self.reference:.3g} at the reference configuration)")
        if kind == "passive position":
            return (f"the motion leaves passive joint {self.passive_names[item]}'s position limits "
                    f"[{self.lo[item]:.4g}, {self.hi[item]:.4g}] {where}: {value:.4g}")
        return (f"the motion leaves the cone of loop {self.cone_names[item]}'s ball joint ({self.cone_max[item]:.4g} rad) "
                f"{where}: {value:.4g} rad")
