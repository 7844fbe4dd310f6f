"""``ident torque``: feedforward torques of a trajectory from a fit.

What is checked against what
----------------------------
(a) A fit whose parameters are the model's nominal ones gives ``ident simulate``'s noise-free,
    open-loop torques of the same motion (simulate evaluates the model with its nominal
    parameters through the standard regressor, ``ident torque`` the fit's base regressor and base
    parameters): a design.json (exact multisine derivatives), a CSV of positions (both through
    the same cubic spline), on the KR15; a closed chain (five-bar: the regressor solves the loop)
    and a platform robot given in task space (the Delta: inverse kinematics).
(b) A CSV that gives velocities and accelerations is used as given: ``ident design
    --trajectory``'s CSV (10 significant digits) gives the design.json's torques to 1e-8.
(c) ``--split``: the friction part equals ``Fv·dq + Fc·sign(dq)`` written out from the fit's
    standard parameters, and rigid + friction = total; a base parameter that regroups friction
    with a mass (offset on a vertical prismatic axis) refuses the split.
(d) A real OLS fit (``ident fit`` of a simulated log) predicts the truth's torques on another
    trajectory within its identification error.
(e) Bad input ends with a one-line error: wrong joints, non-numeric CSV, time going back,
    ``--duration`` with a CSV, an output that is not .csv, a model other than the fit's.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from fit_builders import physical_fit
from cli_checks import one_line_error, run

from excitation.files import read_design, write_trajectory_csv
from ident.logs.csv_reader import write_columns_csv
from ident.estimation.inputs import setup_model
from ident.motion.trajectory import TrajectoryFileError, csv_motion

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
DESIGN = ROOT / "tests" / "data" / "kr15_cell_design.json"
PP2 = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"


def ok(res):
    assert res.exit_code == 0, res.output
    return res


def torques(path: Path, joints) -> np.ndarray:
    return pd.read_csv(path)[[f"tau_{n}" for n in joints]].to_numpy()


def relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.fixture(scope="module")
def kr15(tmp_path_factory):
    """The KR15 (rotor inertia, viscous and Coulomb friction) with a fit of its nominal parameters."""
    d = tmp_path_factory.mktemp("kr15")
    setup = setup_model(KR15, None, None)
    return setup, physical_fit(setup, setup.regressor.nominal, d / "nominal.json"), d


def test_design_torques_equal_simulate(kr15) -> None:
    setup, fit, d = kr15
    ok(run("torque", fit, "--trajectory", DESIGN, "--out", d / "tau.csv", "--duration", "4", "--rate", "500"))
    ok(run("simulate", KR15, "--trajectory", DESIGN, "--out", d / "sim.csv", "--duration", "4", "--rate", "500"))
    ours, sim = pd.read_csv(d / "tau.csv"), pd.read_csv(d / "sim.csv")
    assert len(ours) == len(sim) == 2001 and np.array_equal(ours["t"], sim["t"])
    names = setup.robot.actuated_names
    assert relative(torques(d / "tau.csv", names), torques(d / "sim.csv", names)) <= 1e-12


def test_position_csv_equals_simulate(kr15, tmp_path) -> None:
    setup, fit, _ = kr15
    traj, _ = read_design(DESIGN)
    t = np.arange(1001) / 250.0
    q = traj.evaluate(t)[0]
    write_columns_csv(tmp_path / "traj.csv", {"t": t} | {f"q_{n}": q[:, j] for j, n in enumerate(traj.joint_names)})
    res = ok(run("torque", fit, "--trajectory", tmp_path / "traj.csv", "--out", tmp_path / "tau.csv"))
    assert "cubic spline" in res.output
    ok(run("simulate", KR15, "--trajectory", tmp_path / "traj.csv", "--rate", "250", "--out", tmp_path / "sim.csv"))
    names = setup.robot.actuated_names
    assert np.array_equal(pd.read_csv(tmp_path / "tau.csv")["t"], t)
    assert relative(torques(tmp_path / "tau.csv", names), torques(tmp_path / "sim.csv", names)) <= 1e-12


def test_csv_with_derivatives_is_used_as_given(kr15, tmp_path) -> None:
    setup, fit, d = kr15
    traj, duration = read_design(DESIGN)
    write_trajectory_csv(tmp_path / "traj.csv", traj, duration, 1000.0)  # what 'ident design --trajectory' writes
    res = ok(run("torque", fit, "--trajectory", tmp_path / "traj.csv", "--out", tmp_path / "tau.csv"))
    assert "from the file" in res.output
    ok(run("torque", fit, "--trajectory", DESIGN, "--out", tmp_path / "exact.csv"))
    names = setup.robot.actuated_names
    assert relative(torques(tmp_path / "tau.csv", names), torques(tmp_path / "exact.csv", names)) <= 1e-8


def test_split_is_the_friction_model(kr15, tmp_path) -> None:
    setup, fit, _ = kr15
    ok(run("torque", fit, "--trajectory", DESIGN, "--out", tmp_path / "tau.csv", "--duration", "3", "--split"))
    table = pd.read_csv(tmp_path / "tau.csv")
    traj, _ = read_design(DESIGN)
    _, dq, _ = traj.evaluate(table["t"].to_numpy())
    doc = json.loads(fit.read_text())
    std = {p["name"]: p["value"] for p in doc["standard_parameters"]}
    for j, name in enumerate(setup.robot.actuated_names):
        friction = std[f"Fv{j + 1}"] * dq[:, j] + std[f"Fc{j + 1}"] * np.sign(dq[:, j])
        assert np.allclose(table[f"tau_friction_{name}"], friction, rtol=0, atol=1e-10 * np.abs(friction).max())
        assert np.allclose(table[f"tau_rigid_{name}"] + table[f"tau_friction_{name}"], table[f"tau_{name}"],
                           rtol=0, atol=1e-12 * np.abs(table[f"tau_{name}"]).max())


LIFT = """name: lift
joints:
  - {name: z, type: prismatic, alpha: 0.0, d: 0.0, theta: 0.0, r: 0.0, limits: {position: [0.0, 1.0]},
     inertia: {mass: 10.0, com: [0.0, 0.0, 0.0], inertia_com: [1.0, 0.0, 0.0, 1.0, 0.0, 1.0]},
     friction: {viscous: 1.0, offset: 2.0}, compensator: {mass: 5.0}}
"""


def test_split_refused_when_friction_regroups(tmp_path) -> None:
    """A gravity compensator on a vertical axis is a constant force, like a friction offset."""
    (tmp_path / "lift.yaml").write_text(LIFT)
    setup = setup_model(tmp_path / "lift.yaml", None, None)
    assert any("Fo1" in e and "Mcomp1" in e for e in setup.base.equations), setup.base.equations
    fit = physical_fit(setup, setup.regressor.nominal, tmp_path / "fit.json")
    t = np.arange(10) * 0.01
    write_columns_csv(tmp_path / "traj.csv", {"t": t, "q_z": 0.5 + 0.1 * t})
    one_line_error(run("torque", fit, "--trajectory", tmp_path / "traj.csv", "--out", tmp_path / "tau.csv", "--split"),
                   "regroup friction with other terms", "leave out --split")
    ok(run("torque", fit, "--trajectory", tmp_path / "traj.csv", "--out", tmp_path / "tau.csv"))
    # at constant speed: weight, viscous friction, offset and the compensator's constant force
    expected = 10 * 9.81 + 1.0 * 0.1 + 2.0 - 5.0 * 9.81
    assert np.allclose(torques(tmp_path / "tau.csv", ["z"]), expected, rtol=1e-12)


def test_closed_chain_from_actuated_joints(tmp_path) -> None:
    model = ROOT / "datasets" / "five_bar" / "model.yaml"
    setup = setup_model(model, None, None)
    fit = physical_fit(setup, setup.regressor.nominal, tmp_path / "fit.json")
    ok(run("simulate", model, "--trajectory", "multisine", "--duration", "3", "--out", tmp_path / "log.csv"))
    ok(run("torque", fit, "--trajectory", tmp_path / "log.csv", "--out", tmp_path / "tau.csv"))
    ok(run("simulate", model, "--trajectory", tmp_path / "log.csv", "--out", tmp_path / "again.csv"))
    names = setup.robot.actuated_names
    assert relative(torques(tmp_path / "tau.csv", names), torques(tmp_path / "again.csv", names)) <= 1e-9


def test_platform_coordinates(tmp_path) -> None:
    model = ROOT / "datasets" / "delta" / "model.yaml"
    setup = setup_model(model, None, None)
    fit = physical_fit(setup, setup.regressor.nominal, tmp_path / "fit.json")
    t = np.linspace(0.0, 1.0, 11)
    write_columns_csv(tmp_path / "pose.csv", {"t": t, "platform_x": 0.03 * np.sin(2 * t), "platform_y": 0.02 * t,
                                              "platform_z": np.full_like(t, -0.7088)})
    res = ok(run("torque", fit, "--trajectory", tmp_path / "pose.csv", "--out", tmp_path / "tau.csv", "--rate", "200"))
    assert "inverse kinematics" in res.output
    ok(run("simulate", model, "--trajectory", tmp_path / "pose.csv", "--rate", "200", "--out", tmp_path / "sim.csv"))
    names = setup.robot.actuated_names
    assert relative(torques(tmp_path / "tau.csv", names), torques(tmp_path / "sim.csv", names)) <= 1e-9


def test_ols_fit_predicts_the_truth(tmp_path) -> None:
    ok(run("simulate", PP2, "--trajectory", "multisine", "--duration", "30", "--seed", "1", "--out", tmp_path / "fit.mcap"))
    ok(run("fit", tmp_path / "fit.mcap", "--model", PP2, "--out", tmp_path / "fit.json"))
    ok(run("simulate", PP2, "--trajectory", "multisine", "--duration", "10", "--seed", "2", "--out", tmp_path / "other.csv"))
    ok(run("torque", tmp_path / "fit.json", "--trajectory", tmp_path / "other.csv", "--out", tmp_path / "tau.csv"))
    truth = torques(tmp_path / "other.csv", ["z0b", "alpha"])
    error = relative(torques(tmp_path / "tau.csv", ["z0b", "alpha"]), truth)
    print(f"OLS fit of a noise-free log: feedforward vs true torque on another multisine, max error {error:.2e} of the peak")
    assert error < 1e-4


def test_bad_input(kr15, tmp_path) -> None:
    setup, fit, _ = kr15
    out = tmp_path / "tau.csv"
    other = setup_model(PP2, None, None)
    pp2 = physical_fit(other, other.regressor.nominal, tmp_path / "pp2.json")
    one_line_error(run("torque", pp2, "--trajectory", DESIGN, "--out", out), "designed for joints", "'A1'")
    rows = "t,q_z0b,q_alpha\n0,0,0\n0.1,0.1,x\n0.2,0.2,0.1\n0.3,0.2,0.1\n0.4,0.1,0.2\n"
    (tmp_path / "text.csv").write_text(rows)
    one_line_error(run("torque", pp2, "--trajectory", tmp_path / "text.csv", "--out", out), "non-numeric")
    (tmp_path / "back.csv").write_text(rows.replace("x", "0.1").replace("0.3,", "0.15,"))
    one_line_error(run("torque", pp2, "--trajectory", tmp_path / "back.csv", "--out", out), "data row 4: t = 0.15 s does not increase")
    one_line_error(run("torque", fit, "--trajectory", tmp_path / "back.csv", "--out", out), "no column 'q_A1'")
    one_line_error(run("torque", pp2, "--trajectory", tmp_path / "back.csv", "--out", out, "--duration", "1"),
                   "--duration", "design.json")
    one_line_error(run("torque", pp2, "--trajectory", DESIGN, "--out", tmp_path / "tau.txt"), ".csv")
    res = run("torque", fit, "--trajectory", DESIGN, "--out", out, "--model", PP2)  # warns that the model changed
    assert res.exit_code == 2 and res.stderr.splitlines()[-1].startswith("error: the model's 9 base parameters differ")
    assert not out.exists()


_GOOD = st.sampled_from(["0", "0.5", "-1e-3", "3", " 2", "1e3"])
_BAD = st.sampled_from(["1e999", "nan", "", "x", "1,5", "inf"])
_HEADERS = ["t,q_a,q_b", "t,a,b", "t,q_a,q_b,dq_a,dq_b,ddq_a,ddq_b"]


@st.composite
def trajectory_csv(draw) -> tuple[str, list[str], list[str]]:
    """Header, time cells and value cells: half of them a clean file, the others anything."""
    if draw(st.booleans()):
        n = draw(st.integers(4, 8))
        return draw(st.sampled_from(_HEADERS)), [f"{0.1 * k:g}" for k in range(n)], draw(st.lists(_GOOD, min_size=56, max_size=56))
    header = draw(st.sampled_from([*_HEADERS, "t,q_a,dq_a,ddq_a", "q_a,q_b"]))
    times = draw(st.lists(st.sampled_from(["0", "0.1", "0.2", "0.3", "0.35", "0.5", "0.5", "x", ""]), max_size=8))
    return header, times, draw(st.lists(st.one_of(_GOOD, _BAD), min_size=56, max_size=56))


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(case=trajectory_csv())
def test_trajectory_csv_reader_fuzz(tmp_path_factory, case) -> None:
    """A trajectory CSV gives a clean motion or one one-line error naming the file."""
    header, times, cells = case
    path = tmp_path_factory.getbasetemp() / "fuzz_traj.csv"
    width = header.count(",")
    rows = [",".join([t, *cells[k * 7:k * 7 + width]]) for k, t in enumerate(times)]
    path.write_text("\n".join([header, *rows]) + "\n")
    try:
        motion, given_ = csv_motion(str(path), ("a", "b"))
    except TrajectoryFileError as exc:
        assert len(str(exc).splitlines()) == 1 and str(path) in str(exc), str(exc)
        event("refused")
        return
    event("read")
    assert len(motion.t) >= 4 and np.all(np.diff(motion.t) > 0)
    for values in (motion.q, motion.dq, motion.ddq):
        assert values.shape == (len(motion.t), 2) and np.isfinite(values).all()
    assert given_ == ("ddq_b" in header)
