"""Progress displays the caller passes to long library steps (the library itself never prints).

A :data:`Status` is called with a message and entered while the step runs (``cli.py`` passes
its console's spinner, ``rich.console.Console.status``); :func:`quiet`, the default, shows nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import Any

#: ``status(message)``: a context manager entered while the step named by ``message`` runs.
Status = Callable[[str], AbstractContextManager[Any]]


def quiet(_message: str) -> AbstractContextManager[Any]:
    """A :data:`Status` that shows nothing."""
    return nullcontext()
