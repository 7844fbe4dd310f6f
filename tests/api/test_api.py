"""The Python API mirrors the CLI: each ``ident`` command is its ``ident.<function>`` plus printing.

For every command, the function's result (the JSON document, the CSV, the table text) equals
what the command writes or prints on the same bundled data, and bad input raises the library's
exception, whose message is the command's one-line error, instead of exiting.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

import cli
import ident
from cli_checks import one_line_error, run
from fit_builders import consistent_parameters, physical_fit
from ident.estimation.inputs import setup_model

ROOT = Path(__file__).resolve().parents[2]
TWO = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
FOUR = ROOT / "datasets" / "pick_and_place_4dof"
KR15_URDF = ROOT / "datasets" / "kuka_kr15" / "model.urdf"
PTP4 = "ptp:-0.6,0.3,-0.3,0;0.6,-0.3,-2.8,3;1.5"


def shown(items) -> str:  # noqa: ANN001 - rich renderables
    """What ``cli.py`` prints for ``items``, rendered by a console of the CLI's width."""
    console = Console(file=io.StringIO(), width=cli.stdout.width)
    for item in items:
        console.print(item)
    return console.file.getvalue()


def ok(*args: object):  # noqa: ANN201 - click Result
    res = run(*args)
    assert res.exit_code == 0, res.output
    return res


def without_times(doc: dict) -> dict:
    """A design document without the solver's wall times (the one field two runs differ in)."""
    doc = json.loads(json.dumps(doc))
    doc.pop("solve_time_s")
    for start in doc["starts"]:
        start.pop("time_s")
    return doc


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A fitting log, a validation log and an OLS fit of the 2-DOF pick-and-place (through the CLI)."""
    d = tmp_path_factory.mktemp("api")
    for name, seed in (("fit.csv", 1), ("val.csv", 2)):
        ok("simulate", TWO, "--trajectory", "multisine", "--duration", "20", "--seed", seed, "--torque-noise", "0.01",
           "--out", d / name)
    ok("fit", d / "fit.csv", "--model", TWO, "--uncertainty", "classical", "--out", d / "fit.json")
    return d


def test_exports_are_lazy() -> None:
    """``import ident`` and listing the API import no numerical library; the names resolve on use."""
    code = ("import sys, ident\nnames = dir(ident)\n"
            "print(sorted(m for m in ('numpy', 'scipy', 'casadi') if m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"
    for name in ("model", "report", "design", "simulate", "validate", "torque", "size", "export", "camera_frame",
                 "fit_fleet", "load_model"):
        assert callable(getattr(ident, name)), name


def test_model(tmp_path) -> None:
    summary = ident.model(TWO, friction="viscous", samples=150, seed=2, out=tmp_path / "m.json")
    res = ok("model", TWO, "--friction", "viscous", "--samples", 150, "--seed", 2, "--json")
    assert summary.to_json() == res.stdout == (tmp_path / "m.json").read_text()
    assert summary.to_dict()["schema"] == "ident.model/1"
    assert shown(summary.tables()) == ok("model", TWO, "--friction", "viscous", "--samples", 150, "--seed", 2).stdout
    assert ident.model(TWO, friction=["viscous"], samples=150, seed=2).to_dict() == summary.to_dict()


@pytest.mark.parametrize("fmt", ["text", "md", "csv"])
def test_report(work, fmt) -> None:
    assert ident.report(work / "fit.json", fmt) == ok("report", work / "fit.json", "--format", fmt).stdout


def test_validate(work, tmp_path) -> None:
    result = ident.validate(work / "fit.json", work / "val.csv", out=tmp_path / "api.json")
    res = ok("validate", work / "fit.json", work / "val.csv", "--out", tmp_path / "cli.json")
    assert result.to_dict() == json.loads((tmp_path / "cli.json").read_text())
    assert (tmp_path / "api.json").read_text() == (tmp_path / "cli.json").read_text()
    assert shown(result.tables()) == res.stdout
    assert 0 < result.to_dict()["relative_error_percent"] < 100


def test_simulate(tmp_path) -> None:
    log = ident.simulate(TWO, "multisine", tmp_path / "api.csv", duration=5, seed=3, torque_noise=0.01)
    res = ok("simulate", TWO, "--trajectory", "multisine", "--duration", 5, "--seed", 3, "--torque-noise", 0.01,
             "--out", tmp_path / "cli.csv")
    assert (tmp_path / "api.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    assert log.summary().replace(str(tmp_path / "api.csv"), str(tmp_path / "cli.csv")) == res.stdout.strip()
    unwritten = ident.simulate(TWO, "multisine", duration=5, seed=3, torque_noise=0.01)
    assert unwritten.output is None and np.array_equal(unwritten.tau, log.tau)
    assert len(log.to_dict()["t"]) == len(log.t) == len((tmp_path / "cli.csv").read_text().splitlines()) - 1


def test_torque(work, tmp_path) -> None:
    ok("simulate", TWO, "--trajectory", "ptp:0,0;0.3,0.3;1", "--out", tmp_path / "ptp.csv")
    result = ident.torque(work / "fit.json", tmp_path / "ptp.csv", tmp_path / "api.csv", split=True)
    res = ok("torque", work / "fit.json", "--trajectory", tmp_path / "ptp.csv", "--out", tmp_path / "cli.csv", "--split")
    assert (tmp_path / "api.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    assert shown([result.summary()]).replace("api.csv", "cli.csv") == res.stdout
    parts = ("tau", "tau_rigid", "tau_friction")
    assert list(result.to_dict()) == ["t", *(f"{p}_{j}" for p in parts for j in ("z0b", "alpha"))] or \
        sorted(result.to_dict()) == sorted(["t", *(f"{p}_{j}" for p in parts for j in ("z0b", "alpha"))])


def test_size(tmp_path) -> None:
    args = dict(payload=2.0, motors=FOUR / "motors.yaml")
    result = ident.size(FOUR / "model.yaml", PTP4, out=tmp_path / "api.json", curves=tmp_path / "api.csv", **args)
    res = ok("size", FOUR / "model.yaml", "--trajectory", PTP4, "--payload", 2, "--motors", FOUR / "motors.yaml",
             "--out", tmp_path / "cli.json", "--curves", tmp_path / "cli.csv")
    assert result.to_dict() == json.loads((tmp_path / "cli.json").read_text())
    assert (tmp_path / "api.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    assert shown(result.tables()) == res.stdout


def test_export(tmp_path) -> None:
    setup = setup_model(KR15_URDF, None, None)
    fit = physical_fit(setup, consistent_parameters(setup, np.random.default_rng(4)), tmp_path / "fit.json")
    result = ident.export(fit, KR15_URDF, tmp_path / "api.urdf")
    res = ok("export", fit, "--urdf", KR15_URDF, "--out", tmp_path / "cli.urdf")
    assert result.urdf == (tmp_path / "api.urdf").read_bytes() == (tmp_path / "cli.urdf").read_bytes()
    assert shown(result.tables()).replace("api.urdf", "cli.urdf") == res.stdout
    assert set(result.to_dict()) == set(result.margins) and all(v["mass"] > 0 for v in result.to_dict().values())


def test_design(tmp_path) -> None:
    settings = ["--duration", 4, "--grid", 40, "--starts", 1, "--max-iter", 30]
    result = ident.design(TWO, tmp_path / "api.json", duration=4, grid=40, starts=1, max_iter=30,
                          trajectory=tmp_path / "api.csv")
    res = ok("design", TWO, "--out", tmp_path / "cli.json", "--trajectory", tmp_path / "cli.csv", *settings)
    assert without_times(result.to_dict()) == without_times(json.loads((tmp_path / "cli.json").read_text()))
    assert (tmp_path / "api.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    from ident.reports.tables import design_table

    table = shown([design_table(result.design, len(result.setup.base.names))])
    assert table.split(" s;")[0].rsplit(",", 1)[0] == res.stdout.split(" s;")[0].rsplit(",", 1)[0]  # up to the time
    assert table.split(" s;")[1] == res.stdout.split(" s;")[1]


def test_frame(tmp_path) -> None:
    points = FOUR / "camera_points.csv"
    result = ident.camera_frame(points, model=FOUR / "model.yaml", out=tmp_path / "api.json")
    res = ok("frame", points, "--model", FOUR / "model.yaml", "--out", tmp_path / "cli.json")
    assert result.to_dict() == json.loads((tmp_path / "cli.json").read_text())
    from ident.reports.tables import frame_design_table, frame_tables

    assert shown(frame_tables(result.document)) == res.stdout
    poses = ident.camera_frame(design=5, model=FOUR / "model.yaml", view=FOUR / "camera_view.yaml", candidates=300,
                               out=tmp_path / "api.csv")
    res = ok("frame", "--design", 5, "--model", FOUR / "model.yaml", "--view", FOUR / "camera_view.yaml",
             "--candidates", 300, "--out", tmp_path / "cli.csv")
    assert poses.to_csv() == (tmp_path / "api.csv").read_text() == (tmp_path / "cli.csv").read_text()
    assert shown([frame_design_table(poses.design, poses.count)]) == res.stdout


def test_fleet(work, tmp_path) -> None:
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(f"robot,model,logs,date\nr1,{TWO},{work / 'fit.csv'},2024-01-01\n"
                        f"r2,{TWO},{work / 'val.csv'},2024-01-01\n")
    steps = []
    report = ident.fit_fleet(manifest, tmp_path / "api", uncertainty_options(), progress=steps.append)
    res = ok("fleet", manifest, "--out", tmp_path / "cli", "--uncertainty", "classical")
    assert [s.done for s in steps] == [1, 2] and all(s.outcome.error is None for s in steps)
    api, cli_doc = report.to_dict(), json.loads((tmp_path / "cli" / "fleet.json").read_text())
    for doc in (api, cli_doc):
        for row in doc["rows"]:
            row.pop("seconds")
    assert api == cli_doc
    assert shown(report.tables()) == res.stdout
    assert report.failures() is None
    again = ident.plan_fleet(manifest, tmp_path / "api", uncertainty_options())
    assert again.todo == [] and len(again.kept) == 2  # resumable: the fits are up to date


def uncertainty_options():  # noqa: ANN201 - FitOptions
    from ident.estimation.options import FitOptions
    from ident.estimation.uncertainty import UncertaintySettings

    return FitOptions(uncertainty=UncertaintySettings("classical"))


@pytest.mark.parametrize(("call", "args"), [
    (lambda d: ident.simulate(TWO, "multisine", d / "x.txt"), ["simulate", TWO, "--trajectory", "multisine", "--out", "{d}/x.txt"]),
    (lambda d: ident.simulate(TWO, "multisine", d / "x.csv", feedforward="half"),
     ["simulate", TWO, "--trajectory", "multisine", "--out", "{d}/x.csv", "--feedforward", "half"]),
    (lambda d: ident.model(TWO, friction="bogus"), ["model", TWO, "--friction", "bogus"]),
    (lambda d: ident.camera_frame(), ["frame"]),
    (lambda d: ident.camera_frame(design=4, model=FOUR / "model.yaml"), ["frame", "--design", 4, "--model", FOUR / "model.yaml"]),
    (lambda d: ident.design(TWO, d / "x.json", periods=0), ["design", TWO, "--out", "{d}/x.json", "--periods", 0]),
    (lambda d: ident.size(FOUR / "model.yaml", PTP4, rate=0.0), ["size", FOUR / "model.yaml", "--trajectory", PTP4, "--rate", 0]),
    (lambda d: ident.report(d / "missing.json"), ["report", "{d}/missing.json"]),
    (lambda d: ident.validate(TWO, d / "x.csv"), ["validate", TWO, "{d}/x.csv"]),
])
def test_bad_input_raises_the_commands_error(tmp_path, call, args) -> None:
    """The function raises (a ``ValueError`` or ``OSError`` subclass), it never exits; its message
    is the command's one-line error."""
    with pytest.raises((ValueError, OSError)) as caught:
        call(tmp_path)
    line = one_line_error(run(*(str(a).replace("{d}", str(tmp_path)) for a in args)))
    assert line == f"error: {cli.user_message(caught.value)}"
    assert "\n" not in str(caught.value)


def test_existing_output_is_refused_before_any_work(work, tmp_path) -> None:
    (tmp_path / "v.json").write_text("{}")
    from ident.files.outputs import OutputExistsError

    with pytest.raises(OutputExistsError, match="pass --force"):
        ident.validate(work / "fit.json", work / "val.csv", out=tmp_path / "v.json")
    assert (tmp_path / "v.json").read_text() == "{}"
    with pytest.raises(ValueError, match="is an input of this command"):
        ident.torque(work / "fit.json", work / "val.csv", work / "val.csv", force=True)
