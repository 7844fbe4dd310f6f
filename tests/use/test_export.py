"""``ident export``: the robot's URDF with a physical fit's inertials, checked with pinocchio.

What is checked against what
----------------------------
Fit documents come from :mod:`fit_builders`: known, physically consistent standard parameters
(the model's nominal bodies replaced by random consistent ones, positive friction and rotor
inertia) with the base parameters they imply, as ``ident fit --estimator physical`` writes them.

(a) pinocchio's own URDF parser loads the exported file; its ``rnea`` (armature 0) equals our
    rigid-body torques ``Y @ p`` (friction and rotor columns zeroed) within 1e-9 of the largest
    torque, on the UR5 (bare URDF), the Panda (YAML over the URDF, fingers locked; pinocchio
    locks them at two positions: their links carry no mass any more), the KR15 (MDH model
    exported onto the URDF generated from it), a hand-written URDF and a URDF with a mimic joint
    (pinocchio's ``mimic=True`` projects it onto the actuated joints).
(b) The independent check: pinocchio's inverse dynamics of the exported URDF, with the joint
    ``damping``/``friction`` it parsed (``damping·dq + friction·sign(dq)``) and the armature
    noted in the file, equal ``ident torque`` of the same fit (1e-9).
(c) Everything else in the URDF is unchanged: the original and exported files are equal as XML
    once ``<inertial>`` and ``<dynamics>`` elements are removed, and every comment survives.
(d) Refusals are one-line errors (exit code 2): a fit without standard parameters, bodies that
    are not physically consistent, standard parameters that do not imply the fit's base
    parameters, a URDF of another robot or with another frame, a model with loops.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from fit_builders import consistent_parameters, ols_fit, physical_fit
from bundled_models import MIMIC
from cli_checks import one_line_error, run

from ident.errors import ModelError
from ident.use.export import ExportError, export_urdf, read_standard_parameters
from ident.estimation.result import FitResult
from ident.logs.csv_reader import write_columns_csv
from ident.models.model_file import load_model
from ident.estimation.inputs import setup_model
from ident.models.spatial import INERTIAL_NAMES, from_com

pin = pytest.importorskip("pinocchio")

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15"
PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
TOL = 1e-9


def rigid(reg) -> np.ndarray:
    """Mask of the regressor's rigid-body columns."""
    return np.array([c.name.rstrip("0123456789") in INERTIAL_NAMES for c in reg.columns])


def states(robot, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = np.array(robot.sampling_bounds()[0]).T
    return rng.uniform(lo, hi, (n, robot.dof)), rng.uniform(-2, 2, (n, robot.dof)), rng.uniform(-8, 8, (n, robot.dof))


def pin_model(urdf: Path, robot, lock: dict[str, float] | None = None):
    """pinocchio's model of a URDF (joints in ``lock`` fixed at their positions), gravity of ``robot``."""
    model = pin.buildModelFromUrdf(str(urdf))
    if lock:
        q_lock = pin.neutral(model)
        for name, value in lock.items():
            q_lock[model.joints[model.getJointId(name)].idx_q] = value
        model = pin.buildReducedModel(model, [model.getJointId(n) for n in lock], q_lock)
    model.gravity.linear = np.asarray(robot.gravity, dtype=float)
    return model


def pin_torques(model, names, q, dq, ddq, armature=None, friction=False) -> np.ndarray:
    """``rnea`` in our joint order (``names``); with ``friction`` the parsed URDF damping and
    friction are added; ``armature`` (our order) goes into ``model.armature``."""
    joints = [model.joints[model.getJointId(n)] for n in names]
    idx = np.array([j.idx_v for j in joints])
    assert len(idx) == model.nv  # every other joint is locked (or a mimic of one of these)
    data = model.createData()
    if armature is not None:
        model.armature[idx] = armature
    out = np.empty_like(q)
    for k in range(len(q)):
        qk, vk, ak = np.zeros(model.nq), np.zeros(model.nv), np.zeros(model.nv)
        for j, joint in enumerate(joints):  # a continuous joint's configuration is (cos q, sin q)
            qk[joint.idx_q:joint.idx_q + joint.nq] = [q[k, j]] if joint.nq == 1 else [np.cos(q[k, j]), np.sin(q[k, j])]
        vk[idx], ak[idx] = dq[k], ddq[k]
        tau = pin.rnea(model, data, qk, vk, ak)
        if friction:
            tau = tau + model.damping * vk + model.friction * np.sign(vk)
        out[k] = tau[idx]
    return out


def relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def export(fit: Path, urdf: Path, out: Path, *extra: object) -> bytes:
    res = run("export", fit, "--urdf", urdf, "--out", out, *extra)
    assert res.exit_code == 0, res.output
    return out.read_bytes()


def without_identified(data: bytes) -> str:
    """The URDF as canonical XML without ``<inertial>``, ``<dynamics>`` and comments."""
    root = ET.fromstring(data)
    for element in root:
        for child in [c for c in element if c.tag in ("inertial", "dynamics")]:
            index = list(element).index(child)
            if child.tail:  # text after the element stays where it was
                if index:
                    element[index - 1].tail = (element[index - 1].tail or "") + child.tail
                else:
                    element.text = (element.text or "") + child.tail
            element.remove(child)
    return ET.canonicalize(ET.tostring(root), strip_text=True)


def comments(data: bytes) -> list[bytes]:
    """The comments outside ``<inertial>`` and ``<dynamics>`` elements (those go with the element)."""
    outside = re.sub(rb"<inertial\b.*?</inertial>|<dynamics\b.*?/>", b"", data, flags=re.S)
    return re.findall(rb"<!--.*?-->", outside, flags=re.S)


@pytest.fixture(scope="module")
def ur5(ur5_urdf, tmp_path_factory):
    """UR5 from its bare URDF with rotor inertia, viscous and Coulomb friction; a physical fit
    of known consistent parameters and its export."""
    d = tmp_path_factory.mktemp("ur5")
    setup = setup_model(ur5_urdf, None, True)
    p = consistent_parameters(setup, np.random.default_rng(3))
    fit = physical_fit(setup, p, d / "fit.json")
    return setup, p, fit, export(fit, ur5_urdf, d / "identified.urdf"), d


def test_ur5_export_reproduces_rigid_body_torques(ur5) -> None:
    setup, p, _, _, d = ur5
    robot, reg = setup.robot, setup.regressor
    q, dq, ddq = states(robot, 300, 1)
    ours = reg.torques(q, dq, ddq, np.where(rigid(reg), p, 0.0))
    theirs = pin_torques(pin_model(d / "identified.urdf", robot), robot.actuated_names, q, dq, ddq)
    assert relative(theirs, ours) <= TOL
    # ident reads its own export back: the exported bodies are the identified ones
    again = load_model(d / "identified.urdf", frozenset(), False)
    back = np.concatenate([j.inertia for j in again.joints])
    assert np.allclose(back, p[rigid(reg)], rtol=0, atol=1e-12 * np.abs(p).max())


def test_ur5_inverse_dynamics_match_ident_torque(ur5, tmp_path) -> None:
    """The independent check: pinocchio with the exported URDF (its parsed damping and friction, and
    the noted armature) gives ``ident torque``'s feedforward torques."""
    setup, p, fit, data, d = ur5
    robot, reg = setup.robot, setup.regressor
    q, dq, ddq = states(robot, 300, 2)
    columns = {"t": np.arange(len(q)) * 1e-3}
    for prefix, values in (("q", q), ("dq", dq), ("ddq", ddq)):
        columns |= {f"{prefix}_{n}": values[:, j] for j, n in enumerate(robot.actuated_names)}
    write_columns_csv(tmp_path / "traj.csv", columns)
    res = run("torque", fit, "--trajectory", tmp_path / "traj.csv", "--out", tmp_path / "tau.csv")
    assert res.exit_code == 0 and "from the file" in res.output, res.output
    ours = pd.read_csv(tmp_path / "tau.csv")[[f"tau_{n}" for n in robot.actuated_names]].to_numpy()
    noted = {}
    text = data.decode()
    for name in robot.actuated_names:
        block = text[text.index(f'<joint name="{name}"'):]
        block = block[:block.index("</joint>")]
        noted[name] = float(re.search(r"ident: armature (\S+) ", block).group(1))
    armature = np.array([noted[n] for n in robot.actuated_names])
    assert np.allclose(armature, [p[reg.names.index(f"Ia{k}")] for k in range(1, 7)], rtol=1e-15)
    model = pin_model(d / "identified.urdf", robot)
    assert np.allclose(model.damping, [p[reg.names.index(f"Fv{k}")] for k in range(1, 7)], rtol=1e-15)
    theirs = pin_torques(model, robot.actuated_names, q, dq, ddq, armature=armature, friction=True)
    error = relative(theirs, ours)
    print(f"UR5: exported URDF (pinocchio rnea + damping + friction + armature) vs ident torque: {error:.2e}")
    assert error <= TOL


def test_ur5_export_keeps_everything_else(ur5, ur5_urdf) -> None:
    data = ur5[3]
    original = ur5_urdf.read_bytes()
    assert without_identified(data) == without_identified(original)
    assert all(c in data for c in comments(original))
    assert b"ident export: link inertials and joint dynamics identified by fit.json (estimator physical)" in data


def test_panda_yaml_over_urdf_with_locked_fingers(panda_yaml_session, tmp_path) -> None:
    model_dir = panda_yaml_session.parent
    setup = setup_model(panda_yaml_session, frozenset({"viscous", "coulomb"}), False)
    p = consistent_parameters(setup, np.random.default_rng(5))
    fit = physical_fit(setup, p, tmp_path / "fit.json")
    data = export(fit, model_dir / "panda.urdf", tmp_path / "identified.urdf")
    robot, reg = setup.robot, setup.regressor
    q, dq, ddq = states(robot, 200, 3)
    ours = reg.torques(q, dq, ddq, np.where(rigid(reg), p, 0.0))
    for opening in (0.0, 0.03):  # the fingers were identified with link 7: massless now, wherever they are
        model = pin_model(tmp_path / "identified.urdf", robot, dict.fromkeys(PANDA_FINGERS, opening))
        assert relative(pin_torques(model, robot.actuated_names, q, dq, ddq), ours) <= TOL
    for link in ("panda_hand", "panda_leftfinger", "panda_rightfinger"):
        block = data[data.index(f'<link name="{link}"'.encode()):]
        block = block[:block.index(b"</link>")]
        assert b"<inertial>" not in block and b"identified with link 'panda_link7'" in block
    assert without_identified(data) == without_identified((model_dir / "panda.urdf").read_bytes())


def test_mdh_model_onto_its_generated_urdf(tmp_path) -> None:
    """The KR15's MDH frames are its URDF's link frames (make_urdf.py), so its fit exports onto it."""
    setup = setup_model(KR15 / "model.yaml", None, None)
    p = consistent_parameters(setup, np.random.default_rng(7))
    fit = physical_fit(setup, p, tmp_path / "fit.json")
    export(fit, KR15 / "model.urdf", tmp_path / "identified.urdf")
    robot, reg = setup.robot, setup.regressor
    q, dq, ddq = states(robot, 200, 4)
    ours = reg.torques(q, dq, ddq, np.where(rigid(reg), p, 0.0))
    theirs = pin_torques(pin_model(tmp_path / "identified.urdf", robot), robot.actuated_names, q, dq, ddq)
    assert relative(theirs, ours) <= TOL


HANDMADE = """<?xml version="1.0" encoding="utf-8"?>
<!-- a hand-written arm: self-closing links, one-line inertials, a fixed tool, existing dynamics -->
<robot name='arm'>
  <link name="base"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="2"/>
    <dynamics damping="0.1" friction="0.2"/>
  </joint>
  <link name="l1"/>
  <joint name="j2" type="continuous">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0.2" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <link name="l2"><inertial><mass value="2"/><origin xyz="0.2 0 0"/><inertia ixx="0.01" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://arm/l2.stl"/></geometry></visual>
  </link>
  <joint name="tool_mount" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.4 0 0"/></joint>
  <link name="tool">
    <!-- the tool's CAD mass -->
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <transmission name="t1"><type>transmission_interface/SimpleTransmission</type></transmission>
  <gazebo reference="l2"><material>Gazebo/Blue</material></gazebo>
</robot>
"""


@pytest.fixture(scope="module")
def handmade(tmp_path_factory):
    d = tmp_path_factory.mktemp("arm")
    (d / "arm.urdf").write_text(HANDMADE, encoding="utf-8")
    setup = setup_model(d / "arm.urdf", None, None)
    p = consistent_parameters(setup, np.random.default_rng(11))
    return setup, p, physical_fit(setup, p, d / "fit.json"), d


def test_handmade_urdf_structure_and_torques(handmade) -> None:
    setup, p, fit, d = handmade
    data = export(fit, d / "arm.urdf", d / "identified.urdf")
    original = (d / "arm.urdf").read_bytes()
    assert data.startswith(b'<?xml version="1.0" encoding="utf-8"?>\n<!-- a hand-written arm')
    assert without_identified(data) == without_identified(original)
    assert all(c in data for c in comments(original))
    assert b'<mesh filename="package://arm/l2.stl"/>' in data and b"<gazebo reference=\"l2\">" in data
    text = data.decode()
    assert '<link name="l1">\n    <inertial>\n      <origin xyz=' in text  # a self-closing link opened
    tool = text[text.index('<link name="tool">'):]
    assert "<inertial>" not in tool[:tool.index("</link>")] and "identified with link 'l2'" in tool
    fv1, fc1 = (float(p[setup.regressor.names.index(n)]) for n in ("Fv1", "Fc1"))
    assert f'<dynamics damping="{fv1!r}" friction="{fc1!r}"/>' in text
    robot, reg = setup.robot, setup.regressor
    q, dq, ddq = states(robot, 200, 5)
    model = pin_model(d / "identified.urdf", robot)
    ours = reg.torques(q, dq, ddq, np.where(rigid(reg) | [c.name[:2] in ("Fv", "Fc") for c in reg.columns], p, 0.0))
    assert relative(pin_torques(model, robot.actuated_names, q, dq, ddq, friction=True), ours) <= TOL


def test_crlf_line_breaks_are_kept(handmade, tmp_path) -> None:
    _, _, fit, d = handmade
    (tmp_path / "crlf.urdf").write_bytes(HANDMADE.replace("\n", "\r\n").encode())
    data = export(fit, tmp_path / "crlf.urdf", tmp_path / "identified.urdf")
    assert data.count(b"\n") == data.count(b"\r\n") > HANDMADE.count("\n")
    assert without_identified(data) == without_identified((tmp_path / "crlf.urdf").read_bytes())




def test_coupled_mimic_joint(tmp_path) -> None:
    """A mimic joint's body is exported like any other; pinocchio (``mimic=True``) projects it
    onto the actuated joints as our coupled regressor does."""
    (tmp_path / "coupled.urdf").write_text(MIMIC)
    setup = setup_model(tmp_path / "coupled.urdf", None, None)
    assert setup.robot.actuated_names == ("a", "c")
    p = consistent_parameters(setup, np.random.default_rng(13))
    export(physical_fit(setup, p, tmp_path / "fit.json"), tmp_path / "coupled.urdf", tmp_path / "identified.urdf")
    model = pin.buildModelFromUrdf(str(tmp_path / "identified.urdf"), mimic=True)
    model.gravity.linear = np.asarray(setup.robot.gravity, dtype=float)
    robot, reg = setup.robot, setup.regressor
    q, dq, ddq = states(robot, 200, 6)
    ours = reg.torques(q, dq, ddq, np.where(rigid(reg), p, 0.0))
    assert relative(pin_torques(model, robot.actuated_names, q, dq, ddq), ours) <= TOL


def test_refuses_a_fit_without_standard_parameters(handmade, tmp_path) -> None:
    setup, p, _, d = handmade
    fit = ols_fit(setup, p, tmp_path / "ols.json")
    one_line_error(run("export", fit, "--urdf", d / "arm.urdf", "--out", tmp_path / "x.urdf"),
                   "(ols) has no standard parameters", "fit with --estimator physical")
    assert not (tmp_path / "x.urdf").exists()


@pytest.mark.parametrize(("body", "fragment"), [
    (from_com(-0.5, [0.1, 0, 0], np.diag([0.01, 0.01, 0.01])), "not physically consistent: j2 (smallest pseudo-inertia eigenvalue"),
    (from_com(1.0, [0.1, 0, 0], np.diag([0.01, 0.01, 0.05])), "not physically consistent: j2 (smallest pseudo-inertia eigenvalue"),  # triangle inequality
])
def test_refuses_inconsistent_bodies(handmade, tmp_path, body, fragment) -> None:
    setup, p, _, d = handmade
    bad = p.copy()
    bad[[setup.regressor.names.index(f"{n}2") for n in INERTIAL_NAMES]] = body
    fit = physical_fit(setup, bad, tmp_path / "bad.json")
    one_line_error(run("export", fit, "--urdf", d / "arm.urdf", "--out", tmp_path / "x.urdf"), fragment,
                   "no mass distribution has them")


def test_refuses_negative_friction_and_edited_documents(handmade, tmp_path) -> None:
    setup, p, _, d = handmade
    bad = p.copy()
    bad[setup.regressor.names.index("Fv2")] = -0.3
    fit = physical_fit(setup, bad, tmp_path / "neg.json")
    one_line_error(run("export", fit, "--urdf", d / "arm.urdf", "--out", tmp_path / "x.urdf"), "negative Fv2 = -0.3")
    fit = physical_fit(setup, p, tmp_path / "edited.json")
    doc = json.loads(fit.read_text())
    doc["standard_parameters"][5]["value"] *= 1.5  # ZZ1: the base parameter ZZ1R no longer follows
    fit.write_text(json.dumps(doc))
    one_line_error(run("export", fit, "--urdf", d / "arm.urdf", "--out", tmp_path / "x.urdf"), "imply", "mixes two fits")
    doc["standard_parameters"][3]["value"] = "heavy"
    fit.write_text(json.dumps(doc))
    one_line_error(run("export", fit, "--urdf", d / "arm.urdf", "--out", tmp_path / "x.urdf"),
                   "standard_parameters[3].value: expected a number")


def test_refuses_a_urdf_of_another_robot_or_frame(handmade, ur5_urdf, tmp_path) -> None:
    _, _, fit, d = handmade
    one_line_error(run("export", fit, "--urdf", ur5_urdf, "--out", tmp_path / "x.urdf"),
                   "has no moving joint(s) ['j1', 'j2'] of the fit's model")
    moved = tmp_path / "moved.urdf"
    moved.write_text(HANDMADE.replace('<origin xyz="0.1 0 0.2"', '<origin xyz="0.1 0 0.25"'))
    one_line_error(run("export", fit, "--urdf", moved, "--out", tmp_path / "x.urdf"), "joint 'j2' has another pre-motion frame")
    prismatic = tmp_path / "prismatic.urdf"
    prismatic.write_text(HANDMADE.replace('name="j2" type="continuous"', 'name="j2" type="prismatic"'))
    one_line_error(run("export", fit, "--urdf", prismatic, "--out", tmp_path / "x.urdf"), "joint 'j2' is prismatic in the URDF")
    assert not (tmp_path / "x.urdf").exists()


def test_output_rules(handmade) -> None:
    _, _, fit, d = handmade
    one_line_error(run("export", fit, "--urdf", d / "arm.urdf", "--out", d / "arm.urdf", "--force"), "is an input")
    export(fit, d / "arm.urdf", d / "again.urdf")
    one_line_error(run("export", fit, "--urdf", d / "arm.urdf", "--out", d / "again.urdf"), "already exists", "--force")
    export(fit, d / "arm.urdf", d / "again.urdf", "--force")


def test_refuses_a_model_with_loops(tmp_path) -> None:
    setup = setup_model(ROOT / "datasets" / "five_bar" / "model.yaml", None, None)
    fit = physical_fit(setup, setup.regressor.nominal, tmp_path / "fit.json")
    one_line_error(run("export", fit, "--urdf", KR15 / "model.urdf", "--out", tmp_path / "x.urdf"), "loop closures")


# -- the text edits on odd but valid (or broken) URDF text -------------------------------------------
_SNIPPETS = ("<!-- a > b - c -->", "<?tool hint?>", "<![CDATA[ <inertial> ]]>", " ", "\n\t\t", "", "<x/>")


@st.composite
def reformatted(draw) -> str:
    """The hand-written URDF with its formatting changed: blanks between tags, quotes, comments,
    processing instructions and CDATA where a tag ends, self-closing links opened, an attribute
    holding '>', sometimes a stray byte."""
    text = HANDMADE
    if draw(st.booleans()):
        text = text.replace('"', "'")
    if draw(st.booleans()):
        text = text.replace('<link name="l1"/>', draw(st.sampled_from(['<link name="l1"></link>', "<link name='l1' ></link>",
                                                                       '<link note="a>b" name="l1"/>'])))
    inside = text.index(">", text.index("<robot")) + 1, text.index("</robot>")
    ends = [k + 1 for k, c in enumerate(text) if c == ">" and inside[0] <= k + 1 <= inside[1]]
    for at in sorted(draw(st.lists(st.sampled_from(ends), max_size=4, unique=True)), reverse=True):
        text = text[:at] + draw(st.sampled_from(_SNIPPETS)) + text[at:]
    if draw(st.integers(0, 9)) == 0:
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.sampled_from(["<", "&", '"', ">", "\x00"])) + text[at:]
    return text


@settings(max_examples=120, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=reformatted())
def test_edits_keep_any_formatting(handmade, tmp_path, text) -> None:
    """Whatever the formatting, the export is well-formed, changes only inertials and dynamics,
    and reads back as the identified bodies; broken XML is a one-line error."""
    setup, p, fit, _ = handmade
    path = tmp_path / "reformatted.urdf"
    path.write_text(text, encoding="utf-8")
    standard = read_standard_parameters(FitResult.from_dict(json.loads(fit.read_text())))
    try:
        data = export_urdf(setup.robot, setup.regressor, standard, path, "fit.json")
    except (ModelError, ExportError) as exc:
        assert len(str(exc).splitlines()) == 1 and str(path) in str(exc), str(exc)
        event("refused")
        return
    event("exported")
    assert without_identified(data) == without_identified(path.read_bytes())
    assert all(c in data for c in comments(path.read_bytes()))
    (tmp_path / "out.urdf").write_bytes(data)
    back = load_model(tmp_path / "out.urdf", frozenset(), False)
    assert np.allclose(np.concatenate([j.inertia for j in back.joints]), p[rigid(setup.regressor)], rtol=0, atol=1e-12)
