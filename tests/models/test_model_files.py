"""Model-file readers and the ``ident model`` command against bad, mangled and random input.

What is checked against what
----------------------------
* **Property tests** (hypothesis, derandomised, no example database): starting from a valid
  MDH YAML document, a valid small URDF and a YAML file over that URDF, apply random mutations
  (delete a field or list item, replace a value by a wrong type, a string, NaN/inf, a negative
  mass, an unknown joint type, a dangling antecedent, add unknown fields; cut the file short;
  flip/insert bytes; random bytes; XML elements and attributes removed or garbled).
  :func:`ident.load_model` must then either return a model whose numbers are all finite (unit
  joint axes, proper rotations) or raise :class:`ident.errors.ModelError` with a one-line
  message that names the file. Any other exception fails the test.
* **Explicit cases** for each kind of defect, asserting the message names the field.
* **CLI** through ``typer.testing.CliRunner`` on ``cli.app``: exit code 2 and one ``error:``
  line on stderr for bad files (no traceback); the ``--json`` document (schema
  ``ident.model/1``) against the library's own base parameters; ``--out``/``--force``; and
  ``--friction``/``--rotor-inertia`` against the UR5 base counts cross-checked with pinocchio in
  ``test_base_parameters.py`` (36 rigid, 40 with rotor inertia, 48 with the bare URDF's
  default viscous + Coulomb friction, 54 with offsets too, 58 with everything).

Defects found while writing this module are pinned by regression tests; the property
strategies draw from the whole input space (huge numbers, line breaks, overlong names).
"""

from __future__ import annotations

import copy
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ident import load_model
from ident.errors import ModelError



FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

# -- valid inputs -------------------------------------------------------------------------------
VALID_MDH: dict[str, Any] = {
    "name": "fuzz arm",
    "gravity": [0.0, 0.0, -9.81],
    "joints": [
        {"name": "j1", "antecedent": "base", "type": "revolute", "alpha": 0.0, "d": 0.0, "theta": 0.0, "r": 0.4,
         "limits": {"position": [-3.0, 3.0], "velocity": 2.0, "acceleration": 10.0, "torque": 100.0},
         "inertia": {"XX": 0.1, "XY": 0.0, "XZ": 0.0, "YY": 0.1, "YZ": 0.0, "ZZ": 0.2,
                     "MX": 0.1, "MY": 0.0, "MZ": 0.3, "M": 5.0},
         "drive": {"gear_ratio": 100.0, "torque_constant": 0.5, "rotor_inertia": 0.01},
         "friction": {"viscous": 0.5, "coulomb": 1.0}},
        {"name": "j2", "antecedent": "j1", "type": "revolute", "alpha": "pi/2", "d": 0.1, "theta": "-pi/2", "r": 0.0,
         "inertia": {"mass": 3.0, "com": [0.2, 0.0, 0.0], "inertia_com": [0.01, 0.0, 0.0, 0.02, 0.0, 0.02]},
         "spring": {"stiffness": 20.0, "rest": 0.1},
         "friction": {"coulomb_positive": 0.3, "coulomb_negative": 0.4, "offset": 0.0}},
        {"name": "tool", "alpha": 0.0, "theta": 0.0, "r": 0.0, "antecedent": "j2", "type": "fixed", "d": 0.3, "inertia": {"mass": 0.5}},
        {"name": "slide", "theta": 0.0, "r": 0.0, "antecedent": "j2", "type": "prismatic", "alpha": 0.0, "d": 0.5,
         "limits": {"position": [0.0, 0.3]}, "inertia": {"M": 1.0},
         "drive": {"gear_ratio": 2.0, "motor_inertia": 0.001}},
        {"name": "j4", "alpha": 0.0, "d": 0.0, "theta": 0.0, "r": 0.0, "antecedent": "tool", "type": "revolute", "gamma": 0.1, "b": 0.2,
         "coupled": {"to": {"j2": -1.0}, "offset": 0.2}},
    ],
}

VALID_URDF = """<robot name="fuzzbot">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0.01 0.02 0.1" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.03" ixy="0.001" ixz="0.002" iyy="0.04" iyz="0.003" izz="0.05"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.2 0.0 0.0" rpy="0 1.5708 0"/><mass value="1.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <link name="tool"><inertial><mass value="0.3"/><inertia ixx="0.001" iyy="0.001" izz="0.001"/></inertial></link>
  <link name="finger"><inertial><mass value="0.1"/><inertia ixx="0.0001" iyy="0.0001" izz="0.0001"/></inertial></link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/><origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="80" velocity="2.1"/>
  </joint>
  <joint name="j2" type="continuous">
    <parent link="l1"/><child link="l2"/><origin xyz="0 0.1 0.2" rpy="-1.5707963267948966 0 0"/><axis xyz="0 1 1"/>
  </joint>
  <joint name="flange" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.4 0 0"/></joint>
  <joint name="grip" type="prismatic">
    <parent link="tool"/><child link="finger"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/><mimic joint="j2" multiplier="0.01" offset="0.0"/>
  </joint>
</robot>
"""

#: YAML over the URDF above (written as ``fuzzbot.urdf`` next to it).
VALID_OVER_URDF: dict[str, Any] = {
    "urdf": "fuzzbot.urdf",
    "gravity": [0.0, 0.0, -9.81],
    "joints": [
        {"name": "j1", "friction": {"viscous": 0.1, "coulomb": 0.5}, "drive": {"rotor_inertia": 0.05},
         "limits": {"acceleration": 15.0}},
        {"name": "j2", "spring": {"stiffness": 3.0}},
        {"name": "grip", "locked": 0.01},
    ],
}


# -- checking one load ----------------------------------------------------------------------------
def check_load(path: Path, also_named: tuple[Path, ...] = ()):
    """Load ``path``: a sane model or a one-line ModelError naming the file; returns either."""
    try:
        robot = load_model(path)
    except ModelError as exc:
        message = str(exc)
        assert len(message.splitlines()) == 1 and "\n" not in message, f"multi-line message: {message!r}"
        assert message.strip(), "empty message"
        assert any(str(p) in message for p in (path, *also_named)), f"message does not name the file: {message!r}"
        return exc
    assert robot.joints, "a loaded model has joints"
    assert np.all(np.isfinite(robot.gravity))
    for joint in robot.joints:
        for label in ("rotation", "translation", "axis", "inertia"):
            value = getattr(joint, label)
            assert np.all(np.isfinite(value)), f"{joint.name}.{label} = {value}"
        assert np.linalg.norm(joint.axis) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(joint.rotation @ joint.rotation.T, np.eye(3), atol=1e-9)
        assert joint.inertia[9] >= 0, f"{joint.name}: negative mass"
        for value in (*joint.friction.terms.values(), joint.drive.rotor_inertia, joint.drive.gear_ratio):
            assert math.isfinite(value)
    g, c = robot.coupling_matrix
    assert np.all(np.isfinite(g)) and np.all(np.isfinite(c))
    return robot


def test_valid_inputs_load(tmp_path):
    """The starting points of the mutations are valid (else the fuzzing tests nothing)."""
    yaml_path = tmp_path / "arm.yaml"
    yaml_path.write_text(yaml.safe_dump(VALID_MDH, sort_keys=False))
    robot = check_load(yaml_path)
    assert robot.joint_names == ("j1", "j2", "slide", "j4")
    assert robot.dof == 3 and not robot.joints[3].actuated
    assert robot.joints[2].type == "prismatic"
    urdf_path = tmp_path / "fuzzbot.urdf"
    urdf_path.write_text(VALID_URDF)
    robot = check_load(urdf_path)
    assert robot.joint_names == ("j1", "j2", "grip") and robot.dof == 2
    over = tmp_path / "over.yaml"
    over.write_text(yaml.safe_dump(VALID_OVER_URDF))
    robot = check_load(over)
    assert robot.joint_names == ("j1", "j2") and robot.joints[0].drive.model_rotor_inertia


# -- strategies --------------------------------------------------------------------------------------
def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path into a nested dict/list document (the root excluded)."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in items:
        out.append(prefix + (key,))
        out += _paths(child, prefix + (key,))
    return out


def _parent(doc: Any, path: tuple) -> Any:
    for key in path[:-1]:
        doc = doc[key]
    return doc


_FLOATS = st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.sampled_from([math.nan, math.inf, -math.inf, -0.0]))
BAD_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.sampled_from([10**400, -(10**309), 2**1024]),
    _FLOATS,
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12),
    st.sampled_from([
        "abc", "pi/0", "1e999", "nan", "-inf", "pi*pi/2", "2**1000", "__import__('os')", "(" * 300 + "1" + ")" * 300,
        "-" * 5000 + "1", "spherical", "floating", "fixed", "prismatic", "base", "nowhere", "j1", "j4", "tool", "",
        "   ", "0", "-5", "1.5708", "[1, 2]", "{a: 1}",
    ]),
    st.lists(_FLOATS, max_size=4),
    st.lists(st.text(max_size=3), max_size=3),
    st.dictionaries(st.sampled_from(["to", "offset", "mass", "M", "x", "j1", "j2", "stiffness"]), _FLOATS, max_size=3),
)


@st.composite
def mutated_document(draw, valid: dict[str, Any]) -> dict[str, Any]:
    doc = copy.deepcopy(valid)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = _parent(doc, path)
        op = draw(st.sampled_from(["delete", "replace", "replace", "add_field", "targeted"]))
        if op == "delete":
            del parent[path[-1]]
        elif op == "replace":
            parent[path[-1]] = draw(BAD_VALUES)
        elif op == "add_field" and isinstance(parent, dict):
            parent[draw(st.sampled_from(["aplha", "mass", "type", "urdf", "joints", "coupled", "locked"]))] = draw(BAD_VALUES)
        elif op == "targeted" and isinstance(doc.get("joints"), list) and doc["joints"]:
            joint = draw(st.sampled_from(doc["joints"]))
            if not isinstance(joint, dict):
                continue
            kind = draw(st.sampled_from(["mass", "M", "type", "antecedent", "coupled", "position"]))
            if kind == "mass":
                joint["inertia"] = {"mass": draw(st.floats(-1e6, -1e-9)), "com": [0.0, 0.0, 0.0]}
            elif kind == "M":
                joint["inertia"] = {"M": draw(st.floats(-1e6, -1e-9))}
            elif kind == "type":
                joint["type"] = draw(st.sampled_from(["spherical", "planar", "floating", "Revolute", "continuous", ""]))
            elif kind == "antecedent":
                joint["antecedent"] = draw(st.sampled_from(["nowhere", "j4", "slide", joint.get("name", "x"), 7, None]))
            elif kind == "coupled":
                joint["coupled"] = {"to": {draw(st.sampled_from(["j1", "j2", "j4", "tool", "nowhere"])): draw(_FLOATS)}}
            else:
                joint["limits"] = {"position": draw(st.lists(_FLOATS, min_size=0, max_size=3))}
    return doc


@st.composite
def mangled_bytes(draw, valid: bytes) -> bytes:
    op = draw(st.sampled_from(["truncate", "flip", "insert", "random"]))
    data = bytearray(valid)
    if op == "truncate":
        return bytes(data[: draw(st.integers(0, len(data) - 1))])
    if op == "random":
        return draw(st.binary(max_size=600))
    for _ in range(draw(st.integers(1, 8))):
        at = draw(st.integers(0, len(data) - 1))
        byte = draw(st.sampled_from(list(b"<>/\"'=:-[]{}#&*!|,. \n\t0123456789ex") + [0xFF, 0xC3]))
        if op == "flip":
            data[at] = byte
        else:
            data.insert(at, byte)
    return bytes(data)


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("fuzz")
    (directory / "fuzzbot.urdf").write_text(VALID_URDF)
    return directory


# -- property tests ------------------------------------------------------------------------------------
@FUZZ
@given(doc=mutated_document(VALID_MDH))
def test_fuzz_mdh_document(fuzz_dir, doc):
    path = fuzz_dir / "mdh.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True), encoding="utf-8")
    check_load(path)


@FUZZ
@given(doc=mutated_document(VALID_OVER_URDF))
def test_fuzz_yaml_over_urdf(fuzz_dir, doc):
    path = fuzz_dir / "over.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True), encoding="utf-8")
    check_load(path, also_named=(fuzz_dir / "fuzzbot.urdf",))


@FUZZ
@given(data=mangled_bytes(yaml.safe_dump(VALID_MDH, sort_keys=False).encode()))
def test_fuzz_yaml_bytes(fuzz_dir, data):
    path = fuzz_dir / "bytes.yaml"
    path.write_bytes(data)
    check_load(path)


@FUZZ
@given(data=mangled_bytes(VALID_URDF.encode()))
def test_fuzz_urdf_bytes(fuzz_dir, data):
    path = fuzz_dir / "bytes.urdf"
    path.write_bytes(data)
    check_load(path)


_ATTRIBUTE_VALUES = st.one_of(
    st.sampled_from(["", "abc", "nan", "inf", "-1", "0 0", "0 0 0 0", "1e999 0 0", "0 0 0", "pi/2 0 0", "l1", "base",
                     "nowhere", "j1", "j2", "grip", "floating", "planar", "fixed", "continuous", "-2.0"]),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=10),
    st.lists(_FLOATS.map(repr), min_size=1, max_size=4).map(" ".join),
)


@st.composite
def mutated_urdf(draw) -> str:
    root = ET.fromstring(VALID_URDF)
    for _ in range(draw(st.integers(1, 3))):
        elements = list(root.iter())
        el = draw(st.sampled_from(elements))
        op = draw(st.sampled_from(["drop_attribute", "set_attribute", "remove_child", "rename_tag", "duplicate"]))
        if op == "drop_attribute" and el.attrib:
            del el.attrib[draw(st.sampled_from(sorted(el.attrib)))]
        elif op == "set_attribute":
            names = sorted(el.attrib) + ["type", "name", "value", "xyz", "rpy", "link", "joint", "multiplier"]
            el.set(draw(st.sampled_from(names)), draw(_ATTRIBUTE_VALUES))
        elif op == "remove_child" and len(el):
            el.remove(draw(st.sampled_from(list(el))))
        elif op == "rename_tag" and el is not root:
            el.tag = draw(st.sampled_from(["joint", "link", "inertial", "mass", "origin", "axis", "limit", "mimic", "foo"]))
        elif op == "duplicate" and el is not root and len(root):
            root.append(copy.deepcopy(draw(st.sampled_from(list(root)))))
    return ET.tostring(root, encoding="unicode")


@FUZZ
@given(text=mutated_urdf())
def test_fuzz_urdf_structure(fuzz_dir, text):
    path = fuzz_dir / "mutated.urdf"
    path.write_text(text, encoding="utf-8")
    check_load(path)


# -- explicit cases -------------------------------------------------------------------------------
def _mdh_with(tmp_path: Path, change) -> Path:
    doc = copy.deepcopy(VALID_MDH)
    change(doc)
    path = tmp_path / "case.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _expect_error(path: Path, *fragments: str) -> str:
    with pytest.raises(ModelError) as info:
        load_model(path)
    message = str(info.value)
    assert len(message.splitlines()) == 1 and "\n" not in message, f"multi-line message: {message!r}"
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def _set(path: tuple, value):
    def change(doc):
        _parent(doc, path)[path[-1]] = value
    return change


def _delete(path: tuple):
    def change(doc):
        del _parent(doc, path)[path[-1]]
    return change


MDH_CASES = {
    # missing fields
    "missing joints": (_delete(("joints",)), ["joints", "missing"]),
    "missing joint name": (_delete(("joints", 1, "name")), ["joints[1].name", "missing"]),
    "missing mass with com": (_set(("joints", 2, "inertia"), {"com": [0.1, 0, 0]}), ["inertia.mass", "missing"]),
    "empty coupling": (_set(("joints", 4, "coupled"), {"offset": 0.1}), ["coupled.to", "missing"]),
    # wrong types
    "alpha not a number": (_set(("joints", 1, "alpha"), "abc"), ["joints[1] (j2).alpha", "'abc'"]),
    "alpha NaN": (_set(("joints", 1, "alpha"), math.nan), ["alpha", "finite"]),
    "d inf": (_set(("joints", 0, "d"), math.inf), ["(j1).d", "finite"]),
    "d boolean": (_set(("joints", 0, "d"), True), ["(j1).d", "True"]),
    "gravity a string": (_set(("gravity",), "down"), ["gravity", "list of 3"]),
    "gravity two numbers": (_set(("gravity",), [0.0, -9.81]), ["gravity", "list of 3"]),
    "joints a mapping": (_set(("joints",), {"name": "j1"}), ["joints", "non-empty list"]),
    "joint a string": (_set(("joints", 0), "j1"), ["joints[0]", "mapping"]),
    "friction a list": (_set(("joints", 0, "friction"), [0.5, 1.0]), ["friction", "mapping"]),
    "limits position scalar": (_set(("joints", 0, "limits", "position"), 3.0), ["limits.position", "list of 2"]),
    "limits inverted": (_set(("joints", 0, "limits", "position"), [1.0, -1.0]), ["limits.position", "lower < upper"]),
    "velocity negative": (_set(("joints", 0, "limits", "velocity"), -1.0), ["limits.velocity", "> 0"]),
    "unknown field": (_set(("joints", 0, "aplha"), 0.0), ["aplha", "unknown field"]),
    "both coulomb kinds": (_set(("joints", 1, "friction", "coulomb"), 1.0), ["friction.coulomb", "excludes"]),
    "non-PSD inertia": (_set(("joints", 1, "inertia", "inertia_com"), [0.01, 0.5, 0, 0.02, 0, 0.02]),
                        ["inertia_com", "positive semi-definite"]),
    # negative masses
    "negative M": (_set(("joints", 0, "inertia", "M"), -5.0), ["(j1).inertia.M", "≥ 0"]),
    "negative mass": (_set(("joints", 1, "inertia", "mass"), -3.0), ["(j2).inertia.mass", "≥ 0"]),
    "negative rotor inertia": (_set(("joints", 0, "drive", "rotor_inertia"), -0.1), ["drive.rotor_inertia", "≥ 0"]),
    # joint types and tree structure
    "unknown joint type": (_set(("joints", 1, "type"), "spherical"), ["(j2).type", "spherical", "revolute"]),
    "dangling antecedent": (_set(("joints", 1, "antecedent"), "nowhere"), ["(j2).antecedent", "'nowhere'", "earlier joint"]),
    "later antecedent": (_set(("joints", 0, "antecedent"), "j2"), ["(j1).antecedent", "'j2'"]),
    "duplicate name": (_set(("joints", 3, "name"), "j1"), ["duplicate joint name", "'j1'"]),
    "coupling to unknown joint": (_set(("joints", 4, "coupled", "to"), {"nowhere": 1.0}), ["unknown joint 'nowhere'"]),
    "coupling cycle": (_set(("joints", 4, "coupled", "to"), {"j4": 1.0}), ["cycle"]),
    "zero gear ratio": (_set(("joints", 0, "drive", "gear_ratio"), 0.0), ["drive.gear_ratio", "non-zero"]),
}


@pytest.mark.parametrize("case", list(MDH_CASES))
def test_mdh_defect_named(tmp_path, case):
    change, fragments = MDH_CASES[case]
    _expect_error(_mdh_with(tmp_path, change), *fragments)


def _urdf_with(tmp_path: Path, old: str, new: str) -> Path:
    assert old in VALID_URDF
    path = tmp_path / "case.urdf"
    path.write_text(VALID_URDF.replace(old, new, 1))
    return path


URDF_CASES = {
    "broken XML": (lambda t: t[: len(t) // 2], ["not valid URDF XML"]),
    "not a robot": (lambda t: "<model/>", ["<model>", "<robot>"]),
    "negative mass": (lambda t: t.replace('<mass value="2.0"/>', '<mass value="-2.0"/>'), ["link 'l1'", "<mass value>", "≥ 0"]),
    "mass not a number": (lambda t: t.replace('<mass value="2.0"/>', '<mass value="heavy"/>'), ["link 'l1'", "mass", "'heavy'"]),
    "unknown joint type": (lambda t: t.replace('type="continuous"', 'type="floating"'), ["joint 'j2'", 'type="floating"']),
    "missing joint type": (lambda t: t.replace(' type="continuous"', ""), ["joint 'j2'", "type"]),
    "dangling child link": (lambda t: t.replace('<child link="l2"/>', '<child link="nowhere"/>'), ["joint 'j2'", "nowhere"]),
    "missing parent": (lambda t: t.replace('<parent link="l1"/>', ""), ["joint 'j2'", "<parent"]),
    "xyz two numbers": (lambda t: t.replace('xyz="0 0.1 0.2"', 'xyz="0 0.1"'), ["joint 'j2'", "xyz", "3 numbers"]),
    "zero axis": (lambda t: t.replace('<axis xyz="0 1 1"/>', '<axis xyz="0 0 0"/>'), ["joint 'j2'", "axis", "zero"]),
    "non-PSD inertia": (lambda t: t.replace('ixy="0.001"', 'ixy="0.5"'), ["link 'l1'", "positive semi-definite"]),
    "dangling mimic": (lambda t: t.replace('mimic joint="j2"', 'mimic joint="nowhere"'), ["joint 'grip'", "nowhere"]),
    "two roots": (lambda t: t.replace('<link name="base"/>', '<link name="base"/><link name="stray"/>'), ["root", "stray"]),
}


@pytest.mark.parametrize("case", list(URDF_CASES))
def test_urdf_defect_named(tmp_path, case):
    change, fragments = URDF_CASES[case]
    path = tmp_path / "case.urdf"
    path.write_text(change(VALID_URDF))
    _expect_error(path, *fragments)


def test_yaml_over_urdf_defects_named(tmp_path):
    (tmp_path / "fuzzbot.urdf").write_text(VALID_URDF)
    path = tmp_path / "over.yaml"
    doc = copy.deepcopy(VALID_OVER_URDF)
    doc["joints"][0]["name"] = "nowhere"
    path.write_text(yaml.safe_dump(doc))
    _expect_error(path, "joints[0]", "'nowhere'", "fuzzbot.urdf")
    doc = copy.deepcopy(VALID_OVER_URDF)
    doc["urdf"] = "missing.urdf"
    path.write_text(yaml.safe_dump(doc))
    _expect_error(path, "urdf", "missing.urdf", "does not exist")
    doc = copy.deepcopy(VALID_OVER_URDF)
    doc["joints"][2]["locked"] = "open"
    path.write_text(yaml.safe_dump(doc))
    _expect_error(path, "(grip).locked", "'open'")


def test_model_content_follows_the_yaml_and_the_urdf_it_names(tmp_path):
    """The per-process model caches' key: a changed URDF, or a YAML naming another one, changes it."""
    from ident.dynamics.describe import file_sha256
    from ident.estimation.inputs import model_content

    for name in ("fuzzbot.urdf", "other.urdf"):
        (tmp_path / name).write_text(VALID_URDF)
    path = tmp_path / "over.yaml"
    path.write_text(yaml.safe_dump(VALID_OVER_URDF))
    first = model_content(path)
    assert first == (file_sha256(path), file_sha256(tmp_path / "fuzzbot.urdf"))
    (tmp_path / "fuzzbot.urdf").write_text(VALID_URDF + "<!-- edited -->")
    assert model_content(path) == (first[0], file_sha256(tmp_path / "fuzzbot.urdf")) != first
    path.write_text(yaml.safe_dump({**VALID_OVER_URDF, "urdf": "other.urdf"}))
    assert model_content(path) == (file_sha256(path), file_sha256(tmp_path / "other.urdf"))


def test_file_level_defects(tmp_path):
    _expect_error(tmp_path / "absent.yaml", "no such model file")
    broken = tmp_path / "broken.yaml"
    broken.write_text("joints: [\n  {name: j1\n")
    _expect_error(broken, "not valid YAML", "line")
    latin1 = tmp_path / "latin1.yaml"
    latin1.write_bytes("name: Ã©\xe9\n".encode("latin-1"))
    _expect_error(latin1, "UTF-8")
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("just a string\n")
    _expect_error(scalar, "top level", "mapping")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    _expect_error(empty, "top level")


# -- regression tests for defects found while writing this module --------------------------------
# Each was a traceback or a malformed message when first found; they were fixed in the working
# tree while this module was written, and these tests keep them fixed.
def test_yaml_control_character(tmp_path):
    """A NUL byte: yaml's ReaderError text has a newline and no problem_mark."""
    path = tmp_path / "nul.yaml"
    path.write_bytes(b"joints:\n  - name: j\x001\n")
    assert "YAML" in _expect_error(path)


def test_huge_yaml_integer(tmp_path):
    """A YAML integer beyond float range: float() raised OverflowError."""
    path = tmp_path / "bigint.yaml"
    path.write_text("joints:\n  - name: j1\n    alpha: 0\n    theta: 0\n    r: 0\n    d: " + "9" * 400 + "\n")
    _expect_error(path, "(j1).d")


def test_urdf_unknown_encoding(tmp_path):
    """An unknown XML encoding declaration: ET.parse raised LookupError."""
    path = tmp_path / "enc.urdf"
    path.write_text('<?xml version="1.0" encoding="bogus"?>\n' + VALID_URDF)
    _expect_error(path, "bogus")


def test_overflowing_inertia_from_com(tmp_path):
    """Finite but huge mass and COM: from_com overflowed to inf/NaN and the model loaded."""
    path = tmp_path / "huge.yaml"
    path.write_text("joints:\n  - name: j1\n    alpha: 0\n    d: 0\n    theta: 0\n    r: 0\n    inertia: {mass: 1.0e+300, com: [1.0e+300, 0, 0]}\n")
    with np.errstate(over="ignore", invalid="ignore"):
        _expect_error(path, "(j1).inertia")
    urdf = tmp_path / "huge.urdf"
    urdf.write_text(VALID_URDF.replace('<origin xyz="0.2 0.0 0.0" rpy="0 1.5708 0"/><mass value="1.5"/>',
                                       '<origin xyz="1e300 0.0 0.0" rpy="0 1.5708 0"/><mass value="1e300"/>'))
    with np.errstate(over="ignore", invalid="ignore"):
        _expect_error(urdf, "link 'l2'")


# -- regressions of defects found by the fuzzing ------------------------------------------------
FIXED_FAR_AWAY = {
    "yaml": ("far.yaml", "joints:\n  - name: j1\n    alpha: 0\n    d: 0\n    theta: 0\n    r: 0\n  - name: tool\n    type: fixed\n    alpha: 0\n    theta: 0\n    r: 0\n    d: 1.0e+200\n    inertia: {mass: 1.0}\n"),
    "urdf": ("far.urdf", '<robot name="far"><link name="b"/><link name="l1"/>'
                         '<link name="t"><inertial><mass value="1"/></inertial></link>'
                         '<joint name="j1" type="revolute"><parent link="b"/><child link="l1"/><axis xyz="0 0 1"/></joint>'
                         '<joint name="f" type="fixed"><parent link="l1"/><child link="t"/><origin xyz="1e200 0 0"/></joint>'
                         "</robot>"),
}


@pytest.mark.parametrize("kind", list(FIXED_FAR_AWAY))
def test_fixed_body_merge_overflow(tmp_path, kind):
    name, text = FIXED_FAR_AWAY[kind]
    path = tmp_path / name
    path.write_text(text)
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            robot = load_model(path)
        except ModelError as exc:
            assert "\n" not in str(exc) and str(path) in str(exc)
            return
    assert np.all(np.isfinite(robot.joints[0].inertia)), robot.joints[0].inertia


LINE_BREAK_CASES = {
    "yaml joint name": ("nl.yaml", yaml.safe_dump({"joints": [{"name": "a\nb", "type": "spherical"}]})),
    "urdf rpy value": ("nl.urdf", '<robot name="x"><link name="b"/><link name="l"><inertial><origin rpy="&#10;"/>'
                                  '<mass value="1"/></inertial></link><joint name="j" type="revolute">'
                                  '<parent link="b"/><child link="l"/></joint></robot>'),
    "urdf joint type": ("nl.urdf", '<robot name="x"><link name="b"/><link name="l"/><joint name="j" type="a&#10;b">'
                                   '<parent link="b"/><child link="l"/></joint></robot>'),
}


@pytest.mark.parametrize("case", list(LINE_BREAK_CASES))
def test_line_break_in_message(tmp_path, case):
    name, text = LINE_BREAK_CASES[case]
    path = tmp_path / name
    path.write_text(text)
    _expect_error(path)


def test_urdf_field_too_long(tmp_path):
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump({"urdf": "x" * 300}))
    _expect_error(path, "urdf")


def test_model_path_too_long(tmp_path):
    _expect_error(tmp_path / ("y" * 300 + ".yaml"), "no such model file")


# -- CLI ----------------------------------------------------------------------------------------------
typer_testing = pytest.importorskip("typer.testing")


@pytest.fixture(scope="module")
def cli():
    from cli import app

    runner = typer_testing.CliRunner()

    def invoke(*args: str):
        return runner.invoke(app, [str(a) for a in args])

    return invoke


PLANAR_2R = {
    "name": "planar 2R",
    "gravity": [0.0, -9.81, 0.0],
    "joints": [
        {"name": "j1", "theta": 0.0, "r": 0.0, "alpha": 0.0, "d": 0.0, "limits": {"position": [-3.0, 3.0]},
         "inertia": {"mass": 2.0, "com": [0.3, 0.0, 0.0], "inertia_com": [0.01, 0, 0, 0.1, 0, 0.1]},
         "friction": {"viscous": 0.2}},
        {"name": "j2", "theta": 0.0, "r": 0.0, "alpha": 0.0, "d": 0.7,
         "inertia": {"mass": 1.0, "com": [0.25, 0.0, 0.0], "inertia_com": [0.005, 0, 0, 0.05, 0, 0.05]}},
    ],
}


@pytest.fixture
def planar_file(tmp_path) -> Path:
    path = tmp_path / "planar.yaml"
    path.write_text(yaml.safe_dump(PLANAR_2R, sort_keys=False))
    return path


def _assert_one_line_error(result, *fragments: str) -> None:
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr, result.exception)
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], f"{fragment!r} not in {lines[0]!r}"


@pytest.mark.parametrize("content, fragments", [
    (None, ["no such model file"]),
    ("joints: [\n  {name: j1\n", ["not valid YAML"]),
    ("joints:\n  - name: j1\n    type: spherical\n", ["(j1).type", "spherical"]),
    ("joints:\n  - name: j1\n    alpha: 0\n    d: 0\n    theta: 0\n    r: 0\n    inertia: {M: -1}\n", ["(j1).inertia.M", "≥ 0"]),
    ("joints:\n  - name: j1\n    alpha: 0\n    d: 0\n    theta: 0\n    r: 0\n  - name: j2\n    alpha: 0\n    d: 0\n    theta: 0\n    r: 0\n    antecedent: nowhere\n", ["(j2).antecedent", "nowhere"]),
])
def test_cli_bad_model_file(cli, tmp_path, content, fragments):
    path = tmp_path / "bad.yaml"
    if content is not None:
        path.write_text(content)
    result = cli("model", path)
    _assert_one_line_error(result, str(path), *fragments)
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_cli_bad_friction_option(cli, planar_file):
    _assert_one_line_error(cli("model", planar_file, "--friction", "viscous,stiction"), "stiction")


def test_cli_error_brackets_printed_verbatim(cli, tmp_path):
    """Regression: the message was printed as rich markup and '[lower, upper]' vanished."""
    path = tmp_path / "bad.yaml"
    path.write_text("joints:\n  - name: j1\n    alpha: 0\n    d: 0\n    theta: 0\n    r: 0\n    limits: {position: [1.0, 0.5]}\n")
    _assert_one_line_error(cli("model", path), "expected [lower, upper] with lower < upper")


@pytest.mark.parametrize("value", ["[/x]", "[bold]j1", "[red]"])
def test_cli_error_markup_in_values(cli, tmp_path, value):
    """Regression: '[/x]' in a bad value raised rich.errors.MarkupError (exit 1, traceback)."""
    path = tmp_path / "bad.yaml"
    path.write_text(f'joints:\n  - name: "{value}"\n    type: spherical\n')
    _assert_one_line_error(cli("model", path), value, "spherical")


def test_cli_model_path_too_long(cli, tmp_path):
    path = tmp_path / ("y" * 300 + ".yaml")
    _assert_one_line_error(cli("model", path), "no such model file")


@pytest.mark.parametrize("field", ["name", "joint"])
def test_cli_table_markup_in_names(cli, tmp_path, field):
    path = tmp_path / "odd.yaml"
    doc = copy.deepcopy(PLANAR_2R)
    if field == "name":
        doc["name"] = "[/x] arm"
    else:
        doc["joints"][1]["name"] = "[/x]"
    path.write_text(yaml.safe_dump(doc))
    result = cli("model", path)
    assert result.exit_code == 0, repr(result.exception)
    assert "[/x]" in result.stdout


def test_cli_json_document(cli, planar_file):
    result = cli("model", planar_file, "--json")
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["schema"] == "ident.model/1"
    assert {"joints", "standard", "base", "unidentifiable"} <= set(doc)
    assert [j["name"] for j in doc["joints"]] == ["j1", "j2"]
    for entry in doc["standard"]:
        assert set(entry) >= {"name", "nominal", "unit"}
        assert isinstance(entry["nominal"], float) and isinstance(entry["unit"], str)
    for entry in doc["base"]:
        assert set(entry) >= {"name", "expression", "nominal", "unit"}
    # against the library: same columns, nominal values and base parameters
    from ident import base_parameters, build_regressor

    robot = load_model(planar_file)
    regressor = build_regressor(robot)
    base = base_parameters(regressor, robot.sampling_bounds(), rng=np.random.default_rng(0))
    assert [e["name"] for e in doc["standard"]] == list(regressor.names)
    np.testing.assert_allclose([e["nominal"] for e in doc["standard"]], regressor.nominal, rtol=1e-15)
    assert [e["name"] for e in doc["base"]] == list(base.names)
    assert [e["expression"] for e in doc["base"]] == [base.expression(i) for i in range(base.count)]
    np.testing.assert_allclose([e["nominal"] for e in doc["base"]], base.beta(regressor.nominal), rtol=1e-12, atol=1e-15)
    assert doc["unidentifiable"] == list(base.unidentifiable)
    # planar 2R with viscous friction at joint 1: ZZ1R, ZZ2, MX1R, MX2, MY1, MY2, Fv1
    assert len(doc["base"]) == 7
    assert "Fv1" in [e["name"] for e in doc["base"]]
    units = {e["name"]: e["unit"] for e in doc["standard"]}
    assert units["ZZ1"] == "kg·m²" and units["MX2"] == "kg·m" and units["M2"] == "kg" and units["Fv1"] == "N·m·s/rad"


def test_cli_out_and_force(cli, planar_file, tmp_path):
    target = tmp_path / "out" / "model.json"
    first = cli("model", planar_file, "--out", target)
    assert first.exit_code == 0, first.stderr
    assert json.loads(target.read_text())["schema"] == "ident.model/1"
    target.write_text("keep me")
    refused = cli("model", planar_file, "--out", target)
    _assert_one_line_error(refused, str(target), "--force")
    assert target.read_text() == "keep me"
    forced = cli("model", planar_file, "--out", target, "--force", "--json")
    assert forced.exit_code == 0, forced.stderr
    assert json.loads(target.read_text()) == json.loads(forced.stdout)


@pytest.mark.parametrize("options, count", [
    (["--friction", "none"], 36),
    (["--friction", "none", "--rotor-inertia"], 40),
    ([], 48),  # a bare URDF models viscous + Coulomb friction by default
    (["--friction", "viscous,coulomb,offset"], 54),
    (["--friction", "viscous,coulomb,offset", "--rotor-inertia"], 58),
])
def test_cli_ur5_drive_options_change_base_count(cli, ur5_urdf, options, count):
    result = cli("model", ur5_urdf, "--json", *options)
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert len(doc["base"]) == count
    names = [e["name"] for e in doc["standard"]]
    assert ("Ia1" in names) == ("--rotor-inertia" in options)
    assert ("Fo1" in names) == ("viscous,coulomb,offset" in options)
    assert ("Fv1" in names) == ("none" not in options)


def test_cli_table_output(cli, planar_file):
    result = cli("model", planar_file)
    assert result.exit_code == 0, result.stderr
    assert "Base parameters (7)" in result.stdout
    assert "ZZ1R" in result.stdout


def test_huge_gear_ratio_overflow(tmp_path):
    """Regression (found by the fuzzer): gear_ratio 1e200 with a motor inertia raised OverflowError."""
    path = tmp_path / "gear.yaml"
    path.write_text(yaml.safe_dump({"joints": [{"name": "j1", "alpha": 0.0, "d": 0.0, "theta": 0.0, "r": 0.0, "drive": {"gear_ratio": 1e200, "motor_inertia": 1.0}}]}))
    _expect_error(path, "motor_inertia")


def test_bundled_kr15_urdf_is_the_yaml_model(tmp_path) -> None:
    """datasets/kuka_kr15/model.urdf (for the README's URDF examples) is up to date with
    model.yaml, and the URDF reader and the MDH reader give the same regressor and nominal values."""
    import shutil
    import subprocess
    import sys

    from ident.dynamics.regressor import build_regressor

    kr15 = Path(__file__).resolve().parents[2] / "datasets" / "kuka_kr15"
    copy = tmp_path / "kuka_kr15"
    shutil.copytree(kr15, copy)
    subprocess.run([sys.executable, str(copy / "make_urdf.py")], check=True)
    assert (copy / "model.urdf").read_text() == (kr15 / "model.urdf").read_text()
    yaml_reg = build_regressor(load_model(kr15 / "model.yaml", frozenset(), False))
    urdf_reg = build_regressor(load_model(kr15 / "model.urdf", frozenset(), False))
    rng = np.random.default_rng(3)
    q, dq, ddq = (rng.uniform(-2, 2, (200, 6)) for _ in range(3))
    assert urdf_reg.names == yaml_reg.names
    np.testing.assert_allclose(urdf_reg(q, dq, ddq), yaml_reg(q, dq, ddq), rtol=0, atol=1e-12)
    np.testing.assert_allclose(urdf_reg.nominal, yaml_reg.nominal, rtol=0, atol=1e-12)


def test_matrix_rpy_inverts_rpy_matrix() -> None:
    """The URDF writers' roll-pitch-yaw (``ident.models.spatial.matrix_rpy``) reads back as the rotation."""
    from ident.models.spatial import matrix_rpy, rpy_matrix

    rng = np.random.default_rng(5)
    for rpy in rng.uniform([-3.0, -1.5, -3.0], [3.0, 1.5, 3.0], (50, 3)):
        rotation = rpy_matrix(rpy)
        np.testing.assert_allclose(rpy_matrix(matrix_rpy(rotation)), rotation, atol=1e-12)
        np.testing.assert_allclose(matrix_rpy(rotation), rpy, atol=1e-12)
