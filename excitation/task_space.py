"""``ident design --space platform``: the multisine on a platform's coordinates.

For a model written as a platform and legs the decision variables are the coefficients of a
multisine of the platform's pose coordinates ``p`` (scaled to order one like the joint-space
ones, :class:`excitation.problem.Basis`). At every grid point inverse kinematics gives the free
coordinates (each grid point continued from its solution at the previous evaluation), and the
actuated samples ``z_a = (q_a, q̇_a, q̈_a)`` are exact functions of ``z_p = (p, ṗ, p̈)``
(:class:`ident.motion.task_space.PlatformKinematics`). Everything the joint-space problem computes
from ``z_a`` (regressor, limits, torques, collisions, the loops' singularity, passive-joint
and cone margins, :mod:`excitation.problem`) is then unchanged; its derivatives with respect to
``z_a`` are pulled back to ``z_p`` through the exact per-point tangent ``∂z_a/∂z_p`` and then,
linearly, to the decision vector. The joint limits are no longer linear in the decision vector,
so they are only the soft-maximum rows (:attr:`TaskBasis.linear` is false), and the bounds on
the coefficients (:meth:`TaskBasis.box`) come from the actuated limits through the inverse
kinematics' Jacobian at the reference configuration, widened by :data:`REACH`: they only keep
the solver near the workspace, the limits themselves are the constraints.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import LoopError, LoopSystem
from ident.models.robot import Robot
from ident.motion.simulate import SimulationError, platform_multisine
from ident.motion.task_space import PlatformKinematics
from ident.motion.trajectory import Multisine

from excitation.loops import LoopGrid
from excitation.problem import Basis
from excitation.settings import DesignError, DesignSettings

#: Bounds on the platform coefficients: this many times the platform's reach along each
#: coordinate alone at the reference configuration (the Jacobian changes across the workspace).
REACH = 2.0
#: Samples of the actuated motion, ``(q, dq, ddq)``.
Samples = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


def check_platform(robot: Robot, rest: bool) -> None:
    """Refuse ``--space platform`` for a model without a platform, or with a start at rest.

    Raises
    ------
    DesignError
        The model is not written as a platform and legs, or ``rest`` (``--rest-at`` gives joint positions).
    """
    if not robot.platform or not robot.loops:
        raise DesignError(f"--space platform: {robot.source or robot.name} is not written as a platform and legs "
                          "(no 'platform:' key); use --space joints")
    if rest:
        raise DesignError("--rest-at gives joint positions: use it with --space joints")


class TaskBasis:
    """The map from the scaled decision vector (a platform multisine) to the actuated samples on
    the grid, with the derivatives pulled back through inverse kinematics (module docstring).

    Parameters
    ----------
    robot, loops
        A model written as a platform and legs and its loop system.
    settings
        The design's settings (grid, frequency, harmonics).
    limits
        Half position ranges, velocity and acceleration limits of the actuated joints.
    grid_loops
        The grid's forward-kinematics solver, started at every evaluation from the inverse
        kinematics' solution.

    Raises
    ------
    DesignError
        The model has no platform, the platform has not as many coordinates as actuated joints,
        or a start at rest is asked for (``--rest-at`` is given in joint space).
    """

    #: The samples are not linear in the decision vector (no linear joint-limit rows).
    linear = False

    def __init__(self, robot: Robot, loops: LoopSystem | None, settings: DesignSettings,
                 limits: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
                 grid_loops: LoopGrid | None) -> None:
        check_platform(robot, settings.rest is not None)
        assert loops is not None
        try:
            self.kin = PlatformKinematics(robot, loops)
        except ValueError as exc:
            raise DesignError(f"--space platform: {exc}") from None
        self.robot, self.loops, self.s, self.grid_loops = robot, loops, settings, grid_loops
        self.names = tuple(robot.platform)
        home = loops.home
        q_h, v_h, a_h = (np.zeros((1, loops.n_free)) + home, np.zeros((1, loops.n_free)), np.zeros((1, loops.n_free)))
        jac = self.kin.tangent(q_h, v_h, a_h)[0]
        n = len(self.names)
        h = np.abs(jac[:n, :n])  # |∂q_a/∂p| at the reference configuration
        with np.errstate(divide="ignore"):
            reach = [np.min(np.where(h > 0, lim[:, None] / h, np.inf), axis=0) for lim in limits]
        self.reach = tuple(REACH * r for r in reach)
        self.inner = Basis(np.arange(settings.grid) / (settings.grid * settings.frequency), settings.frequency,
                           settings.harmonics, home[list(self.kin.known)], self.reach[0], self.reach[1])
        self.mid, self.index, self.scale, self.size, self.phi = (self.inner.mid, self.inner.index, self.inner.scale,
                                                                 self.inner.size, self.inner.phi)
        self._q = np.tile(home, (settings.grid, 1))
        self._last: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None
        self._tangent: NDArray[np.float64] | None = None

    # -- the grid ---------------------------------------------------------------------------
    def samples(self, x: NDArray[np.float64]) -> Samples | None:
        """Actuated ``q, dq, ddq`` on the grid ``(K, n_a)`` each; ``None`` where inverse kinematics
        fails at a grid point (the platform leaves the workspace)."""
        p, dp, ddp = self.inner.samples(x)
        q, ok = self.kin.follow(p, self._q)
        if not ok.all():
            return None
        try:
            v, a = self.kin.motion(q, dp, ddp)
        except np.linalg.LinAlgError:
            return None
        self._q, self._last, self._tangent = q, (q, v, a), None
        if self.grid_loops is not None:
            self.grid_loops.reset(q)  # forward kinematics at the grid points starts at the solution
        act = list(self.loops.actuated)
        return q[:, act], v[:, act], a[:, act]

    def _chain(self) -> NDArray[np.float64]:
        """``∂z_a/∂z_p`` ``(K, 3 n_a, 3 n)`` at the last samples."""
        if self._tangent is None:
            assert self._last is not None, "derivatives before samples"
            self._tangent = self.kin.tangent(*self._last)
        return self._tangent

    def pullback(self, g: NDArray[np.float64]) -> NDArray[np.float64]:
        """Gradient with respect to ``x`` from the gradient ``g`` (K, 3 n_a) with respect to the
        actuated samples of the last :meth:`samples`."""
        return self.inner.pullback(np.einsum("ki,kic->kc", g, self._chain()))

    def pullback_rows(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        """Jacobian (rows, n) with respect to ``x`` from ``a`` (K, rows, 3 n_a), derivatives with
        respect to the actuated samples of the last :meth:`samples`."""
        return self.inner.pullback_rows(np.einsum("kri,kic->krc", a, self._chain()))

    def coefficients(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The platform multisine's coefficients ``(n, 1 + 2L)``."""
        return self.inner.coefficients(x)

    def box(self, *_limits: NDArray[np.float64]) -> NDArray[np.float64]:
        """Bounds on ``|x|`` from the platform's reach (module docstring; the actuated limits,
        tightened or not, are constraints)."""
        return self.inner.box(*self.reach)

    # -- trajectories -----------------------------------------------------------------------
    def evaluate(self, traj: Multisine, t: NDArray[np.float64]) -> Samples:
        """Actuated ``q, dq, ddq`` of a platform multisine at times ``t`` (exact derivatives).

        Raises
        ------
        ident.dynamics.closure.LoopError
            The platform leaves the workspace.
        """
        return self.kin.actuated(traj, t)

    def warm(self, traj: Multisine) -> None:
        """Start the grid's inverse kinematics from ``traj``'s poses, continued from the reference
        configuration (8 samples per grid interval); kept as they are if it leaves the workspace."""
        sub = 8
        t = np.arange(self.s.grid * sub) / (self.s.grid * sub * self.s.frequency)
        try:
            self._q = self.kin.positions(traj.evaluate(t)[0])[::sub]
        except LoopError:
            return

    def random_start(self, rng: np.random.Generator, shares: tuple[float, ...],
                     limits: tuple[NDArray[np.float64], NDArray[np.float64]],
                     accept: Callable[[Samples], bool]) -> Multisine:
        """A random platform multisine about the reference pose within the actuated position
        limits (:func:`ident.motion.simulate.platform_multisine`), its oscillation scaled so that
        the actuated velocities and accelerations use at most each share of ``limits`` in turn on
        a 100 Hz grid, until ``accept`` takes its actuated samples there.

        Raises
        ------
        DesignError
            No random platform multisine is reachable within the actuated position limits.
        """
        t = np.arange(int(np.ceil(100 / self.s.frequency))) / 100.0
        try:
            base = platform_multisine(self.robot, self.loops, self.s.frequency, self.s.harmonics, rng)
        except SimulationError as exc:
            raise DesignError(f"--space platform: {exc}") from None
        _, dq, ddq = self.evaluate(base, t)
        use = max(float(np.max(np.abs(dq) / limits[0])), float(np.max(np.abs(ddq) / limits[1])))
        traj = base
        for share in shares:
            scale = min(1.0, share / use)
            traj = Multisine(self.names, base.base_frequency, base.q0, base.a * scale, base.b * scale)
            try:
                if accept(self.evaluate(traj, t)):
                    break
            except LoopError:
                continue
        return traj
