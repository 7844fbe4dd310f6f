#!/usr/bin/env python3
"""Simulate a fleet of robots of one type for ``ident fleet``: logs and a manifest.

Every robot is the model (a serial one, e.g. ``pick_and_place_2dof``) with each standard
parameter drawn around its nominal value
(``× (1 + spread · N(0, 1))``, seeded), moving along its own random multisine within the
limits, with 1 % torque noise and encoder quantisation (open loop: the torques are the model's
inverse dynamics with the robot's parameters). Faults raise one friction coefficient of a
robot by a factor: on every date, or, with several dates, from the second date on (wear).
Writes the manifest (CSV, paths relative to it), beside it ``logs/<robot>_<date>.csv`` and
``truth.json`` (each robot's standard parameters and its faults).

Usage::

    python datasets/simulate_fleet.py datasets/pick_and_place_2dof/model.yaml build/fleet/manifest.csv [--robots 12] [--dates 2]
    ident fleet build/fleet/manifest.csv --out build/fleet/out
"""

from __future__ import annotations

import argparse
import csv
import datetime
import io
import os
import sys
from collections.abc import Mapping
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ident.logs import write_joint_csv  # noqa: E402
from ident.models.model_file import load_model  # noqa: E402
from ident.files.outputs import json_text, write_atomic  # noqa: E402
from ident.dynamics.regressor import build_regressor  # noqa: E402
from ident.motion.simulate import Noise, simulate  # noqa: E402
from ident.motion.trajectory import Multisine  # noqa: E402

#: Two robots with one friction coefficient raised by 50 %: robot index -> (parameter, factor).
FAULTS = {3: ("Fv2", 1.5), 8: ("Fc1", 1.5)}
FIRST_DATE = datetime.date(2024, 1, 15)


def simulate_fleet(model: str | Path, manifest: str | Path, robots: int = 12, dates: int = 1, seed: int = 0,
                   spread: float = 0.05, faults: Mapping[int, tuple[str, float]] = FAULTS, duration: float = 20.0,
                   rate: float = 500.0) -> Path:
    """Write a simulated fleet's manifest and, beside it, its logs; returns the manifest's path.

    Parameters
    ----------
    model
        The robot type's model file (nominal parameters).
    manifest
        The manifest to write (its folder is created).
    robots, dates
        Fleet size and fits per robot (dates 90 days apart).
    seed
        Seed of every random choice (parameters, trajectories, noise).
    spread
        Relative standard deviation of each standard parameter around its nominal value.
    faults
        Robot index to (standard parameter, factor).
    duration, rate
        Length (s) and sample rate (Hz) of each log.
    """
    out = Path(manifest).parent
    robot = load_model(model)
    reg = build_regressor(robot)
    rng = np.random.default_rng(seed)
    index = {name: k for k, name in enumerate(reg.names)}
    noise = Noise(encoder_counts=2**18, torque_relative=0.01)
    rows, truth = [], {}
    for r in range(robots):
        name = f"pp{r + 1:02d}"
        params = reg.nominal * (1 + spread * rng.standard_normal(len(reg.nominal)))
        truth[name] = {"parameters": dict(zip(reg.names, params.tolist())), "faults": {}}
        for d in range(dates):
            date = (FIRST_DATE + datetime.timedelta(days=90 * d)).isoformat()
            p = params.copy()
            if r in faults and (dates == 1 or d > 0):
                parameter, factor = faults[r]
                p[index[parameter]] *= factor
                truth[name]["faults"][date] = {parameter: factor}
            traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, rng)
            t, q, dq, tau = simulate(reg, p, traj.evaluate, duration, rate, rng, noise)
            log = out / "logs" / f"{name}_{date}.csv"
            write_joint_csv(log, t, robot.actuated_names, q, dq, tau)
            rows.append([name, os.path.relpath(model, out), f"logs/{log.name}", date,
                         "simulated" + (" (fault)" if date in truth[name]["faults"] else "")])
    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerows([["robot", "model", "logs", "date", "label"], *rows])
    write_atomic(out / "truth.json", json_text(truth), force=True)
    return write_atomic(manifest, text.getvalue(), force=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, help="model file of the robot type")
    parser.add_argument("manifest", type=Path, help="manifest to write (the logs go beside it)")
    parser.add_argument("--robots", type=int, default=12)
    parser.add_argument("--dates", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    manifest = simulate_fleet(args.model, args.manifest, args.robots, args.dates, args.seed)
    print(f"wrote {manifest}: {args.robots} robots × {args.dates} dates; faults {FAULTS}")


if __name__ == "__main__":
    main()
