"""Signal processing of joint logs before estimation.

Pipeline (all settings in :class:`Processing`, recorded in every result):

1. **Uniform resampling** at ``rate_hz`` (default: the log's median rate) by linear
   interpolation on the real time stamps, so irregular intervals and dropped packets do not
   distort derivatives.
2. **Zero-phase Butterworth low-pass** (``sosfiltfilt``, order ``order``, cut-off
   ``cutoff_hz``; ``None`` disables filtering, for noise-free data) of the positions;
   velocities and accelerations by fourth-order central differences of the filtered positions (or the logged velocities, filtered, with ``use_logged_velocity``). The
   ends are padded by odd reflection over several filter time constants so that the first and
   last seconds of a log stay usable.
3. The **same low-pass on the torques and on every regressor column** ("parallel filtering",
   Gautier 1997): ``tau`` and ``Y`` see the same filter, so the equation ``tau = Y beta`` still
   holds after filtering; then **decimation** by ``decimate`` (default: 2.5 samples per
   cut-off period, i.e. the cut-off at 0.8 times the decimated Nyquist frequency as in
   Gautier's procedure). Denser samples of the filtered signals have correlated residuals and
   make the least-squares σ optimistic: on the KR15 round trip, keeping 5 samples per period
   put the truth within ±3σ for only 94 % of the parameters, 2.5 samples for 99 %.
4. **Trimming of rest** at the start and end (all joints slower than ``rest_speed``) and
   optional exclusion, per joint, of samples slower than ``min_speed`` (Coulomb friction is
   ill-defined near zero velocity). A joint that stops sticks: its friction balances whatever
   torque is applied and the model's ``Fc·sign(dq)`` does not hold. The position filter and
   the parallel filter spread that error over neighbouring samples, so ``min_speed_guard``
   cut-off periods on each side of a slow sample are excluded too. KR15 closed-loop round trip
   (5 Hz PD servo, rigid-body feedforward, 1 % torque noise, 10 Hz cut-off, ``min_speed``
   0.05 rad/s, WLS, 10 noise seeds), share of base parameters whose truth is within ±3σ and
   largest noise-free bias in units of σ: no guard 88 % (bias 6σ, Coulomb and wrist inertia
   terms); 1 period 98.7 % (2.7σ); 2 periods 99.4 % (0.9σ); 3 periods 99.2 % (0.3σ) with a
   25 % larger median σ. The default is 2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.ndimage
import scipy.signal
from numpy.typing import NDArray

from . import defaults

#: Samples of margin per cut-off period used to pad filters and chunk overlaps.
_PERIODS_OF_MARGIN = 3.0


class SignalError(ValueError):
    """A log cannot be processed with the requested settings."""


@dataclass(frozen=True)
class Processing:
    """Signal-processing settings (see module docstring); SI units, Hz for rates."""

    cutoff_hz: float | None = defaults.CUTOFF_HZ
    order: int = defaults.FILTER_ORDER
    rate_hz: float | None = None
    decimate: int | None = None
    trim_rest: bool = True
    rest_speed: float = 0.02
    min_speed: float = 0.0
    use_logged_velocity: bool = False
    parallel_filter: bool = True
    min_speed_guard: float = defaults.MIN_SPEED_GUARD

    def __post_init__(self) -> None:
        if self.cutoff_hz is not None and not self.cutoff_hz > 0:
            raise SignalError(f"cutoff {self.cutoff_hz} Hz: must be > 0 (or None for no filtering)")
        if not 1 <= self.order <= 10:
            raise SignalError(f"filter order {self.order}: choose 1..10")
        if self.rate_hz is not None and self.cutoff_hz is not None and not self.rate_hz > 2 * self.cutoff_hz:
            raise SignalError(f"rate {self.rate_hz} Hz must exceed twice the cut-off ({self.cutoff_hz} Hz)")
        if self.decimate is not None and self.decimate < 1:
            raise SignalError(f"decimate {self.decimate}: must be ≥ 1")
        if not self.min_speed_guard >= 0:
            raise SignalError(f"min-speed guard {self.min_speed_guard}: must be ≥ 0 cut-off periods")

    def to_dict(self) -> dict[str, Any]:
        """Plain dictionary (for JSON)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Processing:
        """Inverse of :meth:`to_dict` (unknown keys rejected)."""
        names = {f.name for f in dataclasses.fields(cls)}
        extra = set(data) - names
        if extra:
            raise SignalError(f"unknown processing settings {sorted(extra)}; known: {sorted(names)}")
        return cls(**data)


@dataclass(frozen=True)
class Prepared:
    """Processed full-rate signals of one log, trimmed; rows are samples at ``rate_hz``.

    ``keep`` marks, per sample and joint, the rows to use for estimation (``min_speed``).
    ``decimate`` is the factor the estimation applies after parallel filtering.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    ddq: NDArray[np.float64]
    tau: NDArray[np.float64]
    tau_raw: NDArray[np.float64]
    keep: NDArray[np.bool_]
    rate_hz: float
    decimate: int
    notes: tuple[str, ...]


def margin_samples(settings: Processing, rate_hz: float) -> int:
    """Padding / overlap length: a few cut-off periods, in samples (2 without filtering)."""
    if settings.cutoff_hz is None:
        return 2
    return int(np.ceil(_PERIODS_OF_MARGIN * settings.order * rate_hz / settings.cutoff_hz))


def lowpass(x: NDArray[np.float64], rate_hz: float, settings: Processing) -> NDArray[np.float64]:
    """Zero-phase Butterworth low-pass along axis 0, padded by odd reflection (identity if no cut-off)."""
    if settings.cutoff_hz is None:
        return x
    sos = scipy.signal.butter(settings.order, settings.cutoff_hz, fs=rate_hz, output="sos")
    pad = min(margin_samples(settings, rate_hz), len(x) - 1)
    return scipy.signal.sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=pad)


def resample(t: NDArray[np.float64], rate_hz: float, *arrays: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Linear interpolation of ``(N, k)`` arrays onto a uniform grid starting at ``t[0]``."""
    n = int(np.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
    grid = t[0] + np.arange(n) / rate_hz
    out = [grid]
    for a in arrays:
        out.append(np.column_stack([np.interp(grid, t, a[:, j]) for j in range(a.shape[1])]))
    return tuple(out)


def log_rate(t: NDArray[np.float64]) -> float:
    """Median sample rate of a time column, Hz."""
    dt = np.diff(t)
    return float(1.0 / np.median(dt[dt > 0]))


def prepare(t: NDArray[np.float64], q: NDArray[np.float64], dq: NDArray[np.float64] | None,
            tau: NDArray[np.float64], settings: Processing, source: str = "log") -> Prepared:
    """Resample, filter, differentiate and trim one log (steps 1, 2 and 4 of the module doc).

    Parameters
    ----------
    t, q, dq, tau
        Time stamps ``(N,)``, positions, velocities (or ``None``) and joint torques ``(N, dof)``.
    settings
        Processing settings.
    source
        Name of the log, for messages.

    Raises
    ------
    SignalError
        The log is too short for the filter, or nothing moves.
    """
    rate = settings.rate_hz or float(np.round(log_rate(t)))
    if settings.cutoff_hz is not None and not rate > 2 * settings.cutoff_hz:
        raise SignalError(
            f"{source}: sample rate {rate:g} Hz is too low for a {settings.cutoff_hz:g} Hz cut-off; lower --cutoff below {rate / 2:g} Hz"
        )
    notes = []
    gaps = np.diff(t) > 5.0 / rate
    if np.any(gaps):
        notes.append(f"{int(gaps.sum())} gaps longer than 5 samples bridged by interpolation (longest {np.diff(t).max():.3g} s)")
    use_dq = settings.use_logged_velocity and dq is not None
    arrays = (q, tau) + ((dq,) if use_dq else ())
    grid, *res = resample(t - t[0], rate, *arrays)  # relative times: full precision for epoch stamps
    grid = grid + t[0]
    q_u, tau_u = res[0], res[1]
    need = 2 * margin_samples(settings, rate)
    if len(grid) < need:
        raise SignalError(
            f"{source}: {len(grid)} samples ({grid[-1] - grid[0]:.3g} s) are fewer than the {need} the filter needs "
            f"at {settings.cutoff_hz:g} Hz; record a longer log or raise --cutoff"
        )
    qf = lowpass(q_u, rate, settings)
    dqf = lowpass(res[2], rate, settings) if use_dq else derivative(qf, rate)
    ddqf = derivative(dqf, rate)
    tauf = lowpass(tau_u, rate, settings)
    lo, hi = 0, len(grid)
    if settings.trim_rest:
        moving = np.flatnonzero(np.any(np.abs(dqf) > settings.rest_speed, axis=1))
        if len(moving) == 0:
            raise SignalError(f"{source}: no joint moves faster than {settings.rest_speed:g} rad/s; nothing to identify")
        lo, hi = int(moving[0]), int(moving[-1]) + 1
        if lo > 0 or hi < len(grid):
            notes.append(f"trimmed {lo / rate:.3g} s of rest at the start and {(len(grid) - hi) / rate:.3g} s at the end")
    # filter transient (measured ≤ 1e-4 rad/s² beyond it), or the stencil's reach without a filter
    edge = 4 if settings.cutoff_hz is None else int(np.ceil(settings.order * rate / settings.cutoff_hz))
    if lo < edge or hi > len(grid) - edge:
        notes.append(f"dropped up to {edge / rate:.3g} s at each end where the log starts or ends in motion (filter transient)")
        lo, hi = max(lo, edge), min(hi, len(grid) - edge)
    sl = slice(lo, hi)
    keep = _fast_rows(dqf, rate, settings)[sl]
    if settings.min_speed > 0:
        notes.append(f"excluded {100 * (1 - keep.mean()):.1f} % of joint rows slower than {settings.min_speed:g} "
                     f"or within {settings.min_speed_guard:g} cut-off periods of such a row")
    decimate = settings.decimate or (1 if settings.cutoff_hz is None else max(1, int(rate // (2.5 * settings.cutoff_hz))))
    return Prepared(grid[sl], qf[sl], dqf[sl], ddqf[sl], tauf[sl], tau_u[sl], keep, rate, decimate, tuple(notes))


def _fast_rows(dq: NDArray[np.float64], rate_hz: float, settings: Processing) -> NDArray[np.bool_]:
    """Per sample and joint: at least ``min_speed`` and no slower sample within the guard."""
    slow = np.abs(dq) < settings.min_speed
    if settings.min_speed <= 0:
        return ~slow
    reach = 2 if settings.cutoff_hz is None else rate_hz / settings.cutoff_hz  # stencil, or one cut-off period
    guard = int(np.ceil(settings.min_speed_guard * reach))
    return ~scipy.ndimage.maximum_filter1d(slow, size=2 * guard + 1, axis=0, mode="nearest")


def derivative(x: NDArray[np.float64], rate_hz: float) -> NDArray[np.float64]:
    """Time derivative along axis 0 of uniformly sampled data.

    Fourth-order central differences ``(-x[k+2] + 8 x[k+1] - 8 x[k-1] + x[k-2]) / 12h`` inside,
    second-order one-sided differences at the two first and last samples.
    """
    h = 1.0 / rate_hz
    out = np.gradient(x, h, axis=0, edge_order=2)
    if len(x) >= 5:
        out[2:-2] = (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * h)
    return out


def filtered_chunks(
    evaluate: Callable[[slice], NDArray[np.float64]], n: int, prepared: Prepared, settings: Processing, chunk: int = 20_000,
) -> Iterator[tuple[NDArray[np.intp], NDArray[np.float64]]]:
    """Parallel-filter and decimate a long signal computed chunk by chunk.

    Parameters
    ----------
    evaluate
        Returns the signal (e.g. regressor rows ``(m, dof, r)``) for a slice of samples.
    n
        Number of samples.
    prepared
        Gives the rate and decimation.
    settings
        Filter settings; without ``parallel_filter`` chunks are only decimated.
    chunk
        Samples per chunk (memory is bounded by ``chunk`` plus two margins).

    Yields
    ------
    indices, values
        Sample indices kept after decimation (multiples of the factor) and the filtered values.
    """
    k = prepared.decimate
    margin = margin_samples(settings, prepared.rate_hz) if settings.parallel_filter else 0
    chunk = max(chunk - chunk % k, k)
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        lo, hi = max(0, start - margin), min(n, stop + margin)
        values = evaluate(slice(lo, hi))
        if settings.parallel_filter:
            shape = values.shape
            values = lowpass(values.reshape(len(values), -1), prepared.rate_hz, settings).reshape(shape)
        idx = np.arange(start + (-start) % k, stop, k)
        yield idx, values[idx - lo]
