"""The Stribeck friction term: model files, ``--friction stribeck``, the regressor column.

* The column ``Fst_j`` is ``exp(-|dq_j/vs|^δ)·sign(dq_j)`` in joint ``j``'s row and zero elsewhere,
  against the closed form written out here in numpy (Armstrong-Hélouvry et al. 1994), at
  velocities below, at and beyond ``vs``, for δ = 2 and δ = 0.7, on a serial arm (KR15).
* A closed chain (the five-bar) carries the term: an actuated crank's column is its own row's
  closed form; a passive elbow's column does the virtual work of its friction, ``dq_a · Y_col =
  s(v_p)·v_p`` with the elbow's velocity ``v_p`` from the loop motion (principle of virtual
  power, independent of the Jourdain projection's code path).
* ``--friction ...,stribeck`` leaves the speed ``auto`` (default exponent), ``ident model`` lists
  the column with its speed; bad fields are one-line errors with exit code 2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from cli_checks import one_line_error, run
from ident import defaults
from ident.dynamics.regressor import build_regressor, stribeck_shape
from ident.errors import ModelError
from ident.models.model_file import load_model

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"
PICK_AND_PLACE = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"


def closed_form(dq: np.ndarray, speed: float, exponent: float) -> np.ndarray:
    return np.exp(-(np.abs(dq) / speed) ** exponent) * np.sign(dq)


def with_friction(tmp_path: Path, source: Path, friction: dict[str, dict], name: str = "model.yaml") -> Path:
    """``source`` with the ``friction`` of the joints named in ``friction`` replaced."""
    doc = yaml.safe_load(source.read_text())
    for joint in doc["joints"]:
        if joint["name"] in friction:
            joint["friction"] = friction[joint["name"]]
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("exponent", [2.0, 0.7])
def test_column_is_the_closed_form(tmp_path: Path, exponent: float) -> None:
    robot = load_model(KR15)
    names = robot.actuated_names
    speeds = {name: 0.02 * (k + 1) for k, name in enumerate(names)}
    path = with_friction(tmp_path, KR15, {n: {"viscous": 1.0, "coulomb": 2.0,
                                              "stribeck": {"speed": speeds[n], "exponent": exponent, "excess": 0.5}}
                                          for n in names})
    reg = build_regressor(load_model(path))
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, (9, reg.dof))
    ratios = np.array([0.0, 0.1, 0.5, 1.0, 2.0, 4.0, -0.3, -1.0, -3.0])  # dq / vs, every joint
    dq = ratios[:, None] * np.array([speeds[n] for n in names])[None]
    y = reg(q, dq, rng.standard_normal(q.shape))
    for j, name in enumerate(names):
        col = reg.names.index(f"Fst{j + 1}")
        assert reg.columns[col].unit == "N·m" and reg.columns[col].nominal == 0.5
        expected = np.zeros((len(q), reg.dof))
        expected[:, j] = closed_form(dq[:, j], speeds[name], exponent)
        np.testing.assert_allclose(y[:, :, col], expected, rtol=1e-13, atol=1e-15)
    assert closed_form(np.array([speeds[names[0]]]), speeds[names[0]], exponent)[0] == pytest.approx(np.exp(-1))
    np.testing.assert_allclose(stribeck_shape(dq[:, 0], speeds[names[0]], exponent),
                               closed_form(dq[:, 0], speeds[names[0]], exponent), rtol=1e-13, atol=1e-15)


def test_closed_chain_carries_the_term(tmp_path: Path) -> None:
    path = with_friction(tmp_path, FIVE_BAR, {
        "crank1": {"viscous": 0.02, "coulomb": 0.05, "stribeck": {"speed": 0.2, "excess": 0.03}},
        "distal1": {"viscous": 0.005, "stribeck": {"speed": 0.3, "exponent": 1.5, "excess": 0.01}}})
    robot = load_model(path)
    reg = build_regressor(robot)
    assert reg.loops is not None
    index = {name: k + 1 for k, name in enumerate(j.name for j in robot.joints)}
    crank, elbow = reg.names.index(f"Fst{index['crank1']}"), reg.names.index(f"Fst{index['distal1']}")
    home = reg.loops.home[list(reg.loops.actuated)]
    rng = np.random.default_rng(5)
    q = home + rng.uniform(-0.05, 0.05, (6, 2))
    dq = rng.uniform(-0.6, 0.6, (6, 2))
    coords = reg.coordinates(q)
    y = reg.at(coords, dq, np.zeros_like(dq))
    a = reg.joint_names.index("crank1")
    expected = np.zeros_like(dq)
    expected[:, a] = closed_form(dq[:, a], 0.2, 2.0)
    np.testing.assert_allclose(y[:, :, crank], expected, rtol=1e-12, atol=1e-15)
    _, v_free, _ = reg.loops.motion(coords, dq, np.zeros_like(dq))
    v_elbow = v_free[:, robot.free_names.index("distal1")]
    assert np.all(np.abs(v_elbow) > 1e-3)
    power = np.einsum("na,na->n", dq, y[:, :, elbow])
    np.testing.assert_allclose(power, closed_form(v_elbow, 0.3, 1.5) * v_elbow, rtol=1e-10, atol=1e-14)


def test_friction_option_adds_an_auto_term() -> None:
    robot = load_model(PICK_AND_PLACE, frozenset({"viscous", "coulomb", "stribeck"}))
    assert robot.stribeck_joints == robot.actuated_names
    assert all(j.friction.stribeck_exponent == defaults.STRIBECK_EXPONENT for j in robot.actuated_joints)
    reg = build_regressor(robot)
    assert {"Fst1", "Fst2"} <= set(reg.names)
    assert all(c.stribeck == (defaults.STRIBECK_SPEED, defaults.STRIBECK_EXPONENT) for c in reg.columns if c.stribeck)
    chosen = robot.with_stribeck_speeds({"alpha": 0.2})
    assert chosen.stribeck_joints == ("z0b",)
    with pytest.raises(ModelError, match="speed > 0"):
        robot.with_stribeck_speeds({"alpha": -1.0})


def test_ident_model_lists_the_column(tmp_path: Path) -> None:
    path = with_friction(tmp_path, PICK_AND_PLACE, {"alpha": {"coulomb": 1.0, "stribeck": {"speed": 0.05, "excess": 0.4}},
                                                    "z0b": {"stribeck": {"speed": "auto", "exponent": 1.5}}})
    res = run("model", path)
    assert res.exit_code == 0, res.output
    assert "Fst (vs 0.05 rad/s, δ 2)" in res.output and "Fst (vs auto, δ 1.5)" in res.output
    assert "Fst2" in res.output and "Fst1" in res.output


@pytest.mark.parametrize("stribeck, fragment", [
    ({"speed": -1}, "must be > 0 rad/s"),
    ({"speed": 0}, "must be > 0 rad/s"),
    ({"sped": 0.1}, "unknown field"),
    ({"speed": 0.1, "exponent": 0}, "must be > 0"),
    ({"speed": "fast"}, "speed"),
    (0.3, "expected a mapping"),
])
def test_bad_fields_are_one_line_errors(tmp_path: Path, stribeck: object, fragment: str) -> None:
    path = with_friction(tmp_path, PICK_AND_PLACE, {"alpha": {"coulomb": 1.0, "stribeck": stribeck}})
    with pytest.raises(ModelError, match="stribeck"):
        load_model(path)
    one_line_error(run("model", path), "friction.stribeck", fragment)


def test_urdf_overlay_carries_the_term(tmp_path: Path) -> None:
    overlay = yaml.safe_load((FIVE_BAR.parent / "urdf_overlay.yaml").read_text())
    overlay["urdf"] = str(FIVE_BAR.parent / "tree.urdf")
    crank = next(j for j in overlay["joints"] if j["name"] == "crank1")
    crank["friction"] = {**crank["friction"], "stribeck": {"speed": 0.2, "exponent": 1.5, "excess": 0.03}}
    path = tmp_path / "overlay.yaml"
    path.write_text(yaml.safe_dump(overlay))
    robot = load_model(path)
    friction = next(j for j in robot.joints if j.name == "crank1").friction
    assert (friction.terms["stribeck"], friction.stribeck_speed, friction.stribeck_exponent) == (0.03, 0.2, 1.5)
    assert "Fst1" in build_regressor(robot).names


def test_commands_without_logs_warn_of_the_default_speed(tmp_path: Path) -> None:
    path = with_friction(tmp_path, PICK_AND_PLACE, {"alpha": {"coulomb": 1.0, "stribeck": {"exponent": 2}}})
    res = run("simulate", path, "--trajectory", "multisine", "--duration", 1, "--out", tmp_path / "log.csv")
    assert res.exit_code == 0, res.output
    assert f"vs = {defaults.STRIBECK_SPEED:g}" in res.stderr and "alpha" in res.stderr


def test_torque_split_counts_the_term_as_friction(tmp_path: Path) -> None:
    from ident.estimation.inputs import setup_model
    from ident.use.feedforward import friction_parameters

    path = with_friction(tmp_path, PICK_AND_PLACE, {"alpha": {"coulomb": 1.0, "stribeck": {"speed": 0.1}}})
    base = setup_model(path, None, None).base
    marked = dict(zip(base.names, friction_parameters(base)))
    assert marked["Fst2"] and marked["Fc2"] and not marked["ZZ2R"]
