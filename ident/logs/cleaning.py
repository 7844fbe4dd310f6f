"""Samples as read from a log, the cleaning every reader shares, and checks of arrays to write."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ident.errors import LogFormatError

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


class NotStreamable(Exception):
    """A log cannot be cleaned block by block (samples far out of time order, or velocities in
    some messages only): read it whole instead."""


#: Samples held back by :class:`Cleaner` so that samples a little out of time order are sorted.
REORDER = 4096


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
    cleaner = Cleaner(source, whole=True)
    parts = cleaner.push(samples) + cleaner.finish()
    samples.t, samples.q, samples.effort = (np.concatenate([getattr(p, a) for p in parts]) for a in ("t", "q", "effort"))
    if samples.dq is not None:
        samples.dq = np.concatenate([p.dq for p in parts])
    samples.notes += cleaner.notes
    return samples


class Cleaner:
    """:func:`clean` for a log given block by block, with the same result.

    :meth:`push` takes the next samples in file order and returns cleaned samples;
    :meth:`finish` returns the rest and writes ``notes``. Samples out of time order are sorted
    within the last :data:`REORDER` samples held back; one that belongs before a sample already
    returned raises :class:`NotStreamable` (unless ``whole``: the one block is sorted entirely).
    """

    def __init__(self, source: str, whole: bool = False) -> None:
        self.source, self.whole = source, whole
        self.notes: list[str] = []
        self._counts = np.zeros(5, np.int64)  # non-finite, absurd, backwards, repeated, same time
        self._held: Samples | None = None
        self._previous_t: float | None = None  # last time in file order (for the out-of-order count)
        self._last: tuple[float, NDArray[np.float64], NDArray[np.float64]] | None = None  # last sorted row
        self._emitted = 0
        self._has_dq: bool | None = None

    def push(self, samples: Samples) -> list[Samples]:
        """Clean the next samples; returns what can be returned already (maybe nothing)."""
        has_dq = samples.dq is not None
        if self._has_dq is None:
            self._has_dq = has_dq
        elif has_dq != self._has_dq:
            raise NotStreamable(f"{self.source}: velocities in some messages only")
        values = [samples.q, samples.effort] + ([samples.dq] if has_dq else [])
        finite = np.isfinite(samples.t) & np.logical_and.reduce([np.isfinite(v).all(axis=1) for v in values])
        sane = np.logical_and.reduce([(np.abs(v) <= ABSURD).all(axis=1) for v in values]) | ~finite
        self._counts[0] += int(np.count_nonzero(~finite))
        self._counts[1] += int(np.count_nonzero(~sane))
        good = finite & sane
        block = Samples(samples.t, samples.q, samples.dq, samples.effort)
        if not good.all():
            block._take(good)
        if not block.t.size:
            return []
        t = block.t if self._previous_t is None else np.concatenate([[self._previous_t], block.t])
        self._counts[2] += int(np.count_nonzero(np.diff(t) < 0))
        self._previous_t = float(block.t[-1])
        held = block if self._held is None else _concatenate(self._held, block)
        if np.any(np.diff(held.t) < 0):
            held._take(np.argsort(held.t, kind="stable"))
        if self._last is not None and held.t[0] < self._last[0]:
            raise NotStreamable(f"{self.source}: samples more than {REORDER} samples out of time order")
        if self.whole:
            self._held = held
            return []
        split = max(0, held.t.size - REORDER)
        out, rest = Samples(held.t[:split], held.q[:split], None if held.dq is None else held.dq[:split],
                            held.effort[:split]), held
        rest._take(slice(split, None))
        self._held = rest
        return [self._deduplicate(out)] if split else []

    def finish(self) -> list[Samples]:
        """The held-back samples; writes ``notes``.

        Raises
        ------
        LogFormatError
            Fewer than 2 samples remain.
        """
        out = [self._deduplicate(self._held)] if self._held is not None and self._held.t.size else []
        self._held = None
        non_finite, absurd, backwards, repeated, same_time = (int(c) for c in self._counts)
        for count, what in ((non_finite, "rows with NaN or infinite values"),
                            (absurd, f"rows with absurd values (|x| > {ABSURD:g})")):
            if count:
                self.notes.append(f"dropped {count} {what}")
        if backwards:
            self.notes.append(f"sorted samples by time stamp ({backwards} were out of order)")
        for count, what in ((repeated, "repeated samples (missed packets)"),
                            (same_time, "samples with a repeated time stamp")):
            if count:
                self.notes.append(f"dropped {count} {what}")
        if self._emitted < 2:
            raise LogFormatError(
                f"{self.source} has {self._emitted} usable sample(s) after cleaning, need at least 2"
                + (f" ({'; '.join(self.notes)})" if self.notes else "")
                + "; record a longer log"
            )
        return out

    def _deduplicate(self, block: Samples) -> Samples:
        """Drop rows that repeat the previous row (q and effort) or its time stamp."""
        t, q, effort = block.t, block.q, block.effort
        if self._last is not None:
            t, q, effort = (np.concatenate([[prev], now]) for prev, now in zip(self._last, (t, q, effort)))
        else:
            t, q, effort = (np.concatenate([now[:1], now]) for now in (t, q, effort))  # the first row stays
        repeated = _same_as_previous(q) & _same_as_previous(effort)
        if self._last is None:
            repeated[0] = False
        same_time = t[1:] == t[:-1]
        if self._last is None:
            same_time[0] = False
        self._counts[3] += int(np.count_nonzero(repeated))
        self._counts[4] += int(np.count_nonzero(same_time & ~repeated))
        self._last = (float(block.t[-1]), block.q[-1].copy(), block.effort[-1].copy())
        keep = ~(repeated | same_time)
        if not keep.all():
            block._take(keep)
        self._emitted += block.t.size
        return block


def _concatenate(a: Samples, b: Samples) -> Samples:
    return Samples(np.concatenate([a.t, b.t]), np.concatenate([a.q, b.q]),
                   None if a.dq is None else np.concatenate([a.dq, b.dq]), np.concatenate([a.effort, b.effort]))


def _same_as_previous(values: NDArray[np.float64]) -> NDArray[np.bool_]:
    return (values[1:] == values[:-1]).all(axis=1)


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
