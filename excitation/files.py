"""``design.json`` (``"schema": "ident.design/1"``) and the controller trajectory CSV."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from ident.files.outputs import write_atomic
from ident.motion.trajectory import Multisine

from excitation.design import Design, Designer
from excitation.settings import SPACES

SCHEMA = "ident.design/1"
#: Most rows a trajectory CSV may have.
TRAJECTORY_ROWS = 10_000_000


def design_document(design: Design, extra: dict[str, Any]) -> dict[str, Any]:
    """The ``ident.design/1`` document of a design (``extra``: model and settings to record)."""
    traj = design.trajectory
    return {
        "schema": SCHEMA,
        "joints": list(traj.joint_names),
        "space": design.space,
        "base_frequency": traj.base_frequency,
        "harmonics": traj.harmonics,
        "duration": design.duration,
        "convention": "q = q0 + sum_l a_l/(w l) sin(w l t) - b_l/(w l) cos(w l t), w = 2 pi f",
        "coefficients": {name: {"q0": float(traj.q0[j]), "a": traj.a[j].tolist(), "b": traj.b[j].tolist()}
                         for j, name in enumerate(traj.joint_names)},
        "cond": design.cond,
        "criterion": design.criterion,
        "criterion_value": design.criterion_value,
        "predicted_rsd_percent": design.predicted_rsd,
        "margins": design.margins.values,
        "seeds": list(design.seeds),
        "status": design.status,
        "solve_time_s": design.solve_time,
        "starts": list(design.starts),
        "notes": list(design.notes),
        "collision_pairs": design.collision_pairs,
        **({} if design.singularity_bound is None else {"singularity_bound": design.singularity_bound}),
        **extra,
    }


def read_design(path: str | Path) -> tuple[Multisine, float]:
    """The multisine and duration of a ``design.json`` (:func:`read_design_space`).

    Raises
    ------
    ValueError
        Not an ``ident.design/1`` file, or a field is missing.
    """
    traj, duration, _ = read_design_space(path)
    return traj, duration


def read_design_space(path: str | Path) -> tuple[Multisine, float, str]:
    """The multisine, duration and space of a ``design.json``: ``"joints"`` (the multisine's
    coordinates are the actuated joints; also files without the field) or ``"platform"`` (a
    platform's coordinates, ``--space platform``).

    Raises
    ------
    ValueError
        Not an ``ident.design/1`` file, or a field is missing or unknown.
    """
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read as JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ValueError(f"{path}: not an {SCHEMA} file (written by 'ident design')")
    try:
        names = tuple(doc["joints"])
        coef = doc["coefficients"]
        traj = Multisine(names, float(doc["base_frequency"]), np.array([coef[n]["q0"] for n in names], dtype=float),
                         np.array([coef[n]["a"] for n in names], dtype=float),
                         np.array([coef[n]["b"] for n in names], dtype=float))
        space = str(doc.get("space", "joints"))
        if space not in SPACES:
            raise ValueError(f"space {space!r}")
        return traj, float(doc["duration"]), space
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: incomplete {SCHEMA} document ({exc!r})") from None


def check_trajectory_rate(duration: float, rate_hz: float) -> None:
    """Raise ``ValueError`` unless ``rate_hz`` is > 0 and gives at most :data:`TRAJECTORY_ROWS` rows."""
    if not (np.isfinite(rate_hz) and rate_hz > 0 and duration * rate_hz <= TRAJECTORY_ROWS):
        raise ValueError(f"--rate {rate_hz:g}: the trajectory CSV needs a rate > 0 Hz giving at most "
                         f"{TRAJECTORY_ROWS:.0e} rows over {duration:g} s")


def write_trajectory_csv(path: str | Path, traj: Multisine, duration: float, rate_hz: float, force: bool = False,
                         designer: Designer | None = None) -> Path:
    """``t`` and per joint ``q_``, ``dq_``, ``ddq_`` at the controller rate, atomically: the
    multisine's own coordinates, or the actuated joints of ``designer``'s robot
    (:meth:`excitation.design.Designer.samples`: for ``--space platform`` by inverse kinematics)."""
    check_trajectory_rate(duration, rate_hz)
    t = np.arange(int(round(duration * rate_hz)) + 1) / rate_hz
    q, dq, ddq = traj.evaluate(t) if designer is None else designer.samples(traj, t)
    names = traj.joint_names if designer is None else designer.robot.actuated_names
    header = ["t"] + [f"{p}_{n}" for p in ("q", "dq", "ddq") for n in names]
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    np.savetxt(buf, np.column_stack([t, q, dq, ddq]), delimiter=",", fmt="%.10g")
    return write_atomic(path, buf.getvalue(), force)
