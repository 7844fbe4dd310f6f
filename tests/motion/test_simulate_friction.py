"""Stick–slip (Karnopp) Coulomb friction of the closed-loop simulation (``ident.motion.stick_slip``).

* The Coulomb levels taken out of the regressor (``Coulomb.of``) are the regressor's own:
  symmetric and asymmetric (``Fcp``/``Fcn``) columns, checked against the regressor's torques at
  small positive and negative velocities of each joint.
* At rest under a constant load (an offset torque ``Fo`` the feedforward does not know): below
  the Coulomb level every joint stays exactly where it is (velocity 0 at every sample); above it
  the joints move. The KR15 (a tree) and the five-bar (a closed chain, actuated joints' friction)
  both.
* A reversal of the reference: each joint's velocity changes sign once, not many times, possibly
  after sticking a while (the former ``sign()`` law integrated by RK4 chattered: 3, 7 and 11
  sign changes on joints 4, 5 and 6 of this test), with either feedforward.
* The default feedforward is the full model (friction included): the joints then follow the
  reference through the reversal without sticking; with the rigid-body feedforward
  (``friction_feedforward=False``) they stick while the PD error builds up the Coulomb torque.
* The open loop is unaffected: its torques are the regressor's at the reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ident import build_regressor, load_model
from ident.motion.simulate import default_controller, simulate
from ident.motion.stick_slip import STICK_SPEED, Coulomb

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"


def _kind(name: str) -> str:
    return name.rstrip("0123456789")


def test_coulomb_levels_are_the_regressors() -> None:
    robot = load_model(KR15, frozenset({"viscous", "coulomb_positive", "coulomb_negative", "offset"}))
    reg = build_regressor(robot)
    rng = np.random.default_rng(0)
    params = reg.nominal.copy()
    coulomb = np.array([_kind(n) in ("Fcp", "Fcn") for n in reg.names])
    params[coulomb] = rng.uniform(1.0, 20.0, coulomb.sum())  # every level different
    friction = Coulomb.of(reg, params)
    assert np.all(friction.rest[coulomb] == 0) and np.array_equal(friction.rest[~coulomb], params[~coulomb])
    only = np.where(coulomb, params, 0.0)
    q = np.mean(np.array(robot.sampling_bounds()[0]), axis=1)[None]
    for j in range(reg.dof):
        speed = np.zeros((1, reg.dof))
        speed[0, j] = 1e-3
        forward = reg.torques(q, speed, np.zeros_like(speed), only)[0]
        backward = reg.torques(q, -speed, np.zeros_like(speed), only)[0]
        expected = np.zeros(reg.dof)
        expected[j] = friction.up[j]
        np.testing.assert_array_equal(forward, expected)
        expected[j] = -friction.down[j]
        np.testing.assert_array_equal(backward, expected)
    direction = np.array([1.0, -1.0, 0.0, 1.0, -1.0, 0.0])
    np.testing.assert_array_equal(friction.torque(direction, direction),
                                  np.where(direction > 0, friction.up, 0) - np.where(direction < 0, friction.down, 0))


def _at_rest(path: Path) -> tuple:
    """Model with offset friction, its regressor and a rest configuration (home of a closed chain)."""
    robot = load_model(path, frozenset({"viscous", "coulomb", "offset"}))
    reg = build_regressor(robot)
    if reg.loops is not None:
        home = reg.loops.home[list(reg.loops.actuated)]
    else:
        home = np.mean(np.array(robot.sampling_bounds()[0]), axis=1)
    return robot, reg, home


@pytest.mark.parametrize("path", [KR15, FIVE_BAR], ids=["kr15", "five-bar"])
@pytest.mark.parametrize("load", [0.5, 1.5])
def test_stick_below_the_coulomb_level_slide_above(path: Path, load: float) -> None:
    """An offset torque of ``load`` times each joint's Coulomb level, unknown to the
    feedforward, acts on a robot held at rest by its PD loop: below the level it sticks, above
    it breaks away (and the PD loop then holds it at a small error)."""
    robot, reg, home = _at_rest(path)
    params = reg.nominal.copy()
    names = reg.names
    levels = {c.joint: params[i] for i, c in enumerate(reg.columns) if _kind(c.name) == "Fc"}
    for i, c in enumerate(reg.columns):
        if _kind(c.name) == "Fo":
            params[i] = load * levels[c.joint]
    ctl = default_controller(reg, params, home, friction_feedforward=False)  # holds gravity, not the offset
    assert np.all(ctl.feedforward[[_kind(n) == "Fo" for n in names]] == 0)

    def rest(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.tile(home, (len(t), 1)), np.zeros((len(t), reg.dof)), np.zeros((len(t), reg.dof))

    t, q, dq, tau = simulate(reg, params, rest, 0.5, 1000.0, np.random.default_rng(0), controller=ctl)
    if load < 1:
        assert np.all(dq == 0), np.abs(dq).max()
        assert np.all(q == home)
    else:
        moved = np.abs(q - home).max(axis=0)
        assert np.all(moved > 0), moved


def _reversal(full: bool) -> tuple:
    """Every KR15 joint follows ``q0 + 0.2 (1 - cos(pi t))`` rad from rest: forwards for 1 s, a
    reversal, backwards; 5 Hz PD with the full-model feedforward (``full``) or the rigid-body one."""
    robot = load_model(KR15)
    reg = build_regressor(robot)
    q0 = np.mean(np.array(robot.sampling_bounds()[0]), axis=1)

    def reference(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = np.pi
        c, s = np.cos(w * t)[:, None], np.sin(w * t)[:, None]
        one = np.ones((1, reg.dof))
        return q0 + 0.2 * (1 - c) * one, 0.2 * w * s * one, 0.2 * w**2 * c * one

    ctl = default_controller(reg, reg.nominal, q0, friction_feedforward=full)
    t, q, dq, tau = simulate(reg, reg.nominal, reference, 2.0, 1000.0, np.random.default_rng(0), controller=ctl)
    return reg, t, q, dq, reference


@pytest.mark.parametrize("full", [True, False], ids=["full-feedforward", "rigid-feedforward"])
def test_reversal_changes_the_velocity_sign_once(full: bool) -> None:
    reg, t, q, dq, _ = _reversal(full)
    window = (t > 0.5) & (t < 1.9)
    for j in range(reg.dof):
        signs = np.sign(dq[window, j])
        signs = signs[signs != 0]
        assert signs[0] > 0 and signs[-1] < 0, j
        assert np.count_nonzero(np.diff(signs)) == 1, (reg.joint_names[j], np.count_nonzero(np.diff(signs)))
    # a slowly reversing joint passes through rest: stuck rows have exactly zero velocity
    assert np.all((dq[window] == 0) | (np.abs(dq[window]) >= STICK_SPEED))


def test_friction_feedforward_tracks_through_the_reversal() -> None:
    """With the truth's friction in its feedforward, the controller's torque is the one the
    reference needs: at the reversal each joint rests for at most the two samples around the
    instant its velocity crosses zero (the reversal is located within its step), and the PD
    error stays at what the start leaves (the feedforward's ``Fc sign(0) = 0`` at rest lets
    the joints stick for a sample there). The rigid-body feedforward leaves friction to the PD
    loop: its error carries ``Fc / kp`` all along and must swing by ``2 Fc / kp`` at the
    reversal, sticking the joints meanwhile."""
    stuck, error = {}, {}
    for full in (True, False):
        reg, t, q, dq, reference = _reversal(full)
        window = (t > 0.5) & (t < 1.9)
        stuck[full] = np.count_nonzero(dq[window] == 0, axis=0)
        error[full] = np.abs(q - reference(t)[0])[window].max(axis=0)
    assert np.all(stuck[True] <= 2), stuck[True]
    assert stuck[False].sum() > 10 * stuck[True].sum(), (stuck[False], stuck[True])
    assert np.all(error[False] > 10 * error[True]), (error[False], error[True])


def test_default_feedforward_is_the_full_model() -> None:
    robot = load_model(KR15)
    reg = build_regressor(robot)
    q0 = np.mean(np.array(robot.sampling_bounds()[0]), axis=1)
    full = default_controller(reg, reg.nominal, q0)
    rigid = default_controller(reg, reg.nominal, q0, friction_feedforward=False)
    np.testing.assert_array_equal(full.feedforward, reg.nominal)
    drive = np.array([_kind(n) in ("Ia", "Fv", "Fc", "Fcp", "Fcn", "Fo") for n in reg.names])
    assert drive.any() and np.all(rigid.feedforward[drive] == 0)
    np.testing.assert_array_equal(rigid.feedforward[~drive], reg.nominal[~drive])
    np.testing.assert_array_equal(full.kp, rigid.kp)


def test_open_loop_is_the_regressor_at_the_reference() -> None:
    robot = load_model(KR15)
    reg = build_regressor(robot)
    q0 = np.mean(np.array(robot.sampling_bounds()[0]), axis=1)

    def reference(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, c = np.sin(t)[:, None], np.cos(t)[:, None]
        return q0 + 0.3 * s, 0.3 * c * np.ones((1, reg.dof)), -0.3 * s * np.ones((1, reg.dof))

    t, q, dq, tau = simulate(reg, reg.nominal, reference, 4.0, 200.0, np.random.default_rng(0))
    r_q, r_dq, r_ddq = reference(t)
    assert np.array_equal(q, r_q) and np.array_equal(dq, r_dq)
    np.testing.assert_array_equal(tau, reg.torques(r_q, r_dq, r_ddq, reg.nominal))


def test_cli_feedforward_option(tmp_path: Path) -> None:
    """``ident simulate --closed-loop --feedforward full|rigid``: full is the default; rigid is the
    former controller, whose PD error carries the friction (other torques, a deviated path); a
    bad value is a one-line error."""
    from typer.testing import CliRunner

    from cli import app

    runner = CliRunner()
    move = "ptp:-0.3,0.2,-0.3,0,0.3,0;0.3,-0.2,-0.6,0.5,-0.3,0.5;1"
    logs = {}
    for name, extra in (("default", []), ("full", ["--feedforward", "full"]), ("rigid", ["--feedforward", "rigid"])):
        out = tmp_path / f"{name}.csv"
        res = runner.invoke(app, ["simulate", str(KR15), "--trajectory", move, "--closed-loop", "--out", str(out), *extra])
        assert res.exit_code == 0, res.output
        logs[name] = np.loadtxt(out, delimiter=",", skiprows=1)  # t, q..., dq..., tau...
    assert np.array_equal(logs["default"], logs["full"])
    q = slice(1, 1 + 6)
    assert np.abs(logs["rigid"][:, q] - logs["full"][:, q]).max() > 1e-4  # the rigid PD error carries friction
    res = runner.invoke(app, ["simulate", str(KR15), "--trajectory", move, "--closed-loop", "--out",
                              str(tmp_path / "bad.csv"), "--feedforward", "friction"])
    assert res.exit_code == 2 and "--feedforward" in res.output and "Traceback" not in res.output
