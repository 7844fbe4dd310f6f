"""The output rules of every command (:mod:`ident.files.outputs`) as one-line errors.

The command functions of the Python API (``ident.validate``, ``ident.design``, ...) check their
outputs with :func:`check_command_outputs` before any long work and write them with
:func:`write_output`; both raise exceptions whose message is the command's one-line error.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from ident.errors import FigureFormatError
from ident.files.figures import figure_format
from ident.files.outputs import OutputError, OutputExistsError, check_outputs, write_atomic


def check_command_outputs(outputs: Iterable[str | Path | None], inputs: Iterable[str | Path | None],
                          force: bool, plot: str | Path | None = None) -> None:
    """Refuse outputs that are inputs, exist without ``force`` or cannot be written, and a ``plot``
    name whose extension matplotlib cannot write.

    Raises
    ------
    OutputError, OutputExistsError
        See :func:`ident.files.outputs.check_outputs`.
    FigureFormatError
        ``plot``'s extension is not a figure format (the message names ``--plot``).
    """
    check_outputs(outputs, inputs, force)
    if plot is not None:
        try:
            figure_format(plot)
        except FigureFormatError as exc:
            raise FigureFormatError(f"--plot {exc}") from None


def write_output(path: str | Path, data: str | bytes, force: bool) -> Path:
    """Write ``data`` atomically (:func:`ident.files.outputs.write_atomic`).

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is false.
    OutputError
        ``path`` cannot be written (the operating system's reason in the message).
    """
    try:
        return write_atomic(path, data, force)
    except (OutputError, OutputExistsError):
        raise
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
