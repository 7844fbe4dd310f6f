"""Closed-loop forward dynamics with stick–slip friction: the plant ``ident simulate --closed-loop`` integrates.

A PD + model-based feedforward controller (:class:`Controller`) drives the forward dynamics
``ddq = M(q)^{-1} (tau - h(q, dq) - f)``, integrated with RK4 (:class:`ClosedLoop`); ``M`` and
``h`` are evaluated through the regressor (:func:`mass_and_bias`: ``M e_i = tau(q, 0, e_i) -
tau(q, 0, 0)``), the one source of truth for the dynamics. The actuated joints' Coulomb and
Stribeck friction ``f`` (:class:`Coulomb`) is stick–slip (Karnopp, "Computer simulation of
stick-slip friction in mechanical dynamic systems", J. Dyn. Sys. Meas. Control 107, 1985, with
the reversals located as events within a step): a joint that comes to rest stays there while its
friction can hold it, as a real joint does, where integrating ``Fc·sign(dq)`` made the velocity
chatter around zero at every reversal. :mod:`ident.motion.compiled_loop` runs the same
integration in generated C.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.regressor import Regressor, column_kind

Reference = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]


@dataclass(frozen=True)
class Controller:
    """PD + feedforward: ``tau = Y(q_ref, dq_ref, ddq_ref) p_ff + kp (q_ref - q) + kd (dq_ref - dq)``.

    ``feedforward`` is the controller's own parameter vector ``p_ff``
    (:func:`default_controller`: by default the full model, friction included).
    """

    kp: NDArray[np.float64]
    kd: NDArray[np.float64]
    feedforward: NDArray[np.float64]



#: A Coulomb joint slower than this at the start of an integration step (rad/s or m/s) is taken
#: to be at rest and tested for sticking (:class:`Coulomb`): 1/200 of ``ident fit``'s default
#: ``--min-speed`` (0.02) and a sixtieth of what a 20-bit encoder resolves in one 1 kHz sample
#: (6e-6 rad / 1 ms), so setting such a velocity to zero changes no logged sample visibly; a
#: reversal itself is found as an event (its velocity crossing zero within a step).
STICK_SPEED = 1e-4
#: Most friction events (velocity reversals, stick tests) handled within one integration step;
#: beyond it the step finishes in its last mode (a safeguard: a reversal takes one or two).
EVENTS_PER_STEP = 16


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



@dataclass(frozen=True)
class _Mode:
    """Friction state over an integration (sub)step: which joints stick, and the direction in
    which every other Coulomb joint slides (its velocity's sign, or where it breaks away to; its
    friction torque follows from the velocity at each stage, :meth:`Coulomb.torque`)."""

    stuck: NDArray[np.bool_]
    direction: NDArray[np.float64]


#: One RK4 stage's reference: positions, velocities and feedforward torque.
Stage = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


class StepKernels(Protocol):
    """The numerical kernels of a step in another implementation (:mod:`ident.motion.compiled_loop`):
    the stick test (:meth:`ClosedLoop.settle`, returning the stuck joints and the directions) and one
    RK4 step in a friction mode (:meth:`ClosedLoop._rk4`)."""

    def settle(self, stage: Stage, x: NDArray[np.float64], v: NDArray[np.float64], at_rest: NDArray[np.bool_]
               ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]: ...

    def rk4(self, stages: Sequence[Stage], x: NDArray[np.float64], v: NDArray[np.float64], h: float,
            stuck: NDArray[np.bool_], direction: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...


class ClosedLoop:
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
        self.r_q, self.r_dq, self.r_ddq = reference(grid)
        # the instants and the midpoints are two motions (not one that jumps back)
        self.ff = np.vstack([regressor.torques(self.r_q[part], self.r_dq[part], self.r_ddq[part], ctl.feedforward)
                             for part in (slice(0, self.n), slice(self.n, None))])
        self.solved = regressor.coordinates(self.r_q[0])[0]  # closed chains: every stage continues from the last step
        self._last: tuple[tuple[bytes, bytes], tuple[NDArray[np.float64], NDArray[np.float64]]] | None = None
        #: Kernels that replace :meth:`settle` and :meth:`_rk4` (``None``: these, in Python).
        self.kernels: StepKernels | None = None

    def with_plant(self, params: NDArray[np.float64]) -> ClosedLoop:
        """This loop (grid, reference, controller and feedforward, not evaluated again) with the plant ``params``."""
        other = copy.copy(self)
        other.friction = Coulomb.of(self.regressor, params)
        other.solved = self.regressor.coordinates(self.r_q[0])[0]
        other._last, other.kernels = None, None
        return other

    def stage(self, i: int) -> Stage:
        """Reference at grid point ``i`` (sample instants, then step midpoints)."""
        return self.r_q[i], self.r_dq[i], self.ff[i]

    def stages_at(self, times: NDArray[np.float64]) -> list[Stage]:
        """Reference at arbitrary ``times`` (a cut step's stages)."""
        r_q, r_dq, r_ddq = self.reference(times)
        start = self.solved if self.regressor.loops is not None else None
        ff = self.regressor.torques(r_q, r_dq, r_ddq, self.ctl.feedforward, start=start)
        return [(r_q[i], r_dq[i], ff[i]) for i in range(len(times))]

    def command(self, stage: Stage, x: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        """The controller's torque."""
        r_q, r_dq, ff = stage
        return ff + self.ctl.kp * (r_q - x) + self.ctl.kd * (r_dq - v)

    def _dynamics(self, x: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``M`` and ``h`` without the actuated Coulomb terms; the last state's are reused (a
        stick test and the first RK4 stage of a step share their state)."""
        key = (x.tobytes(), v.tobytes())
        if self._last is None or self._last[0] != key:
            coordinates = self.regressor.coordinates(x, self.solved)[0]
            self._last = (key, mass_and_bias(self.regressor, self.friction.rest, coordinates, v))
        return self._last[1]

    def accel(self, stage: Stage, x: NDArray[np.float64], v: NDArray[np.float64], mode: _Mode) -> NDArray[np.float64]:
        """Accelerations with the stuck joints held."""
        mass, bias = self._dynamics(x, v)
        rhs = self.command(stage, x, v) - bias - self.friction.torque(mode.direction, v)
        if not mode.stuck.any():
            return np.linalg.solve(mass, rhs)
        free = ~mode.stuck
        a = np.zeros_like(v)
        a[free] = np.linalg.solve(mass[np.ix_(free, free)], rhs[free])
        return a

    def settle(self, stage: Stage, x: NDArray[np.float64], v: NDArray[np.float64], at_rest: NDArray[np.bool_]) -> _Mode:
        """Stick test of the joints ``at_rest`` (velocity zero; class docstring)."""
        if self.kernels is not None:
            return _Mode(*self.kernels.settle(stage, x, v, at_rest))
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

    def _rk4(self, stages: Sequence[Stage], x: NDArray[np.float64], v: NDArray[np.float64], h: float,
             mode: _Mode) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self.kernels is not None:
            return self.kernels.rk4(stages, x, v, h, mode.stuck, mode.direction)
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
        for _ in range(EVENTS_PER_STEP):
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


def _torques_at_rest(regressor: Regressor, params: NDArray[np.float64], coordinates: NDArray[np.float64],
                     dq: NDArray[np.float64]) -> NDArray[np.float64]:
    """``τ`` ``(N, dof + 2, dof)`` at ``(q, dq, 0)``, ``(q, 0, 0)`` and ``(q, 0, e_i)`` for each solved
    configuration of ``coordinates`` ``(N, ·)`` with velocities ``dq`` ``(N, dof)``: one regressor batch."""
    n, dof = len(coordinates), regressor.dof
    dqs = np.zeros((n, dof + 2, dof))
    dqs[:, 0] = dq
    acc = np.zeros((n, dof + 2, dof))
    acc[:, 2:] = np.eye(dof)
    out = regressor.at(np.repeat(coordinates, dof + 2, axis=0), dqs.reshape(-1, dof), acc.reshape(-1, dof)) @ params
    return out.reshape(n, dof + 2, dof)


def mass_and_bias(regressor: Regressor, params: NDArray[np.float64], coordinates: NDArray[np.float64],
                  dq: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``M(q)`` and ``h(q, dq)`` from one regressor batch of ``dof + 2`` samples at the solved
    :meth:`~ident.dynamics.regressor.Regressor.coordinates` of ``q`` (``M e_i = τ(q, 0, e_i) − τ(q, 0, 0)``)."""
    out = _torques_at_rest(regressor, params, coordinates[None], np.asarray(dq)[None])[0]
    return (out[2:] - out[1]).T, out[0]


def mass_matrices(regressor: Regressor, params: NDArray[np.float64], coordinates: NDArray[np.float64]) -> NDArray[np.float64]:
    """``M(q)`` ``(N, dof, dof)`` at the solved :meth:`~ident.dynamics.regressor.Regressor.coordinates`
    ``(N, ·)``, from one regressor batch (:func:`mass_and_bias` at rest, for every configuration)."""
    out = _torques_at_rest(regressor, params, coordinates, np.zeros((len(coordinates), regressor.dof)))
    return (out[:, 2:] - out[:, 1:2]).transpose(0, 2, 1)


#: RK4 steps are kept this short against the loop's fastest mode ``s``: ``h·|s|`` at most this.
#: RK4 is stable up to ``h·|s|`` ≈ 2.8 on the real and imaginary axes; 1 keeps a margin for the
#: stick–slip events and for the modes' change along the path (the KR15's true 20 Hz loop at 500 Hz: 0.6).
STEP_TIMES_MODE = 1.0


def fastest_mode(regressor: Regressor, params: NDArray[np.float64], ctl: Controller, q: NDArray[np.float64]) -> float:
    """The largest ``|s|`` (rad/s) of the PD loop linearised about rest, ``M(q) s² + Kd s + Kp = 0``,
    over the configurations ``q`` ``(N, dof)`` (a closed chain's solved along them from its home),
    or ``inf`` where ``M`` is not positive definite (the loop then diverges whatever the step).
    Viscous friction and the feedforward are left out: at industrial gains ``Kd`` dominates the damping."""
    dof = regressor.dof
    mass = mass_matrices(regressor, params, regressor.coordinates(q))
    mass = (mass + mass.transpose(0, 2, 1)) / 2
    if not np.all(np.linalg.eigvalsh(mass)[:, 0] > 0):
        return float("inf")
    state = np.zeros((len(mass), 2 * dof, 2 * dof))
    state[:, :dof, dof:] = np.eye(dof)
    state[:, dof:, :dof] = -np.linalg.solve(mass, np.broadcast_to(np.diag(ctl.kp), mass.shape))
    state[:, dof:, dof:] = -np.linalg.solve(mass, np.broadcast_to(np.diag(ctl.kd), mass.shape))
    return float(np.abs(np.linalg.eigvals(state)).max())

