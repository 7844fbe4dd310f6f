"""``ident fleet``: manifests, resume, failures, the outlier report, a killed worker.

* Manifests (CSV and YAML): globs sorted, paths relative to the manifest, dates; every bad row is
  a one-line error naming file, row and column (exit code 2 from the command line).
* Resume: a second run fits nothing; changing one log's bytes refits exactly that robot (a touch
  that keeps the bytes refits nothing); other fit options refit every robot.
* A robot whose fit fails is listed with its one-line error, the others are fitted and reported,
  exit code 1; a rerun tries only that robot again.
* A simulated fleet of 22 pick-and-place robots, parameters drawn around the nominal (5 %), two
  with one friction coefficient raised by 50 %: the report flags exactly those two robots and
  parameters, by a wide margin on both sides of k.
* A worker killed with SIGKILL in the middle of a ``--workers 2`` run loses no result: the run
  finishes with every fit, or a rerun fits exactly the missing ones.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from cli_checks import run
from ident.estimation.options import FitOptions
from ident.fleet.runs import ManifestError, read_manifest
from ident.fleet.report import deviations
from ident.estimation.uncertainty import UncertaintySettings

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
sys.path.insert(0, str(ROOT / "datasets"))
from simulate_fleet import FAULTS, simulate_fleet  # noqa: E402




@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """Three robots, one log each (10 s at 250 Hz), no faults."""
    d = tmp_path_factory.mktemp("small")
    simulate_fleet(MODEL, d / "manifest.csv", robots=3, seed=7, faults={}, duration=10.0, rate=250.0)
    return d


def _copy(small: Path, tmp_path: Path) -> Path:
    shutil.copytree(small, tmp_path / "fleet")
    manifest = tmp_path / "fleet" / "manifest.csv"
    manifest.write_text(manifest.read_text().replace(os.path.relpath(MODEL, small), str(MODEL)))
    return manifest


def _fits(out: Path) -> dict[str, int]:
    """Each fit.json's modification time (ns), by robot/date."""
    return {str(p.parent.relative_to(out)): p.stat().st_mtime_ns for p in sorted(out.glob("*/*/fit.json"))}


def _to_fit(res) -> int:
    match = re.search(r"(\d+) to fit", res.output)
    assert match, res.output
    return int(match.group(1))


# -- manifests ----------------------------------------------------------------------------------


def test_csv_and_yaml_manifests_give_the_same_rows(small, tmp_path) -> None:
    logs = tmp_path / "logs"
    shutil.copytree(small / "logs", logs / "pp01")
    for name in ("b.csv", "a.csv"):  # a glob is expanded in sorted order
        shutil.copy(next((logs / "pp01").glob("pp01_*")), logs / "pp01" / name)
    (tmp_path / "models").mkdir()
    shutil.copy(MODEL, tmp_path / "models" / "pp.yaml")
    (tmp_path / "fleet.csv").write_text(
        "robot,model,logs,date,label\n"
        "# comment rows and blank rows are skipped\n\n"
        "pp01,models/pp.yaml,logs/pp01/[ab].csv,2024-03-01,after service\n"
        "pp02,models/pp.yaml,logs/pp01/pp02_2024-01-15.csv ; logs/pp01/pp03_*.csv,,\n")
    (tmp_path / "fleet.yaml").write_text(
        "model: models/pp.yaml\n"
        "robots:\n"
        "  - {robot: pp01, logs: 'logs/pp01/[ab].csv', date: 2024-03-01, label: after service}\n"
        "  - robot: pp02\n"
        "    logs: [logs/pp01/pp02_2024-01-15.csv, logs/pp01/pp03_*.csv]\n")
    csv_rows, yaml_rows = read_manifest(tmp_path / "fleet.csv"), read_manifest(tmp_path / "fleet.yaml")
    strip = [(e.robot, e.date, e.label, e.model, e.logs) for e in csv_rows]
    assert strip == [(e.robot, e.date, e.label, e.model, e.logs) for e in yaml_rows]
    folder = logs / "pp01"
    assert strip[0] == ("pp01", "2024-03-01", "after service", str(tmp_path / "models" / "pp.yaml"),
                        (str(folder / "a.csv"), str(folder / "b.csv")))
    assert strip[1][1] is None and strip[1][4] == (str(folder / "pp02_2024-01-15.csv"), str(folder / "pp03_2024-01-15.csv"))
    assert [e.folder for e in csv_rows] == ["pp01/2024-03-01", "pp02/undated"]


GOOD = "pp01,m.yaml,l1.csv,2024-01-01,\n"
BAD_CSV = {
    "unknown column": ("robot,model,log\npp01,m.yaml,l1.csv\n", "line 1 (header): unknown column 'log'"),
    "missing column": ("robot,logs\npp01,l1.csv\n", "missing column 'model'"),
    "semicolons": ("robot;model;logs\npp01;m.yaml;l1.csv\n", "separate the columns by commas"),
    "cells": ("robot,model,logs,date,label\npp01,m.yaml,l1.csv,l2.csv,2024-01-01,x\n", "line 2: 6 cells"),
    "robot id": ("robot,model,logs\npp/01,m.yaml,l1.csv\n", "line 2, column robot: 'pp/01' is not a robot id"),
    "reserved": ("robot,model,logs\nplots,m.yaml,l1.csv\n", "line 2, column robot: 'plots' is reserved"),
    "date": ("robot,model,logs,date\npp01,m.yaml,l1.csv,2024-13-01\n", "line 2, column date: '2024-13-01'"),
    "no model": ("robot,model,logs\npp01,nope.yaml,l1.csv\n", "line 2, column model: nope.yaml: no such file"),
    "glob": ("robot,model,logs\npp01,m.yaml,*.mcap\n", "line 2, column logs: '*.mcap' matches no file"),
    "no log": ("robot,model,logs\npp01,m.yaml,l1.csv;gone.csv\n", "line 2, column logs: gone.csv: no such file"),
    "twice": ("robot,model,logs,date,label\n" + GOOD + "pp01,m.yaml,l2.csv,2024-01-01,\n",
              "line 3: robot pp01 on 2024-01-01 is already given at line 2"),
    "undated": ("robot,model,logs,date\npp01,m.yaml,l1.csv,\npp01,m.yaml,l2.csv,2024-01-01\n",
                "line 3: robot pp01 has several rows (line 2), so each needs a date"),
    "case": ("robot,model,logs\npp01,m.yaml,l1.csv\nPP01,m.yaml,l2.csv\n", "differ only by case"),
    "shared log": ("robot,model,logs\npp01,m.yaml,l1.csv\npp02,m.yaml,l1.csv\n",
                   "l1.csv is also listed at line 2 (robot pp01)"),
    "empty": ("robot,model,logs\n", "lists no robot"),
}
BAD_YAML = {
    "list": ("robots: {pp01: x}\n", "expected 'robots:' with a list"),
    "key": ("robots:\n  - {robot: pp01, model: m.yaml, log: l1.csv}\n", "robots[0]: unknown column 'log'"),
    "top": ("robot: [pp01]\n", "unknown top-level key 'robot'"),
    "logs": ("robots:\n  - {robot: pp01, model: m.yaml, logs: [1]}\n", "robots[0], column logs: expected one or more"),
    "datetime": ("robots:\n  - {robot: pp01, model: m.yaml, logs: l1.csv, date: 2024-01-01 10:00:00}\n",
                 "robots[0], column date: datetime.datetime(2024, 1, 1, 10, 0): expected a date YYYY-MM-DD"),
    "syntax": ("robots: [\n", "not valid YAML"),
}


@pytest.mark.parametrize(("kind", "case"), [("csv", k) for k in BAD_CSV] + [("yaml", k) for k in BAD_YAML])
def test_bad_manifests_are_one_line_errors(tmp_path, kind, case) -> None:
    text, message = (BAD_CSV if kind == "csv" else BAD_YAML)[case]
    (tmp_path / "m.yaml").write_text(MODEL.read_text())
    for log in ("l1.csv", "l2.csv"):
        (tmp_path / log).write_text("t\n")
    manifest = tmp_path / f"fleet.{kind}"
    manifest.write_text(text)
    with pytest.raises(ManifestError) as info:
        read_manifest(manifest)
    assert message in str(info.value) and str(info.value).startswith(str(manifest)) and "\n" not in str(info.value)
    res = run("fleet", manifest, "--out", tmp_path / "out")
    assert res.exit_code == 2 and "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1, res.output
    assert not (tmp_path / "out").exists()


def test_output_directory_and_options_are_checked(small, tmp_path) -> None:
    manifest = _copy(small, tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    res = run("fleet", manifest, "--out", other)
    assert res.exit_code == 2 and "did not write" in res.output, res.output
    for args, message in ((["--k", "0"], "--k 0"), (["--estimator", "lsq"], "--estimator 'lsq'"),
                          (["--workers", "0"], "--workers 0"), (["--lags", "3", "--uncertainty", "classical"], "--lags")):
        res = run("fleet", manifest, "--out", tmp_path / "out", *args)
        assert res.exit_code == 2 and message in res.output, res.output
    assert (other / "notes.txt").read_text() == "mine" and not (tmp_path / "out").exists()


# -- resume and failures ------------------------------------------------------------------------


def test_resume_refits_only_what_changed(small, tmp_path) -> None:
    manifest = _copy(small, tmp_path)
    out = tmp_path / "out"
    res = run("fleet", manifest, "--out", out, "--uncertainty", "classical")
    assert res.exit_code == 0 and _to_fit(res) == 3, res.output
    first = _fits(out)
    assert list(first) == ["pp01/2024-01-15", "pp02/2024-01-15", "pp03/2024-01-15"]
    doc = json.loads((out / "pp02" / "2024-01-15" / "fit.json").read_text())
    assert doc["schema"] == "ident.fit/1" and doc["extra"]["fleet"]["robot"] == "pp02"
    assert run("report", out / "pp02" / "2024-01-15" / "fit.json").exit_code == 0  # a fit as ident fit writes it

    res = run("fleet", manifest, "--out", out, "--uncertainty", "classical")
    assert res.exit_code == 0 and _to_fit(res) == 0 and _fits(out) == first, res.output

    log = tmp_path / "fleet" / "logs" / "pp02_2024-01-15.csv"
    os.utime(log)  # a new modification time, the same bytes: hashed again, not refitted
    res = run("fleet", manifest, "--out", out, "--uncertainty", "classical")
    assert _to_fit(res) == 0 and _fits(out) == first, res.output

    lines = log.read_text().splitlines()
    lines[100] = ",".join(f"{float(x) * 1.0001!r}" for x in lines[100].split(","))  # one sample's bytes
    log.write_text("\n".join(lines) + "\n")
    res = run("fleet", manifest, "--out", out, "--uncertainty", "classical")
    assert res.exit_code == 0 and _to_fit(res) == 1, res.output
    second = _fits(out)
    assert [k for k in first if first[k] != second[k]] == ["pp02/2024-01-15"]

    res = run("fleet", manifest, "--out", out, "--uncertainty", "classical", "--cutoff", "8")
    assert _to_fit(res) == 3, res.output
    assert json.loads((out / "fleet.json").read_text())["options"]["processing"]["cutoff_hz"] == 8.0


def test_an_existing_cluster_gives_the_serial_fleet(small, tmp_path, remote) -> None:
    """``--scheduler ADDRESS`` on a cluster started with Dask's own commands: every row fitted on
    its workers, the same parameters as the serial run's."""
    manifest = _copy(small, tmp_path)
    docs = {}
    for name, extra in (("serial", ()), ("remote", ("--scheduler", remote))):
        res = run("fleet", manifest, "--out", tmp_path / name, "--uncertainty", "classical", *extra)
        assert res.exit_code == 0 and _to_fit(res) == 3, res.output
        docs[name] = {k: json.loads((tmp_path / name / k / "fit.json").read_text()) for k in _fits(tmp_path / name)}
    assert list(docs["remote"]) == list(docs["serial"])
    for key, doc in docs["remote"].items():
        assert doc["compute"] == {"engine": "serial"}  # each row is one serial fit on a worker
        np.testing.assert_allclose([p["value"] for p in doc["parameters"]],
                                   [p["value"] for p in docs["serial"][key]["parameters"]], rtol=1e-12, atol=0)


def test_a_failed_robot_is_reported_and_the_others_go_on(small, tmp_path) -> None:
    manifest = _copy(small, tmp_path)
    broken = tmp_path / "fleet" / "logs" / "pp02_2024-01-15.csv"
    good = broken.read_text()
    broken.write_text("t,q_z0b,tau_z0b\n0,0,0\n0.004,0,0\n")  # not the model's joints
    out = tmp_path / "out"
    res = run("fleet", manifest, "--out", out, "--uncertainty", "classical")
    assert res.exit_code == 1, res.output
    doc = json.loads((out / "fleet.json").read_text())
    assert doc["counts"] == {"rows": 3, "fitted": 2, "up to date": 0, "failed": 1}
    (failed,) = doc["failed"]
    assert failed["robot"] == "pp02" and "alpha" in failed["error"] and "\n" not in failed["error"]
    assert sorted(_fits(out)) == ["pp01/2024-01-15", "pp03/2024-01-15"]
    assert doc["groups"][0]["robots"] == ["pp01", "pp03"]
    assert "pp02" in (out / "fleet.md").read_text() and "pp02" in (out / "fleet.html").read_text()
    assert "error: 1 of 3 fits failed: pp02 2024-01-15" in res.output

    broken.write_text(good)
    res = run("fleet", manifest, "--out", out, "--uncertainty", "classical")
    assert res.exit_code == 0 and _to_fit(res) == 1 and "[1/1] pp02" in res.output, res.output


# -- the simulated fleet ------------------------------------------------------------------------


def test_report_flags_exactly_the_two_robots_with_raised_friction(tmp_path) -> None:
    manifest = simulate_fleet(MODEL, tmp_path / "fleet" / "manifest.csv", robots=22, seed=0, spread=0.05)
    out = tmp_path / "out"
    res = run("fleet", manifest, "--out", out)
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "fleet.json").read_text())
    assert doc["schema"] == "ident.fleet/1" and doc["k"] == 3.5 and doc["counts"]["fitted"] == 22
    faulty = {(f"pp{r + 1:02d}", name) for r, (name, _) in FAULTS.items()}
    assert {(o["robot"], o["parameter"]) for o in doc["outliers"]} == faulty
    (group,) = doc["groups"]
    z = {(v["robot"], p["name"]): v["z"] for p in group["parameters"] for v in p["values"]}
    assert len(z) == 22 * 9
    flagged = min(z[f] for f in faulty)  # both raised: z > 0
    largest_other = max(abs(v) for key, v in z.items() if key not in faulty)
    # Not a fluke of k: measured 9.1 (Fc1 of pp09; Fv2 of pp04 13.4) against 3.2 (Fc2 of pp07).
    assert flagged > 2 * doc["k"] and largest_other < doc["k"], (flagged, largest_other)
    for p in group["parameters"]:  # the statistics, recomputed from the fits
        fits = [json.loads((out / r / "2024-01-15" / "fit.json").read_text()) for r in group["robots"]]
        x = np.array([next(q["value"] for q in f["parameters"] if q["name"] == p["name"]) for f in fits])
        s = np.array([next(q["std"] for q in f["parameters"] if q["name"] == p["name"]) for f in fits])
        median, spread, _ = deviations(x, s)
        assert p["median"] == pytest.approx(float(np.median(x))) == pytest.approx(median)
        assert p["spread"] == pytest.approx(1.4826 * float(np.median(np.abs(x - np.median(x)))))
    for name in ("fleet.md", "fleet.html"):
        text = (out / name).read_text()
        assert all(robot in text for robot, _ in faulty)
    assert all((out / p["plot"]).stat().st_size > 10_000 for p in group["parameters"])


def test_deviation_rule_on_known_values() -> None:
    x = np.array([1.0, 1.1, 0.9, 1.05, 0.95, 3.0])
    std = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    median, spread, z = deviations(x, std)
    assert median == pytest.approx(1.025) and spread == pytest.approx(1.4826 * 0.075)
    assert z[5] == pytest.approx((3.0 - 1.025) / np.hypot(spread, 1.0))  # its own σ shrinks its z
    assert deviations(np.ones(5), np.zeros(5))[2].tolist() == [0.0] * 5


def test_over_dates_and_options_record(tmp_path) -> None:
    manifest = simulate_fleet(MODEL, tmp_path / "fleet" / "manifest.csv", robots=10, dates=2, seed=1, duration=10.0, rate=250.0,
                              faults={2: ("Fc1", 1.5)})
    out = tmp_path / "out"
    res = run("fleet", manifest, "--out", out, "--uncertainty", "classical")
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "fleet.json").read_text())
    assert doc["options"] == FitOptions(uncertainty=UncertaintySettings("classical")).to_dict()
    fc1 = next(p for p in doc["groups"][0]["parameters"] if p["name"] == "Fc1")
    pp03 = sorted((v["date"], v["z"], v["latest"]) for v in fc1["values"] if v["robot"] == "pp03")
    assert [d for d, _, _ in pp03] == ["2024-01-15", "2024-04-14"] and [latest for *_, latest in pp03] == [False, True]
    assert abs(pp03[0][1]) < doc["k"] < pp03[1][1]  # worn between the dates
    assert [(o["robot"], o["date"], o["parameter"]) for o in doc["outliers"]] == [("pp03", "2024-04-14", "Fc1")]


# -- a killed worker ----------------------------------------------------------------------------


def _workers(pid: int) -> list[psutil.Process]:
    """The Dask worker processes of an ``ident`` process (forked or spawned; not multiprocessing's resource tracker)."""
    return [p for p in psutil.Process(pid).children(recursive=True) if "resource_tracker" not in " ".join(p.cmdline())]


def _first_fit(proc: subprocess.Popen, out: Path) -> None:
    """Wait for the event: the run's first fit.json; then freeze the run (SIGSTOP) at once, so that
    what it has written stays as it is, however fast its fits are. ``ident fleet`` holds the Dask
    scheduler and writes every fit itself: while it is stopped, no fit is written or handed out."""
    deadline = time.monotonic() + 120
    while not _fits(out) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    proc.send_signal(signal.SIGSTOP)


def test_a_killed_worker_loses_no_result(tmp_path) -> None:
    """A worker killed while the run holds work for it (a task running, or a result not yet
    fetched: Dask keeps results on the worker)."""
    manifest = tmp_path / "fleet" / "manifest.csv"
    simulate_fleet(MODEL, manifest, robots=6, seed=3, faults={}, duration=60.0, rate=1000.0)
    out = tmp_path / "out"
    fit = ["--uncertainty", "bootstrap"]
    command = [sys.executable, str(ROOT / "cli.py"), "fleet", str(manifest), "--out", str(out), "--workers", "2", *fit]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        _first_fit(proc, out)
        workers = _workers(proc.pid)
        done_at_kill = len(_fits(out))
        assert proc.poll() is None and len(workers) == 2 and done_at_kill < 6, (done_at_kill, workers)
        workers[0].send_signal(signal.SIGKILL)
    finally:
        proc.send_signal(signal.SIGCONT)
    output, _ = proc.communicate(timeout=180)
    assert not workers[0].is_running()
    after = _fits(out)
    missing = 6 - len(after)
    assert proc.returncode == (0 if missing == 0 else 1), output
    rerun = run("fleet", manifest, "--out", out, *fit)
    assert rerun.exit_code == 0 and _to_fit(rerun) == missing, rerun.output  # only what is missing
    final = _fits(out)
    assert len(final) == 6 and all(final[k] == t for k, t in after.items())  # nothing redone
    assert json.loads((out / "fleet.json").read_text())["counts"]["failed"] == 0


def test_an_interrupted_run_is_finished_by_a_rerun(tmp_path) -> None:
    """The whole ``ident fleet`` process killed after its first fit: the fits written stay valid,
    and a rerun fits exactly the rows still missing, leaving the others untouched."""
    manifest = tmp_path / "fleet" / "manifest.csv"
    simulate_fleet(MODEL, manifest, robots=4, seed=5, faults={}, duration=60.0, rate=1000.0)
    out = tmp_path / "out"
    fit = ["--uncertainty", "bootstrap"]
    command = [sys.executable, str(ROOT / "cli.py"), "fleet", str(manifest), "--out", str(out), *fit]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    _first_fit(proc, out)
    assert proc.poll() is None, "the fleet run ended before it could be interrupted"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    before = _fits(out)
    assert 1 <= len(before) < 4, before
    for path in out.glob("*/*/fit.json"):  # written atomically: complete documents only
        assert json.loads(path.read_text())["schema"] == "ident.fit/1"
    rerun = run("fleet", manifest, "--out", out, *fit)
    assert rerun.exit_code == 0, rerun.output
    assert _to_fit(rerun) == 4 - len(before), rerun.output
    after = _fits(out)
    assert len(after) == 4 and all(after[k] == t for k, t in before.items())
