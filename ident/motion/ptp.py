"""Point-to-point joint motions with a smooth polynomial profile (``--trajectory ptp:...``).

Every joint moves from ``q_start`` to ``q_end`` in ``duration`` seconds along the quintic
(minimum-jerk, Flash & Hogan 1985) profile ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` of the normalised
time ``u = t / duration``: zero velocity and acceleration at both ends, so the motion starts
and stops at rest. Before ``t = 0`` and after ``duration`` the joints rest at the ends. All
joints start and stop together (a synchronised move, as the pick-and-place motion of Teodorescu et al. 2016
§II-C: 1.5 s between two extremes of the workspace).

The text form is ``ptp:q_start;q_end;duration`` with comma-separated joint positions in the
model's joint order (rad or m), e.g. ``ptp:0,-1.2,0.5;0.8,0.3,-0.5;1.5``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ident.motion.trajectory import TrajectoryError

#: Prefix of the text form.
PREFIX = "ptp:"


@dataclass(frozen=True)
class PointToPoint:
    """A synchronised rest-to-rest move of every joint (module docstring)."""

    joint_names: tuple[str, ...]
    start: NDArray[np.float64]
    end: NDArray[np.float64]
    duration: float

    def evaluate(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Positions, velocities and accelerations at times ``t``, each ``(N, dof)``."""
        u = np.clip(np.asarray(t, dtype=float) / self.duration, 0.0, 1.0)[:, None]
        s = u**3 * (10 - 15 * u + 6 * u**2)
        ds = 30 * u**2 * (1 - u) ** 2 / self.duration
        dds = 60 * u * (1 - u) * (1 - 2 * u) / self.duration**2
        step = self.end - self.start
        return self.start + s * step, ds * step, dds * step


def parse_ptp(text: str, joint_names: Sequence[str]) -> PointToPoint:
    """The motion of a ``ptp:q_start;q_end;duration`` text (module docstring).

    Raises
    ------
    TrajectoryError
        Not three ``;``-separated parts, a wrong number of joint values, a value that is not a
        finite number, or a duration that is not positive.
    """
    body = text[len(PREFIX):] if text.startswith(PREFIX) else text
    parts = body.split(";")
    form = "ptp:q_start;q_end;duration (comma lists of joint positions, duration in s)"
    if len(parts) != 3:
        raise TrajectoryError(f"{text!r}: expected {form}")
    ends = []
    for label, part in zip(("q_start", "q_end"), parts[:2]):
        values = [v.strip() for v in part.split(",")]
        if len(values) != len(joint_names):
            raise TrajectoryError(f"{text!r}: {label} has {len(values)} values for {len(joint_names)} joints "
                                  f"{list(joint_names)}")
        ends.append(np.array([_number(v, text, label) for v in values]))
    duration = _number(parts[2].strip(), text, "duration")
    if duration <= 0:
        raise TrajectoryError(f"{text!r}: duration {duration:g} s must be > 0")
    return PointToPoint(tuple(joint_names), ends[0], ends[1], duration)


def _number(value: str, text: str, label: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise TrajectoryError(f"{text!r}: {label} value {value!r} is not a number") from None
    if not math.isfinite(x):
        raise TrajectoryError(f"{text!r}: {label} value {value!r} is not finite")
    return x
