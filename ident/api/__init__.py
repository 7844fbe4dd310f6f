"""The Python API behind the commands: one function per ``ident`` command, returning a result.

``cli.py`` parses a command's options, calls the function and prints the result's tables
(:mod:`ident.reports.tables`); the functions check their outputs before any long work and write
the files the command writes. They are exported by :mod:`ident` (``ident.validate(...)``), some
from their stage's package (``ident.design`` from :mod:`excitation.command`, ``ident.fit`` from
:mod:`ident.estimation.api`, ``ident.camera_frame`` from :mod:`ident.frame.command`,
``ident.fit_fleet`` from :mod:`ident.fleet.command`). :mod:`ident.api.command_line` holds the
command line's machinery that does not print.
"""
