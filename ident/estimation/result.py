"""The result of a fit: :class:`FitResult`, its ``ident.fit/1`` JSON, and its views for Python users.

A fit (:func:`ident.estimation.fit.fit`, :func:`ident.estimation.api.fit`, ``ident fit``)
returns a frozen :class:`FitResult`: per base parameter its value, σ, σ %, nominal value, unit
and expression of the standard parameters, then the covariance, the condition number, the
residuals, the settings and what was fitted. ``to_json``/``from_json`` round-trip it through the
versioned ``ident.fit/1`` document (every report is rebuilt from the file alone).

For notebooks and scripts: :meth:`FitResult.summary` (the parameter table of ``ident fit`` and
``ident report``, :mod:`ident.reports.parameter_table`: the one import of this module from a
later stage, made when called), :meth:`FitResult.to_frame` (a pandas DataFrame),
:meth:`FitResult._repr_html_` and :meth:`FitResult.predict` (torques ``Y_b(q, dq, ddq) β``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ident.estimation.inputs import recorded_processing, setup_from_fit
from ident.files.outputs import json_text

if TYPE_CHECKING:
    import pandas

    from ident.estimation.inputs import ModelSetup

SCHEMA = "ident.fit/1"


@dataclass(frozen=True)
class Parameter:
    """One identified base parameter."""

    name: str
    value: float
    std: float
    rsd_percent: float
    nominal: float
    unit: str
    expression: str


@dataclass(frozen=True)
class StandardParameter:
    """One standard parameter of a physically consistent fit (``standard_parameters`` in fit.json)."""

    name: str
    value: float
    nominal: float
    unit: str


@dataclass(frozen=True)
class FitResult:
    """Frozen result of a fit (see :func:`fit`); ``to_json``/``from_json`` round-trip it."""

    parameters: tuple[Parameter, ...]
    covariance: NDArray[np.float64]
    cond: float
    samples: int
    estimator: str
    joints: tuple[str, ...]
    residual_rms: dict[str, float]
    relative_error_percent: float
    relative_error_unfiltered_percent: float
    weights: dict[str, float]
    processing: dict[str, Any]
    model: dict[str, Any]
    logs: tuple[dict[str, Any], ...]
    success: bool = True
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    standard_parameters: tuple[StandardParameter, ...] = ()
    physical: dict[str, Any] | None = None
    uncertainty: dict[str, Any] = field(default_factory=lambda: {"method": "classical"})
    robust: dict[str, Any] = field(default_factory=dict)
    compute: dict[str, Any] = field(default_factory=lambda: {"engine": "serial"})
    cond_unweighted: float | None = None
    #: The model the fit was made with, when the fit that made it had it at hand (:func:`ident.estimation.api.fit`);
    #: not part of the document (:meth:`predict` rebuilds the model from ``model`` without it).
    setup: ModelSetup | None = field(default=None, compare=False, repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        """Base parameter names."""
        return tuple(p.name for p in self.parameters)

    @property
    def values(self) -> NDArray[np.float64]:
        """Identified values."""
        return np.array([p.value for p in self.parameters])

    @property
    def std(self) -> NDArray[np.float64]:
        """Standard deviations."""
        return np.array([p.std for p in self.parameters])

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.fit/1`` document."""
        return {
            "schema": SCHEMA,
            "success": self.success,
            "message": self.message,
            "estimator": self.estimator,
            "cond": self.cond,
            **({"cond_unweighted": self.cond_unweighted} if self.cond_unweighted is not None else {}),
            "samples": self.samples,
            "joints": list(self.joints),
            "residual_rms": self.residual_rms,
            "relative_error_percent": self.relative_error_percent,
            "relative_error_unfiltered_percent": self.relative_error_unfiltered_percent,
            "weights": self.weights,
            "parameters": [
                {"name": p.name, "value": p.value, "std": p.std, "rsd_percent": p.rsd_percent,
                 "nominal": p.nominal, "unit": p.unit, "expression": p.expression}
                for p in self.parameters
            ],
            "covariance": self.covariance.tolist(),
            "uncertainty": self.uncertainty,
            **({"robust": self.robust} if self.robust else {}),
            "compute": self.compute,
            "processing": self.processing,
            "model": self.model,
            "logs": list(self.logs),
            **({"extra": self.extra} if self.extra else {}),
            **({"standard_parameters": [dataclasses.asdict(p) for p in self.standard_parameters],
                "physical": self.physical} if self.physical is not None else {}),
        }

    def to_json(self) -> str:
        """``ident.fit/1`` JSON text (non-finite numbers as ``null``)."""
        return json_text(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> FitResult:
        """Rebuild a result from ``ident.fit/1`` JSON text (:meth:`to_json`, a ``fit.json``; see :meth:`from_dict`).

        Raises
        ------
        ValueError
            Not JSON, or not a valid ``ident.fit/1`` document (the message names the field).
        """
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"not JSON ({exc.msg} at line {exc.lineno}, column {exc.colno}); "
                             "give a file written by 'ident fit --out'") from None
        return cls.from_dict(doc)

    def with_model(self, model: dict[str, Any]) -> FitResult:
        """The same result recording ``model`` (e.g. with paths relative to where it is written)."""
        return dataclasses.replace(self, model=dict(model))

    def summary(self, fmt: str = "text") -> str:
        """The parameter table of ``ident fit`` and ``ident report`` (parameter, nominal, identified
        value, unit, σ %; condition number, samples, residuals; numbered notes), rendered as
        ``text``, ``md``, ``csv``, ``tex`` or ``html`` (:mod:`ident.reports.parameter_table`).

        Raises
        ------
        ValueError
            An unknown format.
        """
        from ident.reports.parameter_table import summarize

        return summarize(self).render(fmt)

    def _repr_html_(self) -> str:
        """The parameter table as HTML (Jupyter shows it for a result at the end of a cell)."""
        return self.summary("html")

    def to_frame(self) -> pandas.DataFrame:
        """One row per base parameter, indexed by its name: ``value``, ``std`` (σ), ``rsd_percent``
        (σ %), ``nominal``, ``unit`` and ``expression`` (of the standard parameters)."""
        import pandas

        frame = pandas.DataFrame(
            {"value": [p.value for p in self.parameters], "std": [p.std for p in self.parameters],
             "rsd_percent": [p.rsd_percent for p in self.parameters], "nominal": [p.nominal for p in self.parameters],
             "unit": [p.unit for p in self.parameters], "expression": [p.expression for p in self.parameters]},
            index=pandas.Index(list(self.names), name="parameter"))
        return frame

    def predict(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike, model: ModelSetup | None = None) -> NDArray[np.float64]:
        """Joint torques of the identified base parameters, ``Y_b(q, dq, ddq) β``, ``(samples, joints)``
        (one sample: ``(joints,)``), in SI units.

        Parameters
        ----------
        q, dq, ddq
            Positions, velocities and accelerations of the actuated joints, ``(samples, joints)`` or ``(joints,)``.
        model
            The model (:func:`ident.estimation.inputs.setup_model`); default: the fit's own
            (:attr:`setup`), else rebuilt from the recorded ``model`` (its path as recorded).

        Raises
        ------
        ValueError
            Arrays of the wrong shape, or a model whose base parameters are not the fit's.
        ident.errors.ModelError
            The recorded model file is not found.
        """
        setup = model or self.setup or setup_from_fit(self.model, Path.cwd() / "fit.json")
        if tuple(setup.base.names) != self.names:
            raise ValueError(f"the model's base parameters {tuple(setup.base.names)[:3]}... are not the fit's "
                             f"{self.names[:3]}...; give the model the fit was made with")
        arrays = [np.asarray(a, dtype=float) for a in (q, dq, ddq)]
        single = arrays[0].ndim == 1
        arrays = [np.atleast_2d(a) for a in arrays]
        dof = setup.regressor.dof
        if any(a.ndim != 2 or a.shape != arrays[0].shape or a.shape[1] != dof for a in arrays):
            raise ValueError(f"q, dq, ddq: expected arrays of equal shape (samples, {dof}) or ({dof},), got "
                             f"{', '.join(str(a.shape) for a in arrays)}")
        tau = np.empty(arrays[0].shape)
        for sl, y in setup.regressor.chunks(*arrays):  # closed chains: continued from chunk to chunk
            tau[sl] = setup.base.reduce(y) @ self.values
        return tau[0] if single else tau

    @classmethod
    def from_dict(cls, doc: Any) -> FitResult:
        """Rebuild a result from an ``ident.fit/1`` document (``null`` numbers read as NaN,
        a ``null`` σ % as infinite). The numbers a fit always writes finite (identified and
        nominal values, the sample count) must be finite, and the
        ``processing`` settings valid (:func:`ident.estimation.inputs.recorded_processing`): what reads
        them (validate, torque, size, report, export) would otherwise give NaN torques or metrics.

        Raises
        ------
        ValueError
            Not an ``ident.fit/1`` document, or a field is missing or malformed (the message
            names the field, e.g. ``parameters[3].value``).
        """
        if not isinstance(doc, dict):
            raise ValueError(f"expected an {SCHEMA} document (a JSON object), got a JSON {_json_kind(doc)}; "
                             "give a file written by 'ident fit --out'")
        if doc.get("schema") != SCHEMA:
            raise ValueError(f"schema is {doc.get('schema')!r}; expected {SCHEMA!r} (a file written by 'ident fit')")
        rd = _Reader(doc)
        params = []
        for i, raw in enumerate(rd.get("parameters", list)):
            p = _Reader(raw, f"parameters[{i}]")
            rsd = p.number("rsd_percent", null=float("inf"))
            params.append(Parameter(p.get("name", str), p.number("value", finite=True), p.number("std"), rsd,
                                    p.number("nominal", finite=True), p.get("unit", str), p.get("expression", str)))
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise ValueError(f"parameters: names repeat ({sorted({n for n in names if names.count(n) > 1})})")
        covariance = rd.matrix("covariance", len(params))
        physical = _physical_record(rd.get("physical", dict)) if "physical" in doc else None
        uncertainty = rd.get("uncertainty", dict) if "uncertainty" in doc else {"method": "classical"}  # older files
        if not isinstance(uncertainty.get("method"), str):
            raise ValueError("uncertainty.method: expected a string such as 'hac'")
        standard = []
        for i, raw in enumerate(rd.get("standard_parameters", list) if physical is not None else []):
            p = _Reader(raw, f"standard_parameters[{i}]")
            standard.append(StandardParameter(p.get("name", str), p.number("value", finite=True), p.number("nominal", finite=True),
                                              p.get("unit", str)))
        standard_names = [p.name for p in standard]
        if len(set(standard_names)) != len(standard_names):
            raise ValueError(f"standard_parameters: names repeat "
                             f"({sorted({n for n in standard_names if standard_names.count(n) > 1})})")
        processing = rd.get("processing", dict)
        try:
            recorded_processing(processing)
        except ValueError as exc:
            raise ValueError(f"processing: {exc}") from None
        return cls(
            tuple(params), covariance, rd.number("cond"), int(rd.number("samples", finite=True)),
            rd.get("estimator", str),
            tuple(rd.get("joints", list)), rd.numbers("residual_rms"), rd.number("relative_error_percent"),
            rd.number("relative_error_unfiltered_percent") if "relative_error_unfiltered_percent" in doc else float("nan"),
            rd.numbers("weights"), processing, rd.get("model", dict), tuple(rd.get("logs", list)),
            rd.get("success", bool), rd.get("message", str), dict(doc.get("extra") or {}), tuple(standard), physical,
            uncertainty=dict(uncertainty), robust=rd.get("robust", dict) if "robust" in doc else {},
            compute=rd.get("compute", dict) if "compute" in doc else {"engine": "serial"},  # older files: serial
            cond_unweighted=rd.number("cond_unweighted") if "cond_unweighted" in doc else None,  # older files: not recorded
        )


def _physical_record(raw: dict[str, Any]) -> dict[str, Any]:
    """The ``physical`` record of a fit.json, its fields checked (:mod:`ident.estimation.physical`)."""
    rd = _Reader(raw, "physical")
    for key in ("solver", "status", "prior", "reference_estimator"):
        rd.get(key, str)
    for key in ("prior_weight", "residual_increase_percent"):
        rd.number(key)
    if not all(isinstance(c, str) for c in rd.get("active_constraints", list)):
        raise ValueError("physical.active_constraints: expected a JSON array of strings")
    return {**raw, "min_pseudo_inertia_eigenvalue": rd.numbers("min_pseudo_inertia_eigenvalue")}


class _Reader:
    """Typed reads of one object of a JSON document; errors name the field."""

    def __init__(self, data: Any, where: str = "") -> None:
        if not isinstance(data, dict):
            raise ValueError(f"{where or 'document'}: expected a JSON object, got a JSON {_json_kind(data)}")
        self.data, self.where = data, where

    def _path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, kind: type) -> Any:
        """A field of JSON type ``kind`` (``str``, ``bool``, ``list``, ``dict``)."""
        if key not in self.data:
            raise ValueError(f"{self._path(key)}: missing; the file is not a complete {SCHEMA} document")
        value = self.data[key]
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise ValueError(f"{self._path(key)}: expected a JSON {_json_kind(kind())}, got {_json_kind(value)}")
        return value

    def number(self, key: str, null: float = float("nan"), finite: bool = False) -> float:
        """A number; ``null`` reads as ``null`` (NaN by default); with ``finite``, ``null`` and non-finite numbers are refused."""
        if key not in self.data:
            raise ValueError(f"{self._path(key)}: missing; the file is not a complete {SCHEMA} document")
        value = _to_float(self.data[key], self._path(key), null)
        if finite and not np.isfinite(value):
            raise ValueError(f"{self._path(key)}: {'null' if self.data[key] is None else value} where 'ident fit' writes "
                             "a finite number; the file was edited or damaged: fit again (ident fit --out)")
        return value

    def numbers(self, key: str) -> dict[str, float]:
        """An object of numbers, e.g. ``{"A1": 0.3}``."""
        return {str(k): _to_float(v, f"{self._path(key)}.{k}") for k, v in self.get(key, dict).items()}

    def matrix(self, key: str, n: int) -> NDArray[np.float64]:
        """An ``n x n`` list of lists of numbers."""
        rows = self.get(key, list)
        if len(rows) != n or not all(isinstance(r, list) and len(r) == n for r in rows):
            raise ValueError(f"{self._path(key)}: expected {n} rows of {n} numbers (one per parameter)")
        return np.array([[_to_float(v, f"{self._path(key)}[{i}][{j}]") for j, v in enumerate(r)]
                         for i, r in enumerate(rows)], dtype=float).reshape(n, n)


def _to_float(value: Any, where: str, null: float = float("nan")) -> float:
    if value is None:
        return null
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: expected a number, got {_json_kind(value)} {str(value)[:40]!r}")
    return float(value)


def _json_kind(value: Any) -> str:
    names = {dict: "object", list: "array", str: "string", bool: "boolean", int: "number", float: "number"}
    return "null" if value is None else names.get(type(value), type(value).__name__)


