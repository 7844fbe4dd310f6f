"""``ident design --space platform``: the multisine on a platform's coordinates (the Delta).

* Derivatives of the grid problem (inverse kinematics at the grid points, the actuated samples'
  derivatives with respect to the platform's through the loop Jacobians, then every row of the
  joint-space problem) against central differences of its values: joint limits (soft maxima
  only: they are not linear in the platform coefficients), torques, tool speed, clearance to a
  box, self-collision, the singularity measure, passive-joint limits and ball-joint cones.
* A CLI design (one start, small grid) checked with separate code: the platform pose rebuilt
  from design.json's coefficients with the README's convention, the arm angles of the log that
  ``ident simulate`` makes from it; the Delta's closure in closed form (each forearm, 0.7 m, from
  its elbow to its platform anchor) holds at the Newton tolerance; the velocities and
  accelerations of the reference match central differences of the positions and velocities
  within the central difference's truncation error (``h²/6`` times the next derivative's largest
  value, estimated by differences of the exact one) plus round-off; the actuated joints stay
  within their limits on the log's 1 kHz grid.
* ``--space platform`` for a serial model, with ``--rest-at``, or an unknown space: one-line
  errors (exit 2).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from cli_checks import one_line_error, run
from design_checks import central_differences
from excitation.design import Designer, DesignSettings
from excitation.environment import Box, Environment
from excitation.reference import file_reference
from ident.dynamics.closure import CLOSURE_TOL
from ident.estimation.inputs import setup_model

ROOT = Path(__file__).resolve().parents[2]
DELTA = ROOT / "datasets" / "delta" / "model.yaml"
SERIAL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
#: The Delta's arm and forearm lengths (datasets/delta/model.yaml).
ARM, FOREARM = 0.3, 0.7


def _delta_limited(folder: Path) -> Path:
    """The Delta with elbow limits and cones on its platform ball joints (as the joint-space
    derivative test of ``test_design_loops.py``)."""
    doc = yaml.safe_load(DELTA.read_text())
    for leg in doc["legs"]:
        leg["joints"][1]["limits"] = {"position": [-0.6, 1.2]}
        leg["joints"][2]["limits"] = {"position": [-0.5, 0.5]}
        leg["cone"] = {"angle": 1.2}
    path = folder / "delta_limited.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_platform_space_derivatives_match_finite_differences(tmp_path) -> None:
    setup = setup_model(_delta_limited(tmp_path), None, None)
    env = Environment((Box("bin", np.array([0.0, 0.45, -0.9]), np.array([0.3, 0.3, 0.3]), np.eye(3)),), -1.2, 0.02,
                      0.0, True)
    settings = DesignSettings(harmonics=3, grid=40, starts=1, tool_speed=2.0, space="platform")
    designer = Designer(setup.robot, setup.regressor, setup.base, env, settings)
    problem = designer.problem
    assert not any(kind in problem.kinds for kind in ("start position",))
    assert {"position", "velocity", "acceleration", "torque", "tool speed", "singularity", "passive position", "cone",
            "clearance bin", "self-collision"} <= set(problem.kinds)
    assert problem.kinds.count("position") == 2 * designer.dof  # soft maxima only: no linear rows in platform space
    x = designer.pack(designer.random_start(4))
    assert designer.unpack(x).joint_names == setup.robot.platform
    designer._warm_loops(problem, x)
    grad, jac = problem.gradient(x).copy(), problem.jacobian(x).copy()
    assert np.all(np.isfinite(jac)) and np.all(np.isfinite(grad))
    # the elbows' soft maxima (sharpness 1000 per unit of scale) curve strongly here: the central
    # differences' truncation error (eps² f'''/6) shrinks as eps² (largest, elbow2b's row: 0.11,
    # 1.1e-3, 1.1e-5 at eps = 1e-5, 1e-6, 1e-7), while a smaller eps magnifies the noise of the
    # values (the inverse kinematics stops within its Newton tolerance); Richardson's
    # extrapolation of eps = 2e-6 and 1e-6 removes the eps² term
    (g1, j1), (g2, j2) = central_differences(problem, x, 1e-6), central_differences(problem, x, 2e-6)
    grad_fd, jac_fd = (4 * g1 - g2) / 3, (4 * j1 - j2) / 3
    np.testing.assert_allclose(grad, grad_fd, rtol=1e-5, atol=1e-6 * np.abs(grad).max())
    tolerance = 1e-5 * np.abs(jac).max(axis=1, keepdims=True) + 1e-8  # + finite-difference round-off
    bad = np.abs(jac - jac_fd) > tolerance
    assert not bad.any(), sorted({problem.kinds[i] for i in np.flatnonzero(bad.any(axis=1))})


def _platform(doc: dict, t: np.ndarray) -> np.ndarray:
    """The platform pose from design.json's coefficients (README convention)."""
    w = 2 * np.pi * doc["base_frequency"]
    out = []
    for name in doc["joints"]:
        c = doc["coefficients"][name]
        q = np.full_like(t, c["q0"])
        for l, (a, b) in enumerate(zip(c["a"], c["b"]), start=1):
            q += a / (w * l) * np.sin(w * l * t) - b / (w * l) * np.cos(w * l * t)
        out.append(q)
    return np.array(out).T


def _forearm_gaps(p: np.ndarray, arms: np.ndarray) -> np.ndarray:
    """|anchor - elbow| - forearm length per leg (closed form of the Delta's closure; the arms' origins,
    turns about z and the platform anchors as the model file writes them)."""
    legs = yaml.safe_load(DELTA.read_text())["legs"]
    gaps = []
    for i, leg in enumerate(legs):
        origin = leg["joints"][0]["origin"]
        phi = origin["rpy"][2]
        rz = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
        local = np.column_stack([ARM * np.cos(arms[:, i]), np.zeros(len(arms)), -ARM * np.sin(arms[:, i])])
        elbow = np.array(origin["xyz"]) + local @ rz.T  # the arm turns about its frame's y axis
        anchor = p + np.array(leg["platform"])
        gaps.append(np.linalg.norm(anchor - elbow, axis=1) - FOREARM)
    return np.array(gaps).T


def _central(f: np.ndarray, h: float) -> np.ndarray:
    return (f[2:] - f[:-2]) / (2 * h)


def test_platform_design_closes_the_loops_with_exact_derivatives_within_limits(tmp_path) -> None:
    design, log = tmp_path / "design.json", tmp_path / "log.csv"
    res = run("design", DELTA, "--out", design, "--space", "platform", "--starts", 1, "--harmonics", 2, "--grid", 20,
              "--duration", 4, "--max-iter", 60)
    assert res.exit_code == 0, res.output
    doc = json.loads(design.read_text())
    assert doc["space"] == "platform" and doc["joints"] == ["platform_x", "platform_y", "platform_z"]
    assert doc["actuated_joints"] == ["arm1", "arm2", "arm3"]
    assert min(doc["margins"].values()) >= 0 and "singularity" in doc["margins"]
    # ident simulate reproduces the trajectory: the closure holds between the pose rebuilt here and its arm angles
    res = run("simulate", DELTA, "--trajectory", design, "--out", log)
    assert res.exit_code == 0, res.output
    rows = np.genfromtxt(log, delimiter=",", names=True)
    t = rows["t"]
    arms = np.column_stack([rows[f"q_arm{i}"] for i in (1, 2, 3)])
    dq = np.column_stack([rows[f"dq_arm{i}"] for i in (1, 2, 3)])
    assert len(t) == 4001
    # Newton stops when every loop equation is below CLOSURE_TOL; a gap is the norm of 3 of them
    assert np.abs(_forearm_gaps(_platform(doc, t), arms)).max() <= np.sqrt(3) * CLOSURE_TOL + 1e-14
    # the actuated limits (datasets/delta: [-0.6, 1.5] rad, 8 rad/s) on the log's 1 kHz grid
    assert arms.min() >= -0.6 and arms.max() <= 1.5 and np.abs(dq).max() <= 8.0
    # velocities and accelerations against central differences (truncation error h^2/6 f''')
    setup = setup_model(DELTA, None, None)
    ref, _ = file_reference(str(design), setup.robot, setup.regressor.loops, None, 1000.0)
    q, dq, ddq = ref(t)
    np.testing.assert_array_equal(q, arms)  # the log is the reference, open loop
    h, eps = t[1] - t[0], np.finfo(float).eps
    third = np.abs(_central(ddq, h)).max(axis=0)
    fourth = np.abs((ddq[2:] - 2 * ddq[1:-1] + ddq[:-2]) / h**2).max(axis=0)
    err_v = np.abs(_central(q, h) - dq[1:-1]).max(axis=0)
    err_a = np.abs(_central(dq, h) - ddq[1:-1]).max(axis=0)
    assert np.all(err_v <= 2 * h**2 / 6 * third + 10 * eps * np.abs(q).max() / h), (err_v, third)
    assert np.all(err_a <= 2 * h**2 / 6 * fourth + 10 * eps * np.abs(dq).max() / h), (err_a, fourth)
    assert np.all(err_a > 0)  # not a tautology: the differences do differ, within their truncation error


@pytest.mark.parametrize("args, fragments", [
    ((SERIAL, "--space", "platform"), ("--space platform", "no 'platform:' key", "--space joints")),
    ((DELTA, "--space", "platform", "--rest-at", "0.5,0.5,0.5"), ("--rest-at", "--space joints")),
    ((DELTA, "--space", "task"), ("--space 'task'", "joints or platform")),
])
def test_space_errors_are_one_line(tmp_path, args, fragments) -> None:
    one_line_error(run("design", *args, "--out", tmp_path / "d.json"), *fragments)
