"""Cross-check of the regressor against pinocchio on the UR5 and the 7-DOF Panda.

What is checked against what
----------------------------
Our side: the model file is read by :func:`ident.load_model` (UR5: the bare URDF; Panda: a
YAML file over a copy of the URDF that locks both finger joints at 0) and differentiated by
:func:`ident.build_regressor` (CasADi Newton–Euler, compiled to C). pinocchio's side:
``pinocchio.buildModelFromUrdf`` (Panda: fingers removed with ``buildReducedModel`` at the
neutral configuration), its own URDF parser, ``rnea`` and ``computeJointTorqueRegressor``.

(a) Nominal parameters: pinocchio's ``model.inertias[i].toDynamicParameters()`` (order ``m,
    mc_x, mc_y, mc_z, Ixx, Ixy, Iyy, Ixz, Iyz, Izz``, inertia about the joint-frame origin) is
    converted *in this module* to Khalil order ``XX XY XZ YY YZ ZZ MX MY MZ M`` and compared
    name by name with ``Regressor.nominal`` (1e-12). This validates our URDF reader (fixed-body
    merging, inertia transport) against pinocchio's.
(b) ``Y @ p`` against ``pinocchio.rnea`` over 1000 random states (q uniform within pinocchio's
    position limits, dq within its velocity limits, ddq in ±10 rad/s²), for the nominal
    parameters and for random physically consistent inertias written into both models;
    max abs error / max abs torque ≤ 1e-9.
(c) Our ``Y`` against ``computeJointTorqueRegressor`` with its columns permuted to our names,
    300 states, 1e-9 relative.
(d) The compiled C evaluator against CasADi's virtual machine (``compile=False``) and against
    the symbolic ``Regressor.function``: the three paths of the one derivation must agree.
(e) Rotor inertia: our ``Y @ p`` with ``Ia`` columns (``rotor_inertia=True``) against
    ``rnea`` with ``model.armature`` set to the same values (DESIGN.md: ``rnea`` adds armature
    ``Ia * ddq``; pinocchio's regressor has no such column, so ``rnea`` is the reference).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ident import build_regressor, load_model
from ident.errors import CompilerWarning
from ident.models.spatial import INERTIAL_NAMES

pin = pytest.importorskip("pinocchio")

N_SAMPLES = 1000
N_REGRESSOR_SAMPLES = 300
#: pinocchio's dynamic-parameter order within one body, mapped to our Khalil names.
PIN_ORDER = ("M", "MX", "MY", "MZ", "XX", "XY", "YY", "XZ", "YZ", "ZZ")


def pin_to_khalil(dynamic_parameters: np.ndarray) -> dict[str, float]:
    """pinocchio ``[m, mc_x, mc_y, mc_z, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` as ``{"XX": .., ..}``.

    Both use the inertia tensor about the body-frame origin, off-diagonal entries being tensor
    elements (``Ixy = -∫xy dm``), and the first moment ``m c``.
    """
    dp = np.asarray(dynamic_parameters, dtype=float)
    assert dp.shape == (10,)
    return dict(zip(PIN_ORDER, dp))


def khalil_vector(dynamic_parameters: np.ndarray) -> np.ndarray:
    """pinocchio dynamic parameters as a Khalil-ordered 10-vector."""
    named = pin_to_khalil(dynamic_parameters)
    return np.array([named[n] for n in INERTIAL_NAMES])


class Case:
    """One robot on both sides: our model and regressor, pinocchio's model, random states."""

    def __init__(self, label, robot, regressor, model, rng):
        self.label = label
        self.robot = robot
        self.regressor = regressor
        self.model = model
        self.data = model.createData()
        self.link_index = {name: k for k, name in enumerate(robot.joint_names, start=1)}
        lo, hi = model.lowerPositionLimit, model.upperPositionLimit
        v = model.velocityLimit
        n, nv = N_SAMPLES, model.nv
        self.q = rng.uniform(lo, hi, (n, nv))
        self.dq = rng.uniform(-v, v, (n, nv))
        self.ddq = rng.uniform(-10.0, 10.0, (n, nv))

    def column(self, name: str) -> int:
        return self.regressor.names.index(name)

    def rigid_params_from_pinocchio(self, model) -> np.ndarray:
        """Our parameter vector (rigid columns) from the inertias of a pinocchio model."""
        p = np.zeros(len(self.regressor.names))
        for i in range(1, model.njoints):
            k = self.link_index[model.names[i]]
            values = khalil_vector(model.inertias[i].toDynamicParameters())
            for base, value in zip(INERTIAL_NAMES, values):
                p[self.column(f"{base}{k}")] = value
        return p

    def rnea(self, model) -> np.ndarray:
        data = model.createData()
        return np.array([pin.rnea(model, data, q, dq, ddq).copy() for q, dq, ddq in zip(self.q, self.dq, self.ddq)])


def _random_inertias(model, rng: np.random.Generator):
    """Copy of ``model`` with random, physically consistent inertias on every body."""
    out = model.copy()
    for i in range(1, out.njoints):
        principal = rng.uniform(0.01, 0.1, 2)
        moments = np.array([principal[0], principal[1], rng.uniform(abs(principal[0] - principal[1]), principal.sum())])
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        inertia_com = q @ np.diag(moments) @ q.T
        out.inertias[i] = pin.Inertia(rng.uniform(0.5, 5.0), rng.uniform(-0.2, 0.2, 3), inertia_com)
    return out


@pytest.fixture(scope="module", params=["ur5", "panda"])
def case(request, ur5_urdf, panda_yaml_session, pin_ur5, pin_panda):
    rng = np.random.default_rng(20240611 + request.param_index)
    if request.param == "ur5":
        robot, model = load_model(ur5_urdf, friction=frozenset(), rotor_inertia=False), pin_ur5
    else:
        robot, model = load_model(panda_yaml_session, friction=frozenset(), rotor_inertia=False), pin_panda
    return Case(request.param, robot, build_regressor(robot), model, rng)


def test_joint_sets_agree(case):
    """Same moving joints in the same order, same position limits (so states are comparable)."""
    assert case.robot.actuated_names == tuple(case.model.names[1:])
    assert case.model.nq == case.model.nv == case.regressor.dof
    assert len(case.regressor.names) == 10 * case.regressor.dof  # rigid columns only
    ours = np.array([j.limits.position for j in case.robot.joints])
    np.testing.assert_allclose(ours[:, 0], case.model.lowerPositionLimit, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours[:, 1], case.model.upperPositionLimit, rtol=0, atol=1e-12)


def test_nominal_parameters_match_pinocchio(case):
    """(a) Regressor.nominal equals pinocchio's inertias converted to Khalil order, by name."""
    nominal = dict(zip(case.regressor.names, case.regressor.nominal))
    checked = 0
    for i in range(1, case.model.njoints):
        k = case.link_index[case.model.names[i]]
        for base, value in pin_to_khalil(case.model.inertias[i].toDynamicParameters()).items():
            ours = nominal[f"{base}{k}"]
            assert ours == pytest.approx(value, rel=1e-12, abs=1e-12), f"{case.label} {base}{k}: ours {ours!r}, pinocchio {value!r}"
            checked += 1
    assert checked == len(nominal)
    # a conversion that confused the order would still pass on all-zero data: make sure it is not
    assert np.count_nonzero(case.regressor.nominal) > 3 * case.regressor.dof


def _relative_error(ours: np.ndarray, reference: np.ndarray) -> float:
    return float(np.max(np.abs(ours - reference)) / np.max(np.abs(reference)))


def test_torques_match_rnea_nominal(case):
    """(b) Y @ p_nominal equals pinocchio.rnea with the URDF inertias."""
    tau_ref = case.rnea(case.model)
    tau = case.regressor.torques(case.q, case.dq, case.ddq, case.regressor.nominal)
    assert tau.shape == (N_SAMPLES, case.model.nv)
    assert np.max(np.abs(tau_ref)) > 1.0  # non-trivial torques
    assert _relative_error(tau, tau_ref) <= 1e-9


def test_torques_match_rnea_random_inertias(case):
    """(b) Same with random physically consistent inertias written into both models."""
    rng = np.random.default_rng(7 + len(case.label))
    model = _random_inertias(case.model, rng)
    p = case.rigid_params_from_pinocchio(model)
    assert np.count_nonzero(p) == len(p)  # every column is exercised
    tau = case.regressor(case.q, case.dq, case.ddq) @ p
    assert _relative_error(tau, case.rnea(model)) <= 1e-9


def test_regressor_matches_pinocchio_regressor(case):
    """(c) Our Y equals computeJointTorqueRegressor after the column permutation."""
    n = N_REGRESSOR_SAMPLES
    nv = case.model.nv
    # pinocchio column of each of our columns, found by name
    perm = np.empty(10 * nv, dtype=int)
    for i in range(1, case.model.njoints):
        k = case.link_index[case.model.names[i]]
        for offset, base in enumerate(PIN_ORDER):
            perm[case.column(f"{base}{k}")] = 10 * (i - 1) + offset
    assert sorted(perm) == list(range(10 * nv))
    reference = np.array(
        [pin.computeJointTorqueRegressor(case.model, case.data, q, dq, ddq).copy()
         for q, dq, ddq in zip(case.q[:n], case.dq[:n], case.ddq[:n])]
    )[:, :, perm]
    ours = case.regressor(case.q[:n], case.dq[:n], case.ddq[:n])
    assert ours.shape == reference.shape == (n, nv, 10 * nv)
    scale = np.max(np.abs(reference), axis=(0, 1))  # per column
    # columns that do not act (link 1 rotating about the vertical) are zero on both sides
    assert np.count_nonzero(scale) > 0.8 * scale.size
    err = np.max(np.abs(ours - reference), axis=(0, 1)) / np.where(scale > 0, scale, scale.max())
    worst = int(np.argmax(err))
    assert err[worst] <= 1e-9, f"{case.label}: column {case.regressor.names[worst]} differs by {err[worst]:.2e} relative"


def test_compiled_and_vm_paths_agree(case):
    """(d) Compiled C, CasADi VM (compile=False) and the symbolic Function give the same Y."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        compiled = build_regressor(case.robot, compile=True)
    if any(issubclass(w.category, CompilerWarning) for w in caught):
        pytest.skip("no working C compiler: the compiled path is the VM path")
    vm = build_regressor(case.robot, compile=False)
    assert vm.names == compiled.names
    y_c = compiled(case.q, case.dq, case.ddq)
    y_vm = vm(case.q, case.dq, case.ddq)
    scale = np.max(np.abs(y_vm))
    assert np.max(np.abs(y_c - y_vm)) <= 1e-12 * scale
    for s in (0, 17, N_SAMPLES - 1):
        y_sym = np.array(compiled.function(case.q[s], case.dq[s], case.ddq[s]))
        np.testing.assert_allclose(y_c[s], y_sym, rtol=0, atol=1e-12 * scale)
    # single-sample call returns (dof, p) and agrees with the batch
    np.testing.assert_array_equal(compiled(case.q[3], case.dq[3], case.ddq[3]), y_c[3])


def test_rotor_inertia_matches_rnea_armature(case, ur5_urdf, panda_yaml_session):
    """(e) Ia columns: Y @ p with rotor inertia equals rnea with model.armature."""
    source = ur5_urdf if case.label == "ur5" else panda_yaml_session
    robot = load_model(source, friction=frozenset(), rotor_inertia=True)
    regressor = build_regressor(robot)
    ia_names = [f"Ia{k}" for k in range(1, robot.dof + 1)]
    assert [n for n in regressor.names if n.startswith("Ia")] == ia_names
    rng = np.random.default_rng(99 + len(case.label))
    armature = rng.uniform(0.05, 2.0, robot.dof)
    p = regressor.nominal.copy()
    for name, value in zip(ia_names, armature):
        p[regressor.names.index(name)] = value
    model = case.model.copy()
    model.armature = armature
    tau_ref = case.rnea(model)
    tau = regressor.torques(case.q, case.dq, case.ddq, p)
    assert _relative_error(tau, tau_ref) <= 1e-9
    # and the armature contribution is really present (the check is not vacuous)
    tau_no_armature = case.rnea(case.model)
    assert np.max(np.abs(tau_ref - tau_no_armature)) > 1.0
    np.testing.assert_allclose(tau_ref - tau_no_armature, case.ddq * armature, rtol=0, atol=1e-9 * np.max(np.abs(tau_ref)))
