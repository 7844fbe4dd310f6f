"""The command line's machinery that is not printing: parse errors as one line, shared options,
one-line messages of user errors, the end by a signal, and garbage collection at start-up.

``cli.py`` prints; this module decides what is printed and when the process ends. It imports
only typer (``ident --help`` stays light).
"""

from __future__ import annotations

import functools
import gc
import importlib
import inspect
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer
from typer.core import TyperGroup

#: The exceptions module of the click that typer uses (its own vendored copy since typer 0.22).
_click_errors = importlib.import_module(typer.BadParameter.__module__)


class CommandGroup(TyperGroup):
    """A command group whose argument-parser errors (unknown option or command, missing argument,
    bad value or choice) end the process like every other error of the command line: one line
    passed to :meth:`report_error` and exit code 2, instead of typer's boxed panel.

    Subclasses say where the line goes by overriding :meth:`report_error`.
    """

    def report_error(self, message: str) -> None:
        """Show the one-line error ``message`` (the default writes it to stderr)."""
        sys.stderr.write(f"error: {message}\n")

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _click_errors.UsageError as exc:
            if type(exc).__name__ != "NoArgsIsHelpError":  # its help is printed already
                path = self._command_path(exc, args, prog_name)
                message = " ".join(exc.format_message().split()).rstrip(".")
                self.report_error(f"{path}: {message}; see '{path} --help'")
            sys.exit(exc.exit_code)
        except _click_errors.ClickException as exc:
            self.report_error(" ".join(exc.format_message().split()))
            sys.exit(exc.exit_code)
        except typer.Abort:
            self.report_error("aborted")
            sys.exit(1)
        # without standalone mode, typer returns the code of a typer.Exit, or the command's None
        sys.exit(code if isinstance(code, int) else 0)

    def _command_path(self, exc: Exception, args: Any, prog_name: str | None) -> str:
        """``ident <command>`` the usage error ``exc`` is about (some errors of click's option
        parser carry no context: then the command is the first word that is not an option)."""
        if exc.ctx is not None:  # type: ignore[attr-defined]
            return exc.ctx.command_path  # type: ignore[attr-defined]
        prog = prog_name or Path(sys.argv[0]).name
        words = sys.argv[1:] if args is None else [str(a) for a in args]
        name = next((w for w in words if not w.startswith("-")), None)
        return f"{prog} {name}" if name in self.commands else prog


def with_options(options: Callable[..., Any], keyword: str = "options") -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Decorate a command so that it takes the parameters of ``options`` after its own and is
    called with ``options(**those)`` in its keyword ``keyword``: commands that share options
    (``ident fit``, ``ident fleet``) then have the same help, defaults and checks."""
    lazy = {"FitOptions": Any}  # imported for type checking only

    def decorate(command: Callable[..., None]) -> Callable[..., None]:
        own = [p for p in inspect.signature(command, eval_str=True, locals=lazy).parameters.values() if p.name != keyword]
        shared = list(inspect.signature(options, eval_str=True, locals=lazy).parameters.values())

        @functools.wraps(command)
        def run(**kwargs: Any) -> None:
            command(**{p.name: kwargs[p.name] for p in own}, **{keyword: options(**{p.name: kwargs[p.name] for p in shared})})

        run.__signature__ = inspect.Signature(own + shared)  # type: ignore[attr-defined]  # what Typer reads
        run.__annotations__ = {p.name: p.annotation for p in own + shared}
        return run

    return decorate


#: How to fix the operating system's errors about a file the user named.
_OS_FIXES: dict[type[OSError], str] = {
    IsADirectoryError: "is a directory; give a file",
    NotADirectoryError: "a part of the path is not a directory; check the path",
    FileNotFoundError: "no such file; check the path",
    PermissionError: "permission denied; check the file's permissions",
}


def user_message(exc: Exception) -> str:
    """The one-line message of a user error; an operating-system error about a named file says
    which file, what is wrong and how to fix it instead of Python's ``[Errno N] ...``."""
    if isinstance(exc, OSError) and exc.filename is not None:
        fix = next((text for kind, text in _OS_FIXES.items() if isinstance(exc, kind)),
                   f"{(exc.strerror or 'cannot be used').lower()}; check the path")
        return f"{exc.filename}: {fix}"
    return str(exc)


class Terminated(SystemExit):
    """Raised in the main thread when the process receives SIGTERM or SIGHUP."""


#: Signals received (:func:`end_on_signals`): the command is ending, whatever error the work raises meanwhile.
SIGNALLED: list[int] = []


def _terminate(signum: int, _frame: object) -> None:
    SIGNALLED.append(signum)
    raise Terminated(128 + signum)


def end_on_signals() -> None:
    """SIGTERM and SIGHUP become :class:`Terminated` (exit code 128 + signal number) instead of
    ending the process at once, so that partly written outputs are removed on the way out, as on
    Ctrl-C."""
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _terminate)


def collect_from_here() -> None:
    """Turn garbage collection back on if the command turned it off while it imported, leaving
    out everything allocated so far: the imported library and its dependencies (``gc.freeze``).

    The collector then never traverses those objects again (full collections over a growing
    heap slow the start-up, and in local Dask workers forked later they would copy the memory
    pages shared with this process). Called when a command's work starts; a command run
    otherwise (e.g. by a test's ``CliRunner``) leaves the collector as it is.
    """
    if not gc.isenabled():
        gc.freeze()
        gc.enable()
