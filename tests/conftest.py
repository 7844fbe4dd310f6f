"""Shared fixtures: example-robot-data URDFs, pinocchio models, the Panda model file, ../shared, a Dask cluster.

The URDFs come from PyPI ``example-robot-data`` (installed under ``site-packages/cmeel.prefix/
share/example-robot-data/robots``); tests that need them, or pinocchio, are skipped cleanly when
either is missing. The Panda is used as a 7-DOF arm: its two finger joints are locked at 0 on
both sides of every comparison (``locked: 0.0`` in our YAML model file;
``pinocchio.buildReducedModel(model, [ids], pinocchio.neutral(model))`` on pinocchio's side).

Hypothesis draws the same examples on every run (profile ``default``; ``explore`` for new ones).

BLAS runs single-threaded in the tests unless the environment says otherwise: the stacked
matrices are small (a few thousand rows), and on a loaded 2-core machine OpenBLAS's thread
pool made one 1248 x 52 QR ~40x slower (0.1 s instead of 2 ms); a fixed thread count also keeps
round-off identical between runs.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported by the test modules

import importlib.util
import json
import shutil
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import settings

# The property tests draw the same examples on every run (a gate that fails at random lands
# nothing); `pytest --hypothesis-profile explore` draws new ones (e.g. before a release, and
# `--hypothesis-seed N` to replay one): a failure found there becomes a fixed test.
settings.register_profile("default", derandomize=True)
settings.register_profile("explore", derandomize=False, max_examples=500)
settings.load_profile("default")

REPO_ROOT = Path(__file__).resolve().parent.parent
ROBOTS_SUBDIR = Path("share") / "example-robot-data" / "robots"
UR5_URDF = Path("ur_description") / "urdf" / "ur5_robot.urdf"
PANDA_URDF = Path("panda_description") / "urdf" / "panda.urdf"
PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


def find_robots_dir() -> Path | None:
    """The example-robot-data ``robots`` directory, or ``None`` if it is not installed."""
    candidates = [Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix"]
    spec = importlib.util.find_spec("pinocchio")
    if spec is not None and spec.origin:
        # pinocchio lives in .../cmeel.prefix/lib/pythonX.Y/site-packages/pinocchio/__init__.py
        for parent in Path(spec.origin).resolve().parents:
            if parent.name == "cmeel.prefix":
                candidates.insert(0, parent)
                break
    for prefix in candidates:
        robots = prefix / ROBOTS_SUBDIR
        if (robots / UR5_URDF).is_file() and (robots / PANDA_URDF).is_file():
            return robots
    return None


@pytest.fixture(scope="session")
def robots_dir() -> Path:
    """example-robot-data's ``robots`` directory (skips if absent)."""
    robots = find_robots_dir()
    if robots is None:
        pytest.skip("example-robot-data URDFs not installed (pip install example-robot-data)")
    return robots


@pytest.fixture(scope="session")
def ur5_urdf(robots_dir: Path) -> Path:
    """The UR5 URDF (6 revolute joints)."""
    return robots_dir / UR5_URDF


@pytest.fixture(scope="session")
def panda_urdf(robots_dir: Path) -> Path:
    """The Panda URDF (7 arm joints + 2 prismatic finger joints)."""
    return robots_dir / PANDA_URDF


def write_panda_model(directory: Path, panda_urdf: Path) -> Path:
    """Write ``panda.yaml`` next to a copy of the Panda URDF, fingers locked at 0."""
    shutil.copy(panda_urdf, directory / "panda.urdf")
    doc = {"urdf": "panda.urdf", "joints": [{"name": name, "locked": 0.0} for name in PANDA_FINGERS]}
    path = directory / "panda.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture
def panda_yaml(tmp_path: Path, panda_urdf: Path) -> Path:
    """A Panda YAML model file in ``tmp_path`` over a copy of the URDF, fingers locked."""
    return write_panda_model(tmp_path, panda_urdf)


@pytest.fixture(scope="session")
def panda_yaml_session(tmp_path_factory: pytest.TempPathFactory, panda_urdf: Path) -> Path:
    """Same as :func:`panda_yaml`, written once per session for module-scoped fixtures."""
    return write_panda_model(tmp_path_factory.mktemp("panda"), panda_urdf)


@pytest.fixture(scope="session")
def pin():
    """The pinocchio module (skips if absent)."""
    return pytest.importorskip("pinocchio")


def pinocchio_panda(pin, panda_urdf: Path):
    """pinocchio model of the 7-DOF Panda: fingers locked at the neutral (0) position."""
    full = pin.buildModelFromUrdf(str(panda_urdf))
    ids = [full.getJointId(name) for name in PANDA_FINGERS]
    assert all(i < full.njoints for i in ids), "finger joints not found in the Panda URDF"
    return pin.buildReducedModel(full, ids, pin.neutral(full))


@pytest.fixture(scope="session")
def pin_ur5(pin, ur5_urdf: Path):
    """pinocchio model of the UR5."""
    return pin.buildModelFromUrdf(str(ur5_urdf))


@pytest.fixture(scope="session")
def pin_panda(pin, panda_urdf: Path):
    """pinocchio model of the 7-DOF Panda (fingers locked)."""
    return pinocchio_panda(pin, panda_urdf)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared reference-data directory ``../shared`` next to the repository (skips if absent)."""
    shared = REPO_ROOT.parent / "shared"
    if not shared.is_dir():
        pytest.skip(f"{shared} not present (reference data from papers live there)")
    return shared


@pytest.fixture(scope="module")
def remote(tmp_path_factory):
    """An existing cluster as a user starts one elsewhere: ``dask scheduler`` (on a free port) and
    ``dask worker`` (two spawned worker processes of one thread, work stealing on), its
    scheduler's address; stopped after the test module."""
    from dask.distributed import Client

    d = tmp_path_factory.mktemp("remote")
    info = d / "scheduler.json"
    dask = str(Path(sys.executable).parent / "dask")
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": REPO_ROOT}
    procs = [subprocess.Popen([dask, "scheduler", "--scheduler-file", str(info), "--no-dashboard", "--host", "127.0.0.1",
                               "--port", "0"],
                              **quiet)]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                                      **quiet))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
            proc.wait(timeout=30)
