"""The closed-loop estimators ``ident fit --estimator iv`` (IDIM-IV) and ``--estimator didim`` (DIDIM).

A robot identified while its own controller runs gives a regressor built from measured, noisy
positions whose noise reaches the torque through the controller: least squares is then biased
(errors in variables, more so at high gains). Both estimators simulate the closed loop again
with the current estimate as the plant, driven by the controller and reference of the
controller file (:mod:`ident.estimation.controller`), and process the simulated log exactly as
the measured one (same filter, differentiation and parallel filter), giving noise-free
base-regressor rows ``Y_s`` at the measured rows' samples:

* **IDIM-IV** (Janot, Vandanjon, Gautier, "A generic instrumental variable approach for
  industrial robot identification", IEEE TCST 22(1), 2014): ``Y_s`` are the instruments ``Z``;
  ``β = (Zᵀ Y)^{-1} Zᵀ τ`` with the measured ``Y`` and ``τ``, solved as its two-stage least-squares
  form: one QR of the stacked rows ``[Z | Y | τ]`` (joint ``j``'s rows divided by its residual
  scale ``s_j``, as WLS) gives ``Z = Q_z R_z``, ``G = Q_zᵀ Y`` and ``g = Q_zᵀ τ``, and ``G β = g`` is
  solved by a QR of ``G``. Its covariance ``s² (Zᵀ Y)^{-1} Zᵀ Z (Yᵀ Z)^{-1}`` is ``s² G^{-1} G^{-T}``,
  with ``s²`` the weighted residual variance of the measured rows.
* **DIDIM** (Gautier, Janot, Vandanjon, "A new closed-loop output error method for parameter
  identification of robot dynamics", IEEE TCST 21(2), 2013): the simulated torque is
  ``Y_s β`` (the simulated motion obeys the model), so a Gauss–Newton step on the torque output
  error ``τ − τ_s(β)`` with the sensitivity taken as ``Y_s`` is the weighted least squares of
  ``τ`` on ``Y_s``; its covariance is the classical ``s² (Y_sᵀ Y_s)^{-1}`` of that problem.

Both start from the WLS estimate (the controller file's ``start: wls``, the default) or from
the model's nominal (CAD) parameters projected on the base parameters (``start: cad``), re-estimate
the per-joint scales from the current residuals at every iteration, and iterate until the
predicted torques change by less than :data:`TOLERANCE`, ``‖R (β_k+1 − β_k)‖ / ‖R β_k+1‖`` (``R``
the weighted factor of the measured rows), or no parameter changes by more than
:data:`SIGMA_TOLERANCE` of its σ (a change well below σ is immaterial; on a noisy log the torque
rule alone may not be met: IV on the KR15 at 3 mrad of sensed noise still changed by 3e-5 of the
torques after 20 iterations). The iteration contracts fast: on the KR15 (``bench/closed_loop.py``,
1 to 6 mrad) each change was 15–60 times smaller than the one before (0.03–0.1σ, then
0.001–0.005σ), so stopping after a change below 0.1σ leaves the estimate within about 0.01σ of
the fixed point, at one simulation less per log. At most :data:`MAX_ITERATIONS` times (else
:class:`ident.estimation.robust.ConvergenceError`).

A diverging loop. An estimate that is not physically consistent (a mass matrix indefinite
along the path: the WLS fit or the IV solution of a noisy log) can make the simulated loop
diverge. A proposed estimate ``β_new`` whose loop diverges is then replaced by
``β_k + λ (β_new − β_k)``, ``λ`` halved while the loop diverges (at most :data:`MAX_HALVINGS`
times, then ``λ = 0``), with ``β_k`` the last estimate whose loop ran: the step-halving
safeguard of Gauss–Newton methods (Dennis & Schnabel, "Numerical Methods for Unconstrained
Optimization and Nonlinear Equations", 1983, ch. 6). For the WLS start, ``β_k`` is the CAD
parameters (a consistent plant the controller was tuned for), simulated themselves at
``λ = 0``. A proposal whose mass matrix is not positive definite along the reference counts
as diverging before it is simulated, and one whose PD loop is faster than RK4 at the simulation
rate can follow is integrated faster (:func:`ident.estimation.controller.integration_rate`),
except the start: it is first moved towards the anchor until its loop runs at the asked rate
(:meth:`_Loop.start`; the start decides the way to the fixed point, not the fixed point, and a
WLS fit of a noisy log is often light along some direction, which made the KR15's loop cost up
to 7 times more at the raised rate).
Convergence compares consecutive solves,
``β_new`` of this iteration and of the last (the same rule as above when no step was damped).
With damping the iteration can settle on an estimate whose own loop diverges, solved with the
simulated rows of the last plant that ran: for IV these are still instruments (noise-free,
correlated with the regressor: IV stays consistent whatever plant made them, Janot et al. 2014;
only its efficiency depends on them); for DIDIM the simulated motion of a plant that tracks
the reference. Every damped step is recorded (``fit.json``'s ``robust.damped``, the note); a
start whose loop diverges all the way (to the CAD parameters, or with them for ``start: cad``)
raises :class:`ident.estimation.controller.DivergenceError` saying what to check.

σ. ``--uncertainty classical`` reports the covariance above. HAC and the moving-block bootstrap
(the default) apply conditionally on the final instruments: the final estimate solves the
estimating equation ``Zᵀ W² (τ − Y β) = 0`` (IV, ``Z`` the rows of the last loop simulated) or
``Y_sᵀ W² (τ − Y_s β) = 0`` (DIDIM's last weighted least squares), so HAC sums the scores
``z_t e_t`` with the sandwich ``(ZᵀW²Y)^{-1} Ω (YᵀW²Z)^{-1}``; the bootstrap re-solves DIDIM's
least squares on every draw of blocks and, for IV, resamples the scores with the Jacobian
held at the whole fit's (a re-solved just-identified IV has no finite moments:
:func:`ident.estimation.bootstrap.solve_draws`; :mod:`ident.estimation.uncertainty`). Their passes over the rows (:class:`EquationPasses`) reuse
the last iteration's simulated rows of one log and simulate the other logs' last loops again
(deterministic: the same rows). The instruments'
own error, and the dependence of ``Z`` on the estimate, are not resampled.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ident.estimation.controller import (MAX_RATE_FACTOR, ClosedLoopModel, ControllerSpec, DivergenceError, RateError,
                                         check_segments, closed_loop_model, measured_rows, simulated_rows)
from ident.estimation.estimators import Refined
from ident.estimation.first_pass import BaseRows, base_rows
from ident.estimation.least_squares import MAX_CONDITION, Accumulator, Estimate, relative_std, residual_statistics, stacked_factor
from ident.estimation.passes import LogPasses, Replay
from ident.estimation.robust import ConvergenceError
from ident.estimation.uncertainty import Equation, InstrumentedRows, JointWeights
from ident.errors import IdentifiabilityError
from ident.logs.processing import Processing, Rows

#: Converged when the predicted torques change by less than this share (module docstring).
TOLERANCE = 1e-5
#: ... or when no parameter changes by more than this many of its σ (module docstring).
SIGMA_TOLERANCE = 0.1
#: At most this many iterations (solves; each simulates the loop once per log, more when a step is damped).
MAX_ITERATIONS = 20
#: A proposed estimate whose closed loop diverges is moved halfway back at most this many times (module docstring).
MAX_HALVINGS = 6

T = TypeVar("T")


@dataclass(frozen=True)
class ClosedLoopSettings:
    """What the closed-loop estimators need besides the rows: the controller bound to the model,
    the base rows of simulated samples, and the stopping rule."""

    model: ClosedLoopModel
    evaluate: BaseRows
    tolerance: float = TOLERANCE
    sigma_tolerance: float = SIGMA_TOLERANCE
    max_iterations: int = MAX_ITERATIONS


def settings(setup: Any, controller: ControllerSpec) -> ClosedLoopSettings:
    """The settings hook of ``iv`` and ``didim`` (:mod:`ident.estimation.estimators`)."""
    return ClosedLoopSettings(closed_loop_model(setup.robot, setup.regressor, controller),
                              base_rows(setup.regressor, setup.base))


def _fold(r: NDArray[np.float64], rows: NDArray[np.float64]) -> NDArray[np.float64]:
    """Triangular factor of ``r``'s rows and ``rows`` together."""
    return np.linalg.qr(np.vstack([r, rows]), mode="r")


def _simulated(replay: Replay, closed: ClosedLoopSettings, processing: Processing, params: NDArray[np.float64],
               duration: float, rate_hz: float, path: str, max_factor: float = MAX_RATE_FACTOR, start: float = 0.0
               ) -> list[tuple[Rows, NDArray[np.float64]]]:
    """One log's used rows, each chunk with the simulated rows of the closed loop with ``params`` at its
    samples (integrated at most ``max_factor`` times faster than asked; the log's rows start ``start`` s
    after the reference's ``t = 0``)."""
    rows = measured_rows(replay)
    check_segments(rows, path)
    index = np.concatenate([r.index for r in rows])
    order = np.argsort(index)
    sim = np.empty((len(index),) + rows[0].yb.shape[1:])
    sim[order] = simulated_rows(closed.model, closed.evaluate, processing, params, duration, rate_hz, index[order],
                                max_factor, start)
    bounds = np.cumsum([0] + [len(r.index) for r in rows])
    return [(chunk, sim[a:b]) for chunk, a, b in zip(rows, bounds[:-1], bounds[1:])]


def log_factors(replay: Replay, kind: str, closed: ClosedLoopSettings, processing: Processing, params: NDArray[np.float64],
                duration: float, rate_hz: float, path: str, max_factor: float = MAX_RATE_FACTOR, start: float = 0.0
                ) -> list[NDArray[np.float64]]:
    """One log's per-joint triangular factors of ``[Z | Y | τ]`` (``kind="iv"``) or ``[Y_s | τ]``
    (``"didim"``) over its used rows, the simulated rows from the closed loop with ``params``
    (:func:`_simulated`)."""
    pairs = _simulated(replay, closed, processing, params, duration, rate_hz, path, max_factor, start)
    dof, p = pairs[0][0].yb.shape[1:]
    width = (2 * p + 1) if kind == "iv" else (p + 1)
    factors = [np.zeros((0, width)) for _ in range(dof)]
    for chunk, zs in pairs:
        for j in range(dof):
            keep = chunk.keep[:, j]
            parts = [zs[keep, j], chunk.yb[keep, j]] if kind == "iv" else [zs[keep, j]]
            factors[j] = _fold(factors[j], np.column_stack([*parts, chunk.tau[keep, j]]))
    return factors


def equation_rows(replay: Replay, push: Callable[[Rows], None], kind: str, closed: ClosedLoopSettings,
                  processing: Processing, params: NDArray[np.float64], duration: float, rate_hz: float, path: str,
                  start: float = 0.0) -> None:
    """One log's rows of the final estimating equation, for the σ methods: IV's measured rows with the
    simulated rows of the closed loop with ``params`` as instruments
    (:class:`ident.estimation.uncertainty.InstrumentedRows`), DIDIM's rows with them as regressors."""
    for chunk, zs in _simulated(replay, closed, processing, params, duration, rate_hz, path, start=start):
        if kind == "iv":
            push(InstrumentedRows(**{f.name: getattr(chunk, f.name) for f in dataclasses.fields(chunk)}, zb=zs))
        else:
            push(dataclasses.replace(chunk, yb=zs))


def _through(replay: Replay, work: Callable[[Replay], T], rows: Callable[..., None]) -> T:
    """``work`` on the rows ``rows(replay, push)`` makes of a log's measured rows."""
    return work(functools.partial(rows, replay))


def _summed_through(replay: Replay, total: NDArray[np.float64] | None = None, *, work: Callable[..., NDArray[np.float64]],
                    rows: Callable[..., None]) -> NDArray[np.float64]:
    """A summed work (:meth:`ident.estimation.passes.LogPasses.summed`) on the rows ``rows`` makes."""
    return work(functools.partial(rows, replay), total=total)


@dataclass(frozen=True)
class EquationPasses:
    """The fit's passes (:class:`ident.estimation.passes.LogPasses`) with every log's rows those of
    the closed-loop estimate's equation (:func:`equation_rows`), made where the log's rows are (in
    this process or on its Dask worker): the simulated rows of the last iteration's loop, kept for
    one log (:attr:`ident.estimation.controller.ClosedLoopModel.last`), else that loop simulated
    again (deterministic: the same rows), so memory stays that of one log."""

    passes: LogPasses
    logs: tuple[Callable[..., None], ...]

    @property
    def count(self) -> int:
        """Number of logs."""
        return self.passes.count

    @property
    def samples(self) -> tuple[int, ...]:
        """Per log, the number of used samples."""
        return self.passes.samples

    @property
    def rates(self) -> tuple[float, ...]:
        """Per log, the rate of the used samples (Hz)."""
        return self.passes.rates

    @property
    def paths(self) -> tuple[str, ...]:
        """Per log, its path."""
        return self.passes.paths

    @property
    def in_memory(self) -> bool:
        """Whether the measured rows were read from memory."""
        return self.passes.in_memory

    def per_log(self, works: Sequence[Callable[[Replay], T] | None]) -> list[T | None]:
        """``works[i]`` on log ``i``'s equation rows."""
        return self.passes.per_log([None if work is None else functools.partial(_through, work=work, rows=rows)
                                    for work, rows in zip(works, self.logs)])

    def summed(self, works: Sequence[Callable[..., NDArray[np.float64]]]) -> NDArray[np.float64]:
        """``Σ_i works[i]`` over the equation rows."""
        return self.passes.summed([functools.partial(_summed_through, work=work, rows=rows)
                                   for work, rows in zip(works, self.logs)])


def _square(r: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """``R^{-1}`` of a square triangular factor and its condition number.

    Raises
    ------
    ident.errors.IdentifiabilityError
        Condition number above :data:`ident.estimation.least_squares.MAX_CONDITION`.
    """
    sv = scipy.linalg.svdvals(r)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    if not cond <= MAX_CONDITION:
        raise IdentifiabilityError(f"the simulated closed-loop rows do not excite every base parameter (condition "
                                   f"number {cond:.3g}); use a more exciting reference")
    return scipy.linalg.solve_triangular(r, np.eye(len(r))), cond


def solve(kind: str, joint_factors: Sequence[NDArray[np.float64]], scales: Sequence[float], p: int
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None, float]:
    """``β``, ``R^{-1}`` (the covariance's ``s² R^{-1} R^{-T}``), the instruments' whitening ``L``
    (IV: ``R_z^{-1} Q_g``, so that ``(Zᵀ Y)^{-1} = R^{-1} Lᵀ``,
    :attr:`ident.estimation.uncertainty.Equation.instruments`; DIDIM: ``None``) and the condition
    number of one IV or DIDIM solve from the per-joint factors, joint ``j``'s rows divided by ``scales[j]``."""
    stacked = np.linalg.qr(np.vstack([f / s for f, s in zip(joint_factors, scales)]), mode="r")
    left = None
    if kind == "iv":
        q_g, r_g = np.linalg.qr(stacked[:p, p:2 * p])  # G = Q_zᵀ Y
        rhs = q_g.T @ stacked[:p, 2 * p]                 # Q_gᵀ Q_zᵀ τ
        _square(stacked[:p, :p])  # the instruments excite every parameter
        left = scipy.linalg.solve_triangular(stacked[:p, :p], q_g)
    else:
        r_g, rhs = stacked[:p, :p], stacked[:p, p]
    r_inv, cond = _square(r_g)
    return scipy.linalg.solve_triangular(r_g, rhs), r_inv, left, cond


def _residual_sq(kind: str, acc: Accumulator, joint_factors: Sequence[NDArray[np.float64]], beta: NDArray[np.float64]
                 ) -> NDArray[np.float64]:
    """Per joint, ``‖τ_j − Y_j β‖²`` of the measured rows (IV) or the output error ``‖τ_j − Y_s,j β‖²`` (DIDIM)."""
    if kind == "iv":
        return np.array([f.residual_sq(beta) for f in acc.factors])
    p = len(beta)
    return np.array([float(np.sum((f[:, :p] @ beta - f[:, p]) ** 2)) for f in joint_factors])


def _merged(parts: Sequence[list[NDArray[np.float64]] | None]) -> list[NDArray[np.float64]]:
    """Per joint, the factor of every log's rows."""
    logs = [part for part in parts if part is not None]
    return [np.linalg.qr(np.vstack([log[j] for log in logs]), mode="r") for j in range(len(logs[0]))]


@dataclass(frozen=True)
class _Loop:
    """One fit's closed-loop simulations: per log, the pass that simulates the loop with an estimate."""

    kind: str
    problem: Any
    passes: LogPasses
    closed: ClosedLoopSettings

    def params(self, beta: NDArray[np.float64]) -> NDArray[np.float64]:
        """A standard parameter vector of the base parameters ``beta`` (``Y p = Y_b β``)."""
        params = np.zeros(len(self.problem.regressor.columns))
        params[list(self.problem.base.independent)] = beta
        return params

    def logs(self, what: Callable[..., Any], beta: NDArray[np.float64], **more: Any) -> list[Callable[..., Any]]:
        """Per log, ``what`` (:func:`log_factors` or :func:`equation_rows`) bound to the loop with ``beta``
        (and the keywords ``more``)."""
        return [functools.partial(what, kind=self.kind, closed=self.closed, processing=self.problem.settings,
                                  params=self.params(beta), start=float(part.info["start_s"]), duration=float(part.info["duration_s"]),
                                  rate_hz=float(part.info["rate_hz"]), path=str(part.info["path"]), **more)
                for part in self.problem.partials]

    def start(self, target: NDArray[np.float64], anchor: NDArray[np.float64] | None, what: str
              ) -> tuple[list[NDArray[np.float64]], NDArray[np.float64], float, str | None]:
        """:meth:`factors` of the start, first with every loop at the asked rate (a start that needs a
        faster integration is moved towards the anchor like one that diverges), else as :meth:`factors`."""
        try:
            return self.factors(target, anchor, what, max_factor=1.0)
        except DivergenceError:
            return self.factors(target, anchor, what)

    def factors(self, target: NDArray[np.float64], anchor: NDArray[np.float64] | None, what: str,
                ran: list[NDArray[np.float64]] | None = None, max_factor: float = MAX_RATE_FACTOR
                ) -> tuple[list[NDArray[np.float64]], NDArray[np.float64], float, str | None]:
        """The merged factors of the loop simulated with ``target``, else (it diverges or fails the
        plant checks of :func:`ident.estimation.controller.integration_rate`, with ``max_factor``) with
        ``anchor + λ (target − anchor)``, ``λ`` halved up to :data:`MAX_HALVINGS` times, then
        ``λ = 0``: the anchor's factors ``ran`` when its loop ran already (an iteration's last
        estimate), else the anchor simulated (the CAD parameters of the WLS start). Returns the
        factors, the estimate simulated, ``λ`` and why it is below 1 (``None`` when it is not):
        ``"rate"`` when every loop refused only needed a faster integration than allowed
        (:class:`ident.estimation.controller.RateError`), else ``"diverged"``.

        Raises
        ------
        ident.estimation.controller.DivergenceError
            Every loop diverged (``what``: the estimate's name, for the message).
        """
        step, why = 1.0, None
        while True:
            beta = target if anchor is None or step == 1.0 else anchor + step * (target - anchor)
            try:
                return _merged(self.passes.per_log(self.logs(log_factors, beta, max_factor=max_factor))), beta, step, why
            except DivergenceError as exc:
                why = "rate" if why in (None, "rate") and isinstance(exc, RateError) else "diverged"
                if anchor is None or step == 0.0:
                    raise DivergenceError(
                        f"--estimator {self.kind}: the closed loop simulated with {what}"
                        + (f", at {MAX_HALVINGS} points towards the model's nominal (CAD) parameters and with them"
                           if anchor is not None else "") + f" diverged ({exc}); check the controller file's gains, "
                        "reference and simulation_rate, and the model file's inertial parameters"
                        + (" (or give 'start: wls')" if anchor is None else "")) from None
                if step >= 0.5 ** (MAX_HALVINGS - 1):
                    step /= 2
                elif ran is not None:
                    return ran, anchor, 0.0, why
                else:
                    step = 0.0


def iterate(kind: str, acc: Accumulator, start: Estimate, passes: LogPasses, problem: Any, closed: ClosedLoopSettings
            ) -> Refined:
    """IDIM-IV (``kind="iv"``) or DIDIM (``"didim"``) from ``start`` (module docstring).

    Raises
    ------
    ident.estimation.robust.ConvergenceError
        Still changing after ``closed.max_iterations`` iterations.
    ident.estimation.controller.DivergenceError
        The closed loop diverges at the start, on the way to the CAD parameters and with them
        (module docstring).
    ValueError
        Logs with gaps or longer than the reference.
    """
    loop = _Loop(kind, problem, passes, closed)
    p, dof = len(acc.names), len(acc.joints)
    scales = np.array([start.weights[j] for j in acc.joints])
    rows = np.array([f.rows for f in acc.factors], dtype=float)
    nominal = problem.base.nominal_beta(problem.regressor.nominal)
    begin = closed.model.spec.start
    # the WLS start falls back towards the model's nominal parameters when its loop diverges
    factors, beta, step, reason = loop.start(start.values if begin == "wls" else nominal, nominal if begin == "wls" else None,
                                             "the WLS estimate" if begin == "wls" else "the model's nominal (CAD) parameters")
    damped = [{"iteration": 0, "step": step, "reason": reason}] if step < 1 else []
    changes: list[float] = []
    in_sigma: list[float] = []
    r_ref = stacked_factor(acc, list(scales))[0]
    previous = beta  # the last solve's estimate (the simulated one unless a step was damped)
    for iteration in range(1, closed.max_iterations + 1):
        new, r_inv, left, cond = solve(kind, factors, scales, p)
        changes.append(float(np.linalg.norm(r_ref @ (new - previous)) / max(np.linalg.norm(r_ref @ new), np.finfo(float).tiny)))
        res = _residual_sq(kind, acc, factors, new)
        cov = float(np.sum(res / scales**2)) / max(rows.sum() - p, 1.0) * (r_inv @ r_inv.T)
        std = np.sqrt(np.diag(cov))
        in_sigma.append(float(np.max(np.abs(new - previous) / np.maximum(std, np.finfo(float).tiny))))
        previous = new
        if changes[-1] < closed.tolerance or in_sigma[-1] < closed.sigma_tolerance:
            break
        if iteration == closed.max_iterations:
            raise ConvergenceError(
                f"--estimator {kind}: after {closed.max_iterations} iterations the parameters still changed by "
                f"{changes[-1]:.3g} of the torques (tolerance {closed.tolerance:g}) and up to {in_sigma[-1]:.3g} σ (tolerance "
                f"{closed.sigma_tolerance:g}; last changes {', '.join(f'{c:.2g}' for c in in_sigma[-4:])} σ"
                + (f"; {len(damped)} steps damped" if damped else "") + "); check that the controller file describes the "
                "controller and reference the robot ran")
        scales = np.maximum(np.sqrt(res / np.maximum(rows - p / dof, 1.0)), np.finfo(float).tiny)
        r_ref = stacked_factor(acc, list(scales))[0]
        factors, beta, step, reason = loop.factors(new, beta, f"the estimate of iteration {iteration}", factors)
        if step < 1:
            damped.append({"iteration": iteration, "step": step, "reason": reason})
    res_rms, rel, rel_raw = residual_statistics(acc, new)
    est = Estimate(acc.names, new, std, relative_std(std, new), cov, cond, start.samples, res_rms, rel, rel_raw,
                   start.estimator, {name: float(s) for name, s in zip(acc.joints, scales)}, r_inv)
    name = "IDIM-IV (instruments from the simulated closed loop)" if kind == "iv" else "DIDIM (closed-loop output error)"
    fell = (f"; {len(damped)} step(s) damped where the loop diverged or failed the plant checks (step "
            + ", ".join(f"{d['step']:.3g} at iteration {d['iteration']}" for d in damped) + ")") if damped else ""
    if damped and damped[-1]["iteration"] == len(changes) - 1:
        fell += ("; the last simulated rows come from the damped estimate (the undamped one's loop would "
                 + ("need a faster integration)" if damped[-1]["reason"] == "rate" else "diverge)"))
    details = {"method": kind, "iterations": len(changes), "changes": changes, "changes_sigma": in_sigma,
               "tolerance": closed.tolerance, "sigma_tolerance": closed.sigma_tolerance, "start": begin, "damped": damped,
               "controller": closed.model.spec.to_dict(),
               "note": f"{name}: from the {'WLS estimate' if begin == 'wls' else 'nominal (CAD) parameters'}, converged after "
                       f"{len(changes)} iterations (last change {changes[-1]:.2g} of the torques, "
                       f"{in_sigma[-1]:.2g} σ){fell}; controller {closed.model.spec.path}"}
    equation_passes = EquationPasses(passes, tuple(loop.logs(equation_rows, beta)))
    return Refined(est, JointWeights(scales), details, equation_passes, Equation(left))


def refine_iv(acc: Accumulator, start: Estimate, passes: LogPasses, problem: Any, closed: ClosedLoopSettings) -> Refined:
    """The refine step of ``--estimator iv``."""
    return iterate("iv", acc, start, passes, problem, closed)


def refine_didim(acc: Accumulator, start: Estimate, passes: LogPasses, problem: Any, closed: ClosedLoopSettings) -> Refined:
    """The refine step of ``--estimator didim``."""
    return iterate("didim", acc, start, passes, problem, closed)
