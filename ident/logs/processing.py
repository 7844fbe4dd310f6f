"""Signal processing of joint logs before estimation, streamed in blocks of bounded size.

Pipeline (all settings in :class:`Processing`, recorded in every result):

1. **Uniform resampling** at ``rate_hz`` (default: the log's median rate over its first
   :data:`RATE_SAMPLES` intervals, rounded to 1 Hz) by linear interpolation on the real time
   stamps, so irregular intervals and dropped packets do not distort derivatives.
   **Gaps.** A time step longer than :func:`~ident.logs.settings.gap_samples` intervals
   (:data:`~ident.logs.settings.GAP_PERIODS` = 0.2
   cut-off periods, at least 2; 5 without a filter) is no dropped packet but a hole (a lost
   MCAP chunk, a clock jump): it splits the log into segments, each processed as a log of its
   own (padded at both ends, the filter transient dropped at each side of the gap, a segment
   shorter than the filter's ``2 margin_samples`` dropped), and the rows of all segments are
   fitted together; rows (:attr:`Rows.segment`) never span a gap, nor do HAC lags or bootstrap
   blocks (:mod:`ident.estimation.uncertainty`). Rest is trimmed at the log's start and end only (a gap in
   motion is no rest). Bridging a hole of ``d`` by a chord errs in the acceleration by a share
   growing as ``(2π f_c d)³``, so a short hole (such as the real Panda log's missed packets) is
   bridged and a longer one split (``tests/logs/test_gaps.py`` checks both on simulated logs).
2. **Zero-phase Butterworth low-pass** (forward-backward, order ``order``, cut-off
   ``cutoff_hz``; ``None`` disables filtering, for noise-free data) of the positions;
   velocities and accelerations by fourth-order central differences of the filtered positions
   (or the logged velocities, filtered, with ``use_logged_velocity``). The ends of the log are
   padded by odd reflection over several filter time constants so that the first and last
   seconds of a log stay usable.
3. The **same low-pass on the torques and on every regressor column** ("parallel filtering",
   Gautier 1997), both over the whole resampled log: ``tau`` and ``Y`` see the same filter, so
   the equation ``tau = Y beta`` still holds after filtering; then **decimation** by
   ``decimate`` (default: 2.5 samples per cut-off period, i.e. the cut-off at 0.8 times the
   decimated Nyquist frequency as in Gautier's procedure). Denser samples of the filtered
   signals have correlated residuals and make the least-squares σ optimistic.
4. **Trimming of rest** at the start and end (all joints slower than ``rest_speed``) and
   exclusion, per joint, of rows slower than ``min_speed`` (default 0.02 rad/s or m/s). A joint
   that stops sticks: its friction balances whatever torque is applied and the model's
   ``Fc·sign(dq)`` does not hold; the position filter and the parallel filter spread that error
   over neighbouring samples, so ``min_speed_guard`` cut-off periods (default 0) on each side of
   a slow row can be excluded too. Every velocity reversal passes
   through such slow rows. When the exclusion takes more than :data:`NOTE_EXCLUDED` of a log's
   joint rows, the fit's note says so and why.

   How the defaults were chosen: ``bench/defaults.py`` prints, per candidate setting, the
   held-out error on the real Panda log (``../shared/realdata/panda_gaz2019``, fit on the first
   60 %, error on the last 40 %), the coverage of closed-loop round trips (``ident simulate
   --closed-loop``, KR15 along ``tests/data/kr15_cell_design.json`` and a five-bar: the share of
   base parameters whose truth is within ±3σ, for each σ method) and the rows a slow arm keeps
   (the benchmarks page lists its figures). Keeping every row gives the best real fit and,
   with friction compensated in the simulated controller's feedforward as industrial
   controllers do, covers the truth in the round trips; a guard around slow rows buys no
   coverage. The rows slower than ``min_speed`` themselves are excluded by default: a joint
   that slow is sticking or about to, where ``Fc·sign(dq)`` is the sign of noise (of round-off,
   at an exact rest of a simulated log, which made a fit depend on summation order with every
   row kept: ``tests/estimation/test_streaming.py``). The default cut-off is the best of those
   compared on the Panda log, whose time column holds the PC's receive times: rebuilt from
   the robot's 1 ms ticks (``ident fit --clock auto``, the default: :mod:`ident.logs.clock`)
   every setting fits it better.

**Streaming.** :class:`LogProcessor` takes a log as blocks of cleaned samples and yields
estimation rows (:class:`Rows`) block by block; memory is bounded by the block size whatever
the log's length. Every stage works on a window of the resampled log that reaches
:func:`~ident.logs.settings.settle_samples` beyond the block on each side (plus the derivative stencils and the
guard): a zero-phase filter's response to what lies beyond the window decays below
``exp(-30)`` (1e-13) of the signal within that reach (the slowest Butterworth pole decays at
``2π·cutoff·sin(π/(2·order))``), so a streamed log gives the rows of the whole log processed at
once up to round-off. Where a log ends is only known at its end: rows after the last moving
sample seen so far are marked ``tentative`` (they belong to the trailing rest if nothing moves
again) and become final when a later block moves.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.ndimage
from numpy.typing import NDArray

from ident.runtime.limits import check_guard, check_resampling
from ident.logs.lowpass import butterworth, zero_phase, zero_phase_inplace
from ident.logs.settings import (
    Processing, SignalError, edge_samples, gap_samples, guard_samples, margin_samples, settle_samples,
)

#: The default resampling rate is the median rate of the log's first intervals (or all of them).
RATE_SAMPLES = 1 << 17
#: Default block of resampled samples processed at once.
BLOCK = 1 << 15
#: The note on ``min_speed``'s exclusion says why when it excludes more than this share of a log's joint rows.
NOTE_EXCLUDED = 0.15
#: The split note lists this many gaps.
_LISTED_GAPS = 5


_UNITS = {"nanoseconds": 1e9, "microseconds": 1e6, "milliseconds": 1e3}


def log_rate(t: NDArray[np.float64]) -> float:
    """Median sample rate of a time column, Hz."""
    dt = np.diff(t)
    return float(1.0 / np.median(dt[dt > 0]))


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


@dataclass(frozen=True)
class Block:
    """Cleaned samples of one stretch of a log: times ``(N,)`` strictly increasing across blocks,
    positions, velocities (or ``None``) and joint torques ``(N, dof)``."""

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64] | None
    tau: NDArray[np.float64]


@dataclass(frozen=True)
class Rows:
    """Estimation rows of one block: resampled-grid indices, times, base-regressor rows
    ``(m, dof, r)`` (parallel-filtered), filtered and unfiltered torques, the per-joint row mask
    (``min_speed``), whether the rows may still turn out to be trailing rest, and the segment of
    the log they belong to (0, then one more after each gap that splits it: rows of different
    segments are not consecutive samples)."""

    index: NDArray[np.intp]
    t: NDArray[np.float64]
    yb: NDArray[np.float64]
    tau: NDArray[np.float64]
    tau_raw: NDArray[np.float64]
    keep: NDArray[np.bool_]
    tentative: bool
    segment: int = 0


def _rows_of(blk: Block, start: int, stop: int) -> Block:
    """Samples ``[start, stop)`` of ``blk``."""
    part = slice(start, stop)
    return Block(blk.t[part], blk.q[part], None if blk.dq is None else blk.dq[part], blk.tau[part])


@dataclass
class _Splits:
    """What the gaps that split a log did, for its note: the gaps (the first :data:`_LISTED_GAPS`
    listed) and the segments processed or dropped as too short."""

    count: int = 0
    listed: list[tuple[float, float]] = dataclasses.field(default_factory=list)
    kept: int = 0
    dropped: int = 0
    longest: int = 0

    def gap(self, at: float, length: float) -> None:
        """A gap of ``length`` seconds starting ``at`` seconds into the log."""
        self.count += 1
        if len(self.listed) < _LISTED_GAPS:
            self.listed.append((at, length))

    def segment(self, samples: int, long_enough: bool) -> bool:
        """Count a segment of ``samples`` grid samples; whether it is processed."""
        self.kept += long_enough
        self.dropped += not long_enough
        self.longest = max(self.longest, samples)
        return long_enough

    def note(self, gap: int, rate: float, edge: int, need: int) -> str:
        """The one-line note on the split."""
        gaps = ", ".join(f"{length:.3g} s at {at:.4g} s" for at, length in self.listed)
        more = f", {self.count - len(self.listed)} more" if self.count > len(self.listed) else ""
        text = (f"split the log at {self.count} gap{'s' if self.count > 1 else ''} longer than {gap} samples "
                f"({gaps}{more}); each of the {self.count + 1} segments filtered separately, up to "
                f"{edge / rate:.3g} s dropped at each side of a gap (filter transient)")
        if self.dropped:
            text += (f"; dropped {self.dropped} segment{'s' if self.dropped > 1 else ''} shorter than the {need} "
                     f"samples ({need / rate:.3g} s) the filter needs")
        return text


class Evaluate(Protocol):
    """Base-regressor rows at filtered positions, velocities and accelerations (e.g.
    :class:`ident.estimation.first_pass.BaseRows`)."""

    #: Whether the rows are those of a model with kinematic loops (the default guard around slow
    #: rows depends on it, :meth:`ident.logs.settings.Processing.for_model`).
    closed: bool

    def __call__(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64]) -> NDArray[np.float64]:
        """Rows ``(N, dof, r)``."""

    def active(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64],
               out: Callable[[int], NDArray[np.float64]]) -> NDArray[np.intp]:
        """Write the columns of the flattened rows ``(N, dof * r)`` that may be non-zero into
        ``out(width)`` (an ``(N, width)`` array) and return their indices; the others are zero."""


def _stretches(columns: NDArray[np.intp]) -> list[tuple[int, int, int]]:
    """The maximal stretches of consecutive integers in ``columns``: ``(first position, stop position,
    first column)``. Copying the active columns stretch by stretch (slices) instead of by one fancy
    index takes 0.026 s instead of 0.059 s for a 30 s KR15 log at 1 kHz (157 active of 312 columns, 11 stretches)."""
    cuts = np.flatnonzero(np.diff(columns) != 1) + 1
    starts, stops = np.concatenate([[0], cuts]), np.concatenate([cuts, [len(columns)]])
    return [(int(a), int(b), int(columns[a])) for a, b in zip(starts, stops)]


class LogProcessor:
    """Process one log block by block (module docstring): :meth:`rows` yields :class:`Rows`.

    Parameters
    ----------
    settings
        Processing settings.
    evaluate
        Base-regressor rows of filtered samples.
    source
        Names the log in messages.
    decimate
        Overrides the decimation (1 for validation: every sample).
    block
        Resampled samples per block.

    After :meth:`rows` is exhausted, ``rate_hz``, ``decimate``, ``duration_s`` (first to last
    sample) and ``notes`` describe what was done.
    """

    def __init__(self, settings: Processing, evaluate: Evaluate, source: str = "log",
                 decimate: int | None = None, block: int = BLOCK) -> None:
        self.settings, self.evaluate, self.source = settings.for_model(evaluate.closed), evaluate, source
        self._decimate_override, self.block = decimate, max(int(block), 1)
        self.rate_hz = self.duration_s = 0.0
        self.decimate = 1
        self.notes: list[str] = []
        self._keep_counts = np.zeros(2)  # kept joint rows, joint rows: final

    # -- driver -------------------------------------------------------------------------------
    def rows(self, blocks: Iterable[Block]) -> Iterator[Rows]:
        """Yield the estimation rows of a log given as blocks of cleaned samples.

        Raises
        ------
        SignalError
            The log is too short for the filter, has a rate too low for the cut-off, changes
            its set of logged velocities, or nothing moves.
        """
        blocks = iter(blocks)
        head, count = [], 0
        for blk in blocks:  # the first intervals give the default rate
            if len(blk.t):
                head.append(blk)
                count += len(blk.t)
            if count > RATE_SAMPLES:
                break
        if count < 2:
            raise SignalError(f"{self.source}: {count} sample(s); need at least 2")
        self._start(head)
        for blk in head:
            yield from self._push(blk)
        for blk in blocks:
            if len(blk.t):
                yield from self._push(blk)
        yield from self._finish()

    def _start(self, head: list[Block]) -> None:
        s = self.settings
        t = np.concatenate([b.t for b in head])[: RATE_SAMPLES + 1]
        measured = log_rate(t)
        if measured < 1.0:  # a robot log samples far faster: the time column is not in seconds
            step = 1 / measured
            unit = next((name for name, size in (("nanoseconds", 1e5), ("microseconds", 1e2), ("milliseconds", 0.5))
                         if step >= size), "seconds")
            raise SignalError(f"{self.source}: the median time step is {step:.6g}; times must be in seconds"
                              + (f" and these look like {unit}: divide t by {_UNITS[unit]:g}" if unit != "seconds"
                                 else " (is this a log of joint samples?)"))
        rate = s.rate_hz or float(np.round(measured))
        if s.rate_hz is not None:
            check_resampling(self.source, rate, measured)
        if s.cutoff_hz is not None and not rate > 2 * s.cutoff_hz:
            raise SignalError(
                f"{self.source}: sample rate {rate:g} Hz is too low for a {s.cutoff_hz:g} Hz cut-off; "
                f"lower --cutoff below {rate / 2:g} Hz"
            )
        self.rate_hz = rate
        self.decimate = self._decimate_override or s.decimate or (
            1 if s.cutoff_hz is None else max(1, int(rate // (2.5 * s.cutoff_hz))))
        self._logged_dq = s.use_logged_velocity and head[0].dq is not None
        if s.use_logged_velocity and not self._logged_dq:
            raise SignalError(f"{self.source} has no velocities; fit with --differentiate (the default) "
                              "to differentiate the positions")
        self._sos = None if s.cutoff_hz is None else butterworth(s.order, s.cutoff_hz, rate)
        self._margin = margin_samples(s, rate)
        self._settle = settle_samples(s, rate)
        self._edge = edge_samples(s, rate)
        self._guard = guard_samples(s, rate)
        self._gap = gap_samples(s, rate)
        self._reach = max(self._settle + 4, self._guard + 2)  # filtered positions needed beyond a block
        self._context = max(self._reach + self._settle, self._edge)
        self._log_t0 = float(head[0].t[0])
        self._gaps, self._longest = 0, 0.0  # bridged gaps longer than 5 samples
        self._splits = _Splits()
        self._width_of = self._width(head[0])
        self._first_moving: int | None = None  # log-wide grid indices (module docstring)
        self._last_moving = -1
        self._keep_counts = np.zeros(2)  # kept joint rows, joint rows: final
        self._pending_counts = np.zeros(2)  # the same for tentative rows
        self._work = np.empty(0)  # parallel-filter workspace
        self._dof = self._row_width = 0
        self._span: tuple[int, int] | None = None  # log-wide grid indices of the processed segments
        self._offset = 0
        self._begin(self._log_t0, 0)

    def _begin(self, t0: float, offset: int) -> None:
        """Start a segment (the log's start, or the first sample after a split gap) at time ``t0``,
        grid index ``offset`` of the log."""
        # resampler state: first time, last raw sample (relative time, values), next grid index
        self._t0, self._offset = t0, offset
        self._last: tuple[float, NDArray[np.float64]] | None = None
        self._next = 0
        # resampled grid buffer: rows [self._buf0, self._buf0 + len) of q | tau | dq
        self._buf = np.empty((0, self._width_of))
        self._buf0 = 0
        self._done = 0  # grid index where the next block starts
        self._n: int | None = None  # grid length of the segment, known at its end
        self._log_end = False  # the segment ends the log

    def _width(self, blk: Block) -> int:
        dof = blk.q.shape[1]
        return dof * (3 if self._logged_dq else 2)

    # -- resampling ---------------------------------------------------------------------------
    def _push(self, blk: Block) -> Iterator[Rows]:
        if self._logged_dq and blk.dq is None:
            raise SignalError(f"{self.source}: velocities stop at t = {blk.t[0]:.6g} s; "
                              "fit with --differentiate (the default) to differentiate the positions")
        start = 0
        previous = self._t0 + self._last[0] if self._last is not None else blk.t[0]
        steps = np.diff(blk.t, prepend=previous)
        for cut in np.flatnonzero(steps > self._gap / self.rate_hz):  # a split gap ends the segment
            yield from self._resample(_rows_of(blk, start, cut))
            yield from self._end()
            self._splits.gap(float(blk.t[cut] - steps[cut] - self._log_t0), float(steps[cut]))
            self._begin(float(blk.t[cut]), self._offset + max(int(self._n or 0) + 1,
                                                              int(np.round((blk.t[cut] - self._t0) * self.rate_hz))))
            start = cut
        yield from self._resample(_rows_of(blk, start, len(blk.t)))

    def _resample(self, blk: Block) -> Iterator[Rows]:
        if not len(blk.t):
            return
        rel = blk.t - self._t0
        values = self._values(blk)
        if self._last is not None:
            rel = np.concatenate([[self._last[0]], rel])
            values = np.vstack([self._last[1], values])
        dt = np.diff(rel)
        gaps = dt > 5.0 / self.rate_hz
        if gaps.any():
            self._gaps += int(gaps.sum())
            self._longest = max(self._longest, float(dt.max()))
        self._last = (float(rel[-1]), values[-1])
        stop = int(np.floor(rel[-1] * self.rate_hz)) + 2
        grid = np.arange(self._next, stop) / self.rate_hz
        grid = grid[grid <= rel[-1]]
        self._append(rel, values, grid)
        yield from self._process(final=False)

    def _values(self, blk: Block) -> NDArray[np.float64]:
        parts = [blk.q, blk.tau] + ([blk.dq] if self._logged_dq else [])
        return np.hstack(parts)

    def _append(self, rel: NDArray[np.float64], values: NDArray[np.float64], grid: NDArray[np.float64]) -> None:
        if not len(grid):
            return
        new = np.column_stack([np.interp(grid, rel, values[:, j]) for j in range(values.shape[1])])
        self._buf = np.vstack([self._buf, new])
        self._next += len(grid)

    def _finish(self) -> Iterator[Rows]:
        s = self.settings
        assert self._last is not None
        self.duration_s = self._t0 + self._last[0] - self._log_t0
        yield from self._end(log_end=True)
        if not self._splits.kept:
            n, need = self._splits.longest, 2 * self._margin
            what = (f"its longest stretch between gaps longer than {self._gap} samples has {n} samples"
                    if self._splits.count else f"{n} samples")
            raise SignalError(
                f"{self.source}: {what} ({(n - 1) / self.rate_hz:.3g} s), fewer than the {need} the "
                + (f"filter needs at {s.cutoff_hz:g} Hz; record a longer log or raise --cutoff" if s.cutoff_hz is not None
                   else "differentiation needs; record a longer log")
            )
        if s.trim_rest and self._first_moving is None:
            raise SignalError(f"{self.source}: no joint moves faster than {s.rest_speed:g} rad/s; nothing to identify")
        self._write_notes()

    def _end(self, log_end: bool = False) -> Iterator[Rows]:
        """Flush the segment as a log's end: its grid up to the last sample, filtered with end padding."""
        last = self._last
        assert last is not None
        n = int(np.floor(last[0] * self.rate_hz + 1e-9)) + 1
        grid = np.arange(self._next, n) / self.rate_hz
        self._append(np.array([last[0]]), last[1][None, :], grid)  # beyond the last sample: its value
        self._n, self._log_end = n, log_end
        if self._splits.segment(n, n >= 2 * self._margin):  # a segment too short to use is dropped, not checked
            if self._guard:  # before the guard's filter takes memory of its length
                check_guard(self.source, self.settings.min_speed_guard, self._guard, n, self.rate_hz)
            yield from self._process(final=True)
            self._span = (self._offset if self._span is None else self._span[0], self._offset + n)

    # -- blocks of the resampled log ----------------------------------------------------------
    def _process(self, final: bool) -> Iterator[Rows]:
        end = self._buf0 + len(self._buf)
        while self._done < end:
            a = self._done
            b = min(a + self.block, end)
            if not final and (b + self._context > end or end < 2 * self._margin):  # a short segment may be dropped
                return
            yield from self._block(a, b)
            self._done = b
            keep_from = max(0, b - 2 * self._context - 8)
            if keep_from > self._buf0:
                self._buf = self._buf[keep_from - self._buf0 :].copy()
                self._buf0 = keep_from

    def _grid(self, lo: int, hi: int) -> NDArray[np.float64]:
        return self._buf[lo - self._buf0 : hi - self._buf0]

    def _block(self, a: int, b: int) -> Iterator[Rows]:
        s, n_end = self.settings, self._buf0 + len(self._buf)
        dof = self._buf.shape[1] // (3 if self._logged_dq else 2)
        reach = self._reach
        wa, wb = max(0, a - reach - self._settle), min(n_end, b + reach + self._settle)
        window = self._lowpass(self._grid(wa, wb))
        fa, fb = max(0, a - reach), min(n_end, b + reach)  # filtered positions valid here
        qf = window[fa - wa : fb - wa, :dof]
        dqf = (window[fa - wa : fb - wa, 2 * dof :] if self._logged_dq else derivative(qf, self.rate_hz))
        ddqf = derivative(dqf, self.rate_hz)
        tauf = window[a - wa : b - wa, dof : 2 * dof]
        tau_raw = self._grid(a, b)[:, dof : 2 * dof]
        inner = slice(a - fa, b - fa)
        lo, hi = self._bounds(a, b, dqf[inner])
        k = self.decimate
        start = max(a, lo)
        index = np.arange(start + (lo - start) % k, min(b, hi), k) if start < min(b, hi) else np.zeros(0, np.intp)
        keep_all = self._keep(dqf, a - fa, b - a)
        used = keep_all[max(a, lo) - a : max(min(b, hi), max(a, lo)) - a]
        tentative_from = self._last_moving + 1 - self._offset if s.trim_rest and not self._log_end else hi
        self._count(used, max(a, lo), tentative_from)
        if not len(index):
            return
        yb = self._regressor(qf, dqf, ddqf, fa, index)
        rows = index - a
        keep = keep_all[rows]
        final_mask = index < tentative_from
        for mask, tentative in ((final_mask, False), (~final_mask, True)):
            if mask.any():
                yield Rows(self._offset + index[mask], self._t0 + index[mask] / self.rate_hz, yb[mask], tauf[rows[mask]],
                           tau_raw[rows[mask]], keep[mask], tentative, self._splits.count)

    def _lowpass(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._sos is None:
            return x
        return zero_phase(x, self._sos, min(self._margin, len(x) - 1))

    def _bounds(self, a: int, b: int, dq: NDArray[np.float64]) -> tuple[int, int]:
        """Rows ``[lo, hi)`` of the log to use, as far as known after block ``[a, b)``."""
        s, edge, offset = self.settings, self._edge, self._offset
        n = self._n
        if s.trim_rest:  # the log's rest, not a segment's: a gap in motion is no rest
            moving = np.flatnonzero(np.any(np.abs(dq) > s.rest_speed, axis=1))
            if len(moving):
                if self._first_moving is None:
                    self._first_moving = offset + a + int(moving[0])
                self._last_moving = offset + a + int(moving[-1])
            lo = np.iinfo(np.intp).max if self._first_moving is None else self._first_moving - offset
            hi = (self._last_moving + 1 - offset) if self._log_end else np.iinfo(np.intp).max
        else:
            lo, hi = 0, np.iinfo(np.intp).max
        lo = max(lo, edge)
        if n is not None:
            hi = min(hi, n - edge)
        return lo, hi

    def _keep(self, dq: NDArray[np.float64], offset: int, count: int) -> NDArray[np.bool_]:
        """Per sample and joint of the block: at least ``min_speed`` and no slower sample within the guard."""
        s = self.settings
        if s.min_speed <= 0:
            return np.ones((count, dq.shape[1]), bool)
        g = self._guard
        lo, hi = max(0, offset - g), min(len(dq), offset + count + g)
        slow = np.abs(dq[lo:hi]) < s.min_speed
        near = scipy.ndimage.maximum_filter1d(slow, size=2 * g + 1, axis=0, mode="nearest")
        return ~near[offset - lo : offset - lo + count]

    def _count(self, used: NDArray[np.bool_], first: int, tentative_from: int) -> None:
        """Count kept joint rows for the note; rows from ``tentative_from`` on are pending."""
        if self.settings.min_speed <= 0:
            return
        split = max(0, min(len(used), tentative_from - first))
        if split > 0:  # final rows: pending rows before them are final too
            self._keep_counts += self._pending_counts + [used[:split].sum(), used[:split].size]
            self._pending_counts[:] = 0
        self._pending_counts += [used[split:].sum(), used[split:].size]

    def _regressor(self, qf: NDArray[np.float64], dqf: NDArray[np.float64], ddqf: NDArray[np.float64],
                   fa: int, index: NDArray[np.intp]) -> NDArray[np.float64]:
        """Parallel-filtered base-regressor rows at grid ``index`` (filtered signals start at ``fa``)."""
        if not self.settings.parallel_filter or self._sos is None:
            r = index - fa
            return self.evaluate(qf[r], dqf[r], ddqf[r])
        if not self._row_width:
            probe = self.evaluate(qf[:1], dqf[:1], ddqf[:1])
            self._dof, self._row_width = probe.shape[1], probe.shape[1] * probe.shape[2]
        lo, hi = max(0, index[0] - self._settle) - fa, min(fa + len(qf), index[-1] + 1 + self._settle) - fa
        pad = min(self._margin, hi - lo - 1)
        work: list[NDArray[np.float64]] = []

        def buffer(width: int) -> NDArray[np.float64]:  # reused between blocks: no page faults
            size = (hi - lo + 2 * pad) * width
            if self._work.size < size:
                self._work = np.empty(size)
            work[:] = [self._work[:size].reshape(hi - lo + 2 * pad, width)]
            return work[0][pad : pad + hi - lo]

        active = self.evaluate.active(qf[lo:hi], dqf[lo:hi], ddqf[lo:hi], buffer)
        filtered = zero_phase_inplace(work[0], pad, self._sos, threads=2)
        out = np.zeros((len(index), self._row_width))
        rows = index - fa - lo
        if len(rows):  # consecutive rows (undecimated) as a view; stretches of consecutive columns as slices
            picked = filtered[rows[0]:rows[-1] + 1] if rows[-1] - rows[0] + 1 == len(rows) else filtered[rows]
            for first, stop, column in _stretches(active):
                out[:, column:column + stop - first] = picked[:, first:stop]
        return out.reshape(len(index), self._dof, -1)

    # -- notes --------------------------------------------------------------------------------
    def _write_notes(self) -> None:
        s, rate = self.settings, self.rate_hz
        assert self._span is not None
        first, n = self._span  # log-wide grid indices
        if self._splits.count:
            self.notes.append(self._splits.note(self._gap, rate, self._edge, 2 * self._margin))
        if self._gaps:
            self.notes.append(f"{self._gaps} gaps longer than 5 samples bridged by interpolation "
                              f"(longest {self._longest:.3g} s)")
        lo, hi = first, n
        if s.trim_rest:
            lo, hi = int(self._first_moving), self._last_moving + 1
            if lo > first or hi < n:
                self.notes.append(f"trimmed {(lo - first) / rate:.3g} s of rest at the start and {(n - hi) / rate:.3g} s "
                                  "at the end")
        edge = self._edge
        if lo < first + edge or hi > n - edge:
            self.notes.append(f"dropped up to {edge / rate:.3g} s at each end where the log starts or ends in motion "
                              "(filter transient)")
        if s.min_speed > 0:
            share = self.excluded_share
            periods = "period" if s.min_speed_guard == 1 else "periods"
            guard = f" or within {s.min_speed_guard:g} cut-off {periods} of such a row" if s.min_speed_guard > 0 else ""
            note = f"excluded {100 * share:.1f} % of joint rows slower than {s.min_speed:g}{guard}"
            if share > NOTE_EXCLUDED:
                note += (f" (more than {100 * NOTE_EXCLUDED:g} %: a stopping joint sticks and its friction is not "
                         "Fc·sign(dq); --min-speed 0 keeps every row)")
            self.notes.append(note)

    @property
    def excluded_share(self) -> float:
        """Share of the used joint rows that ``min_speed`` excluded (0 when it is 0), final once
        :meth:`rows` is exhausted."""
        kept, total = self._keep_counts
        return float(1 - kept / total) if total else 0.0
