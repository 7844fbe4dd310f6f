"""Trajectory specifications of ``ident simulate``, ``ident size`` and ``ident torque``.

A specification is ``'multisine'`` (random, within the limits), ``'ptp:q_start;q_end;duration'``
(rest to rest, minimum jerk: :mod:`ident.motion.ptp`), a ``design.json`` of ``ident design`` or a
trajectory CSV. Each becomes a reference ``t -> (q, dq, ddq)`` of the actuated joints and its
natural length. It lives beside the design because a ``design.json`` is read here
(:func:`excitation.files.read_design`), above the motion package.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import LoopSystem
from ident.models.robot import Robot
from ident.motion.ptp import PREFIX, parse_ptp
from ident.motion.simulate import platform_multisine, platform_reference, reachable_multisine
from ident.motion.task_space import PlatformKinematics
from ident.motion.trajectory import Multisine, check_nyquist, csv_reference, csv_spline

#: ``t -> (q, dq, ddq)`` of the actuated joints.
Reference = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]

#: Length of a random multisine when no duration is given, s.
MULTISINE_LENGTH = 60.0


def spec_file(spec: str) -> Path | None:
    """The file a specification reads (``None`` for ``'multisine'`` and ``ptp:``)."""
    return None if spec == "multisine" or spec.startswith(PREFIX) else Path(spec)


def reference(spec: str, robot: Robot, harmonics: int, base_frequency: float, rng: np.random.Generator,
              loops: LoopSystem | None, duration: float | None, rate: float) -> tuple[Reference, float]:
    """Reference trajectory ``t -> (q, dq, ddq)`` of the actuated joints and its natural length.

    A random multisine of a closed chain stays where the mechanism can go; for a platform robot
    it moves the platform (task space) and inverse kinematics gives the actuated motion, as does
    a CSV of platform coordinates.
    """
    if spec.startswith(PREFIX):
        move = parse_ptp(spec, robot.actuated_names)
        return move.evaluate, move.duration
    if spec == "multisine":
        check_nyquist(base_frequency, harmonics, rate, f"--base-frequency {base_frequency:g} with --harmonics {harmonics}")
        if loops is not None and robot.platform:
            pose = platform_multisine(robot, loops, base_frequency, harmonics, rng)
            length = MULTISINE_LENGTH if duration is None else duration
            return platform_reference(robot, loops, lambda t: pose.evaluate(t)[0], length, rate), length
        traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), base_frequency, harmonics, rng)
        return (traj if loops is None else reachable_multisine(traj, loops)).evaluate, MULTISINE_LENGTH
    return file_reference(spec, robot, loops, duration, rate)


def file_reference(spec: str, robot: Robot, loops: LoopSystem | None, duration: float | None,
                   rate: float) -> tuple[Reference, float]:
    """Reference ``t -> (q, dq, ddq)`` of the actuated joints from a design.json or a trajectory
    CSV (actuated joints, or a platform's coordinates: inverse kinematics), and its length.

    Raises
    ------
    ValueError
        A design.json made for other joints, or above the Nyquist frequency of ``rate``; an
        unreadable file (see :func:`excitation.files.read_design`, :func:`ident.motion.trajectory.csv_reference`).
    """
    if spec.lower().endswith(".json"):
        from excitation.files import read_design_space  # the design's modules (CasADi) only for a design.json

        traj, length, space = read_design_space(spec)
        if space == "platform":  # a platform multisine: inverse kinematics, exact derivatives
            if loops is None or traj.joint_names != robot.platform:
                raise ValueError(f"{spec}: designed for the platform coordinates {list(traj.joint_names)}, the model "
                                 f"has {list(robot.platform) or 'no platform'}")
            check_nyquist(traj.base_frequency, traj.harmonics, rate, spec, designed=True)
            length = length if duration is None else duration
            return PlatformKinematics(robot, loops).reference(traj, length, rate), length
        if traj.joint_names != robot.actuated_names:
            raise ValueError(f"{spec}: designed for joints {list(traj.joint_names)}, the model has {list(robot.actuated_names)}")
        check_nyquist(traj.base_frequency, traj.harmonics, rate, spec, designed=True)
        return traj.evaluate, length
    if loops is not None and robot.platform:
        spline, length = csv_spline(spec, robot.platform, required=False)
        if spline is not None:  # platform coordinates: inverse kinematics
            length = length if duration is None else duration
            return platform_reference(robot, loops, spline, length, rate), length
    return csv_reference(spec, robot.actuated_names)
