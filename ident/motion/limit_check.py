"""Where a joint motion leaves the model's limits (``ident simulate``, ``ident torque``, ``ident size``).

A motion given by hand (``ptp:q_start;q_end;duration``, a trajectory CSV, a design.json made
for other limits) can ask for what the robot cannot do: 5 m on a ±0.6 m rail, 489 N from a
300 N axis. The commands still compute what was asked (the numbers are right for that motion)
but say so: one :class:`JointLimitWarning` per kind of limit that is exceeded (position range,
velocity, acceleration, torque), naming every joint that exceeds it, by how much, when it is
worst and for how long it is beyond. Limits the model does not give are not checked; a value
on a limit is within it.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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
                          tau: NDArray[np.float64] | None = None, chunk: int = CHUNK) -> None:
    """Warn once per kind of limit that a reference ``t -> (q, dq, ddq)`` exceeds at times ``t``
    (evaluated ``chunk`` samples at a time) or that torques ``tau`` at times ``tau_t`` exceed."""
    scan = LimitScan(robot)
    for first in range(0, len(t), chunk):
        part = t[first:first + chunk]
        scan.add(part, *reference(part))
    if tau is not None and tau_t is not None:
        scan.add(tau_t, tau=tau)
    scan.warn()
