"""Joint logs as CSV: a column ``t`` and per joint ``q_<joint>``, ``tau_<joint>``, ``dq_<joint>``."""

from __future__ import annotations

import csv
import warnings
from collections.abc import Iterator, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ident.errors import LogFormatError
from ident.logs.cleaning import Samples, check_joint_arrays, listing
from ident.files.outputs import atomic_output

if TYPE_CHECKING:
    import pandas as pd


@cache
def _exact_floats() -> dict[str, Any]:
    """pandas < 3 parses floats exactly only when asked to; pandas 3 always does (and deprecates asking).

    pandas is imported by the functions that read or write CSV only: a fit of MCAP logs (and
    every local Dask worker forked from it) does without it, and without its start-up time
    (``bench/startup.py``).
    """
    import pandas as pd

    return {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}


#: Rows of a CSV log read at once.
CSV_ROWS = 1 << 16


def read_csv(path: Path, joints: tuple[str, ...]) -> Samples:
    """Read the requested joints from a CSV log; extra columns are ignored.

    ``dq_<joint>`` columns are optional: without them for every requested joint, ``dq`` is
    ``None``. Entries that are not numbers are read as NaN (and dropped later by cleaning).

    Raises
    ------
    LogFormatError
        The file is not a readable CSV, or required columns are missing (the message lists them
        and the columns present).
    """
    reader = CsvBlocks(path, joints)
    parts = list(reader.blocks())
    dq = None if parts[0].dq is None else np.concatenate([p.dq for p in parts])
    return Samples(*(np.concatenate([getattr(p, a) for p in parts]) for a in ("t", "q")), dq,
                   np.concatenate([p.effort for p in parts]), reader.notes)


class CsvBlocks:
    """Read a CSV log :data:`CSV_ROWS` rows at a time (see :func:`read_csv`); ``notes`` is
    complete once :meth:`blocks` is exhausted, ``position`` is the byte offset read so far."""

    def __init__(self, path: Path, joints: tuple[str, ...]) -> None:
        self.path, self.joints = path, joints
        self.notes: list[str] = []
        self.position = 0
        self.size = 1

    def blocks(self, rows: int = CSV_ROWS) -> Iterator[Samples]:
        """Uncleaned samples, ``rows`` at a time (at least one block, maybe empty).

        Raises
        ------
        LogFormatError
            As :func:`read_csv`.
        """
        import pandas as pd

        path, joints = self.path, self.joints
        try:
            present = list(pd.read_csv(path, nrows=0, skipinitialspace=True).columns)
            # pandas renames a repeated name "x" to "x.1": the header as written tells them apart
            header = pd.read_csv(path, header=None, nrows=1, dtype=str, skipinitialspace=True, keep_default_na=False)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError) as exc:
            raise LogFormatError(f"{path.name} is not a readable CSV log: {str(exc).splitlines()[0]}") from None
        required = ["t"] + [f"q_{j}" for j in joints] + [f"tau_{j}" for j in joints]
        missing = [c for c in required if c not in present]
        if missing and len(present) == 1 and (separator := next((c for c in ";\t|" if c in present[0]), None)):
            shown = {";": "';'", "\t": "tabs", "|": "'|'"}[separator]
            raise LogFormatError(f"{path.name} separates its columns with {shown}; ident reads comma-separated "
                                 "CSV with '.' as the decimal point: write the log with ',' between columns")
        if missing:
            raise LogFormatError(f"{path.name} lacks column(s) {listing(missing)}; columns present: {listing(present)}")
        velocities = [f"dq_{j}" for j in joints]
        _no_repeated_columns(path, list(header.iloc[0]) if len(header) else [], required + velocities)
        found = [c for c in velocities if c in present]
        notes = []
        if found and len(found) < len(velocities):
            notes.append(f"dq columns only for some joints ({listing(found)}): dq omitted")
        use = required + (velocities if len(found) == len(velocities) else [])
        coerced, empty = 0, True
        with open(path, "rb") as stream, warnings.catch_warnings():
            # index_col=False: a first row with a field too many must not become an index (shifting
            # every column); pandas then cuts it with this warning, which must be an error instead
            warnings.simplefilter("error", pd.errors.ParserWarning)
            self.size = max(stream.seek(0, 2), 1)
            stream.seek(0)
            try:
                # every column is read: with usecols, pandas also accepts rows with extra fields silently
                chunks = pd.read_csv(stream, index_col=False, skipinitialspace=True, chunksize=rows, **_exact_floats())
                for table in chunks:
                    _no_field_across_lines(table)
                    table = table[use]
                    numbers = table.apply(pd.to_numeric, errors="coerce")
                    coerced += int((numbers.isna() & table.notna()).to_numpy().sum())
                    self.position = stream.tell()
                    empty = False
                    yield self._samples(numbers, velocities[0] in use)
            except pd.errors.ParserWarning:
                raise LogFormatError(f"{path.name} is not a readable CSV log: a row has more fields than the header "
                                     f"({len(present)}); a decimal comma?") from None
            except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as exc:
                raise LogFormatError(f"{path.name} is not a readable CSV log: {str(exc).splitlines()[0]}") from None
        if empty:
            yield self._samples(pd.DataFrame(columns=use, dtype=float), velocities[0] in use)
        if coerced:
            notes.append(f"read {coerced} entries that are not numbers as NaN")
        self.position = self.size
        self.notes = notes

    def _samples(self, numbers: pd.DataFrame, with_dq: bool) -> Samples:
        def block(prefix: str) -> np.ndarray:
            return numbers[[f"{prefix}_{j}" for j in self.joints]].to_numpy(np.float64)

        return Samples(numbers["t"].to_numpy(np.float64), block("q"), block("dq") if with_dq else None, block("tau"))


def _no_repeated_columns(path: Path, header: Sequence[str], read: Sequence[str]) -> None:
    """Refuse a header that names a column the log is read from more than once (which one holds
    the samples cannot be told)."""
    wanted = set(read)
    repeated = {name: [i + 1 for i, h in enumerate(header) if h == name] for name in dict.fromkeys(header)}
    repeated = {name: at for name, at in repeated.items() if len(at) > 1 and name in wanted}
    if repeated:
        where = "; ".join(f"{name} at columns {', '.join(map(str, at))}" for name, at in repeated.items())
        raise LogFormatError(f"{path.name} names {listing(repeated)} more than once ({where}); keep one column of "
                             "each name (remove or rename the others)")


def _no_field_across_lines(table: pd.DataFrame) -> None:
    """Refuse (``ValueError``) a quoted field that spans lines: an unmatched ``"`` makes the CSV
    parser take the rows up to the next ``"`` as one field, and those rows would vanish without a word."""
    text = table.select_dtypes(exclude="number")
    if text.empty:
        return
    spans = text.apply(lambda column: column.map(lambda v: isinstance(v, str) and ("\n" in v or "\r" in v))).to_numpy(bool)
    if spans.any():
        row = int(np.argmax(spans.any(axis=1)))
        raise ValueError(f"a quoted field spans several lines from data row {int(table.index[row]) + 1} "
                         "(an unmatched '\"'?); remove the stray quote")


def write_joint_csv(path: str | Path, t: ArrayLike, names: Sequence[str], q: ArrayLike, dq: ArrayLike | None,
                    effort: ArrayLike) -> None:
    """Write samples as a CSV log (``t``, ``q_*``, ``dq_*`` if given, ``tau_*``), atomically.

    Floats are written in their shortest exact form, so reading them back is exact.

    Raises
    ------
    ValueError
        Shapes disagree, names repeat, or ``t`` is invalid.
    """
    t, names, q, dq, effort = check_joint_arrays(t, names, q, dq, effort)
    columns = {"t": t}
    for prefix, values in (("q", q), ("dq", dq), ("tau", effort)):
        if values is not None:
            columns.update({f"{prefix}_{name}": values[:, i] for i, name in enumerate(names)})
    write_columns_csv(path, columns)


def write_columns_csv(path: str | Path, columns: Mapping[str, ArrayLike]) -> None:
    """Write named columns of equal length as a CSV with a header, atomically; floats in their
    shortest exact form, so reading them back is exact."""
    import pandas as pd

    table = pd.DataFrame(dict(columns))
    with atomic_output(path) as stream:
        table.to_csv(stream, index=False, quoting=csv.QUOTE_MINIMAL, lineterminator="\n")
