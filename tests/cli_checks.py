"""Running the CLI in-process and checking its one-line errors, shared by the CLI tests."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from typer.testing import CliRunner, Result

from cli import app


def run(*args: object) -> Result:
    """Invoke ``ident`` with ``args`` (any objects, passed as strings) in this process."""
    return CliRunner().invoke(app, [str(a) for a in args])


def one_line_error(res: Result, *fragments: str) -> str:
    """The command ended with exit code 2 and exactly one stderr line, ``error: ...``, holding
    every fragment; no traceback, no boxed panel. Returns the line."""
    assert res.exit_code == 2, (res.exit_code, res.output)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), res.stderr
    assert "Traceback" not in res.output and "╭" not in res.output
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


def error_line(res: Result, *fragments: str) -> str:
    """Like :func:`one_line_error`, but ``warning:`` lines may precede the error line."""
    assert res.exit_code == 2, (res.exit_code, res.output)
    assert "Traceback" not in res.output
    lines = res.stderr.strip().splitlines()
    assert all(line.startswith("warning:") for line in lines[:-1]) and lines[-1].startswith("error:"), res.stderr
    for fragment in fragments:
        assert fragment in lines[-1], (fragment, lines[-1])
    return lines[-1]


def simulated_logs(directory: Path, model: Path, seeds: Iterable[int], duration: float) -> list[Path]:
    """One ``ident simulate`` multisine log per seed (1 % torque noise) in ``directory``, as a user makes them."""
    paths = []
    for seed in seeds:
        path = directory / f"log{seed}.mcap"
        res = run("simulate", model, "--trajectory", "multisine", "--out", path, "--duration", duration, "--seed", seed,
                  "--torque-noise", "0.01")
        assert res.exit_code == 0, res.output
        paths.append(path)
    return paths
