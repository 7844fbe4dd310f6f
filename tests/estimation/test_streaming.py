"""The streamed fit (blocks of bounded size, from the reader on) against the whole log at once.

* A log of the 2-DOF pick-and-place robot with rest at the start, in the middle and at the end,
  time-stamp jitter, dropped packets and torque noise, processed in ~40 blocks: the
  parameters equal, to 1e-9 relative, those of an independent whole-array implementation of
  the documented processing written here with scipy and numpy (``sosfiltfilt`` over the
  whole log, ``numpy.interp``, central differences, one ``numpy.linalg.lstsq``), the
  classical residual-based σ and the default HAC (Newey–West) σ too, also with the lags chosen
  from the first 500 samples only (as long logs do); and one block of the whole log gives the same.
* Cleaning across blocks gives what cleaning the whole log gives (arrays and notes), whatever
  the block size, for samples a little out of order, repeated rows and garbage; samples far out
  of order make the streamed reader give up (``NotStreamable``) and the fit reads that log
  whole, with the same result.
* An MCAP log of many chunks and a CSV log of many row blocks read block by block equal the
  whole read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.ndimage
import scipy.signal

import ident.estimation.uncertainty
from ident import base_parameters, build_regressor, load_model
from ident.estimation.first_pass import LogData
from ident.estimation.fit import fit
from ident.logs import (
    LogBlocks,
    NotStreamable,
    Samples,
    read_log,
    write_joint_csv,
    write_joint_states_mcap,
)
from ident.logs.cleaning import Cleaner, clean
from ident.logs.processing import Processing
from ident.motion.trajectory import Multisine
from ident.estimation.uncertainty import UncertaintySettings

MODEL = Path(__file__).resolve().parents[2] / "datasets" / "pick_and_place_2dof" / "model.yaml"
RATE = 1000.0


@pytest.fixture(scope="module")
def robot():
    robot = load_model(MODEL)
    reg = build_regressor(robot)
    return robot, reg, base_parameters(reg, robot.sampling_bounds(), rng=np.random.default_rng(0))


def _log(robot, reg, seed: int = 0, duration: float = 80.0):
    """Multisine motion with rest (held still) at the start, in the middle and at the end."""
    rng = np.random.default_rng(seed)
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, rng)
    t = np.arange(int(duration * RATE) + 1) / RATE
    # time along the trajectory: still for 3 s, moving, still 4 s in the middle, moving, still 5 s
    s = np.clip(t - 3.0, 0, None) - np.clip(t - 30.0, 0, 4.0) - np.clip(t - (duration - 5.0), 0, None)
    q, dq, ddq = traj.evaluate(s)
    moving = np.gradient(s, t)[:, None]
    dq, ddq = dq * moving, ddq * moving  # exact at rest and in motion; the corners are filtered
    tau = reg.torques(q, dq, ddq, reg.nominal)
    tau = tau + 0.01 * tau.std(axis=0) * rng.standard_normal(tau.shape)
    t = t + np.clip(2e-5 * rng.standard_normal(t.shape), -4e-4, 4e-4)
    t[0] = 0.0
    keep = rng.random(len(t)) > 0.02  # dropped packets
    return LogData("sim", t[keep] + 1.7e9, q[keep], None, tau[keep])


def _derivative(x: np.ndarray, h: float) -> np.ndarray:
    out = np.gradient(x, h, axis=0, edge_order=2)
    out[2:-2] = (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * h)
    return out


def _whole_log_fit(reg, base, log: LogData, s: Processing, pilot: int | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The documented processing on whole arrays (signals module docstring); OLS values, classical
    σ and Newey–West σ (uncertainty module docstring: Bartlett weights, Andrews' AR(1) rule for the lags over the
    first ``pilot`` used samples (default all), scores summed over joints, factor ``n/(n-p)``)."""
    t = log.t - log.t[0]
    dt = np.diff(t)
    rate = float(np.round(1 / np.median(dt[dt > 0])))
    n = int(np.floor(t[-1] * rate + 1e-9)) + 1
    grid = np.arange(n) / rate
    q = np.column_stack([np.interp(grid, t, c) for c in log.q.T])
    tau_raw = np.column_stack([np.interp(grid, t, c) for c in log.tau.T])
    sos = scipy.signal.butter(s.order, s.cutoff_hz, fs=rate, output="sos")
    pad = int(np.ceil(3.0 * s.order * rate / s.cutoff_hz))

    def lowpass(x: np.ndarray) -> np.ndarray:
        return scipy.signal.sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=pad)

    qf = lowpass(q)
    dqf = _derivative(qf, 1 / rate)
    ddqf = _derivative(dqf, 1 / rate)
    tauf = lowpass(tau_raw)
    moving = np.flatnonzero(np.any(np.abs(dqf) > s.rest_speed, axis=1))
    edge = int(np.ceil(s.order * rate / s.cutoff_hz))
    lo, hi = max(moving[0], edge), min(moving[-1] + 1, n - edge)
    slow = np.abs(dqf) < s.min_speed
    guard = int(np.ceil(s.min_speed_guard * rate / s.cutoff_hz))
    keep = ~scipy.ndimage.maximum_filter1d(slow, size=2 * guard + 1, axis=0, mode="nearest")
    y = reg(qf, dqf, ddqf)[..., list(base.independent)]
    yf = lowpass(y.reshape(n, -1)).reshape(y.shape)
    k = int(rate // (2.5 * s.cutoff_hz))
    idx = np.arange(lo, hi, k)
    rows = np.concatenate([yf[idx, j][keep[idx, j]] for j in range(reg.dof)])
    rhs = np.concatenate([tauf[idx, j][keep[idx, j]] for j in range(reg.dof)])
    beta, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
    sigma_sq = np.sum((rhs - rows @ beta) ** 2) / (len(rhs) - len(beta))
    _, r = np.linalg.qr(rows)
    r_inv = np.linalg.solve(r, np.eye(len(beta)))
    bread = r_inv @ r_inv.T
    e = (tauf[idx] - yf[idx] @ beta) * keep[idx]
    g = np.einsum("tj,tjp->tp", e, yf[idx])  # per-sample scores
    head = g[:pilot]
    rho = np.sum(head[1:] * head[:-1], axis=0) / np.sum(head * head, axis=0)  # Andrews' AR(1) rule, weights 1/σ⁴
    alpha = np.sum(4 * rho**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)) / np.sum(1 / (1 - rho) ** 4)
    lags = min(int(np.floor(1.1447 * (alpha * len(head)) ** (1 / 3))), 64, len(g) // 4)  # at most MAX_LAGS and T/4
    assert lags >= 3
    omega = g.T @ g
    for lag in range(1, lags + 1):
        gamma = g[lag:].T @ g[:-lag]
        omega += (1 - lag / (lags + 1)) * (gamma + gamma.T)
    hac = len(rhs) / (len(rhs) - len(beta)) * bread @ omega @ bread
    return beta, np.sqrt(sigma_sq * np.diag(bread)), np.sqrt(np.diag(hac))


def test_streamed_fit_equals_whole_log(robot, monkeypatch) -> None:
    robot_, reg, base = robot
    log = _log(robot_, reg)
    settings = Processing().for_model(reg.loops is not None)  # the guard the fit chooses for this model
    hac = UncertaintySettings("hac")
    streamed = fit(reg, base, [log], settings, block=2048, uncertainty=hac)  # ~40 blocks of the resampled log
    one_block = fit(reg, base, [log], settings, block=10**6, uncertainty=hac)
    classical = fit(reg, base, [log], settings, block=2048, uncertainty=UncertaintySettings("classical"))
    beta, std, hac_std = _whole_log_fit(reg, base, log, settings)
    np.testing.assert_allclose(streamed.values, beta, rtol=1e-9, atol=1e-12 * np.abs(beta).max())
    assert streamed.uncertainty["method"] == "hac"
    np.testing.assert_allclose(streamed.std, hac_std, rtol=1e-9)
    np.testing.assert_allclose(classical.values, beta, rtol=1e-9, atol=1e-12 * np.abs(beta).max())
    np.testing.assert_allclose(classical.std, std, rtol=1e-9)
    np.testing.assert_allclose(one_block.values, beta, rtol=1e-9, atol=1e-12 * np.abs(beta).max())
    monkeypatch.setattr(ident.estimation.uncertainty, "PILOT_SAMPLES", 500)  # lags from the first 500 of 1847 samples
    piloted = fit(reg, base, [log], settings, block=2048, uncertainty=hac)
    assert piloted.uncertainty["lags"] != streamed.uncertainty["lags"]
    np.testing.assert_allclose(piloted.std, _whole_log_fit(reg, base, log, settings, pilot=500)[2], rtol=1e-9)
    notes = " ".join(streamed.logs[0]["notes"])
    assert "trimmed 2.98 s of rest at the start and 4.93 s at the end" in notes  # found in the stream
    assert streamed.logs[0]["notes"] == one_block.logs[0]["notes"]


def _dirty(rng: np.random.Generator, n: int, disorder: int) -> Samples:
    t = np.arange(n) * 1e-3
    t[:: 97] += disorder * 1e-3 * rng.random(len(t[:: 97]))  # some samples late in the file
    q = rng.normal(size=(n, 2))
    effort = rng.normal(size=(n, 2))
    repeat = rng.random(n) < 0.05
    repeat[0] = False
    src = np.maximum.accumulate(np.where(repeat, 0, np.arange(n)))
    q, effort = q[src], effort[src]
    q[rng.random(n) < 0.01, 0] = np.nan
    effort[rng.random(n) < 0.005, 1] = 1e9
    same = np.flatnonzero(rng.random(n - 1) < 0.01) + 1
    t[same] = t[same - 1]  # repeated time stamps
    return Samples(t, q, None, effort)


@pytest.mark.parametrize("block", [1, 7, 500, 5000])
def test_cleaning_across_blocks_equals_whole(block) -> None:
    rng = np.random.default_rng(block)
    raw = _dirty(rng, 12_000, disorder=50)
    whole = clean(Samples(raw.t.copy(), raw.q.copy(), None, raw.effort.copy()), "log")
    cleaner = Cleaner("log")
    parts = []
    for s in range(0, len(raw.t), block):
        sl = slice(s, s + block)
        parts += cleaner.push(Samples(raw.t[sl], raw.q[sl], None, raw.effort[sl]))
    parts += cleaner.finish()
    for name in ("t", "q", "effort"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name))
    assert cleaner.notes == whole.notes and any("sorted" in n for n in whole.notes)


def test_far_out_of_order_reads_whole(robot, tmp_path) -> None:
    robot_, reg, base = robot
    log = _log(robot_, reg, seed=1, duration=100.0)
    t = log.t.copy()
    t[100], t[90_000] = t[90_000], t[100]  # ~90 s apart: beyond a CSV block and the samples held back
    path = tmp_path / "shuffled.csv"
    write_joint_csv(path, t - 1.7e9, robot_.actuated_names, log.q, None, log.tau)
    reader = LogBlocks(path, robot_.actuated_names)
    with pytest.raises(NotStreamable):
        list(reader.blocks())
    from ident.estimation.inputs import load_logs

    (source,) = load_logs([path], robot_, "/joint_states", np.ones(2))
    res = fit(reg, base, [source], Processing())
    whole = read_log(path, robot_.actuated_names)
    ref = fit(reg, base, [LogData(str(path), whole.t, whole.q, None, whole.effort)], Processing())
    np.testing.assert_allclose(res.values, ref.values, rtol=1e-12)
    assert any("sorted samples" in n for n in res.logs[0]["notes"])


@pytest.mark.parametrize("suffix", [".mcap", ".csv"])
def test_block_reader_equals_whole_read(tmp_path, suffix) -> None:
    rng = np.random.default_rng(3)
    n = 150_000  # many MCAP chunks, three CSV row blocks
    t = np.arange(n) * 1e-3 + 1.7e9 * (suffix == ".mcap")
    q, dq, effort = (rng.normal(size=(n, 3)) for _ in range(3))
    q[5:8] = q[4]  # repeated rows
    effort[5:8] = effort[4]
    path = tmp_path / f"log{suffix}"
    (write_joint_states_mcap if suffix == ".mcap" else write_joint_csv)(path, t, ("a", "b", "c"), q, dq, effort)
    whole = read_log(path, ("c", "a"))
    reader = LogBlocks(path, ("c", "a"))
    blocks = list(reader.blocks())
    assert len(blocks) > 2
    for name, ref in (("t", whole.t), ("q", whole.q), ("dq", whole.dq), ("effort", whole.effort)):
        np.testing.assert_array_equal(np.concatenate([getattr(b, name) for b in blocks]), ref)
    assert reader.notes == whole.notes and reader.read_fraction() == 1.0


def test_mechanism_with_loops_is_fitted() -> None:
    """The planar five-bar (passive positions from the loop closure), noise-free, every row kept:
    unfiltered with logged velocities the base parameters come back to 1e-6; with the default
    filters and parallel filter (regressor rows through the loop solution) to 1e-3."""
    robot = load_model(Path(__file__).resolve().parents[2] / "datasets" / "five_bar" / "model.yaml")
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds(), rng=np.random.default_rng(0))
    t = np.arange(20_001) / RATE
    w = 2 * np.pi * np.array([0.1, 0.2, 0.3])
    home = np.array([2.3533, 0.7883])
    amplitude = np.array([[0.15, 0.08, 0.04], [0.12, -0.07, 0.05]])
    q = home + np.sin(np.outer(t, w)) @ amplitude.T
    dq = (np.cos(np.outer(t, w)) * w) @ amplitude.T
    ddq = (-np.sin(np.outer(t, w)) * w**2) @ amplitude.T
    tau = reg.torques(q, dq, ddq, reg.nominal)
    settings = Processing(cutoff_hz=None, use_logged_velocity=True, min_speed=0.0)
    res = fit(reg, base, [LogData("five-bar", t, q, dq, tau)], settings, block=4096)
    truth = base.beta(reg.nominal)
    np.testing.assert_allclose(res.values, truth, rtol=0, atol=1e-6 * np.abs(truth).max())
    filtered = fit(reg, base, [LogData("five-bar", t, q, None, tau)], Processing(min_speed=0.0), block=4096)
    assert np.linalg.norm(filtered.values - truth) <= 1e-3 * np.linalg.norm(truth)  # parallel filter through the loops


@pytest.mark.parametrize("threads", ["1", "2"])
def test_prefetched_blocks_in_order_and_errors_raised(threads, monkeypatch) -> None:
    """Blocks come through in order and a reading error reaches the consumer, whether read ahead
    by a background thread or, in a process allowed one thread, in the consuming thread."""
    import threading

    from ident.estimation.first_pass import prefetched
    from ident.runtime.threads import ENV

    monkeypatch.setenv(ENV, threads)
    readers: set[str] = set()

    def items(fail: bool):
        for i in range(5):
            readers.add(threading.current_thread().name)
            yield i
        if fail:
            raise OSError("disk gone")

    assert list(prefetched(items(False))) == list(range(5))
    assert readers == ({threading.current_thread().name} if threads == "1" else {"ident-read"})
    with pytest.raises(OSError, match="disk gone"):
        list(prefetched(items(True)))
