"""Controller files (``ident fit --controller``): read one, and write the one of ``ident simulate --closed-loop``.

The format is documented in ``docs/files/controller.md``; the closed-loop estimators that use it
in :mod:`ident.estimation.closed_loop`. A ``design.json`` reference is read here (it is a file of
the design package, above the estimation package), a CSV reference by the fit with the model's
joints (:func:`ident.estimation.controller.closed_loop_model`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from excitation.files import read_design
from ident.errors import ModelError
from ident.estimation.controller import SCHEMA, ControllerSpec
from ident.files.command_outputs import write_output
from ident.files.typed_yaml import read_yaml, to_number
from ident.logs.csv_reader import write_columns_csv
from ident.motion.simulate import Controller, Reference


def load_controller(path: str | Path | None) -> ControllerSpec | None:
    """The controller file at ``path`` (``None``: none).

    Raises
    ------
    ValueError
        Not a controller file, a missing or bad field, an unreadable reference (one line).
    """
    if path is None:
        return None
    file = str(path)
    try:
        doc = read_yaml(file)
    except ModelError as exc:
        raise ValueError(str(exc)) from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ValueError(f"{file}: not an {SCHEMA} file (docs/files/controller.md; 'ident simulate --closed-loop' writes one)")
    joints = doc.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise ValueError(f"{file}: joints: give each actuated joint's gains, e.g. 'A1: {{kp: 4000, kd: 90}}'")
    gains: dict[str, tuple[float, float]] = {}
    try:
        for name, values in joints.items():
            if not isinstance(values, dict) or set(values) != {"kp", "kd"}:
                raise ValueError(f"{file}: joints.{name}: give exactly kp and kd")
            gains[str(name)] = (to_number(values["kp"], file, f"joints.{name}.kp", "SI units"),
                                to_number(values["kd"], file, f"joints.{name}.kd", "SI units"))
        rate = doc.get("simulation_rate")
        rate = None if rate is None else to_number(rate, file, "simulation_rate", "Hz")
    except ModelError as exc:
        raise ValueError(str(exc)) from None
    reference = doc.get("reference")
    if not isinstance(reference, str) or not reference:
        raise ValueError(f"{file}: reference: give the reference trajectory's file, a design.json or a CSV of positions")
    where = Path(reference) if Path(reference).is_absolute() else Path(file).parent / reference
    if not where.is_file():
        raise ValueError(f"{file}: reference {reference}: no such file (paths are relative to the controller file)")
    design = read_design(where)[0] if where.suffix.lower() == ".json" else None
    return ControllerSpec(file, str(doc.get("law", "pd_feedforward")), gains, str(doc.get("feedforward", "full")),
                          str(where), design, rate, str(doc.get("start", "wls")))


def controller_document(controller: Controller, joints: tuple[str, ...], feedforward: str, reference: str) -> dict[str, Any]:
    """The controller file of ``ident simulate --closed-loop``'s controller (``reference`` relative to it)."""
    return {"schema": SCHEMA, "law": "pd_feedforward", "feedforward": feedforward, "reference": reference,
            "joints": {n: {"kp": float(controller.kp[j]), "kd": float(controller.kd[j])} for j, n in enumerate(joints)}}


def controller_paths(log: str | Path) -> tuple[Path, Path]:
    """Where ``ident simulate --closed-loop`` writes the controller file and its reference beside ``log``."""
    log = Path(log)
    return log.with_name(log.stem + ".controller.yaml"), log.with_name(log.stem + ".reference.csv")


def write_controller(log: str | Path, controller: Controller, joints: tuple[str, ...], feedforward: str,
                     reference: Reference, t: np.ndarray, force: bool) -> Path:
    """Write the controller file beside ``log`` and the reference it ran (``t``, ``q_<joint>``,
    ``dq_<joint>``, ``ddq_<joint>`` at the log's samples, read back through a cubic spline of the positions)."""
    path, csv = controller_paths(log)
    q, dq, ddq = reference(t)
    columns: dict[str, Any] = {"t": t}
    for kind, values in (("q", q), ("dq", dq), ("ddq", ddq)):
        columns |= {f"{kind}_{n}": values[:, j] for j, n in enumerate(joints)}
    write_columns_csv(csv, columns)
    text = yaml.safe_dump(controller_document(controller, joints, feedforward, csv.name), sort_keys=False)
    return write_output(path, "# ident simulate --closed-loop: the controller of " + Path(log).name + "\n" + text, force)
