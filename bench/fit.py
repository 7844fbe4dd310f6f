"""Benchmark: ``ident fit`` on 10 min, 30 min and 1 h UR5 logs against a plain scipy/numpy script.

Logs: UR5 (example-robot-data URDF) multisine at 1 kHz written by ``ident simulate`` (MCAP,
rosbag2-style, zstd chunks), 1 % torque noise, 20-bit encoders; generated once into
``build/bench`` and reused.

Ours: ``ident fit LOG --model UR5 --uncertainty classical --out ... --force`` end to end
(start-up, model, reading, processing, estimation) in a child process; and the same with the
default σ (``--uncertainty`` left out: ``ident.defaults.UNCERTAINTY``), whose cost over classical
σ is printed as a ``ratio`` line (classical / default, > 1: the default σ is cheaper; its target,
at most 15 % over classical, is a ratio ≥ 0.87). Peer, in a child process too, on the same file:
a plain script as one would write it with the usual tools: the mcap library's
``iter_messages`` with each CDR payload decoded by ``numpy.frombuffer``, whole arrays,
``numpy.interp`` onto a uniform grid, ``scipy.signal.sosfiltfilt`` (10 Hz, order 4) of the
positions and torques, ``numpy.gradient`` twice, ident's compiled regressor evaluated and
parallel-filtered by ``sosfiltfilt`` in chunks of 20 000 samples (the whole regressor of 1 h
would take 8 GiB), decimation by 40 and one ``numpy.linalg.lstsq``. Both run with
single-threaded BLAS (``OPENBLAS_NUM_THREADS=1``: on this shared 2-core machine BLAS threads
only spin). Wall time and peak RSS (``os.wait4``) of each child; each timing repeated, min and
median printed; ``ratio`` lines compare peer / ours (> 1: ident faster or smaller). The stage
shares of our fit come from one extra in-process run under ``cProfile`` (reading runs in a
background thread, timed separately by reading the log alone). The parameters of both fits are
compared as a check (largest difference in units of our σ).

Run: ``make bench`` or ``.venv/bin/python bench/fit.py [--repeat N] [--minutes 10 30 60] [--sigma-only]``.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
BIN = Path(sys.executable).parent
URDF = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
CACHE = ROOT / "build" / "bench"
SIMULATE = ["--trajectory", "multisine", "--seed", "1", "--torque-noise", "0.01", "--encoder-counts", "1048576"]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def log_file(minutes: int, model: Path = URDF, stem: str = "ur5") -> Path:
    """The simulated log of ``model`` of that length, written once (``build/bench/STEM_<s>s.mcap``)."""
    path = CACHE / f"{stem}_{minutes * 60}s.mcap"
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        subprocess.run([str(BIN / "ident"), "simulate", str(model), *SIMULATE, "--duration", str(minutes * 60),
                        "--out", str(path)], check=True, stdout=subprocess.DEVNULL, env=ENV)
    return path


def measure(command: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of a child process."""
    wall, rss, _ = usage(command)
    return wall, rss


def usage(command: list[str]) -> tuple[float, float, float]:
    """Wall time (s), peak RSS (MiB) and CPU time (user + system, s) of a child process."""
    start = time.perf_counter()
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=ENV)
    _, status, rusage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    stderr = child.stderr.read().decode() if child.stderr else ""
    if status != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {stderr.strip()[-500:]}")
    return wall, rusage.ru_maxrss / 1024, rusage.ru_utime + rusage.ru_stime


# -- the peer ------------------------------------------------------------------------------------
def peer(log: Path, out: Path) -> None:
    """The plain scipy/numpy fit (module docstring); writes the parameters as JSON."""
    import scipy.signal
    from mcap.reader import make_reader

    from ident.dynamics.base import base_parameters
    from ident.models.model_file import load_model
    from ident.dynamics.regressor import build_regressor

    robot = load_model(URDF)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds(), rng=np.random.default_rng(0))
    dof = robot.dof
    stamps, rows = [], []
    layout = None
    with open(log, "rb") as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=["/joint_states"]):
            data = message.data
            if layout is None:  # offsets of position/effort in this fixed-layout CDR message
                layout = _cdr_offsets(data, dof)
            sec, nanosec = np.frombuffer(data, "<i4", 1, 4)[0], np.frombuffer(data, "<u4", 1, 8)[0]
            stamps.append(sec + nanosec * 1e-9)
            rows.append(np.concatenate([np.frombuffer(data, "<f8", dof, layout[0]), np.frombuffer(data, "<f8", dof, layout[1])]))
    t = np.array(stamps) - stamps[0]
    values = np.array(rows)
    rate = 1000.0
    grid = np.arange(int(np.floor(t[-1] * rate)) + 1) / rate
    values = np.column_stack([np.interp(grid, t, c) for c in values.T])
    sos = scipy.signal.butter(4, 10.0, fs=rate, output="sos")
    pad = 1200
    qf = scipy.signal.sosfiltfilt(sos, values[:, :dof], axis=0, padlen=pad)
    tauf = scipy.signal.sosfiltfilt(sos, values[:, dof:], axis=0, padlen=pad)
    dq = np.gradient(qf, 1 / rate, axis=0)
    ddq = np.gradient(dq, 1 / rate, axis=0)
    cols = list(base.independent)
    k, chunk, n = 40, 20_000, len(grid)
    y_rows, tau_rows = [], []
    for start in range(0, n, chunk):
        lo, hi = max(0, start - pad), min(n, start + chunk + pad)
        y = reg(qf[lo:hi], dq[lo:hi], ddq[lo:hi])[..., cols]
        y = scipy.signal.sosfiltfilt(sos, y.reshape(hi - lo, -1), axis=0, padlen=min(pad, hi - lo - 1)).reshape(y.shape)
        idx = np.arange(start + (-start) % k, min(start + chunk, n), k)
        idx = idx[(idx >= 400) & (idx < n - 400)]  # the filter transient at both ends
        y_rows.append(y[idx - lo].reshape(-1, len(cols)))
        tau_rows.append(tauf[idx].reshape(-1))
    beta, *_ = np.linalg.lstsq(np.vstack(y_rows), np.concatenate(tau_rows), rcond=None)
    out.write_text(json.dumps({"names": list(base.names), "values": beta.tolist()}))


def _cdr_offsets(data: bytes, dof: int) -> tuple[int, int]:
    """Byte offsets of the position and effort arrays in a JointState CDR payload."""
    offset = 12  # encapsulation header, stamp
    (frame,) = np.frombuffer(data, "<u4", 1, offset)
    offset += 4 + int(frame)
    offset = (offset - 4 + 3) // 4 * 4 + 4  # align (after the 4-byte encapsulation header)
    (names,) = np.frombuffer(data, "<u4", 1, offset)
    offset += 4
    for _ in range(int(names)):
        (length,) = np.frombuffer(data, "<u4", 1, offset)
        offset = (offset + 4 + int(length) - 4 + 3) // 4 * 4 + 4
    arrays = []
    for _ in range(3):  # position, velocity, effort: u32 count, aligned float64s
        (count,) = np.frombuffer(data, "<u4", 1, offset)
        offset += 4
        offset = (offset - 4 + 7) // 8 * 8 + 4
        arrays.append(offset)
        offset += 8 * int(count)
    return arrays[0], arrays[2]


# -- our stage shares ----------------------------------------------------------------------------
def stages(log: Path) -> dict[str, float]:
    """Seconds per stage of one in-process fit (module docstring)."""
    from ident.estimation.fit import fit
    from ident.estimation.inputs import load_logs, setup_model
    from ident.logs.processing import Processing
    from ident.estimation.uncertainty import UncertaintySettings

    setup = setup_model(URDF, None, None)
    (source,) = load_logs([log], setup.robot, "/joint_states", np.ones(setup.robot.dof))
    start = time.perf_counter()
    for _ in source.blocks():
        pass
    reading = time.perf_counter() - start
    profile = cProfile.Profile()
    start = time.perf_counter()
    profile.runcall(fit, setup.regressor, setup.base, load_logs([log], setup.robot, "/joint_states", np.ones(6)), Processing(),
                    uncertainty=UncertaintySettings("classical"))
    total = time.perf_counter() - start
    stats = pstats.Stats(profile).stats  # (file, line, name) -> (calls, ..., tottime, cumtime, callers)

    def cumulative(name: str, file: str) -> float:
        return sum(v[3] for k, v in stats.items() if k[2] == name and k[0].endswith(file))

    regressor = cumulative("_regressor", "signals.py")
    rows = cumulative("rows", "signals.py")  # the processing, waiting for the reader included
    waiting = cumulative("get", "queue.py")
    estimation = cumulative("_fold", "estimate.py") + cumulative("solve", "estimate.py")
    return {"fit (in process, profiled)": total, "reading alone (overlaps the fit's processing)": reading,
            "regressor + parallel filter": regressor,
            "resampling, position/torque filters, derivatives, masks": rows - regressor - waiting,
            "waiting for the reader": waiting, "QR folding and solve": estimation,
            "set-up (row function, threads)": total - rows - estimation}


def main() -> None:
    """Time both fits on each length and print ``ratio`` lines."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timings per fit and length (min and median printed)")
    parser.add_argument("--minutes", type=int, nargs="+", default=[10, 30, 60], help="log lengths")
    parser.add_argument("--sigma-only", action="store_true",
                        help="time only the default σ against classical σ (no plain script, no stage shares)")
    parser.add_argument("--peer", nargs=2, metavar=("LOG", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.peer:
        peer(Path(args.peer[0]), Path(args.peer[1]))
        return
    for minutes in args.minutes:
        log = log_file(minutes)
        with tempfile.TemporaryDirectory() as tmp:
            ours_json, peer_json, default_json = Path(tmp) / "fit.json", Path(tmp) / "peer.json", Path(tmp) / "default.json"
            command = [str(BIN / "ident"), "fit", str(log), "--model", str(URDF), "--force", "--out"]
            ours, theirs, default = [], [], []
            for _ in range(args.repeat):  # interleaved, so that a change in the machine's load hits all three
                ours.append(usage([*command, str(ours_json), "--uncertainty", "classical"]))
                default.append(usage([*command, str(default_json)]))
                if not args.sigma_only:
                    theirs.append(usage([sys.executable, __file__, "--peer", str(log), str(peer_json)]))
            doc, method = json.loads(ours_json.read_text()), json.loads(default_json.read_text())["uncertainty"]
            other = None if args.sigma_only else json.loads(peer_json.read_text())
        label = f"UR5 {minutes} min at 1 kHz ({log.stat().st_size / 2**20:.0f} MiB MCAP)"
        described = f"default σ ({method['method']}{', ' + method['block_rule'] if 'block_rule' in method else ''})"
        for name, runs in (("ident fit, classical σ", ours), (f"ident fit, {described}", default),
                           ("plain scipy/numpy", theirs)):
            if not runs:
                continue
            wall, rss, cpu = np.array(runs).T
            print(f"{label}: {name}: wall min {wall.min():.2f} s, median {np.median(wall):.2f} s; "
                  f"CPU min {cpu.min():.2f} s, median {np.median(cpu):.2f} s; "
                  f"peak RSS min {rss.min():.0f} MiB, median {np.median(rss):.0f} MiB")
        w_ours, m_ours, c_ours = np.median(ours, axis=0)
        w_default, m_default, c_default = np.median(default, axis=0)
        # classical / default, the project's sense of a ratio (> 1: the default is cheaper); the
        # target, a default σ costing at most 15 % over classical, is a ratio of at least 1 / 1.15 = 0.87
        print(f"{label}: time, classical σ / {described} (medians): ratio {w_ours / w_default:.2f} "
              f"(min over min {min(r[0] for r in ours) / min(r[0] for r in default):.2f}; target ≥ 0.87); CPU time ratio "
              f"{c_ours / c_default:.2f} (min over min {min(r[2] for r in ours) / min(r[2] for r in default):.2f}); "
              f"peak memory ratio {m_ours / m_default:.2f}")
        if other is None:
            continue
        w_peer, m_peer, _ = np.median(theirs, axis=0)
        print(f"{label}: time, plain script / ident fit (medians): ratio {w_peer / w_ours:.2f} "
              f"(min over min {min(r[0] for r in theirs) / min(r[0] for r in ours):.2f})")
        print(f"{label}: peak memory, plain script / ident fit (medians): ratio {m_peer / m_ours:.2f}")
        values = {p["name"]: (p["value"], p["std"]) for p in doc["parameters"]}
        gap = max(abs(values[n][0] - v) / values[n][1] for n, v in zip(other["names"], other["values"]))
        print(f"{label}: largest parameter difference between the two fits: {gap:.3f} σ")
        shares = stages(log)
        total = shares["fit (in process, profiled)"]
        print(f"{label}: stages of one in-process fit ({total:.2f} s): " + "; ".join(
            f"{name} {seconds:.2f} s ({100 * seconds / total:.0f} %)" for name, seconds in list(shares.items())[1:]))


if __name__ == "__main__":
    main()
