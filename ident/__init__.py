"""ident: system identification of robot dynamics.

The model is linear in its parameters, ``tau = Y(q, dq, ddq) @ p``. This package loads robot
models (:func:`load_model`), derives their regressor with named columns
(:func:`build_regressor`) and reduces it to base parameters (:func:`base_parameters`).

Every command of the ``ident`` CLI is one function here, with the command's options as keywords
and a result the command prints: :func:`model`, :func:`design`, :func:`simulate`,
:func:`validate`, :func:`torque`, :func:`size`, :func:`export`, :func:`report`,
:func:`camera_frame` (``ident frame``) and :func:`fit_fleet` (``ident fleet``); ``ident.frame``
and ``ident.fleet`` are the packages of those stages.

The names below are imported on first use, so that importing a light submodule
(``ident.defaults``, ``ident.errors``) does not load numpy, scipy or casadi.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Public name -> submodule defining it.
_EXPORTS = {
    "BaseParameters": ".dynamics.base",
    "base_parameters": ".dynamics.base",
    "IdentWarning": ".errors",
    "IdentifiabilityError": ".errors",
    "ModelError": ".errors",
    "Robot": ".models.robot",
    "load_model": ".models.model_file",
    "Regressor": ".dynamics.regressor",
    "build_regressor": ".dynamics.regressor",
    # the commands (cli.py is these functions plus printing)
    "fit": ".estimation.api",
    "FitResult": ".estimation.result",
    "model": ".api.model",
    "ModelSummary": ".api.model",
    "report": ".api.model",
    "read_fit": ".use.fit_file",
    "design": "excitation.command",
    "DesignRun": "excitation.command",
    "simulate": ".api.motion",
    "SimulationRun": ".api.motion",
    "torque": ".api.motion",
    "TorqueRun": ".api.motion",
    "size": ".api.motion",
    "SizingRun": ".api.motion",
    "validate": ".api.use",
    "ValidationRun": ".api.use",
    "export": ".api.use",
    "ExportRun": ".api.use",
    "camera_frame": ".frame.command",
    "FrameRun": ".frame.command",
    "FrameDesignRun": ".frame.command",
    "fit_fleet": ".fleet.command",
    "plan_fleet": ".fleet.command",
    "FleetReport": ".fleet.command",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    raise AttributeError(f"module 'ident' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
