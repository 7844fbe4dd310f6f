"""Excitation design (:mod:`excitation`) on the bundled 2-DOF pick-and-place robot.

* A design with a box and the floor satisfies every limit on the 1 kHz grid and has a lower
  condition number than the best of 30 random feasible multisines of the same family (the 2.5x
  target on the KR15 is ``bench/design.py``'s). The independent check of a design with
  pinocchio is ``tests/excitation/test_design_ur5.py``.
* Round trip: design → closed-loop simulation (5 Hz PD servo, rigid-body feedforward) with
  noise → fit puts the truth within ±3σ for every base parameter and gives a lower mean σ % (over
  base parameters whose truth is not zero) than the random-best trajectory.
* ``design.json`` rebuilds the same trajectory; the controller CSV has t, q, dq, ddq per joint.
* Infeasible requests (a torque limit below gravity, a start pose inside an obstacle, limits too
  tight for the harmonics) end with a message naming the constraint; bad obstacle and limit files
  give one-line errors naming file and field.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli import app
from excitation.design import Designer, DesignError, DesignSettings, relative_weights
from excitation.environment import Box, Environment, apply_limits, load_environment
from excitation.files import read_design
from ident import base_parameters, build_regressor, load_model
from ident.errors import ModelError
from ident.estimation.first_pass import LogData
from ident.estimation.fit import fit
from ident.logs.processing import Processing
from ident.motion.simulate import Noise, default_controller, simulate
from ident.motion.trajectory import Multisine

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
SETTINGS = DesignSettings(duration=10.0, harmonics=4, starts=1, seed=0, grid=80, max_iter=100)


@pytest.fixture(scope="module")
def setup():
    robot = load_model(MODEL)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    env = Environment((Box("crate", np.array([-0.6, 0.0, -0.35]), np.array([0.3, 0.3, 0.3]), np.eye(3)),), -0.6, 0.02)
    designer = Designer(robot, reg, base, env, SETTINGS)
    return robot, reg, base, designer, designer.design()


def _random_best(designer: Designer, n: int) -> tuple[Multisine, float]:
    rng = np.random.default_rng(123)
    best: tuple[Multisine, float] | None = None
    found = 0
    while found < n:
        traj = Multisine.random_within(designer.robot.actuated_names, list(zip(designer.lo, designer.hi)), designer.vel,
                                       designer.acc, SETTINGS.frequency, SETTINGS.harmonics, rng)
        margins, cond = designer.fine_check(traj)
        if margins.feasible:
            found += 1
            if best is None or cond < best[1]:
                best = (traj, cond)
    assert best is not None
    return best


def test_design_is_feasible_and_better_than_random(setup) -> None:
    robot, reg, base, designer, design = setup
    assert design.margins.feasible, design.margins.values
    margins, cond = designer.fine_check(design.trajectory)  # consistency (tests/excitation/test_design_ur5.py: independent)
    assert margins.feasible and cond == pytest.approx(design.cond)
    _, random_cond = _random_best(designer, 30)
    assert design.cond < random_cond, (design.cond, random_cond)


def test_round_trip_design_beats_random(setup) -> None:
    """Measured with the previous solver (commit a6d653e) and the default σ weight (0.25): design
    mean σ 0.14 % (cond 54.8), random-best
    0.16 % (cond 82.1); weight 0.5 gives 0.10 % (cond 65). Over 8 noise seeds the design's truth
    was within ±3σ for 98.6 % of the parameters. (KR15: ``bench/design.py``.)"""
    robot, reg, base, designer, design = setup
    truth = base.beta(reg.nominal)
    nonzero = relative_weights(truth) > 0
    noise = Noise(encoder_counts=2**18, torque_relative=0.01)
    random_traj, _ = _random_best(designer, 30)
    rsd = {}
    for label, traj in (("design", design.trajectory), ("random", random_traj)):
        ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0])
        t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, 30.0, 1000.0, np.random.default_rng(9), noise, ctl)
        res = fit(reg, base, [LogData(label, t, q, None, tau)], Processing(min_speed=0.05), "wls")
        rsd[label] = float(np.mean(100 * res.std[nonzero] / np.abs(truth[nonzero])))
        if label == "design":
            assert np.all(np.abs(res.values - truth) <= 3 * res.std), dict(zip(base.names, (res.values - truth) / res.std))
    assert rsd["design"] < rsd["random"], rsd


def test_design_json_and_trajectory_csv(tmp_path) -> None:
    out, csv, png = tmp_path / "design.json", tmp_path / "traj.csv", tmp_path / "design.png"
    res = CliRunner().invoke(app, ["design", str(MODEL), "--out", str(out), "--harmonics", "3", "--starts", "1",
                                   "--grid", "60", "--max-iter", "40", "--trajectory", str(csv), "--rate", "200",
                                   "--plot", str(png)])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["schema"] == "ident.design/1"
    assert {"joints", "base_frequency", "harmonics", "duration", "coefficients", "cond", "criterion", "margins",
            "seeds", "status", "solve_time_s"} <= set(doc)
    assert all(v >= 0 for v in doc["margins"].values())
    traj, duration = read_design(out)
    t = np.array([0.0, 1.234])
    header = csv.read_text().splitlines()[0].split(",")
    assert header == ["t"] + [f"{p}_{n}" for p in ("q", "dq", "ddq") for n in traj.joint_names]
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert len(rows) == int(duration * 200) + 1
    np.testing.assert_allclose(rows[0, 1:3], traj.evaluate(t)[0][0], atol=1e-8)
    assert png.read_bytes()[:4] == b"\x89PNG"
    again = CliRunner().invoke(app, ["design", str(MODEL), "--out", str(out)])
    assert again.exit_code == 2 and "--force" in again.stderr


def test_infeasible_torque_limit_is_named(setup) -> None:
    robot, reg, base, _, _ = setup
    weak = robot.with_drive_terms()
    joints = tuple(dataclasses.replace(j, limits=dataclasses.replace(j.limits, torque=1e-3)) if j.name == "alpha" else j
                   for j in weak.joints)
    weak = dataclasses.replace(weak, joints=joints)
    with pytest.raises(DesignError, match="torque"):
        Designer(weak, reg, base, Environment(), dataclasses.replace(SETTINGS, max_iter=30)).design()


def test_start_pose_inside_obstacle_is_named(setup) -> None:
    robot, reg, base, designer, _ = setup
    q = np.zeros(robot.dof)
    centre = designer.kin(q, q)[0][:, -1].full().ravel()
    env = Environment((Box("wall", centre, np.array([0.2, 0.2, 0.2]), np.eye(3)),), None, 0.0)
    with pytest.raises(DesignError, match="clearance wall"):
        Designer(robot, reg, base, env, dataclasses.replace(SETTINGS, rest=q))


def test_limits_too_tight_for_the_harmonics(setup) -> None:
    """Acceleration limits of 0.001 rad/s² leave the 4 harmonics almost no motion: refused, not returned
    (measured: best cond 6.5e6; at 0.01 rad/s² the design reaches 8.4e4, under the 1e5 refusal)."""
    robot, reg, base, _, _ = setup
    joints = tuple(dataclasses.replace(j, limits=dataclasses.replace(j.limits, acceleration=0.001)) for j in robot.joints)
    with pytest.raises(DesignError, match="too little motion.*acceleration"):
        Designer(dataclasses.replace(robot, joints=joints), reg, base, Environment(),
                 dataclasses.replace(SETTINGS, max_iter=40)).design()


@pytest.mark.parametrize(("text", "field"), [
    ("boxes:\n  - {center: [0, 0], size: [1, 1, 1]}\n", "boxes[0].center"),
    ("boxes:\n  - {center: [0, 0, 0], size: [1, -1, 1]}\n", "boxes[0].size"),
    ("boxes: 3\n", "boxes"),
    ("floor: low\n", "floor"),
    ("walls: []\n", "walls"),
    ("boxes: [\n", "YAML"),
])
def test_bad_obstacle_files(tmp_path, text, field) -> None:
    path = tmp_path / "obstacles.yaml"
    path.write_text(text)
    with pytest.raises(ModelError) as exc:
        load_environment(path)
    message = str(exc.value)
    assert str(path) in message and field in message and "\n" not in message


def test_limit_file(setup, tmp_path) -> None:
    robot = setup[0]
    path = tmp_path / "limits.yaml"
    path.write_text("default: {velocity: 0.5}\njoints:\n  alpha: {position: [-0.2, 0.3], torque: 7.0}\n")
    limited = apply_limits(robot, path)
    lim = {j.name: j.limits for j in limited.joints}
    assert lim["alpha"].position == (-0.2, 0.3) and lim["alpha"].torque == 7.0
    assert all(j.limits.velocity == 0.5 for j in limited.actuated_joints)
    path.write_text("joints:\n  elbow: {torque: 1.0}\n")
    with pytest.raises(ModelError, match="elbow"):
        apply_limits(robot, path)


def test_logdet_criterion(setup) -> None:
    """D-optimal design: feasible, reports log det of the information matrix and its cond."""
    robot, reg, base, designer, _ = setup
    settings = dataclasses.replace(SETTINGS, criterion="logdet", max_iter=60)
    design = Designer(robot, reg, base, designer.env, settings).design()
    assert design.margins.feasible and design.criterion == "logdet"
    assert np.isfinite(design.criterion_value) and design.cond > 1
