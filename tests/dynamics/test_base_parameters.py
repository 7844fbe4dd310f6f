"""Base parameters: counts, regrouping and readable expressions, cross-checked independently.

What is checked against what
----------------------------
* **Counts** from :func:`ident.base_parameters` (our regressor, QR with column pivoting and a
  greedy readable choice) against the numerical rank of *pinocchio's*
  ``computeJointTorqueRegressor`` stacked over random states, computed here with an SVD of the
  unit-norm columns and a threshold of 1e-8 of the largest singular value, placed in a gap
  that is asserted (last kept singular value ≥ 1e-3, first dropped ≤ 1e-12). Drive and
  friction columns are added on pinocchio's side by hand: rotor inertia ``ddq_j``, viscous
  ``dq_j``, Coulomb ``sign(dq_j)``, offset ``1`` in row ``j``. UR5: rigid 36, + rotor inertia
  40, + viscous/Coulomb 48, + both 52, + offsets 58. Panda (7 DOF, fingers locked): rigid 43,
  which is also the number of inertial coefficients in Table III of Gaz, Cognetti, Oliva,
  Robuffo Giordano & De Luca, "Dynamic identification of the Franka Emika Panda robot with
  retrieval of feasible parameters using penalty-based optimization", IEEE RA-L 4(4), 2019
  (``../shared/realdata/panda_gaz2019/published/gaz2019_table3_base_coefficients.csv``; the
  rows ``fv,j``/``fc,j``/``fo,j`` are friction and are not counted); a few of the published
  regroupings are compared term by term with ours. (DESIGN.md lists 44/49/58/63/70 for the
  Panda; pinocchio's rank and the paper both give 43 for the rigid arm, and 48/57/62/69 follow.)
* **Regrouping**: ``Y_b @ beta`` equals ``Y @ p`` to 1e-9 for random ``p`` at states not used
  in the reduction.
* **Round-off**: copies of the UR5 and Panda URDFs with every ``1.57079632679…`` written
  ``1.5708`` give the same base parameters. On these two robots the 3.7e-6 rad tilt happens to
  leave even the unsnapped rank unchanged, so the module adds a SCARA-like 3R URDF whose second
  axis is made vertical by ``rpy="1.5708 0 0"``: there pinocchio's unsnapped rank at the
  library's tolerance (1e-6) rises from 11 to 13 while ours stays 11.
* **Expressions** (structural facts) and **determinism** under a seeded generator.

UR5 base parameters (rigid model, seed 0), as printed by ``BaseParameters.equations``::

    ZZ1R = ZZ1 + ZZ2 + 0.2717*MY2 + 0.0184552*M2 + ZZ3 + 0.0323*MY3 + 0.000260822*M3 + ZZ4
           + 0.0323*MY4 + 0.000260822*M4 + 0.0119137*M5 + 0.0119137*M6
    XX2R = XX2 - ZZ2 + 0.180625*M3 + 0.180625*M4 + 0.180625*M5 + 0.180625*M6
    XY2 = XY2
    XZ2 = XZ2
    YZ2R = YZ2 - 0.425*MY3 + 0.0508725*M3 - 0.425*MY4 + 0.0508725*M4 + 0.0113475*M5 + 0.0113475*M6
    MX2 = MX2
    YY2R = YY2 + 0.180625*M3 + 0.180625*M4 + 0.180625*M5 + 0.180625*M6
    MZ2R = MZ2 + 0.425*M3 + 0.425*M4 + 0.425*M5 + 0.425*M6
    XX3R = XX3 - ZZ3 + 0.15386*M4 + 0.15386*M5 + 0.15386*M6
    XY3 = XY3
    XZ3 = XZ3
    YZ3R = YZ3 - 0.39225*MY4 - 0.0364793*M5 - 0.0364793*M6
    MX3 = MX3
    YY3R = YY3 + 0.15386*M4 + 0.15386*M5 + 0.15386*M6
    MZ3R = MZ3 + 0.39225*M4 + 0.39225*M5 + 0.39225*M6
    XX4R = XX4 - ZZ4 + YY5 + 0.00895862*M6
    XY4 = XY4
    XZ4 = XZ4
    YZ4R = YZ4 - 0.093*MZ5 - 0.00880245*M6
    MX4 = MX4
    YY4R = YY4 + YY5 + 0.00895862*M6
    MZ4R = MZ4 + MZ5 + 0.09465*M6
    XX5R = XX5 - YY5 + ZZ6
    XY5 = XY5
    XZ5 = XZ5
    YZ5R = YZ5 - 0.09465*MY6
    ZZ5R = ZZ5 + ZZ6
    MX5 = MX5
    MY5R = MY5 + MY6
    XX6R = XX6 - ZZ6
    XY6 = XY6
    XZ6 = XZ6
    YZ6 = YZ6
    MX6 = MX6
    YY6 = YY6
    MZ6 = MZ6

    unidentifiable: XX1 XY1 XZ1 YY1 YZ1 MX1 MY1 MZ1 M1

With rotor inertia the joint-1 and joint-2 rotors regroup:
``ZZ1R = ZZ1 + ZZ2 + ... + Ia1`` and ``YY2R = YY2 + 0.180625*M3 + ... + Ia2``. The numbers are
the UR5's geometry: 0.425 and 0.39225 are the upper-arm and forearm lengths (``elbow_joint``
and ``wrist_1_joint`` origins), 0.180625 = 0.425², 0.2717 = 2 × 0.13585 and 0.0184552 =
0.13585² (the shoulder offset of ``shoulder_lift_joint``).
"""

from __future__ import annotations

import csv
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from conftest import PANDA_FINGERS, write_panda_model
from ident import base_parameters, build_regressor, load_model
from ident.dynamics.base import sample_states

pin = pytest.importorskip("pinocchio")

RANK_THRESHOLD = 1e-8
N_RANK_SAMPLES = 300
VISCOUS_COULOMB = frozenset({"viscous", "coulomb"})
ALL_TERMS = frozenset({"viscous", "coulomb", "offset"})

#: (friction terms, rotor inertia) -> pinocchio-side columns added per joint
CONFIGS = {
    "rigid": (frozenset(), False),
    "rotor": (frozenset(), True),
    "viscous+coulomb": (VISCOUS_COULOMB, False),
    "rotor+viscous+coulomb": (VISCOUS_COULOMB, True),
    "rotor+viscous+coulomb+offset": (ALL_TERMS, True),
}
UR5_COUNTS = {"rigid": 36, "rotor": 40, "viscous+coulomb": 48, "rotor+viscous+coulomb": 52, "rotor+viscous+coulomb+offset": 58}
PANDA_COUNTS = {"rigid": 43, "rotor": 48, "viscous+coulomb": 57, "rotor+viscous+coulomb": 62, "rotor+viscous+coulomb+offset": 69}


# -- independent rank on pinocchio's side ---------------------------------------------------
def pinocchio_stack(model, friction: frozenset[str], rotor: bool, rng: np.random.Generator, n: int = N_RANK_SAMPLES) -> np.ndarray:
    """pinocchio's regressor stacked over random states, with hand-made drive columns."""
    data = model.createData()
    rows = []
    for _ in range(n):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        dq = rng.uniform(-model.velocityLimit, model.velocityLimit)
        ddq = rng.uniform(-10.0, 10.0, model.nv)
        blocks = [pin.computeJointTorqueRegressor(model, data, q, dq, ddq).copy()]
        if rotor:
            blocks.append(np.diag(ddq))
        if "viscous" in friction:
            blocks.append(np.diag(dq))
        if "coulomb" in friction:
            blocks.append(np.diag(np.sign(dq)))
        if "offset" in friction:
            blocks.append(np.eye(model.nv))
        rows.append(np.hstack(blocks))
    return np.vstack(rows)


def numerical_rank(w: np.ndarray, threshold: float = RANK_THRESHOLD) -> tuple[int, np.ndarray]:
    """Rank of ``w`` from the SVD of its non-zero columns scaled to unit norm.

    Asserts that the threshold sits in a clear gap of the singular values.
    """
    norms = np.linalg.norm(w, axis=0)
    acting = norms > 1e-12 * norms.max()
    s = np.linalg.svd(w[:, acting] / norms[acting], compute_uv=False)
    s = s / s[0]
    rank = int(np.sum(s > threshold))
    assert s[rank - 1] > 1e-3, f"smallest kept singular value {s[rank - 1]:.1e} is close to the threshold"
    if rank < len(s):
        assert s[rank] < 1e-12, f"largest dropped singular value {s[rank]:.1e} is close to the threshold"
    return rank, s


def pinocchio_rank(model, friction: frozenset[str], rotor: bool, seed: int) -> int:
    return numerical_rank(pinocchio_stack(model, friction, rotor, np.random.default_rng(seed)))[0]


def ours(source: Path, friction: frozenset[str], rotor: bool, seed: int = 0):
    robot = load_model(source, friction=friction, rotor_inertia=rotor)
    regressor = build_regressor(robot)
    return robot, regressor, base_parameters(regressor, robot.sampling_bounds(), rng=np.random.default_rng(seed))


# -- counts ---------------------------------------------------------------------------------
@pytest.mark.parametrize("config", list(CONFIGS))
def test_ur5_counts_match_pinocchio_rank(config, ur5_urdf, pin_ur5):
    friction, rotor = CONFIGS[config]
    expected = UR5_COUNTS[config]
    assert pinocchio_rank(pin_ur5, friction, rotor, seed=11) == expected
    _, regressor, base = ours(ur5_urdf, friction, rotor)
    assert base.count == expected
    assert len(regressor.names) == 60 + 6 * (len(friction) + rotor)


@pytest.mark.parametrize("config", list(CONFIGS))
def test_panda_counts_match_pinocchio_rank(config, panda_yaml_session, pin_panda):
    friction, rotor = CONFIGS[config]
    expected = PANDA_COUNTS[config]
    assert pinocchio_rank(pin_panda, friction, rotor, seed=12) == expected
    assert ours(panda_yaml_session, friction, rotor)[2].count == expected


def _gaz_table(shared_dir: Path) -> list[str]:
    path = shared_dir / "realdata" / "panda_gaz2019" / "published" / "gaz2019_table3_base_coefficients.csv"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    with path.open(newline="", encoding="utf-8") as fh:
        return [row["coefficient"] for row in csv.DictReader(fh)]


def test_panda_rigid_count_matches_gaz2019_table3(shared_dir, panda_yaml_session):
    """43 = inertial rows of Gaz et al. (2019) Table III (friction rows fv/fc/fo excluded)."""
    coefficients = _gaz_table(shared_dir)
    friction_rows = [c for c in coefficients if re.fullmatch(r"f[vco],[1-7]", c)]
    inertial_rows = [c for c in coefficients if c not in friction_rows]
    assert len(friction_rows) == 21  # fv, fc, fo for 7 joints: the parser found the table
    assert len(inertial_rows) == 43
    assert ours(panda_yaml_session, frozenset(), False)[2].count == len(inertial_rows)


#: Published coefficient (Table III, verbatim) -> our base parameter and its regrouping.
#: Gaz et al. write c_k m_k for the first moment (our MX/MY/MZ) and J_k for the inertia.
GAZ_REGROUPINGS = {
    "J2yy + J1zz": ("ZZ1R", {"ZZ1": 1.0, "YY2": 1.0}),
    "c2y m2 − 0.316 m4 − 0.316 m5 − 0.316 m6 − 0.316 m7 − 0.316 m3 −c3z m3":
        ("MY2R", {"MY2": 1.0, "MZ3": -1.0, "M3": -0.316, "M4": -0.316, "M5": -0.316, "M6": -0.316, "M7": -0.316}),
    "0.0825 m4 + 0.0825 m5 + 0.0825 m6 + 0.0825 m7 + c3x m3":
        ("MX3R", {"MX3": 1.0, "M4": 0.0825, "M5": 0.0825, "M6": 0.0825, "M7": 0.0825}),
    "c3y m3 −c4z m4": ("MY3R", {"MY3": 1.0, "MZ4": -1.0}),
    "c4x m4 − 0.0825 m6 − 0.0825 m7 − 0.0825 m5": ("MX4R", {"MX4": 1.0, "M5": -0.0825, "M6": -0.0825, "M7": -0.0825}),
    "0.384 m5 + 0.384 m6 + 0.384 m7 + c4y m4 + c5z m5":
        ("MY4R", {"MY4": 1.0, "MZ5": 1.0, "M5": 0.384, "M6": 0.384, "M7": 0.384}),
    "c5y m5 −c6z m6": ("MY5R", {"MY5": 1.0, "MZ6": -1.0}),
    "0.088 m7 + c6x m6": ("MX6R", {"MX6": 1.0, "M7": 0.088}),
    "c6y m6 −c7z m7": ("MY6R", {"MY6": 1.0, "MZ7": -1.0}),
    "J7xx −J7yy": ("XX7R", {"XX7": 1.0, "YY7": -1.0}),
    "J7zz": ("ZZ7", {"ZZ7": 1.0}),
    "c7x m7": ("MX7", {"MX7": 1.0}),
}


def test_panda_regroupings_match_gaz2019_table3(shared_dir, panda_yaml_session):
    """Some published base coefficients, term by term (the URDF frames are Craig's MDH frames)."""
    coefficients = _gaz_table(shared_dir)
    _, _, base = ours(panda_yaml_session, frozenset(), False)
    for published, (name, terms) in GAZ_REGROUPINGS.items():
        assert published in coefficients, f"{published!r} not in Table III"
        row = base.kb[base.names.index(name)]
        got = {base.standard[j]: row[j] for j in np.flatnonzero(row)}
        assert got.keys() == terms.keys(), f"{name}: ours {sorted(got)}, Gaz et al. {sorted(terms)}"
        for std, coef in terms.items():
            assert got[std] == pytest.approx(coef, abs=1e-9), f"{name}: coefficient of {std}"


# -- regrouped model ------------------------------------------------------------------------
@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_base_model_reproduces_full_model(robot_name, ur5_urdf, panda_yaml_session):
    source, friction = (ur5_urdf, ALL_TERMS) if robot_name == "ur5" else (panda_yaml_session, frozenset())
    robot, regressor, base = ours(source, friction, robot_name == "ur5")
    rng = np.random.default_rng(31)
    q, dq, ddq = sample_states(*robot.sampling_bounds(), n=500, rng=rng)
    y = regressor(q, dq, ddq)
    yb = base.reduce(y)
    assert yb.shape == (500, robot.dof, base.count)
    for _ in range(5):
        p = rng.normal(size=len(regressor.names)) * np.abs(regressor.nominal).clip(0.1)
        tau = y @ p
        tau_b = yb @ base.beta(p)
        assert np.max(np.abs(tau_b - tau)) <= 1e-9 * np.max(np.abs(tau))
    # the base columns are independent: full column rank with a clear margin
    rank, s = numerical_rank(yb.reshape(-1, base.count))
    assert rank == base.count
    # beta leads with its own standard parameter, coefficient exactly 1
    assert np.array_equal(base.kb[:, list(base.independent)], np.eye(base.count))


# -- round-off in model files ---------------------------------------------------------------
def _rounded(text: str) -> tuple[str, int]:
    return re.subn(r"1\.57079632679\d*", "1.5708", text)


def test_rounded_half_pi_gives_same_base_parameters(tmp_path, ur5_urdf, panda_urdf):
    ur5_text, n_ur5 = _rounded(ur5_urdf.read_text())
    panda_text, n_panda = _rounded(panda_urdf.read_text())
    assert n_ur5 >= 4 and n_panda >= 6  # the substitution really happened
    (tmp_path / "ur5").mkdir()
    (tmp_path / "panda").mkdir()
    ur5_rounded = tmp_path / "ur5" / "ur5_rounded.urdf"
    ur5_rounded.write_text(ur5_text)
    (tmp_path / "panda" / "src.urdf").write_text(panda_text)
    panda_rounded = write_panda_model(tmp_path / "panda", tmp_path / "panda" / "src.urdf")
    assert "1.5708 " in (tmp_path / "panda" / "panda.urdf").read_text()

    for exact, rounded, config in [
        (ur5_urdf, ur5_rounded, "rigid"), (ur5_urdf, ur5_rounded, "rotor+viscous+coulomb+offset"),
    ]:
        a, b = ours(exact, *CONFIGS[config])[2], ours(rounded, *CONFIGS[config])[2]
        assert b.count == a.count == UR5_COUNTS[config]
        assert b.names == a.names
    exact_panda = ours(write_panda_model(tmp_path, panda_urdf), frozenset(), False)[2]
    rounded_panda = ours(panda_rounded, frozenset(), False)[2]
    assert rounded_panda.count == exact_panda.count == PANDA_COUNTS["rigid"]
    assert rounded_panda.names == exact_panda.names


#: 3R arm: joint 1 vertical, joint 2 made vertical (parallel to joint 1) by roll = pi/2 and
#: axis y, joint 3 horizontal. Rounding the roll tilts joint 2 off the vertical by 3.7e-6 rad
#: and gravity then seems to act on link 2's first moments.
SCARA_URDF = """<robot name="scara3r">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.01 0.02 0.1"/><mass value="2.0"/>
    <inertia ixx="0.03" ixy="0.001" ixz="0.002" iyy="0.04" iyz="0.003" izz="0.05"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.2 0.01 0.03"/><mass value="3.0"/>
    <inertia ixx="0.02" ixy="0.002" ixz="0.001" iyy="0.06" iyz="0.002" izz="0.07"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.02 0.15 0.04"/><mass value="1.5"/>
    <inertia ixx="0.01" ixy="0.001" ixz="0.001" iyy="0.02" iyz="0.001" izz="0.03"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.3 0 0.1" rpy="HALF_PI 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.4 0 0" rpy="-HALF_PI 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
</robot>
"""


def test_rounding_that_tilts_parallel_axes_is_snapped(tmp_path):
    exact = tmp_path / "scara_exact.urdf"
    rounded = tmp_path / "scara_rounded.urdf"
    exact.write_text(SCARA_URDF.replace("HALF_PI", repr(np.pi / 2)))
    rounded.write_text(SCARA_URDF.replace("HALF_PI", "1.5708"))
    # without snapping (pinocchio), the round-off creates identifiable parameters at rtol 1e-6
    w_exact = pinocchio_stack(pin.buildModelFromUrdf(str(exact)), frozenset(), False, np.random.default_rng(5))
    w_rounded = pinocchio_stack(pin.buildModelFromUrdf(str(rounded)), frozenset(), False, np.random.default_rng(5))
    assert numerical_rank(w_exact)[0] == 11
    norms = np.linalg.norm(w_rounded, axis=0)
    s = np.linalg.svd(w_rounded[:, norms > 1e-12 * norms.max()] / norms[norms > 1e-12 * norms.max()], compute_uv=False)
    assert int(np.sum(s / s[0] > 1e-6)) > 11
    # ours: the same base parameters from both files
    a = ours(exact, frozenset(), False)[2]
    b = ours(rounded, frozenset(), False)[2]
    assert a.count == b.count == 11
    assert a.names == b.names
    np.testing.assert_allclose(b.kb, a.kb, atol=1e-9)


# -- expressions ----------------------------------------------------------------------------
def _origin_xyz(urdf: Path, joint: str) -> np.ndarray:
    el = ET.parse(urdf).getroot().find(f"joint[@name='{joint}']/origin")
    assert el is not None
    return np.array([float(x) for x in el.get("xyz").split()])


def test_ur5_expressions_structure(ur5_urdf):
    robot, regressor, base = ours(ur5_urdf, frozenset(), False)
    names = list(base.names)
    # joint 1 rotates about the vertical: of link 1 only ZZ1 acts, regrouped with others
    link1 = [n for n in names if n.rstrip("R").endswith("1") and not n.rstrip("R").endswith("11")]
    assert link1 == ["ZZ1R"]
    assert set(base.unidentifiable) == {f"{p}1" for p in ("XX", "XY", "XZ", "YY", "YZ", "MX", "MY", "MZ", "M")}
    # every name ending in R regroups something, every other name stands for itself alone
    for i, name in enumerate(names):
        nonzero = np.count_nonzero(base.kb[i])
        if name.endswith("R"):
            assert nonzero > 1, name
            assert base.standard[base.independent[i]] == name[:-1]
        else:
            assert nonzero == 1 and base.kb[i, base.independent[i]] == 1.0, name
            assert base.standard[base.independent[i]] == name
    assert sum(n.endswith("R") for n in names) == 18
    # the equations print name = expression, leading term first
    eq = dict(e.split(" = ", 1) for e in base.equations)
    assert eq["XX6R"] == "XX6 - ZZ6"
    assert eq["ZZ5R"] == "ZZ5 + ZZ6"
    assert eq["XY2"] == "XY2"
    assert eq["MZ2R"] == "MZ2 + 0.425*M3 + 0.425*M4 + 0.425*M5 + 0.425*M6"
    # coefficients are the geometry of the URDF
    upper_arm = _origin_xyz(ur5_urdf, "elbow_joint")[2]
    forearm = _origin_xyz(ur5_urdf, "wrist_1_joint")[2]
    shoulder = _origin_xyz(ur5_urdf, "shoulder_lift_joint")[1]
    std = list(base.standard)

    def coef(base_name: str, standard_name: str) -> float:
        return float(base.kb[names.index(base_name), std.index(standard_name)])

    for k in (3, 4, 5, 6):
        assert coef("MZ2R", f"M{k}") == pytest.approx(upper_arm, abs=1e-12)
        assert coef("XX2R", f"M{k}") == pytest.approx(upper_arm**2, abs=1e-12)
    for k in (4, 5, 6):
        assert coef("MZ3R", f"M{k}") == pytest.approx(forearm, abs=1e-12)
    assert coef("ZZ1R", "MY2") == pytest.approx(2 * shoulder, abs=1e-12)
    assert coef("ZZ1R", "M2") == pytest.approx(shoulder**2, abs=1e-12)
    assert coef("XX2R", "ZZ2") == pytest.approx(-1.0, abs=1e-12)
    # nominal base values are the regrouping applied to the URDF values
    beta = base.beta(regressor.nominal)
    expected = sum(regressor.nominal[std.index(n)] for n in ("ZZ5", "ZZ6"))
    assert beta[names.index("ZZ5R")] == pytest.approx(expected, rel=1e-12)


def test_ur5_rotor_inertia_regroups_into_zz1r(ur5_urdf):
    _, _, base = ours(ur5_urdf, frozenset(), True)
    names, std = list(base.names), list(base.standard)
    zz1r = names.index("ZZ1R")
    assert base.kb[zz1r, std.index("Ia1")] == pytest.approx(1.0, abs=1e-12)
    assert base.equations[zz1r].startswith("ZZ1R = ZZ1 + ")
    assert base.equations[zz1r].endswith(" + Ia1")
    assert "Ia1" not in names  # absorbed, not a base parameter of its own
    assert base.kb[names.index("YY2R"), std.index("Ia2")] == pytest.approx(1.0, abs=1e-12)
    assert {f"Ia{k}" for k in (3, 4, 5, 6)} <= set(names)
    # Ia1 and ZZ1 act identically, so neither is unidentifiable: they are regrouped
    assert "Ia1" not in base.unidentifiable


# -- determinism ----------------------------------------------------------------------------
def test_seeded_reduction_is_deterministic(ur5_urdf):
    robot = load_model(ur5_urdf, friction=VISCOUS_COULOMB, rotor_inertia=True)
    regressor = build_regressor(robot)
    a = base_parameters(regressor, robot.sampling_bounds(), rng=np.random.default_rng(123))
    b = base_parameters(regressor, robot.sampling_bounds(), rng=np.random.default_rng(123))
    assert a.names == b.names and a.independent == b.independent
    np.testing.assert_array_equal(a.kb, b.kb)
    assert a.equations == b.equations
    # another seed: same structure, same regrouping up to round-off
    c = base_parameters(regressor, robot.sampling_bounds(), rng=np.random.default_rng(321))
    assert c.names == a.names
    np.testing.assert_allclose(c.kb, a.kb, atol=1e-8)
    # the default generator is seeded too
    d = base_parameters(regressor, robot.sampling_bounds())
    e = base_parameters(regressor, robot.sampling_bounds())
    np.testing.assert_array_equal(d.kb, e.kb)


def test_panda_fingers_are_really_locked(panda_yaml_session):
    robot = load_model(panda_yaml_session)
    assert robot.dof == 7
    assert not set(PANDA_FINGERS) & set(robot.joint_names)


def _parse_expression(text: str) -> dict[str, float]:
    """``'XX2 - ZZ2 + 0.180625*M3'`` -> ``{'XX2': 1, 'ZZ2': -1, 'M3': 0.180625}``."""
    text = text.strip()
    if not text.startswith("-"):
        text = "+ " + text
    terms = re.findall(r"([+-])\s*(?:([0-9.]+(?:e[+-]?\d+)?)\*)?([A-Z][A-Za-z]*\d+)", text)
    assert terms, text
    return {name: (-1.0 if sign == "-" else 1.0) * float(coef or 1.0) for sign, coef, name in terms}


def test_docstring_expressions_are_current(ur5_urdf):
    """The equations printed in this module's docstring are what the library computes."""
    block = __doc__.split("as printed by ``BaseParameters.equations``::", 1)[1].split("unidentifiable:", 1)[0]
    documented: dict[str, str] = {}
    for line in block.strip().splitlines():
        if " = " in line:
            name, expression = line.strip().split(" = ", 1)
            documented[name] = expression
            last = name
        elif line.strip():
            documented[last] += " " + line.strip()  # wrapped continuation line
    _, _, base = ours(ur5_urdf, frozenset(), False)
    computed = dict(e.split(" = ", 1) for e in base.equations)
    assert list(documented) == list(computed)
    for name, expression in computed.items():
        want, got = _parse_expression(documented[name]), _parse_expression(expression)
        assert want.keys() == got.keys(), name
        for std in want:
            assert got[std] == pytest.approx(want[std], rel=1e-5), f"{name}: {std}"
    documented_unid = __doc__.split("unidentifiable:", 1)[1].split("\n", 1)[0].split()
    assert documented_unid == list(base.unidentifiable)
