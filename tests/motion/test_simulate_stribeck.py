"""Stribeck friction in the closed-loop simulation (``ident.motion.stick_slip.Coulomb``).

* Sliding, the friction the integrator applies is the regressor's (Coulomb + Stribeck columns)
  at the same velocity, at speeds below, at and beyond ``vs``, both directions.
* At rest the static level is ``Fs = Fc + Fst``: under a constant load the feedforward does not
  know (an offset torque ``Fo``) between ``Fc`` and ``Fs`` every joint of the KR15 stays exactly
  where it is (it would slide without the Stribeck term, ``test_simulate_friction.py``), above
  ``Fs`` every joint moves.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from ident import build_regressor, load_model
from ident.motion.simulate import default_controller, simulate
from ident.motion.stick_slip import Coulomb

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"


def _kind(name: str) -> str:
    return name.rstrip("0123456789")


def _kr15(tmp_path: Path) -> tuple:
    """KR15 with Coulomb, Stribeck (excess = the Coulomb level: Fs = 2 Fc) and offset terms."""
    doc = yaml.safe_load(KR15.read_text())
    for k, joint in enumerate(doc["joints"]):
        fc = 5.0 + k
        joint["friction"] = {"viscous": 1.0, "coulomb": fc, "offset": 0.0,
                             "stribeck": {"speed": 0.01 * (k + 1), "exponent": 1.0 + 0.2 * k, "excess": fc}}
    path = tmp_path / "kr15_stribeck.yaml"
    path.write_text(yaml.safe_dump(doc))
    robot = load_model(path)
    return robot, build_regressor(robot)


def test_sliding_friction_is_the_regressors(tmp_path: Path) -> None:
    robot, reg = _kr15(tmp_path)
    params = reg.nominal.copy()
    friction = Coulomb.of(reg, params)
    dry = np.array([_kind(n) in ("Fc", "Fst") for n in reg.names])
    assert np.all(friction.rest[dry] == 0)
    q = np.mean(np.array(robot.sampling_bounds()[0]), axis=1)[None]
    only = np.where(dry, params, 0.0)
    for ratio in (0.2, 1.0, 3.0, -0.5, -2.0):
        v = ratio * friction.speed
        expected = np.diag(reg.torques(np.repeat(q, reg.dof, 0), np.diag(v), np.zeros((reg.dof, reg.dof)), only))
        np.testing.assert_allclose(friction.torque(np.sign(v), v), expected, rtol=1e-12)
    up, down = friction.static
    np.testing.assert_allclose(up, 2 * friction.up)
    np.testing.assert_allclose(down, 2 * friction.down)


@pytest.mark.parametrize("load", [1.5, 2.5])
def test_static_level_is_coulomb_plus_excess(tmp_path: Path, load: float) -> None:
    """An offset torque of ``load`` times each joint's Coulomb level on a KR15 held at rest by
    its PD loop: below ``Fs = 2 Fc`` it sticks, above it breaks away."""
    robot, reg = _kr15(tmp_path)
    params = reg.nominal.copy()
    levels = {c.joint: params[i] for i, c in enumerate(reg.columns) if _kind(c.name) == "Fc"}
    for i, c in enumerate(reg.columns):
        if _kind(c.name) == "Fo":
            params[i] = load * levels[c.joint]
    home = np.mean(np.array(robot.sampling_bounds()[0]), axis=1)
    ctl = default_controller(reg, params, home, friction_feedforward=False)

    def rest(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.tile(home, (len(t), 1)), np.zeros((len(t), reg.dof)), np.zeros((len(t), reg.dof))

    t, q, dq, tau = simulate(reg, params, rest, 0.3, 1000.0, np.random.default_rng(0), controller=ctl)
    if load < 2:
        assert np.all(dq == 0), np.abs(dq).max()
        assert np.all(q == home)
    else:
        assert np.all(np.abs(q - home).max(axis=0) > 0)
