"""Stribeck round trip: a log simulated with Stribeck friction of known ``vs``, ``δ`` fitted back.

* ``speed: auto`` on both joints of the 2-DOF pick-and-place (``ident simulate``, 1 % torque
  noise): the truth lies within the 99.73 % profile-likelihood region of the search's speeds
  (Wilks: ``2 n (Σ_j log rms_j(vs_true) - Σ_j log rms_j(vs_hat)) ≤ χ²₂(0.9973) = 11.83`` with ``n``
  rows per joint, the criterion the search minimises; checked in absolute value, so speeds that
  fit worse than the truth by more than that fail too), the friction parameters ``Fv``, ``Fc``,
  ``Fst`` (and the static level ``Fs = Fc + Fst``, its σ from the covariance) lie within ±3σ of
  the truth (bootstrap σ), the fit file records the speeds and rebuilds the same model.
* ``--estimator physical`` keeps ``Fst ≥ 0`` where the truth is negative (OLS finds it negative).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

import ident
from cli_checks import run
from ident.defaults import PHYSICAL_TOLERANCE
from ident.estimation.inputs import setup_from_fit
from ident.estimation.result import FitResult
from ident.estimation.stribeck import residual_objective

ROOT = Path(__file__).resolve().parents[2]
PICK_AND_PLACE = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
TRUTH = {"z0b": {"viscous": 20.0, "coulomb": 15.0, "stribeck": {"speed": 0.05, "exponent": 2.0, "excess": 10.0}},
         "alpha": {"viscous": 0.5, "coulomb": 1.0, "stribeck": {"speed": 0.1, "exponent": 2.0, "excess": 0.8}}}
#: χ²₂ quantile of 0.9973 (the two-sided ±3σ probability), for two searched speeds.
CHI2_2_3SIGMA = 11.829


def _model(directory: Path, friction: dict, name: str) -> Path:
    doc = yaml.safe_load(PICK_AND_PLACE.read_text())
    for joint in doc["joints"]:
        joint["friction"] = friction[joint["name"]]
    path = directory / name
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    directory = tmp_path_factory.mktemp("stribeck")
    truth = _model(directory, TRUTH, "truth.yaml")
    log = directory / "log.csv"
    res = run("simulate", truth, "--trajectory", "multisine", "--out", log, "--duration", 60, "--seed", 1,
              "--torque-noise", 0.01)
    assert res.exit_code == 0, res.output
    return truth, log


def test_searched_speeds_and_friction_round_trip(logged: tuple[Path, Path], tmp_path: Path) -> None:
    truth, log = logged
    auto = {j: {**f, "stribeck": {"speed": "auto", "exponent": 2.0}} for j, f in TRUTH.items()}
    result = ident.fit(_model(truth.parent, auto, "auto.yaml"), log, estimator="ols", uncertainty="bootstrap")
    search = result.model["stribeck_search"]
    assert set(search["speeds"]) == {"z0b", "alpha"} and not search["at_bound"]
    at_truth = ident.fit(truth, log, estimator="ols", uncertainty="classical")
    # both ways: the truth within the region around the search's optimum, and the search's speeds no
    # worse than the truth by more than that (a search that missed the optimum fails here)
    excess = result.samples * (residual_objective(at_truth) - residual_objective(result))
    assert abs(excess) <= CHI2_2_3SIGMA / 2, (search["speeds"], excess)
    value = dict(zip(result.names, result.values))
    std = dict(zip(result.names, result.std))
    for j, joint in enumerate(("z0b", "alpha"), start=1):
        f = TRUTH[joint]
        for name, true in ((f"Fv{j}", f["viscous"]), (f"Fc{j}", f["coulomb"]), (f"Fst{j}", f["stribeck"]["excess"])):
            assert abs(value[name] - true) <= 3 * std[name], (name, value[name], true, std[name])
        pick = np.array([n in (f"Fc{j}", f"Fst{j}") for n in result.names], float)
        fs_std = float(np.sqrt(pick @ result.covariance @ pick))
        fs = value[f"Fc{j}"] + value[f"Fst{j}"]
        assert abs(fs - (f["coulomb"] + f["stribeck"]["excess"])) <= 3 * fs_std, (joint, fs, fs_std)
    document = tmp_path / "fit.json"
    document.write_text(result.to_json())
    again = FitResult.from_dict(__import__("json").loads(document.read_text()))
    rebuilt = setup_from_fit({**again.model, "path": str(truth.parent / "auto.yaml")}, document)
    speeds = {j.name: j.friction.stribeck_speed for j in rebuilt.robot.joints}
    assert speeds == search["speeds"]
    assert "Stribeck speed vs per joint" in result.summary() and "searched" in result.summary()


def test_physical_fit_keeps_the_excess_non_negative(logged: tuple[Path, Path]) -> None:
    truth, _ = logged
    negative = {**TRUTH, "alpha": {**TRUTH["alpha"], "stribeck": {**TRUTH["alpha"]["stribeck"], "excess": -0.3}}}
    model = _model(truth.parent, negative, "negative.yaml")
    log = truth.parent / "negative.csv"
    res = run("simulate", model, "--trajectory", "multisine", "--out", log, "--duration", 30, "--seed", 2,
              "--torque-noise", 0.01)
    assert res.exit_code == 0, res.output
    ols = ident.fit(model, log, estimator="ols", uncertainty="classical")
    assert ols.values[ols.names.index("Fst2")] < 0
    physical = ident.fit(model, log, estimator="physical", uncertainty="classical")
    standard = {p.name: p.value for p in physical.standard_parameters}
    scale = max(abs(v) for n, v in standard.items() if n.startswith("Fst"))
    assert standard["Fst2"] >= -PHYSICAL_TOLERANCE * scale, standard["Fst2"]
    assert physical.values[physical.names.index("Fst2")] >= -PHYSICAL_TOLERANCE * scale


def test_auto_speeds_need_the_serial_fit(logged: tuple[Path, Path]) -> None:
    truth, log = logged
    auto = {j: {**f, "stribeck": {"exponent": 2.0}} for j, f in TRUTH.items()}
    with pytest.raises(ValueError, match="serial fit only"):
        ident.fit(_model(truth.parent, auto, "auto_dask.yaml"), log, workers=1)
