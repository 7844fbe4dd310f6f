"""The zero-phase low-pass (:mod:`ident.logs.lowpass`) against scipy.signal, which it replaces at run time."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import scipy.signal

from ident.logs.lowpass import butterworth, step_states, zero_phase

CUTOFFS = np.geomspace(0.01, 499.9, 37)


@pytest.mark.parametrize("order", range(1, 11))
@pytest.mark.parametrize("rate", [100.0, 1000.0, 1000.5])
def test_sections_and_states_equal_scipy_to_the_bit(order: int, rate: float) -> None:
    for cutoff in CUTOFFS[CUTOFFS < rate / 2]:
        ours = butterworth(order, float(cutoff), rate)
        reference = scipy.signal.butter(order, cutoff, fs=rate, output="sos")
        assert np.array_equal(ours, reference), (order, cutoff, rate)
        assert np.array_equal(step_states(ours), scipy.signal.sosfilt_zi(reference)), (order, cutoff, rate)


def test_sections_are_read_only_and_bad_designs_refused() -> None:
    with pytest.raises(ValueError):
        butterworth(4, 10.0, 1000.0)[0, 0] = 1.0
    assert np.array_equal(butterworth(3.0, 10.0, 1000.0), scipy.signal.butter(3, 10.0, fs=1000.0, output="sos"))  # e.g. from JSON
    for order, cutoff, rate in [(0, 10.0, 1000.0), (3.5, 10.0, 1000.0), (4, 0.0, 1000.0), (4, 500.0, 1000.0),
                                (4, -1.0, 1000.0)]:
        with pytest.raises(ValueError, match="Butterworth"):
            butterworth(order, cutoff, rate)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
def test_zero_phase_equals_sosfiltfilt(order: int) -> None:
    rng = np.random.default_rng(order)
    x = np.cumsum(rng.standard_normal((3000, 7)), axis=0)
    sos, pad = butterworth(order, 12.0, 1000.0), 250
    reference = scipy.signal.sosfiltfilt(np.array(sos), x, axis=0, padtype="odd", padlen=pad)
    np.testing.assert_array_equal(zero_phase(x, sos, pad), reference)


def test_fitting_does_not_import_scipy_signal() -> None:
    code = ("import sys, cli, ident.estimation.fit, ident.estimation.options, ident.logs.processing, ident.logs.lowpass; "
            "print(sorted(m for m in ('scipy.signal', 'scipy.stats', 'scipy.optimize') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
