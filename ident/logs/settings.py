"""Signal-processing settings (:class:`Processing`, checked when made) and the sample counts
derived from them: end padding, the filter's reach beyond a block, the edges dropped, the guard
around slow rows and the longest gap bridged. What the settings do: :mod:`ident.logs.processing`.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any

import numpy as np

from ident import defaults

#: Samples of margin per cut-off period used to pad the filters at the ends of a log.
_PERIODS_OF_MARGIN = 3.0
#: A filter's response to samples beyond a block's window is ``exp(-_SETTLE)`` of the signal.
_SETTLE = 30.0
#: A time step longer than this many cut-off periods splits a log (:func:`gap_samples`).
GAP_PERIODS = 0.2


class SignalError(ValueError):
    """A log cannot be processed with the requested settings."""


@dataclass(frozen=True)
class Processing:
    """Signal-processing settings (see :mod:`ident.logs.processing`); SI units, Hz for rates."""

    cutoff_hz: float | None = defaults.CUTOFF_HZ
    order: int = defaults.FILTER_ORDER
    rate_hz: float | None = None
    decimate: int | None = None
    trim_rest: bool = True
    rest_speed: float = 0.02
    min_speed: float = defaults.MIN_SPEED
    use_logged_velocity: bool = False
    parallel_filter: bool = True
    #: Cut-off periods excluded on each side of a slow row; ``None``: the model's default
    #: (:meth:`for_model`, which the fit calls before processing a log).
    min_speed_guard: float | None = None

    def __post_init__(self) -> None:
        if self.cutoff_hz is not None and not (np.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise SignalError(f"cutoff {self.cutoff_hz} Hz: must be a finite number > 0 (or None for no filtering)")
        if not 1 <= self.order <= 10:
            raise SignalError(f"filter order {self.order}: choose 1..10")
        if self.rate_hz is not None and not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise SignalError(f"rate {self.rate_hz} Hz: must be a finite number > 0")
        if self.rate_hz is not None and self.cutoff_hz is not None and not self.rate_hz > 2 * self.cutoff_hz:
            raise SignalError(f"rate {self.rate_hz} Hz must exceed twice the cut-off ({self.cutoff_hz} Hz)")
        if self.decimate is not None and self.decimate < 1:
            raise SignalError(f"decimate {self.decimate}: must be ≥ 1")
        if not (np.isfinite(self.rest_speed) and self.rest_speed >= 0):
            raise SignalError(f"rest speed {self.rest_speed}: must be a finite number ≥ 0")
        if not (np.isfinite(self.min_speed) and self.min_speed >= 0):
            raise SignalError(f"min speed {self.min_speed}: must be a finite number ≥ 0 (rad/s or m/s)")
        if self.min_speed_guard is not None and not (np.isfinite(self.min_speed_guard) and self.min_speed_guard >= 0):
            raise SignalError(f"min-speed guard {self.min_speed_guard}: must be a finite number ≥ 0 cut-off periods")

    def for_model(self, closed: bool) -> Processing:
        """These settings with the model's default guard where none is given.

        Parameters
        ----------
        closed
            Whether the model has kinematic loops (:data:`ident.defaults.MIN_SPEED_GUARD_CLOSED`),
            or is a tree (:data:`ident.defaults.MIN_SPEED_GUARD`).
        """
        if self.min_speed_guard is not None:
            return self
        guard = defaults.MIN_SPEED_GUARD_CLOSED if closed else defaults.MIN_SPEED_GUARD
        return dataclasses.replace(self, min_speed_guard=guard)

    def to_dict(self) -> dict[str, Any]:
        """Plain dictionary (for JSON)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Processing:
        """Inverse of :meth:`to_dict` (unknown keys rejected, values of the fields' types:
        ``null`` only where ``None`` is a setting, a whole number where an integer is)."""
        names = {f.name for f in dataclasses.fields(cls)}
        extra = set(data) - names
        if extra:
            raise SignalError(f"unknown processing settings {sorted(extra)}; known: {sorted(names)}")
        hints = typing.get_type_hints(cls)
        values = {}
        for key, value in data.items():
            kinds = typing.get_args(hints[key]) or (hints[key],)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if number and int in kinds and float(value).is_integer():
                value = int(value)  # a whole number read from JSON as 4.0
            elif not ((value is None and type(None) in kinds) or (isinstance(value, bool) and bool in kinds)
                      or (number and float in kinds)):
                wanted = " or ".join({int: "a whole number", float: "a number", bool: "true or false"}.get(k, "null")
                                     for k in kinds)
                raise SignalError(f"{key}: expected {wanted}, got {'null' if value is None else repr(value)}")
            values[key] = value
        return cls(**values)


def margin_samples(settings: Processing, rate_hz: float) -> int:
    """Padding at the ends of a log: a few cut-off periods, in samples (2 without filtering)."""
    if settings.cutoff_hz is None:
        return 2
    return int(np.ceil(_PERIODS_OF_MARGIN * settings.order * rate_hz / settings.cutoff_hz))


def settle_samples(settings: Processing, rate_hz: float) -> int:
    """Reach of the zero-phase filter beyond a block (:mod:`ident.logs.processing`), in samples."""
    if settings.cutoff_hz is None:
        return 0
    decay = 2 * np.pi * settings.cutoff_hz * np.sin(np.pi / (2 * settings.order))  # 1/s, slowest pole
    return int(np.ceil(_SETTLE / decay * rate_hz))


def edge_samples(settings: Processing, rate_hz: float) -> int:
    """Samples dropped at an end of a log that starts or ends in motion (filter transient,
    measured ≤ 1e-4 rad/s² beyond it), or the stencil's reach without a filter."""
    return 4 if settings.cutoff_hz is None else int(np.ceil(settings.order * rate_hz / settings.cutoff_hz))


def guard_samples(settings: Processing, rate_hz: float) -> int:
    """Half-width of the exclusion around a slow row, in samples.

    Raises
    ------
    ValueError
        The guard is the model's default, not yet chosen (:meth:`Processing.for_model`).
    """
    if settings.min_speed <= 0:
        return 0
    if settings.min_speed_guard is None:
        raise ValueError("the min-speed guard depends on the model: process with Processing.for_model(closed)")
    reach = 2 if settings.cutoff_hz is None else rate_hz / settings.cutoff_hz  # stencil, or one cut-off period
    return int(np.ceil(settings.min_speed_guard * reach))


def gap_samples(settings: Processing, rate_hz: float) -> int:
    """The longest time step bridged by interpolation, in sample intervals: :data:`GAP_PERIODS`
    cut-off periods, at least 2 (one missed sample); 5 without a filter (the derivative stencil).
    A longer step splits the log into segments processed separately (:mod:`ident.logs.processing`)."""
    if settings.cutoff_hz is None:
        return 5
    return max(2, int(np.ceil(GAP_PERIODS * rate_hz / settings.cutoff_hz)))
