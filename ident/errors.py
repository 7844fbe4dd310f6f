"""Exceptions and warnings raised by the library.

Every exception subclasses a builtin so callers can catch it generically, and every message
says what was wrong, where, and what to do about it.
"""

from __future__ import annotations


#: Characters at which ``str.splitlines`` breaks a line.
_LINE_BREAKS = "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"


class ModelError(ValueError):
    """A model file (YAML or URDF) or a model definition is invalid.

    The message is always one line: line breaks from quoted file content are escaped.
    """

    def __init__(self, message: str) -> None:
        text = str(message)
        for brk in _LINE_BREAKS:
            text = text.replace(brk, repr(brk)[1:-1])
        super().__init__(text)


class RegressorError(RuntimeError):
    """A regressor could not be built or evaluated."""


class IdentifiabilityError(ValueError):
    """Base-parameter reduction failed or is ambiguous."""


class IdentWarning(UserWarning):
    """Base class of every warning the library emits."""


class CompilerWarning(IdentWarning):
    """The C compiler was unavailable; a slower evaluation path is used."""


class LogFormatError(ValueError):
    """A robot log (MCAP or CSV) cannot be read: bad format, missing topic, joint or column."""


class LogWarning(IdentWarning):
    """A robot log was read only in part (truncated file, corrupt chunk); see the message."""


class ImplausibleModelWarning(IdentWarning):
    """A model's nominal values are physically impossible or implausible (see the message)."""


class FigureFormatError(ValueError):
    """A figure's file name has an extension matplotlib cannot write (see the message)."""
