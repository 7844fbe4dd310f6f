"""Gaps in a log's time stamps: a long one splits the log, a short one is bridged.

* In memory: a log whose second part is shifted by 100 s gives, block by block, the rows of
  its two parts processed as two logs (the same samples, filter padding and edge trimming at
  the gap as at a log's ends), and its fit the fit of the two logs (values, classical σ, HAC σ
  with lags that do not cross the gap); a bootstrap block never straddles the gap.
* From the command line, on a simulated 30 s log of the 2-DOF pick-and-place robot (1 %
  torque noise): a CSV whose time jumps by 100 s, an MCAP with a corrupt chunk (7 s lost) and
  a CSV whose first second lies before a gap (too short for the filter: dropped) exit with 0
  and one note, and fit as their pieces given as separate logs do (values and classical σ to
  the round-off of merging QR factors, 1e-9); their error against the filtered torque stays
  within 10 % of the gap-free log's (the residual is the filtered noise: over ~1000 joint
  rows its norm varies by a few %; interpolating across the gap made it 15.7–20 % instead of
  0.135 %). A CSV with dropped packets (steps of 13 samples, under the 20-sample limit at
  1 kHz and 10 Hz) is bridged: every row kept, each parameter within one σ of the gap-free fit.
* A CSV that names a column twice, and a log too short between its gaps: exit code 2, one line.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader

from cli_checks import one_line_error, run
from ident import base_parameters, build_regressor, load_model
from ident.errors import LogWarning
from ident.estimation.first_pass import LogData, base_rows
from ident.estimation.fit import fit
from ident.logs import read_log, write_joint_csv
from ident.logs.processing import Block, LogProcessor, Processing, gap_samples
from ident.motion.trajectory import Multisine
from ident.estimation.bootstrap import _within_stretches, draw_counts
from ident.estimation.uncertainty import UncertaintySettings

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
RATE = 1000.0
#: Split fits are compared with fits of their pieces as separate logs: the classical σ is the same
#: for both (the bootstrap draws differ: pieces of one log are rebuilt together, logs one by one).
CLASSICAL = ("--uncertainty", "classical")




# -- in memory ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def robot():
    robot = load_model(MODEL)
    reg = build_regressor(robot)
    return robot, reg, base_parameters(reg, robot.sampling_bounds(), rng=np.random.default_rng(0))


def _moving_log(robot, reg, duration: float = 40.0, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, rng)
    t = np.arange(int(duration * RATE) + 1) / RATE
    q, dq, ddq = traj.evaluate(t)
    tau = reg.torques(q, dq, ddq, reg.nominal)
    tau = tau + 0.01 * tau.std(axis=0) * rng.standard_normal(tau.shape)
    return t + 1.7e9, q, tau


def _rows(reg, base, log: LogData, block: int) -> tuple[list, LogProcessor]:
    processor = LogProcessor(Processing().for_model(closed=False), base_rows(reg, base), log.path, block=block)
    blocks = [Block(log.t[i : i + 3000], log.q[i : i + 3000], None, log.tau[i : i + 3000])
              for i in range(0, len(log.t), 3000)]
    return list(processor.rows(blocks)), processor


def test_split_log_is_processed_as_two_logs(robot) -> None:
    _, reg, base = robot
    t, q, tau = _moving_log(*robot[:2])
    cut = 17_000
    jumped = t.copy()
    jumped[cut:] += 100.0
    split = LogData("split", jumped, q, None, tau)
    parts = [LogData("a", t[:cut], q[:cut], None, tau[:cut]), LogData("b", t[cut:], q[cut:], None, tau[cut:])]
    for block in (2048, 10**6):  # many blocks, and one block per segment
        rows, processor = _rows(reg, base, split, block)
        alone = [r for part in parts for r in _rows(reg, base, part, block)[0]]
        for name in ("t", "yb", "tau", "tau_raw", "keep"):
            got = np.concatenate([getattr(r, name) for r in rows])
            want = np.concatenate([getattr(r, name) for r in alone])
            if name == "t":
                want = want + 100.0 * (want > t[cut - 1])
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
        assert {r.segment for r in rows} == {0, 1}
        index = np.concatenate([r.index for r in rows])
        assert np.all(np.diff(index) > 0)  # log-wide grid indices, increasing across the gap
        split_note = [n for n in processor.notes if n.startswith("split")]
        assert split_note == [f"split the log at 1 gap longer than {gap_samples(Processing(), RATE)} samples "
                              f"(100 s at {t[cut - 1] - t[0]:.4g} s); each of the 2 segments filtered separately, "
                              "up to 0.4 s dropped at each side of a gap (filter transient)"]
    # fitted: the two logs' estimate; HAC lags stop at the gap as they stop between logs
    for unc in (UncertaintySettings("classical"), UncertaintySettings("hac", lags=8)):
        one, two = fit(reg, base, [split], Processing(), uncertainty=unc), fit(reg, base, parts, Processing(), uncertainty=unc)
        np.testing.assert_allclose(one.values, two.values, rtol=1e-9, atol=1e-12 * np.abs(two.values).max())
        np.testing.assert_allclose(one.std, two.std, rtol=1e-9)


def test_bootstrap_blocks_stay_within_a_stretch() -> None:
    """Stretches of exactly one block, and one shorter than a block: every draw takes stretches
    whole, but for the last block, cut to the log's length (a prefix of one stretch taken once
    more). A block across a gap would add to the end of one stretch and the start of the next."""
    rng = np.random.default_rng(5)
    k = 6
    for sizes in ([k, k, k], [k, k // 2, k]):
        first = np.cumsum([0] + sizes[:-1])
        for _ in range(200):
            counts = draw_counts(rng, [sum(sizes)], [k], [first])
            assert counts.sum() == sum(sizes)
            steps = [np.diff(counts[a : a + size]) for a, size in zip(first, sizes)]
            assert all(np.all(d <= 0) and np.all(d >= -1) for d in steps)  # constant, or a prefix once more
            assert sum(bool(np.any(d)) for d in steps) <= 1  # the cut block only
    # blocks within one stretch are the moving-block bootstrap's over the whole log
    a, b = np.random.default_rng(1), np.random.default_rng(1)
    for n, k in ((50, 4), (31, 3), (7, 7)):
        cells = _within_stretches(b, np.zeros(1, np.intp), n, k)[:n]
        np.testing.assert_array_equal(draw_counts(a, [n], [k]), np.bincount(cells, minlength=n))


def test_split_log_bootstrap_segments_mark_the_gap(robot) -> None:
    from ident.estimation.bootstrap import log_segments
    from ident.estimation.uncertainty import JointWeights

    _, reg, base = robot
    t, q, tau = _moving_log(*robot[:2], duration=20.0)
    t[9000:] += 5.0
    rows, _ = _rows(reg, base, LogData("split", t, q, None, tau), 2048)
    first = sum(len(r.index) for r in rows if r.segment == 0)
    p = base.count

    def replay(push):
        for r in rows:
            push(r)

    segments = log_segments(replay, JointWeights(np.ones(2)), 1, np.zeros(p), np.eye(p))
    np.testing.assert_array_equal(segments.pieces, [0, first])


# -- from the command line ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("gaps")
    for name in ("log.csv", "log.mcap"):
        res = run("simulate", MODEL, "--trajectory", "multisine", "--out", d / name, "--duration", "30",
                  "--seed", 1, "--torque-noise", "0.01", "--encoder-counts", 2**18)
        assert res.exit_code == 0, res.output
    return d


def _fit(*logs: Path | str) -> tuple[dict, str]:
    """Fit the logs (paths, then options); the ``ident.fit/1`` document and stderr."""
    paths = [p for p in logs if isinstance(p, Path)]
    out = paths[0].with_suffix(".json")
    res = run("fit", *paths, "--model", MODEL, "--out", out, "--force", *(o for o in logs if not isinstance(o, Path)))
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text()), res.stderr


def _notes(stderr: str, word: str) -> list[str]:
    """The messages (after ``note: PATH: `` or ``warning: ``) of the lines of ``stderr`` that hold ``word``."""
    messages = [line.split(": ", 2)[-1] if line.startswith("note: ") else line for line in stderr.splitlines()
                if line.startswith(("note: ", "warning: "))]
    return [m for m in messages if word in m]


def _as_pieces(split: Path, doc: dict, whole: dict, *options: object) -> None:
    """The split fit (module docstring): the fit of the log's pieces between gaps given as
    separate logs, and an error within 10 % of the gap-free log's."""
    with warnings.catch_warnings():  # the fit warned about the damaged file already
        warnings.simplefilter("ignore", LogWarning)
        log = read_log(split, ("z0b", "alpha"))
    steps = np.diff(log.t)
    cuts = [0, *(np.flatnonzero(steps > 0.02) + 1), len(log.t)]
    paths = []
    for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        paths.append(split.with_name(f"{split.stem}_piece{i}.csv"))
        write_joint_csv(paths[-1], log.t[a:b], log.joint_names, log.q[a:b], log.dq[a:b], log.effort[a:b])
    _same_fit(doc, _fit(*paths, *options)[0])
    assert doc["samples"] < whole["samples"]
    assert abs(doc["relative_error_percent"] / whole["relative_error_percent"] - 1) < 0.1


def _same_fit(doc: dict, alone: dict) -> None:
    """Equal fits, to the round-off of merging QR factors."""
    assert doc["samples"] == alone["samples"]
    for a, b in zip(doc["parameters"], alone["parameters"], strict=True):
        assert a["name"] == b["name"]
        assert a["value"] == pytest.approx(b["value"], rel=1e-9, abs=1e-12)
        assert a["std"] == pytest.approx(b["std"], rel=1e-9)


@pytest.fixture(scope="module")
def gap_free(simulated):
    return _fit(simulated / "log.csv", *CLASSICAL)[0]


def test_csv_time_jump_splits_the_log(simulated, gap_free, tmp_path) -> None:
    table = pd.read_csv(simulated / "log.csv")
    table.loc[table.t > 12.3, "t"] += 100.0
    path = tmp_path / "jump.csv"
    table.to_csv(path, index=False)
    doc, stderr = _fit(path, *CLASSICAL)
    assert _notes(stderr, "split") == ["split the log at 1 gap longer than 20 samples (100 s at "
                                       "12.3 s); each of the 2 segments filtered separately, up to 0.4 s dropped "
                                       "at each side of a gap (filter transient)"]
    assert not _notes(stderr, "bridged")
    _as_pieces(path, doc, gap_free, *CLASSICAL)
    doc, _ = _fit(path, "--min-speed", "0", *CLASSICAL)
    whole, _ = _fit(simulated / "log.csv", "--min-speed", "0", *CLASSICAL)
    _as_pieces(path, doc, whole, "--min-speed", "0", *CLASSICAL)


def test_corrupt_mcap_chunk_splits_the_log(simulated, gap_free, tmp_path) -> None:
    with open(simulated / "log.mcap", "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) >= 4
    middle = chunks[len(chunks) // 2]
    data = bytearray((simulated / "log.mcap").read_bytes())
    data[middle.chunk_start_offset + middle.chunk_length - 100] ^= 0xFF  # its CRC fails
    path = tmp_path / "corrupt.mcap"
    path.write_bytes(bytes(data))
    doc, stderr = _fit(path, *CLASSICAL)
    assert len(_notes(stderr, "is corrupt")) == 1 and stderr.startswith("warning: ")
    split = _notes(stderr, "split")
    assert len(split) == 1 and split[0].startswith("split the log at 1 gap longer than 20 samples (7.1"), stderr
    _as_pieces(path, doc, gap_free, *CLASSICAL)
    doc, _ = _fit(path)  # the default σ: the bootstrap's blocks stay on either side of the gap
    assert doc["uncertainty"]["method"] == "bootstrap" and doc["uncertainty"]["failed_draws"] == 0


def test_dropped_packets_are_bridged(simulated, gap_free, tmp_path) -> None:
    table = pd.read_csv(simulated / "log.csv")
    lost = np.zeros(len(table), bool)
    for start in (4000, 9000, 15000, 21000, 26000):
        lost[start : start + 12] = True  # 13 ms steps: more than 5 samples, fewer than 20
    path = tmp_path / "dropped.csv"
    table[~lost].to_csv(path, index=False)
    doc, stderr = _fit(path, *CLASSICAL)
    assert _notes(stderr, "bridged") == ["5 gaps longer than 5 samples bridged by interpolation "
                                         "(longest 0.013 s)"]
    assert not _notes(stderr, "split")
    assert doc["samples"] == gap_free["samples"]
    for a, b in zip(doc["parameters"], gap_free["parameters"]):
        assert abs(a["value"] - b["value"]) <= b["std"], (a, b)
    assert doc["relative_error_percent"] < 1.1 * gap_free["relative_error_percent"]


def test_short_segment_dropped_and_too_short_log_refused(simulated, gap_free, tmp_path) -> None:
    table = pd.read_csv(simulated / "log.csv")
    table.loc[table.t > 1.0, "t"] += 5.0  # 1 s before the gap: shorter than the filter's 2.4 s
    path = tmp_path / "early.csv"
    table.to_csv(path, index=False)
    doc, stderr = _fit(path, *CLASSICAL)
    split = _notes(stderr, "split")
    assert len(split) == 1 and split[0].endswith("; dropped 1 segment shorter than the 2400 samples (2.4 s) the filter needs")
    table[table.t > 1.0].to_csv(tmp_path / "late.csv", index=False)
    _same_fit(doc, _fit(tmp_path / "late.csv", *CLASSICAL)[0])  # the log after the gap alone
    guarded, _ = _fit(path, *CLASSICAL, "--min-speed", "1e-6", "--min-speed-guard", "10.5")  # 1.05 s > the 1 s piece
    assert guarded["samples"] > 0  # the piece is dropped, not checked against the guard
    short = table[table.t < 9.0].copy()  # 1 s and 3 s - 2 s = 2 s: both too short
    short = short[(short.t < 1.0) | (short.t > 7.0)]
    path = tmp_path / "short.csv"
    short.to_csv(path, index=False)
    res = run("fit", path, "--model", MODEL, "--out", tmp_path / "short.json")
    one_line_error(res, "short.csv", "its longest stretch between gaps longer than 20 samples has 1999 samples (2 s), fewer than the 2400")




def test_repeated_csv_column_is_an_error(simulated, tmp_path) -> None:
    text = (simulated / "log.csv").read_text().splitlines()
    header = text[0].split(",")
    assert header[2] == "q_alpha"
    path = tmp_path / "twice.csv"
    path.write_text("\n".join([text[0] + ",q_alpha"] + [line + ",0" for line in text[1:]]) + "\n")
    res = run("fit", path, "--model", MODEL, "--out", tmp_path / "twice.json")
    one_line_error(res, "twice.csv", "q_alpha", "columns 3, 8", "remove or rename")
    other = tmp_path / "unused.csv"  # a column that is not read may repeat
    other.write_text("\n".join([text[0] + ",note,note"] + [line + ",x,y" for line in text[1:]]) + "\n")
    assert run("fit", other, "--model", MODEL, "--out", tmp_path / "unused.json").exit_code == 0
