"""The default σ on real data: do they explain how much the Panda's parameters move between the
two halves of its log (Gaz et al. 2019, ``../shared/realdata/panda_gaz2019``)?

Each half is fitted alone (OLS, the library's default processing and default ``--uncertainty``)
and ``z_k = (β1_k − β2_k) / √(σ1_k² + σ2_k²)`` is formed for the 64 base parameters. With honest
σ and independent halves ``z`` is standard normal, so the number of parameters within ±k is
Binomial(64, p_k), ``p_k`` = 68.27 / 95.45 / 99.73 % for k = 1, 2, 3. The test accepts a count
inside the central binomial interval of probability ``1 − α/3`` at each level (Bonferroni over
the three levels, ``α = 1e-3``): for 64 parameters ±1: 30..56, ±2: 54..64, ±3: 61..64. The
parameters of one fit are correlated, so the effective number of independent comparisons is
smaller and a calibrated σ leaves the band more often than ``α`` says; the band is still two-sided
where it matters: the same ``z`` with σ doubled (all 64 within ±1) or halved (within ±2 as many as
within ±1 now) must fail it, and classical σ (67.2 % within ±2, bench/calibration.py) fail it too.
Skips when ``../shared`` is absent.
"""

from __future__ import annotations

import subprocess
import sys
from math import erf, sqrt
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from ident.estimation.fit import fit
from ident.estimation.inputs import effort_gains, load_logs, setup_model
from ident.logs.processing import Processing
from ident.estimation.uncertainty import UncertaintySettings

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "realdata" / "panda_gaz2019"
MODEL = ROOT / "datasets" / "panda_gaz2019" / "model.yaml"
FRICTION = frozenset({"viscous", "coulomb", "offset"})
ALPHA = 1e-3
LEVELS = (1.0, 2.0, 3.0)

pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="../shared/realdata/panda_gaz2019 not present")


@pytest.fixture(scope="module")
def panda(tmp_path_factory):
    csv = tmp_path_factory.mktemp("panda") / "panda.csv"
    subprocess.run([sys.executable, str(ROOT / "datasets" / "panda_gaz2019" / "to_csv.py"), str(DATA), str(csv)],
                   check=True, capture_output=True)
    return setup_model(MODEL, FRICTION, None), csv


def halves_z(panda, settings: UncertaintySettings | None) -> np.ndarray:
    """``z`` of the two halves' estimates (module docstring)."""
    setup, csv = panda
    gains = effort_gains(None, setup.robot)
    first, second = (fit(setup.regressor, setup.base, load_logs([csv], setup.robot, "/joint_states", gains, window),
                         Processing(), "ols", setup.info, uncertainty=settings)
                     for window in ((0.0, 0.5), (0.5, 1.0)))
    return (first.values - second.values) / np.hypot(first.std, second.std)


def outside_band(z: np.ndarray) -> list[str]:
    """Levels at which the count of ``|z| ≤ k`` leaves its binomial band (module docstring)."""
    problems = []
    for k in LEVELS:
        lo, hi = scipy.stats.binom.interval(1.0 - ALPHA / len(LEVELS), len(z), erf(k / sqrt(2.0)))
        count = int(np.sum(np.abs(z) <= k))
        if not lo <= count <= hi:
            problems.append(f"{count} of {len(z)} within ±{k:g} (accepted {lo:.0f}..{hi:.0f})")
    return problems


def test_default_sigma_explains_the_halves(panda) -> None:
    z = halves_z(panda, None)
    assert len(z) == 64
    print("within ±1/2/3:", [int(np.sum(np.abs(z) <= k)) for k in LEVELS], "of", len(z))
    assert not outside_band(z), outside_band(z)
    assert outside_band(z / 2.0), "σ doubled would pass"
    assert outside_band(z * 2.0), "σ halved would pass"


def test_classical_sigma_fail_the_halves(panda) -> None:
    assert outside_band(halves_z(panda, UncertaintySettings("classical")))
