"""Synthetic joint logs with known truth: ``ident simulate``.

Torques come from the model's own regressor (``tau = Y(q, dq, ddq) @ p``, friction included).
Open loop, the robot follows the reference exactly. Closed loop, a PD + model-based
feedforward controller (:func:`default_controller`: the full model, friction included, as an
industrial controller compensates it; evaluated continuously, at every integration stage)
drives the forward dynamics ``ddq = M(q)^{-1} (tau - h(q, dq) - f)``, integrated with RK4: the
measured path deviates from the reference wherever the controller's torque is not the one the
reference needs (a start or a reversal at rest; everywhere with the rigid-body feedforward,
whose PD error carries the friction); ``M`` and ``h`` are evaluated through the regressor
(``M e_i = tau(q, 0, e_i) - tau(q, 0, 0)``), the one source of truth for the dynamics. The
actuated joints' Coulomb friction ``f`` is stick–slip (Karnopp, "Computer simulation of
stick-slip friction in mechanical dynamic systems", J. Dyn. Sys. Meas. Control 107, 1985, with
the reversals located as events within a step, :class:`_ClosedLoop`): a joint that comes to
rest stays there while its friction can hold it, as a real joint does, where integrating
``Fc·sign(dq)`` made the velocity chatter around zero at every reversal.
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
from ident.motion.trajectory import Multisine

Reference = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]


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


@dataclass(frozen=True)
class Controller:
    """PD + feedforward: ``tau = Y(q_ref, dq_ref, ddq_ref) p_ff + kp (q_ref - q) + kd (dq_ref - dq)``.

    ``feedforward`` is the controller's own parameter vector ``p_ff``
    (:func:`default_controller`: by default the full model, friction included).
    """

    kp: NDArray[np.float64]
    kd: NDArray[np.float64]
    feedforward: NDArray[np.float64]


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
    dof = regressor.dof
    mass = _mass_and_bias(regressor, params, regressor.coordinates(q)[0], np.zeros(dof))[0]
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
        q, dq, tau = _closed_loop(regressor, params, t, reference, controller)
    if not (np.isfinite(q).all() and np.isfinite(dq).all() and np.isfinite(tau).all()):
        raise SimulationError("the simulated positions, velocities or torques are not finite; check the trajectory "
                              "and, closed loop, that the model's mass matrix is positive definite")
    return measure(t, q, dq, tau, noise, rng)


#: A Coulomb joint slower than this at the start of an integration step (rad/s or m/s) is taken
#: to be at rest and tested for sticking (:class:`Coulomb`): 1/200 of ``ident fit``'s default
#: ``--min-speed`` (0.02) and a sixtieth of what a 20-bit encoder resolves in one 1 kHz sample
#: (6e-6 rad / 1 ms), so setting such a velocity to zero changes no logged sample visibly; a
#: reversal itself is found as an event (its velocity crossing zero within a step).
STICK_SPEED = 1e-4
#: Most friction events (velocity reversals, stick tests) handled within one integration step;
#: beyond it the step finishes in its last mode (a safeguard: a reversal takes one or two).
_EVENTS_PER_STEP = 16


@dataclass(frozen=True)
class Coulomb:
    """Coulomb and Stribeck friction of the actuated joints, taken out of the regressor for stick–slip.

    ``rest`` is the parameter vector without the actuated joints' ``Fc``/``Fcp``/``Fcn``/``Fst``
    columns (everything else, passive joints' Coulomb terms included, stays in the regressor);
    a joint sliding forwards at speed ``v`` meets the friction ``up`` (``Fc + Fcp``) plus the
    Stribeck term ``excess·exp(-|v/vs|^δ)`` (``Fst``, :func:`ident.dynamics.regressor.stribeck_shape`),
    backwards ``down`` (``Fc + Fcn``) plus the same term, and at rest it sticks while the friction
    that holds it lies within the static levels ``[-(down + excess), up + excess]`` (Karnopp 1985;
    the static level is ``Fs = Fc + Fst``, the Stribeck peak; ``Fst`` 0: static = Coulomb level).
    """

    rest: NDArray[np.float64]
    up: NDArray[np.float64]
    down: NDArray[np.float64]
    excess: NDArray[np.float64]
    speed: NDArray[np.float64]
    exponent: NDArray[np.float64]

    @classmethod
    def of(cls, regressor: Regressor, params: NDArray[np.float64]) -> Coulomb:
        """The actuated joints' Coulomb levels and Stribeck excesses in ``params`` (negative ones count as zero)."""
        rest = np.array(params, dtype=float)
        up, down, excess = np.zeros(regressor.dof), np.zeros(regressor.dof), np.zeros(regressor.dof)
        speed, exponent = np.ones(regressor.dof), np.ones(regressor.dof)
        for i, column in enumerate(regressor.columns):
            kind = column_kind(column.name)
            actuated = [regressor.joint_names.index(n) for n in (column.joint, *column.also) if n in regressor.joint_names]
            if kind in ("Fc", "Fcp", "Fcn", "Fst") and actuated:  # a shared level (share:) acts at every joint sharing it
                for j in actuated:
                    if kind == "Fst":
                        assert column.stribeck is not None
                        excess[j] = rest[i]
                        speed[j], exponent[j] = column.stribeck
                        continue
                    up[j] += rest[i] if kind != "Fcn" else 0.0
                    down[j] += rest[i] if kind != "Fcp" else 0.0
                rest[i] = 0.0
        return cls(rest, np.maximum(up, 0.0), np.maximum(down, 0.0), np.maximum(excess, 0.0), speed, exponent)

    @property
    def static(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The static levels forwards and backwards (``Fs = Fc + Fst``): the most friction can hold."""
        return self.up + self.excess, self.down + self.excess

    @property
    def sticky(self) -> NDArray[np.bool_]:
        """Joints that can stick (a static level above zero)."""
        up, down = self.static
        return (up > 0) | (down > 0)

    def torque(self, direction: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        """Friction torque of joints sliding in ``direction`` (+1, -1; 0 for none) at velocities ``v``."""
        stribeck = self.excess * np.exp(-np.abs(v / self.speed) ** self.exponent)
        return np.where(direction > 0, self.up + stribeck, 0.0) - np.where(direction < 0, self.down + stribeck, 0.0)


def _closed_loop(regressor: Regressor, params: NDArray[np.float64], t: NDArray[np.float64], reference: Reference,
                 ctl: Controller) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """PD + feedforward evaluated at every RK4 stage (continuous-time control), with stick–slip
    Coulomb friction on the actuated joints (:class:`_ClosedLoop`).

    The logged torque is the instantaneous command at each sample, so samples satisfy the
    dynamics exactly where no joint sticks; a zero-order-held command would instead lag the
    differentiated motion by half a sample and bias the fit.
    """
    loop = _ClosedLoop(regressor, params, t, reference, ctl)
    n, dof = len(t), regressor.dof
    q, dq, tau = np.empty((n, dof)), np.empty((n, dof)), np.empty((n, dof))
    x, v = loop.r_q[0].copy(), loop.r_dq[0].copy()
    sticky = loop.friction.sticky
    for k in range(n):
        v = np.where(sticky & (np.abs(v) < STICK_SPEED), 0.0, v)
        q[k], dq[k], tau[k] = x, v, loop.command(loop.stage(k), x, v)
        if k == n - 1:
            break
        x, v = loop.step(k, x, v)
    return q, dq, tau


@dataclass(frozen=True)
class _Mode:
    """Friction state over an integration (sub)step: which joints stick, and the direction in
    which every other Coulomb joint slides (its velocity's sign, or where it breaks away to; its
    friction torque follows from the velocity at each stage, :meth:`Coulomb.torque`)."""

    stuck: NDArray[np.bool_]
    direction: NDArray[np.float64]


#: One RK4 stage's reference: positions, velocities and feedforward torque.
_Stage = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


class _ClosedLoop:
    """The closed-loop forward dynamics ``M(q) ddq = tau - h(q, dq) - f`` with Karnopp stick–slip
    friction ``f`` on the actuated joints (:class:`Coulomb`; passive joints' Coulomb terms keep
    the regressor's ``sign`` law, being functions of the actuated velocities).

    A sliding joint's friction has its velocity's sign. Each RK4 step keeps that sign fixed; a
    joint whose velocity crosses zero within the step is an event: the step is cut at the
    crossing (linear interpolation of the velocity), the joint is put at rest and the stick test
    runs there. At rest (velocity zero, or below :data:`STICK_SPEED` at a step start) the joints
    that can stick are held (acceleration zero) and the reduced system of the others is solved;
    the friction a held joint then needs follows from its own row, and while it lies within
    ``[-down, up]`` the joint stays; otherwise the joint with the largest excess (relative to its
    level) breaks away in the direction of that friction, and the test repeats with the rest
    (a stuck joint constrains the others, and freeing one changes what the others need). The
    stick test runs at every step start, so a joint breaks away at most one step late.
    """

    def __init__(self, regressor: Regressor, params: NDArray[np.float64], t: NDArray[np.float64],
                 reference: Reference, ctl: Controller) -> None:
        self.regressor, self.reference, self.ctl, self.t = regressor, reference, ctl, t
        self.friction = Coulomb.of(regressor, params)
        self.h = t[1] - t[0]
        self.n = len(t)
        grid = np.concatenate([t, t[:-1] + self.h / 2])  # sample instants and step midpoints
        self.r_q, self.r_dq, r_ddq = reference(grid)
        # the instants and the midpoints are two motions (not one that jumps back)
        self.ff = np.vstack([regressor.torques(self.r_q[part], self.r_dq[part], r_ddq[part], ctl.feedforward)
                             for part in (slice(0, self.n), slice(self.n, None))])
        self.solved = regressor.coordinates(self.r_q[0])[0]  # closed chains: every stage continues from the last step
        self._last: tuple[tuple[bytes, bytes], tuple[NDArray[np.float64], NDArray[np.float64]]] | None = None

    def stage(self, i: int) -> _Stage:
        """Reference at grid point ``i`` (sample instants, then step midpoints)."""
        return self.r_q[i], self.r_dq[i], self.ff[i]

    def stages_at(self, times: NDArray[np.float64]) -> list[_Stage]:
        """Reference at arbitrary ``times`` (a cut step's stages)."""
        r_q, r_dq, r_ddq = self.reference(times)
        start = self.solved if self.regressor.loops is not None else None
        ff = self.regressor.torques(r_q, r_dq, r_ddq, self.ctl.feedforward, start=start)
        return [(r_q[i], r_dq[i], ff[i]) for i in range(len(times))]

    def command(self, stage: _Stage, x: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        """The controller's torque."""
        r_q, r_dq, ff = stage
        return ff + self.ctl.kp * (r_q - x) + self.ctl.kd * (r_dq - v)

    def _dynamics(self, x: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``M`` and ``h`` without the actuated Coulomb terms; the last state's are reused (a
        stick test and the first RK4 stage of a step share their state)."""
        key = (x.tobytes(), v.tobytes())
        if self._last is None or self._last[0] != key:
            coordinates = self.regressor.coordinates(x, self.solved)[0]
            self._last = (key, _mass_and_bias(self.regressor, self.friction.rest, coordinates, v))
        return self._last[1]

    def accel(self, stage: _Stage, x: NDArray[np.float64], v: NDArray[np.float64], mode: _Mode) -> NDArray[np.float64]:
        """Accelerations with the stuck joints held."""
        mass, bias = self._dynamics(x, v)
        rhs = self.command(stage, x, v) - bias - self.friction.torque(mode.direction, v)
        if not mode.stuck.any():
            return np.linalg.solve(mass, rhs)
        free = ~mode.stuck
        a = np.zeros_like(v)
        a[free] = np.linalg.solve(mass[np.ix_(free, free)], rhs[free])
        return a

    def settle(self, stage: _Stage, x: NDArray[np.float64], v: NDArray[np.float64], at_rest: NDArray[np.bool_]) -> _Mode:
        """Stick test of the joints ``at_rest`` (velocity zero; class docstring)."""
        f = self.friction
        direction = np.sign(v)
        stuck = at_rest.copy()
        if not stuck.any():
            return _Mode(stuck, direction)
        mass, bias = self._dynamics(x, v)
        rhs = self.command(stage, x, v) - bias
        up, down = f.static
        scale = np.maximum(np.maximum(up, down), np.finfo(float).tiny)
        while stuck.any():
            free = ~stuck
            a = np.zeros_like(v)
            a[free] = np.linalg.solve(mass[np.ix_(free, free)], (rhs - f.torque(direction, v))[free])
            hold = rhs - mass @ a  # friction that keeps each stuck joint at rest
            excess = np.where(stuck, np.maximum(hold - up, -down - hold) / scale, -np.inf)
            j = int(np.argmax(excess))
            if excess[j] <= 0:
                break
            stuck[j], direction[j] = False, np.sign(hold[j])
        return _Mode(stuck, direction)

    def _rk4(self, stages: list[_Stage], x: NDArray[np.float64], v: NDArray[np.float64], h: float,
             mode: _Mode) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        a1 = self.accel(stages[0], x, v, mode)
        a2 = self.accel(stages[1], x + h / 2 * v, v + h / 2 * a1, mode)
        a3 = self.accel(stages[1], x + h / 2 * (v + h / 2 * a1), v + h / 2 * a2, mode)
        a4 = self.accel(stages[2], x + h * (v + h / 2 * a2), v + h * a3, mode)
        return x + h * v + h**2 / 6 * (a1 + a2 + a3), v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)

    def step(self, k: int, x: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """State at sample ``k + 1`` from the state at sample ``k``, through the friction events."""
        if self.regressor.loops is not None:
            self.solved = self.regressor.coordinates(x, self.solved)[0]
        sticky = self.friction.sticky
        stages = [self.stage(k), self.stage(self.n + k), self.stage(k + 1)]
        mode = self.settle(stages[0], x, v, sticky & (v == 0))
        done = 0.0
        for _ in range(_EVENTS_PER_STEP):
            left = self.h - done
            x1, v1 = self._rk4(stages, x, v, left, mode)
            sliding = sticky & ~mode.stuck & (v != 0)
            crossed = sliding & (np.sign(v1) != np.sign(v))
            if not crossed.any():
                return x1, v1
            share = np.where(crossed, v / np.where(crossed, v - v1, 1.0), np.inf)
            first = share.min()
            reversing = crossed & (share <= first * (1 + 1e-9))
            cut = first * left
            x, v = self._rk4(self.stages_at(self.t[k] + done + np.array([0.0, cut / 2, cut])), x, v, cut, mode)
            v[reversing] = 0.0
            done += cut
            left = self.h - done
            stages = self.stages_at(self.t[k] + done + np.array([0.0, left / 2, left]))
            mode = self.settle(stages[0], x, v, sticky & (mode.stuck | reversing))
        return self._rk4(stages, x, v, self.h - done, mode)


def _mass_and_bias(regressor: Regressor, params: NDArray[np.float64], coordinates: NDArray[np.float64],
                   dq: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``M(q)`` and ``h(q, dq)`` from one regressor batch of ``dof + 2`` samples at the solved
    :meth:`~ident.dynamics.regressor.Regressor.coordinates` of ``q``."""
    dof = len(dq)
    dqs = np.zeros((dof + 2, dof))
    dqs[0] = dq
    acc = np.zeros((dof + 2, dof))
    acc[2:] = np.eye(dof)
    out = regressor.at(np.repeat(coordinates[None], dof + 2, axis=0), dqs, acc) @ params
    return (out[2:] - out[1]).T, out[0]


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
