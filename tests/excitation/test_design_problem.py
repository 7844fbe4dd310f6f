"""The design problem's derivatives and collision screening, against independent computations.

* Objective gradient and constraint Jacobian of :class:`excitation.problem.GridProblem`
  (compiled per-point derivatives pulled back through the multisine's linear map, analytic
  derivatives of the singular-value objective) against central finite differences of the
  values, on the KR15 in its cell with self-collision, a tool-speed limit and a start at rest
  (every kind of row), for both criteria.
* The objective's value path (QR factors) against its gradient path (SVD) and against cond
  computed directly.
* Box distance and its gradient against brute-force sampling of the box surface.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from excitation.collision import Obstacle
from excitation.design import Designer, DesignSettings
from excitation.environment import Box, load_environment
from excitation.objective import objective_and_gradient, objective_value
from ident.estimation.inputs import setup_model
from ident.models.spatial import rpy_matrix
from design_checks import central_differences

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def kr15():
    setup = setup_model(ROOT / "datasets/kuka_kr15/model.yaml", None, None)
    env = dataclasses.replace(load_environment(ROOT / "datasets/kuka_kr15/obstacles.yaml"), self_collision=True)
    return setup, env


@pytest.mark.parametrize("criterion", ["cond", "logdet"])
def test_derivatives_match_finite_differences(kr15, criterion) -> None:
    setup, env = kr15
    settings = DesignSettings(harmonics=3, grid=40, starts=1, criterion=criterion, tool_speed=2.0,
                              rest=np.array([0.1, -1.0, 1.2, 0.0, 0.5, 0.0]))
    designer = Designer(setup.robot, setup.regressor, setup.base, env, settings)
    problem = designer.problem
    assert {"position", "torque", "tool speed", "clearance table", "self-collision", "start position"} <= set(problem.kinds)
    x = designer.pack(designer.random_start(4))
    grad, jac = problem.gradient(x).copy(), problem.jacobian(x).copy()
    grad_fd, jac_fd = central_differences(problem, x)
    np.testing.assert_allclose(grad, grad_fd, rtol=1e-5, atol=1e-7 * np.abs(grad).max())
    tolerance = 1e-5 * np.abs(jac).max(axis=1, keepdims=True) + 1e-8  # + finite-difference round-off
    assert np.all(np.abs(jac - jac_fd) <= tolerance)
    assert np.all(jac[~problem.pattern] == 0)


def test_objective_value_and_gradient_paths_agree(kr15) -> None:
    rng = np.random.default_rng(0)
    w, tau = rng.normal(size=(30, 6, 20)), rng.normal(size=(30, 6))
    weights = np.abs(rng.normal(size=20))
    for criterion, sigma in (("cond", 0.0), ("cond", 0.4), ("logdet", 0.0)):
        value, _, _ = objective_and_gradient(w, tau, criterion, sigma, weights)
        assert objective_value(w, tau, criterion, sigma, weights) == pytest.approx(value, rel=1e-12)
    s = np.linalg.svd(w.reshape(-1, 20), compute_uv=False)
    # the p-norm surrogate bounds 2 log cond from above and approaches it
    surrogate = objective_value(w, tau, "cond", 0.0, weights)
    assert 2 * np.log(s[0] / s[-1]) <= surrogate <= 2 * np.log(s[0] / s[-1]) + 2 * np.log(20) / 8


def test_box_distance_against_sampled_surface() -> None:
    box = Box("b", np.array([0.3, -0.2, 0.5]), np.array([0.4, 0.2, 0.6]), rpy_matrix([0.3, -0.2, 0.9]))
    obstacle = Obstacle("b", box)
    rng = np.random.default_rng(1)
    u = rng.uniform(-0.5, 0.5, size=(200_000, 3))
    u[np.arange(len(u)), rng.integers(0, 3, len(u))] = rng.choice([-0.5, 0.5], len(u))  # on a face
    surface = box.center + (u * box.size) @ box.rotation.T
    points = box.center + rng.uniform(-0.8, 0.8, size=(40, 3))
    d, grad = obstacle.distance_and_gradient(points)
    assert np.allclose(d, obstacle.distance(points))
    brute = np.min(np.linalg.norm(points[:, None] - surface[None], axis=-1), axis=1)
    inside = np.all(np.abs((points - box.center) @ box.rotation) <= box.size / 2, axis=1)
    np.testing.assert_allclose(np.abs(d), brute, atol=5e-3)
    assert np.all((d < 0) == inside)
    eps = 1e-6
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = eps
        fd = (obstacle.distance(points + e) - obstacle.distance(points - e)) / (2 * eps)
        np.testing.assert_allclose(grad[:, axis], fd, atol=1e-6)
