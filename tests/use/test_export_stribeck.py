"""``ident export`` of a fit with Stribeck terms: URDF has no Stribeck friction.

The KR15 with a Stribeck term at every joint, a known physically consistent fit document
(:mod:`fit_builders`, the excess ``Fst`` positive): the export succeeds with one warning per
joint, each joint's ``<dynamics friction>`` is its Coulomb level ``Fc`` (not ``Fc + Fst``), and
its ``Fst`` with speed and exponent is a comment inside the joint. A negative ``Fst`` (static
friction below the Coulomb level) is refused like a negative Coulomb coefficient.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import yaml

from cli_checks import one_line_error, run
from fit_builders import consistent_parameters, physical_fit
from ident.estimation.inputs import setup_model

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15"


def _setup(tmp_path: Path):
    doc = yaml.safe_load((KR15 / "model.yaml").read_text())
    for k, joint in enumerate(doc["joints"]):
        joint["friction"] = {"viscous": 2.0, "coulomb": 5.0, "stribeck": {"speed": 0.01 * (k + 1), "excess": 3.0}}
    path = tmp_path / "model.yaml"
    path.write_text(yaml.safe_dump(doc))
    return setup_model(path, None, None)


def test_stribeck_is_a_comment_and_a_warning(tmp_path: Path) -> None:
    setup = _setup(tmp_path)
    reg = setup.regressor
    p = consistent_parameters(setup, np.random.default_rng(7))
    for k, c in enumerate(reg.columns):
        if c.name.startswith("Fst"):
            p[k] = 1.0 + 0.1 * k
    fit = physical_fit(setup, p, tmp_path / "fit.json")
    out = tmp_path / "identified.urdf"
    res = run("export", fit, "--urdf", KR15 / "model.urdf", "--out", out)
    assert res.exit_code == 0, res.output
    warnings = [line for line in res.stderr.splitlines() if line.startswith("warning:") and "Stribeck" in line]
    assert len(warnings) == setup.robot.dof, res.stderr
    text = out.read_text()
    root = ET.fromstring(out.read_bytes())
    value = dict(zip(reg.names, p))
    for j, name in enumerate(setup.robot.actuated_names, start=1):
        joint = next(e for e in root.iter("joint") if e.get("name") == name)
        assert float(joint.find("dynamics").get("friction")) == value[f"Fc{j}"]
        note = re.search(rf"ident: stribeck (\S+) N·m \(Fst{j}: .*?vs ([0-9.e-]+), δ 2", text)
        assert note is not None, name
        assert float(note.group(1)) == value[f"Fst{j}"] and float(note.group(2)) == 0.01 * j


def test_negative_excess_is_refused(tmp_path: Path) -> None:
    setup = _setup(tmp_path)
    p = consistent_parameters(setup, np.random.default_rng(8))
    for k, c in enumerate(setup.regressor.columns):
        if c.name.startswith("Fst"):
            p[k] = -0.5 if c.name == "Fst2" else 1.0
    fit = physical_fit(setup, p, tmp_path / "fit.json")
    one_line_error(run("export", fit, "--urdf", KR15 / "model.urdf", "--out", tmp_path / "x.urdf"), "negative Fst2")
