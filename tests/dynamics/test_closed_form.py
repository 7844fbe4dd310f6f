"""The regressor against closed-form models derived by hand (Lagrange), on small MDH robots.

What is checked against what
----------------------------
Each model is written as a YAML model file (MDH table) in ``tmp_path`` and read with
:func:`ident.load_model`; ``Y @ p`` from :func:`ident.build_regressor` is compared with
torques written out in this module:

* **Planar 2R arm** (both axes along z, joint 2 at ``d = l1`` along x1, gravity ``[0, -9.81,
  0]`` in the plane of motion) against the textbook model ``M(q) ddq + C(q, dq) dq + g(q)``
  (Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control*, sec. 7.4.2) in link masses
  ``m_i``, COM distances ``l_ci`` along the links and COM inertias ``I_i``, for random
  parameters and states, 1e-10. The parameters that cannot act in planar motion (XX, XY, XZ,
  YY, YZ, MZ) are given random values and must not change the torques. A second version with
  COMs off the link lines checks the MY columns (the same Lagrangian written in the
  barycentric parameters ZZ, MX, MY, M about the joint origins).
* **Drive, friction and spring columns** by hand: ``Ia*ddq``, ``Fv*dq``, ``Fc*sign(dq)``,
  ``Fcp*[dq>0] - Fcn*[dq<0]``, ``Fo``, ``K*(q - rest)``, including ``dq = 0`` exactly, and
  their nominal values from the file (``motor_inertia`` reflected as ``R² Jm``).
* **Prismatic joints**: a vertical 1-DOF slider, ``f = m (ddq + g)``, whatever the other
  parameters and the horizontal gravity components; and a horizontal RP (polar) arm whose
  Lagrangian gives ``tau1 = (ZZ1 + YY2 + M2 q2² + 2 MZ2 q2) ddq1 + 2 (M2 q2 + MZ2) dq1 dq2 - MX2
  ddq2`` and ``f2 = M2 ddq2 - MX2 ddq1 - (M2 q2 + MZ2) dq1²``.
* **Coupled (passive) joint**: a planar 3R chain whose third joint is ``coupled: {to: {j2:
  -1.0}, offset: 0.3}``. The projected regressor must equal ``G^T Y_full(G q + c, G dq, G ddq)``
  with ``Y_full`` from the same chain without the coupling and ``G``, ``c`` applied by hand; and
  its torques must equal Lagrange's equations of the constrained chain, built here from its
  kinetic and potential energy in the actuated coordinates (mass matrix by polarisation of the
  exactly quadratic kinetic energy, its derivatives and the gravity torque by central finite
  differences).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from ident import build_regressor, load_model

G0 = 9.81


def write_model(tmp_path: Path, name: str, joints: list[dict], gravity=(0.0, -G0, 0.0)) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"name": name, "gravity": list(gravity), "joints": joints}, sort_keys=False))
    return path


def column_index(regressor, name: str) -> int:
    return regressor.names.index(name)


def random_states(rng: np.random.Generator, n: int, dof: int, q_range: float = np.pi):
    return rng.uniform(-q_range, q_range, (n, dof)), rng.uniform(-3, 3, (n, dof)), rng.uniform(-10, 10, (n, dof))


# -- planar 2R --------------------------------------------------------------------------------
L1 = 0.7


@pytest.fixture
def planar_2r(tmp_path):
    joints = [
        {"name": "j1", "antecedent": "base", "type": "revolute", "alpha": 0.0, "d": 0.0, "theta": 0.0, "r": 0.0},
        {"name": "j2", "antecedent": "j1", "type": "revolute", "alpha": 0.0, "d": L1, "theta": 0.0, "r": 0.0},
    ]
    robot = load_model(write_model(tmp_path, "planar2r", joints))
    return robot, build_regressor(robot)


def spong_2r(q, dq, ddq, m1, lc1, i1, m2, lc2, i2, l1=L1, g=G0):
    """Textbook planar 2R: ``M ddq + C dq + g`` with gravity along -y of the plane."""
    q1, q2 = q.T
    dq1, dq2 = dq.T
    c2, s2 = np.cos(q2), np.sin(q2)
    m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i1 + i2
    m12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
    m22 = m2 * lc2**2 + i2
    h = -m2 * l1 * lc2 * s2
    g1 = (m1 * lc1 + m2 * l1) * g * np.cos(q1) + m2 * lc2 * g * np.cos(q1 + q2)
    g2 = m2 * lc2 * g * np.cos(q1 + q2)
    tau1 = m11 * ddq[:, 0] + m12 * ddq[:, 1] + h * dq2 * dq1 + h * (dq1 + dq2) * dq2 + g1
    tau2 = m12 * ddq[:, 0] + m22 * ddq[:, 1] - h * dq1**2 + g2
    return np.column_stack([tau1, tau2])


def barycentric_2r(q, dq, ddq, zz1, mx1, my1, zz2, mx2, my2, m2, l1=L1, g=G0):
    """Same arm in parameters about the joint origins (first moments off the link lines)."""
    q1, q2 = q.T
    dq1, dq2 = dq.T
    c2, s2 = np.cos(q2), np.sin(q2)
    a = l1 * (mx2 * c2 - my2 * s2)
    da = -l1 * (mx2 * s2 + my2 * c2)
    m11 = zz1 + m2 * l1**2 + zz2 + 2 * a
    m12 = zz2 + a
    m22 = zz2
    c1, s1, c12, s12 = np.cos(q1), np.sin(q1), np.cos(q1 + q2), np.sin(q1 + q2)
    g2 = g * (mx2 * c12 - my2 * s12)
    g1 = g * (mx1 * c1 - my1 * s1 + m2 * l1 * c1) + g2
    tau1 = m11 * ddq[:, 0] + m12 * ddq[:, 1] + 2 * da * dq1 * dq2 + da * dq2**2 + g1
    tau2 = m12 * ddq[:, 0] + m22 * ddq[:, 1] - da * dq1**2 + g2
    return np.column_stack([tau1, tau2])


def _assert_close(tau, reference, rtol=1e-10):
    scale = max(1.0, float(np.max(np.abs(reference))))
    err = float(np.max(np.abs(tau - reference)))
    assert err <= rtol * scale, f"max abs error {err:.3e} (scale {scale:.3g})"


def test_planar_2r_matches_textbook_model(planar_2r):
    robot, regressor = planar_2r
    assert regressor.names[:10] == ("XX1", "XY1", "XZ1", "YY1", "YZ1", "ZZ1", "MX1", "MY1", "MZ1", "M1")
    rng = np.random.default_rng(2024)
    q, dq, ddq = random_states(rng, 400, 2)
    y = regressor(q, dq, ddq)
    for _ in range(10):
        m1, m2 = rng.uniform(0.5, 10.0, 2)
        lc1, lc2 = rng.uniform(0.05, 0.6, 2)
        i1, i2 = rng.uniform(0.01, 0.5, 2)
        p = rng.normal(size=len(regressor.names))  # XX XY XZ YY YZ MZ random: no effect in the plane
        for k, (m, lc, i) in enumerate([(m1, lc1, i1), (m2, lc2, i2)], start=1):
            p[column_index(regressor, f"ZZ{k}")] = i + m * lc**2  # parallel-axis theorem
            p[column_index(regressor, f"MX{k}")] = m * lc
            p[column_index(regressor, f"MY{k}")] = 0.0
            p[column_index(regressor, f"M{k}")] = m
        _assert_close(y @ p, spong_2r(q, dq, ddq, m1, lc1, i1, m2, lc2, i2))


def test_planar_2r_first_moments_off_the_link(planar_2r):
    robot, regressor = planar_2r
    rng = np.random.default_rng(7)
    q, dq, ddq = random_states(rng, 400, 2)
    y = regressor(q, dq, ddq)
    for _ in range(10):
        p = rng.normal(size=len(regressor.names))
        get = {n: p[column_index(regressor, n)] for n in ("ZZ1", "MX1", "MY1", "ZZ2", "MX2", "MY2", "M2")}
        reference = barycentric_2r(q, dq, ddq, get["ZZ1"], get["MX1"], get["MY1"], get["ZZ2"], get["MX2"], get["MY2"], get["M2"])
        _assert_close(y @ p, reference)
    # M1 and the out-of-plane parameters have no column at all
    silent = [f"{n}{k}" for k in (1, 2) for n in ("XX", "XY", "XZ", "YY", "YZ", "MZ")] + ["M1"]
    for name in silent:
        assert np.max(np.abs(y[:, :, column_index(regressor, name)])) < 1e-12, name


def test_planar_2r_nominal_from_mass_com_inertia(tmp_path):
    """``inertia: {mass, com, inertia_com}`` gives the textbook torques with those values."""
    m1, lc1, i1, m2, lc2, i2 = 3.0, 0.31, 0.12, 1.7, 0.22, 0.05
    joints = [
        {"name": "j1", "theta": 0.0, "r": 0.0, "alpha": 0.0, "d": 0.0, "inertia": {"mass": m1, "com": [lc1, 0, 0], "inertia_com": [0.2, 0, 0, 0.3, 0, i1]}},
        {"name": "j2", "theta": 0.0, "r": 0.0, "alpha": 0.0, "d": L1, "inertia": {"mass": m2, "com": [lc2, 0, 0], "inertia_com": [0.1, 0, 0, 0.2, 0, i2]}},
    ]
    robot = load_model(write_model(tmp_path, "planar2r_nominal", joints))
    regressor = build_regressor(robot)
    q, dq, ddq = random_states(np.random.default_rng(3), 200, 2)
    _assert_close(regressor.torques(q, dq, ddq, regressor.nominal), spong_2r(q, dq, ddq, m1, lc1, i1, m2, lc2, i2))


# -- drive, friction, spring columns ----------------------------------------------------------
@pytest.fixture
def planar_2r_drive(tmp_path):
    joints = [
        {"name": "j1", "theta": 0.0, "r": 0.0, "alpha": 0.0, "d": 0.0,
         "friction": {"viscous": 0.3, "coulomb": 0.5, "offset": 0.1},
         "drive": {"rotor_inertia": 0.02},
         "spring": {"stiffness": 5.0, "rest": 0.2}},
        {"name": "j2", "theta": 0.0, "r": 0.0, "alpha": 0.0, "d": L1,
         "friction": {"coulomb_positive": 0.4, "coulomb_negative": 0.6},
         "drive": {"gear_ratio": 10.0, "motor_inertia": 0.001}},
    ]
    robot = load_model(write_model(tmp_path, "planar2r_drive", joints))
    return robot, build_regressor(robot)


def test_drive_friction_spring_columns(planar_2r_drive):
    robot, regressor = planar_2r_drive
    extra = regressor.names[20:]
    assert extra == ("Ia1", "Fv1", "Fc1", "Fo1", "K1", "Ia2", "Fcp2", "Fcn2")
    rng = np.random.default_rng(11)
    q, dq, ddq = random_states(rng, 300, 2)
    dq[::7, 0] = 0.0  # exactly at rest: sign(0) = 0, no asymmetric Coulomb either
    dq[::5, 1] = 0.0
    y = regressor(q, dq, ddq)
    expected = {
        "Ia1": (ddq[:, 0], 0),
        "Fv1": (dq[:, 0], 0),
        "Fc1": (np.sign(dq[:, 0]), 0),
        "Fo1": (np.ones(len(q)), 0),
        "K1": (q[:, 0] - 0.2, 0),
        "Ia2": (ddq[:, 1], 1),
        "Fcp2": ((dq[:, 1] > 0).astype(float), 1),
        "Fcn2": (-(dq[:, 1] < 0).astype(float), 1),
    }
    for name, (column, row) in expected.items():
        k = column_index(regressor, name)
        np.testing.assert_allclose(y[:, row, k], column, rtol=0, atol=1e-15, err_msg=name)
        np.testing.assert_array_equal(y[:, 1 - row, k], 0.0, err_msg=f"{name} leaks into the other joint")
    assert np.all(y[::7, 0, column_index(regressor, "Fc1")] == 0.0)
    assert np.all(y[::5, 1, column_index(regressor, "Fcp2")] == 0.0)
    assert np.all(y[::5, 1, column_index(regressor, "Fcn2")] == 0.0)


def test_drive_terms_nominal_and_total_torque(planar_2r_drive):
    robot, regressor = planar_2r_drive
    nominal = dict(zip(regressor.names, regressor.nominal))
    assert {k: nominal[k] for k in ("Fv1", "Fc1", "Fo1", "K1", "Fcp2", "Fcn2")} == {
        "Fv1": 0.3, "Fc1": 0.5, "Fo1": 0.1, "K1": 5.0, "Fcp2": 0.4, "Fcn2": 0.6}
    assert nominal["Ia1"] == 0.02
    assert nominal["Ia2"] == pytest.approx(10.0**2 * 0.001, rel=1e-12)  # reflected: R² Jm
    units = dict(zip(regressor.names, regressor.units))
    assert units["Fv1"] == "N·m·s/rad" and units["K1"] == "N·m/rad" and units["Ia1"] == "kg·m²"
    rng = np.random.default_rng(5)
    q, dq, ddq = random_states(rng, 300, 2)
    p = rng.uniform(0.1, 1.0, len(regressor.names))
    pv = dict(zip(regressor.names, p))
    rigid = regressor(q, dq, ddq)[:, :, :20] @ p[:20]
    tau = regressor.torques(q, dq, ddq, p)
    by_hand = np.column_stack([
        pv["Ia1"] * ddq[:, 0] + pv["Fv1"] * dq[:, 0] + pv["Fc1"] * np.sign(dq[:, 0]) + pv["Fo1"] + pv["K1"] * (q[:, 0] - 0.2),
        pv["Ia2"] * ddq[:, 1] + pv["Fcp2"] * (dq[:, 1] > 0) - pv["Fcn2"] * (dq[:, 1] < 0),
    ])
    _assert_close(tau - rigid, by_hand, rtol=1e-12)
    # with rigid parameters from the textbook arm, the full torque is textbook + drive terms
    m1, lc1, i1, m2, lc2, i2 = 2.0, 0.3, 0.1, 1.0, 0.25, 0.04
    for k, (m, lc, i) in enumerate([(m1, lc1, i1), (m2, lc2, i2)], start=1):
        p[10 * (k - 1):10 * k] = 0.0
        p[column_index(regressor, f"ZZ{k}")] = i + m * lc**2
        p[column_index(regressor, f"MX{k}")] = m * lc
        p[column_index(regressor, f"M{k}")] = m
    _assert_close(regressor.torques(q, dq, ddq, p), spong_2r(q, dq, ddq, m1, lc1, i1, m2, lc2, i2) + by_hand)


# -- prismatic --------------------------------------------------------------------------------
@pytest.mark.parametrize("gravity", [(0.0, 0.0, -G0), (1.5, -2.0, -G0)])
def test_vertical_prismatic(tmp_path, gravity):
    joints = [{"name": "slider", "type": "prismatic", "alpha": 0.0, "d": 0.0, "theta": 0.0, "r": 0.0,
               "limits": {"position": [-0.4, 0.4]}, "inertia": {"mass": 2.5, "com": [0.1, 0.2, 0.3]}}]
    robot = load_model(write_model(tmp_path, "slider", joints, gravity=gravity))
    regressor = build_regressor(robot)
    assert robot.joints[0].type == "prismatic"
    rng = np.random.default_rng(1)
    q, dq, ddq = random_states(rng, 200, 1, q_range=0.4)
    y = regressor(q, dq, ddq)
    k_m = column_index(regressor, "M1")
    np.testing.assert_allclose(y[:, 0, k_m], ddq[:, 0] + G0, rtol=1e-14, atol=1e-14)
    others = [k for k in range(len(regressor.names)) if k != k_m]
    assert np.max(np.abs(y[:, 0, others])) == 0.0
    for _ in range(3):
        p = rng.normal(size=len(regressor.names))
        _assert_close(y @ p, p[k_m] * (ddq + G0), rtol=1e-13)
    # nominal: f = m (ddq + g)
    _assert_close(regressor.torques(q, dq, ddq, regressor.nominal), 2.5 * (ddq + G0), rtol=1e-13)


def test_polar_rp_arm(tmp_path):
    joints = [
        {"name": "turn", "theta": 0.0, "r": 0.0, "type": "revolute", "alpha": 0.0, "d": 0.0},
        {"name": "reach", "theta": 0.0, "r": 0.0, "type": "prismatic", "alpha": "pi/2", "d": 0.0, "limits": {"position": [0.2, 1.2]}},
    ]
    robot = load_model(write_model(tmp_path, "polar", joints, gravity=(0.0, 0.0, -G0)))
    regressor = build_regressor(robot)
    rng = np.random.default_rng(8)
    n = 300
    q = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(0.2, 1.2, n)])
    dq, ddq = rng.uniform(-3, 3, (n, 2)), rng.uniform(-10, 10, (n, 2))
    y = regressor(q, dq, ddq)
    for _ in range(5):
        p = rng.normal(size=len(regressor.names))
        v = {name: p[column_index(regressor, name)] for name in ("ZZ1", "YY2", "MX2", "MZ2", "M2")}
        q2, dq1, dq2 = q[:, 1], dq[:, 0], dq[:, 1]
        inertia = v["ZZ1"] + v["YY2"] + v["M2"] * q2**2 + 2 * v["MZ2"] * q2
        tau1 = inertia * ddq[:, 0] + 2 * (v["M2"] * q2 + v["MZ2"]) * dq1 * dq2 - v["MX2"] * ddq[:, 1]
        f2 = v["M2"] * ddq[:, 1] - v["MX2"] * ddq[:, 0] - (v["M2"] * q2 + v["MZ2"]) * dq1**2
        _assert_close(y @ p, np.column_stack([tau1, f2]))


# -- coupled (passive) joint --------------------------------------------------------------------
LENGTHS = (0.0, 0.6, 0.45)  # d of j1, j2, j3 along the previous x axis
COUPLING_OFFSET = 0.3


def _chain(coupled: bool) -> list[dict]:
    joints = [{"name": f"j{k + 1}", "alpha": 0.0, "d": d, "theta": 0.0, "r": 0.0} for k, d in enumerate(LENGTHS)]
    if coupled:
        joints[2]["coupled"] = {"to": {"j2": -1.0}, "offset": COUPLING_OFFSET}
    return joints


@pytest.fixture
def coupled_chain(tmp_path):
    coupled = load_model(write_model(tmp_path, "coupled", _chain(True)))
    free = load_model(write_model(tmp_path, "free", _chain(False)))
    return coupled, build_regressor(coupled), free, build_regressor(free)


def test_coupling_matrix(coupled_chain):
    coupled, regressor, _, _ = coupled_chain
    g, c = coupled.coupling_matrix
    np.testing.assert_array_equal(g, [[1, 0], [0, 1], [0, -1]])
    np.testing.assert_array_equal(c, [0, 0, COUPLING_OFFSET])
    assert coupled.actuated_names == regressor.joint_names == ("j1", "j2")
    assert len(regressor.names) == 30  # the passive link keeps its ten parameters


def test_coupled_regressor_is_projected_full_regressor(coupled_chain):
    coupled, regressor, free, free_regressor = coupled_chain
    assert free_regressor.names == regressor.names
    g = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])  # by hand, not from the library
    c = np.array([0.0, 0.0, COUPLING_OFFSET])
    rng = np.random.default_rng(17)
    q, dq, ddq = random_states(rng, 300, 2)
    y = regressor(q, dq, ddq)
    y_full = free_regressor(q @ g.T + c, dq @ g.T, ddq @ g.T)
    projected = np.einsum("ja,njp->nap", g, y_full)
    assert y.shape == projected.shape == (300, 2, 30)
    np.testing.assert_allclose(y, projected, rtol=0, atol=1e-12 * np.max(np.abs(projected)))
    # the projection matters: dropping the passive row would give a different answer
    assert np.max(np.abs(y - y_full[:, :2, :])) > 1e-3


def _planar_energy(q_full, dq_full, p, lengths=LENGTHS, g=G0):
    """Kinetic and potential energy of a planar chain; ``p`` maps names to parameters."""
    theta, origin, v_origin, omega = 0.0, np.zeros(2), np.zeros(2), 0.0
    kinetic = potential = 0.0
    for k, (d, qk, dqk) in enumerate(zip(lengths, q_full, dq_full), start=1):
        step = d * np.array([np.cos(theta), np.sin(theta)])
        origin = origin + step
        v_origin = v_origin + omega * np.array([-step[1], step[0]])
        theta, omega = theta + qk, omega + dqk
        rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        ms = rot @ np.array([p[f"MX{k}"], p[f"MY{k}"]])
        m = p[f"M{k}"]
        # T = 1/2 m |v_o|² + omega (z × MS) · v_o + 1/2 ZZ omega²
        kinetic += 0.5 * m * v_origin @ v_origin + omega * np.array([-ms[1], ms[0]]) @ v_origin + 0.5 * p[f"ZZ{k}"] * omega**2
        potential += g * (m * origin[1] + ms[1])
    return kinetic, potential


def _lagrange_torques(q, dq, ddq, p, g_mat, c, h=1e-5):
    """Lagrange's equations of the chain in actuated coordinates, q_full = G q + c."""
    n = len(q)

    def kinetic(qa, dqa):
        return _planar_energy(g_mat @ qa + c, g_mat @ dqa, p)[0]

    def potential(qa):
        return _planar_energy(g_mat @ qa + c, np.zeros(len(c)), p)[1]

    def mass(qa):
        e = np.eye(n)
        m = np.empty((n, n))
        for i in range(n):
            m[i, i] = 2 * kinetic(qa, e[i])
            for j in range(i):
                m[i, j] = m[j, i] = kinetic(qa, e[i] + e[j]) - kinetic(qa, e[i]) - kinetic(qa, e[j])
        return m

    dm = [(mass(q + h * e) - mass(q - h * e)) / (2 * h) for e in np.eye(n)]  # dM/dq_k
    m_dot = sum(dm_k * dqk for dm_k, dqk in zip(dm, dq))
    quad = np.array([0.5 * dq @ dm_k @ dq for dm_k in dm])  # ∂T/∂q
    grav = np.array([(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(n)])
    return mass(q) @ ddq + m_dot @ dq - quad + grav


def test_coupled_torques_match_lagrange(coupled_chain):
    coupled, regressor, _, _ = coupled_chain
    rng = np.random.default_rng(23)
    q, dq, ddq = random_states(rng, 40, 2)
    y = regressor(q, dq, ddq)
    g = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    c = np.array([0.0, 0.0, COUPLING_OFFSET])
    for _ in range(3):
        p = rng.uniform(-1.0, 1.0, len(regressor.names))
        p[[column_index(regressor, f"M{k}") for k in (1, 2, 3)]] = rng.uniform(0.5, 3.0, 3)
        named = dict(zip(regressor.names, p))
        reference = np.array([_lagrange_torques(q[s], dq[s], ddq[s], named, g, c) for s in range(len(q))])
        _assert_close(y @ p, reference, rtol=1e-8)  # finite differences (h = 1e-5): ~2e-11 seen
