"""``share:`` end to end from the command line: the shared Isoglide-4 (a closed chain) through
``model``, ``design``, ``simulate``, ``fit`` and ``report --format md``; two identical arms as a
tree (the five-bar's spanning tree, a URDF with a YAML over it) through a physically consistent
fit and ``export``, which writes the one shared body into both arms' links."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np

from cli_checks import run
from ident.models.spatial import INERTIAL_NAMES

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT / "datasets" / "isoglide4_t3r1" / "model_shared.yaml"
NOISE = ("--torque-noise", 0.01, "--position-noise", 1e-5, "--encoder-counts", 1048576)


def test_shared_isoglide_model_design_simulate_fit_report(tmp_path: Path) -> None:
    res = run("model", SHARED, "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert len(doc["base"]) == 20
    zz = next(p for p in doc["standard"] if p["name"] == "ZZ6")
    assert zz["shared_with"] == ["q22", "q23", "q24"]
    design, log, fit = tmp_path / "design.json", tmp_path / "log.mcap", tmp_path / "fit.json"
    res = run("design", SHARED, "--starts", 1, "--max-iter", 20, "--duration", 10, "--out", design)
    assert res.exit_code == 0, res.output
    assert len(json.loads(design.read_text())["base_parameters"]) == 20
    res = run("simulate", SHARED, "--trajectory", design, "--closed-loop", "--duration", 10, "--seed", 1, *NOISE, "--out", log)
    assert res.exit_code == 0, res.output
    res = run("fit", log, "--model", SHARED, "--estimator", "wls", "--out", fit)
    assert res.exit_code == 0, res.output
    res = run("report", fit, "--format", "md")
    assert res.exit_code == 0, res.output
    rows = [line.split(" | ")[0].lstrip("| ") for line in res.stdout.splitlines() if re.match(r"^\| [A-Z]", line)]
    # Table I's kinds: leg bodies once (M5R ~ MR1, ZZ6R ~ ZZR2, ZZ7R ~ ZZR3), platform, compensators, per-leg friction
    assert {"M5R", "ZZ6R", "ZZ7R", "M4R", "Mcomp11", "Mcomp14"} <= set(rows)
    assert [r for r in rows if r.startswith(("Fv", "Fc"))] == ["Fv5", "Fc5", "Fv8", "Fc8", "Fv11", "Fc11", "Fv14", "Fc14"]
    assert not any(r.startswith(("ZZ9", "ZZ12", "ZZ15", "M8", "M11R", "M14R")) for r in rows)


def test_shared_tree_fit_and_export(tmp_path: Path) -> None:
    shutil.copy(ROOT / "datasets" / "five_bar" / "tree.urdf", tmp_path / "tree.urdf")
    model = tmp_path / "arms.yaml"
    limits = "limits: {position: [-3, 3], velocity: 3, acceleration: 20, torque: 5}"
    model.write_text("urdf: tree.urdf\ngravity: [0, -9.81, 0]\njoints:\n"
                     + "".join(f"  - {{name: {j}, friction: {{viscous: {v}}}, {limits}}}\n"
                               for j, v in (("crank1", 0.02), ("distal1", 0.005), ("crank2", 0.03), ("distal2", 0.006)))
                     + "share:\n  - chains: [[crank1, distal1], [crank2, distal2]]\n")
    log, fit, out = tmp_path / "log.mcap", tmp_path / "fit.json", tmp_path / "out.urdf"
    res = run("simulate", model, "--trajectory", "multisine", "--duration", 20, "--seed", 2, *NOISE, "--out", log)
    assert res.exit_code == 0, res.output
    res = run("fit", log, "--model", model, "--estimator", "physical", "--out", fit)
    assert res.exit_code == 0, res.output
    res = run("export", fit, "--urdf", tmp_path / "tree.urdf", "--model", model, "--out", out)
    assert res.exit_code == 0, res.output
    standard = {p["name"]: p["value"] for p in json.loads(fit.read_text())["standard_parameters"]}
    assert not any(n.endswith(("2", "4")) and n.rstrip("0123456789") in INERTIAL_NAMES for n in standard)
    text = out.read_text()
    inertial = dict(re.findall(r'<link name="link_(\w+)">\s*(<inertial>.*?</inertial>)', text, flags=re.S))
    assert inertial["crank1"] == inertial["crank2"] and inertial["distal1"] == inertial["distal2"], inertial
    assert inertial["crank1"] != inertial["distal1"]
    for link, name in (("crank1", "M1"), ("distal1", "M3")):  # crank2, distal2 share crank1's and distal1's columns
        mass = float(re.search(r'<mass value="([^"]+)"', inertial[link]).group(1))
        assert np.isclose(mass, standard[name], rtol=1e-12), (link, mass, standard[name])
