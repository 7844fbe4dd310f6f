"""``ident.fit``: the fit of ``ident fit`` as a Python function.

>>> import ident
>>> result = ident.fit("datasets/pick_and_place_2dof/model.yaml", ["run.mcap"], estimator="wls")  # doctest: +SKIP
>>> print(result.summary())            # the table ``ident fit`` prints  # doctest: +SKIP
>>> result.to_frame()                  # a pandas DataFrame, one row per base parameter  # doctest: +SKIP
>>> tau = result.predict(q, dq, ddq)   # torques of the identified parameters  # doctest: +SKIP

The options are those of ``ident fit`` under their command-line names
(:func:`ident.estimation.options.fit_options`): ``cutoff=5.0``, ``min_speed=0``,
``fraction="0:0.6"``, ``friction={"viscous", "coulomb"}``, ``block_length=1.0``, ...; the same
logs and options give the same ``fit.json`` values as the command.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ident import defaults
from ident.estimation import options as fitting
from ident.estimation.first_pass import LogData, Progress
from ident.estimation.inputs import ModelSetup, setup_model, setup_robot
from ident.estimation.result import FitResult
from ident.estimation.run import fit_files
from ident.models.robot import Robot


def fit(model: str | Path | Robot | ModelSetup, logs: str | Path | LogData | Sequence[str | Path | LogData],
        estimator: str = "ols", uncertainty: str = defaults.UNCERTAINTY, *, workers: int | None = None,
        scheduler: str | None = None, progress: Progress | None = None, **options: Any) -> FitResult:
    """Identify the base parameters of ``model`` from ``logs``, as ``ident fit`` does.

    Parameters
    ----------
    model
        A model file (YAML or URDF), a loaded model (:func:`ident.load_model`) or one with its
        regressor and base parameters built (:func:`ident.estimation.inputs.setup_model`); a
        loaded model keeps its own drive terms (``friction`` and ``rotor_inertia`` are options of
        loading it).
    logs
        Log files (MCAP or CSV), or logs in memory (:class:`ident.estimation.first_pass.LogData`:
        model joint order, torques in SI), fitted together.
    estimator
        A registered estimator (:mod:`ident.estimation.estimators`): ``"ols"``, ``"wls"``,
        ``"physical"``, ``"irls"``, ...
    uncertainty
        How σ are computed (:mod:`ident.estimation.covariances`): ``"classical"``, ``"hac"`` or
        ``"bootstrap"``.
    workers, scheduler
        Fit log files on a local Dask cluster of this many processes, or on the cluster of this
        scheduler (same result up to round-off).
    progress
        ``progress(fraction, message)`` as the logs are fitted.
    **options
        Any other option of ``ident fit`` by its name (:func:`ident.estimation.options.fit_options`).

    Returns
    -------
    FitResult
        With :meth:`~ident.estimation.result.FitResult.summary`,
        :meth:`~ident.estimation.result.FitResult.to_frame`,
        :meth:`~ident.estimation.result.FitResult.predict`; ``to_json`` gives ``fit.json``.

    Raises
    ------
    TypeError
        An option ``ident fit`` does not have.
    ValueError, OSError
        Bad logs or options (one-line messages), logs in memory or a loaded model with
        ``workers``/``scheduler``, drive-term options with a loaded model.
    ident.errors.IdentifiabilityError
        The logs do not excite every base parameter.
    """
    chosen = fitting.fit_options(estimator=estimator, uncertainty=uncertainty, **options)
    items = [logs] if isinstance(logs, (str, Path, LogData)) else list(logs)
    if not items:
        raise ValueError("no logs: give at least one log file or LogData")
    in_memory = [isinstance(log, LogData) for log in items]
    loaded = isinstance(model, (Robot, ModelSetup))
    if loaded and (chosen.friction is not None or chosen.rotor_inertia is not None):
        raise ValueError("friction, rotor_inertia: a loaded model has its drive terms; give them when loading it "
                         "(ident.load_model(path, friction, rotor_inertia)) or give the model file")
    if any(in_memory) or loaded:
        if workers is not None or scheduler is not None:
            raise ValueError("workers/scheduler: Dask workers read log files with a model file; give paths for both")
        if isinstance(model, Robot):
            setup = setup_robot(model)
        else:
            setup = model if isinstance(model, ModelSetup) else setup_model(model, chosen.friction, chosen.rotor_inertia)
        files = iter(fitting.open_logs(setup, [log for log in items if not isinstance(log, LogData)], chosen))
        sources = [log if memory else next(files) for log, memory in zip(items, in_memory)]
        return fitting.fit_logs(setup, sources, chosen, progress)  # with the model fitted (Stribeck speeds chosen)
    return fit_files(model, items, chosen, workers=workers, scheduler=scheduler, progress=progress)
