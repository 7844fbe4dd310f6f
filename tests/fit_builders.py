"""Fit documents with known, physically consistent standard parameters, for the export and
feedforward tests.

A physical fit's ``ident.fit/1`` document is built here as ``ident fit --estimator physical``
writes it (``docs/files/fit-json.md``), from exact standard parameters: a :class:`ident.estimation.result.FitResult`
whose base parameters are those the standard parameters imply (``BaseParameters.beta``),
serialised by ``FitResult.to_dict``, plus ``standard_parameters`` (regressor column order,
``name``/``value``/``nominal``/``unit``) and ``physical``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ident.estimation.result import FitResult, Parameter
from ident.files.outputs import json_text, write_atomic
from ident.estimation.inputs import ModelSetup, model_record
from ident.logs.processing import Processing
from ident.models.spatial import INERTIAL_NAMES, from_com, inertia_matrix, skew


def random_body(nominal: np.ndarray, rng: np.random.Generator, spread: float = 0.2) -> np.ndarray:
    """A physically consistent body near ``nominal`` (standard parameters about the link origin):
    mass × (1 ± spread), centre of mass moved by up to ~spread·5 cm, second moments of the mass
    about the COM ``Σ = A Σ₀ Aᵀ + ε`` (positive definite), inertia ``tr(Σ)·1 − Σ``."""
    mass0 = max(nominal[9], 0.1)
    com0 = nominal[6:9] / mass0
    i_com0 = inertia_matrix(nominal) + mass0 * skew(com0) @ skew(com0)
    sigma0 = 0.5 * np.trace(i_com0) * np.eye(3) - i_com0
    a = np.eye(3) + spread * 0.3 * rng.standard_normal((3, 3))
    sigma = a @ sigma0 @ a.T + 1e-4 * mass0 * np.eye(3)
    mass = mass0 * (1 + spread * rng.uniform(-1, 1))
    com = com0 + spread * 0.05 * rng.standard_normal(3)
    return from_com(mass, com, np.trace(sigma) * np.eye(3) - sigma)


def consistent_parameters(setup: ModelSetup, rng: np.random.Generator, spread: float = 0.2) -> np.ndarray:
    """The model's nominal standard parameters with every body replaced by :func:`random_body`
    and every drive term (rotor inertia, friction) set to a random positive value."""
    reg = setup.regressor
    p = reg.nominal.copy()
    index = {name: k for k, name in enumerate(reg.names)}
    bodies: dict[str, list[int]] = {}
    for k, column in enumerate(reg.columns):
        kind = column.name.rstrip("0123456789")
        if kind in INERTIAL_NAMES:
            bodies.setdefault(column.joint, []).append(k)
        elif kind in ("Ia", "Fv", "Fc", "Fcp", "Fcn"):
            p[index[column.name]] = rng.uniform(0.5, 1.5) * max(abs(column.nominal), 0.05)
        else:
            p[index[column.name]] = column.nominal + rng.normal(0.0, 0.1)
    for columns in bodies.values():
        p[columns] = random_body(p[columns], rng, spread)
    return p


def physical_fit(setup: ModelSetup, params: np.ndarray, path: Path) -> Path:
    """Write the ``ident.fit/1`` document of a physical fit whose estimate is ``params``."""
    base, reg = setup.base, setup.regressor
    beta, nominal = base.beta(params), base.beta(reg.nominal)
    parameters = tuple(Parameter(name, float(beta[i]), 0.0, 0.0, float(nominal[i]), base.units[i], base.expression(i))
                       for i, name in enumerate(base.names))
    result = FitResult(parameters, np.zeros((base.count, base.count)), 1.0, 1000, "physical", reg.joint_names,
                       dict.fromkeys(reg.joint_names, 0.0), 0.0, 0.0, dict.fromkeys(reg.joint_names, 1.0),
                       Processing().to_dict(), model_record(setup.info, path), (), True,
                       "test document: known physically consistent parameters")
    doc = result.to_dict()
    doc["standard_parameters"] = [{"name": c.name, "value": float(v), "nominal": c.nominal, "unit": c.unit}
                                  for c, v in zip(reg.columns, params)]
    doc["physical"] = {"solver": "CLARABEL", "status": "optimal", "prior": "none", "prior_weight": 0.0,
                       "reference_estimator": "ols", "residual_increase_percent": 0.0, "active_constraints": [],
                       "min_pseudo_inertia_eigenvalue": {}}
    write_atomic(path, json_text(doc), force=True)
    return path


def ols_fit(setup: ModelSetup, params: np.ndarray, path: Path) -> Path:
    """The same document without ``standard_parameters`` and ``physical``: what an OLS fit writes."""
    physical_fit(setup, params, path)
    result = FitResult.from_dict(json.loads(path.read_text()))
    write_atomic(path, dataclasses.replace(result, estimator="ols", standard_parameters=(), physical=None).to_json(),
                 force=True)
    return path
