"""End to end from the command line: simulate → fit → report → validate, as a user runs it.

Checks the interface contracts of ``ident.fit/1`` (docs/files/fit-json.md): its fields (per parameter ``name``,
``value``, ``std``, ``rsd_percent``, ``nominal``, ``unit``, ``expression``; ``cond``,
``samples``, ``estimator``, ``residual_rms`` by joint, ``relative_error_percent``, processing
settings, model path and hash), ``ident report`` rebuilding the same table from the file alone
in every format, ``ident.validation/1`` fields, the plot, refusal to overwrite outputs without
``--force``, and one-line errors for bad input (missing joint, unknown estimator, a truncated
fit file).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli_checks import one_line_error, run

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"




@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    for name, seed in (("fit.mcap", 1), ("val.mcap", 2)):
        res = run("simulate", MODEL, "--trajectory", "multisine", "--out", d / name, "--duration", "30",
                  "--seed", seed, "--torque-noise", "0.01", "--encoder-counts", 2**18)
        assert res.exit_code == 0, res.output
    return d


@pytest.fixture(scope="module")
def fitted(logs):
    out = logs / "fit.json"
    res = run("fit", logs / "fit.mcap", "--model", MODEL, "--out", out, "--estimator", "wls")
    assert res.exit_code == 0, res.output
    return out, res.stdout


def test_fit_json_contract(fitted) -> None:
    out, stdout = fitted
    doc = json.loads(out.read_text())
    assert doc["schema"] == "ident.fit/1"
    assert doc["estimator"] == "wls" and doc["samples"] > 100 and doc["cond"] > 1
    assert set(doc["residual_rms"]) == {"z0b", "alpha"}
    assert 0 < doc["relative_error_percent"] < 5
    for p in doc["parameters"]:
        assert {"name", "value", "std", "rsd_percent", "nominal", "unit", "expression"} <= set(p)
    # the model path resolves from the fit file's directory, wherever the fit is used from
    assert (out.parent / doc["model"]["path"]).resolve() == MODEL.resolve() and len(doc["model"]["sha256"]) == 64
    assert doc["model"]["absolute_path"] == str(MODEL.resolve())
    assert doc["processing"]["cutoff_hz"] == 10.0
    names = [p["name"] for p in doc["parameters"]]
    assert all(n in stdout for n in names)  # the printed table lists every base parameter


@pytest.mark.parametrize("fmt", ["text", "md", "csv", "tex", "html"])
def test_report_rebuilds_the_table(fitted, fmt) -> None:
    out, stdout = fitted
    res = run("report", out, "--format", fmt)
    assert res.exit_code == 0, res.output
    if fmt == "text":
        assert res.stdout == stdout
    doc = json.loads(out.read_text())
    for p in doc["parameters"]:
        assert p["name"] in res.stdout
    assert "condition number" in res.stdout


def test_validate(fitted, logs) -> None:
    out, _ = fitted
    val, plot = logs / "validation.json", logs / "validation.png"
    res = run("validate", out, logs / "val.mcap", "--out", val, "--plot", plot)
    assert res.exit_code == 0, res.output
    doc = json.loads(val.read_text())
    assert doc["schema"] == "ident.validation/1"
    assert 0 < doc["relative_error_percent"] < 5
    assert set(doc["joints"]) == {"z0b", "alpha"}
    for m in doc["joints"].values():
        assert {"rms", "relative_error_percent", "nrms_percent"} <= set(m)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_outputs_are_not_overwritten(fitted, logs) -> None:
    out, _ = fitted
    before = out.read_bytes()
    res = run("fit", logs / "fit.mcap", "--model", MODEL, "--out", out)
    assert res.exit_code == 2 and "--force" in res.stderr
    assert out.read_bytes() == before




def test_bad_inputs(fitted, logs, tmp_path) -> None:
    out, _ = fitted
    one_line_error(run("fit", logs / "fit.mcap", "--model", MODEL, "--estimator", "gls"), "gls")
    other = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
    one_line_error(run("fit", logs / "fit.mcap", "--model", other), "A1")
    broken = tmp_path / "broken.json"
    broken.write_text(out.read_text()[:100])
    one_line_error(run("report", broken), str(broken))
    one_line_error(run("validate", out, tmp_path / "missing.mcap"), "missing.mcap")


def test_uncertainty_options(fitted, logs, tmp_path) -> None:
    """``--uncertainty``: the default is recorded and named in the notes; the bootstrap records its
    draws, seed and blocks; IRLS names its weights; bad values end with a one-line error."""
    out, stdout = fitted
    doc = json.loads(out.read_text())
    assert doc["uncertainty"]["method"] == "bootstrap" and doc["uncertainty"]["block_rule"] == "politis-white"
    assert doc["uncertainty"]["default"] is True and "Panda log halves" in doc["uncertainty"]["calibration"]
    assert "σ from a moving-block bootstrap" in stdout and "calibration: bench/calibration.py" in stdout
    boot = tmp_path / "boot.json"
    res = run("fit", logs / "fit.mcap", "--model", MODEL, "--uncertainty", "bootstrap", "--draws", 30, "--seed", 4,
              "--block-length", 0.4, "--estimator", "irls", "--out", boot)
    assert res.exit_code == 0, res.output
    doc = json.loads(boot.read_text())
    assert doc["estimator"] == "irls" and doc["robust"]["weight"] == "huber"
    assert {k: doc["uncertainty"][k] for k in ("method", "draws", "seed", "block_s")} == {
        "method": "bootstrap", "draws": 30, "seed": 4, "block_s": [0.4]}
    assert "moving-block bootstrap: 30 draws (seed 4" in res.stdout and "IRLS with Huber weights" in res.stdout
    fit_log = logs / "fit.mcap"
    one_line_error(run("fit", fit_log, "--model", MODEL, "--uncertainty", "jackknife"), "--uncertainty 'jackknife'")
    one_line_error(run("fit", fit_log, "--model", MODEL, "--uncertainty", "bootstrap", "--draws", 0), "draws 0")
    one_line_error(run("fit", fit_log, "--model", MODEL, "--uncertainty", "bootstrap", "--block-length", 60),
                    "longer than a quarter of", "--block-length")
    one_line_error(run("fit", fit_log, "--model", MODEL, "--uncertainty", "hac", "--draws", 10),
                    "--draws applies to --uncertainty bootstrap")
    one_line_error(run("fit", fit_log, "--model", MODEL, "--uncertainty", "hac", "--lags", -2), "lags -2")


def test_simulate_is_deterministic(tmp_path) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for path in (a, b):
        assert run("simulate", MODEL, "--trajectory", "multisine", "--out", path, "--duration", "2",
                   "--seed", 5, "--torque-noise", "0.02", "--jitter", "1e-4", "--drop", "0.05").exit_code == 0
    assert a.read_bytes() == b.read_bytes()
