"""Closed chains written as a spanning-tree URDF plus a YAML overlay with ``loops``.

The bundled five-bar and Delta are re-written as ``tree.urdf`` (±pi position limits on every
revolute joint, no acceleration limits) plus ``urdf_overlay.yaml`` (passive joints, homes, drives,
friction, massless links, loops) by ``datasets/make_tree_urdf.py``. Before the fix the rank
decision sampled configurations anywhere within ±pi, some near singularities where the passive
columns reached 1e8, and called every column below 1e-6 of the largest "no effect": the URDF Delta
lost its arms' ``Ia``, ``Fv`` and ``Fc`` (31 base parameters instead of 43 at the default seed; 40
in only 24 of 40 seeds). Checked here:

* the shipped files are what the script writes from ``model.yaml`` (they cannot go stale);
* the URDF + overlay gives the YAML model's base parameters: the same names once links are
  numbered alike (URDF numbers them breadth-first), the same columns without effect and the same
  regroupings up to round-off; and the choice does not change with the sampled velocity and
  acceleration scales or position ranges;
* "no effect" is decided by whether a column vanishes, not by its size next to others;
* the sampled states close their loops and stay away from singularities;
* round trip: ``ident simulate`` (open-loop multisine, 1 % torque noise) → ``ident fit`` with the
  URDF + overlay → ``ident validate`` on a second log: the held-out error is the noise floor up to
  the estimate's own variance (bound in :func:`test_fit_reaches_the_noise_floor`), the fit predicts
  what the YAML model's fit predicts, and ``--estimator physical`` succeeds (before, on the Delta:
  Clarabel failed, SCS inaccurate).
"""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cli import app
from ident import base_parameters, build_regressor, load_model
from ident.dynamics.base import REACH_CONDITIONING, reduce_stacked, sample_reachable
from ident.dynamics.closure import FAIL_TOL
from ident.estimation.first_pass import base_rows
from ident.estimation.result import FitResult
from ident.estimation.inputs import load_logs, recorded_processing, setup_from_fit
from ident.logs.processing import LogProcessor
from physical_checks import check_document

ROOT = Path(__file__).resolve().parents[2]
MODELS = ("five_bar", "delta")
#: Coefficients of the regroupings agree to this (kg, kg·m or kg·m² per unit): the module's own
#: round-off bound for coefficients on unit-norm columns (:data:`ident.dynamics.base._COEF_ROUNDOFF`);
#: measured 6e-13 (five-bar) and 2e-15 (Delta).
COEF_TOL = 1e-8
#: Probability that the estimate's variance alone pushes the held-out error above the bound of
#: :func:`test_fit_reaches_the_noise_floor`.
TAIL = 1e-3


def _cli(*args: object):
    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def _script():
    spec = importlib.util.spec_from_file_location("make_tree_urdf", ROOT / "datasets" / "make_tree_urdf.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _setup(path: Path, **bounds: Any):
    """Model, regressor and base parameters (default settings; or velocity and acceleration
    bounds scaled by ``velocity``, ``acceleration``, position ranges replaced by ``position``)."""
    robot = load_model(path)
    reg = build_regressor(robot)
    pos, vel, acc = robot.sampling_bounds()
    vel = [v * bounds.get("velocity", 1.0) for v in vel]
    acc = [a * bounds.get("acceleration", 1.0) for a in acc]
    return robot, reg, base_parameters(reg, (bounds.get("position", pos), vel, acc))


def _renamer(urdf_robot, yaml_robot):
    """Parameter name of the URDF model -> the same parameter's name in the YAML model."""
    index = {j.name: k + 1 for k, j in enumerate(yaml_robot.joints)}

    def rename(name: str) -> str:
        kind, link, regrouped = re.fullmatch(r"([A-Za-z]+?)(\d+)(R?)", name).groups()
        return f"{kind}{index[urdf_robot.joints[int(link) - 1].name]}{regrouped}"
    return rename


def _assert_same_base(urdf, yaml_model) -> None:
    (ru, _, bu), (ry, _, by) = urdf, yaml_model
    rename = _renamer(ru, ry)
    assert sorted(rename(n) for n in bu.unidentifiable) == sorted(by.unidentifiable)
    assert sorted(rename(n) for n in bu.names) == sorted(by.names)
    columns = [[rename(n) for n in bu.standard].index(name) for name in by.standard]
    rows = [[rename(n) for n in bu.names].index(name) for name in by.names]
    np.testing.assert_allclose(bu.kb[np.ix_(rows, columns)], by.kb, rtol=0, atol=COEF_TOL)


# -- the files ------------------------------------------------------------------------------------
@pytest.mark.parametrize("folder", MODELS)
def test_shipped_files_are_current(folder: str) -> None:
    for name, text in _script().written(folder).items():
        assert (ROOT / "datasets" / folder / name).read_text() == text, f"run datasets/make_tree_urdf.py ({name})"


# -- base parameters -------------------------------------------------------------------------------
@pytest.mark.parametrize("folder", MODELS)
def test_same_base_parameters_as_the_yaml_model(folder: str) -> None:
    urdf = _setup(ROOT / "datasets" / folder / "urdf_overlay.yaml")
    yaml_model = _setup(ROOT / "datasets" / folder / "model.yaml")
    for joint in urdf[0].actuated_joints:  # the case covered: nothing but ±pi to sample in
        assert joint.limits.position == pytest.approx((-np.pi, np.pi)) and joint.limits.acceleration is None
    assert urdf[2].count == yaml_model[2].count == {"five_bar": 17, "delta": 43}[folder]
    coulomb = [n for n in urdf[2].standard if n.startswith("Fc")]
    assert len(coulomb) == urdf[0].dof and set(coulomb) <= set(urdf[2].names)  # each its own base parameter
    _assert_same_base(urdf, yaml_model)


def test_base_parameters_do_not_depend_on_the_sampled_scales() -> None:
    """The URDF Delta sampled with its velocity and acceleration bounds scaled by 10 and 0.1 and
    its actuated positions within the YAML model's limits instead of ±pi."""
    path = ROOT / "datasets" / "delta" / "urdf_overlay.yaml"
    reference = _setup(path)
    limits = load_model(ROOT / "datasets" / "delta" / "model.yaml").sampling_bounds()[0]
    for bounds in ({"velocity": 10.0, "acceleration": 0.1}, {"velocity": 0.1, "acceleration": 10.0},
                   {"position": limits}):
        robot, reg, base = _setup(path, **bounds)
        assert base.names == reference[2].names, bounds
        assert base.unidentifiable == reference[2].unidentifiable, bounds


def test_no_effect_means_a_vanishing_column() -> None:
    """A column of order 1 next to columns of order 1e8 acts (before: below 1e-6 of the largest,
    "no effect"); a column of zeros, or of round-off next to its rows' entries, does not."""
    rng = np.random.default_rng(0)
    big = rng.standard_normal((400, 2)) * 1e8
    coulomb = np.sign(rng.standard_normal(400))
    roundoff = 1e-17 * big[:, 0]
    w = np.column_stack([big, coulomb, np.zeros(400), roundoff])
    base = reduce_stacked(w, ["ZZ1", "MX1", "Fc1", "XX1", "YY1"], ["kg·m²", "kg·m", "N·m", "kg·m²", "kg·m²"])
    assert base.unidentifiable == ("XX1", "YY1")
    assert base.names == ("ZZ1", "MX1", "Fc1")


def test_sampled_states_close_and_avoid_singularities() -> None:
    """The URDF Delta's sampled configurations: loops closed, conditioning above the share of
    the reference configuration's, within the ±pi range, spread (no two alike)."""
    robot = load_model(ROOT / "datasets" / "delta" / "urdf_overlay.yaml")
    loops = build_regressor(robot).loops
    q, dq, ddq = sample_reachable(loops, robot.sampling_bounds(), 300, np.random.default_rng(1))
    assert q.shape == (300, loops.n_free) and dq.shape == ddq.shape == (300, 3)
    assert np.abs(loops.residuals(q)).max() <= FAIL_TOL
    reference = loops.conditioning(loops.home[None])[0]
    assert np.all(loops.conditioning(q) >= REACH_CONDITIONING * reference)
    q_a = q[:, list(loops.actuated)]
    assert np.all(np.abs(q_a) <= np.pi)
    gaps = np.abs(q_a[:, None, :] - q_a[None, :, :]).max(axis=2) + np.eye(300)
    assert gaps.min() > 0


# -- round trips ---------------------------------------------------------------------------------
def _simulation_model(folder: str, directory: Path) -> Path:
    """The URDF + overlay with the YAML model's actuated limits: the simulated robot moves within
    its workspace (a multisine shrunk only until the loops close could pass near singularities);
    the fits use the overlay without them."""
    limits = {j.name: j.limits for j in load_model(ROOT / "datasets" / folder / "model.yaml").actuated_joints}
    doc = yaml.safe_load((ROOT / "datasets" / folder / "urdf_overlay.yaml").read_text())
    doc["urdf"] = str(ROOT / "datasets" / folder / "tree.urdf")
    for joint in doc["joints"]:
        if joint["name"] in limits:
            lim = limits[joint["name"]]
            joint["limits"] = {"position": list(lim.position), "velocity": lim.velocity,
                               "acceleration": lim.acceleration, "torque": lim.torque}
    path = directory / "simulated.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture(scope="module", params=MODELS)
def round_trip(request, tmp_path_factory):
    """60 s fit log and 20 s held-out log (noisy, and the same motion noise-free), the URDF
    overlay's fit, and the held-out errors of the fit and of the true parameters."""
    folder = request.param
    directory = tmp_path_factory.mktemp(folder)
    model = ROOT / "datasets" / folder / "urdf_overlay.yaml"
    simulated = _simulation_model(folder, directory)
    noise = ("--torque-noise", 0.01, "--encoder-counts", 2**20)
    _cli("simulate", simulated, "--trajectory", "multisine", "--duration", 60, *noise, "--seed", 0,
         "--out", directory / "run.mcap")
    for log, extra in (("other.mcap", noise), ("clean.mcap", ())):
        _cli("simulate", simulated, "--trajectory", "multisine", "--duration", 20, *extra, "--seed", 5,
             "--out", directory / log)
    _cli("fit", directory / "run.mcap", "--model", model, "--out", directory / "fit.json")
    doc = json.loads((directory / "fit.json").read_text())
    truth = {**doc, "parameters": [{**p, "value": p["nominal"]} for p in doc["parameters"]]}
    (directory / "truth.json").write_text(json.dumps(truth))
    errors = {}
    for fit, log in (("fit", "other"), ("truth", "other"), ("truth", "clean")):
        out = directory / f"val_{fit}_{log}.json"
        _cli("validate", directory / f"{fit}.json", directory / f"{log}.mcap", "--out", out)
        errors[fit, log] = json.loads(out.read_text())["relative_error_percent"]
    return folder, directory, errors


def _held_out(directory: Path) -> tuple[FitResult, np.ndarray, np.ndarray]:
    """The fit, and the held-out log's base-regressor rows and torques as ``ident validate``
    processes them (the fit's settings, every sample)."""
    result = FitResult.from_dict(json.loads((directory / "fit.json").read_text()))
    setup = setup_from_fit(result.model, directory / "fit.json")
    (log,) = load_logs([directory / "other.mcap"], setup.robot, "/joint_states", np.ones(setup.robot.dof))
    processor = LogProcessor(recorded_processing(result.processing), base_rows(setup.regressor, setup.base),
                             log.path, decimate=1)
    rows = list(processor.rows(log.blocks(True)))
    y = np.concatenate([r.yb for r in rows]).reshape(-1, len(result.names))
    return result, y, np.concatenate([r.tau for r in rows]).ravel()


def test_fit_reaches_the_noise_floor(round_trip) -> None:
    """The true parameters explain the noise-free held-out torque (so their error on the noisy log
    is the noise floor), and the fit's held-out error exceeds it only by the estimate's variance.

    With ``e`` the true parameters' held-out residual and ``d = Y (β̂ − β)`` the fit's change of
    the prediction, ``‖e − d‖ ≤ ‖e‖ + ‖d‖``; with ``β̂ − β ~ N(0, Σ)`` (the fit's covariance),
    ``‖d‖²`` is a weighted sum of χ²₁ (weights: the eigenvalues of ``Σ^½ YᵀY Σ^½``), whose
    ``1 − TAIL`` quantile ``Q`` is drawn here. So: ``‖d‖² ≤ Q`` and the error ratio
    ``≤ 1 + √Q / ‖e‖``. Measured: error ratio five-bar 0.9997 (bound 1.35, ``‖d‖² = 0.16 Q``),
    Delta 1.028 (bound 1.49, ``0.24 Q``); from 30 s fit logs the Delta's was 1.04-1.21 over three
    seeds, ``‖d‖²`` up to 0.94 Q, hence 60 s. A column lost from the model leaves its torque in
    the noise-free residual (before the fix: 28.6 % held-out error on the Delta)."""
    folder, directory, errors = round_trip
    floor = errors["truth", "other"]
    assert errors["truth", "clean"] <= 0.01 * floor, errors  # the model is complete: the floor is noise
    result, y, tau = _held_out(directory)
    nominal = np.array([p.nominal for p in result.parameters])
    e, d = tau - y @ nominal, y @ (result.values - nominal)
    assert 100 * np.linalg.norm(e) / np.linalg.norm(tau) == pytest.approx(floor, rel=1e-9)
    w, v = np.linalg.eigh(result.covariance)
    half = v * np.sqrt(np.clip(w, 0.0, None))
    weights = np.linalg.eigvalsh(half.T @ (y.T @ y) @ half)
    draws = (np.random.default_rng(0).standard_normal((20_000, len(weights))) ** 2) @ weights
    q = np.quantile(draws, 1 - TAIL)
    assert d @ d <= q, (d @ d, q)
    assert errors["fit", "other"] <= (1 + np.sqrt(q) / np.linalg.norm(e)) * floor, errors


def test_fit_predicts_what_the_yaml_models_fit_predicts(round_trip) -> None:
    """The same log fitted with ``model.yaml``: the same base parameters (up to link numbering),
    so the same least-squares problem and the same held-out prediction. The two regressors differ
    by round-off and by the passive positions' Newton tolerance (1e-12), which the solve amplifies
    by at most its condition number (300-1000 here): 1e-9 relative. Measured: 3e-15 (five-bar),
    8e-13 (Delta)."""
    folder, directory, errors = round_trip
    _cli("fit", directory / "run.mcap", "--model", ROOT / "datasets" / folder / "model.yaml",
         "--out", directory / "yaml_fit.json")
    _cli("validate", directory / "yaml_fit.json", directory / "other.mcap", "--out", directory / "yaml_val.json")
    yaml_error = json.loads((directory / "yaml_val.json").read_text())["relative_error_percent"]
    assert yaml_error == pytest.approx(errors["fit", "other"], rel=1e-9)


def test_physical_fit_succeeds(round_trip) -> None:
    """``--estimator physical`` with the URDF + overlay (the case that failed is the Delta: before the
    fix, with its arms' drive and friction columns lost, Clarabel failed and SCS was inaccurate)."""
    folder, directory, _ = round_trip
    model = ROOT / "datasets" / folder / "urdf_overlay.yaml"
    out = directory / "physical.json"
    res = _cli("fit", directory / "run.mcap", "--model", model, "--estimator", "physical", "--out", out)
    assert "smallest pseudo-inertia eigenvalue per body" in res.output
    doc = json.loads(out.read_text())
    assert doc["success"]
    check_document(doc, _setup(model)[2].kb)
