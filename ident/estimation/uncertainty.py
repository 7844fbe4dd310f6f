"""Covariance of the estimated base parameters: classical, HAC (Newey–West) or moving-block bootstrap.

The estimate solves the weighted least-squares problem ``min ||W (tau - Y beta)||²`` (``W``: the
per-row weights of the estimator, ``1/sigma_j`` per joint for WLS, 1 for OLS, Huber weights for
IRLS; ``W`` is taken as fixed). With ``R`` its stacked triangular factor, the "bread" is
``(Yᵀ W² Y)^{-1} = R^{-1} R^{-T}`` (triangular solves, never the normal equations).

* ``classical``: ``s² R^{-1} R^{-T}``, ``s²`` the weighted residual variance: right when the
  weighted residuals of different rows are uncorrelated with equal variance. After the low-pass
  and the decimation of :mod:`ident.logs.processing` they are not (white torque noise filtered at 10 Hz
  and decimated to 2.5 samples per cut-off period keeps a lag-1 autocorrelation of 0.32), and
  model errors on real logs are coloured over seconds: classical σ are then too small.
* ``hac``: heteroskedasticity- and autocorrelation-consistent sandwich (Newey & West, "A simple,
  positive semi-definite, heteroskedasticity and autocorrelation consistent covariance matrix",
  Econometrica 55, 1987): with the score of sample ``t`` (all its joints),
  ``g_t = Σ_j w_tj² e_tj y_tj`` (``e`` the residual at the estimate, ``y_tj`` the base row),
  ``Ω = Γ_0 + Σ_{l=1..L} (1 - l/(L+1)) (Γ_l + Γ_lᵀ)``, ``Γ_l = Σ_t g_t g_{t-l}ᵀ`` within each log
  (Bartlett weights keep ``Ω`` positive semi-definite; samples of different logs are
  independent), and ``cov = n/(n-p) · B Ω B`` with ``B = R^{-1} R^{-T}``, ``n`` the joint rows,
  ``p`` the parameters (the degrees-of-freedom factor of the classical estimate). Summing the
  joints of a sample in ``g_t`` covers correlation between joints at the same instant. Default
  lags: the data-dependent rule of Andrews ("Heteroskedasticity and autocorrelation consistent
  covariance matrix estimation", Econometrica 59, 1991) for the Bartlett kernel with AR(1)
  models of the score components (:func:`andrews_lags`) of the first :data:`PILOT_SAMPLES`
  used samples (all of them in a shorter fit), at most :data:`MAX_LAGS` and :func:`lag_bound`:
  residuals coloured over longer times get more lags. ``--lags L`` above :func:`lag_bound` is
  refused: the scores at the estimate sum to zero (``Σ_t g_t = 0``, the normal equations), so
  their lag products are biased down by about ``L/T_k`` of ``Ω`` per log of ``T_k`` samples and
  ``Ω`` falls towards ``(Σ_t g_t)(Σ_t g_t)ᵀ = 0`` as ``L`` reaches the log's length (the 2-DOF
  pick-and-place robot's MY2 had σ 879 % with the rule's 7 lags on 481 used samples, 366 % with
  1000 lags and 36.6 % with 100000; on a 60 s, 1481-sample log the median σ was 0.98, 0.76, 0.50
  and 0.36 of the 10-lag σ at ``L = T/15, T/4, T/2, T``).
  The fixed rule ``floor(4 (T/100)^{2/9})`` (Newey & West 1994) gave 5 lags on the coloured-noise
  check of ``tests/estimation/test_uncertainty.py`` and covered the truth for only 88 % of the parameters.
* ``bootstrap``: moving-block bootstrap (Künsch, "The jackknife and the bootstrap for general
  stationary observations", Ann. Statist. 17, 1989): each draw rebuilds every log from blocks of
  ``b`` consecutive samples starting anywhere (uniformly, with replacement) until it is as long
  as the log, refits (weights fixed), and the covariance is that of the draws' estimates.
  Default block length: Politis & White's data-driven rule on the log's scores at the estimate
  (:func:`politis_white_block`, ``--block-length`` to give one); ``block_rule="cube-root"``
  gives ``b = ceil(T_log^{1/3})`` samples (the order of the optimal rate for variance
  estimation, Hall, Horowitz & Jing 1995), too short on real logs. Seeded
  :class:`numpy.random.Generator`. The default method of the library, chosen by
  ``bench/calibration.py``: on the Panda log fitted in two halves (64 base parameters, 243 used
  samples each), classical and HAC σ leave 33 % and 28 % of the parameters beyond ±2 of each
  other (HAC's scores are residuals at the estimate, which on short logs with many parameters
  are much smaller than the errors: its refits let the bootstrap see that), the bootstrap with
  ``T^{1/3}`` blocks 14 %, with Politis–White blocks 4.7 % (honest: 4.6 %).

Other estimating equations. An estimator whose estimate is not the least squares of the fit's
rows says how it solves its rows (its refine step's :class:`Equation` and the passes over them):
IDIM-IV's rows carry instruments (:class:`InstrumentedRows`), its scores are
``g_t = Σ_j w_tj² e_tj z_tj`` and HAC's sandwich ``(Zᵀ W² Y)^{-1} Ω (Yᵀ W² Z)^{-1}``, and a bootstrap
draw is its score sum with the whole fit's Jacobian (a just-identified IV re-solved on every draw
has no finite moments: :func:`ident.estimation.bootstrap.solve_draws`); DIDIM's rows are the
simulated ones (least squares of them); TLS gives its own refit of a draw
(:func:`ident.estimation.tls.refit_draws`). The lag and block rules, the
resampling and the streaming below are the same for all.

Dispatch and streaming. ``--uncertainty NAME`` names one entry of the table
:data:`ident.estimation.covariances.METHODS` (:func:`covariance`): :func:`classical`, :func:`hac`
here, :func:`ident.estimation.bootstrap.bootstrap`. HAC and the bootstrap need the rows again
once the estimate and its weights are known (HAC: the residuals at the estimate; the bootstrap:
the rows with the final weights); they visit them per log through
:class:`ident.estimation.passes.LogPasses` (from memory or by processing the log again; in this
process or on the Dask worker that holds the log) and combine small per-log results. HAC's lag
rule reads the scores of the pilot samples only (a pass that stops once it has them), then one
pass per log adds ``L + 1`` matrices ``p × p``, keeping the last ``L`` scores (cost
``O(T L p²)``). The bootstrap keeps, per segment of ``g`` consecutive samples, its rows' Gram
matrix in the coordinates whitened by the full fit's factor and its score sum
(:class:`ident.estimation.bootstrap.Segments`, ``p (p + 2)`` doubles); ``g`` is 1 unless the
segments would take more than :data:`ident.estimation.bootstrap.SEGMENT_BUDGET` bytes, in which
case it is the smallest power of 2 that fits, and blocks start at segment boundaries and span
``round(b / g)`` segments (at least one). A least-squares draw is an exact refit of its rows by a
``p × p`` solve (:func:`ident.estimation.bootstrap.bootstrap_covariance`; TLS's by its own
refit, IV's a first-order step, above); draws are summed in batches of
at most :data:`ident.estimation.bootstrap.DRAW_BATCH` bytes.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ident import defaults
from ident.estimation import covariances
from ident.estimation.least_squares import Estimate
from ident.estimation.passes import LogPasses, Replay
from ident.logs.processing import Rows

#: HAC: at most this many lags are chosen by the automatic rule.
MAX_LAGS = 64
#: HAC: the automatic rule looks at the scores of the first this many used samples.
PILOT_SAMPLES = 4096
#: What the calibration study (``bench/calibration.py``, default processing) found for each method,
#: recorded in ``fit.json``'s ``uncertainty.calibration`` and named in the report's notes.
CALIBRATION: dict[str, str] = {
    "classical": ("too small on filtered, decimated rows (bench/calibration.py: Panda log halves 67.2 % of 64 "
                  "parameters within ±2, honest 95.4 %; coloured-noise simulation 58.9 % within ±2σ)"),
    "hac": ("optimistic on short real logs (bench/calibration.py: Panda log halves 71.9 % of 64 parameters within ±2, "
            "honest 95.4 %; KR15 closed-loop simulation 98.3 % within ±3σ)"),
    "bootstrap": ("blocks given (bench/calibration.py: Panda log halves with 1 s blocks 96.9 % of 64 parameters "
                  "within ±2, with the default Politis–White blocks 95.3 %, honest 95.4 %)"),
    "bootstrap/politis-white": ("bench/calibration.py: Panda log halves 64.1 / 95.3 / 100 % of 64 parameters within "
                                "±1/±2/±3 (honest 68.3 / 95.4 / 99.7 %); coloured-noise simulation 66.7 / 92.9 / "
                                "99.4 %, KR15 closed-loop simulation 64.4 / 95.2 / 99.3 % within ±1/2/3σ"),
    "bootstrap/cube-root": ("short blocks (bench/calibration.py: Panda log halves 85.9 % of 64 parameters within ±2, "
                            "honest 95.4 %)"),
}


#: Recorded for a method the calibration study has not run (e.g. one added to the table).
UNCALIBRATED = "not studied by bench/calibration.py"


@dataclass(frozen=True)
class UncertaintySettings:
    """How to compute the covariance (module docstring).

    Parameters
    ----------
    method
        ``"classical"``, ``"hac"`` or ``"bootstrap"``.
    lags
        HAC: number of lags ``L`` (default: Andrews 1991's AR(1) rule, :func:`andrews_lags`).
    draws
        Bootstrap: number of draws (≥ 2).
    block_s
        Bootstrap: block length in seconds (default: by ``block_rule``).
    seed
        Bootstrap: seed of the random generator.
    block_rule
        Bootstrap, when ``block_s`` is not given: ``"politis-white"`` (data-driven,
        :func:`politis_white_block`) or ``"cube-root"`` (``ceil(T^{1/3})`` samples per log).

    Raises
    ------
    ValueError
        Unknown method or block rule, negative lags, fewer than 2 draws, a block length that is not > 0.
    """

    method: str = defaults.UNCERTAINTY
    lags: int | None = None
    draws: int = defaults.BOOTSTRAP_DRAWS
    block_s: float | None = None
    seed: int = 0
    block_rule: str = defaults.BOOTSTRAP_BLOCK_RULE

    def __post_init__(self) -> None:
        if self.method not in covariances.METHODS:
            raise ValueError(f"uncertainty method {self.method!r}: choose one of {', '.join(covariances.METHODS)}")
        if self.lags is not None and self.lags < 0:
            raise ValueError(f"HAC lags {self.lags}: must be ≥ 0 (0 gives the heteroskedasticity-consistent covariance)")
        if self.draws < 2:
            raise ValueError(f"bootstrap draws {self.draws}: need at least 2 to estimate a covariance (e.g. 200)")
        if self.block_s is not None and not (math.isfinite(self.block_s) and self.block_s > 0):
            raise ValueError(f"bootstrap block length {self.block_s} s: must be a finite number > 0")
        if self.block_rule not in defaults.BOOTSTRAP_BLOCK_RULES:
            raise ValueError(f"bootstrap block rule {self.block_rule!r}: choose one of {', '.join(defaults.BOOTSTRAP_BLOCK_RULES)}")


class RowWeights(Protocol):
    """Per-row weights of an estimator: ``(m, joints)`` multipliers of ``rows`` (0 where a joint row
    is not used), ``offset`` the position of the rows' first sample among the log's used samples."""

    def __call__(self, log: int, offset: int, rows: Rows) -> NDArray[np.float64]: ...

    def of_log(self, log: int) -> RowWeights:
        """The weights of log ``log`` alone, as a one-log pass asks for them (as log 0)."""


@dataclass(frozen=True)
class JointWeights:
    """``1 / sigma_j`` per joint (OLS: all 1), masked by the rows' ``keep``."""

    scales: NDArray[np.float64]

    def __call__(self, log: int, offset: int, rows: Rows) -> NDArray[np.float64]:
        """Weights of ``rows``."""
        return rows.keep / self.scales

    def of_log(self, log: int) -> JointWeights:
        """The same weights (they do not depend on the log)."""
        return self


@dataclass(frozen=True)
class Uncertainty:
    """A covariance and how it was computed (``details`` is recorded as ``fit.json``'s ``uncertainty``)."""

    covariance: NDArray[np.float64]
    details: dict[str, Any]


@dataclass(frozen=True)
class InstrumentedRows(Rows):
    """Rows of an instrumental-variable estimating equation ``Σ z_tj w_tj² (τ_tj − y_tj β) = 0``:
    the regressor rows ``yb`` and their instruments ``zb`` ``(m, dof, r)`` (IDIM-IV,
    :mod:`ident.estimation.closed_loop`); plain :class:`ident.logs.processing.Rows` are their own instruments."""

    zb: NDArray[np.float64] | None = None


def instruments(rows: Rows) -> NDArray[np.float64]:
    """The instruments of ``rows``: :attr:`InstrumentedRows.zb`, else the regressor rows (least squares)."""
    if isinstance(rows, InstrumentedRows) and rows.zb is not None:
        return rows.zb
    return rows.yb


@dataclass(frozen=True)
class Equation:
    """How an estimate solves its rows, as HAC and the bootstrap need it (the default: least squares).

    Attributes
    ----------
    instruments
        For rows with instruments (:class:`InstrumentedRows`, IDIM-IV): ``L`` whitening them,
        ``Z̃ = W Z L`` with ``Z̃ᵀ W Y R^{-1} = 1`` over the whole fit, so that
        ``(Zᵀ W² Y)^{-1} = R^{-1} Lᵀ`` (``None``: the rows are their own instruments, ``L = R^{-1}``).
    refit
        The estimator's own solve of a bootstrap draw from its rows' sums in the whitened
        coordinates, ``refit(gram, scores, residual_sq, limit) -> (good, steps)``
        (:func:`ident.estimation.bootstrap.solve_draws`, which ``None`` means; e.g. the total least
        squares of :func:`ident.estimation.tls.refit_draws`).
    """

    instruments: NDArray[np.float64] | None = None
    refit: Any = None


@dataclass(frozen=True)
class Fitted:
    """What a σ method is given besides its settings and the passes over the rows.

    Attributes
    ----------
    estimate
        The estimate: its values, its classical covariance ``s² R^{-1} R^{-T}`` and ``R^{-1}``
        of the weighted stacked rows.
    weights
        The estimator's row weights (fixed).
    rows
        Joint rows used (for the degrees-of-freedom factor).
    equation
        How the estimate solves the rows (default: least squares).
    """

    estimate: Estimate
    weights: RowWeights
    rows: int
    equation: Equation = field(default_factory=Equation)


def covariance(settings: UncertaintySettings, fitted: Fitted, passes: LogPasses) -> Uncertainty:
    """The covariance of ``fitted.estimate`` by ``settings.method``, dispatched through the one
    table of σ methods (:data:`ident.estimation.covariances.METHODS`), with its calibration
    recorded (:func:`calibrated`).

    Raises
    ------
    ValueError
        HAC lags above :func:`lag_bound`, or a bootstrap block longer than a quarter of a log.
    ident.errors.IdentifiabilityError
        Too many bootstrap draws do not identify every parameter.
    """
    return calibrated(covariances.get(settings.method).implementation()(settings, fitted, passes))


def classical(settings: UncertaintySettings, fitted: Fitted, passes: LogPasses) -> Uncertainty:
    """The classical covariance ``s² R^{-1} R^{-T}`` of the estimate (no pass over the rows)."""
    return Uncertainty(fitted.estimate.covariance, {"method": "classical"})


def hac(settings: UncertaintySettings, fitted: Fitted, passes: LogPasses) -> Uncertainty:
    """The HAC covariance (module docstring) from per-log sums: the pilot's lag products
    (:func:`log_pilot`) when the lags are not given, then the score autocovariances
    (:func:`log_autocovariances`, added over the logs: lags do not cross logs).

    Raises
    ------
    ValueError
        Lags above :func:`lag_bound`.
    """
    beta, weights = fitted.estimate.values, fitted.weights
    lags = settings.lags
    if lags is not None:
        check_lags(lags, passes.samples, passes.paths)
    else:
        shares = pilot_shares(passes.samples)
        products = [d for d in passes.per_log([
            functools.partial(log_pilot, weights=weights.of_log(i), beta=beta, share=share) if share > 0 else None
            for i, share in enumerate(shares)]) if d is not None]
        lags = choose_lags(sum(d0 for d0, _ in products), sum(d1 for _, d1 in products), sum(shares), passes.samples)
    gamma = passes.summed([functools.partial(log_autocovariances, weights=weights.of_log(i), beta=beta, lags=lags)
                           for i in range(passes.count)])
    return hac_covariance(gamma, fitted.estimate.r_inv, fitted.rows, settings, passes.rates, fitted.equation.instruments)


def calibrated(unc: Uncertainty) -> Uncertainty:
    """``unc`` with ``details`` saying whether it is the default covariance (method and, for the
    bootstrap, block rule) and how it fared in the calibration study (``bench/calibration.py``):
    ``default`` and ``calibration``."""
    method = unc.details["method"]
    key = f"{method}/{unc.details['block_rule']}" if method == "bootstrap" else method
    default = defaults.UNCERTAINTY + (f"/{defaults.BOOTSTRAP_BLOCK_RULE}" if defaults.UNCERTAINTY == "bootstrap" else "")
    return Uncertainty(unc.covariance, {**unc.details, "default": key == default,
                                        "calibration": CALIBRATION.get(key, CALIBRATION.get(method, UNCALIBRATED))})


def scores(rows: Rows, w: NDArray[np.float64], beta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``g_t = Σ_j w_tj² e_tj z_tj``, ``(m, p)``, ``e = τ − Y β`` and ``z`` the rows' :func:`instruments`
    (the regressor rows ``y`` for least squares)."""
    e = rows.tau - rows.yb @ beta
    return np.einsum("mj,mjp->mp", w * w * e, instruments(rows))


def andrews_lags(d0: NDArray[np.float64], d1: NDArray[np.float64], samples: int) -> int:
    """Andrews (1991)'s AR(1) plug-in for the Bartlett kernel, ``floor(1.1447 (α T)^{1/3})``.

    Each score component ``a`` is taken as AR(1) with ``ρ_a = d1[a] / d0[a]`` (its lag-1 over
    lag-0 products ``Σ g_ta g_(t-1)a`` and ``Σ g_ta²``, clipped to ±0.97) and weighted by the
    inverse of its innovation variance squared, ``w_a = σ_a^{-4}``, so that
    ``α = Σ 4 ρ_a² / ((1 - ρ_a)⁶ (1 + ρ_a)²) / Σ (1 - ρ_a)^{-4}`` does not depend on the
    parameters' units (unit weights let the components of largest magnitude decide: on the Panda
    they have ``ρ ≈ 0.1`` and gave 2 lags while a tenth of the components have ``ρ ≥ 0.85``).
    """
    ok = d0 > 0
    if not ok.any():
        return 0
    rho = np.clip(d1[ok] / d0[ok], -0.97, 0.97)
    alpha = np.sum(4 * rho**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)) / np.sum(1 / (1 - rho) ** 4)
    return int(math.floor(1.1447 * (alpha * samples) ** (1.0 / 3.0)))


@dataclass
class _Autocovariances:
    """``Γ_l = Σ_t g_t g_{t-l}ᵀ`` for ``l = 0..L`` within each segment of each log (lags do not
    cross a gap that splits a log, :mod:`ident.logs.processing`), accumulated chunk by chunk."""

    gamma: NDArray[np.float64]
    previous: dict[int, tuple[int, NDArray[np.float64]]] = field(default_factory=dict)

    def add(self, log: int, g: NDArray[np.float64], segment: int = 0) -> None:
        """Fold the next scores ``g`` ``(m, p)`` of ``log``'s ``segment``."""
        lags = len(self.gamma) - 1
        last, tail = self.previous.get(log, (segment, g[:0]))
        ext = np.vstack([tail if last == segment else g[:0], g])
        new = len(ext) - len(g)
        for lag in range(lags + 1):
            first = max(new, lag)
            if first < len(ext):
                self.gamma[lag] += ext[first:].T @ ext[first - lag : len(ext) - lag]
        self.previous[log] = (segment, ext[len(ext) - lags :] if lags else ext[:0])


def hac_covariance(gamma: NDArray[np.float64], r_inv: NDArray[np.float64], n_rows: int, settings: UncertaintySettings,
                   rates: Sequence[float], left: NDArray[np.float64] | None = None) -> Uncertainty:
    """The HAC covariance from the autocovariances ``Γ_0..Γ_L`` of the scores summed over the logs
    (per log: :func:`log_autocovariances`), ``R^{-1}`` of the weighted rows and the joint rows used;
    with instruments (:attr:`Equation.instruments` ``L``) the bread is ``(Zᵀ W² Y)^{-1} = R^{-1} Lᵀ``
    and the sandwich ``B Ω Bᵀ``."""
    p = len(r_inv)
    lags = len(gamma) - 1
    omega = gamma[0].copy()
    for lag in range(1, lags + 1):
        omega += (1.0 - lag / (lags + 1.0)) * (gamma[lag] + gamma[lag].T)
    bread = r_inv @ r_inv.T if left is None else r_inv @ left.T
    cov = n_rows / max(n_rows - p, 1) * (bread @ omega @ (bread if left is None else bread.T))
    cov = 0.5 * (cov + cov.T)
    return Uncertainty(cov, {"method": "hac", "kernel": "bartlett", "lags": lags,
                             "lag_rule": "andrews-ar1" if settings.lags is None else "given",
                             "lag_s": [lags / r for r in rates], "correction": "n/(n-p)"})


def lag_products(g: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``Σ g_t²`` and ``Σ g_t g_(t-1)`` per score component of one log's pilot scores (:func:`andrews_lags`)."""
    return np.sum(g * g, axis=0), np.sum(g[1:] * g[:-1], axis=0)


def choose_lags(d0: NDArray[np.float64], d1: NDArray[np.float64], pilot: int, samples: int | Sequence[int]) -> int:
    """The automatic HAC lags from the pilot's lag products summed over logs (``pilot`` samples
    of them), at most :data:`MAX_LAGS` and :func:`lag_bound` of the used ``samples`` per log
    (one number: the samples of a one-log fit)."""
    return min(andrews_lags(d0, d1, pilot), MAX_LAGS, lag_bound(samples))


def lag_bound(samples: int | Sequence[int]) -> int:
    """The most HAC lags for logs of ``samples`` used samples each: a quarter of their mean,
    ``T / (4 K)`` for ``K`` logs of ``T`` samples in all. The downward bias of ``Ω`` at the
    estimate, about ``L/T_k`` of each log's share (module docstring), is then about ``L K / T``:
    a quarter at the bound (measured: median σ 0.76 of the 10-lag σ at ``T/4`` on one log)."""
    counts = [int(samples)] if np.ndim(samples) == 0 else [int(n) for n in samples]  # type: ignore[arg-type]
    return max(sum(counts) // (4 * max(len(counts), 1)), 0)


def check_lags(lags: int, samples: Sequence[int], paths: Sequence[str] = ()) -> None:
    """Refuse ``--lags`` above :func:`lag_bound` of the fit's logs.

    Raises
    ------
    ValueError
        ``lags`` above the bound; the message gives the bound and the used samples.
    """
    bound = lag_bound(samples)
    if lags > bound:
        where = f"{len(samples)} logs of {sum(samples)} used samples in all" if len(samples) > 1 else \
            f"{sum(samples)} used samples" + (f" of {paths[0]}" if paths else "")
        raise ValueError(f"--lags {lags}: at most {bound} lags, a quarter of the used samples per log ({where}); "
                         "more lags bias the HAC σ towards 0; leave --lags out (Andrews' rule) or give at most "
                         f"{bound}")


def pilot_shares(samples: Sequence[int]) -> tuple[int, ...]:
    """Per log, how many of its first used samples the lag rule looks at (the first
    :data:`PILOT_SAMPLES` used samples, log by log)."""
    shares, left = [], PILOT_SAMPLES
    for n in samples:
        shares.append(min(n, left))
        left -= shares[-1]
    return tuple(shares)


class _Enough(Exception):
    """Stops a replay once the pilot has its samples."""


def log_pilot(replay: Replay, weights: RowWeights, beta: NDArray[np.float64], share: int
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One log's contribution to the lag rule: :func:`lag_products` of the scores of its first
    ``share`` used samples (:func:`pilot_shares`) at the estimate ``beta``; stops reading early."""
    parts: list[NDArray[np.float64]] = []
    offset = 0

    def push(rows: Rows) -> None:
        nonlocal offset
        parts.append(scores(rows, weights(0, offset, rows), beta))
        offset += len(rows.index)
        if offset >= share:
            raise _Enough

    try:
        replay(push)
    except _Enough:
        pass
    g = np.vstack(parts)[:share] if parts else np.zeros((0, len(beta)))
    return lag_products(g)


def log_autocovariances(replay: Replay, weights: RowWeights, beta: NDArray[np.float64], lags: int,
                        total: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """One log's ``Γ_l = Σ_t g_t g_{t-l}ᵀ``, ``l = 0..lags`` ``(lags + 1, p, p)``, at the estimate
    ``beta``, added to ``total`` (the other logs' sum so far, changed in place; ``None``: a new
    array): the sum over the logs is :func:`hac_covariance`'s input (lags do not cross logs)."""
    acov = _Autocovariances(np.zeros((lags + 1, len(beta), len(beta))) if total is None else total)
    offset = 0

    def push(rows: Rows) -> None:
        nonlocal offset
        acov.add(0, scores(rows, weights(0, offset, rows), beta), rows.segment)
        offset += len(rows.index)

    replay(push)
    return acov.gamma
