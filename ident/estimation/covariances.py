"""The σ methods of ``ident fit --uncertainty``: one table from the name to its implementation.

As statsmodels' ``cov_type``: the estimate is computed once, and the method named here turns it
into a covariance (:func:`ident.estimation.uncertainty.covariance` dispatches through
:data:`METHODS`; the mathematics is in :mod:`ident.estimation.uncertainty`). Each
implementation is ``compute(settings, fitted, passes) -> Uncertainty`` with the fit's
:class:`ident.estimation.uncertainty.Fitted` and its per-log passes
(:class:`ident.estimation.passes.LogPasses`), so that the serial and the Dask fit run the same
code.

Implementations are named as ``"module:function"`` and imported on first use: this module
imports only the standard library (``ident --help`` and the option checks read it).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ident import defaults


@dataclass(frozen=True)
class Method:
    """One σ method.

    Parameters
    ----------
    name
        ``--uncertainty`` value and ``fit.json``'s ``uncertainty.method``.
    help
        What it assumes, for ``ident fit --help``.
    rows_again
        Whether it visits the used rows again once the estimate is known.
    compute
        ``"module:function"`` (or the function) computing it.
    """

    name: str
    help: str
    rows_again: bool
    compute: Callable[..., Any] | str

    def implementation(self) -> Callable[..., Any]:
        """The function computing it (imported on first use)."""
        if isinstance(self.compute, str):
            module, _, attr = self.compute.partition(":")
            return getattr(importlib.import_module(module), attr)
        return self.compute


#: The σ methods, in the order ``ident fit --help`` lists them.
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("classical", "rows uncorrelated", False, "ident.estimation.uncertainty:classical"),
    Method("hac", "Newey–West, correlated residuals", True, "ident.estimation.uncertainty:hac"),
    Method("bootstrap", "moving blocks, Politis–White block length", True, "ident.estimation.bootstrap:bootstrap"),
)}


def names() -> tuple[str, ...]:
    """The methods' names."""
    return tuple(METHODS)


def get(name: str) -> Method:
    """The method called ``name``.

    Raises
    ------
    ValueError
        No such method (the message lists them).
    """
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"--uncertainty {name!r}: choose one of {', '.join(METHODS)}") from None


def help_text() -> str:
    """``ident fit --uncertainty``'s help: every method with what it assumes, the default marked."""
    items = [f"{m.name} ({m.help}" + ("; the default, calibrated on the Panda log's halves: bench/calibration.py"
                                       if m.name == defaults.UNCERTAINTY else "") + ")" for m in METHODS.values()]
    return "How σ are computed: " + ", ".join(items[:-1]) + " or " + items[-1] + "."
