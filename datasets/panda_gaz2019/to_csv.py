#!/usr/bin/env python3
"""Convert the Franka Panda log of Gaz et al. (2019) into ident's CSV log format.

The log (``rbt_log/`` of marcocognetti/FrankaEmikaPandaDynModel, kept in
``../shared/realdata/panda_gaz2019``) holds four text files with one number per line::

    exciting_traj_time.txt        t [s], one line per sample
    exciting_traj_positions.txt   q [rad], 7 consecutive lines per sample (joints 1..7)
    exciting_traj_velocity.txt    dq [rad/s], same layout
    exciting_traj_torques.txt     tau [N m], link-side torque sensors (gravity included), same layout

The output is one CSV file with the header ``t,q_<joint>...,dq_<joint>...,tau_<joint>...``, the
joint names being those of the moving joints of ``model.yaml`` next to this script
(``panda_joint1`` .. ``panda_joint7``). Every value is copied verbatim (the log's own 6-digit
text, no re-rounding); nothing is filtered, resampled or dropped. In particular the time column
stays the logging PC's receive time, and the rows that repeat the previous sample (missed
packets) are kept: fixing either is a processing step, not a format conversion.

Opt-in, ``--tick-clock`` rebuilds the time column from the robot's 1 ms control ticks
(:func:`tick_clock`, ident's :class:`ident.logs.clock.TickCounter` with this robot's tick; ``ident
fit --clock auto``, the default, does the same to the CSV written without the flag). The realdata README (``../shared/realdata/README.md``) documents that the
logged times are the PC's receive times, not the robot's ticks: a row's position increment
divided by its measured velocity comes out as a whole number of 1 ms ticks, and rebuilding the
tick clock lowers the fit error (``bench/defaults.py``, column ``ticks``). With the flag, the rows
repeating their predecessor are dropped and the positions, velocities and torques are still
copied verbatim.

The file is written atomically (a temporary file in the target directory, then
:func:`os.replace`) and an existing file is only replaced with ``--force``.

Usage::

    python datasets/panda_gaz2019/to_csv.py ../shared/realdata/panda_gaz2019 panda.csv [--tick-clock] [--force]

Errors end with a one-line ``error:`` message on stderr and exit code 2; on success the script
prints a one-line summary.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # ident, when run as a script from anywhere

from ident.logs.clock import TickCounter  # noqa: E402

#: Log files per quantity, in the column order of the CSV.
SIGNAL_FILES: dict[str, str] = {
    "q": "exciting_traj_positions.txt",
    "dq": "exciting_traj_velocity.txt",
    "tau": "exciting_traj_torques.txt",
}
TIME_FILE = "exciting_traj_time.txt"
#: The robot's control period (s): Franka's 1 kHz control loop.
TICK = 1e-3
#: A row whose fastest joint moves less than this per tick (rad) dates by its PC interval:
#: its position increment is too small against the log's 6-digit resolution to count ticks.
TICK_MOVE = 1e-5
DEFAULT_MODEL = Path(__file__).resolve().with_name("model.yaml")


class ConversionError(Exception):
    """Input or output problem, reported as a one-line ``error:`` message."""


def joint_names(model: Path) -> list[str]:
    """Names of the moving joints of an MDH model file, in file order.

    Parameters
    ----------
    model : Path
        ident YAML model file with a ``joints`` list.

    Returns
    -------
    list of str
        Names of the joints whose ``type`` is not ``fixed``.

    Raises
    ------
    ConversionError
        If the file cannot be read or holds no moving joints.
    """
    try:
        with open(model, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except (OSError, yaml.YAMLError) as exc:
        raise ConversionError(f"{model}: cannot read the model file ({exc})") from None
    joints = doc.get("joints") if isinstance(doc, dict) else None
    if not isinstance(joints, list):
        raise ConversionError(f"{model}: expected a 'joints' list")
    names = [str(j["name"]) for j in joints if isinstance(j, dict) and "name" in j and j.get("type", "revolute") != "fixed"]
    if not names:
        raise ConversionError(f"{model}: no moving joints")
    return names


def read_values(path: Path) -> list[str]:
    """Read a one-number-per-line log file, keeping each number's text.

    Parameters
    ----------
    path : Path
        Text file with whitespace-separated numbers.

    Returns
    -------
    list of str
        The numbers as written in the file (checked to be finite).

    Raises
    ------
    ConversionError
        If the file is missing, unreadable, or holds a token that is not a finite number.
    """
    try:
        tokens = path.read_text(encoding="ascii").split()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConversionError(f"{path}: cannot read the log file ({exc})") from None
    for k, token in enumerate(tokens):
        try:
            ok = math.isfinite(float(token))
        except ValueError:
            ok = False
        if not ok:
            raise ConversionError(f"{path}: value {k + 1} is {token!r}; expected a finite number")
    return tokens


def log_directory(source: Path) -> Path:
    """Locate the ``rbt_log`` directory: ``source/rbt_log`` or ``source`` itself.

    Parameters
    ----------
    source : Path
        The dataset root (``.../panda_gaz2019``) or its ``rbt_log`` directory.

    Returns
    -------
    Path
        Directory holding :data:`TIME_FILE`.

    Raises
    ------
    ConversionError
        If neither candidate holds the time file.
    """
    for candidate in (source / "rbt_log", source):
        if (candidate / TIME_FILE).is_file():
            return candidate
    raise ConversionError(f"{source}: no {TIME_FILE} here or in {source / 'rbt_log'}; expected the panda_gaz2019 log directory")


def read_log(directory: Path, n_joints: int) -> tuple[list[str], dict[str, list[list[str]]]]:
    """Read the time column and the per-joint signals, checking their layout.

    Parameters
    ----------
    directory : Path
        The ``rbt_log`` directory.
    n_joints : int
        Joints per sample (consecutive lines per sample in the signal files).

    Returns
    -------
    time : list of str
        Time stamps, one per sample.
    signals : dict of str to list of list of str
        ``{"q": rows, "dq": rows, "tau": rows}``, each row holding ``n_joints`` values.

    Raises
    ------
    ConversionError
        If a file has the wrong number of values or the time is not strictly increasing.
    """
    time_path = directory / TIME_FILE
    time = read_values(time_path)
    if not time:
        raise ConversionError(f"{time_path}: empty log")
    previous = -math.inf
    for k, token in enumerate(time):
        value = float(token)
        if not value > previous:
            raise ConversionError(f"{time_path}: time {k + 1} ({token}) does not increase; expected strictly increasing times")
        previous = value
    signals: dict[str, list[list[str]]] = {}
    for key, name in SIGNAL_FILES.items():
        path = directory / name
        values = read_values(path)
        if len(values) != n_joints * len(time):
            raise ConversionError(
                f"{path}: {len(values)} values; expected {n_joints} per sample x {len(time)} samples = {n_joints * len(time)}"
            )
        signals[key] = [values[i : i + n_joints] for i in range(0, len(values), n_joints)]
    return time, signals


def write_atomic(path: Path, text: str, force: bool) -> None:
    """Write ``text`` to ``path`` through a temporary file and :func:`os.replace`.

    Parameters
    ----------
    path : Path
        Output file.
    text : str
        Full file content.
    force : bool
        Replace an existing file.

    Raises
    ------
    ConversionError
        If the file exists and ``force`` is false, or the directory is missing or not writable.
    """
    if path.is_dir():
        raise ConversionError(f"{path}: is a directory; expected a file name")
    if path.exists() and not force:
        raise ConversionError(f"{path}: already exists; pass --force to overwrite it")
    parent = path.parent
    if not parent.is_dir():
        raise ConversionError(f"{parent}: no such directory")
    try:
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise ConversionError(f"{parent}: cannot create a file here ({exc})") from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file the usual permissions
        with os.fdopen(fd, "w", encoding="ascii", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise ConversionError(f"{path}: cannot write ({exc})") from None
        raise


def tick_clock(time: Sequence[str], signals: dict[str, list[list[str]]]) -> list[int | None]:
    """The robot's tick of each row, rebuilt from its motion; ``None`` for a row to drop.

    ident's own rule (:class:`ident.logs.clock.TickCounter`, which ``ident fit --clock`` applies to
    any log) with this robot's period, :data:`TICK`, and :data:`TICK_MOVE`: a row repeating its
    predecessor (every signal equal) is a missed packet and is dropped; otherwise a row whose
    fastest joint ``j`` moves more than :data:`TICK_MOVE` per tick, and whose ratio
    ``(q[j] - q_prev[j]) / (dq[j] * TICK)`` from the last row kept is within 0.1 of a whole
    number, advances by that whole number of control periods (its position increment at its
    measured velocity); a row advancing by zero ticks (the same tick as the row before) is
    dropped. Any other row (at rest, or its ratio between whole numbers) advances by its PC
    interval in whole ticks, at least one.

    Parameters
    ----------
    time, signals
        The log's PC times and signals, as :func:`read_log` returns them.

    Returns
    -------
    list of int or None
        Tick count since the first row (0), strictly increasing over the rows kept.
    """
    values = {key: np.array(rows, dtype=float) for key, rows in signals.items()}
    ticks = TickCounter(TICK, TICK_MOVE).count(np.array(time, dtype=float), values["q"], values["dq"], values["tau"])
    return [None if n < 0 else int(n) for n in ticks]


def convert(source: Path, output: Path, model: Path = DEFAULT_MODEL, force: bool = False, ticks: bool = False) -> str:
    """Convert the log and return the one-line summary.

    Parameters
    ----------
    source : Path
        The dataset root or its ``rbt_log`` directory.
    output : Path
        CSV file to write.
    model : Path, optional
        Model file giving the joint names (default: ``model.yaml`` next to this script).
    force : bool, optional
        Overwrite an existing output file.
    ticks : bool, optional
        Rebuild the time column from the robot's 1 ms ticks (:func:`tick_clock`), dropping the
        rows it finds to be repeats or the same tick.

    Returns
    -------
    str
        Summary: samples, joints, time span and the count of rows repeating their predecessor.
    """
    names = joint_names(model)
    time, signals = read_log(log_directory(source), len(names))
    header = ["t"] + [f"{key}_{name}" for key in SIGNAL_FILES for name in names]
    lines = [",".join(header)]
    repeats = 0
    stamps: list[str | None] = list(time)
    if ticks:
        stamps = [None if n is None else f"{n * TICK:.3f}" for n in tick_clock(time, signals)]
    for k, t in enumerate(stamps):
        if k and all(signals[key][k] == signals[key][k - 1] for key in SIGNAL_FILES):
            repeats += 1
        if t is not None:
            lines.append(",".join([t, *(v for key in SIGNAL_FILES for v in signals[key][k])]))
    write_atomic(output, "\n".join(lines) + "\n", force)
    kept = [t for t in stamps if t is not None]
    clock = f"robot ticks rebuilt, {len(time) - len(kept)} rows dropped" if ticks else "PC time, as logged"
    return (
        f"wrote {output}: {len(kept)} samples x {len(names)} joints, t = {kept[0]} .. {kept[-1]} s ({clock}), "
        f"{repeats} rows repeat the previous sample"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 on success (errors exit with 2 through :meth:`argparse.ArgumentParser.exit`).
    """
    parser = argparse.ArgumentParser(description="Convert the Gaz et al. 2019 Panda log (rbt_log/*.txt) into ident's CSV log format.")
    parser.add_argument("source", type=Path, help="the panda_gaz2019 directory (or its rbt_log/ directory)")
    parser.add_argument("output", type=Path, help="CSV file to write")
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL, help="model file giving the joint names (default: %(default)s)")
    parser.add_argument("--tick-clock", action="store_true",
                        help="rebuild the time column from the robot's 1 ms ticks instead of the PC's receive times; drops repeated rows")
    parser.add_argument("--force", action="store_true", help="overwrite an existing output file")
    args = parser.parse_args(argv)
    try:
        summary = convert(args.source, args.output, args.model, args.force, args.tick_clock)
    except ConversionError as exc:
        parser.exit(2, f"error: {exc}\n")
    print(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
