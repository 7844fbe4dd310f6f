"""Independent checks of a physically consistent fit.json (shared by test_physical.py and
test_realdata_panda.py): consistency by the principal moments about the centre of mass, the
reported pseudo-inertia eigenvalues recomputed with numpy, friction signs, ``parameters = K p``,
the acceptance's record (shortfall within the solver's tolerance, the achieved margin, the polish's cost)."""

from __future__ import annotations

import numpy as np
import pytest

from ident.estimation.physical import NEAR_FEASIBLE, POLISH_CHI_SQUARE, PSD_MARGIN

#: Drive columns that must not be negative.
NON_NEGATIVE = ("Ia", "Fv", "Fc", "Fcp", "Fcn")


def consistent(p: np.ndarray, rtol: float = 1e-7) -> bool:
    """A body's ten parameters are those of a body with mass: m > 0, principal moments about the
    COM ≥ 0 and satisfying the triangle inequalities (up to ``rtol`` of the trace)."""
    xx, xy, xz, yy, yz, zz, mx, my, mz, m = p
    if not m > 0:
        return False
    c = np.array([mx, my, mz]) / m
    inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    about_com = inertia - m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))  # parallel-axis theorem
    lam = np.linalg.eigvalsh(about_com)
    tol = rtol * max(lam.sum(), np.finfo(float).tiny)
    return bool(lam[0] >= -tol and all(lam[i] <= lam[(i + 1) % 3] + lam[(i + 2) % 3] + tol for i in range(3)))


def min_pseudo_eigenvalue(p: np.ndarray) -> float:
    """Smallest eigenvalue of the 4x4 pseudo-inertia [[½tr(I)·1 − I, m c], [(m c)ᵀ, m]], built here."""
    xx, xy, xz, yy, yz, zz, mx, my, mz, m = p
    inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    j = np.zeros((4, 4))
    j[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    j[:3, 3] = j[3, :3] = mx, my, mz
    j[3, 3] = m
    return float(np.linalg.eigvalsh(j)[0])


def check_document(doc: dict, kb: np.ndarray) -> None:
    """Consistency, friction signs, reported eigenvalues and base parameters of a physical fit.json."""
    assert doc["estimator"] == "physical"
    std = {p["name"]: p["value"] for p in doc["standard_parameters"]}
    values = np.array([p["value"] for p in doc["standard_parameters"]])
    phys = doc["physical"]
    # optimal_inaccurate: Clarabel met its reduced optimality-gap tolerance only (which of the two
    # it reports for the Panda fit with a prior flips with its equilibration passes and the rows
    # kept, for objectives within 6e-5 chi-square of each other); the acceptance held the
    # solution to the full feasibility tolerance, and consistency is re-checked below
    assert phys["solver"] in ("CLARABEL", "SCS") and phys["status"] in ("optimal", "optimal_inaccurate")
    starts = [k for k, p in enumerate(doc["standard_parameters"]) if p["name"].startswith("XX") and p["name"][2:].isdigit()]
    reported = list(phys["min_pseudo_inertia_eigenvalue"].values())  # per body, in column order
    assert len(reported) == len(starts) > 0
    for k, eig in zip(starts, reported):
        body = values[k:k + 10]
        assert consistent(body), doc["standard_parameters"][k]["name"]
        assert min_pseudo_eigenvalue(body) >= 0
        assert min_pseudo_eigenvalue(body) == pytest.approx(eig, rel=1e-6, abs=1e-12)
    assert all(v >= 0 for n, v in std.items() if n.rstrip("0123456789") in NON_NEGATIVE)
    # the acceptance (ident.estimation.physical.accept_solution): near-feasible, polished onto the margin at a bounded cost
    assert isinstance(phys["polished"], bool) and (phys["polished"] or phys["polish_chi_square_change"] == 0)
    assert 0 <= phys["margin_shortfall"] <= NEAR_FEASIBLE * phys["feasibility_tolerance"] * phys["solution_scale"]
    assert phys["achieved_margin"] >= PSD_MARGIN * (1 - 1e-6)  # the margin, up to the eigensolver's round-off
    assert phys["polish_chi_square_change"] <= POLISH_CHI_SQUARE
    np.testing.assert_allclose([p["value"] for p in doc["parameters"]], kb @ values, rtol=1e-9, atol=1e-12)
