"""A new user's first runs, and the rules that keep their files safe.

* ``ident --help`` and every command's ``--help`` start without numpy, scipy, casadi (the part of
  start-up time that the code controls); ``ident --version``.
* An output that is an input is refused whatever ``--force`` says: the same path, a symbolic
  link, a hard link; inputs are byte-for-byte unchanged afterwards.
* A run killed with SIGTERM while writing leaves neither a partial output nor a temporary file.
* Missing output directories are created; overlong names and parents that are files are refused.
* ``fit.json`` records its model relative to itself: ``ident validate`` works from any working
  directory, after moving fit and model together, and with ``--model`` when the model moved.
* Bad option values of ``simulate``, ``model``, ``report``, ``validate`` give one-line errors
  (exit 2) and write nothing; JSON outputs never contain NaN or Infinity.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli_checks import one_line_error, run

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"






@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A model copied into a work directory, a fitting log, a validation log and a fit."""
    d = tmp_path_factory.mktemp("work")
    models = d / "models"
    models.mkdir()
    shutil.copy(MODEL, models / "robot.yaml")
    for name, seed in (("fit.mcap", 1), ("val.csv", 2)):
        res = run("simulate", models / "robot.yaml", "--trajectory", "multisine", "--out", d / name, "--duration", "20",
                  "--seed", seed, "--torque-noise", "0.01")
        assert res.exit_code == 0, res.output
    res = run("fit", d / "fit.mcap", "--model", models / "robot.yaml", "--out", d / "fits" / "fit.json")
    assert res.exit_code == 0, res.output  # the missing directory 'fits' is created
    return d


# -- 1. first run --------------------------------------------------------------------------------
def test_help_imports_no_numerical_library() -> None:
    code = (
        "import sys, cli, typer\n"
        "names = list(typer.main.get_command(cli.app).commands)\n"
        "assert {'model', 'fit', 'design', 'size'} <= set(names), names\n"
        "for args in [['--help'], ['--version']] + [[name, '--help'] for name in names]:\n"
        "    try:\n"
        "        cli.app(args)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(sorted(m for m in ('numpy', 'scipy', 'casadi', 'pandas', 'matplotlib', 'mcap', 'cvxpy') if m in sys.modules))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_collector_off_while_importing_then_on_without_the_imports() -> None:
    """``ident`` starts with the garbage collector off and turns it on, with everything imported
    so far frozen, when the command's work starts; run otherwise (CliRunner) it is left alone."""
    import gc

    import cli

    enabled, frozen = gc.isenabled(), gc.get_freeze_count()
    try:
        gc.enable()
        cli.collect_from_here()
        assert gc.isenabled() and gc.get_freeze_count() == frozen  # a test process's collector untouched
        gc.disable()
        cli.collect_from_here()
        assert gc.isenabled() and gc.get_freeze_count() > frozen
    finally:
        if not frozen:  # as it was (nothing frozen under pytest)
            gc.unfreeze()
        (gc.enable if enabled else gc.disable)()
    code = ("import gc, sys, cli\n"
            "cli.app = lambda: print(gc.isenabled())\n"
            "cli.main()\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "False"  # main() turns it off before the command imports the library


def test_report_runs_with_the_collector_on(work) -> None:
    """``ident report`` too turns the collector on once its work starts (the command's `_reported`)."""
    code = ("import gc, sys, cli, ident.reports.parameter_table\n"
            "summarize = ident.reports.parameter_table.summarize\n"
            "ident.reports.parameter_table.summarize = lambda r: (print('collector', gc.isenabled(), file=sys.stderr), summarize(r))[1]\n"
            f"sys.argv = ['ident', 'report', {str(work / 'fits' / 'fit.json')!r}]\n"
            "cli.main()\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "collector True" in proc.stderr


def test_version() -> None:
    from ident import __version__

    res = run("--version")
    assert res.exit_code == 0 and res.stdout.strip() == f"ident {__version__}"


def test_validate_from_anywhere(work, tmp_path, monkeypatch) -> None:
    fit_json = work / "fits" / "fit.json"
    doc = json.loads(fit_json.read_text())
    assert doc["model"]["path"] == "../models/robot.yaml"  # relative to the fit file
    assert doc["model"]["absolute_path"] == str((work / "models" / "robot.yaml").resolve())
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    res = run("validate", os.path.relpath(fit_json), os.path.relpath(work / "val.csv"))
    assert res.exit_code == 0, res.output
    # fit and model moved together: still found, through the relative path
    moved = tmp_path / "moved"
    shutil.copytree(work / "models", moved / "models")
    shutil.copytree(work / "fits", moved / "fits")
    doc["model"]["absolute_path"] = str(tmp_path / "gone" / "robot.yaml")
    (moved / "fits" / "fit.json").write_text(json.dumps(doc))
    assert run("validate", moved / "fits" / "fit.json", work / "val.csv").exit_code == 0
    # the model is nowhere to be found: a one-line error that says how to go on, then --model
    shutil.rmtree(moved / "models")
    one_line_error(run("validate", moved / "fits" / "fit.json", work / "val.csv"), "not found", "--model")
    res = run("validate", moved / "fits" / "fit.json", work / "val.csv", "--model", work / "models" / "robot.yaml")
    assert res.exit_code == 0, res.output


def test_validate_with_a_changed_model_warns(work, tmp_path) -> None:
    changed = tmp_path / "robot.yaml"
    changed.write_text(MODEL.read_text() + "\n# edited\n")
    res = run("validate", work / "fits" / "fit.json", work / "val.csv", "--model", changed)
    assert res.exit_code == 0 and "warning:" in res.stderr and "sha256" in res.stderr


# -- 2. inputs are never lost ----------------------------------------------------------------------
def _snapshot(*paths: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in paths}


def test_output_equal_to_an_input_is_refused_even_with_force(work, tmp_path) -> None:
    log, model, fit_json = work / "fit.mcap", work / "models" / "robot.yaml", work / "fits" / "fit.json"
    traj = tmp_path / "traj.csv"
    traj.write_text("t,q_z0b,q_alpha\n0,0,0\n1,0.1,0.1\n2,0.2,0\n3,0,0\n")
    link = tmp_path / "link.mcap"
    link.symlink_to(log)
    hard = tmp_path / "hard.yaml"
    os.link(model, hard)
    before = _snapshot(log, model, fit_json, traj, work / "val.csv")
    cases = [
        ("fit", log, "--model", model, "--out", log, "--force"),
        ("fit", log, "--model", model, "--out", link, "--force"),           # through a symbolic link
        ("fit", log, "--model", model, "--out", model, "--force"),
        ("model", model, "--out", model, "--force"),
        ("model", model, "--out", hard, "--force"),                          # a hard link to the input
        ("report", fit_json, "--out", fit_json, "--force"),
        ("validate", fit_json, work / "val.csv", "--plot", work / "val.csv", "--force"),
        ("validate", fit_json, work / "val.csv", "--out", fit_json, "--force"),
        ("validate", fit_json, work / "val.csv", "--out", tmp_path / "v.json", "--plot", tmp_path / "v.json"),
        ("simulate", model, "--trajectory", traj, "--out", traj, "--force"),
        ("design", model, "--out", model, "--force"),
    ]
    for args in cases:
        line = one_line_error(run(*args))
        assert "input" in line or "two outputs" in line, line
    assert _snapshot(*before) == before
    assert not any(p.name.endswith(".tmp") for p in tmp_path.rglob("*")) and not list(work.rglob(".*.tmp"))


def test_output_rules(work, tmp_path) -> None:
    model = work / "models" / "robot.yaml"
    nested = tmp_path / "a" / "b" / "model.json"
    assert run("model", model, "--out", nested).exit_code == 0 and json.loads(nested.read_text())["schema"]
    one_line_error(run("model", model, "--out", nested), "already exists", "--force")
    one_line_error(run("model", model, "--out", tmp_path / ("x" * 300 + ".json")), "file name is 305 bytes long")
    one_line_error(run("model", model, "--out", nested / "inside.json"), "is a file, not a directory")
    one_line_error(run("model", model, "--out", tmp_path / "a"), "is a directory")
    assert run("model", model, "--out", nested, "--force").exit_code == 0


def test_sigterm_while_writing_leaves_nothing_behind(tmp_path) -> None:
    """SIGTERM during the write of a large log: no output, no temporary file, exit code 143."""
    out = tmp_path / "long.csv"
    code = ("import sys, cli\nsys.argv = ['ident'] + sys.argv[1:]\ncli.main()\n")
    args = ["simulate", str(MODEL), "--trajectory", "multisine", "--duration", "600", "--rate", "1000",
            "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", code, *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    try:
        while not list(tmp_path.glob(".long.csv.*.tmp")):
            assert proc.poll() is None, f"finished before it was killed: {proc.stderr.read() if proc.stderr else ''}"
            assert time.monotonic() < deadline, "no temporary file appeared"
            time.sleep(0.005)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 128 + signal.SIGTERM
    finally:
        proc.kill()
    assert list(tmp_path.iterdir()) == []


# -- 3. no silent nonsense ------------------------------------------------------------------------
SIMULATE_ERRORS = {
    "harmonics 0": (["--harmonics", "0"], "--harmonics 0"),
    "drop 1.5": (["--drop", "1.5"], "--drop 1.5"),
    "torque noise nan": (["--torque-noise", "nan"], "--torque-noise nan"),
    "torque noise negative": (["--torque-noise", "-1"], "--torque-noise -1"),
    "encoder counts negative": (["--encoder-counts", "-5"], "--encoder-counts -5"),
    "duration 0": (["--duration", "0"], "--duration 0"),
    "duration negative": (["--duration", "-1"], "--duration -1"),
    "base frequency 0": (["--base-frequency", "0"], "--base-frequency 0"),
    "duration huge": (["--duration", "1e9"], "simulate several shorter logs"),
    "rate negative": (["--rate", "-1000"], "--rate -1000"),
    "jitter inf": (["--jitter", "inf"], "--jitter inf"),
}


@pytest.mark.parametrize("case", sorted(SIMULATE_ERRORS))
def test_simulate_refuses_nonsense(case, tmp_path) -> None:
    extra, fragment = SIMULATE_ERRORS[case]
    out = tmp_path / "log.mcap"
    one_line_error(run("simulate", MODEL, "--trajectory", "multisine", "--out", out, *extra), fragment)
    assert list(tmp_path.iterdir()) == []


def test_simulate_duration_is_honoured(tmp_path) -> None:
    out = tmp_path / "short.csv"
    assert run("simulate", MODEL, "--trajectory", "multisine", "--out", out, "--duration", "0.5").exit_code == 0
    assert len(out.read_text().splitlines()) == 1 + 501  # header + 0.5 s at 1 kHz, both ends


def test_model_rtol_and_fields(tmp_path) -> None:
    for rtol in ("1", "1e-30", "-1"):
        one_line_error(run("model", MODEL, "--rtol", rtol), "--rtol", "[1e-12, 0.01]")
    doc = yaml.safe_load(MODEL.read_text())
    del doc["joints"][1]["d"]
    missing = tmp_path / "missing_d.yaml"
    missing.write_text(yaml.safe_dump(doc))
    one_line_error(run("model", missing), "joints[1] (alpha).d: missing", "write 0 where there is none")


@pytest.mark.parametrize("inertia, fragment", [
    ({"mass": 1e300}, "implausibly heavy"),
    ({"mass": 1.0, "inertia_com": [0.1, 0.0, 0.0, 0.1, 0.0, 0.5]}, "physically impossible"),  # 0.5 > 0.1 + 0.1
])
def test_model_warns_about_impossible_nominal_values(inertia, fragment, tmp_path) -> None:
    doc = yaml.safe_load(MODEL.read_text())
    doc["joints"][1]["inertia"] = inertia
    path = tmp_path / "odd.yaml"
    path.write_text(yaml.safe_dump(doc))
    res = run("model", path)
    assert res.exit_code == 0 and "warning:" in res.stderr and fragment in res.stderr and "alpha" in res.stderr


@pytest.mark.parametrize("name", ["a\x1b[31mb", "tab\there", "line\nbreak", " padded", "bell\x07"])
def test_joint_names_with_control_characters_are_rejected(name, tmp_path) -> None:
    doc = yaml.safe_load(MODEL.read_text())
    doc["joints"][0]["name"] = name
    doc["joints"][1]["antecedent"] = name
    path = tmp_path / "names.yaml"
    path.write_text(yaml.safe_dump(doc))
    line = one_line_error(run("model", path), "printable")
    assert "\x1b" not in line and "\x07" not in line


def test_report_and_validate_on_malformed_fits(work, tmp_path) -> None:
    fit_json = work / "fits" / "fit.json"
    doc = json.loads(fit_json.read_text())
    listed = tmp_path / "list.json"
    listed.write_text(json.dumps([doc]))
    one_line_error(run("report", listed), "JSON object", "got a JSON array")
    broken = json.loads(json.dumps(doc))
    del broken["parameters"][2]["value"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(broken))
    line = one_line_error(run("report", bad), "parameters[2].value: missing")
    assert "KeyError" not in line
    broken = json.loads(json.dumps(doc))
    broken["parameters"][3]["std"] = "small"
    bad.write_text(json.dumps(broken))
    one_line_error(run("report", bad), "parameters[3].std: expected a number")
    renamed = json.loads(json.dumps(doc))
    renamed["parameters"][-1]["name"] = "RENAMED"
    path = work / "fits" / "renamed.json"  # beside the original, so its relative model path holds
    path.write_text(json.dumps(renamed))
    line = one_line_error(run("validate", path, work / "val.csv"))
    assert "only in the fit RENAMED" in line and f"only in the model {doc['parameters'][-1]['name']}" in line


def test_json_outputs_are_strict_json(work, tmp_path) -> None:
    fit_json = work / "fits" / "fit.json"
    val = tmp_path / "val.json"
    assert run("validate", fit_json, work / "val.csv", "--out", val).exit_code == 0
    for path in (fit_json, val):
        json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{path} holds {c}"))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
                        lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=5), kids, max_size=3),
                        max_leaves=12))
def test_json_text_is_always_valid_json(doc) -> None:
    from ident.files.outputs import finite_or_none, json_text

    text = json_text(doc)
    back = json.loads(text, parse_constant=lambda c: pytest.fail(f"emitted {c}"))
    assert back == json.loads(json.dumps(finite_or_none(doc)))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(args=st.fixed_dictionaries({}, optional={
    "--duration": st.floats(allow_nan=True, allow_infinity=True, width=32).map(str),
    "--rate": st.floats(min_value=-1e4, max_value=1e4, width=32).map(str) | st.just("nan"),
    "--harmonics": st.integers(-3, 3).map(str),
    "--base-frequency": st.floats(-1, 1, width=32).map(str),
    "--torque-noise": st.floats(allow_nan=True, width=32).map(str),
    "--drop": st.floats(-1, 2, width=32).map(str),
    "--encoder-counts": st.integers(-10, 10).map(str),
}))
def test_simulate_options_fuzz(args, tmp_path_factory) -> None:
    """Any option values: a log of the requested length, or a one-line error; never a traceback."""
    out = tmp_path_factory.mktemp("fuzz") / "log.csv"
    flat = [x for kv in args.items() for x in kv]
    duration = float(args.get("--duration", "60"))
    if math.isfinite(duration) and duration > 2:  # keep the fuzz fast: long valid logs are tested elsewhere
        flat += ["--duration", "0.3"]
    res = run("simulate", MODEL, "--trajectory", "multisine", "--out", out, *flat)
    if res.exit_code == 0:
        assert out.is_file() and "nan" not in out.read_text().lower()
    else:
        one_line_error(res)
        assert not out.exists()
