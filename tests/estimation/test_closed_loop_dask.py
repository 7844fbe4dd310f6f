"""The closed-loop estimators on Dask: ``ident fit --estimator iv|didim --workers 2`` equals the serial fit.

Each closed-loop simulation runs where its log's rows are (``LogPasses.per_log``): on a worker,
with the model and the controller shipped to it. The estimates and σ agree with the serial fit's
to round-off of the merged QR factors (1e-10 relative, as ``test_cluster.py`` bounds the other
estimators on Dask), the iteration count is the same and ``compute`` names the engine; so on a
``--fraction`` window, whose start the workers' rows carry.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cli_checks import run

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"


@pytest.fixture(scope="module")
def closed_loop_log(tmp_path_factory) -> tuple[Path, Path]:
    directory = tmp_path_factory.mktemp("dask_closed_loop")
    log = directory / "run.csv"
    res = run("simulate", MODEL, "--trajectory", "multisine", "--duration", 10, "--closed-loop", "--seed", 5,
              "--torque-noise", "0.02", "--position-noise", "2e-5", "--out", log)
    assert res.exit_code == 0, res.output
    return log, directory / "run.controller.yaml"


def _fit(log: Path, controller: Path, estimator: str, out: Path, *extra: object) -> dict:
    res = run("fit", log, "--model", MODEL, "--estimator", estimator, "--uncertainty", "classical",
              "--controller", controller, "--out", out, *extra)
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text())


@pytest.mark.parametrize("estimator", ["iv", "didim"])
def test_workers_give_the_serial_closed_loop_fit(closed_loop_log, estimator, tmp_path) -> None:
    log, controller = closed_loop_log
    serial = _fit(log, controller, estimator, tmp_path / "serial.json")
    dask = _fit(log, controller, estimator, tmp_path / "dask.json", "--workers", 2)
    assert dask["compute"]["engine"] == "dask" and serial["compute"] == {"engine": "serial"}
    assert dask["robust"]["iterations"] == serial["robust"]["iterations"]
    for key in ("value", "std"):
        a = np.array([p[key] for p in serial["parameters"]])
        b = np.array([p[key] for p in dask["parameters"]])
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * np.abs(a).max())


def test_workers_give_the_serial_fit_of_a_window(closed_loop_log, tmp_path) -> None:
    """``--fraction``: each worker's rows carry the window's start (``start_s``), which its loop is sampled from."""
    log, controller = closed_loop_log
    serial = _fit(log, controller, "iv", tmp_path / "serial.json", "--fraction", "0.3:1")
    dask = _fit(log, controller, "iv", tmp_path / "dask.json", "--fraction", "0.3:1", "--workers", 2)
    assert serial["logs"][0]["start_s"] == pytest.approx(3.0, abs=1e-3)
    assert dask["logs"][0]["start_s"] == serial["logs"][0]["start_s"] and dask["compute"]["engine"] == "dask"
    for key in ("value", "std"):
        a = np.array([p[key] for p in serial["parameters"]])
        b = np.array([p[key] for p in dask["parameters"]])
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * np.abs(a).max())
