"""A log's clock rebuilt from its controller's ticks, when the log itself shows it was stamped on receipt.

A log recorded on a PC often carries the PC's receive times rather than the controller's sample
times (the Franka Panda log of Gaz et al. 2019: ``../shared/realdata``). The samples themselves
still come one per control tick, so a row's position increment over its measured velocity,
``Δq·dq/|dq|²`` for its fastest joint, is the true interval since the row before: a whole
number of ticks. When the logged intervals disagree with those whole numbers, each row can be
re-dated by the ticks it spans.

**Evidence** (:func:`detect`, on the first :data:`WINDOW` rows of a log, held back until it is
decided): a row *moves* when its fastest joint moves more than :data:`QUANTA` position quanta (the
smallest position step the log shows) per tick. The tick period is the median of the moving
rows' ratios over their nearest whole counts (the largest of the median ratio and its halves,
thirds, quarters for which :data:`EVIDENCE` of the ratios fall within :data:`CLEAR` of a whole
number: a log that skips ticks). Samples taken at irregular true times give ratios spread
evenly between whole numbers (about ``2·CLEAR``, 20 %, within ``CLEAR`` of one); samples on
ticks give nearly all (Panda: 98.8 %). The clock is rebuilt when the ratios give whole numbers
and the *logged* intervals miss those counts by more than ``CLEAR`` on at least :data:`MISSED`
of the rows where the count is clear. Stamps that are the true sample times (a simulation's,
or irregular sample times stamped as taken) agree with the counts wherever these are clear and
are kept; ``ident simulate --jitter`` moves the stamps of samples taken on a uniform grid, so
its stamps are not the sample times, and they are rebuilt (to the grid).

**Rebuild** (:class:`ClockRule`, streamed block by block, causal): as
``datasets/panda_gaz2019/to_csv.py --tick-clock`` does, a row repeating its predecessor in every
signal is a missed packet and is dropped; a moving row whose ratio
``(q_j − q_j,ref) / (dq_j · period)`` from the last row kept (``j`` its fastest joint) is within
:data:`CLEAR` of a whole number advances by that many ticks, and a row advancing by none (the
same tick) is dropped; any other row (at rest, or its ratio between whole numbers: a velocity
near zero, a lagging velocity under strong acceleration) advances by its logged interval in
whole ticks, at least one. (Rounding every moving row's ratio instead miscounted the Panda's
ambiguous rows: its rebuilt clock then drifted about three times as far from the PC's.) The rebuilt time of a row is the first row's
logged time plus its ticks times the tick's length on the logged clock: the logged span of the
detection window over the ticks counted in it, so that the rebuilt clock runs at the logged
clock's rate and only the rows' jitter is removed.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ident import defaults
from ident.logs.cleaning import Samples

#: ``--clock`` rules: ``auto`` rebuilds when the log shows receive-time stamps, ``logged`` keeps the
#: time stamps as logged, ``ticks`` rebuilds whenever the log's samples are on ticks.
CLOCKS = defaults.CLOCKS
#: A ratio within this share of a period of a whole number of periods is a clear tick count.
CLEAR = 0.1
#: The samples are on ticks when at least this share of the moving rows' counts are clear.
EVIDENCE = 0.9
#: ``auto`` rebuilds when the logged intervals miss the clear counts on at least this share of them.
MISSED = 0.05
#: Rows held back to decide on a log's clock.
WINDOW = 1 << 14
#: Fewest moving rows in the window for any decision on ticks.
MIN_MOVING = 100
#: A row moves when its fastest joint moves more than this many position quanta per tick.
QUANTA = 10
#: The logged intervals and the increments over velocities must agree within this factor (median
#: against median) for their disagreement to be a question of the clock rather than of units.
SCALE = 2.0


class ClockError(ValueError):
    """``--clock ticks`` on a log whose samples show no controller ticks."""


def check_clock(clock: str) -> str:
    """``clock`` if it is a rule of :data:`CLOCKS`.

    Raises
    ------
    ValueError
        Another word (the message lists the rules).
    """
    if clock not in CLOCKS:
        raise ValueError(f"--clock {clock!r}: choose one of {', '.join(CLOCKS)}")
    return clock


@dataclass(frozen=True)
class ClockEvidence:
    """What the first rows of a log say about its clock (:func:`detect`).

    Attributes
    ----------
    rows, moving
        Rows examined; rows whose fastest joint moves more than ``min_step`` per tick.
    period
        Tick period (s) counted with (NaN when no period shows).
    min_step
        Position step per tick (rad or m) above which a row moves (:data:`QUANTA` quanta).
    clear
        Share of the moving rows whose ratio is within :data:`CLEAR` of whole periods.
    missed
        Share of those whose logged interval is more than :data:`CLEAR` periods off their count.
    reason
        Why there is no evidence (no velocities, too few moving rows); empty otherwise.
    """

    rows: int
    moving: int
    period: float
    min_step: float
    clear: float
    missed: float
    reason: str = ""

    @property
    def on_ticks(self) -> bool:
        """The samples are on a controller's ticks."""
        return not self.reason and self.clear >= EVIDENCE

    @property
    def receive_times(self) -> bool:
        """On ticks, and the logged stamps miss them: ``auto`` rebuilds."""
        return self.on_ticks and self.missed >= MISSED

    def describe(self) -> str:
        """One line: the shares the decision rests on."""
        if self.reason:
            return self.reason
        return (f"{100 * self.clear:.1f} % of {self.moving} moving rows span whole {1e3 * self.period:.3g} ms ticks "
                f"(Δq/dq within {CLEAR:g} tick; {EVIDENCE:.0%} needed), the logged intervals miss "
                f"{100 * self.missed:.1f} % of those counts ({MISSED:.0%} rebuilds)")


def _fastest(q: NDArray[np.float64], dq: NDArray[np.float64], q_ref: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Per row, the fastest joint's position step from ``q_ref`` and its velocity."""
    j = np.argmax(np.abs(dq), axis=1)
    rows = np.arange(len(q))
    return q[rows, j] - q_ref[rows, j], dq[rows, j]


def _advance(t: NDArray[np.float64], q: NDArray[np.float64], dq: NDArray[np.float64], t_ref: NDArray[np.float64],
             q_ref: NDArray[np.float64], period: float, min_step: float) -> NDArray[np.int64]:
    """Ticks each row advances from its reference row (module docstring; 0: the same tick): the
    ratio's whole number when it is clear, else the logged interval's (at least one)."""
    step, speed = _fastest(q, dq, q_ref)
    moving = np.abs(speed) * period > min_step
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(moving, step / np.where(moving, speed, 1.0) / period, 0.0)
    count = np.rint(ratio)
    by_clock = np.maximum(np.rint((t - t_ref) / period), 1)
    clear = moving & (np.abs(ratio - count) <= CLEAR)
    return np.where(clear, np.maximum(count, 0), by_clock).astype(np.int64)


@dataclass
class TickCounter:
    """The tick of each row of a log given block by block (module docstring), causal.

    Parameters
    ----------
    period
        Tick period (s) of the ratio counts and of the rows at rest.
    min_step
        Position step per tick (rad or m) above which a row moves.
    """

    period: float
    min_step: float
    #: Tick of the last row kept; rows dropped as repeating every signal of the row before, and
    #: (the others) as on the tick of the last row kept.
    tick: int = field(default=0, init=False)
    dropped_repeats: int = field(default=0, init=False)
    dropped_same_tick: int = field(default=0, init=False)
    _ref: tuple[float, NDArray[np.float64]] | None = field(default=None, init=False, repr=False)  # last row kept: t, q
    _previous: tuple[NDArray[np.float64], ...] | None = field(default=None, init=False, repr=False)  # last row: q, dq, effort

    def count(self, t: NDArray[np.float64], q: NDArray[np.float64], dq: NDArray[np.float64],
              effort: NDArray[np.float64]) -> NDArray[np.int64]:
        """Ticks since the log's first row of the next rows; -1 for a row dropped."""
        n = len(t)
        if n == 0:
            return np.zeros(0, np.int64)
        start = 0
        ticks = np.full(n, -1, np.int64)
        if self._ref is None:  # the log's first row is tick 0
            self._ref, self._previous = (float(t[0]), q[0].copy()), (q[0].copy(), dq[0].copy(), effort[0].copy())
            ticks[0], start = 0, 1
        if start == n:
            return ticks
        signals = (q, dq, effort)
        before = [np.vstack([self._previous[i][None], s[start:-1]]) for i, s in enumerate(signals)]
        repeat = np.logical_and.reduce([(s[start:] == b).all(axis=1) for s, b in zip(signals, before)])
        refs = np.arange(start - 1, n - 1)  # each row's reference row, -1: the one kept before this block
        t_ref = np.concatenate([[self._ref[0]], t[start:-1]])
        q_ref = np.vstack([self._ref[1][None], q[start:-1]])
        adv = _advance(t[start:], q[start:], dq[start:], t_ref, q_ref, self.period, self.min_step)
        drop = repeat | (adv == 0)
        # A row after a dropped one counts from the dropped row's reference, not from it.
        for k in np.flatnonzero(drop):
            k = int(k)
            while k + 1 < len(adv) and drop[k]:
                ref = int(refs[k])
                if refs[k + 1] == ref:  # already counted from there
                    break
                refs[k + 1] = ref
                tr, qr = (self._ref[0], self._ref[1]) if ref < start else (t[ref], q[ref])
                i = k + 1 + start
                adv[k + 1] = _advance(t[i:i + 1], q[i:i + 1], dq[i:i + 1], np.array([tr]), qr[None], self.period,
                                      self.min_step)[0]
                drop[k + 1] = repeat[k + 1] or adv[k + 1] == 0
                k += 1
        self.dropped_repeats += int(np.count_nonzero(repeat))
        self.dropped_same_tick += int(np.count_nonzero(drop & ~repeat))
        kept = ~drop
        ticks[start:][kept] = self.tick + np.cumsum(adv[kept])
        if kept.any():
            last = start + int(np.flatnonzero(kept)[-1])
            self.tick = int(ticks[last])
            self._ref = (float(t[last]), q[last].copy())
        self._previous = (q[-1].copy(), dq[-1].copy(), effort[-1].copy())
        return ticks


def _quantum(q: NDArray[np.float64]) -> float:
    """The smallest position step the log shows (its resolution; 0 if nothing moves)."""
    steps = np.abs(np.diff(q, axis=0))
    steps = steps[steps > 0]
    return float(steps.min()) if steps.size else 0.0


def _clear(ratio: NDArray[np.float64], period: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Whole periods nearest to each ratio, and whether the ratio is within :data:`CLEAR` of them (and > 0)."""
    count = np.rint(ratio / period)
    return count, (np.abs(ratio / period - count) <= CLEAR) & (count > 0)


def detect(t: NDArray[np.float64], q: NDArray[np.float64], dq: NDArray[np.float64] | None) -> ClockEvidence:
    """What a log's first rows say about its clock (module docstring).

    Parameters
    ----------
    t, q, dq
        Cleaned samples (times strictly increasing); ``dq`` ``None`` when the log has no velocities.
    """
    rows = len(t)
    if dq is None:
        return ClockEvidence(rows, 0, float("nan"), 0.0, 0.0, 0.0, "no logged velocities")
    if rows < 2:
        return ClockEvidence(rows, 0, float("nan"), 0.0, 0.0, 0.0, f"only {rows} rows")
    interval = np.diff(t)
    coarse = float(np.median(interval))
    min_step = QUANTA * _quantum(q)
    step, speed = _fastest(q[1:], dq[1:], q[:-1])
    moving = np.abs(speed) * coarse > min_step
    if np.count_nonzero(moving) < MIN_MOVING:
        return ClockEvidence(rows, int(np.count_nonzero(moving)), float("nan"), min_step, 0.0, 0.0,
                             f"{np.count_nonzero(moving)} moving rows in the first {rows} (need {MIN_MOVING})")
    ratio = step[moving] / speed[moving]
    interval = interval[moving]
    positive = ratio[ratio > 0]
    base = float(np.median(positive)) if positive.size else coarse
    if not 1 / SCALE <= coarse / base <= SCALE:  # not a question of jitter: units (ns, ms, deg/s) or no ticks
        return ClockEvidence(rows, int(ratio.size), float("nan"), min_step, 0.0, 0.0,
                             f"the median logged interval ({coarse:.4g}) and the median position increment over "
                             f"velocity ({base:.4g} s) differ by more than a factor {SCALE:g}: time or velocity not in SI units")
    # a log that skips ticks has a median ratio of several: the longest of its fractions that counts clearly
    parts = next((n for n in (1, 2, 3, 4) if _clear(ratio, base / n)[1].mean() >= EVIDENCE), 1)
    count, clear = _clear(ratio, base / parts)
    period = float(np.median(ratio[clear] / count[clear])) if clear.any() else base
    count, clear = _clear(ratio, period)
    missed = np.abs(interval[clear] / period - count[clear]) > CLEAR
    return ClockEvidence(rows, int(ratio.size), period, min_step, float(clear.mean()),
                         float(missed.mean()) if missed.size else 0.0)


class ClockRule:
    """``--clock``: the cleaned samples of a log given block by block, re-dated by its ticks or as logged.

    Parameters
    ----------
    clock
        ``"auto"``, ``"logged"`` or ``"ticks"`` (:data:`CLOCKS`).
    source
        Names the log in messages.

    Raises
    ------
    ValueError
        An unknown rule.
    """

    def __init__(self, clock: str, source: str) -> None:
        self.clock, self.source = check_clock(clock), source
        self.evidence: ClockEvidence | None = None
        self.rebuilt = False
        self.length = float("nan")  # s, the rebuilt tick's length on the logged clock
        self.notes: tuple[str, ...] = ()

    def blocks(self, samples: Iterable[Samples]) -> Iterator[Samples]:
        """The samples, re-dated by the ticks they span when the rule says so; ``notes`` is complete at the end.

        Raises
        ------
        ClockError
            ``"ticks"`` on a log whose first :data:`WINDOW` rows show no ticks.
        """
        if self.clock == "logged":
            yield from samples
            return
        stream = iter(samples)
        held, size = [], 0
        for block in stream:
            held.append(block)
            size += len(block.t)
            if size >= WINDOW:
                break
        if not held:
            return
        window, rest = _split(_concatenate(held), WINDOW)  # the same window whatever the blocks
        evidence = self.evidence = detect(window.t, window.q, window.dq)
        if self.clock == "ticks" and not evidence.on_ticks:
            raise ClockError(f"--clock ticks: {self.source}: {evidence.describe()}: its samples are not on a controller's "
                             "ticks; use --clock logged (or auto)")
        self.rebuilt = evidence.on_ticks if self.clock == "ticks" else evidence.receive_times
        if not self.rebuilt:  # the blocks as they came: the same samples, bit for bit, as "logged"
            yield from held
            yield from stream
            return
        stream = itertools.chain(rest, stream)
        counter = TickCounter(evidence.period, evidence.min_step)
        first = _rebuild_window(window, counter)
        origin, length = float(window.t[0]), first[1]
        self.length = length
        moved, kept = 0.0, 0
        for block, ticks in itertools.chain([(window, first[0])], ((b, None) for b in stream)):  # streamed
            if ticks is None:
                ticks = counter.count(block.t, block.q, block.dq, block.effort)
            keep = ticks >= 0
            t = origin + ticks[keep] * length
            moved = max(moved, float(np.max(np.abs(t - block.t[keep]), initial=0.0)))
            kept += int(np.count_nonzero(keep))
            if keep.any():
                yield Samples(t, block.q[keep], block.dq[keep], block.effort[keep])
        repeats = f", {counter.dropped_repeats} repeating the row before" if counter.dropped_repeats else ""
        self.notes = (f"time rebuilt from {1e3 * length:.3g} ms ticks: {kept} rows' stamps moved by up to {1e3 * moved:.3g} ms; "
                      f"{counter.dropped_same_tick} rows on the tick of the row before dropped{repeats}; "
                      f"--clock {self.clock}: {evidence.describe()}",)


def _rebuild_window(window: Samples, counter: TickCounter) -> tuple[NDArray[np.int64], float]:
    """The ticks of the detection window's rows and the tick's length on the logged clock (s)."""
    ticks = counter.count(window.t, window.q, window.dq, window.effort)
    kept = np.flatnonzero(ticks >= 0)
    span = ticks[kept[-1]]
    return ticks, (float(window.t[kept[-1]] - window.t[0]) / span if span > 0 else counter.period)


def _split(samples: Samples, rows: int) -> tuple[Samples, list[Samples]]:
    """The first ``rows`` samples, and the rest (as a list of at most one block)."""
    if len(samples.t) <= rows:
        return samples, []
    def part(sl: slice) -> Samples:
        return Samples(samples.t[sl], samples.q[sl], None if samples.dq is None else samples.dq[sl], samples.effort[sl])
    return part(slice(None, rows)), [part(slice(rows, None))]


def _concatenate(blocks: list[Samples]) -> Samples:
    if len(blocks) == 1:
        return blocks[0]
    dq = None if blocks[0].dq is None else np.concatenate([b.dq for b in blocks])
    return Samples(np.concatenate([b.t for b in blocks]), np.concatenate([b.q for b in blocks]), dq,
                   np.concatenate([b.effort for b in blocks]))
