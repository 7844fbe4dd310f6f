"""Bad input to ``ident fit`` ends in a one-line error (exit code 2), never in a wrong result.

* The same log twice (same path, a symbolic link, a copy with the same bytes) is refused: its
  samples would count twice and every σ shrink by √2.
* ``--effort-gain 0``, ``--logged-velocity`` on a log without velocities, ``--min-speed -1``
  and nonsense ``--cutoff``, ``--order``, ``--rate``, ``--decimate``, ``--fraction`` values
  are refused, naming the option.
* A CSV separated by ``;`` and times in nanoseconds are refused, naming the cause.
* fit.json is strict JSON (no NaN or Infinity) and reads back.
* Fuzzing the CSV reader (hypothesis): any text gives samples or a one-line ``LogFormatError``;
  tables of numbers with garbage cells read back exactly the numbers of the intact rows, whole
  and block by block.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cli_checks import one_line_error, run
from ident.errors import LogFormatError
from ident.estimation.result import FitResult
from ident.logs import LogBlocks, read_log, write_joint_csv

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
JOINTS = ("z0b", "alpha")






@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    res = run("simulate", MODEL, "--trajectory", "multisine", "--out", d / "log.csv", "--duration", "20",
              "--torque-noise", "0.01", "--seed", 3)
    assert res.exit_code == 0, res.output
    text = (d / "log.csv").read_text().splitlines()
    header = text[0].split(",")
    keep = [i for i, name in enumerate(header) if not name.startswith("dq_")]
    (d / "no_dq.csv").write_text("\n".join(",".join(row.split(",")[i] for i in keep) for row in text) + "\n")
    (d / "semicolon.csv").write_text("\n".join(row.replace(",", ";") for row in text) + "\n")
    rows = [text[0]] + [",".join([repr(int(round(float(r.split(",")[0]) * 1e9)))] + r.split(",")[1:]) for r in text[1:]]
    (d / "nanoseconds.csv").write_text("\n".join(rows) + "\n")
    return d


def test_same_log_twice_is_refused(logs, tmp_path) -> None:
    log = logs / "log.csv"
    link, copy = tmp_path / "link.csv", tmp_path / "copy.csv"
    os.symlink(log, link)
    copy.write_bytes(log.read_bytes())
    one_line_error(run("fit", log, log, "--model", MODEL), "same file", "give each log once")
    one_line_error(run("fit", log, link, "--model", MODEL), "same file")
    one_line_error(run("fit", log, copy, "--model", MODEL), "same content", "sha256")


@pytest.mark.parametrize(("options", "fragments"), [
    (("--effort-gain", "0"), ("--effort-gain", "z0b", "other than 0")),
    (("--effort-gain", "1,nan"), ("--effort-gain", "alpha")),
    (("--min-speed", "-1"), ("min speed -1",)),
    (("--min-speed", "nan"), ("min speed nan",)),
    (("--min-speed-guard", "-2"), ("guard -2",)),
    (("--cutoff", "0"), ("cutoff 0",)),
    (("--cutoff", "nan"), ("cutoff nan",)),
    (("--cutoff", "600"), ("600 Hz cut-off", "--cutoff")),
    (("--cutoff", "1e-9"), ("fewer than", "raise --cutoff")),
    (("--order", "0"), ("order 0",)),
    (("--order", "11"), ("order 11",)),
    (("--rate", "-5"), ("rate -5",)),
    (("--rate", "inf"), ("rate inf",)),
    (("--rate", "15"), ("twice the cut-off",)),
    (("--decimate", "0"), ("decimate 0",)),
    (("--fraction", "0.5"), ("--fraction", "START:STOP")),
    (("--fraction", "0.7:0.2"), ("--fraction",)),
    (("--fraction", "nan:1"), ("--fraction",)),
    (("--fraction", "0:2"), ("--fraction",)),
])
def test_nonsense_options_are_refused(logs, options, fragments) -> None:
    one_line_error(run("fit", logs / "log.csv", "--model", MODEL, *options), *fragments)


def test_logged_velocity_without_velocities_is_refused(logs) -> None:
    one_line_error(run("fit", logs / "no_dq.csv", "--model", MODEL, "--logged-velocity"), "no velocities", "--differentiate")
    assert run("fit", logs / "no_dq.csv", "--model", MODEL).exit_code == 0


def test_semicolons_and_nanoseconds_are_named(logs) -> None:
    one_line_error(run("fit", logs / "semicolon.csv", "--model", MODEL), "';'", "comma-separated")
    one_line_error(run("fit", logs / "nanoseconds.csv", "--model", MODEL), "nanoseconds", "divide t by 1e+09")


def test_fit_json_is_strict_json(logs, tmp_path) -> None:
    out = tmp_path / "fit.json"
    res = run("fit", logs / "log.csv", "--model", MODEL, "--out", out, "--no-trim-rest")
    assert res.exit_code == 0, res.output
    text = out.read_text()
    doc = json.loads(text, parse_constant=lambda c: pytest.fail(f"fit.json contains {c}"))
    result = FitResult.from_dict(doc)
    assert json.loads(result.to_json()) == doc
    # a result with non-finite numbers is written with null and read back as such
    broken = FitResult.from_dict({**doc, "cond": None, "relative_error_unfiltered_percent": None})
    assert math.isnan(broken.cond) and math.isnan(broken.relative_error_unfiltered_percent)
    again = json.loads(broken.to_json(), parse_constant=lambda c: pytest.fail(c))
    assert again["cond"] is None and again["relative_error_unfiltered_percent"] is None


# -- fuzzing the CSV reader -----------------------------------------------------------------------
numbers = st.floats(-1e5, 1e5, allow_nan=False, width=64)
garbage = st.sampled_from(["", "abc", "1,5", "nan", "inf", "1e400", "--", "0x10", "1 2", '"', "'3'", "1e6.5"])


@settings(max_examples=80, deadline=None)
@given(rows=st.lists(st.tuples(numbers, numbers, numbers, numbers), min_size=2, max_size=40),
       spoil=st.lists(st.tuples(st.integers(0, 39), st.integers(1, 4), garbage), max_size=6))
def test_fuzz_csv_numbers_read_exactly(rows, spoil) -> None:
    """Intact rows come back bit for bit (repeats of the previous intact row dropped), spoiled
    rows never; or the file is refused with a one-line error."""
    table = [[repr(0.001 * (i + 1))] + [repr(v) for v in row] for i, row in enumerate(rows)]
    spoiled = set()
    for i, column, text in spoil:
        if i < len(table):
            table[i][column] = text
            spoiled.add(i)
    expected, previous = [], None
    for i, cells in enumerate(table):
        try:
            values = [float(x) for x in cells]
        except ValueError:
            continue
        if i in spoiled and not all(math.isfinite(v) and abs(v) <= 1e6 for v in values):
            continue
        if values[1:] != previous:
            expected.append(values)
        previous = values[1:]
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "log.csv"
        path.write_text("t,q_a,q_b,tau_a,tau_b\n" + "\n".join(",".join(r) for r in table) + "\n")
        try:
            whole = read_log(path, ("a", "b"))
        except LogFormatError as error:
            assert "\n" not in str(error)
            assert len(expected) < 2 or any(text in ('"', "1,5") for _, _, text in spoil), str(error)
            return
        streamed = list(LogBlocks(path, ("a", "b")).blocks())
    reference = np.array(expected)
    for t, q, effort in ((whole.t, whole.q, whole.effort),
                         tuple(np.concatenate([getattr(b, a) for b in streamed]) for a in ("t", "q", "effort"))):
        np.testing.assert_array_equal(np.column_stack([t, q, effort]), reference)


@settings(max_examples=100, deadline=None)
@given(header=st.sampled_from(["t,q_a,tau_a", "t;q_a;tau_a", "t\tq_a\ttau_a", "time,q_a,tau_a", "t,q_a", ""]),
       text=st.text(max_size=300))
def test_fuzz_csv_text_gives_samples_or_one_line_error(header, text) -> None:
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "fuzz.csv"
        path.write_text(header + "\n" + text, encoding="utf-8", errors="surrogatepass")
        for read in (lambda: read_log(path, ("a",)), lambda: list(LogBlocks(path, ("a",)).blocks())):
            try:
                read()
            except LogFormatError as error:
                assert "\n" not in str(error)


def test_block_reader_handles_the_csv_writer(tmp_path) -> None:
    t = np.arange(10) * 0.01
    q = np.arange(20.0).reshape(10, 2)
    path = tmp_path / "w.csv"
    write_joint_csv(path, t, ("a", "b"), q, None, -q)
    (block,) = LogBlocks(path, ("b", "a")).blocks()
    np.testing.assert_array_equal(block.q, q[:, ::-1])


def test_a_stray_quote_is_refused_not_swallowing_rows(tmp_path) -> None:
    """An unmatched ``"`` makes the CSV parser read the rows up to the next ``"`` as one field; those
    rows (intact ones among them) must not vanish: the log is refused in one line (found by the fuzz test)."""
    path = tmp_path / "log.csv"
    path.write_text('t,q_a,q_b,tau_a,tau_b\n0.001,",0.0,0.0,0.0\n0.002,0.0,0.0,0.0,1.0\n0.003,",0.0,0.0,0.0\n'
                    "0.004,0.0,0.0,0.0,0.0\n0.005,0.0,0.0,0.0,1.0\n")
    for read in (lambda: read_log(path, ("a", "b")), lambda: list(LogBlocks(path, ("a", "b")).blocks())):
        with pytest.raises(LogFormatError, match="quoted field spans several lines from data row 1") as error:
            read()
        assert "\n" not in str(error.value)
