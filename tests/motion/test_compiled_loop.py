"""The closed loop integrated in generated C (``ident.motion.compiled_loop``) against its Python steps.

* On the KR15 with Coulomb, Stribeck and offset friction (joints that stick, break away and
  reverse) and a 20 Hz controller, the C driver and ``ClosedLoop.step`` alone give the same
  log: the same samples at rest, and positions, velocities and torques equal up to the round-off
  of the two dense solvers (C's LU against LAPACK's, ~1e-16 relative per solve, carried through
  a stable loop) and of the cut steps' stages (C interpolates the reference between samples by
  quintic Hermite, whose error on this 0.5 Hz multisine is below 1e-17 rad at 500 Hz, and forms
  their feedforward as ``M r̈ + h``); bounds 1e-9 rad, 1e-7 rad/s and 1e-9 of the torques' size,
  two to four orders above what the two differ by, well below any physical effect. A tree's
  reversal steps run in C too: none is handed back, while the Python path cuts steps.
* The mass matrix and bias of :func:`dynamics_function` are the regressor's
  (``M e_i = τ(q, 0, e_i) − τ(q, 0, 0)``, ``h = τ(q, dq, 0)``) at random states.
* Closed chains (the five-bar, the Delta) with the same friction and controller: the C kernels
  (passive positions by Newton from the configuration solved at each step's start, then ``G``,
  the free acceleration, ``M`` and ``h``) and the Python steps give the same log, and leave the
  same solved configuration. The bound comes from the closure tolerance: each path's passive
  positions close the loops to ``CLOSURE_TOL``, so the two may differ by ``CLOSURE_TOL / σ_min(J_p)``
  at a stage; ``M`` and ``h`` change by that over a length of the mechanism (its shortest link, 0.2 m
  on the five-bar, the Delta's 0.05 m platform radius), plus the dense solves' round-off
  (1e3 ε); an acceleration error of that share of the largest acceleration, carried through T
  seconds of a stable loop, moves velocities by at most ``T·a·ε`` and positions by ``T²·a·ε/2``.
  The reversal steps handed back to Python run on the C kernels (Python's own ``_dynamics`` is
  never called).
* The closed chain's ``[τ; ∂τ/∂q̈]`` function gives the regressor's ``M`` and ``h``
  (:func:`~ident.motion.stick_slip.mass_and_bias`) at solved states along a motion.
* A five-bar started at its fold (both elbows at one point, where the tip is undetermined) fails
  with the Python path's ``LoopError`` message; the C driver names the sample it fails at.
* An uncontrolled five-bar swings down into its lower fold, where the velocities blow up: the C
  driver stops with a ``LoopError`` "diverged" within a few MB of memory (the Python path asks
  the continuation for a path of 1e10 points there).
* Without a compiler (``CC`` pointing nowhere) the loop, a tree's or a closed chain's, runs in Python
  with a ``CompilerWarning``.
"""

from __future__ import annotations

import re
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from ident import build_regressor, load_model
from ident.dynamics.closure import CLOSURE_TOL, CONTINUATION_STEP, LoopError
from ident.dynamics.regressor import column_kind
from ident.errors import CompilerWarning
from ident.motion import compiled_loop
from ident.motion.compiled_chain import chain_dynamics_function
from ident.motion.simulate import default_controller, reachable_multisine
from ident.motion.stick_slip import ClosedLoop, Controller, mass_and_bias
from ident.motion.trajectory import Multisine

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"
DELTA = ROOT / "datasets" / "delta" / "model.yaml"
#: Per closed chain: the model, and the length (m) over which its dynamics change by their own size.
CHAINS = {"five-bar": (FIVE_BAR, 0.2), "delta": (DELTA, 0.05)}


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


def _run(reg, params, traj, ctl, monkeypatch, compiled: bool, t=np.arange(5001) / 500.0, loop_out=None):
    """The log (default 10 s at 500 Hz), and how many steps ``ClosedLoop.step`` took; compiled,
    Python's own dynamics must not be evaluated. ``loop_out`` (a list) receives the loop."""
    steps = []
    original = ClosedLoop.step
    monkeypatch.setattr(ClosedLoop, "step", lambda self, k, x, v: (steps.append(k), original(self, k, x, v))[1])
    if compiled:
        monkeypatch.setattr(ClosedLoop, "_dynamics", lambda *_: pytest.fail("Python dynamics in a compiled loop"))
    else:
        monkeypatch.setattr(compiled_loop, "compiled_loop", lambda regressor: None)
    loop = ClosedLoop(reg, params, t, traj.evaluate, ctl)
    out = compiled_loop.integrate(loop)
    monkeypatch.undo()
    if loop_out is not None:
        loop_out.append(loop)
    return out, len(steps)


def test_compiled_equals_python(kr15, monkeypatch) -> None:
    reg, params, traj, ctl = kr15
    assert compiled_loop.compiled_loop(reg) is not None
    (q, dq, tau), handed_back = _run(reg, params, traj, ctl, monkeypatch, compiled=True)
    cuts = []
    original = ClosedLoop.stages_at
    monkeypatch.setattr(ClosedLoop, "stages_at", lambda self, times: (cuts.append(times), original(self, times))[1])
    (qp, dqp, taup), python_steps = _run(reg, params, traj, ctl, monkeypatch, compiled=False)
    assert python_steps == len(q) - 1
    assert handed_back == 0 and len(cuts) > 10  # the reversals the Python path cuts at, C handled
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


def test_without_a_compiler_a_closed_chain_runs_in_python(five_bar, monkeypatch, tmp_path) -> None:
    reg, _ = five_bar
    home = reg.loops.home[list(reg.loops.actuated)]
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("IDENT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled_loop, "_DRIVERS", {})
    loop = ClosedLoop(reg, reg.nominal, np.arange(21) / 1000.0, _rest(reg, home), default_controller(reg, reg.nominal, home))
    with pytest.warns(CompilerWarning, match="integrated in Python"):
        q, _, _ = compiled_loop.integrate(loop)
    assert loop.kernels is None and np.all(np.isfinite(q))


def _friction(reg, offset: float) -> np.ndarray:
    """The nominal parameters with the actuated joints' Stribeck excess half their Coulomb level and
    an offset ``offset`` times it."""
    out = reg.nominal.copy()
    level = {c.joint: out[i] for i, c in enumerate(reg.columns) if column_kind(c.name) == "Fc"}
    for i, c in enumerate(reg.columns):
        if c.joint in reg.joint_names and column_kind(c.name) in ("Fst", "Fo"):
            out[i] = (0.5 if column_kind(c.name) == "Fst" else offset) * level[c.joint]
    return out


@pytest.fixture(scope="module", params=list(CHAINS))
def chain(request):
    """A closed chain with the KR15's friction (the offset unknown to the feedforward), a reachable
    multisine, a 20 Hz controller, and its length scale."""
    path, length = CHAINS[request.param]
    robot = load_model(path, frozenset({"viscous", "coulomb", "offset", "stribeck"}))
    reg = build_regressor(robot)
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, np.random.default_rng(3))
    traj = reachable_multisine(traj, reg.loops)
    ctl = default_controller(reg, _friction(reg, 0.0), traj.evaluate(np.zeros(1))[0][0], bandwidth_hz=20.0)
    return reg, _friction(reg, 0.8), traj, ctl, length


def test_closed_chain_compiled_equals_python(chain, monkeypatch) -> None:
    reg, params, traj, ctl, length = chain
    assert compiled_loop.compiled_loop(reg) is not None
    t = np.arange(2001) / 1000.0
    loops_c, loops_p = [], []
    (q, dq, tau), handed_back = _run(reg, params, traj, ctl, monkeypatch, True, t, loops_c)
    (qp, dqp, taup), python_steps = _run(reg, params, traj, ctl, monkeypatch, False, t, loops_p)
    assert python_steps == len(q) - 1
    assert 0 < handed_back < python_steps / 10, handed_back
    assert (dqp == 0).sum() > 0
    np.testing.assert_array_equal(dq == 0, dqp == 0)
    # the bound of the module docstring
    coordinates = reg.coordinates(qp)
    _, jp = reg.loops.newton(coordinates)
    sigma = np.linalg.svd(jp, compute_uv=False)[:, -1].min()
    eps = CLOSURE_TOL / sigma / length + 1e3 * np.finfo(float).eps
    accel = np.abs(np.diff(dqp, axis=0)).max() / (t[1] - t[0])
    duration = t[-1]
    bound_dq, bound_q = duration * accel * eps, duration**2 * accel * eps / 2
    np.testing.assert_allclose(q, qp, rtol=0, atol=bound_q)
    np.testing.assert_allclose(dq, dqp, rtol=0, atol=bound_dq)
    np.testing.assert_allclose(tau, taup, rtol=0, atol=np.max(ctl.kp * bound_q + ctl.kd * bound_dq))
    g = reg.loops.motion(loops_p[0].solved[None], np.zeros((1, reg.dof)), np.zeros((1, reg.dof)))[0][0]
    np.testing.assert_allclose(loops_c[0].solved, loops_p[0].solved, rtol=0,
                               atol=np.abs(g).max() * bound_q + 2 * CLOSURE_TOL / sigma)


def test_chain_dynamics_function_is_the_regressors(chain) -> None:
    reg, params, traj, _, _ = chain
    function = chain_dynamics_function(reg)
    rng = np.random.default_rng(1)
    coordinates = reg.coordinates(traj.evaluate(np.linspace(0.0, 2.0, 7))[0])
    velocities = rng.uniform(-1, 1, (len(coordinates), reg.dof))
    g, dq_free, ddq_free = reg.loops.motion(coordinates, velocities, np.zeros_like(velocities))
    for qf, gk, dqf, ddqf, v in zip(coordinates, g, dq_free, ddq_free, velocities):
        out = np.asarray(function(qf, gk.T.ravel(), dqf, ddqf, params)).ravel()
        mass, bias = mass_and_bias(reg, params, qf, v)
        scale = np.abs(mass).max() + np.abs(bias).max()
        np.testing.assert_allclose(out[reg.dof:].reshape(-1, reg.dof).T @ gk, mass, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(out[: reg.dof], bias, rtol=0, atol=1e-12 * scale)


@pytest.fixture(scope="module")
def five_bar():
    reg = build_regressor(load_model(FIVE_BAR))
    y = np.sqrt(0.2**2 - 0.075**2)  # the cranks' circles (0.2 m, 0.15 m apart) meet at x = 0.075 m
    fold = np.array([np.arctan2(y, 0.075), np.arctan2(y, -0.075)])
    return reg, fold


def _rest(reg, q):
    return lambda t: (np.tile(q, (len(t), 1)), np.zeros((len(t), reg.dof)), np.zeros((len(t), reg.dof)))


def test_a_loop_that_does_not_close_raises_pythons_error(five_bar, monkeypatch) -> None:
    """Held at rest next to the fold, started at the fold: the step's first solve fails in both paths."""
    reg, fold = five_bar
    near = fold + np.array([0.03, -0.03])  # within a continuation step of the fold
    ctl = default_controller(reg, reg.nominal, near)
    t = np.arange(101) / 1000.0
    messages = []
    for compiled in (True, False):
        if not compiled:
            monkeypatch.setattr(compiled_loop, "compiled_loop", lambda regressor: None)
        loop = ClosedLoop(reg, reg.nominal, t, _rest(reg, near), ctl)
        with pytest.raises(LoopError) as err:
            compiled_loop.integrate(loop, start=fold)
        messages.append(str(err.value))
    monkeypatch.undo()
    assert messages[0] == messages[1] and messages[0].startswith("sample 0: loop 'tip' does not close"), messages
    assert "\n" not in messages[0]
    loop = ClosedLoop(reg, reg.nominal, t, _rest(reg, near), ctl)
    kernels = compiled_loop.compiled_loop(reg).kernels(loop)
    logs = [np.empty((len(t), reg.dof)) for _ in range(3)]
    with pytest.raises(LoopError) as err:  # from a later sample, the driver names it
        kernels.run(37, fold.copy(), np.zeros(reg.dof), *logs)
    assert str(err.value) == messages[1].replace("sample 0:", "sample 37:", 1)


def test_a_diverging_chain_stops_in_bounded_memory(five_bar) -> None:
    """No torque at all: the five-bar swings down under gravity into its lower fold (both elbows
    at the cranks' circles' lower intersection, reached after about 0.74 s)."""
    reg, _ = five_bar
    home = reg.loops.home[list(reg.loops.actuated)]
    idle = Controller(np.zeros(reg.dof), np.zeros(reg.dof), np.zeros(len(reg.columns)))
    loop = ClosedLoop(reg, reg.nominal, np.arange(3001) / 1000.0, _rest(reg, home), idle)
    tracemalloc.start()
    try:
        with pytest.raises(LoopError, match=r"^sample \d+: the closed loop diverged") as err:
            compiled_loop.integrate(loop)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6, peak  # the log and the reference are 0.3 MB
    jump = float(re.search(r", ([0-9.e+-]+) rad or m from", str(err.value)).group(1))
    assert jump > CONTINUATION_STEP
    sample = int(re.match(r"sample (\d+)", str(err.value)).group(1))
    assert 0 < sample < 3000
