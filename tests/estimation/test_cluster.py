"""Fits over several logs on Dask: ``ident fit --workers N`` equals the serial fit.

The merged per-log QR factors and the per-log HAC sums computed on a local cluster of two worker
processes give the serial fit's parameters and σ to 1e-10 relative; the library pieces
(:func:`ident.estimation.first_pass.partial_fit`, :func:`ident.estimation.first_pass.merge`, :func:`ident.estimation.uncertainty.log_autocovariances`)
reproduce the serial fit without Dask; the serial path imports no Dask; bad options end with a
one-line error.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cli_checks import one_line_error, run
from ident import defaults

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"




@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[Path]:
    d = tmp_path_factory.mktemp("fleet")
    paths = []
    for seed in (1, 2, 3):
        path = d / f"log{seed}.mcap"
        res = run("simulate", MODEL, "--trajectory", "multisine", "--out", path, "--duration", "20", "--seed", seed,
                  "--torque-noise", "0.01", "--encoder-counts", 2**18)
        assert res.exit_code == 0, res.output
        paths.append(path)
    return paths


@pytest.fixture(scope="module")
def serial(logs) -> dict:
    out = logs[0].parent / "serial.json"
    res = run("fit", *logs, "--model", MODEL, "--out", out)
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text())


def _values(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    return np.array([p["value"] for p in doc["parameters"]]), np.array([p["std"] for p in doc["parameters"]])


def test_workers_give_the_serial_fit(logs, serial) -> None:
    out = logs[0].parent / "dask.json"
    res = run("fit", *logs, "--model", MODEL, "--out", out, "--workers", 2)
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["compute"] == {"engine": "dask", "workers": 2, "scheduler": "local"}
    assert serial["compute"] == {"engine": "serial"}
    assert doc["uncertainty"]["method"] == serial["uncertainty"]["method"] == defaults.UNCERTAINTY
    assert doc["uncertainty"] == serial["uncertainty"]  # the default's lags or blocks, draws, seed
    assert doc["uncertainty"]["rows_in_memory"] is serial["uncertainty"]["rows_in_memory"] is True  # short logs
    values, std = _values(doc)
    expected_values, expected_std = _values(serial)
    np.testing.assert_allclose(values, expected_values, rtol=1e-10, atol=0)
    np.testing.assert_allclose(std, expected_std, rtol=1e-10, atol=0)
    assert [log["path"] for log in doc["logs"]] == [log["path"] for log in serial["logs"]]
    assert doc["samples"] == serial["samples"]


@pytest.mark.parametrize(("estimator", "uncertainty", "budget", "start"), [
    ("ols", "bootstrap", None, "spawn"), ("irls", "hac", None, None), ("irls", "classical", 0, None), ("wls", "hac", 0, None)])
def test_every_method_on_workers_gives_the_serial_fit(logs, tmp_path, monkeypatch, estimator, uncertainty, budget,
                                                      start) -> None:
    """Bootstrap draws and IRLS iterations on the workers (per-log pieces, merged on the client)
    equal the serial fit; with no row budget (``budget`` 0: the local workers are forked from
    this process, so they inherit it) every pass processes the logs again, to the same result;
    workers started as fresh interpreters (``IDENT_DASK_START=spawn``) too."""
    import ident.estimation.passes

    if start is not None:
        monkeypatch.setenv("IDENT_DASK_START", start)
    if budget is not None:
        monkeypatch.setattr(ident.estimation.passes, "ROW_BUDGET", budget)
    args = (*logs, "--model", MODEL, "--estimator", estimator, "--uncertainty", uncertainty)
    docs = []
    for name, extra in (("serial", ()), ("dask", ("--workers", 2))):
        res = run("fit", *args, "--out", tmp_path / f"{name}.json", *extra)
        assert res.exit_code == 0, res.output
        docs.append(json.loads((tmp_path / f"{name}.json").read_text()))
    serial_doc, dask_doc = docs
    assert dask_doc["compute"]["engine"] == "dask"
    for doc in docs:
        assert doc["uncertainty"]["method"] == uncertainty
        assert doc["uncertainty"]["rows_in_memory"] is (budget is None)
    assert dask_doc["uncertainty"] == serial_doc["uncertainty"]  # lags, blocks, draws, seed
    assert dask_doc.get("robust") == serial_doc.get("robust")  # IRLS: iterations, down-weighted share
    for (values, std), (expected_values, expected_std) in [(_values(dask_doc), _values(serial_doc))]:
        np.testing.assert_allclose(values, expected_values, rtol=1e-10, atol=0)
        np.testing.assert_allclose(std, expected_std, rtol=1e-10, atol=0)


def test_an_existing_cluster_gives_the_serial_fit(logs, serial, remote, tmp_path) -> None:
    """``--scheduler ADDRESS`` on a cluster started with Dask's own commands: same parameters and σ."""
    out = tmp_path / "remote.json"
    res = run("fit", *logs, "--model", MODEL, "--out", out, "--scheduler", remote)
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["compute"] == {"engine": "dask", "workers": 2, "scheduler": remote}
    values, std = _values(doc)
    expected_values, expected_std = _values(serial)
    np.testing.assert_allclose(values, expected_values, rtol=1e-10, atol=0)
    np.testing.assert_allclose(std, expected_std, rtol=1e-10, atol=0)


def test_library_pieces_give_the_serial_fit(logs) -> None:
    from ident.estimation.first_pass import base_rows, merge, partial_fit, replay_log
    from ident.estimation.fit import estimate, fit
    from ident.estimation.inputs import effort_gains, load_logs, setup_model
    from ident.logs.processing import Processing
    from ident.estimation.uncertainty import (
        JointWeights,
        UncertaintySettings,
        choose_lags,
        hac_covariance,
        log_autocovariances,
        log_pilot,
        pilot_shares,
    )

    setup = setup_model(MODEL, None, None)
    settings = Processing()

    def opened():
        return load_logs(logs, setup.robot, "/joint_states", effort_gains(None, setup.robot))

    reference = fit(setup.regressor, setup.base, opened(), settings, uncertainty=UncertaintySettings("hac"))
    rows = base_rows(setup.regressor, setup.base)
    partials = [partial_fit(log, rows, setup.base, settings) for log in opened()]
    acc = merge(partials)
    est = estimate(acc, settings, "ols")
    np.testing.assert_allclose(est.values, reference.values, rtol=1e-12, atol=0)
    weights = JointWeights(np.array([est.weights[j] for j in acc.joints]))

    def replay(log, partial):
        return lambda push: replay_log(log, rows, settings, partial, push)

    shares = pilot_shares([p.samples for p in partials])
    products = [log_pilot(replay(log, p), weights, est.values, s) for log, p, s in zip(opened(), partials, shares) if s]
    lags = choose_lags(sum(d0 for d0, _ in products), sum(d1 for _, d1 in products), sum(shares), [p.samples for p in partials])
    assert lags == reference.uncertainty["lags"]
    gamma = sum(log_autocovariances(replay(log, p), weights, est.values, lags) for log, p in zip(opened(), partials))
    unc = hac_covariance(gamma, est.r_inv, sum(f.rows for f in acc.factors), UncertaintySettings("hac"),
                         [p.rate for p in partials])
    np.testing.assert_allclose(np.sqrt(np.diag(unc.covariance)), reference.std, rtol=1e-10, atol=0)


def test_serial_fit_imports_no_dask(logs, tmp_path) -> None:
    code = ("import sys, cli\nsys.argv = ['ident'] + sys.argv[1:]\ntry:\n    cli.main()\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", code, "fit", str(logs[0]), "--model", str(MODEL),
                           "--out", str(tmp_path / "fit.json")], cwd=ROOT, capture_output=True, text=True, check=True)
    assert (tmp_path / "fit.json").is_file(), proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_dask_imported_while_the_collector_is_off(logs, tmp_path) -> None:
    """``ident fit --workers`` imports Dask before its work starts (the collector resumes, the
    imports frozen, then the workers fork), not after: the option checks do not start it early."""
    code = ("import sys, cli\nfirst = []\nresume = cli.collect_from_here\n"
            "def spy():\n    first.append(first or 'dask.distributed' in sys.modules)\n    resume()\n"
            "cli.collect_from_here = spy\nsys.argv = ['ident'] + sys.argv[1:]\n"
            "try:\n    cli.main()\nexcept SystemExit:\n    pass\nprint(first[0])\n")
    proc = subprocess.run([sys.executable, "-c", code, "fit", str(logs[0]), "--model", str(MODEL), "--workers", "1",
                           "--out", str(tmp_path / "fit.json")], cwd=ROOT, capture_output=True, text=True, check=True)
    assert (tmp_path / "fit.json").is_file(), proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "True"




def test_bad_cluster_options(logs) -> None:
    base = ("fit", logs[0], "--model", MODEL)
    one_line_error(run(*base, "--workers", 0), "--workers 0")
    one_line_error(run(*base, "--workers", 2, "--scheduler", "tcp://127.0.0.1:1"), "--workers and --scheduler")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("IDENT_DASK_START", "teleport")
        one_line_error(run(*base, "--workers", 2), "IDENT_DASK_START='teleport'", "fork")
    one_line_error(run(*base, "--scheduler", "tcp://127.0.0.1:1", "--scheduler-timeout", 1), "tcp://127.0.0.1:1",
                    "no Dask scheduler answered")


def test_local_workers_configured_for_batch_fits() -> None:
    """Local workers share the cores out as ident threads, run without Dask's fixed malloc trim
    threshold and its statistical profiler; the scheduler does not steal work nor take port 8787;
    this process's environment is as it was afterwards."""
    import os

    import dask.config

    from ident.runtime import threads
    from ident.estimation.dask_fit import connect

    before = dict(os.environ)

    def state() -> tuple:
        return (os.environ.get(threads.ENV), os.environ.get("MALLOC_TRIM_THRESHOLD_"),
                dask.config.get("distributed.worker.profile.enabled"))

    with connect(2) as client:
        seen = list(client.run(state).values())
        stealing = client.run_on_scheduler(lambda dask_scheduler: "stealing" in dask_scheduler.extensions)
        http_port = client.scheduler_info()["services"].get("dashboard")
        http_host = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.http_server.address)
    share = str(max(1, threads.count() // 2))
    assert len(seen) == 2
    for ident_threads, trim, profiling in seen:
        assert (ident_threads, trim, profiling) == (share, None, False)
    assert not stealing
    assert http_port != 8787 and http_host == "127.0.0.1"  # a free port, loopback only: 8787 may be the user's own Dask
    assert dict(os.environ) == before
