"""``ident design`` on closed chains: the planar five-bar and the Delta.

* Derivatives of the grid problem (passive joints solved at the grid points, derivatives through
  the loops by the implicit-function theorem, :mod:`excitation.loops`) against central finite
  differences of the values, with every kind of row: joint limits, torques, tool speed,
  clearance to a box, self-collision (Delta), the singularity measure, passive-joint position
  limits and a start at rest (five-bar).
* CLI designs (one start) are feasible on the 1 kHz grid with a positive singularity margin, and
  their condition number is less than half the best of 10 random reachable multisines (those of
  ``ident simulate``: ``Multisine.random_within`` shrunk by ``reachable_multisine``, feasible on
  the 1 kHz grid). Measured, best of 30 random: five-bar cond 20.0 against 47.7, Delta 45.9
  against 232.
* ``design.json`` checked with separate code: q(t) rebuilt from the coefficients with the
  README's convention; the five-bar's passive joints from its closed-form geometry (circle
  intersection, ``tests/dynamics/test_closed_chains.py``) within their limits; the Delta's singularity
  margin from ``J_p`` by central differences of the loop residuals (not the compiled Jacobian).
* Round trips on the Delta and the hexapod: design -> ``ident simulate --closed-loop`` with noise -> ``ident fit``
  -> ``ident validate`` on another motion (a platform multisine, inverse kinematics); the
  validation error is that of the true parameters (the noise floor), the truth within ±3σ.
* A passive joint whose reference position is outside its limits is a one-line error.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cli import app
from loop_checks import singularity_ratio
from excitation.design import Designer, DesignError, DesignSettings
from excitation.environment import Box, Environment
from ident.models.model_file import load_model
from ident.estimation.inputs import setup_model
from ident.dynamics.regressor import build_regressor
from ident.motion.simulate import SimulationError, reachable_multisine
from ident.motion.trajectory import Multisine
from five_bar import home_angles, points, with_limits
from design_checks import central_differences

ROOT = Path(__file__).resolve().parents[2]
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"
DELTA = ROOT / "datasets" / "delta" / "model.yaml"
#: Passive-joint limits of the five-bar variant: narrower than the distal joints' travel in a
#: design without them ([-2.87, 0.02] and [0.01, 2.92] rad), so they bind.
DISTAL_LIMITS = {"distal1": [-2.4, -0.4], "distal2": [0.4, 2.4]}


#: Share of the base parameters whose truth lies within ±3σ of a round trip's fit (classical σ,
#: default processing: optimistic, see :func:`test_delta_round_trip`).
Z_WITHIN_3 = 0.85


def _cli(*args: object):
    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def _five_bar_limited(folder: Path, limits: dict[str, list[float]] = DISTAL_LIMITS) -> Path:
    return with_limits(folder, limits, "five_bar_limited.yaml")


def _delta_limited(folder: Path, cone: float = 1.2) -> Path:
    """The Delta with limits on its elbows and a cone on its platform ball joints: the angle
    between a forearm and the platform's normal (the forearms run along -z of their link frames
    from the elbows; 0.632 rad at the reference configuration, up to 1.38 rad in a design
    without the cone)."""
    doc = yaml.safe_load(DELTA.read_text())
    for leg in doc["legs"]:
        leg["joints"][1]["limits"] = {"position": [-0.6, 1.2]}
        leg["joints"][2]["limits"] = {"position": [-0.5, 0.5]}
        leg["cone"] = {"angle": cone}
    path = folder / "delta_limited.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# -- derivatives --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["five_bar", "delta"])
def test_derivatives_match_finite_differences(name, tmp_path) -> None:
    if name == "five_bar":
        path = _five_bar_limited(tmp_path, {"distal1": [-2.5, -0.5]})
        env = Environment((Box("wall", np.array([0.45, 0.1, 0.0]), np.array([0.1, 0.1, 0.1]), np.eye(3)),), None, 0.02)
        rest = np.array([2.3, 0.8])
        expected = {"clearance wall", "start position"}
    else:
        path = _delta_limited(tmp_path)
        env = Environment((Box("bin", np.array([0.0, 0.45, -0.9]), np.array([0.3, 0.3, 0.3]), np.eye(3)),), -1.2, 0.02,
                          0.0, True)
        rest = None
        expected = {"clearance bin", "self-collision", "cone"}
    setup = setup_model(path, None, None)
    settings = DesignSettings(harmonics=3, grid=40, starts=1, tool_speed=2.0, rest=rest)
    designer = Designer(setup.robot, setup.regressor, setup.base, env, settings)
    problem = designer.problem
    assert expected | {"position", "torque", "tool speed", "singularity", "passive position"} <= set(problem.kinds)
    x = designer.pack(designer.random_start(4))
    designer._warm_loops(problem, x)
    grad, jac = problem.gradient(x).copy(), problem.jacobian(x).copy()
    assert np.all(np.isfinite(jac)) and np.all(np.isfinite(grad))
    grad_fd, jac_fd = central_differences(problem, x)
    np.testing.assert_allclose(grad, grad_fd, rtol=1e-5, atol=1e-6 * np.abs(grad).max())
    tolerance = 1e-5 * np.abs(jac).max(axis=1, keepdims=True) + 1e-8  # + finite-difference round-off
    bad = np.abs(jac - jac_fd) > tolerance
    assert not bad.any(), sorted({problem.kinds[i] for i in np.flatnonzero(bad.any(axis=1))})
    assert np.all(jac[~problem.pattern] == 0)


def test_unsolvable_grid_points_are_nan(tmp_path) -> None:
    """A five-bar with its base joints 0.45 m apart (elbows up to 0.85 m apart, the distal links
    reach 0.6 m; ``tests/dynamics/test_closed_chains.py``): coefficients that pull the cranks apart give
    NaN everywhere (IPOPT's evaluation error: it shortens the step), and the grid keeps the
    previous solution."""
    wide = 0.45
    home = home_angles(wide, np.array([wide / 2, 0.3]))
    doc = yaml.safe_load(FIVE_BAR.read_text())
    doc["joints"][2]["d"] = wide
    for joint, value in zip(doc["joints"], home):
        joint["home"] = value
        joint.pop("limits", None)
    path = tmp_path / "wide.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    setup = setup_model(path, None, None)
    designer = Designer(setup.robot, setup.regressor, setup.base, Environment(), DesignSettings(harmonics=3, grid=40))
    problem = designer.problem
    x = designer.pack(designer.random_start(1))
    designer._warm_loops(problem, x)
    before = problem.constraints(x).copy()
    zero = np.zeros((2, 3))
    apart = designer.pack(Multisine(setup.robot.actuated_names, designer.s.frequency, np.array([3.0, 0.0]), zero, zero))
    assert np.isnan(problem.objective(apart)) and np.isnan(problem.constraints(apart)).all()
    assert np.isnan(problem.gradient(apart)).all() and np.isnan(problem.jacobian(apart)).all()
    np.testing.assert_allclose(problem.constraints(x), before, rtol=0, atol=1e-9)


# -- designs from the command line ----------------------------------------------------------------
def _random_reachable_best(designer: Designer, n: int) -> float:
    rng = np.random.default_rng(123)
    conds: list[float] = []
    while len(conds) < n:
        traj = Multisine.random_within(designer.robot.actuated_names, list(zip(designer.lo, designer.hi)), designer.vel,
                                       designer.acc, designer.s.frequency, designer.s.harmonics, rng)
        try:
            traj = reachable_multisine(traj, designer.loops)
        except SimulationError:
            continue
        margins, cond = designer.fine_check(traj)
        if margins.feasible:
            conds.append(cond)
    return min(conds)


def _rebuilt(doc: dict, t: np.ndarray) -> np.ndarray:
    """q(t) from design.json's coefficients with the README's convention."""
    w = 2 * np.pi * doc["base_frequency"]
    q = []
    for name in doc["joints"]:
        c = doc["coefficients"][name]
        wl = w * np.arange(1, len(c["a"]) + 1)
        q.append(c["q0"] + np.sin(np.outer(t, wl)) @ (np.array(c["a"]) / wl) - np.cos(np.outer(t, wl)) @ (np.array(c["b"]) / wl))
    return np.column_stack(q)


@pytest.fixture(scope="module")
def delta_design(tmp_path_factory):
    folder = tmp_path_factory.mktemp("delta")
    out = folder / "design.json"
    _cli("design", DELTA, "--out", out, "--starts", 1, "--plot", folder / "design.png")
    return folder, out


def test_delta_design_is_feasible_and_better_than_random(delta_design) -> None:
    folder, out = delta_design
    doc = json.loads(out.read_text())
    margins = doc["margins"]
    assert {"position", "velocity", "acceleration", "torque", "singularity"} <= set(margins)
    assert all(v >= 0 for v in margins.values()) and margins["singularity"] > 0, margins
    assert (folder / "design.png").read_bytes()[:4] == b"\x89PNG"
    setup = setup_model(DELTA, None, None)
    designer = Designer(setup.robot, setup.regressor, setup.base, Environment(), DesignSettings(starts=1))
    assert doc["singularity_bound"] == pytest.approx(0.3 * designer.grid_loops.reference)
    best = _random_reachable_best(designer, 10)
    assert 2 * doc["cond"] < best, (doc["cond"], best)
    # the singularity margin from J_p by central differences of the loop residuals at 1 kHz
    loops = setup.regressor.loops
    t = np.arange(int(doc["duration"] * 1000)) / 1000.0
    q_a = _rebuilt(doc, t)
    lo, hi = np.array(setup.robot.sampling_bounds()[0]).T
    assert np.all(q_a >= lo) and np.all(q_a <= hi)
    q = loops.positions(q_a)
    ratio = singularity_ratio(loops)

    assert doc["singularity_bound"] == pytest.approx(0.3 * ratio(loops.home[None])[0], rel=1e-6)
    assert ratio(q).min() - doc["singularity_bound"] == pytest.approx(margins["singularity"], rel=1e-4, abs=1e-7)


def test_five_bar_design_keeps_passive_limits(tmp_path) -> None:
    model = _five_bar_limited(tmp_path)
    out = tmp_path / "design.json"
    _cli("design", model, "--out", out, "--starts", 1)
    doc = json.loads(out.read_text())
    assert all(v >= 0 for v in doc["margins"].values()) and doc["margins"]["singularity"] > 0, doc["margins"]
    assert doc["margins"]["passive position"] < 0.05  # the limits bind
    t = np.arange(int(doc["duration"] * 1000)) / 1000.0
    theta = _rebuilt(doc, t)
    poses = [points(th) for th in theta]  # closed form: the tip from circle intersection
    for k, (joint, (lower, upper)) in enumerate(DISTAL_LIMITS.items()):
        distal = np.array([np.arctan2(*(p["tip"] - p[f"e{k}"])[::-1]) for p in poses]) - theta[:, k]
        distal = np.angle(np.exp(1j * distal))  # the elbow angles stay within (-pi, pi) here
        assert np.all(distal >= lower - 1e-9) and np.all(distal <= upper + 1e-9), (joint, distal.min(), distal.max())
    setup = setup_model(model, None, None)
    designer = Designer(setup.robot, setup.regressor, setup.base, Environment(), DesignSettings(starts=1))
    best = _random_reachable_best(designer, 10)
    assert 2 * doc["cond"] < best, (doc["cond"], best)


def test_delta_design_keeps_ball_joints_in_their_cones(tmp_path) -> None:
    """A 0.8 rad cone on the Delta's platform ball joints binds, and the angles on the 1 kHz grid,
    recomputed from the arm angles and the platform position alone (elbow = arm origin + the
    arm rotated about its axis; forearm = elbow - platform anchor, whose length the loops keep
    at 0.7 m), stay inside it."""
    model = _delta_limited(tmp_path, cone=0.8)
    out = tmp_path / "design.json"
    _cli("design", model, "--out", out, "--starts", 1)
    doc = json.loads(out.read_text())
    assert all(v >= 0 for v in doc["margins"].values()), doc["margins"]
    assert doc["margins"]["cone"] < 0.05  # binds: 1.38 rad without it
    loops = setup_model(model, None, None).regressor.loops
    t = np.arange(int(doc["duration"] * 1000)) / 1000.0
    arms = _rebuilt(doc, t)
    q = loops.positions(arms)
    names = [j.name for j in load_model(model).joints if j.free]
    platform = q[:, [names.index(f"platform_{c}") for c in "xyz"]]
    legs = yaml.safe_load(DELTA.read_text())["legs"]
    angles = []
    for k, leg in enumerate(legs):
        arm = leg["joints"][0]
        yaw = arm["origin"]["rpy"][2]
        theta = arms[:, k]
        # R_z(yaw) R_y(theta) [0.3, 0, 0]: the arm tip about the y axis of the arm's frame
        tip = 0.3 * np.column_stack([np.cos(yaw) * np.cos(theta), np.sin(yaw) * np.cos(theta), -np.sin(theta)])
        elbow = np.array(arm["origin"]["xyz"]) + tip
        forearm = elbow - (platform + np.array(leg["platform"]))
        length = np.linalg.norm(forearm, axis=1)
        np.testing.assert_allclose(length, 0.7, atol=1e-9)
        angles.append(np.arccos(forearm[:, 2] / length))
    assert np.max(angles) <= 0.8 + 1e-9, np.max(angles)
    assert np.max(angles) > 0.75


def test_cone_errors_are_one_line(tmp_path) -> None:
    doc = yaml.safe_load(DELTA.read_text())
    doc["legs"][0]["cone"] = {"angle": 0.5}  # 0.632 rad at the reference configuration
    path = tmp_path / "narrow.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    res = CliRunner().invoke(app, ["design", str(path), "--out", str(tmp_path / "d.json")])
    assert res.exit_code == 2 and "loop leg1" in res.stderr and "outside its cone" in res.stderr, res.output
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "d.json").exists()
    doc["legs"][0]["cone"] = {"angle": 4.0}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    res = CliRunner().invoke(app, ["model", str(path)])
    assert res.exit_code == 2 and "legs[0].cone.angle: must be < pi rad" in res.stderr, res.output
    five = yaml.safe_load(FIVE_BAR.read_text())
    five["loops"][0]["cone"] = {"angle": 0.5}
    path.write_text(yaml.safe_dump(five, sort_keys=False))
    res = CliRunner().invoke(app, ["model", str(path)])
    assert res.exit_code == 2 and "only 'point' loops" in res.stderr, res.output


def test_passive_home_outside_its_limits_is_one_line(tmp_path) -> None:
    model = _five_bar_limited(tmp_path, {"distal1": [-1.0, -0.4]})  # home -1.5864
    assert load_model(model).joints[1].limits.position == (-1.0, -0.4)
    res = CliRunner().invoke(app, ["design", str(model), "--out", str(tmp_path / "d.json")])
    assert res.exit_code == 2 and res.stderr.startswith("error:") and "distal1" in res.stderr, res.output
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "d.json").exists()
    reg = build_regressor(load_model(model))
    with pytest.raises(DesignError, match="passive joint distal1 = -1.586"):
        Designer(load_model(model), reg, setup_model(model, None, None).base, Environment(), DesignSettings())


# -- round trip ---------------------------------------------------------------------------------
def test_delta_round_trip(delta_design) -> None:
    """design -> 30 s (three periods) closed-loop simulation (5 Hz PD servo, full-model feedforward; 1 % torque
    noise, 20-bit encoders) -> fit -> validation on a platform multisine of other frequencies.

    ``ident fit``'s default processing. The validation error is within 20 % of the true
    parameters' (measured: 0.1367 % against 0.1344 %, 1.7 %; with the rigid-body feedforward
    and every row kept 0.320 %, 138 % above; earlier, with rigid-body feedforward and slow rows
    excluded, over noise seeds 0-2: 12-13 %; 28 % from one 10 s period: the excess is the
    estimate's variance, which shrinks with the length of the log). The truth's z-scores are
    checked against :data:`Z_WITHIN_3`: the classical σ of the default processing is optimistic
    (README, "σ"; measured here: 97.7 % within ±3σ, RMS z 1.36; rigid-body feedforward 86.0 %,
    RMS z 1.98; open loop along the same design, seeds 0-2: 86 / 100 / 100 %, RMS z 1.9 / 1.3 /
    1.1). With the rigid-body feedforward, closed loop added a bias from the Coulomb steps at
    velocity reversals (noise-free, slow rows excluded: residual 0.10 % against 0.0001 % open
    loop or without friction; parameter errors up to 1.3 of the noisy fit's σ)."""
    folder, design = delta_design
    log, other = folder / "run.mcap", folder / "other.mcap"
    _cli("simulate", DELTA, "--trajectory", design, "--closed-loop", "--duration", 30, "--torque-noise", 0.01,
         "--encoder-counts", 2**20, "--seed", 0, "--out", log)
    _cli("simulate", DELTA, "--trajectory", "multisine", "--duration", 20, "--base-frequency", 0.25, "--seed", 5,
         "--torque-noise", 0.01, "--encoder-counts", 2**20, "--out", other)
    z, errors = _fit_and_validate(folder, DELTA, log, other)
    assert np.mean(np.abs(z) <= 3) >= Z_WITHIN_3, sorted(np.abs(z))[-5:]
    assert errors[0] <= 1.2 * errors[1], errors


def _fit_and_validate(folder: Path, model: Path, log: Path, other: Path) -> tuple[np.ndarray, list[float]]:
    """``ident fit`` with the default processing and classical σ: the z-scores of the truth, the validation error on
    ``other`` and that of the true parameters."""
    _cli("fit", log, "--model", model, "--estimator", "wls", "--uncertainty", "classical", "--out", folder / "fit.json")
    doc = json.loads((folder / "fit.json").read_text())
    z = np.array([(p["value"] - p["nominal"]) / p["std"] for p in doc["parameters"]])
    truth = dict(doc)
    truth["parameters"] = [{**p, "value": p["nominal"]} for p in doc["parameters"]]
    (folder / "truth.json").write_text(json.dumps(truth))
    errors = []
    for fit in ("fit.json", "truth.json"):
        _cli("validate", folder / fit, other, "--out", folder / f"val_{fit}")
        errors.append(json.loads((folder / f"val_{fit}").read_text())["relative_error_percent"])
    return z, errors


def test_hexapod_round_trip(tmp_path) -> None:
    """The PaLiDA-like hexapod (six legs, 18 passive joints): design -> 30 s (three periods)
    closed-loop simulation -> fit -> validation on a platform multisine (inverse kinematics).
    Measured: design cond 483 with every margin positive; 100 % of the base parameters' truth
    within ±3σ (largest |z| 2.86, RMS 1.31); validation 0.1359 % against the true parameters'
    0.1344 % (with the former rigid-body feedforward and slow rows excluded: 97 %, |z| up to
    3.8, 0.155 %; from two periods 0.160 %; another design, cond 502: 0.148 %), hence the bound
    of 1.3 times the noise floor."""
    model = ROOT / "datasets" / "hexapod" / "model.yaml"
    design, log, other = tmp_path / "design.json", tmp_path / "run.mcap", tmp_path / "other.mcap"
    _cli("design", model, "--out", design, "--starts", 1)
    margins = json.loads(design.read_text())["margins"]
    assert all(v >= 0 for v in margins.values()) and margins["singularity"] > 0, margins
    noise = ("--torque-noise", 0.01, "--encoder-counts", 2**20)
    _cli("simulate", model, "--trajectory", design, "--closed-loop", "--duration", 30, *noise, "--seed", 0, "--out", log)
    _cli("simulate", model, "--trajectory", "multisine", "--duration", 20, "--seed", 5, *noise, "--out", other)
    z, errors = _fit_and_validate(tmp_path, model, log, other)
    assert np.mean(np.abs(z) <= 3) >= Z_WITHIN_3, sorted(np.abs(z))[-5:]
    assert errors[0] <= 1.3 * errors[1], errors


def test_singularity_share_out_of_range_is_one_line(tmp_path) -> None:
    res = CliRunner().invoke(app, ["design", str(FIVE_BAR), "--singularity", "1.5", "--out", str(tmp_path / "d.json")])
    assert res.exit_code == 2 and res.stderr.startswith("error:") and "singularity 1.5" in res.stderr, res.output
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "d.json").exists()
