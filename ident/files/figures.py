"""Figure files: the format comes from the file name's extension, checked before any work.

matplotlib writes a figure in the format its extension names (``.png``, ``.pdf``, ``.svg``, ...);
:func:`figure_format` refuses up front a name whose extension it cannot write, so a long command
does not end with a figure written in a format the name does not say, or with no figure at all.
matplotlib is imported only when called: the command line checks its options before importing it.
"""

from __future__ import annotations

import io
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from ident.errors import FigureFormatError
from ident.files.outputs import write_atomic

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def figure_formats() -> dict[str, str]:
    """Extensions (without the dot) matplotlib can write here, with their descriptions.

    matplotlib's list (``FigureCanvasBase.get_supported_filetypes``) without ``pgf`` when the TeX
    program matplotlib runs to measure its text (``rcParams["pgf.texsystem"]``) is not installed.
    """
    import matplotlib
    from matplotlib.backend_bases import FigureCanvasBase

    formats = dict(FigureCanvasBase.get_supported_filetypes())
    if shutil.which(matplotlib.rcParams["pgf.texsystem"]) is None:
        formats.pop("pgf", None)
    return formats


def figure_format(path: str | Path) -> str:
    """The format matplotlib writes ``path`` in: its extension, lower case.

    Raises
    ------
    FigureFormatError
        The name has no extension, or one matplotlib cannot write.
    """
    formats = figure_formats()
    suffix = Path(path).suffix
    fmt = suffix.lower().lstrip(".")
    if fmt not in formats:
        what = f"'{suffix}' is not a figure format matplotlib writes" if suffix else "no extension to say the figure format"
        raise FigureFormatError(f"{path}: {what}; end the name with one of {', '.join('.' + f for f in sorted(formats))}")
    return fmt


def save_figure(fig: Figure, path: str | Path, force: bool, dpi: int) -> Path:
    """Render ``fig`` in the format of ``path``'s extension, close it and write it atomically."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=figure_format(path), dpi=dpi)
    finally:
        plt.close(fig)
    return write_atomic(path, buf.getvalue(), force)
