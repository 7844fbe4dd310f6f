"""The closed loop integrated in generated C (``ident.motion.compiled_loop``) against its Python steps.

* On the KR15 with Coulomb, Stribeck and offset friction (joints that stick, break away and
  reverse) and a 20 Hz controller, the C driver and ``ClosedLoop.step`` alone give the same
  log: the same samples at rest, and positions, velocities and torques equal up to the round-off
  of the two dense solvers (C's LU against LAPACK's, ~1e-16 relative per solve, carried through
  a stable loop; bounds 1e-9 rad, 1e-7 rad/s and 1e-9 of the torques' size, four orders above
  what the two differ by, well below any physical effect). Reversal steps are handed back to
  Python, the rest run in C; both happen.
* The mass matrix and bias of :func:`dynamics_function` are the regressor's
  (``M e_i = τ(q, 0, e_i) − τ(q, 0, 0)``, ``h = τ(q, dq, 0)``) at random states.
* Without a compiler (``CC`` pointing nowhere) the loop runs in Python with a ``CompilerWarning``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ident import build_regressor, load_model
from ident.errors import CompilerWarning
from ident.motion import compiled_loop
from ident.motion.simulate import default_controller
from ident.motion.stick_slip import ClosedLoop, mass_and_bias
from ident.motion.trajectory import Multisine

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"


@pytest.fixture(scope="module")
def kr15():
    """KR15 with viscous, Coulomb, Stribeck and offset friction (the offset unknown to the
    feedforward makes joints stick and break away), a multisine and a 20 Hz controller."""
    robot = load_model(KR15, frozenset({"viscous", "coulomb", "offset", "stribeck"}))
    reg = build_regressor(robot)
    params = reg.nominal.copy()
    names = list(reg.names)
    for j in range(1, reg.dof + 1):
        params[names.index(f"Fst{j}")] = 0.5 * params[names.index(f"Fc{j}")]
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, np.random.default_rng(3))
    ctl = default_controller(reg, params, traj.evaluate(np.zeros(1))[0][0], bandwidth_hz=20.0)
    offsets = np.array([names.index(f"Fo{j}") for j in range(1, reg.dof + 1)])
    params[offsets] = 0.8 * params[[names.index(f"Fc{j}") for j in range(1, reg.dof + 1)]]
    return reg, params, traj, ctl


def _run(reg, params, traj, ctl, monkeypatch, compiled: bool):
    """The log of 10 s at 500 Hz, and how many steps ``ClosedLoop.step`` took."""
    steps = []
    original = ClosedLoop.step
    monkeypatch.setattr(ClosedLoop, "step", lambda self, k, x, v: (steps.append(k), original(self, k, x, v))[1])
    if not compiled:
        monkeypatch.setattr(compiled_loop, "compiled_loop", lambda regressor: None)
    loop = ClosedLoop(reg, params, np.arange(5001) / 500.0, traj.evaluate, ctl)
    out = compiled_loop.integrate(loop)
    monkeypatch.undo()
    return out, len(steps)


def test_compiled_equals_python(kr15, monkeypatch) -> None:
    reg, params, traj, ctl = kr15
    assert compiled_loop.compiled_loop(reg) is not None
    (q, dq, tau), handed_back = _run(reg, params, traj, ctl, monkeypatch, compiled=True)
    (qp, dqp, taup), python_steps = _run(reg, params, traj, ctl, monkeypatch, compiled=False)
    assert python_steps == len(q) - 1
    assert 0 < handed_back < python_steps / 10, handed_back  # reversals went to Python, most steps ran in C
    assert (dqp == 0).sum() > 0  # joints stuck
    np.testing.assert_array_equal(dq == 0, dqp == 0)
    np.testing.assert_allclose(q, qp, rtol=0, atol=1e-9)
    np.testing.assert_allclose(dq, dqp, rtol=0, atol=1e-7)
    np.testing.assert_allclose(tau, taup, rtol=0, atol=1e-9 * np.abs(taup).max())


def test_dynamics_function_is_the_regressors(kr15) -> None:
    reg, params, _, _ = kr15
    function = compiled_loop.dynamics_function(reg)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, dq = rng.uniform(-1, 1, reg.dof), rng.uniform(-1, 1, reg.dof)
        out = np.asarray(function(q, dq, params)).ravel()
        mass, bias = mass_and_bias(reg, params, q, dq)
        scale = np.abs(mass).max() + np.abs(bias).max()
        np.testing.assert_allclose(out[: reg.dof**2].reshape(reg.dof, reg.dof).T, mass, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(out[reg.dof**2:], bias, rtol=0, atol=1e-12 * scale)


def test_without_a_compiler_python_runs(kr15, monkeypatch, tmp_path) -> None:
    reg, params, traj, ctl = kr15
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("IDENT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled_loop, "_DRIVERS", {})
    with pytest.warns(CompilerWarning, match="integrated in Python"):
        assert compiled_loop.compiled_loop(reg) is None
