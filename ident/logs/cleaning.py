"""Samples as read from a log, the cleaning every reader shares, and checks of arrays to write."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import LogFormatError

#: Values beyond this magnitude (in q, dq or effort) are garbage, not measurements.
ABSURD = 1e6


@dataclass
class Samples:
    """Joint samples of the requested joints, before or after :func:`clean`.

    Attributes
    ----------
    t
        ``(N,)`` seconds.
    q, dq, effort
        ``(N, n)``; ``dq`` is ``None`` when the log has no velocities.
    notes
        One line per action taken while reading or cleaning.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64] | None
    effort: NDArray[np.float64]
    notes: list[str] = field(default_factory=list)

    def _take(self, keep: NDArray[np.bool_] | NDArray[np.intp]) -> None:
        self.t, self.q, self.effort = self.t[keep], self.q[keep], self.effort[keep]
        if self.dq is not None:
            self.dq = self.dq[keep]


def listing(items: Iterable[str], limit: int = 30) -> str:
    """``"a, b, c"``, shortened to ``limit`` items with a count of the rest; ``"none"`` if empty."""
    items = [item if item.isprintable() else repr(item) for item in items]
    if not items:
        return "none"
    shown = ", ".join(items[:limit])
    return shown if len(items) <= limit else f"{shown} ... ({len(items) - limit} more)"


def clean(samples: Samples, source: str) -> Samples:
    """Drop garbage and repeated rows, sort by time; ``t`` is strictly increasing afterwards.

    In order: drop rows with a non-finite value (t, q, dq, effort) or an absurd magnitude
    (``|x| > 1e6`` in q, dq or effort); sort by time if needed; drop repeated samples (q and
    effort identical to the previous row: a missed packet re-sent) and rows whose time stamp
    repeats the previous one. Each action adds a note.

    Parameters
    ----------
    samples
        Modified in place and returned.
    source
        Names the log in error messages, e.g. ``"log.mcap (topic /joint_states)"``.

    Raises
    ------
    LogFormatError
        Fewer than 2 samples remain.
    """
    values = [samples.q, samples.effort] + ([samples.dq] if samples.dq is not None else [])
    finite = np.isfinite(samples.t) & np.logical_and.reduce([np.isfinite(v).all(axis=1) for v in values])
    sane = np.logical_and.reduce([(np.abs(v) <= ABSURD).all(axis=1) for v in values]) | ~finite
    _drop(samples, finite & sane, [(~finite, "rows with NaN or infinite values"),
                                   (~sane, f"rows with absurd values (|x| > {ABSURD:g})")])
    backwards = int(np.count_nonzero(np.diff(samples.t) < 0))
    if backwards:
        samples._take(np.argsort(samples.t, kind="stable"))
        samples.notes.append(f"sorted samples by time stamp ({backwards} were out of order)")
    repeated = np.zeros(samples.t.shape, bool)
    repeated[1:] = _same_as_previous(samples.q) & _same_as_previous(samples.effort)
    same_time = np.zeros(samples.t.shape, bool)
    same_time[1:] = samples.t[1:] == samples.t[:-1]
    _drop(samples, ~(repeated | same_time), [(repeated, "repeated samples (missed packets)"),
                                              (same_time & ~repeated, "samples with a repeated time stamp")])
    if samples.t.size < 2:
        raise LogFormatError(
            f"{source} has {samples.t.size} usable sample(s) after cleaning, need at least 2"
            + (f" ({'; '.join(samples.notes)})" if samples.notes else "")
            + "; record a longer log"
        )
    return samples


def _same_as_previous(values: NDArray[np.float64]) -> NDArray[np.bool_]:
    return (values[1:] == values[:-1]).all(axis=1)


def _drop(samples: Samples, keep: NDArray[np.bool_], reasons: Sequence[tuple[NDArray[np.bool_], str]]) -> None:
    """Keep rows where ``keep``; note how many rows each reason removed."""
    if keep.all():
        return
    for mask, what in reasons:
        if count := int(np.count_nonzero(mask)):
            samples.notes.append(f"dropped {count} {what}")
    samples._take(keep)


def check_joint_arrays(
    t: ArrayLike, names: Sequence[str], q: ArrayLike, dq: ArrayLike | None, effort: ArrayLike
) -> tuple[NDArray[np.float64], tuple[str, ...], NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.float64]]:
    """Validate arrays to be written to a log and return them as float64.

    Raises
    ------
    ValueError
        Shapes disagree, names repeat or are empty, or ``t`` has non-finite or negative values.
    """
    t = np.asarray(t, dtype=np.float64)
    names = tuple(str(n) for n in names)
    if t.ndim != 1:
        raise ValueError(f"t must be 1-D (one time per sample), got shape {t.shape}")
    if not names or len(set(names)) != len(names) or not all(n.isprintable() and n == n.strip() and n for n in names):
        raise ValueError(f"names must be distinct, non-empty, printable joint names, got {list(names)}")
    if not np.isfinite(t).all() or (t < 0).any():
        raise ValueError("t must be finite and non-negative (seconds since the log's epoch)")
    arrays = []
    for label, value in (("q", q), ("dq", dq), ("effort", effort)):
        if value is None:
            arrays.append(None)
            continue
        value = np.asarray(value, dtype=np.float64)
        if value.shape != (t.size, len(names)):
            expected = (t.size, len(names))
            raise ValueError(f"{label} must have shape (len(t), len(names)) = {expected}, got {value.shape}")
        arrays.append(value)
    if arrays[0] is None or arrays[2] is None:
        raise ValueError("q and effort are required; only dq may be None")
    return t, names, arrays[0], arrays[1], arrays[2]
