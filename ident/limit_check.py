"""Where a joint motion leaves the model's limits (``ident simulate``, ``ident torque``, ``ident size``).

A motion given by hand (``ptp:q_start;q_end;duration``, a trajectory CSV, a design.json made
for other limits) can ask for what the robot cannot do: 5 m on a ±0.6 m rail, 489 N from a
300 N axis. The commands still compute what was asked (the numbers are right for that motion)
but say so: one :class:`LimitWarning` per kind of limit that is exceeded (position range,
velocity, acceleration, torque), naming every joint that exceeds it, by how much, when it is
worst and for how long it is beyond. Limits the model does not give are not checked; a value
on a limit is within it.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray

from .errors import IdentWarning
from .model import Robot

#: Kinds of limits, with the units of a revolute and of a prismatic joint.
_UNITS = {"position": ("rad", "m"), "velocity": ("rad/s", "m/s"), "acceleration": ("rad/s²", "m/s²"),
          "torque": ("N·m", "N")}


class LimitWarning(IdentWarning):
    """A motion leaves the model's joint limits (see the message)."""


def _beyond(t: NDArray[np.float64], x: NDArray[np.float64], lo: float, hi: float) -> tuple[int, float, float] | None:
    """Index of the worst sample of ``x`` outside ``[lo, hi]``, its excess and the time spent outside."""
    excess = np.maximum(x - hi, lo - x)
    outside = excess > 0
    if not outside.any():
        return None
    worst = int(np.argmax(excess))
    dt = np.diff(t, append=t[-1]) if len(t) > 1 else np.zeros(1)
    return worst, float(excess[worst]), float(dt[outside].sum())


def limit_messages(robot: Robot, t: NDArray[np.float64], q: NDArray[np.float64] | None = None,
                   dq: NDArray[np.float64] | None = None,
                   ddq: NDArray[np.float64] | None = None, tau: NDArray[np.float64] | None = None) -> list[str]:
    """One message per kind of limit the motion exceeds (module docstring); ``(N, dof)`` arrays
    in the robot's actuated-joint order at times ``t`` (s); ``None`` skips a kind."""
    t = np.asarray(t, dtype=float)
    out = []
    for kind, values in (("position", q), ("velocity", dq), ("acceleration", ddq), ("torque", tau)):
        if values is None:
            continue
        parts = []
        for k, joint in enumerate(robot.actuated_joints):
            limit = getattr(joint.limits, kind)
            if limit is None:
                continue
            lo, hi = limit if kind == "position" else (-limit, limit)
            found = _beyond(t, np.asarray(values)[:, k], lo, hi)
            if found is None:
                continue
            i, excess, span = found
            unit = _UNITS[kind][joint.type == "prismatic"]
            bound = f"range [{lo:.4g}, {hi:.4g}] {unit}" if kind == "position" else f"limit ±{hi:.4g} {unit}"
            parts.append(f"{joint.name} {values[i, k]:.4g} {unit} at t = {t[i]:.4g} s, {excess:.4g} {unit} beyond its "
                         f"{bound} (beyond it for {span:.3g} s of {t[-1] - t[0]:.3g} s)")
        if parts:
            out.append(f"the motion exceeds the model's {kind} limits: " + "; ".join(parts))
    return out


def warn_limits(robot: Robot, t: NDArray[np.float64], q: NDArray[np.float64] | None = None,
                dq: NDArray[np.float64] | None = None,
                ddq: NDArray[np.float64] | None = None, tau: NDArray[np.float64] | None = None) -> None:
    """Warn (:class:`LimitWarning`) once per kind of limit the motion exceeds (:func:`limit_messages`)."""
    for message in limit_messages(robot, t, q, dq, ddq, tau):
        warnings.warn(LimitWarning(message), stacklevel=2)
