"""Benchmark: poses designed by ``ident frame --design`` against random poses, for identifying H_c0.

Robot: the 4-DOF pick-and-place robot with the camera of ``datasets/pick_and_place_4dof/
camera_view.yaml`` (marker at the tool point), 10 poses as in Teodorescu et al., "A fast
pick-and-place prototype robot: design and control", CCA 2016 (§III-B, Fig. 9: "we have
used 10 randomly measured points ... randomly positioning the robot was not a good idea").

Peers, same run and same candidate configurations (per seed): the best and the median of 200
random sets of 10 poses the camera sees (the median is what one random set gives typically).

* ``cond``: condition number of ``A = [xc yc zc 1]``; ``ratio`` = peer cond / designed cond.
* precision: a camera with 1 mm noise per axis at the view's pose; the linear least-squares
  estimate of the 12 elements over 300 noise draws at the designed poses and at the random-best
  poses; ``ratio`` = RMS error at the random-best poses / at the designed ones.

Run: ``.venv/bin/python bench/frame.py [--seeds 0,1,2,3,4] [--poses 10]``. Prints per seed, then
min and median of each ratio over the seeds (X > 1: the design is better), and the design's wall
time (single-threaded BLAS).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ident.frame.poses import design_poses, load_view  # noqa: E402
from ident.frame.solve import linear_frame  # noqa: E402
from ident.frame.inputs import parse_marker  # noqa: E402
from ident.models.model_file import load_model  # noqa: E402

PP = ROOT / "datasets" / "pick_and_place_4dof"
NOISE = 1e-3
DRAWS = 300


def rms_error(p0: np.ndarray, view, rng: np.random.Generator) -> float:
    """RMS error of the 12 linear elements over noise draws of a camera at the view's pose."""
    truth = np.eye(4)
    truth[:3, :3], truth[:3, 3] = view.rotation, view.position
    pc = view.camera_points(p0)
    errors = [linear_frame(p0, pc + rng.normal(0, NOISE, pc.shape)).matrix[:3] - truth[:3] for _ in range(DRAWS)]
    return float(np.sqrt(np.mean(np.square(errors))))


def main() -> None:
    """Design per seed, compare with the random sets, print the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2,3,4", help="comma list of seeds (default 0,1,2,3,4)")
    parser.add_argument("--poses", type=int, default=10, help="poses per design (default 10, as in the seed)")
    args = parser.parse_args()
    robot = load_model(PP / "model.yaml")
    marker = parse_marker(None, robot)
    view = load_view(PP / "camera_view.yaml")
    best, median, precision, times = [], [], [], []
    for seed in (int(s) for s in args.seeds.split(",")):
        t0 = time.perf_counter()
        design = design_poses(robot, marker, view, args.poses, np.random.default_rng(seed))
        times.append(time.perf_counter() - t0)
        rng = np.random.default_rng(1000 + seed)
        ours, lucky = rms_error(design.p0, view, rng), rms_error(design.random_p0, view, rng)
        best.append(design.random_cond / design.cond)
        median.append(design.random_median_cond / design.cond)
        precision.append(lucky / ours)
        print(f"seed {seed}: designed cond {design.cond:.4g} ({times[-1]:.2f} s, {design.visible} of "
              f"{design.candidates} candidates visible); random sets best {design.random_cond:.4g}, median "
              f"{design.random_median_cond:.4g}; RMS element error {ours:.3g} designed, {lucky:.3g} random-best")
    for label, values in (("cond, best of 200 random sets / designed", best),
                          ("cond, median random set / designed", median),
                          (f"RMS error of the 12 elements ({DRAWS} draws, 1 mm noise), random-best / designed", precision)):
        print(f"{label}: min ratio {min(values):.3f}, median ratio {statistics.median(values):.3f}")
    print(f"design wall time: min {min(times):.2f} s, median {statistics.median(times):.2f} s")


if __name__ == "__main__":
    main()
