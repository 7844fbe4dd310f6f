"""A UR5 standing on a floor, designed by ``ident design`` and checked with separate code.

* Before solving, configurations sampled within the limits find the pairs that no motion can
  separate: the shoulder link's capsule sits at a fixed height below the floor margin (it used
  to end every start with "'clearance floor' violated by 0.02688"). The design says so in a
  note, never constrains them, and succeeds.
* Independent check of ``design.json``: q(t) is rebuilt here from the
  file's coefficients with the documented convention (README "ident design":
  ``q = q0 + sum_l a_l/(w l) sin(w l t) - b_l/(w l) cos(w l t)``), differentiated by hand; the
  limits come from pinocchio's own URDF parser, the torques from ``pinocchio.rnea``, the
  condition number from ``pinocchio.computeJointTorqueRegressor`` stacked over the 1 kHz grid
  (columns chosen by the base-parameter names the file records; a trailing ``R`` marks a
  regrouped parameter, whose column is the plain name), and the floor clearance from
  pinocchio's forward kinematics of the capsule end points (every joint origin from the elbow
  on ends a default capsule of radius 0.06 m). None of it goes through ``Designer``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cli import app

pin = pytest.importorskip("pinocchio")

#: pinocchio's dynamic-parameter order within one body, as our names.
PIN_ORDER = ("M", "MX", "MY", "MZ", "XX", "XY", "YY", "XZ", "YZ", "ZZ")
MARGIN = 0.05
CAPSULE_RADIUS = 0.06


@pytest.fixture(scope="module")
def ur5_design(ur5_urdf, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ur5")
    (folder / "floor.yaml").write_text(f"floor: 0.0\nmargin: {MARGIN}\n")
    out = folder / "design.json"
    res = CliRunner().invoke(app, ["design", str(ur5_urdf), "--obstacles", str(folder / "floor.yaml"), "--friction",
                                   "none", "--harmonics", "3", "--grid", "40", "--starts", "1", "--max-iter", "200",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text()), res.stderr


def _samples(doc):
    """q, dq, ddq on the 1 kHz grid from the coefficients, with the README's convention."""
    t = np.arange(int(round(doc["duration"] * 1000))) / 1000.0
    w = 2 * np.pi * doc["base_frequency"]
    q, dq, ddq = [], [], []
    for name in doc["joints"]:
        c = doc["coefficients"][name]
        a, b = np.array(c["a"]), np.array(c["b"])
        wl = w * np.arange(1, len(a) + 1)
        s, co = np.sin(np.outer(t, wl)), np.cos(np.outer(t, wl))
        q.append(c["q0"] + s @ (a / wl) - co @ (b / wl))
        dq.append(co @ a + s @ b)
        ddq.append(-s @ (a * wl) + co @ (b * wl))
    return t, np.array(q).T, np.array(dq).T, np.array(ddq).T


def test_always_touching_floor_pair_is_disabled_and_noted(ur5_design) -> None:
    doc, stderr = ur5_design
    disabled = doc["collision_pairs"]["disabled"]
    assert "shoulder_pan_joint–floor" in disabled, disabled
    note = next(n for n in doc["notes"] if "in contact at all" in n)
    assert "shoulder_pan_joint–floor" in note and "shoulder_pan_joint–floor" in " ".join(stderr.split())
    assert "clearance floor" in doc["margins"] and doc["margins"]["clearance floor"] >= 0
    assert doc["starts"][0]["ipopt_status"] and doc["status"] == doc["starts"][0]["status"]
    assert "Maximum_Iterations_Exceeded" not in doc["status"]


def test_design_json_checked_with_pinocchio(ur5_design, pin_ur5) -> None:
    doc, _ = ur5_design
    model = pin_ur5
    data = model.createData()
    names = [model.names[i] for i in range(1, model.njoints)]
    assert names == doc["joints"]
    _, q, dq, ddq = _samples(doc)
    # limits: pinocchio's URDF values; acceleration: the documented default of 10 rad/s²
    assert np.all(q >= model.lowerPositionLimit - 1e-9) and np.all(q <= model.upperPositionLimit + 1e-9)
    assert np.all(np.abs(dq) <= model.velocityLimit + 1e-9)
    assert np.all(np.abs(ddq) <= 10.0 + 1e-9)
    columns = [f"{p}{j}" for j in range(1, model.njoints) for p in PIN_ORDER]
    base = [columns.index(name[:-1] if name.endswith("R") else name) for name in doc["base_parameters"]]
    rows, worst_torque, lowest = [], np.inf, np.inf
    for k in range(len(q)):
        y = pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k])
        rows.append(y[:, base])
        tau = pin.rnea(model, data, q[k], dq[k], ddq[k])
        worst_torque = min(worst_torque, float(np.min(model.effortLimit - np.abs(tau))))
        pin.forwardKinematics(model, data, q[k])
        lowest = min(lowest, min(data.oMi[i].translation[2] for i in range(3, model.njoints)))
    assert worst_torque >= -1e-6
    assert lowest - CAPSULE_RADIUS >= MARGIN - 1e-6, lowest
    sv = np.linalg.svd(np.vstack(rows), compute_uv=False)
    assert sv[0] / sv[-1] == pytest.approx(doc["cond"], rel=1e-6)
