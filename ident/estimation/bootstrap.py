"""The moving-block bootstrap of ``--uncertainty bootstrap`` (Künsch 1989), in constant memory.

The method and its defaults are described with the other σ methods in
:mod:`ident.estimation.uncertainty`; this module holds its pieces: per log, the segments of
``g`` consecutive used samples whitened by the full fit's factor (:func:`log_segments`, made
where the log's rows are: in this process or on a Dask worker), the block length per log
(:func:`bootstrap_blocks`, Politis & White's rule by default: :func:`politis_white_block`), and
the draws, each an exact least-squares refit by a ``p × p`` solve (:func:`bootstrap_covariance`; with
instruments, a first-order step: :func:`solve_draws`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ident.errors import IdentifiabilityError
from ident.estimation.block_length import MIN_OBSERVATIONS, circular_block_length
from ident.estimation.least_squares import MAX_CONDITION
from ident.estimation.passes import LogPasses, Replay
from ident.estimation.uncertainty import Fitted, RowWeights, Uncertainty, UncertaintySettings, instruments, lag_bound, scores
from ident.logs.processing import Rows

#: The bootstrap's segments take at most this many bytes.
SEGMENT_BUDGET = 32 * 2**20
#: The bootstrap sums as many draws at once as fit in this many bytes.
DRAW_BATCH = 32 * 2**20
#: How :func:`politis_white_block` combines the score components' block lengths.
BLOCK_STATISTIC = np.median
#: The bootstrap fails when more than this share of its draws do not identify every parameter.
MAX_FAILED_DRAWS = 0.1


def segment_length(samples: Sequence[int], p: int) -> int:
    """The bootstrap's segment length: the smallest power of 2 whose segments (:class:`Segments`)
    for logs of ``samples`` used samples fit :data:`SEGMENT_BUDGET`."""
    g = 1
    while sum(math.ceil(n / g) for n in samples) * (p * (p + 2) + 1) * 8 > SEGMENT_BUDGET:
        g *= 2
    return g


def bootstrap_blocks(settings: UncertaintySettings, segments: Sequence[Segments], g: int, samples: Sequence[int],
                     rates: Sequence[float], paths: Sequence[str]) -> list[int]:
    """Per log, the bootstrap's block length in used samples: ``settings.block_s``, else by
    ``settings.block_rule`` (Politis–White on the log's segment scores, :func:`log_segments`;
    or ``ceil(T^{1/3})``), at most a quarter of the log (:func:`lag_bound`, the bound of the HAC
    lags, for the same reason: the draws of blocks that long vary less than the estimate, as
    their few blocks overlap and the log's ends are rarely drawn; on a 60 s, 1481-sample log the
    median σ with blocks of 3, 15 and 29 s was 1.08, 0.63 and 0.46 of the Politis–White σ).
    The rules' blocks are cut to the bound (they reach it only on logs of fewer than 144 used
    samples: Politis–White's own cap is ``3 √T``).

    Raises
    ------
    ValueError
        A given block longer than a quarter of its log.
    """
    blocks = []
    for seg, n, rate, path in zip(segments, samples, rates, paths):
        bound = max(1, lag_bound(n))
        if settings.block_s is not None:
            b = max(1, round(settings.block_s * rate))
            if b > bound:
                raise ValueError(f"bootstrap block length {b / rate:.3g} s ({b} samples) is longer than a quarter of "
                                 f"{path} ({n / rate:.3g} s of used samples, at most {bound / rate:.3g} s): blocks that "
                                 "long bias σ towards 0; choose a shorter --block-length or leave it out")
        elif settings.block_rule == "cube-root":
            b = min(math.ceil(n ** (1.0 / 3.0)), bound)
        else:
            b = min(politis_white_block(seg.scores) * g, bound)
        blocks.append(b)
    return blocks


def politis_white_block(scores: NDArray[np.float64]) -> int:
    """The block length (in rows of ``scores``) of Politis & White's rule
    (:func:`ident.estimation.block_length.circular_block_length`) per score component; the median over the
    components that vary, at least 1. (The largest over the components gave σ too wide on the
    Panda halves, 100 % within ±2 for the 64 parameters; the median 93.8 %, measured with
    ``arch``'s implementation and the processing defaults then: ``bench/calibration.py``.)

    Raises
    ------
    ValueError
        Fewer than :data:`ident.estimation.block_length.MIN_OBSERVATIONS` rows.
    """
    if len(scores) < MIN_OBSERVATIONS:
        raise ValueError(f"{len(scores)} bootstrap segments: the Politis–White block rule needs at least "
                         f"{MIN_OBSERVATIONS}; give --block-length S")
    varying = scores[:, np.std(scores, axis=0) > 0]
    if not varying.shape[1]:
        return 1
    return max(1, math.ceil(float(BLOCK_STATISTIC(circular_block_length(varying)))))


@dataclass(frozen=True)
class Segments:
    """One log's bootstrap segments of ``g`` consecutive used samples, whitened by the full fit's
    factor ``R`` (``W_s = Y_s R^{-1}``, ``Y_s`` the segment's weighted rows; with instruments
    ``Z_s`` also ``V_s = Z_s L``, :attr:`ident.estimation.uncertainty.Fitted.instruments`, else ``V_s = W_s``).

    Attributes
    ----------
    grams
        ``V_sᵀ W_s`` per segment, ``(segments, p, p)`` (the whole fit's sum is the identity).
    scores
        ``Σ_t g_t`` over the segment's samples at the estimate, ``(segments, p)`` (module docstring).
    whitened
        ``Lᵀ`` (``R^{-T}``) times the scores, ``(segments, p)``.
    residual_sq
        ``Σ_tj w_tj² e_tj²`` over the segment's rows at the estimate, ``(segments,)`` (with ``grams``
        and ``whitened`` it gives the Gram matrix of the segment's weighted ``[Y τ]``: a total least
        squares draw, :func:`ident.estimation.tls.refit_draws`).
    pieces
        The first segment of each stretch of consecutive samples: ``[0]``, and one more per gap
        that splits the log (:mod:`ident.logs.processing`); a bootstrap block stays within a stretch.
    """

    grams: NDArray[np.float64]
    scores: NDArray[np.float64]
    whitened: NDArray[np.float64]
    pieces: NDArray[np.intp] = field(default_factory=lambda: np.zeros(1, np.intp))
    residual_sq: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


@dataclass
class _SegmentSums:
    """Accumulates one log's :class:`Segments` chunk by chunk."""

    g: int
    weights: RowWeights
    beta: NDArray[np.float64]
    r_inv: NDArray[np.float64]
    left: NDArray[np.float64] | None = None
    grams: list[NDArray[np.float64]] = field(default_factory=list)
    scores: list[NDArray[np.float64]] = field(default_factory=list)
    residual_sq: list[float] = field(default_factory=list)
    offset: int = 0
    pieces: list[int] = field(default_factory=lambda: [0])
    piece: int | None = None

    def push(self, rows: Rows) -> None:
        if self.piece is not None and rows.segment != self.piece:
            self.pieces.append(-(-self.offset // self.g))  # a segment of g samples across the gap stays in the first
        self.piece = rows.segment
        w = self.weights(0, self.offset, rows)
        p = len(self.beta)
        whitened = (rows.yb * w[..., None]) @ self.r_inv  # (m, joints, p)
        z = instruments(rows)
        left = whitened if self.left is None else (z * w[..., None]) @ self.left
        g_t = scores(rows, w, self.beta)
        e_sq = np.sum((w * (rows.tau - rows.yb @ self.beta)) ** 2, axis=1)
        first = self.offset
        self.offset += len(rows.index)
        start = 0
        while start < len(g_t):
            segment = (first + start) // self.g
            stop = min(len(g_t), (segment + 1) * self.g - first)
            part = whitened[start:stop].reshape(-1, p)
            if segment == len(self.grams):
                self.grams.append(np.zeros((p, p)))
                self.scores.append(np.zeros(p))
                self.residual_sq.append(0.0)
            self.grams[segment] += left[start:stop].reshape(-1, p).T @ part
            self.scores[segment] += g_t[start:stop].sum(axis=0)
            self.residual_sq[segment] += float(e_sq[start:stop].sum())
            start = stop


def log_segments(replay: Replay, weights: RowWeights, g: int, beta: NDArray[np.float64],
                 r_inv: NDArray[np.float64], left: NDArray[np.float64] | None = None) -> Segments:
    """One log's bootstrap :class:`Segments` (``g``: :func:`segment_length` of all logs) at the
    estimate ``beta`` with ``R^{-1}`` of the whole fit's weighted rows (and ``L`` of their
    instruments, ``None``: the rows are their own)."""
    sums = _SegmentSums(g, weights, beta, r_inv, left)
    replay(sums.push)
    scores = np.array(sums.scores)
    pieces = np.unique([p for p in sums.pieces if p < len(scores)] or [0])
    return Segments(np.array(sums.grams), scores, scores @ (r_inv if left is None else left), pieces.astype(np.intp),
                    np.array(sums.residual_sq))


def draw_counts(rng: np.random.Generator, segments: Sequence[int], spans: Sequence[int],
                pieces: Sequence[NDArray[np.intp]] | None = None) -> NDArray[np.float64]:
    """How often one draw takes each segment: per log (``segments[i]`` segments, blocks of
    ``spans[i]``), blocks starting anywhere, uniformly with replacement, until the log is as long
    as it was (the last block cut); the logs' counts concatenated. With ``pieces``
    (:attr:`Segments.pieces` per log) a block lies within one stretch of consecutive samples:
    it starts anywhere it fits, and a stretch shorter than a block is one block of its own."""
    counts = []
    for i, (n, k) in enumerate(zip(segments, spans)):
        first = np.zeros(1, np.intp) if pieces is None else np.asarray(pieces[i], np.intp)
        if len(first) == 1:
            starts = rng.integers(0, n - k + 1, size=math.ceil(n / k))
            cells = (starts[:, None] + np.arange(k)).ravel()
        else:
            cells = _within_stretches(rng, first, n, k)
        counts.append(np.bincount(cells[:n], minlength=n).astype(float))
    return np.concatenate(counts)


def _within_stretches(rng: np.random.Generator, first: NDArray[np.intp], n: int, k: int) -> NDArray[np.intp]:
    """The segments one draw takes (at least ``n``, in order) from blocks of ``k`` segments that
    lie within the stretches starting at segments ``first`` (:func:`draw_counts`)."""
    sizes = np.diff(np.append(first, n))
    starts = np.concatenate([np.arange(a, a + max(size - k, 0) + 1) for a, size in zip(first, sizes)])
    room = np.concatenate([np.full(max(size - k, 0) + 1, min(size, k)) for size in sizes])
    taken: list[NDArray[np.intp]] = []
    total = 0
    while total < n:  # one round when every stretch holds a block
        pick = rng.integers(0, len(starts), size=math.ceil((n - total) / k))
        cells = starts[pick, None] + np.arange(k)
        taken.append(cells[np.arange(k) < room[pick, None]])
        total += len(taken[-1])
    return np.concatenate(taken)


def solve_draws(gram: NDArray[np.float64], whitened: NDArray[np.float64], residual_sq: NDArray[np.float64],
                limit: float, instrumented: bool = False) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The least-squares refit of bootstrap draws from their sums (:func:`bootstrap_covariance`):
    which draws identify every parameter (the eigenvalues of ``gram`` within a ratio ``limit``)
    and their steps ``R (β_d − β)``. (``residual_sq`` is not needed by this solve.)

    With instruments (``instrumented``, IDIM-IV) a draw's step is its score sum with the Jacobian
    fixed at the whole fit's, the identity in these coordinates (the estimating-function
    bootstrap; Hu & Kalbfleisch, "The estimating function bootstrap", Canadian Journal of
    Statistics 28(3), 2000): the just-identified IV estimate of a draw, re-solved, has no finite
    moments (Kinal, "The existence of moments of k-class estimators", Econometrica 48(1), 1980),
    so the spread of re-solved draws estimates no variance. On the five-bar's logged-noise
    logs of ``bench/closed_loop.py`` (6 mrad) re-solved draws gave σ 53 times the spread of the
    estimates over the seeds, the fixed Jacobian 4.4 (the classical IV σ 5.1); on the KR15 (3 mrad)
    2.4 and 2.0."""
    if instrumented:
        return np.ones(len(gram), dtype=bool), whitened
    eig = np.linalg.eigvalsh(gram)
    good = (eig[:, 0] > 0) & (eig[:, -1] <= limit * eig[:, 0])
    return good, np.linalg.solve(gram[good], whitened[good][..., None])[..., 0]


def bootstrap_covariance(settings: UncertaintySettings, segments: Sequence[Segments], blocks: Sequence[int],
                         g: int, rates: Sequence[float], r_inv: NDArray[np.float64],
                         refit: Callable[..., tuple[NDArray[np.bool_], NDArray[np.float64]]] = solve_draws
                         ) -> Uncertainty:
    """The moving-block bootstrap covariance from every log's segments (:func:`log_segments`, in
    the logs' order) and block lengths (:func:`bootstrap_blocks`).

    A draw that takes segment ``s`` ``c_s`` times is refitted exactly: its least-squares estimate
    solves ``(Σ c_s W_sᵀ W_s) R (β_d − β) = Σ c_s R^{-T} S_s`` (``S_s`` the segment's score sum at
    the full fit's ``β``; the normal equations of the draw's rows, written in the coordinates
    whitened by the full fit's ``R``, where the draw's matrix is near the identity: its condition
    number is that of the draw relative to the whole fit, not the square of the rows'), so a draw
    costs a ``p × p`` solve instead of a QR of all its rows (:func:`solve_draws`). With
    instruments the draw's step is its whitened score sum, the Jacobian held at the whole fit's
    (:func:`solve_draws` says why). Another estimator gives its own solve of a draw from the same
    sums as ``refit`` (:class:`ident.estimation.uncertainty.Equation`), returning steps
    ``R (β_d − β)`` in the same coordinates.

    Raises
    ------
    ident.errors.IdentifiabilityError
        Too many draws do not identify every parameter.
    """
    p = len(r_inv)
    spans = [max(1, round(b / g)) for b in blocks]
    rng = np.random.default_rng(settings.seed)
    grams = np.concatenate([s.grams for s in segments]).reshape(-1, p * p)
    whitened = np.concatenate([s.whitened for s in segments])
    residual_sq = np.concatenate([s.residual_sq for s in segments])
    sizes = [len(s.grams) for s in segments]
    pieces = [s.pieces for s in segments]
    limit = (MAX_CONDITION / np.linalg.cond(r_inv)) ** 2  # the draw's rows: cond(W_d) · cond(R) ≤ MAX_CONDITION
    batch = max(1, DRAW_BATCH // (8 * (p * p + len(grams))))
    steps = []
    for first in range(0, settings.draws, batch):
        counts = np.array([draw_counts(rng, sizes, spans, pieces) for _ in range(min(batch, settings.draws - first))])
        good, step = refit((counts @ grams).reshape(-1, p, p), counts @ whitened, counts @ residual_sq, limit)
        if good.any():
            steps.append(step)
    estimates = np.concatenate(steps) if steps else np.zeros((0, p))
    failed = settings.draws - len(estimates)
    if failed > MAX_FAILED_DRAWS * settings.draws or len(estimates) < 2:
        raise IdentifiabilityError(
            f"{failed} of {settings.draws} bootstrap draws do not identify every base parameter (at most "
            f"{MAX_FAILED_DRAWS:.0%} may fail); use longer logs, longer blocks (--block-length) or --uncertainty hac")
    cov = r_inv @ np.cov(estimates, rowvar=False, ddof=1).reshape(p, p) @ r_inv.T
    cov = 0.5 * (cov + cov.T)
    return Uncertainty(cov, {"method": "bootstrap", "draws": settings.draws, "failed_draws": failed,
                             "seed": settings.seed, "block_rule": "given" if settings.block_s is not None else settings.block_rule,
                             "block_samples": [k * g for k in spans],
                             "block_s": [k * g / r for k, r in zip(spans, rates)], "segment_samples": g})


def bootstrap(settings: UncertaintySettings, fitted: Fitted, passes: LogPasses) -> Uncertainty:
    """The moving-block bootstrap covariance (:mod:`ident.estimation.uncertainty`): every log's
    segments made where its rows are (:func:`log_segments`), the blocks and draws here.

    Raises
    ------
    ValueError
        A given block longer than a quarter of a log.
    ident.errors.IdentifiabilityError
        Too many draws do not identify every parameter.
    """
    est, equation = fitted.estimate, fitted.equation
    g = segment_length(passes.samples, len(est.values))
    segments = passes.per_log([functools.partial(log_segments, weights=fitted.weights.of_log(i), g=g, beta=est.values,
                                                 r_inv=est.r_inv, left=equation.instruments) for i in range(passes.count)])
    blocks = bootstrap_blocks(settings, segments, g, passes.samples, passes.rates, passes.paths)
    refit = equation.refit or functools.partial(solve_draws, instrumented=equation.instruments is not None)
    return bootstrap_covariance(settings, segments, blocks, g, passes.rates, est.r_inv, refit)
