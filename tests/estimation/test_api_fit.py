"""``ident.fit`` (the Python API of ``ident fit``) and its :class:`ident.FitResult`.

The API fit of a simulated log of the bundled 2-DOF pick-and-place robot equals the command's
``fit.json`` (every field but the model's recorded paths), with options given by their
command-line names; logs in memory (:class:`ident.estimation.first_pass.LogData`) fit as their
file does. ``summary()`` and ``_repr_html_()`` equal ``ident report``'s text and HTML of the
command's file; ``to_frame()`` holds the file's values and σ; ``predict()`` equals
``ident torque`` on a trajectory file and the standard regressor's ``Y_b β`` computed here.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import ident
from cli_checks import run
from ident.estimation.first_pass import LogData
from ident.estimation.inputs import setup_model

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("api") / "log.csv"
    res = run("simulate", MODEL, "--trajectory", "multisine", "--out", path, "--duration", "20", "--seed", 7,
              "--torque-noise", "0.01")
    assert res.exit_code == 0, res.output
    return path


def _cli_fit(log: Path, out: Path, *args: object) -> dict:
    res = run("fit", log, "--model", MODEL, "--out", out, *args)
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text())


def _without_model(doc: dict) -> dict:
    """The document without the model's recorded paths (relative to where the file is written)."""
    return {**doc, "model": {k: v for k, v in doc["model"].items() if k not in ("path", "absolute_path")}}


@pytest.mark.parametrize(("kwargs", "args"), [
    ({"estimator": "wls", "uncertainty": "hac", "cutoff": 8.0, "min_speed": 0.0},
     ("--estimator", "wls", "--uncertainty", "hac", "--cutoff", 8, "--min-speed", 0)),
    ({"fraction": "0:0.8", "draws": 150, "seed": 3}, ("--fraction", "0:0.8", "--draws", 150, "--seed", 3)),
    ({"estimator": "irls", "uncertainty": "classical"}, ("--estimator", "irls", "--uncertainty", "classical")),
])
def test_api_fit_equals_the_command(log, tmp_path, kwargs, args) -> None:
    doc = _cli_fit(log, tmp_path / "fit.json", *args)
    result = ident.fit(MODEL, log, **kwargs)
    assert _without_model(json.loads(result.to_json())) == _without_model(doc)
    assert Path(doc["model"]["absolute_path"]) == MODEL.resolve()


def test_logs_in_memory_fit_as_their_file(log) -> None:
    with log.open() as f:
        header = next(csv.reader(f))
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    column = {name: k for k, name in enumerate(header)}
    joints = ("z0b", "alpha")
    memory = LogData(str(log), data[:, column["t"]], data[:, [column[f"q_{j}"] for j in joints]],
                     data[:, [column[f"dq_{j}"] for j in joints]], data[:, [column[f"tau_{j}"] for j in joints]])
    from_file = ident.fit(MODEL, [log], estimator="wls", uncertainty="classical", logged_velocity=True)
    in_memory = ident.fit(MODEL, [memory], estimator="wls", uncertainty="classical", logged_velocity=True)
    # the same samples and processing: equal up to the round-off of the file's decimal digits (17 significant)
    np.testing.assert_allclose(in_memory.values, from_file.values, rtol=1e-9, atol=0)
    np.testing.assert_allclose(in_memory.std, from_file.std, rtol=1e-9, atol=0)
    assert in_memory.samples == from_file.samples
    with pytest.raises(ValueError, match="give paths"):
        ident.fit(MODEL, [memory], workers=2)


def test_a_loaded_model_fits_as_its_file(log) -> None:
    from_file = ident.fit(MODEL, log, estimator="wls", uncertainty="hac")
    for model in (ident.load_model(MODEL), setup_model(MODEL, None, None)):
        loaded = ident.fit(model, log, estimator="wls", uncertainty="hac")
        assert json.loads(loaded.to_json())["parameters"] == json.loads(from_file.to_json())["parameters"]
        np.testing.assert_array_equal(loaded.covariance, from_file.covariance)
    assert loaded.model["path"] == str(MODEL) and ident.fit(ident.load_model(MODEL), log).model["path"] is None
    with pytest.raises(ValueError, match="a loaded model has its drive terms"):
        ident.fit(ident.load_model(MODEL), log, friction={"viscous"})


@pytest.fixture(scope="module")
def fitted(log, tmp_path_factory) -> tuple[ident.FitResult, Path, dict]:
    out = tmp_path_factory.mktemp("api_fit") / "fit.json"
    doc = _cli_fit(log, out, "--estimator", "wls")
    return ident.fit(MODEL, log, estimator="wls"), out, doc


def test_summary_and_html_are_the_report(fitted) -> None:
    result, out, _ = fitted
    for fmt, text in (("text", result.summary()), ("md", result.summary("md")), ("html", result._repr_html_())):
        res = run("report", out, "--format", fmt)
        assert res.exit_code == 0, res.output
        assert text == res.stdout
    with pytest.raises(ValueError, match="format 'pdf'"):
        result.summary("pdf")


def test_json_round_trip(fitted) -> None:
    result, out, doc = fitted
    again = ident.FitResult.from_json(result.to_json())
    assert json.loads(again.to_json()) == json.loads(result.to_json()) == _without_model(doc) | {"model": result.model}
    assert again.setup is None and result.setup is not None  # the model is not part of the document
    with pytest.raises(ValueError, match="not JSON"):
        ident.FitResult.from_json("{parameters")


def test_to_frame_holds_the_file(fitted) -> None:
    result, _, doc = fitted
    frame = result.to_frame()
    assert list(frame.index) == [p["name"] for p in doc["parameters"]] and frame.index.name == "parameter"
    for column in ("value", "std", "rsd_percent", "nominal", "unit", "expression"):
        assert list(frame[column]) == [p[column] for p in doc["parameters"]], column
    np.testing.assert_allclose(frame["rsd_percent"], 100 * frame["std"] / frame["value"].abs(), rtol=1e-12)


def test_predict_is_the_torque_command_and_y_beta(fitted, tmp_path) -> None:
    result, out, _ = fitted
    rng = np.random.default_rng(11)
    n = 50
    q = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-1.0, 1.0, n)])
    dq, ddq = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    trajectory = tmp_path / "traj.csv"
    names = ["t", "q_z0b", "q_alpha", "dq_z0b", "dq_alpha", "ddq_z0b", "ddq_alpha"]
    np.savetxt(trajectory, np.column_stack([np.arange(n) * 1e-3, q, dq, ddq]), delimiter=",", header=",".join(names),
               comments="", fmt="%.17g")
    res = run("torque", out, "--trajectory", trajectory, "--out", tmp_path / "tau.csv")
    assert res.exit_code == 0, res.output
    expected = np.loadtxt(tmp_path / "tau.csv", delimiter=",", skiprows=1)[:, 1:3]
    tau = result.predict(q, dq, ddq)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12 * scale)  # the file's 17 digits
    setup = setup_model(MODEL, None, None)
    y = setup.regressor(q, dq, ddq)  # (n, joints, standard parameters)
    direct = np.einsum("njk,k->nj", y[:, :, list(setup.base.independent)], result.values)
    np.testing.assert_allclose(tau, direct, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(result.predict(q[3], dq[3], ddq[3]), tau[3], rtol=0, atol=1e-12 * scale)  # one sample
    rebuilt = ident.FitResult.from_json(out.read_text())  # no model at hand: rebuilt from the record
    np.testing.assert_allclose(rebuilt.predict(q, dq, ddq), tau, rtol=0, atol=1e-12 * scale)
    with pytest.raises(ValueError, match="equal shape"):
        result.predict(q[:, :1], dq, ddq)
