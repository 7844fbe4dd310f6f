"""Periodic multisine (finite Fourier series) joint trajectories.

Per joint ``j``, base pulsation ``w = 2 pi f`` and ``L`` harmonics (the convention of
``ident design``, so anyone can rebuild a trajectory from its coefficients)::

    q_j(t)   = q0_j + sum_l [ a_jl/(w l) sin(w l t) - b_jl/(w l) cos(w l t) ]
    dq_j(t)  = sum_l [ a_jl cos(w l t) + b_jl sin(w l t) ]
    ddq_j(t) = sum_l [ -a_jl w l sin(w l t) + b_jl w l cos(w l t) ]
"""

from __future__ import annotations

import math

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

#: Fraction of each limit a random multisine may use.
_LIMIT_USE = 0.9


class TrajectoryError(ValueError):
    """A trajectory cannot be built or used (bad coefficients, frequency or file)."""


@dataclass(frozen=True)
class Multisine:
    """Multisine coefficients (``a``, ``b``: ``(dof, L)``; ``q0``: ``(dof,)``).

    Raises
    ------
    TrajectoryError
        A base frequency that is not finite and positive, no harmonics, shapes that disagree
        or non-finite coefficients.
    """

    joint_names: tuple[str, ...]
    base_frequency: float
    q0: NDArray[np.float64]
    a: NDArray[np.float64]
    b: NDArray[np.float64]

    def __post_init__(self) -> None:
        if not (np.isfinite(self.base_frequency) and self.base_frequency > 0):
            raise TrajectoryError(f"base frequency {self.base_frequency} Hz: must be a finite number > 0")
        dof = len(self.joint_names)
        a, b, q0 = (np.asarray(x, dtype=float) for x in (self.a, self.b, self.q0))
        if a.ndim != 2 or a.shape[0] != dof or a.shape[1] < 1 or b.shape != a.shape or q0.shape != (dof,):
            raise TrajectoryError(f"multisine of {dof} joints needs q0 ({dof},) and a, b ({dof}, L ≥ 1); "
                                  f"got {q0.shape}, {a.shape}, {b.shape} (harmonics must be ≥ 1)")
        if not (np.isfinite(a).all() and np.isfinite(b).all() and np.isfinite(q0).all()):
            raise TrajectoryError("multisine coefficients must be finite numbers")

    @property
    def harmonics(self) -> int:
        """Number of harmonics ``L``."""
        return self.a.shape[1]

    def evaluate(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Positions, velocities and accelerations at times ``t``, each ``(N, dof)``."""
        t = np.asarray(t, dtype=float)
        w = 2 * np.pi * self.base_frequency
        wl = w * np.arange(1, self.harmonics + 1)  # (L,)
        s, c = np.sin(np.outer(t, wl)), np.cos(np.outer(t, wl))  # (N, L)
        q = self.q0 + s @ (self.a / wl).T - c @ (self.b / wl).T
        dq = c @ self.a.T + s @ self.b.T
        ddq = -s @ (self.a * wl).T + c @ (self.b * wl).T
        return q, dq, ddq

    @classmethod
    def random_within(
        cls,
        joint_names: Sequence[str],
        position: Sequence[tuple[float, float]],
        velocity: Sequence[float],
        acceleration: Sequence[float],
        base_frequency: float,
        harmonics: int,
        rng: np.random.Generator,
    ) -> Multisine:
        """Random coefficients scaled per joint to use 90 % of the position, velocity and
        acceleration limits, centred in the position range.

        Raises
        ------
        TrajectoryError
            ``harmonics`` < 1 or a base frequency that is not finite and positive.
        """
        if harmonics < 1:
            raise TrajectoryError(f"--harmonics {harmonics}: a multisine needs at least 1 harmonic")
        if not (np.isfinite(base_frequency) and base_frequency > 0):
            raise TrajectoryError(f"--base-frequency {base_frequency}: must be a finite number of Hz > 0")
        dof = len(joint_names)
        a = rng.normal(size=(dof, harmonics))
        b = rng.normal(size=(dof, harmonics))
        probe = cls(tuple(joint_names), base_frequency, np.zeros(dof), a, b)
        t = np.linspace(0.0, 1.0 / base_frequency, 2000, endpoint=False)
        q, dq, ddq = probe.evaluate(t)
        lo, hi = np.array(position, dtype=float).T
        span = q.max(0) - q.min(0)
        scale = _LIMIT_USE * np.minimum.reduce([
            (hi - lo) / span, np.asarray(velocity) / np.abs(dq).max(0), np.asarray(acceleration) / np.abs(ddq).max(0),
        ])
        q0 = (lo + hi) / 2 - scale * (q.max(0) + q.min(0)) / 2
        return cls(tuple(joint_names), base_frequency, q0, a * scale[:, None], b * scale[:, None])


def check_nyquist(base_frequency: float, harmonics: int, rate_hz: float, source: str, designed: bool = False) -> None:
    """Refuse a multisine whose highest harmonic ``harmonics × base_frequency`` is not below the
    Nyquist frequency ``rate_hz / 2`` of the samples it is evaluated at: the samples would alias
    it to a lower frequency (a base frequency that is a multiple of the rate puts every sample
    at the same position). ``source`` names the trajectory in the message; ``designed``: its
    frequencies are a file's (only the rate can change). A rate, base frequency or harmonic count
    that is not a finite positive number is left to its own check.

    Raises
    ------
    TrajectoryError
        The highest harmonic at or above the Nyquist frequency.
    """
    if not (np.isfinite(rate_hz) and rate_hz > 0 and np.isfinite(base_frequency) and base_frequency > 0
            and harmonics >= 1):
        return
    top = base_frequency * harmonics
    if not top < rate_hz / 2:
        most = math.ceil(rate_hz / 2 / base_frequency) - 1  # harmonics below the Nyquist frequency
        fewer = f"at most --harmonics {most}" if most >= 1 else "fewer harmonics"
        fix = (f"use --rate above {2 * top:g} Hz" if designed else
               f"use a base frequency below {rate_hz / (2 * harmonics):g} Hz, {fewer} or a higher --rate")
        raise TrajectoryError(f"{source}: the highest harmonic, {harmonics} × {base_frequency:g} Hz = {top:g} Hz, is not "
                              f"below the Nyquist frequency {rate_hz / 2:g} Hz of --rate {rate_hz:g} Hz, so the samples "
                              f"would alias it; {fix}")


class TrajectoryFileError(TrajectoryError):
    """A trajectory file cannot be used."""


@dataclass(frozen=True)
class CsvTrajectory:
    """A trajectory CSV's rows: times as in the file (s), positions ``(N, n)`` and, where the file
    gives ``dq_<name>`` and ``ddq_<name>`` for every column, velocities and accelerations."""

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64] | None = None
    ddq: NDArray[np.float64] | None = None


def read_trajectory_csv(path: str, names: Sequence[str], required: bool = True) -> CsvTrajectory | None:
    """The rows of a CSV with a ``t`` column (s) and per name a position column ``q_<name>`` or
    ``<name>``, optionally ``dq_<name>`` and ``ddq_<name>`` (used only if given for every name).

    With ``required`` false, a file without the position columns gives ``None``.

    Raises
    ------
    TrajectoryFileError
        Unreadable file, no ``t`` column, a missing column (when required), non-numeric or
        non-finite values, fewer than 4 rows, or times that do not increase (the message names
        the first offending data row, counted from 1 after the header).
    """
    import pandas as pd  # local: only this reader needs pandas

    try:
        frame = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise TrajectoryFileError(f"{path}: cannot read as CSV ({' '.join(str(exc).split())})") from None
    if "t" not in frame.columns:
        raise TrajectoryFileError(f"{path}: no 't' column; columns are {list(frame.columns)}")
    cols = []
    for name in names:
        col = f"q_{name}" if f"q_{name}" in frame.columns else name if name in frame.columns else None
        if col is None:
            if not required:
                return None
            raise TrajectoryFileError(f"{path}: no column 'q_{name}' (or '{name}'); columns are {list(frame.columns)}")
        cols.append(col)
    given = all(f"{p}_{n}" in frame.columns for p in ("dq", "ddq") for n in names)
    derivatives = [[f"{p}_{n}" for n in names] for p in ("dq", "ddq")] if given else []
    try:
        t = frame["t"].to_numpy(float)
        blocks = [frame[c].to_numpy(float) for c in [cols, *derivatives]]
    except ValueError:
        raise TrajectoryFileError(f"{path}: non-numeric values in t or the joint columns") from None
    if len(t) < 4:
        raise TrajectoryFileError(f"{path}: {len(t)} rows; a trajectory needs at least 4")
    bad = np.flatnonzero(~np.isfinite(t) | ~np.all([np.isfinite(b).all(axis=1) for b in blocks], axis=0))
    if bad.size:
        raise TrajectoryFileError(f"{path}: data row {bad[0] + 1}: a value is empty or not finite")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        raise TrajectoryFileError(f"{path}: data row {back[0] + 2}: t = {t[back[0] + 1]:g} s does not increase "
                                  f"(previous {t[back[0]]:g} s); sort the rows and remove repeated times")
    return CsvTrajectory(t, *blocks)


def csv_spline(path: str, names: Sequence[str], required: bool = True,
               ) -> tuple[Callable[[NDArray[np.float64]], NDArray[np.float64]] | None, float]:
    """Cubic spline ``t -> (N, n)`` of the positions of :func:`read_trajectory_csv` (time from
    the first row) and the trajectory's duration; times are clipped to the file's range.

    With ``required`` false, a file without those columns gives ``(None, duration)``.
    """
    rows = read_trajectory_csv(path, names, required)
    return (None, 0.0) if rows is None else _spline(rows)


def _spline(rows: CsvTrajectory) -> tuple[Callable[..., NDArray[np.float64]], float]:
    """Cubic spline ``(t, nu=0) -> (N, n)`` (``nu``-th derivative) through the positions, time
    from the first row, clipped to the rows' range; and that range's length."""
    spline = CubicSpline(rows.t - rows.t[0], rows.q, axis=0)
    end = float(rows.t[-1] - rows.t[0])
    return (lambda times, nu=0: spline(np.clip(np.asarray(times, dtype=float), 0.0, end), nu)), end


def csv_motion(path: str, names: Sequence[str]) -> tuple[CsvTrajectory, bool]:
    """The motion at a trajectory CSV's rows: velocities and accelerations as the file gives
    them (``True``), else from the cubic spline through the positions (as :func:`csv_reference`;
    ``False``).

    Raises
    ------
    TrajectoryFileError
        As :func:`read_trajectory_csv`.
    """
    rows = read_trajectory_csv(path, names)
    assert rows is not None
    if rows.dq is not None:
        return rows, True
    spline, _ = _spline(rows)
    x = rows.t - rows.t[0]
    return CsvTrajectory(rows.t, rows.q, spline(x, 1), spline(x, 2)), False


def csv_reference(path: str, joint_names: Sequence[str]) -> tuple[
        Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]], float]:
    """Reference ``t -> (q, dq, ddq)`` from a CSV of positions, through a cubic spline.

    The CSV has a header with ``t`` (s) and one column per joint, named ``q_<joint>`` or
    ``<joint>``. Returns the function and the trajectory's duration.
    """
    spline, end = csv_spline(path, joint_names)
    assert spline is not None

    def reference(times: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        return spline(times), spline(times, 1), spline(times, 2)

    return reference, end
