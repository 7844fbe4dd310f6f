"""Reading a fit's ``ident.fit/1`` file (``ident fit --out``) for the commands that use a fit."""

from __future__ import annotations

import json
from pathlib import Path

from ident.estimation.result import FitResult


class FitFileError(ValueError):
    """A fit file cannot be read or is not an ``ident.fit/1`` document (see the message)."""


def read_fit(path: str | Path) -> FitResult:
    """The fit result in ``path``.

    Raises
    ------
    FitFileError
        The file cannot be read, is not JSON, or not a complete ``ident.fit/1`` document; the
        message names the file and what to give instead.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise FitFileError(f"{path}: cannot read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FitFileError(f"{path}: not a JSON file ({exc}); give a file written by 'ident fit --out'") from None
    try:
        return FitResult.from_dict(doc)
    except ValueError as exc:
        raise FitFileError(f"{path}: {exc}") from None
