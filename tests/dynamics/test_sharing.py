"""``share:``: identical legs (or repeated sub-chains) with one parameter set (seed 001, Table I).

* The shared regressor is the unshared one with the shared columns summed, checked by summing
  the unshared columns by hand (joint by joint through the legs' lists, not through ``S``).
* ``datasets/isoglide4_t3r1/model_shared.yaml`` (link frames rewritten so corresponding bodies
  have equal local parameters) is the machine of ``model.yaml``: equal torques at the nominal
  parameters along a motion.
* Closed form: two identical planar 2R arms (the five-bar's, as a tree) have 6 rigid base
  parameters each (ZZ1R, MX1R, MY1R, ZZ2R, MX2R, MY2: planar arm, gravity in the plane); shared,
  the pair has 6, not 12 (their regressors act on different rows with one parameter set).
  Friction acts in each joint's own row: 6 friction columns stay 6 when only inertia is shared,
  3 when friction is too; a shared Coulomb level sticks both joints in ``ident simulate``.
* A simulated log of the shared Isoglide is identified within ±3σ of the truth.
* Bad declarations: one-line errors naming the file and the key, exit code 2 from the CLI; any
  value of ``share:`` (hypothesis) loads or is such an error.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli_checks import one_line_error, run
from ident.dynamics.base import base_parameters, sample_reachable
from ident.dynamics.regressor import build_regressor
from ident.errors import ModelError
from ident.models.model_file import load_model
from ident.motion.stick_slip import Coulomb

ROOT = Path(__file__).resolve().parents[2]
ISO = ROOT / "datasets" / "isoglide4_t3r1"
SHARED = ISO / "model_shared.yaml"
FIVE_BAR_URDF = ROOT / "datasets" / "five_bar" / "tree.urdf"


def _without_share(tmp_path: Path) -> Path:
    data = yaml.safe_load(SHARED.read_text())
    del data["share"]
    path = tmp_path / "unshared.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_shared_regressor_sums_the_unshared_columns(tmp_path: Path) -> None:
    shared_robot, robot = load_model(SHARED), load_model(_without_share(tmp_path))
    shared, full = build_regressor(shared_robot, compile=False), build_regressor(robot, compile=False)
    q_free, dq, ddq = sample_reachable(full.loops, robot.sampling_bounds(), 12, np.random.default_rng(3))
    y_full, y_shared = full.at(q_free, dq, ddq), shared.at(q_free, dq, ddq)
    legs = yaml.safe_load(SHARED.read_text())["legs"]
    chains = [[j["name"] for j in leg["joints"]] for leg in legs]
    index = {name: k + 1 for k, name in enumerate(robot.joint_names)}
    expected = []
    for column in shared.columns:
        kind = column.name.rstrip("0123456789")
        chain = next((c for c in chains if column.joint in c), None)
        joints = [c[chain.index(column.joint)] for c in chains] if chain and kind in (
            "XX", "XY", "XZ", "YY", "YZ", "ZZ", "MX", "MY", "MZ", "M") else [column.joint]
        expected.append(sum(y_full[..., full.names.index(f"{kind}{index[j]}")] for j in joints))
    assert len(shared.names) == len(full.names) - 3 * 3 * 10  # three legs' three bodies fold into the first's
    scale = np.abs(y_full).max()
    np.testing.assert_allclose(y_shared, np.stack(expected, axis=-1), rtol=0, atol=1e-12 * scale)


def test_shared_file_is_the_machine_of_model_yaml() -> None:
    t = np.linspace(0.0, 2.0, 400)[:, None]
    amp, w = np.array([0.04, -0.03, 0.02, 0.02]), np.array([1.3, 1.7, 2.1, 2.9])
    q, dq, ddq = amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w**2 * np.sin(w * t)
    torques = []
    for path in (ISO / "model.yaml", SHARED):
        reg = build_regressor(load_model(path), compile=False)
        torques.append(reg.torques(q, dq, ddq, reg.nominal))
    # passive joints solved to 1e-12 by Newton; the torques (up to ~2e3 N) agree far below any modelling digit
    np.testing.assert_allclose(torques[1], torques[0], rtol=0, atol=1e-9 * np.abs(torques[0]).max())


def _five_bar_tree(tmp_path: Path, terms: str | None) -> Path:
    """The five-bar's two arms as a tree, each joint with viscous friction, the cranks also with
    Coulomb (equal values in both arms), sharing ``terms`` (``None``: nothing)."""
    shutil.copy(FIVE_BAR_URDF, tmp_path / "tree.urdf")
    text = "urdf: tree.urdf\ngravity: [0, -9.81, 0]\njoints:\n" + "".join(
        f"  - {{name: {j}, friction: {{viscous: 0.01{', coulomb: 0.05' if j.startswith('crank') else ''}}}}}\n"
        for j in ("crank1", "distal1", "crank2", "distal2"))
    if terms is not None:
        text += f"share:\n  - chains: [[crank1, distal1], [crank2, distal2]]\n    terms: [{terms}]\n"
    path = tmp_path / f"arms_{terms}.yaml"
    path.write_text(text)
    return path


def test_two_identical_planar_arms_have_the_base_parameters_of_one(tmp_path: Path) -> None:
    counts = {}
    for terms in (None, "inertia"):
        robot = load_model(_five_bar_tree(tmp_path, terms), friction=frozenset(), rotor_inertia=False)
        counts[terms] = base_parameters(build_regressor(robot, compile=False), robot.sampling_bounds())
    assert counts[None].count == 12
    assert counts["inertia"].count == 6
    assert {n.rstrip("R").rstrip("0123456789") for n in counts["inertia"].names} == {"ZZ", "MX", "MY"}


@pytest.mark.parametrize(("terms", "count"), [(None, 12 + 6), ("inertia", 6 + 6), ("inertia, friction", 6 + 3)])
def test_shared_friction_counts_once(tmp_path: Path, terms: str | None, count: int) -> None:
    """Each joint's friction acts in its own row only: 6 friction columns (Fv at all four
    joints, Fc at the cranks) stay independent, shared they are 3."""
    robot = load_model(_five_bar_tree(tmp_path, terms))
    assert base_parameters(build_regressor(robot, compile=False), robot.sampling_bounds()).count == count


def test_a_shared_coulomb_level_sticks_every_joint_sharing_it(tmp_path: Path) -> None:
    reg = build_regressor(load_model(_five_bar_tree(tmp_path, "inertia, friction")), compile=False)
    coulomb = Coulomb.of(reg, reg.nominal)
    cranks = [reg.joint_names.index(j) for j in ("crank1", "crank2")]
    np.testing.assert_array_equal(coulomb.up[cranks], [0.05, 0.05])
    np.testing.assert_array_equal(coulomb.down[cranks], [0.05, 0.05])
    assert not coulomb.rest[[reg.names.index(n) for n in reg.names if n.startswith("Fc")]].any()


def test_round_trip_on_a_simulated_shared_log(tmp_path: Path) -> None:
    log, fit = tmp_path / "log.mcap", tmp_path / "fit.json"
    res = run("simulate", SHARED, "--trajectory", "multisine", "--duration", 20, "--seed", 4, "--torque-noise", 0.01,
              "--position-noise", 1e-5, "--encoder-counts", 1048576, "--out", log)
    assert res.exit_code == 0, res.output
    res = run("fit", log, "--model", SHARED, "--estimator", "wls", "--out", fit)
    assert res.exit_code == 0, res.output
    rows = json.loads(fit.read_text())["parameters"]
    assert len(rows) == 20
    z = {r["name"]: (r["value"] - r["nominal"]) / r["std"] for r in rows}
    assert all(abs(v) <= 3.0 for v in z.values()), z


_BAD = [
    ("share: [{legs: [leg1, legX]}]", "share[0].legs", "unknown leg 'legX'"),
    ("share: [{legs: [leg1, leg2], terms: [inertia, mass]}]", "share[0].terms", "expected distinct names"),
    ("share: [{legs: [leg1, leg2]}, {legs: [leg2, leg3]}]", "share[1].legs", "'q12' (leg 'leg2') is shared in share[0]"),
    ("share: [{chains: [[q11, q21, q31], [q12, q22]]}]", "share[0]", "chain 1 has 2 joints, chain 0 has 3"),
    ("share: [{chains: [[q11, q21], [q22, q12]]}]", "share[0]", "joint 'q22' is revolute"),
    ("share: [{legs: [leg1, leg2], terms: [friction]}]", "share[0]", "joint 'q12' has friction coulomb = 15"),
    ("share: [{legs: [leg1]}]", "share[0].legs", "at least two"),
    ("share: {legs: [leg1, leg2]}", "share", "non-empty list"),
    ("share: [{legs: [leg1, leg2], chains: [[q11], [q12]]}]", "share[0]", "either legs"),
]


@pytest.mark.parametrize(("declaration", "key", "message"), _BAD)
def test_bad_declarations_are_one_line_errors(tmp_path: Path, declaration: str, key: str, message: str) -> None:
    text = re.sub(r"^share:\n(  .*\n)+", "", SHARED.read_text(), flags=re.M) + declaration + "\n"
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ModelError) as err:
        load_model(path)
    assert str(err.value).startswith(f"{path}: {key}: ") and message in str(err.value), str(err.value)
    assert "\n" not in str(err.value)
    one_line_error(run("model", path), key, message)


def test_legs_written_in_other_frames_are_refused_with_leg_joint_and_parameter(tmp_path: Path) -> None:
    path = tmp_path / "iso.yaml"
    path.write_text((ISO / "model.yaml").read_text() + "share: [{legs: [leg1, leg2, leg3, leg4]}]\n")
    one_line_error(run("model", path), "share[0]", "leg 'leg2'", "joint 'q22'", "XX = 0.05", "'q21'")


_WORDS = st.sampled_from(["leg1", "leg2", "leg3", "leg4", "legX", "q11", "q21", "q12", "q22", "platform_x", "inertia",
                          "drive", "friction", "spring", "compensator", "mass", "legs", "chains", "terms", "name", ""])
_JUNK = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True), _WORDS),
                     lambda inner: st.one_of(st.lists(inner, max_size=4),
                                             st.dictionaries(st.sampled_from(["legs", "chains", "terms", "name", "x"]),
                                                             inner, max_size=3)), max_leaves=12)


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(share=_JUNK)
def test_any_share_value_loads_or_is_a_one_line_error(tmp_path: Path, share: object) -> None:
    data = yaml.safe_load(SHARED.read_text())
    data["share"] = share
    path = tmp_path / "fuzz.yaml"
    path.write_text(yaml.safe_dump(data))
    try:
        robot = load_model(path)
    except ModelError as exc:
        assert str(exc).startswith(f"{path}: share") and "\n" not in str(exc), str(exc)
        return
    assert share is None or robot.share  # a value that loads declares groups
