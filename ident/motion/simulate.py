"""Synthetic joint logs with known truth: ``ident simulate``.

Torques come from the model's own regressor (``tau = Y(q, dq, ddq) @ p``, friction included).
Open loop, the robot follows the reference exactly. Closed loop, a PD + model-based
feedforward controller (:func:`default_controller`: the full model, friction included, as an
industrial controller compensates it; evaluated continuously, at every integration stage)
drives the forward dynamics with stick–slip friction (:mod:`ident.motion.stick_slip`,
integrated in generated C by :mod:`ident.motion.compiled_loop` where it can be): the
measured path deviates from the reference wherever the controller's torque is not the one the
reference needs (a start or a reversal at rest; everywhere with the rigid-body feedforward,
whose PD error carries the friction).
Measurement defects are then applied: encoder quantisation and noise, torque noise,
time-stamp jitter and dropped samples. Everything random comes from the generator passed in.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import LoopError, LoopSystem
from ident.models.robot import Robot
from ident.dynamics.regressor import Regressor, column_kind
from ident.models.spatial import INERTIAL_NAMES
from ident.motion.compiled_loop import integrate
from ident.motion.stick_slip import ClosedLoop, Controller, Reference, mass_matrices
from ident.motion.trajectory import Multisine


#: Largest log ``simulate`` writes, in bytes of its sample arrays (time, positions, velocities,
#: torques in float64, with the working copies of the noise step): beyond it, split the log.
MAX_LOG_BYTES = 4 * 2**30


class SimulationError(ValueError):
    """A simulation request cannot be met (bad duration, rate or noise setting)."""


@dataclass(frozen=True)
class Noise:
    """Measurement defects (SI units; zero disables each).

    Raises
    ------
    SimulationError
        A negative or non-finite setting, a drop fraction outside [0, 1), negative encoder counts.
    """

    encoder_counts: int = 0          # counts per revolution (or per metre); 0: no quantisation
    position_std: float = 0.0        # rad or m
    velocity_std: float = 0.0        # rad/s or m/s
    torque_std: float = 0.0          # N·m or N, absolute
    torque_relative: float = 0.0     # fraction of each joint's RMS torque, added to torque_std
    jitter_std: float = 0.0          # s, time-stamp noise (kept monotonic)
    drop_fraction: float = 0.0       # fraction of samples repeated (missed packets)

    def __post_init__(self) -> None:
        options = {"position_std": "--position-noise", "velocity_std": "velocity noise", "torque_std": "--torque-noise-abs",
                   "torque_relative": "--torque-noise", "jitter_std": "--jitter"}
        for name, option in options.items():
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise SimulationError(f"{option} {value}: must be a finite number ≥ 0")
        if not 0 <= self.drop_fraction < 1:
            raise SimulationError(f"--drop {self.drop_fraction}: the fraction of dropped samples must be in [0, 1)")
        if self.encoder_counts < 0:
            raise SimulationError(f"--encoder-counts {self.encoder_counts}: must be ≥ 0 counts per revolution (0: no quantisation)")


def check_length(duration: float, rate_hz: float, dof: int) -> int:
    """Number of samples of a ``duration`` s log at ``rate_hz``, after checking both.

    Raises
    ------
    SimulationError
        Duration or rate not finite and positive, fewer than 2 samples, or a log too large for
        memory (:data:`MAX_LOG_BYTES`).
    """
    if not (np.isfinite(duration) and duration > 0):
        raise SimulationError(f"--duration {duration}: must be a finite number of seconds > 0")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise SimulationError(f"--rate {rate_hz}: must be a finite sample rate in Hz > 0")
    samples = duration * rate_hz
    if samples < 1:
        raise SimulationError(f"--duration {duration} s at --rate {rate_hz} Hz gives fewer than 2 samples; "
                              "lengthen the log or raise the rate")
    size = samples * 8 * (1 + 3 * dof) * 3
    if size > MAX_LOG_BYTES:
        raise SimulationError(f"--duration {duration} s at {rate_hz} Hz is {samples:.3g} samples ({size / 2**30:.3g} GiB "
                              f"in memory, more than {MAX_LOG_BYTES / 2**30:g} GiB); simulate several shorter logs")
    return int(round(samples)) + 1


def _shrunk(traj: Multisine, home: NDArray[np.float64], reachable: Callable[[NDArray[np.float64]], bool],
            attempts: int) -> Multisine | None:
    """``traj`` moved to ``home`` and shrunk (offset and amplitudes × 0.7 per attempt) until
    ``reachable`` accepts its positions at 200 points of a period; ``None`` if none does."""
    t = np.linspace(0.0, 1.0 / traj.base_frequency, 200, endpoint=False)
    for k in range(attempts):
        scale = 0.7**k
        candidate = dataclasses.replace(traj, q0=home + scale * (traj.q0 - home), a=scale * traj.a, b=scale * traj.b)
        try:
            if reachable(candidate.evaluate(t)[0]):
                return candidate
        except LoopError:
            continue
    return None


def platform_indices(robot: Robot) -> tuple[int, ...]:
    """Indices of a platform robot's pose coordinates among its free coordinates."""
    free = list(robot.free_names)
    return tuple(free.index(name) for name in robot.platform)


def reachable_multisine(traj: Multisine, loops: LoopSystem, attempts: int = 12) -> Multisine:
    """A multisine a closed-chain mechanism can follow: ``traj`` moved to the reference
    configuration and shrunk (amplitudes × 0.7 per attempt) until every sample of a period,
    checked at 200 points, solves away from singularities.

    Raises
    ------
    SimulationError
        No shrunk version is reachable (the reference configuration itself is too close to the
        workspace's border).
    """
    found = _shrunk(traj, loops.home[list(loops.actuated)], lambda q: loops.positions(q) is not None, attempts)
    if found is None:
        raise SimulationError("no multisine around the reference configuration is reachable; check the loops' home "
                              "positions and the actuated joints' limits")
    return found


#: Reach of a random platform multisine before it is shrunk to the workspace: m for translations,
#: rad for rotations, and the speeds and accelerations per unit (the actuated limits are checked).
PLATFORM_REACH = {"prismatic": (0.1, 0.5, 5.0), "revolute": (0.2, 1.0, 10.0)}


def platform_reference(robot: Robot, loops: LoopSystem, pose: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                       duration: float, rate_hz: float) -> Reference:
    """Actuated reference of a platform motion (task space): inverse kinematics on a grid at
    ``rate_hz`` over ``duration`` (continued from the reference configuration), then cubic splines
    of the actuated positions, whose derivatives are the velocities and accelerations.

    Parameters
    ----------
    robot, loops
        A model written as a platform and legs, and its loop system.
    pose
        ``t -> (N, n)`` platform coordinates (:attr:`ident.models.robot.Robot.platform` order).

    Raises
    ------
    ident.dynamics.closure.LoopError
        The platform leaves the workspace (the message names the sample).
    SimulationError
        The actuated joints leave their position limits.
    """
    from scipy.interpolate import CubicSpline

    known = platform_indices(robot)
    t = np.arange(int(np.ceil(duration * rate_hz)) + 3) / rate_hz
    q = loops.positions(pose(t), known=known)[:, list(loops.actuated)]
    for j, joint in enumerate(robot.actuated_joints):
        lim = joint.limits.position
        if lim is not None and (q[:, j].min() < lim[0] or q[:, j].max() > lim[1]):
            raise SimulationError(f"the platform motion drives {joint.name} to [{q[:, j].min():.4g}, {q[:, j].max():.4g}], "
                                  f"outside its limits [{lim[0]:g}, {lim[1]:g}]; reduce the platform motion")
    spline = CubicSpline(t, q, axis=0)

    def reference(times: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        tt = np.clip(np.asarray(times, dtype=float), 0.0, t[-1])
        return spline(tt), spline(tt, 1), spline(tt, 2)

    return reference


def platform_multisine(robot: Robot, loops: LoopSystem, base_frequency: float, harmonics: int,
                       rng: np.random.Generator, attempts: int = 12) -> Multisine:
    """A random multisine of a platform's pose coordinates about the reference configuration,
    shrunk (× 0.7 per attempt) until a period is reachable with the actuated joints inside their
    position limits (checked at 200 points).

    Raises
    ------
    SimulationError
        No shrunk version is reachable.
    """
    joints = {j.name: j for j in robot.joints}
    known = platform_indices(robot)
    reach = [PLATFORM_REACH[joints[name].type] for name in robot.platform]
    home = loops.home[list(known)]
    traj = Multisine.random_within(robot.platform, [(h - r[0], h + r[0]) for h, r in zip(home, reach)],
                                   [r[1] for r in reach], [r[2] for r in reach], base_frequency, harmonics, rng)
    lo, hi = np.array([j.limits.position or (-np.inf, np.inf) for j in robot.actuated_joints], dtype=float).T

    def within_limits(pose: NDArray[np.float64]) -> bool:
        q = loops.positions(pose, known=known)[:, list(loops.actuated)]
        return bool(np.all(q >= lo) and np.all(q <= hi))

    found = _shrunk(traj, home, within_limits, attempts)
    if found is None:
        raise SimulationError("no platform multisine around the reference configuration keeps the actuated joints "
                              "within their limits; check the platform's home pose and the limits")
    return found


def default_controller(regressor: Regressor, params: NDArray[np.float64], q: NDArray[np.float64],
                       bandwidth_hz: float = 5.0, friction_feedforward: bool = True) -> Controller:
    """PD gains giving each joint about ``bandwidth_hz`` with the inertia it sees at ``q``, and a
    model-based feedforward.

    Parameters
    ----------
    regressor, params
        The model and the parameter vector the controller knows (``ident simulate``: the truth).
    q
        Configuration whose mass matrix sets the gains (the reference's start).
    bandwidth_hz
        Bandwidth of each joint's PD loop.
    friction_feedforward
        ``True`` (default): the feedforward is the full model, rigid body, drive (rotor inertia)
        and friction terms, the model-based feedforward of industrial robot control built from
        the identified rigid-body and friction model (Abdellatif, Heimann and Grotjahn's chapter
        on model-based control of serial and parallel industrial robots, section 5);
        a reversing joint's Coulomb torque then flips with the reference's velocity instead of
        waiting for the PD error to build up: the joint rests for one sample and passes below
        0.02 rad/s as long as its reference does (``bench/defaults.py`` prints these times
        next to the real Panda log's). ``False``: the rigid-body terms only (every drive and
        friction column zeroed), leaving friction to the PD error, which held reversing KR15
        joints stuck for 33–233 ms (median per joint).
    """
    mass = mass_matrices(regressor, params, regressor.coordinates(q)[:1])[0]
    w = 2 * np.pi * bandwidth_hz
    inertia = np.maximum(np.diag(mass), 1e-3)
    rigid = np.array([column_kind(c.name) in INERTIAL_NAMES for c in regressor.columns])
    feedforward = np.array(params, dtype=float) if friction_feedforward else np.where(rigid, params, 0.0)
    return Controller(inertia * w**2, 2 * 0.7 * inertia * w, feedforward)


def simulate(
    regressor: Regressor,
    params: NDArray[np.float64],
    reference: Reference,
    duration: float,
    rate_hz: float,
    rng: np.random.Generator,
    noise: Noise = Noise(),
    controller: Controller | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Simulate a log.

    Parameters
    ----------
    regressor, params
        The model and the true parameter vector (e.g. ``regressor.nominal``).
    reference
        ``t -> (q, dq, ddq)`` of the reference trajectory, arrays ``(N, dof)``.
    duration, rate_hz
        Length (s) and sample rate (Hz) of the log.
    rng
        Seeded generator for every random defect.
    noise
        Measurement defects.
    controller
        ``None`` for open loop (the robot follows the reference exactly); gains for closed loop.

    Returns
    -------
    t, q, dq, tau
        Logged time stamps, positions, velocities and joint torques.

    Raises
    ------
    SimulationError
        Bad duration or rate (:func:`check_length`), or a reference that is not finite.
    """
    t = np.arange(check_length(duration, rate_hz, regressor.dof)) / rate_hz
    if controller is None:
        q, dq, ddq = reference(t)
        tau = regressor.torques(q, dq, ddq, params)
    else:
        q, dq, tau = integrate(ClosedLoop(regressor, params, t, reference, controller))
    check_finite(q, dq, tau)
    return measure(t, q, dq, tau, noise, rng)


def check_finite(q: NDArray[np.float64], dq: NDArray[np.float64], tau: NDArray[np.float64]) -> None:
    """Refuse a simulation that is not finite.

    Raises
    ------
    SimulationError
        A position, velocity or torque is not finite.
    """
    if not (np.isfinite(q).all() and np.isfinite(dq).all() and np.isfinite(tau).all()):
        raise SimulationError("the simulated positions, velocities or torques are not finite; check the trajectory "
                              "and, closed loop, that the model's mass matrix is positive definite")


def measure(t: NDArray[np.float64], q: NDArray[np.float64], dq: NDArray[np.float64], tau: NDArray[np.float64],
            noise: Noise, rng: np.random.Generator,
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Apply measurement defects to an exact log (new arrays; the inputs are not modified).

    Positions get noise then encoder quantisation, velocities and torques noise, time stamps
    jitter, and dropped packets repeat the previous sample.
    """
    q = q + noise.position_std * rng.standard_normal(q.shape)
    if noise.encoder_counts:
        step = 2 * np.pi / noise.encoder_counts
        q = np.round(q / step) * step
    dq = dq + noise.velocity_std * rng.standard_normal(dq.shape)
    sigma = noise.torque_std + noise.torque_relative * np.sqrt(np.mean(tau**2, axis=0))
    tau = tau + sigma * rng.standard_normal(tau.shape)
    if noise.jitter_std:
        dt = t[1] - t[0]
        jitter = np.clip(noise.jitter_std * rng.standard_normal(t.shape), -0.45 * dt, 0.45 * dt)
        jitter[0] = 0.0  # the log still starts at t[0]
        t = t + jitter
    if noise.drop_fraction:
        repeat = rng.random(len(t)) < noise.drop_fraction
        repeat[0] = False
        idx = np.arange(len(t))
        src = np.maximum.accumulate(np.where(repeat, 0, idx))  # a dropped packet repeats the last value
        q, dq, tau = q[src], dq[src], tau[src]
    return t, q, dq, tau
