"""What ``ident design`` is asked for: :class:`DesignSettings`, checked when made (:class:`DesignError`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident import defaults
from ident.runtime.limits import check_starts

#: Largest fine grid (samples over the duration) a design is checked on.
MAX_FINE_SAMPLES = 10_000_000
CRITERIA = ("cond", "logdet")
#: Where the multisine is designed: on the actuated joints, or on a platform's coordinates
#: (inverse kinematics to the joints, :mod:`excitation.task_space`).
SPACES = ("joints", "platform")


class DesignError(ValueError):
    """A design request cannot be met; the message names the constraint and the violation."""


@dataclass(frozen=True)
class DesignSettings:
    """What to design (SI units; see ``ident design --help``).

    Raises
    ------
    DesignError
        A setting is out of range (one line naming it and the accepted range).
    """

    duration: float = 10.0
    harmonics: int = 5
    base_frequency: float | None = None
    criterion: str = "cond"
    starts: int = 3
    seed: int = 0
    grid: int = 100
    fine_rate: float = 1000.0
    tool_speed: float | None = None
    rest: NDArray[np.float64] | None = None
    max_iter: int = 500
    retightenings: int = 3
    #: Weight of the predicted mean relative σ next to the condition number (:mod:`excitation.design`):
    #: 0 minimises cond alone; larger values trade a little cond for a lower σ % (the closed-loop
    #: round trip of ``bench/design.py`` measures both).
    sigma_weight: float = defaults.SIGMA_WEIGHT
    #: A solve ends when its best feasible objective improved by less than ``ftol`` over the
    #: last ``patience`` iterations (:mod:`excitation.design`).
    ftol: float = 1e-3
    patience: int = 30
    #: Processes running the starts (0: one per start, at most one per CPU core).
    workers: int = 0
    #: Closed chains: the lowest singularity measure allowed on the grid (``σ_min / σ_max`` of the
    #: passive-joint Jacobian scaled at the reference configuration, :mod:`excitation.loops`), as
    #: a share of its value at the reference configuration (a share, because that value differs
    #: much between mechanisms; ``ident design`` notes it for each).
    singularity: float = defaults.SINGULARITY
    #: ``"joints"`` or ``"platform"`` (:data:`SPACES`).
    space: str = "joints"

    def __post_init__(self) -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise DesignError(what)

        def positive(name: str, value: float | None, option: str) -> None:
            need(value is not None and bool(np.isfinite(value)) and value > 0,
                 f"{option} {value!r}: {name} must be a finite number > 0")

        positive("the duration (s)", self.duration, "--duration")
        need(isinstance(self.harmonics, (int, np.integer)) and self.harmonics >= 1,
             f"--harmonics {self.harmonics!r}: need at least 1 harmonic")
        if self.base_frequency is not None:
            positive("the base frequency (Hz)", self.base_frequency, "--base-frequency")
        need(self.space in SPACES, f"--space {self.space!r}: choose {' or '.join(SPACES)}")
        need(self.criterion in CRITERIA, f"--criterion {self.criterion!r}: choose {' or '.join(CRITERIA)}")
        need(self.starts >= 1, f"--starts {self.starts!r}: need at least 1 start")
        check_starts(self.starts)
        need(self.seed >= 0, f"--seed {self.seed!r}: seeds are integers ≥ 0")
        need(self.grid >= max(10, 4 * self.harmonics),
             f"--grid {self.grid!r}: {self.harmonics} harmonics need at least {max(10, 4 * self.harmonics)} grid points "
             "per period (4 per period of the highest harmonic); raise --grid or lower --harmonics")
        positive("the fine-grid rate (Hz)", self.fine_rate, "fine rate")
        samples = self.duration * self.fine_rate
        need(samples <= MAX_FINE_SAMPLES, f"--duration {self.duration:g}: the design is checked at {self.fine_rate:g} Hz, "
             f"at most {MAX_FINE_SAMPLES:.0e} samples ({MAX_FINE_SAMPLES / self.fine_rate:g} s); shorten it and "
             "repeat it with --periods")
        need(self.fine_rate >= 4 * self.harmonics * self.frequency,
             f"--base-frequency {self.frequency:g}: the highest harmonic ({self.harmonics * self.frequency:g} Hz) needs "
             f"a check rate of at least {4 * self.harmonics * self.frequency:g} Hz (have {self.fine_rate:g}); lower "
             "--base-frequency or --harmonics")
        per_period = self.fine_rate / self.frequency
        need(self.grid <= per_period,
             f"--grid {self.grid!r}: more points per period than the {self.fine_rate:g} Hz grid the design is checked on "
             f"has ({per_period:.6g}); use at most --grid {math.floor(per_period)}")
        need(samples >= 2, f"--duration {self.duration:g}: shorter than two samples of the {self.fine_rate:g} Hz check")
        if self.tool_speed is not None:
            positive("the tool-speed limit (m/s)", self.tool_speed, "--tool-speed")
        need(self.max_iter >= 1, f"--max-iter {self.max_iter!r}: need at least 1 iteration")
        need(self.retightenings >= 0, f"retightenings {self.retightenings!r}: must be ≥ 0")
        need(bool(np.isfinite(self.sigma_weight)) and self.sigma_weight >= 0,
             f"--sigma-weight {self.sigma_weight!r}: must be a finite number ≥ 0")
        need(bool(np.isfinite(self.ftol)) and self.ftol >= 0, f"ftol {self.ftol!r}: must be ≥ 0")
        need(self.patience >= 1, f"patience {self.patience!r}: must be ≥ 1")
        need(self.workers >= 0, f"--workers {self.workers!r}: must be ≥ 0 (0: automatic)")
        need(bool(np.isfinite(self.singularity)) and 0 < self.singularity < 1,
             f"singularity {self.singularity!r}: the share of the reference configuration's conditioning must be in (0, 1)")
        if self.rest is not None:
            need(bool(np.all(np.isfinite(np.asarray(self.rest, dtype=float)))), "--rest-at: values must be finite")

    @property
    def frequency(self) -> float:
        """Base frequency f (Hz): by default one period over the whole duration."""
        return self.base_frequency or 1.0 / self.duration
