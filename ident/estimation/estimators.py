"""The estimators of ``ident fit --estimator``: one registry entry each.

The fit engine (:func:`ident.estimation.engine.second_stage`) runs every estimator in the same
three steps after the first pass has merged the logs' per-joint QR factors:

1. **start**: the least-squares solve of the merged factors, ``"ols"`` or ``"wls"``
   (:func:`ident.estimation.least_squares.solve`);
2. **refine** (optional): ``refine(acc, start, passes) -> Refined``, a new estimate and the row
   weights the covariance then uses; an entry with ``rows_again`` visits the used rows again
   through ``passes`` (:class:`ident.estimation.passes.LogPasses`: in this process, or per log
   on Dask workers);
3. **finish** (optional): ``finish(problem, estimate, settings) -> Finished``, after the
   covariance (whose σ stay those of the estimate it is given), e.g. the physically consistent
   SDP (:mod:`ident.estimation.physical`).

``settings(robot, prior_weight)`` gives a finish step its options from the model (e.g. the
bounds of the model file); ``prior`` says whether the entry takes ``--prior-weight``.

A ``closed_loop`` entry (IDIM-IV, DIDIM: :mod:`ident.estimation.closed_loop`) needs the
controller of the logs (``--controller``, :mod:`ident.estimation.controller`): its settings hook
is ``settings(setup, controller)`` and its refine step is given the fit's problem and those
settings too, ``refine(acc, start, passes, problem, settings)``, to simulate the closed loop.
``uncertainties`` names the σ methods an entry's covariance supports (empty: all of them).

Adding an estimator is one :class:`Estimator` given to :func:`register` (or one more entry of
:data:`ESTIMATORS`): the command line lists it, :class:`ident.estimation.options.FitOptions`
accepts it, the serial and the Dask fit run it.

Entries name their implementations as ``"module:function"`` strings (or give callables),
imported on first use: this module imports only the standard library, so that ``ident --help``
lists the estimators without loading numpy.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

#: A step of an estimator: a callable, or ``"module:function"`` imported on first use.
Hook = Callable[..., Any] | str


@dataclass(frozen=True)
class Estimator:
    """One estimator of the registry (module docstring).

    Parameters
    ----------
    name
        ``--estimator`` value and ``fit.json``'s ``estimator``.
    help
        What it does, for ``ident fit --help`` (empty: the name alone).
    start
        ``"ols"`` or ``"wls"``: the first solve of the merged factors.
    rows_again
        Whether ``refine`` visits the used rows again.
    refine, finish, settings
        The optional steps (module docstring).
    prior
        Whether it takes ``--prior-weight``.
    stage
        Progress message while it refines or finishes.
    closed_loop
        Whether it needs ``--controller`` (module docstring).
    uncertainties
        The ``--uncertainty`` methods it supports (empty: all).
    """

    name: str
    help: str = ""
    start: str = "ols"
    rows_again: bool = False
    refine: Hook | None = None
    finish: Hook | None = None
    settings: Hook | None = None
    prior: bool = False
    stage: str = ""
    closed_loop: bool = False
    uncertainties: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.start not in ("ols", "wls"):
            raise ValueError(f"estimator {self.name!r}: start {self.start!r}: choose 'ols' or 'wls'")
        if self.rows_again and self.refine is None:
            raise ValueError(f"estimator {self.name!r}: rows_again needs a refine step")

    def step(self, which: str) -> Callable[..., Any] | None:
        """The ``"refine"``, ``"finish"`` or ``"settings"`` step, imported if named by a string."""
        hook = getattr(self, which)
        if isinstance(hook, str):
            module, _, attr = hook.partition(":")
            return getattr(importlib.import_module(module), attr)
        return hook


@dataclass(frozen=True)
class Refined:
    """What a refine step returns.

    Attributes
    ----------
    estimate
        The new :class:`ident.estimation.least_squares.Estimate` (its ``r_inv``: of the rows
        weighted by ``weights``).
    weights
        Its row weights (:class:`ident.estimation.uncertainty.RowWeights`, fixed for the covariance).
    details
        Recorded as ``fit.json``'s ``robust`` (empty: not recorded).
    passes
        The rows of its estimating equation as the σ methods should visit them
        (:class:`ident.estimation.passes.LogPasses`; ``None``: the fit's rows), e.g. the closed-loop
        estimators' rows with the simulated rows as instruments or regressors.
    equation
        How the estimate solves those rows (:class:`ident.estimation.uncertainty.Equation`; ``None``:
        least squares).
    """

    estimate: Any
    weights: Any
    details: dict[str, Any] = field(default_factory=dict)
    passes: Any = None
    equation: Any = None


@dataclass(frozen=True)
class Finished:
    """What a finish step returns.

    Attributes
    ----------
    estimate
        The final :class:`ident.estimation.least_squares.Estimate`.
    standard
        Standard parameters it records (:class:`ident.estimation.result.StandardParameter`).
    physical
        ``fit.json``'s ``physical`` record (``None``: not recorded).
    """

    estimate: Any
    standard: tuple[Any, ...] = ()
    physical: dict[str, Any] | None = None


#: The registry, in the order ``ident fit --help`` lists them.
ESTIMATORS: dict[str, Estimator] = {e.name: e for e in (
    Estimator("ols"),
    Estimator("wls", "per-joint weights from residual variances", start="wls"),
    Estimator("physical", "physically consistent standard parameters: an SDP with WLS weights; bounds from the model file",
              start="wls", finish="ident.estimation.physical:finish", settings="ident.estimation.physical:settings",
              prior=True, stage="solving the physically consistent fit"),
    Estimator("irls", "outlier-robust, Huber weights", start="ols", rows_again=True,
              refine="ident.estimation.robust:refine", stage="reweighting (IRLS)"),
    Estimator("iv", "closed-loop logs: IDIM-IV, instruments from the closed loop simulated with the previous estimate; needs --controller",
              start="wls", refine="ident.estimation.closed_loop:refine_iv", settings="ident.estimation.closed_loop:settings",
              stage="simulating the closed loop (IDIM-IV)", closed_loop=True, rows_again=True),
    Estimator("didim", "closed-loop logs: DIDIM, output error of the simulated closed loop by Gauss-Newton; needs --controller",
              start="wls", refine="ident.estimation.closed_loop:refine_didim", settings="ident.estimation.closed_loop:settings",
              stage="simulating the closed loop (DIDIM)", closed_loop=True, rows_again=True),
    Estimator("tls", "total least squares, errors in the regressor too; rows scaled per joint, columns to unit norm",
              start="wls", refine="ident.estimation.tls:refine", stage="total least squares",
              uncertainties=("bootstrap", "classical")),
)}


def register(entry: Estimator) -> Estimator:
    """Add (or replace) ``entry`` in :data:`ESTIMATORS`; returns it."""
    ESTIMATORS[entry.name] = entry
    return entry


def names() -> tuple[str, ...]:
    """The registered estimators' names."""
    return tuple(ESTIMATORS)


def get(name: str) -> Estimator:
    """The entry of ``name``.

    Raises
    ------
    ValueError
        No estimator of that name (the message lists them).
    """
    try:
        return ESTIMATORS[name]
    except KeyError:
        raise ValueError(f"--estimator {name!r}: choose one of {', '.join(ESTIMATORS)}") from None


def help_text() -> str:
    """``ident fit --estimator``'s help: every estimator with what it does."""
    items = [f"{e.name} ({e.help})" if e.help else e.name for e in ESTIMATORS.values()]
    return (", ".join(items[:-1]) + " or " + items[-1] if len(items) > 1 else items[0]) + "."
