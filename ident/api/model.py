"""``ident model`` and ``ident report`` as functions: a model's summary, a fit's parameter table."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ident.defaults import FORMATS, RTOL
from ident.dynamics.describe import describe_model
from ident.estimation.inputs import setup_model
from ident.files.command_outputs import check_command_outputs, write_output
from ident.files.outputs import json_text
from ident.models.model_file import model_inputs
from ident.models.terms import parse_friction
from ident.reports.parameter_table import summarize
from ident.reports.tables import Shown, model_tables
from ident.use.fit_file import read_fit


@dataclass(frozen=True)
class ModelSummary:
    """What ``ident model`` shows: the ``ident.model/1`` document of a model."""

    document: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.model/1`` document (joints, loops, standard and base parameters, settings)."""
        return self.document

    def to_json(self) -> str:
        """The document as ``ident model --json`` prints it."""
        return json_text(self.document)

    def tables(self) -> list[Shown]:
        """The tables ``ident model`` prints (:func:`ident.reports.tables.model_tables`)."""
        return model_tables(self.document)


def model(path: str | Path, friction: str | list[str] | None = None, rotor_inertia: bool | None = None,
          samples: int | None = None, seed: int = 0, rtol: float = RTOL, *, out: str | Path | None = None,
          force: bool = False) -> ModelSummary:
    """Joints, standard parameters and base parameters of a model with their regrouping (``ident model``).

    Parameters
    ----------
    path
        YAML model file or URDF.
    friction
        Friction terms at every actuated joint: ``'none'``, a comma list or a list of
        :data:`ident.defaults.FRICTION_TERMS`; ``None``: the model file's choice.
    rotor_inertia
        Model a rotor inertia per actuated joint (``None``: the model file's choice).
    samples, seed, rtol
        Random states of the rank decision (default: 4 per parameter, at least 100), their
        seed, and the relative rank tolerance.
    out, force
        Also write the ``ident.model/1`` document to ``out``; replace it only with ``force``.

    Raises
    ------
    ModelError, IdentifiabilityError, ValueError
        A model file that cannot be used, bad settings, or an output that breaks the rules of
        :mod:`ident.files.outputs` (``OutputExistsError``, an ``OSError``, for an existing one).
    """
    check_command_outputs([out], model_inputs(path), force)
    setup = setup_model(path, parse_friction(friction), rotor_inertia, samples, seed, rtol)
    settings = {"samples": samples or max(100, 4 * len(setup.regressor.names)), "seed": seed, "rtol": rtol}
    summary = ModelSummary(describe_model(setup.robot, setup.regressor, setup.base, settings))
    if out is not None:
        write_output(out, summary.to_json(), force)
    return summary


def report(fit: str | Path, format: str = "text", *, out: str | Path | None = None,  # noqa: A002 - the option's name
           force: bool = False) -> str:
    """A fit's parameter table from its ``ident.fit/1`` file alone (``ident report``).

    Parameters
    ----------
    fit
        The file ``ident fit --out`` wrote.
    format
        ``text``, ``md``, ``csv``, ``tex`` or ``html``.
    out, force
        Also write the table to ``out``; replace it only with ``force``.

    Returns
    -------
    str
        The table, as ``ident report`` prints it.

    Raises
    ------
    ValueError
        An unknown format, a fit file that cannot be read, or an output that breaks the rules.
    """
    check_command_outputs([out], [fit], force)
    if format not in FORMATS:
        raise ValueError(f"--format {format!r}: choose one of {', '.join(FORMATS)}")
    text = summarize(read_fit(fit)).render(format)
    if out is not None:
        write_output(out, text, force)
    return text
