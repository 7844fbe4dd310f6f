"""Large values: every option is bounded by the machine and the data.

* Each case ends with one line (exit code 2) before anything large is allocated,
  naming the option, what it would take, the limit and the value to use: ``model --samples``,
  ``simulate --harmonics`` (Nyquist, memory), ``design --starts``, ``design --grid``, ``frame
  --candidates``, ``fit
  --rate``, ``fit --min-speed-guard``, ``--draws``, a 1e300 kg mass with ``--estimator physical``
  (a warning and the error, no solver panic); ``--workers`` above the cores, tasks or memory is
  lowered with a warning and gives the same fit.
* The memory bound itself: the largest value it names is accepted, one more is refused.
* An output that cannot be written (``/proc``, ``/sys``: not writable even for root) is refused
  before the work starts.
* Local Dask workers never outlive their command: SIGKILL of the process holding the cluster
  ends its workers (the watcher of :mod:`ident.runtime.worker_guard`, tested with Dask's own pipes off;
  without the watcher they stay); SIGKILL of ``ident fit --workers 2`` leaves none; SIGTERM,
  alone or to its process group, prints one line, exits 143 and leaves no process behind.

The signal tests wait on events, not on a fit's speed: the worker processes appearing, then the
command frozen with SIGSTOP (it holds the scheduler: nothing finishes while it is stopped) before
it is signalled.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from cli_checks import error_line, run
from ident.runtime import limits, worker_guard
from ident.runtime.limits import LimitError, LimitWarning

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
#: How long a process may take to appear or to end on a loaded 2-core machine (events, not fit speed).
EVENT_TIMEOUT = 120.0
#: A worker ends within POLL_S of its command's death, plus being scheduled on a busy machine.
ORPHAN_BOUND = worker_guard.POLL_S + 30.0






@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bounds") / "log.csv"
    res = run("simulate", MODEL, "--trajectory", "multisine", "--out", path, "--duration", "20", "--rate", "500",
              "--torque-noise", "0.01", "--seed", 1)
    assert res.exit_code == 0, res.output
    return path


@pytest.fixture
def memory(monkeypatch) -> int:
    """The machine seen with 2 GiB available, so that the limits named are the same everywhere."""
    available = 2 * 2**30
    monkeypatch.setattr(limits, "available_memory", lambda: available)
    return available


# -- the large values, option by option ----------------------------------------------------------
def test_model_samples(memory) -> None:
    error_line(run("model", MODEL, "--samples", 1_000_000_000), "--samples 1000000000 needs about", "use at most --samples")


def test_simulate_harmonics(tmp_path, memory) -> None:
    out = tmp_path / "log.csv"
    error_line(run("simulate", MODEL, "--trajectory", "multisine", "--harmonics", 1_000_000_000, "--out", out),
               "Nyquist frequency 500 Hz of --rate 1000 Hz", "at most --harmonics 4999")
    error_line(run("simulate", MODEL, "--trajectory", "multisine", "--harmonics", 5000, "--out", out),
               "--harmonics 5000", "at most --harmonics 4999")  # 5000 · 0.1 Hz is the Nyquist frequency itself
    error_line(run("simulate", MODEL, "--trajectory", "multisine", "--harmonics", 4000, "--duration", 600, "--out", out),
               "--harmonics 4000 needs about", "600001 samples", "2 GB of memory available")
    assert not out.exists()


def test_design_starts_and_grid(tmp_path) -> None:
    out = tmp_path / "design.json"
    error_line(run("design", MODEL, "--out", out, "--starts", 1_000_000_000), f"at most {limits.MAX_STARTS} starts")
    error_line(run("design", MODEL, "--out", out, "--grid", 1_000_000_000),
               "more points per period than the 1000 Hz grid", "use at most --grid 10000")  # 10 s at 1 kHz
    assert not out.exists()


def test_design_grid_memory(tmp_path, memory) -> None:
    # 2000 s checked at 1 kHz: 2e6 points per period are allowed by the data, not by 2 GiB
    error_line(run("design", MODEL, "--out", tmp_path / "d.json", "--duration", 2000, "--grid", 2_000_000),
               "--grid 2000000 needs about", "use at most --grid")


def test_frame_design_candidates(tmp_path, memory) -> None:
    four = ROOT / "datasets" / "pick_and_place_4dof"
    error_line(run("frame", "--design", 10, "--candidates", 1_000_000_000, "--model", four / "model.yaml",
                   "--view", four / "camera_view.yaml"), "--candidates 1000000000 needs about", "use at most --candidates")


def test_fit_rate_and_guard(log) -> None:
    error_line(run("fit", log, "--model", MODEL, "--rate", 1e9), "--rate 1000000000", "sampled at 500 Hz",
               "use at most --rate 5000")
    error_line(run("fit", log, "--model", MODEL, "--min-speed-guard", 1e9), "--min-speed-guard 1000000000",
               "longer than", "(20 s)", "use at most --min-speed-guard 200")  # 20 s at the 10 Hz cut-off


def test_fit_draws(log) -> None:
    error_line(run("fit", log, "--model", MODEL, "--uncertainty", "bootstrap", "--draws", 100_000_000),
               "--draws 100000000", f"at most {limits.MAX_DRAWS}")


def test_physical_with_a_huge_mass(log, tmp_path) -> None:
    heavy = tmp_path / "heavy.yaml"
    heavy.write_text(MODEL.read_text().replace("mass: 8.0", "mass: 1.0e300"))
    res = run("fit", log, "--model", heavy, "--estimator", "physical", "--uncertainty", "classical")
    error_line(res, "M2 = 1e+300", "too large for the physically consistent fit")
    assert "implausibly heavy" in res.stderr  # the model file's warning, then the error


def test_fit_workers_lowered(log, tmp_path) -> None:
    out = tmp_path / "fit.json"
    res = run("fit", log, "--model", MODEL, "--uncertainty", "classical", "--workers", 1000, "--out", out)
    assert res.exit_code == 0, res.output
    assert "warning: --workers 1000: starting 1 worker process(es) (1 logs" in res.stderr
    assert '"workers": 1' in out.read_text()


# -- the bounds themselves -------------------------------------------------------------------------
def test_memory_bound_names_the_largest_value(memory) -> None:
    per_unit, fixed = 8 * 1234.0, 5e6
    with pytest.raises(LimitError, match="use at most --samples") as info:
        limits.require_memory("--samples", 10**9, per_unit, "rows", fixed)
    most = int(str(info.value).rsplit(" ", 1)[-1])
    limits.require_memory("--samples", most, per_unit, "rows", fixed)  # accepted
    with pytest.raises(LimitError):
        limits.require_memory("--samples", most + 1, per_unit, "rows", fixed)
    assert fixed + (most + 1) * per_unit > limits.MEMORY_SHARE * memory >= fixed + most * per_unit


def test_available_memory_follows_the_address_space_limit() -> None:
    """Under ``ulimit -v`` the memory available is what the limit leaves, not the system's."""
    room = 300 * 2**20
    code = ("import resource, psutil; from ident.runtime.limits import available_memory; "
            f"resource.setrlimit(resource.RLIMIT_AS, (psutil.Process().memory_info().vms + {room}, resource.RLIM_INFINITY)); "
            "print(available_memory())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout
    assert 0 < int(out) <= room


def test_local_workers(monkeypatch) -> None:
    monkeypatch.setattr(limits, "cores", lambda: 2)
    monkeypatch.setattr(limits, "available_memory", lambda: 64 * 2**30)
    assert limits.local_workers("--workers", 2, 5) == 2
    with pytest.warns(LimitWarning, match=r"--workers 1000: starting 2 worker process\(es\) \(2 CPU cores\)"):
        assert limits.local_workers("--workers", 1000, 5) == 2
    with pytest.warns(LimitWarning, match=r"starting 1 worker process\(es\) \(1 logs\)"):
        assert limits.local_workers("--workers", 2, 1) == 1
    monkeypatch.setattr(limits, "available_memory", lambda: 3 * limits.WORKER_BYTES)
    with pytest.warns(LimitWarning, match="of memory available"):
        assert limits.local_workers("--workers", 2, 5) == 1
    monkeypatch.setattr(limits, "available_memory", lambda: limits.WORKER_BYTES)
    with pytest.raises(LimitError, match="run without --workers"):
        limits.local_workers("--workers", 2, 5)


# -- outputs that cannot be written ----------------------------------------------------------------
@pytest.mark.parametrize("out", ["/proc/ident-test.json", "/sys/ident-test.json", "/proc/ident-test/new/fit.json"])
def test_unwritable_output_is_refused_before_the_work(log, out, monkeypatch) -> None:
    import ident.estimation.options

    def no_work(*_args, **_kwargs):
        raise AssertionError("the work started before the output was checked")

    monkeypatch.setattr(ident.estimation.options, "open_logs", no_work)
    error_line(run("fit", log, "--model", MODEL, "--out", out), out, "cannot write in")
    error_line(run("model", MODEL, "--out", out), "cannot write in")
    error_line(run("design", MODEL, "--out", log.parent / "d.json", "--plot", out), "cannot write in")
    assert not (log.parent / "d.json").exists()


# -- the Dask cluster never outlives its command ---------------------------------------------------
def _wait_for_workers(pid: int, count: int) -> list[psutil.Process]:
    """The ``count`` Dask worker processes of process ``pid`` once they exist (not multiprocessing's resource tracker)."""
    def worker(p: psutil.Process) -> bool:
        try:
            return p.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(p.cmdline())
        except psutil.Error:  # ended meanwhile
            return False

    deadline = time.monotonic() + EVENT_TIMEOUT
    while time.monotonic() < deadline:
        workers = [p for p in psutil.Process(pid).children(recursive=True) if worker(p)]
        if len(workers) >= count:
            return workers
        time.sleep(0.02)
    raise AssertionError(f"{count} worker processes did not start within {EVENT_TIMEOUT:g} s")


def _gone(workers: list[psutil.Process]) -> list[int]:
    """Pids of ``workers`` still running after :data:`ORPHAN_BOUND` seconds (killed then, so none leaks)."""
    _, alive = psutil.wait_procs(workers, timeout=ORPHAN_BOUND)
    for p in alive:
        p.kill()
    return [p.pid for p in alive]


#: A process holding a local cluster of 3 forked workers, with Dask's own parent-alive pipes
#: switched off (so that only ident's watcher can end the workers: those pipes fail anyway when
#: forked siblings inherit each other's ends, 2 runs of 6 left 3 of 4 workers running here), and
#: with or without the watcher; it prints its workers' pids and waits.
_HOLDER = """
import os, sys
from distributed.process import AsyncProcess
from ident.runtime import worker_guard
from ident.estimation.dask_fit import _local
AsyncProcess._immediate_exit_when_closed = classmethod(lambda cls, pipe: None)
if sys.argv[1] == "unguarded":
    worker_guard.dask_setup = lambda worker: None
with _local(3, "fork") as client:
    client.wait_for_workers(3)
    print(*client.run(os.getpid).values(), flush=True)
    sys.stdin.readline()
"""


@pytest.mark.parametrize("guard", ["guarded", "unguarded"])
def test_killed_command_leaves_no_worker(guard) -> None:
    """SIGKILL of a process holding a local cluster: every worker ends by itself, by the watcher
    (unguarded, the control: the workers outlive it, so this test can see an orphan)."""
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, guard], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]  # the event: the cluster is up
        workers = [psutil.Process(p) for p in pids]
        assert len(workers) == 3 and all(w.ppid() == proc.pid for w in workers)
        proc.kill()
        proc.wait(EVENT_TIMEOUT)
        if guard == "guarded":
            assert _gone(workers) == []
        else:
            _, alive = psutil.wait_procs(workers, timeout=5 * worker_guard.POLL_S + 2)
            assert len(alive) == 3
            for p in alive:
                p.kill()
    finally:
        proc.kill()


def _fit_command(log: Path, out: Path) -> list[str]:
    """A fit on 2 local workers that lasts well beyond their start (the most bootstrap draws: seconds
    on the client while the cluster is up), so a signal sent once the workers are seen finds it running."""
    return [sys.executable, str(ROOT / "cli.py"), "fit", str(log), str(log.with_name("log2.csv")), "--model", str(MODEL),
            "--workers", "2", "--uncertainty", "bootstrap", "--draws", str(limits.MAX_DRAWS), "--out", str(out)]


@pytest.fixture(scope="module")
def two_logs(log) -> Path:
    res = run("simulate", MODEL, "--trajectory", "multisine", "--out", log.with_name("log2.csv"), "--duration", "20",
              "--rate", "500", "--torque-noise", "0.01", "--seed", 2)
    assert res.exit_code == 0, res.output
    return log


@pytest.mark.parametrize("group", [False, True], ids=["command", "process group"])
def test_sigterm_with_workers_prints_one_line(two_logs, tmp_path, group) -> None:
    out = tmp_path / "fit.json"
    proc = subprocess.Popen(_fit_command(two_logs, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, start_new_session=True)
    try:
        workers = _wait_for_workers(proc.pid, 2)
        proc.send_signal(signal.SIGSTOP)  # frozen: it holds the scheduler, so the fit cannot end meanwhile
        (os.killpg if group else os.kill)(proc.pid, signal.SIGTERM)
        proc.send_signal(signal.SIGCONT)
        _, stderr = proc.communicate(timeout=EVENT_TIMEOUT)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert stderr.strip().splitlines() == ["error: ended by SIGTERM; the local Dask cluster is shut down"], stderr
    assert _gone(workers) == []
    assert not out.exists()


def test_sigkill_of_fit_with_workers_leaves_no_process(two_logs, tmp_path) -> None:
    proc = subprocess.Popen(_fit_command(two_logs, tmp_path / "fit.json"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=ROOT)
    try:
        workers = _wait_for_workers(proc.pid, 2)
        proc.kill()
        proc.wait(EVENT_TIMEOUT)
    finally:
        proc.kill()
    assert _gone(workers) == []
