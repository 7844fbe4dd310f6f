"""``datasets/panda_gaz2019/to_csv.py --tick-clock``: the Panda log's time column rebuilt from
the robot's 1 ms control ticks instead of the logging PC's receive times (realdata README).

* On a made-up log (no data needed): rows whose PC intervals jitter get the whole number of
  ticks their position increment spans at their measured velocity; a repeated row and a row
  on the same tick are dropped; a row at rest advances by its PC interval in whole ticks.
* On the real log (skips when ``../shared`` is absent): the rebuilt times are whole ms and
  strictly increasing, every kept row's signals are the original's verbatim, in order, and the
  README's fit (defaults, first 60 %) validates on the last 40 % with a lower error than on the
  PC times (measured 1.38 % against 1.56 %; the test asserts only "lower").
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import app

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "datasets" / "panda_gaz2019" / "to_csv.py"
DATA = ROOT.parent / "shared" / "realdata" / "panda_gaz2019"
MODEL = ROOT / "datasets" / "panda_gaz2019" / "model.yaml"

_spec = importlib.util.spec_from_file_location("panda_to_csv", SCRIPT)
assert _spec is not None and _spec.loader is not None
to_csv = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(to_csv)


def test_ticks_from_position_increments() -> None:
    time = ["0.000", "0.0018", "0.0021", "0.0029", "0.0050", "0.0100", "0.0131"]
    #        start   1 tick   2 ticks  repeat   same tick  at rest   at rest (3 ms)
    q = [["1.0", "0"], ["1.001", "0"], ["1.003", "0"], ["1.003", "0"], ["1.003", "0"], ["1.003", "0"], ["1.003", "0"]]
    dq = [["1.0", "0"], ["1.0", "0"], ["1.0", "0"], ["1.0", "0"], ["0.9", "0"], ["0", "0"], ["0", "0"]]
    tau = [["0", "0"]] * (len(time) - 1) + [["0.5", "0"]]  # the last row at rest differs in its torque
    ticks = to_csv.tick_clock(time, {"q": q, "dq": dq, "tau": tau})
    # the 5 ms row moves 0 rad at 0.9 rad/s: the same tick as the row before; the rows at rest
    # advance by their PC intervals since the last kept row, 7.9 ms -> 8 ticks, 3.1 ms -> 3
    assert ticks == [0, 1, 3, None, None, 11, 14]


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/realdata/panda_gaz2019 not present")
def test_tick_clock_on_the_panda_log(tmp_path: Path) -> None:
    pc, ticks = tmp_path / "panda.csv", tmp_path / "panda_ticks.csv"
    for out, flag in ((pc, []), (ticks, ["--tick-clock"])):
        subprocess.run([sys.executable, str(SCRIPT), str(DATA), str(out), *flag], check=True, capture_output=True)
    pc_rows = [line.split(",", 1) for line in pc.read_text().splitlines()[1:]]
    tick_rows = [line.split(",", 1) for line in ticks.read_text().splitlines()[1:]]
    stamps = [t for t, _ in tick_rows]
    assert all(len(t.split(".")[1]) == 3 for t in stamps)  # whole ms, as written
    millis = [int(t.replace(".", "")) for t in stamps]
    assert millis[0] == 0 and all(b > a for a, b in zip(millis, millis[1:]))
    # the signals of the kept rows are the original's, verbatim and in order
    original = iter(rest for _, rest in pc_rows)
    assert all(any(rest == other for other in original) for _, rest in tick_rows)
    assert 0.9 * len(pc_rows) < len(tick_rows) < len(pc_rows)

    runner = CliRunner()
    errors = {}
    for name, log in (("pc", pc), ("ticks", ticks)):
        fit_json, val_json = tmp_path / f"{name}_fit.json", tmp_path / f"{name}_val.json"
        # the PC times as logged (ident fit's default --clock auto would rebuild them: tests/logs/test_clock.py)
        res = runner.invoke(app, ["fit", str(log), "--model", str(MODEL), "--friction", "viscous,coulomb,offset",
                                  "--fraction", "0:0.6", "--uncertainty", "classical", "--clock", "logged",
                                  "--out", str(fit_json)])
        assert res.exit_code == 0, res.output
        res = runner.invoke(app, ["validate", str(fit_json), str(log), "--fraction", "0.6:1", "--out", str(val_json)])
        assert res.exit_code == 0, res.output
        errors[name] = json.loads(val_json.read_text())["relative_error_percent"]
    assert errors["ticks"] < errors["pc"], errors
