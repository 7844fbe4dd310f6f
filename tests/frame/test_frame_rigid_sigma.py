"""The rigid camera frame's σ against Student's t with ``3N − 6`` degrees of freedom.

:func:`ident.frame.solve.rigid_motion`'s first-order σ uses the residual variance ``RSS / (3N − 6)``
(``3N`` coordinates, 6 parameters of a rigid motion). With isotropic Gaussian noise on both
point sets (camera side rotated into the base frame stays isotropic) and noise far below the
points' spread, each element's error over its σ follows Student's t with ``3N − 6`` degrees of
freedom. With 5 points (9 degrees of freedom: P(|t| ≤ 1) = 65.7 %, P(|t| ≤ 2) = 92.3 %) and 1500
independent draws, each element's count within ±1σ and ±2σ must lie in the central binomial
interval of probability ``1 − 1e-4 / 24`` (12 elements × 2 levels, Bonferroni; ``scipy.stats.binom``):
σ too small or too large fails. Dividing by ``3N`` instead (σ × 0.775 with 5 points) moves the
±1σ rate to about 54 %; the test checks on its own draws that σ × 0.8 and × 1.25 would fail.
"""

from __future__ import annotations

import numpy as np
import scipy.stats

from ident.frame.solve import ELEMENT_NAMES, rigid_motion
from test_frame import camera_case

POINTS, DRAWS, ALPHA = 5, 1500, 1e-4


def problems(z: np.ndarray) -> list[str]:
    """Elements and levels whose coverage of ``|z|`` leaves the t distribution's binomial band."""
    dof = 3 * POINTS - 6
    out = []
    for k in (1.0, 2.0):
        p = 2 * scipy.stats.t.cdf(k, dof) - 1
        lo, hi = scipy.stats.binom.interval(1 - ALPHA / (2 * z.shape[1]), len(z), p)
        for name, count in zip(ELEMENT_NAMES, np.sum(np.abs(z) <= k, axis=0)):
            if not lo <= count <= hi:
                out.append(f"{name}: {100 * count / len(z):.1f} % within ±{k:g}σ, expected {100 * p:.1f} % "
                           f"(accepted {100 * lo / len(z):.1f}..{100 * hi / len(z):.1f} %)")
    return out


def test_rigid_sigma_follows_student_t_with_3n_minus_6_dof() -> None:
    rng = np.random.default_rng(2020)
    z = np.empty((DRAWS, 12))
    for d in range(DRAWS):
        h, p0, pc = camera_case(rng, POINTS)
        rig = rigid_motion(p0, pc)
        z[d] = (rig.matrix[:3].ravel() - h[:3].ravel()) / rig.std
    found = problems(z)
    assert not found, "\n".join(found)
    for scale in (0.8, 1.25):
        assert problems(z / scale), f"the check would not notice σ scaled by {scale}"
