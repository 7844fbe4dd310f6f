"""Validation of a fit on a log not used for fitting: ``ident validate``.

The log is processed with the fit's recorded settings; the base regressor is parallel-filtered
like the torques (no decimation) and the prediction ``Y_b beta`` is compared with the
measured, filtered torque. Metrics: relative error over all joints stacked,
``100 ||tau - tau_hat|| / ||tau||``, and per joint the RMS error, the relative error % and the
NRMS % (RMS error over the measured torque's range, ``100 rms / (max - min)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.base import BaseParameters
from ident.estimation.first_pass import LogSource, base_rows
from ident.estimation.result import FitResult
from ident.logs import NotStreamable
from ident.dynamics.regressor import Regressor
from ident.estimation.inputs import recorded_processing
from ident.logs.processing import LogProcessor

SCHEMA = "ident.validation/1"


@dataclass(frozen=True)
class Validation:
    """Predicted vs measured torque on a validation log."""

    log: str
    joints: tuple[str, ...]
    t: NDArray[np.float64]
    measured: NDArray[np.float64]
    predicted: NDArray[np.float64]
    notes: tuple[str, ...]

    @property
    def relative_error_percent(self) -> float:
        """``100 ||tau - tau_hat|| / ||tau||`` over all joints stacked."""
        return float(100 * np.linalg.norm(self.measured - self.predicted) / np.linalg.norm(self.measured))

    def per_joint(self) -> dict[str, dict[str, float]]:
        """RMS error, relative error % and NRMS % per joint."""
        err = self.measured - self.predicted
        out = {}
        for j, name in enumerate(self.joints):
            rms = float(np.sqrt(np.mean(err[:, j] ** 2)))
            norm = np.linalg.norm(self.measured[:, j])
            span = float(np.ptp(self.measured[:, j]))
            out[name] = {
                "rms": rms,
                "relative_error_percent": float(100 * np.linalg.norm(err[:, j]) / norm) if norm > 0 else float("nan"),
                "nrms_percent": 100 * rms / span if span > 0 else float("nan"),
            }
        return out

    def to_dict(self, fit_path: str = "") -> dict[str, Any]:
        """The ``ident.validation/1`` document."""
        return {
            "schema": SCHEMA, "fit": fit_path, "log": self.log, "samples": len(self.t),
            "relative_error_percent": self.relative_error_percent, "joints": self.per_joint(),
            "notes": list(self.notes),
        }


def _name_difference(model: tuple[str, ...], fit: tuple[str, ...], shown: int = 8) -> str:
    """Which base parameters the model and the fit do not share, for an error message."""
    only_model = [n for n in model if n not in fit]
    only_fit = [n for n in fit if n not in model]
    if not only_model and not only_fit:
        return f"the model has the fit's {len(fit)} base parameters in another order"
    def names(items: list[str]) -> str:
        return ", ".join(items[:shown]) + (f" and {len(items) - shown} more" if len(items) > shown else "") or "none"
    return (f"the model's {len(model)} base parameters differ from the fit's {len(fit)}: only in the model "
            f"{names(only_model)}; only in the fit {names(only_fit)}")


def check_base_names(base: BaseParameters, result: FitResult, action: str) -> None:
    """Raise ``ValueError`` unless the model's base parameters are the fit's (``action``: the
    command, for the message)."""
    if base.names != result.names:
        raise ValueError(f"{_name_difference(base.names, result.names)}; {action} with the model and settings the fit "
                         "was made with (--model MODEL)")


def validate(regressor: Regressor, base: BaseParameters, result: FitResult, log: LogSource) -> Validation:
    """Predict the torques of ``log`` with the fit's parameters.

    Raises
    ------
    ValueError
        The model's base parameters differ from the fit's (the model file changed).
    """
    check_base_names(base, result, "validate")
    settings = recorded_processing(result.processing)
    evaluate = base_rows(regressor, base)
    beta = result.values
    for whole in (False, True):
        processor = LogProcessor(settings, evaluate, log.path, decimate=1)  # predict every sample
        # per block only time, measured and predicted torque are kept: memory stays small
        kept: list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]] = []
        pending: list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]] = []
        try:
            for rows in processor.rows(log.blocks(whole)):
                entry = (rows.t, rows.tau, rows.yb @ beta)
                if rows.tentative:
                    pending.append(entry)
                else:
                    kept += pending + [entry]
                    pending = []
            break
        except NotStreamable:
            continue
    t, measured, predicted = (np.concatenate(part) for part in zip(*kept))
    return Validation(log.path, regressor.joint_names, t, measured, predicted, tuple(log.notes) + tuple(processor.notes))
