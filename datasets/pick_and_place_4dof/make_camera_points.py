"""Write the simulated camera measurements of the README's ``ident frame`` examples.

The seed (002, §III-B, Fig. 9) measured an LED on the gripper at 10 random poses; its numbers
are not published, so these files are simulated with a known camera frame (below), the marker
at the model's tool point and 1 mm of white noise per camera axis [EST]:

* ``camera_points.csv``: 10 random poses within the joint limits that the camera of
  ``camera_view.yaml`` sees, ``q_<joint>`` and the measured ``xc, yc, zc``;
* ``camera_samples.csv``: ``t, xc, yc, zc`` at 15 instants of the log that
  ``ident simulate model.yaml --trajectory multisine --duration 20 --rate 100 --seed 3`` writes
  (CSV, time from 0 s), for ``ident frame --log``.

The true camera pose is the view file's guess moved by a few cm and degrees (``TRUE_XYZ``,
``TRUE_RPY``). Run from the repository root after changing the model or ``ident simulate``::

    .venv/bin/python datasets/pick_and_place_4dof/make_camera_points.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT))

from ident.frame.poses import View, load_view  # noqa: E402
from ident.frame.inputs import marker_positions, parse_marker  # noqa: E402
from ident.models.model_file import load_model  # noqa: E402
from ident.files.outputs import write_atomic  # noqa: E402
from ident.models.spatial import rpy_matrix  # noqa: E402

#: The camera frame in the robot base frame used to simulate the measurements, m and rad.
TRUE_XYZ = (-0.62, 0.03, 1.83)
TRUE_RPY = (3.12, 0.02, 1.59)
#: Camera noise per axis, m.
NOISE = 1e-3
#: The log of the --log example (arguments of ident simulate after the model).
SIMULATE = ["--trajectory", "multisine", "--duration", "20", "--rate", "100", "--seed", "3"]


def measure(truth: View, p0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Camera-frame positions of base-frame points ``p0``, with noise."""
    return truth.camera_points(p0) + rng.normal(0.0, NOISE, p0.shape)


def main() -> None:
    """Write both files next to this script."""
    rng = np.random.default_rng(2016)
    robot = load_model(HERE / "model.yaml")
    marker = parse_marker(None, robot)
    view = load_view(HERE / "camera_view.yaml")
    truth = View(rpy_matrix(TRUE_RPY), np.array(TRUE_XYZ))
    bounds = np.array(robot.sampling_bounds()[0])
    q = rng.uniform(bounds[:, 0], bounds[:, 1], (200, len(bounds)))
    p0, _ = marker_positions(robot, marker, q)
    rows = np.flatnonzero(view.sees(p0))[:10]
    points = pd.DataFrame(q[rows], columns=[f"q_{j}" for j in robot.actuated_names])
    points[["xc", "yc", "zc"]] = measure(truth, p0[rows], rng)
    write_atomic(HERE / "camera_points.csv", points.to_csv(index=False, lineterminator="\n"), force=True)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "log.csv"
        subprocess.run([sys.executable, str(ROOT / "cli.py"), "simulate", str(HERE / "model.yaml"), *SIMULATE,
                        "--out", str(log)], check=True, stdout=subprocess.DEVNULL)
        table = pd.read_csv(log)
    t = np.linspace(1.0, 19.0, 15)
    q_t = np.column_stack([np.interp(t, table["t"], table[f"q_{j}"]) for j in robot.actuated_names])
    samples = pd.DataFrame({"t": t})
    samples[["xc", "yc", "zc"]] = measure(truth, marker_positions(robot, marker, q_t)[0], rng)
    write_atomic(HERE / "camera_samples.csv", samples.to_csv(index=False, lineterminator="\n"), force=True)


if __name__ == "__main__":
    main()
