"""Zero-phase Butterworth low-pass of many signals at once, fast.

:func:`zero_phase` gives what ``scipy.signal.sosfiltfilt(sos, x, axis=0, padtype="odd",
padlen=pad)`` gives (same odd extension, same initial states, same recursion, bit for bit),
for ``x`` laid out as ``(samples, signals)`` in C order, the layout of regressor rows. scipy
runs the recursion one signal at a time along a strided axis and copies the data several
times; here a small C loop (compiled once with the system compiler and cached, like the
regressor, see :mod:`ident.runtime.codegen`) runs every biquad section of a sample over all
signals before the next sample, so the inner loop is contiguous and vectorised and a row stays
in cache through every section (``bench/fit.py`` compares ``ident fit`` with a script built on
``scipy.signal.sosfiltfilt``). Without a compiler, scipy runs on a transposed (contiguous) copy,
with a warning.

The filter's sections (:func:`butterworth`) and initial states (:func:`step_states`) are
computed here as ``scipy.signal.butter(..., output="sos")`` and ``scipy.signal.sosfilt_zi``
compute them, to the bit (tests compare them over orders 1-10 and cut-offs across the band),
because importing ``scipy.signal`` is slow (it imports ``scipy.stats``, ``scipy.optimize`` and
``scipy.interpolate`` and parses docstrings), a large share of a one-log ``ident fit`` and of
every Dask worker started for one.
"""

from __future__ import annotations

import ctypes
from functools import cache

import numpy as np
from numpy.typing import NDArray

from ident.runtime import threads as pools
from ident.runtime import codegen

_SOURCE = """
/* Biquad cascade (rows of scipy's sos: b0 b1 b2 a0 a1 a2, a0 = 1), transposed direct form II
   as in scipy's sosfilt, along the n rows (stride: elements from one row to the next) of m
   columns, in place, last row first when reverse != 0; z: (sections, 2, m) states, updated. */
void ident_sosfilt(const double* sos, long long sections, double* x, long long n, long long m,
                   long long stride, long long reverse, double* z) {
  for (long long k = 0; k < n; ++k) {
    double* restrict row = x + (reverse ? n - 1 - k : k) * stride;
    for (long long s = 0; s < sections; ++s) {
      const double b0 = sos[6 * s], b1 = sos[6 * s + 1], b2 = sos[6 * s + 2];
      const double a1 = sos[6 * s + 4], a2 = sos[6 * s + 5];
      double* restrict z1 = z + (2 * s) * m;
      double* restrict z2 = z + (2 * s + 1) * m;
      for (long long c = 0; c < m; ++c) {
        const double xi = row[c];
        const double y = b0 * xi + z1[c];
        z1[c] = b1 * xi - a1 * y + z2[c];
        z2[c] = b2 * xi - a2 * y;
        row[c] = y;
      }
    }
  }
}
"""


@cache
def _kernel() -> ctypes.CDLL | None:
    p, n = ctypes.c_void_p, ctypes.c_longlong
    return codegen.load(_SOURCE, "ident_sosfilt", [p, n, p, n, n, n, n, p], "low-pass filtering with scipy (slower)",
                        restype=None, optimisation=["-O3"])


@cache
def butterworth(order: int, cutoff_hz: float, rate_hz: float) -> NDArray[np.float64]:
    """Second-order sections of a digital Butterworth low-pass (read-only), as
    ``scipy.signal.butter(order, cutoff_hz, fs=rate_hz, output="sos")`` gives them.

    The analog prototype's poles, scaled to the pre-warped cut-off, are mapped by the bilinear
    transform; every zero lies at z = -1, and an odd order adds the origin as a zero. Sections
    are filled from the conjugate pole pair nearest the unit circle outwards, each taking the
    nearest zeros left (the origin, while left, when nearer than -1), the real pole of an odd
    order last; they are listed in reverse, the gain in the first.

    Raises
    ------
    ValueError
        ``order`` not a whole number >= 1, or a cut-off not strictly between 0 and half the rate.
    """
    if order != int(order) or order < 1 or not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"a Butterworth low-pass needs a whole order >= 1 and 0 < cut-off < rate / 2; "
                         f"got order {order}, cut-off {cutoff_hz:g} Hz at {rate_hz:g} Hz")
    order = int(order)  # e.g. 4.0 read from a JSON file
    warped = 4.0 * np.tan(np.pi * (2.0 * cutoff_hz / rate_hz) / 2.0)  # rates normalised to 2 (Nyquist 1)
    analog = warped * -np.exp(1j * np.pi * np.arange(1 - order, order, 2) / (2 * order))
    poles = (4.0 + analog) / (4.0 - analog)
    gain = warped**order * np.real(1.0 / np.prod(4.0 - analog))
    upper = poles[poles.imag > 0]
    origin = order % 2 == 1  # the origin is still a zero to give away
    sections = []
    for p in upper[np.argsort(-np.abs(upper))]:
        near = origin and abs(p) < abs(p + 1.0)
        origin = origin and not near
        sections.append([1.0, 1.0, 0.0] if near else [1.0, 2.0, 1.0])
        sections[-1] += [1.0, -2.0 * p.real, p.real * p.real + p.imag * p.imag]
    if order % 2:
        sections.append(([1.0, 1.0, 0.0] if origin else [1.0, 2.0, 1.0]) + [1.0, -poles[order // 2].real, 0.0])
    sos = np.array(sections[::-1])
    sos[0, :3] *= gain
    sos.flags.writeable = False
    return sos


def step_states(sos: NDArray[np.float64]) -> NDArray[np.float64]:
    """Initial states ``(sections, 2)`` of the cascade ``sos`` (``a0 = 1``) in the steady state of
    a unit step, as ``scipy.signal.sosfilt_zi`` gives them: per section the fixed point of the
    transposed direct form II states, ``(I - A) z = B``, scaled by the DC gains of the sections
    before it."""
    states = np.empty((len(sos), 2))
    scale = 1.0
    for i, (b0, b1, b2, _, a1, a2) in enumerate(np.asarray(sos, dtype=np.float64)):
        states[i] = scale * np.linalg.solve(np.array([[1.0 + a1, -1.0], [a2, 1.0]]), np.array([b1 - a1 * b0, b2 - a2 * b0]))
        scale *= (b0 + b1 + b2) / (1.0 + a1 + a2)
    return states


def zero_phase(x: NDArray[np.float64], sos: NDArray[np.float64], pad: int) -> NDArray[np.float64]:
    """Forward-backward filter ``x`` ``(n, m)`` along axis 0, odd extension of ``pad`` samples.

    Equals ``scipy.signal.sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=pad)``; ``pad``
    must be below ``n``. Returns a new C-contiguous array.
    """
    x = np.asarray(x, dtype=np.float64)
    ext = np.empty((len(x) + 2 * pad, x.shape[1]))
    ext[pad : pad + len(x)] = x
    return zero_phase_inplace(ext, pad, sos)


def zero_phase_inplace(ext: NDArray[np.float64], pad: int, sos: NDArray[np.float64], columns: int | None = None,
                       threads: int = 1) -> NDArray[np.float64]:
    """:func:`zero_phase` of ``ext[pad:-pad, :columns]``, computed in ``ext`` (C-contiguous
    ``(n + 2 pad, m)``), whose first and last ``pad`` rows are overwritten; returns the view of
    the ``n`` filtered rows. Up to ``threads`` threads (at most :func:`ident.runtime.threads.count`) share the columns."""
    n, m = len(ext) - 2 * pad, ext.shape[1] if columns is None else columns
    x = ext[pad : pad + n, :m]
    lib = _kernel()
    if lib is None:
        import scipy.signal

        x[:] = scipy.signal.sosfiltfilt(np.array(sos), np.ascontiguousarray(x.T), axis=-1, padtype="odd", padlen=pad).T
        return x
    if pad:
        ext[:pad, :m] = 2 * x[0] - x[pad:0:-1]
        ext[pad + n :, :m] = 2 * x[-1] - x[-2 : -pad - 2 : -1]
    zi = step_states(sos)[:, :, None]
    coefficients = np.ascontiguousarray(sos, dtype=np.float64)
    parts = min(threads, pools.count(), max(m // 8, 1))
    bounds = np.linspace(0, m, parts + 1).astype(int)

    def run(lo: int, hi: int) -> None:
        for reverse in (0, 1):
            state = np.ascontiguousarray(zi * ext[-1 if reverse else 0, lo:hi])
            lib.ident_sosfilt(coefficients.ctypes.data, len(sos), ext[:, lo:].ctypes.data, len(ext), hi - lo,
                              ext.shape[1], reverse, state.ctypes.data)

    if len(bounds) == 2:
        run(0, m)
    else:
        list(pools.pool("lowpass", parts).map(run, bounds[:-1], bounds[1:]))
    return x

