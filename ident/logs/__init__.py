"""Robot joint logs: read MCAP (rosbag2 CDR, Foxglove JSON) and CSV logs, write MCAP and CSV.

:func:`read_log` returns a :class:`JointLog` of the requested joints, cleaned the same way for
every format (see :func:`.cleaning.clean`); each cleaning action leaves a line in ``notes``.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ident.errors import LogFormatError, LogWarning
from ident.logs.cleaning import Cleaner, NotStreamable, Samples, clean, listing
from ident.logs.csv_reader import CsvBlocks, read_csv, write_joint_csv
from ident.logs.mcap_reader import MAGIC, McapBlocks, read_mcap
from ident.logs.mcap_writer import write_joint_states_mcap

__all__ = ["JointLog", "LogBlocks", "NotStreamable", "Samples", "read_log", "write_joint_csv", "write_joint_states_mcap"]

_SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass(frozen=True)
class JointLog:
    """Joint samples read from a log; arrays are read-only.

    Attributes
    ----------
    path
        The log file.
    joint_names
        The requested joints, in the requested order (the columns of the arrays).
    t
        ``(N,)`` seconds, strictly increasing, starting wherever the log starts.
    q
        ``(N, n)`` rad or m.
    dq
        ``(N, n)``, or ``None`` when the log has no velocities.
    effort
        ``(N, n)`` as logged (joint torque/force, or motor current).
    notes
        One line per cleaning action, e.g. ``"dropped 1234 repeated samples (missed packets)"``.
    """

    path: str
    joint_names: tuple[str, ...]
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64] | None
    effort: NDArray[np.float64]
    notes: tuple[str, ...]


def read_log(path: str | Path, joints: Sequence[str], topic: str = "/joint_states") -> JointLog:
    """Read the requested joints from an MCAP or CSV log and clean the samples.

    The format is told by content (MCAP magic bytes) or by extension (``.mcap``, ``.csv``).
    A rosbag2 directory holding one ``.mcap`` file may be given instead of the file.

    Parameters
    ----------
    path
        The log.
    joints
        Joint names, in the order wanted.
    topic
        MCAP only: the ``sensor_msgs/msg/JointState`` topic.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    TypeError
        ``joints`` is a string.
    ValueError
        ``joints`` is empty or repeats a name.
    LogFormatError
        The log cannot be read or lacks the topic, a joint or a column (the message lists what
        the log contains), or fewer than 2 samples remain after cleaning.

    Warns
    -----
    LogWarning
        Part of the file could not be read (a truncated file, a corrupt chunk); what was lost is
        also in ``notes``.
    """
    joints = _check_joints(joints)
    file, is_mcap = _log_format(Path(path))
    if is_mcap:
        samples, problems = read_mcap(file, joints, topic)
    else:
        samples, problems = read_csv(file, joints), []
    for problem in problems:
        warnings.warn(problem, LogWarning, stacklevel=2)
    samples = clean(samples, _source(file, is_mcap, topic))
    arrays = [samples.t, samples.q, samples.dq, samples.effort]
    for array in arrays:
        if array is not None:
            array.flags.writeable = False
    return JointLog(str(path), joints, *arrays, notes=tuple(samples.notes))


class LogBlocks:
    """A log read block by block and cleaned across blocks as :func:`read_log` cleans it whole.

    Memory stays at a block (one MCAP chunk, or :data:`.csv_reader.CSV_ROWS` CSV rows) plus the
    samples held back to sort those a little out of time order. Checks the arguments and the
    format as :func:`read_log` does, at once; the rest of its errors and warnings come while
    :meth:`blocks` runs.
    """

    def __init__(self, path: str | Path, joints: Sequence[str], topic: str = "/joint_states") -> None:
        self.path, self.topic = str(path), topic
        self.joints = _check_joints(joints)
        self.file, self.is_mcap = _log_format(Path(path))
        self.notes: tuple[str, ...] = ()
        self._reader: McapBlocks | CsvBlocks | None = None

    def blocks(self, whole: bool = False) -> Iterator[Samples]:
        """Cleaned samples in time order; ``whole`` reads the log at once (as :func:`read_log`),
        for logs that raise :class:`NotStreamable`.

        Raises
        ------
        LogFormatError
            As :func:`read_log`.
        NotStreamable
            Samples far out of time order, or velocities in some messages only.
        """
        if whole:
            self._reader = None
            log = read_log(self.file, self.joints, self.topic)
            self.notes = log.notes
            yield Samples(log.t, log.q, log.dq, log.effort)
            return
        reader = self._reader = (McapBlocks(self.file, self.joints, self.topic) if self.is_mcap
                                 else CsvBlocks(self.file, self.joints))
        cleaner = Cleaner(_source(self.file, self.is_mcap, self.topic))
        for raw in reader.blocks():
            yield from cleaner.push(raw)
        for problem in getattr(reader, "warnings", []):
            warnings.warn(problem, LogWarning, stacklevel=2)
        yield from cleaner.finish()
        self.notes = tuple(reader.notes + cleaner.notes)

    def read_fraction(self) -> float:
        """Share of the file read so far."""
        if self._reader is None:
            return 1.0 if self.notes else 0.0
        return self._reader.position / max(self._reader.size, 1)


def _check_joints(joints: Sequence[str]) -> tuple[str, ...]:
    if isinstance(joints, str):
        raise TypeError(f"joints must be a sequence of joint names, not the single string {joints!r}")
    joints = tuple(joints)
    if not joints or len(set(joints)) != len(joints):
        raise ValueError(f"joints must be distinct names, at least one; got {list(joints)}")
    return joints


def _log_format(path: Path) -> tuple[Path, bool]:
    """The file to read and whether it is MCAP (else CSV); refuses other formats."""
    file = _log_file(path)
    with open(file, "rb") as stream:
        head = stream.read(len(_SQLITE_MAGIC))
    if head.startswith(MAGIC):
        return file, True
    if file.suffix.lower() == ".mcap":
        raise LogFormatError(f"{file.name} is not an MCAP file (it does not start with the MCAP magic bytes)")
    if head == _SQLITE_MAGIC:
        raise LogFormatError(f"{file.name} is a rosbag2 SQLite bag; convert it: ros2 bag convert (to storage mcap)")
    if file.suffix.lower() == ".csv":
        return file, False
    raise LogFormatError(f"cannot tell the format of {file.name}: expected an MCAP file or a .csv log")


def _source(file: Path, is_mcap: bool, topic: str) -> str:
    return f"{file.name} (topic {topic})" if is_mcap else file.name


def _log_file(path: Path) -> Path:
    """The file to read: ``path`` itself, or the single ``.mcap`` file of a rosbag2 directory."""
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if len(files) != 1:
            raise LogFormatError(
                f"directory {path} holds {len(files)} .mcap files ({listing(f.name for f in files)}); pass one file"
            )
        return files[0]
    if not path.is_file():
        raise FileNotFoundError(f"log {path} does not exist")
    return path
