"""Motor sizing (Teodorescu et al. 2016, "A fast pick-and-place prototype robot", §II-C) and point-to-point motions.

* The quintic profile: ends reached at rest, derivatives consistent with central differences.
* Motor-side curves: speed = R dq, torque = tau / R, power = torque x speed = tau dq, and the
  datasheet checks (peak torque, speed, torque-speed envelope, RMS torque, peak power) on hand
  computed cases; an undersized motor fails on its axis and limit.
* The payload's torque at rest equals J_tool(q)^T (m g) with the tool point's Jacobian from
  central differences of the forward kinematics (not from the inertial parameters).
"""

from __future__ import annotations

from pathlib import Path

import casadi as cs
import numpy as np
import pytest

from ident.dynamics.kinematics import link_frames
from ident.errors import ModelError
from ident.estimation.inputs import setup_model
from ident.motion.ptp import parse_ptp
from ident.use.sizing import Motor, load_motors, payload_parameters, size_axes
from ident.motion.trajectory import TrajectoryError

ROOT = Path(__file__).resolve().parents[2]
PP = ROOT / "datasets" / "pick_and_place_4dof" / "model.yaml"
MOTORS = ROOT / "datasets" / "pick_and_place_4dof" / "motors.yaml"
#: The seed's scenario: 1.5 s between two extremes of the workspace (tool points 1.98 m apart).
MOVE = "ptp:-0.6,0.3,-0.3,0;0.6,-0.3,-2.8,3;1.5"


def test_point_to_point_profile() -> None:
    names = ("a", "b")
    move = parse_ptp("ptp:0,1;2,-1;1.5", names)
    t = np.linspace(-0.5, 2.0, 2501)
    q, dq, ddq = move.evaluate(t)
    np.testing.assert_allclose(q[t <= 0], np.tile([0.0, 1.0], (np.count_nonzero(t <= 0), 1)))
    np.testing.assert_allclose(q[t >= 1.5], np.tile([2.0, -1.0], (np.count_nonzero(t >= 1.5), 1)))
    assert np.abs(dq[[0, -1]]).max() == 0 and np.abs(ddq[[0, -1]]).max() == 0
    h = t[1] - t[0]
    inside = (t > h / 2) & (t < 1.5 - h / 2)  # central differences not across the ends (the jerk jumps there)
    np.testing.assert_allclose(np.gradient(q, h, axis=0)[inside], dq[inside], atol=1e-5)
    np.testing.assert_allclose(np.gradient(dq, h, axis=0)[inside], ddq[inside], atol=2e-4)
    # the minimum-jerk profile's peak speed: 1.875 * distance / duration, at mid-time
    assert np.abs(dq[:, 0]).max() == pytest.approx(1.875 * 2.0 / 1.5, rel=1e-6)


@pytest.mark.parametrize("text, message", [
    ("ptp:0,1;2,-1", "expected ptp:q_start;q_end;duration"),
    ("ptp:0;2,-1;1", "q_start has 1 values for 2 joints"),
    ("ptp:0,x;2,-1;1", "q_start value 'x' is not a number"),
    ("ptp:0,1;2,-1;0", "duration 0 s must be > 0"),
    ("ptp:0,1;2,nan;1", "q_end value 'nan' is not finite"),
])
def test_point_to_point_errors(text: str, message: str) -> None:
    with pytest.raises(TrajectoryError, match=message):
        parse_ptp(text, ("a", "b"))


def test_motor_side_curves_and_checks() -> None:
    setup = setup_model(PP, None, None)
    robot, reg = setup.robot, setup.regressor
    t = np.arange(1501) / 1000.0
    q, dq, ddq = parse_ptp(MOVE, robot.actuated_names).evaluate(t)
    tau = reg.torques(q, dq, ddq, reg.nominal)
    motors = load_motors(MOTORS, robot.actuated_names)
    axes = size_axes(robot, dq, tau, motors)
    ratios = [j.drive.gear_ratio for j in robot.joints if j.actuated]
    for k, axis in enumerate(axes):
        np.testing.assert_allclose(axis.speed, ratios[k] * dq[:, k], rtol=1e-15)
        np.testing.assert_allclose(axis.torque, tau[:, k] / ratios[k], rtol=1e-15)
        np.testing.assert_allclose(axis.power, tau[:, k] * dq[:, k], rtol=1e-12, atol=1e-12)
        stats = axis.stats()
        assert stats["torque"]["rms"] == pytest.approx(np.sqrt(np.mean((tau[:, k] / ratios[k]) ** 2)))
        assert stats["speed"]["peak"] == pytest.approx(np.abs(ratios[k] * dq[:, k]).max())
    assert all(a.passed for a in axes), [(a.joint, c.name, c.margin) for a in axes for c in a.checks if not c.passed]
    # an undersized beta motor (its RMS torque is 0.058 N·m here, peak 0.098) fails the thermal check only
    small = dict(motors, beta=Motor(0.05, 1.0, 1000.0, 1300.0, 250.0))
    failed = [(a.joint, c.name) for a in size_axes(robot, dq, tau, small) for c in a.checks if not c.passed]
    assert failed == [("beta", "RMS torque")]


def test_torque_speed_envelope() -> None:
    """Above the nominal speed the available torque falls linearly from the nominal torque to 0
    at the maximum speed: a sample at 3/4 of the way between them may use a quarter of it."""
    motor = Motor(nominal_torque=1.0, peak_torque=3.0, nominal_speed=100.0, max_speed=200.0, rated_power=1e6)
    np.testing.assert_allclose(motor.available_torque(np.array([50.0, 100.0, 175.0, -175.0, 250.0])),
                               [3.0, 3.0, 0.25, 0.25, 0.0])
    robot = setup_model(PP, None, None).robot
    dof = robot.dof
    ratios = np.array([j.drive.gear_ratio for j in robot.joints if j.actuated])
    dq = np.zeros((3, dof))
    tau = np.zeros((3, dof))
    dq[:, 0] = np.array([50.0, 175.0, 175.0]) / ratios[0]
    tau[:, 0] = np.array([2.5, 0.2, 0.3]) * ratios[0]
    motors = {name: motor for name in robot.actuated_names}
    checks = {c.name: c for c in size_axes(robot, dq, tau, motors)[0].checks}
    assert checks["torque-speed envelope"].value == pytest.approx(0.3 / 0.25)
    assert not checks["torque-speed envelope"].passed and checks["peak torque"].passed


def test_payload_torque_at_rest_is_the_tool_jacobian_times_its_weight() -> None:
    setup = setup_model(PP, None, None)
    robot, reg = setup.robot, setup.regressor
    tool = robot.tool_point
    assert robot.joints[tool.joint].name == "gamma" and tool.point == (0.0, 0.0, -0.25)
    delta = payload_parameters(reg, "gamma", 2.0, tool.point)
    x = cs.SX.sym("q", len(robot.free_names))
    rot, pos = link_frames(robot, x)[tool.joint]
    point = cs.Function("tool", [x], [pos + cs.mtimes(rot, cs.DM(list(tool.point)))])
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = np.array([rng.uniform(lo, hi) for lo, hi in robot.sampling_bounds()[0]])
        jac = np.column_stack([(np.array(point(q + e)) - np.array(point(q - e))).ravel() / 2e-6
                               for e in 1e-6 * np.eye(len(q))])
        expected = -jac.T @ (2.0 * robot.gravity)  # the joints hold the weight m g
        zero = np.zeros((1, robot.dof))
        got = reg.torques(q[None], zero, zero, delta)[0]
        np.testing.assert_allclose(got, expected, atol=1e-7)


def test_payload_errors() -> None:
    reg = setup_model(PP, None, None).regressor
    with pytest.raises(ValueError, match="--payload-at nope: not a link with a body"):
        payload_parameters(reg, "nope", 2.0, (0, 0, 0))
    with pytest.raises(ValueError, match="must be a finite number >= 0"):
        payload_parameters(reg, "gamma", -1.0, (0, 0, 0))


@pytest.mark.parametrize("text, message", [
    ("motors: {z0b: {nominal_torque: 1, peak_torque: 2, nominal_speed: 1, max_speed: 2, rated_power: 1}}",
     "motors.alpha: missing: every actuated joint needs a motor"),
    ("motors:\n  z0b: {nominal_torque: 1, peak_torque: 0.5, nominal_speed: 1, max_speed: 2, rated_power: 1}",
     "motors.z0b.peak_torque: 0.5 N·m is below the nominal torque"),
    ("motors:\n  z0b: {nominal_torque: -1, peak_torque: 2, nominal_speed: 1, max_speed: 2, rated_power: 1}",
     "motors.z0b.nominal_torque: must be > 0"),
    ("motors:\n  z0b: {nominal_torque: 1, peak_torque: 2, nominal_speed: 3, max_speed: 2, rated_power: 1}",
     "motors.z0b.max_speed: 2 rad/s must exceed the nominal speed"),
    ("motors:\n  z0b: {nominal_torque: 1, peak_torque: 2, nominal_speed: 1, max_speed: 2}",
     "motors.z0b.rated_power: missing"),
    ("motors:\n  z0b: {nominal_torque: 1, peak_torque: 2, nominal_speed: 1, max_speed: 2, rated_power: 1, rpm: 3}",
     "motors.z0b.rpm: unknown field"),
    ("motor: {}", "motor: unknown field"),
])
def test_motors_file_errors(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "motors.yaml"
    path.write_text(text)
    with pytest.raises(ModelError, match=message):
        load_motors(path, ("z0b", "alpha", "beta", "gamma"))


# -- command line ---------------------------------------------------------------------------------
def _cli(*args: object):
    from typer.testing import CliRunner

    from cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_size_equals_simulate_and_flags_an_undersized_motor(tmp_path) -> None:
    """``ident size``'s motor-side curves are ``ident simulate``'s joint speeds and torques of the
    same motion through the gear ratios; a motors file with a too weak z0b motor fails on z0b's
    peak torque and RMS torque, and only there."""
    import json

    import pandas as pd
    import yaml

    log, curves, out = tmp_path / "log.csv", tmp_path / "curves.csv", tmp_path / "sizing.json"
    assert _cli("simulate", PP, "--trajectory", MOVE, "--out", log).exit_code == 0
    res = _cli("size", PP, "--trajectory", MOVE, "--motors", MOTORS, "--curves", curves, "--out", out)
    assert res.exit_code == 0, res.output
    assert "every axis passes" in res.output
    sim, ours = pd.read_csv(log), pd.read_csv(curves)
    np.testing.assert_allclose(ours["t"], sim["t"], atol=1e-12)
    robot = setup_model(PP, None, None).robot
    for joint in robot.joints:
        if joint.actuated:
            ratio = joint.drive.gear_ratio
            np.testing.assert_allclose(ours[f"speed_{joint.name}"], ratio * sim[f"dq_{joint.name}"], rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(ours[f"torque_{joint.name}"], sim[f"tau_{joint.name}"] / ratio, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(ours[f"power_{joint.name}"], ours[f"torque_{joint.name}"] * ours[f"speed_{joint.name}"],
                                       rtol=1e-12, atol=1e-12)
    doc = json.loads(out.read_text())
    assert doc["schema"] == "ident.sizing/1" and doc["pass"] is True
    weak = yaml.safe_load(MOTORS.read_text())
    weak["motors"]["z0b"].update(nominal_torque=1.0, peak_torque=2.0)  # needs 2.47 N·m peak, 1.47 RMS
    small = tmp_path / "weak.yaml"
    small.write_text(yaml.safe_dump(weak))
    res = _cli("size", PP, "--trajectory", MOVE, "--motors", small, "--out", out, "--force")
    assert res.exit_code == 0 and "FAILS: z0b (peak torque, RMS torque)" in res.output, res.output
    doc = json.loads(out.read_text())
    failed = [(a["joint"], c["name"]) for a in doc["axes"] for c in a["checks"] if not c["pass"]]
    assert failed == [("z0b", "peak torque"), ("z0b", "RMS torque")] and doc["pass"] is False


def test_size_with_a_fit_of_the_true_parameters_equals_the_nominal_sizing(tmp_path) -> None:
    import json

    log, fit = tmp_path / "log.mcap", tmp_path / "fit.json"
    assert _cli("simulate", PP, "--trajectory", "multisine", "--duration", 20, "--out", log).exit_code == 0
    assert _cli("fit", log, "--model", PP, "--out", fit).exit_code == 0
    doc = json.loads(fit.read_text())
    doc["parameters"] = [{**p, "value": p["nominal"]} for p in doc["parameters"]]
    fit.write_text(json.dumps(doc))
    docs = []
    for extra in ((), ("--fit", fit)):
        out = tmp_path / f"sizing{len(extra)}.json"
        res = _cli("size", PP, "--trajectory", MOVE, "--payload", 2.0, *extra, "--out", out)
        assert res.exit_code == 0, res.output
        docs.append(json.loads(out.read_text()))
    for a, b in zip(docs[0]["axes"], docs[1]["axes"]):
        for kind in ("speed", "torque", "power"):
            for stat in ("peak", "rms", "mean"):
                assert b[kind][stat] == pytest.approx(a[kind][stat], rel=1e-9, abs=1e-12), (a["joint"], kind, stat)
    assert docs[1]["parameters"] == str(fit) and docs[1]["payload"] == {"mass": 2.0, "joint": "gamma", "xyz": [0.0, 0.0, -0.25]}


@pytest.mark.parametrize("args, message", [
    (("--trajectory", "ptp:0,0;1,1;1"), "q_start has 2 values for 4 joints"),
    (("--trajectory", MOVE, "--payload", 1, "--payload-at", "nope:0,0,0"), "--payload-at 'nope:0,0,0': 'nope' is not a joint of the model"),
    (("--trajectory", MOVE, "--payload", 1, "--payload-at", "gamma:0,0"), "expected JOINT:x,y,z with three numbers in m"),
    (("--trajectory", MOVE, "--rate", 0), "--rate 0.0: the sample rate"),
    (("--trajectory", "missing.json"), "missing.json"),
])
def test_size_bad_input_is_one_line(args, message: str) -> None:
    res = _cli("size", PP, *args)
    assert res.exit_code == 2 and res.stderr.startswith("error:") and message in res.stderr, res.output
    assert len(res.stderr.strip().splitlines()) == 1
