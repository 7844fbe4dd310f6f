"""MCAP bytes to records: chunk decompression with its sanity checks, the walk over a chunk's
records, the numpy views that let :mod:`ident.logs.mcap_reader` decode runs of message
records of equal length together, and the decoding of one Foxglove JSON payload (CDR payloads:
:mod:`ident.logs.cdr`).

Every function here raises :class:`Corrupt` (or another of :data:`CORRUPT`) for bytes that
cannot be a valid record; the reader then skips the enclosing chunk with a warning.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from numpy.typing import NDArray

from ident.logs import cdr

RECORD_HEADER = struct.Struct("<BQ")
CHUNK_HEADER = struct.Struct("<QQQII")  # start and end time, uncompressed size and CRC, compression name length
MESSAGE = int(Opcode.MESSAGE)
MESSAGE_HEADER = 22  # channel id u16, sequence u32, log time u64, publish time u64
PAYLOAD = 9 + MESSAGE_HEADER  # payload offset within a message record
MAX_CHUNK = 1 << 30  # larger claims are corruption, not data

try:
    import zstandard
except ImportError:  # pragma: no cover - mcap depends on it
    zstandard = None
try:
    import lz4.frame as lz4_frame
except ImportError:  # pragma: no cover - mcap depends on it
    lz4_frame = None

#: Errors that mean "these bytes are corrupt" (as opposed to a bug or a usage error); lz4 reports
#: corrupt frames as RuntimeError.
CORRUPT = (EndOfFile, McapError, struct.error, ValueError, OverflowError, IndexError, KeyError,
           RuntimeError, MemoryError) + ((zstandard.ZstdError,) if zstandard else ())


class Corrupt(ValueError):
    """Bytes that cannot be a valid record; the enclosing chunk is skipped."""


class _ExactStream(ReadDataStream):
    """mcap's record stream, but a short read is an error instead of truncated data."""

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def parse(record: type, body: bytes | memoryview) -> Any:
    """The ``mcap`` record of type ``record`` in ``body``, a short body being an error."""
    return record.read(_ExactStream(io.BytesIO(body)))


class MissingCodec(Exception):
    """The chunk's compression (the message) is known but its Python package is not installed."""


def chunk_data(body: memoryview) -> bytes:
    """The decompressed records of a chunk record's ``body``, their CRC checked when it has one.

    Raises
    ------
    Corrupt
        Fields or sizes that cannot be right (claims beyond the record or above
        :data:`MAX_CHUNK`, which would make decompression allocate absurd amounts of memory;
        frames are never decompressed beyond the size the chunk claims), an unknown
        compression, or a CRC mismatch.
    MissingCodec
        zstd or lz4 chunks without the package to decompress them.
    """
    _, _, size, crc, name_length = CHUNK_HEADER.unpack_from(body)
    at = CHUNK_HEADER.size + name_length
    compression = str(body[CHUNK_HEADER.size : at], "utf-8")
    (length,) = struct.unpack_from("<Q", body, at)
    records = body[at + 8 : at + 8 + length]
    if len(records) != length:
        raise Corrupt(f"its records claim {length} bytes, the record holds {len(records)}")
    if size > MAX_CHUNK:
        raise Corrupt(f"claims {size} uncompressed bytes")
    if compression == "zstd":
        if zstandard is None:
            raise MissingCodec(compression)
        claimed = zstandard.frame_content_size(records)
        if claimed > size:
            raise Corrupt(f"its zstd frame claims {claimed} bytes, the chunk {size}")
        data = zstandard.decompress(records, size)
    elif compression == "lz4":
        if lz4_frame is None:
            raise MissingCodec(compression)
        claimed = lz4_frame.get_frame_info(records)["content_size"]
        if claimed > size:
            raise Corrupt(f"its lz4 frame claims {claimed} bytes, the chunk {size}")
        decompressor = lz4_frame.LZ4FrameDecompressor()  # at most the chunk's size, even if the frame claims none
        data = decompressor.decompress(records, max_length=size)
        if not decompressor.eof:
            raise Corrupt(f"its lz4 frame holds more than the {size} bytes its header says")
    elif compression == "":
        data = bytes(records)  # a copy: the buffer is reused for the next chunk
    else:
        raise Corrupt(f"unknown compression {compression!r}")
    if len(data) != size:
        raise Corrupt(f"it holds {len(data)} bytes, its header says {size}")
    if crc != 0 and (actual := zlib.crc32(data)) != crc:
        raise Corrupt(f"its records' CRC is {actual:#010x}, its header says {crc:#010x}")
    return data


def scan_records(data: bytes) -> tuple[list[tuple[int, int, int]], list[tuple[int, int, int]]]:
    """Walk the records of a chunk.

    Returns
    -------
    runs
        ``(start, stride, count)``: ``count`` consecutive message records of equal length.
    others
        ``(opcode, body_start, length)`` of every other record.
    """
    size, position = len(data), 0
    runs: list[tuple[int, int, int]] = []
    others: list[tuple[int, int, int]] = []
    unpack = RECORD_HEADER.unpack_from
    while position < size:
        if size - position < 9:
            raise Corrupt(f"record header at byte {position} of the chunk is cut short")
        opcode, length = unpack(data, position)
        stride = 9 + length
        if position + stride > size:
            raise Corrupt(f"record at byte {position} of the chunk runs past its end")
        if opcode != MESSAGE:
            others.append((opcode, position + 9, length))
            position += stride
            continue
        if length < MESSAGE_HEADER:
            raise Corrupt(f"message record at byte {position} of the chunk is {length} bytes long")
        nxt = position + stride  # cheap test of the next record before asking numpy for a run
        if nxt + 9 <= size and data[nxt] == MESSAGE and unpack(data, nxt)[1] == length:
            count = _run_length(data, position, length)
        else:
            count = 1
        runs.append((position, stride, count))
        position += count * stride
    return runs, others


def _run_length(data: bytes, start: int, length: int) -> int:
    """How many message records of ``length`` follow each other from ``start`` (at least 2 known)."""
    stride = 9 + length
    most = (len(data) - start) // stride
    headers = np.dtype({"names": ["op", "len"], "formats": ["u1", "<u8"], "offsets": [0, 1], "itemsize": stride})
    count, window = 2, 16
    while count < most:
        take = min(window, most - count)
        found = np.ndarray((take,), headers, data, start + count * stride)
        same = (found["op"] == MESSAGE) & (found["len"] == length)
        if not same.all():
            return count + int(np.argmin(same))
        count, window = count + take, window * 8
    return min(count, most)


def expand(runs: list[tuple[int, int, int]]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Offsets and strides of every message record from ``(start, stride, count)`` runs."""
    starts, strides, counts = (np.array(column, np.int64) for column in zip(*runs, strict=True))
    within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    strides = np.repeat(strides, counts)
    return np.repeat(starts, counts) + within * strides, strides


def record_rows(buffer: NDArray[np.uint8], offsets: NDArray[np.int64], stride: int) -> NDArray[np.uint8]:
    """Records of equal length as an ``(k, stride)`` array: a view if they are contiguous."""
    first = int(offsets[0])
    if len(offsets) == 1 or (np.diff(offsets) == stride).all():
        return buffer[first : first + stride * len(offsets)].reshape(len(offsets), stride)
    return np.lib.stride_tricks.sliding_window_view(buffer, stride)[offsets]


def equal_bytes(rows: NDArray[np.uint8], first: int, spans: list[tuple[int, int]]) -> NDArray[np.bool_]:
    """Which rows hold the same bytes as row ``first`` in every ``(start, stop)`` column span.

    The spans are compared as the widest unsigned integers that tile them (the last one may
    overlap its neighbour): a few integer comparisons per row instead of one per byte.
    """
    fields: list[tuple[int, int]] = []  # (offset, bytes)
    for start, stop in spans:
        size = next((s for s in (8, 4, 2, 1) if stop - start >= s), 0)
        if size:
            fields += [(o, size) for o in range(start, stop - size + 1, size)]
            if (stop - start) % size:
                fields.append((stop - size, size))
    same = np.ones(len(rows), bool)
    if not fields:
        return same
    dtype = np.dtype({"names": [f"k{i}" for i in range(len(fields))], "formats": [f"u{size}" for _, size in fields],
                      "offsets": [offset for offset, _ in fields], "itemsize": rows.shape[1]})
    keys = np.ascontiguousarray(rows).view(dtype)[:, 0]
    for name in dtype.names:
        same &= keys[name] == keys[name][first]
    return same


def seconds(sec: NDArray[np.int64], nanosec: NDArray[np.int64]) -> NDArray[np.float64]:
    """Stamps in seconds: exactly the double nearest to the stamp while the nanosecond count fits
    a double (about 104 days), within one unit in the last place beyond."""
    total = sec * 10**9 + nanosec
    exact = np.abs(total) < 2**53
    return np.where(exact, total / 1e9, sec + nanosec / 1e9)


def log_times(rows: NDArray[np.uint8]) -> NDArray[np.uint64]:
    return np.ascontiguousarray(rows[:, 9 + 6 : 9 + 14]).view("<u8")[:, 0]


def json_joint_state(data: bytes) -> tuple[int, int, tuple[str, ...], list[NDArray[np.float64]]]:
    """Decode a Foxglove JSON JointState: header.stamp {sec, nanosec|nsec}, name, position, ..."""
    try:
        message = json.loads(data)
        stamp = (message.get("header") or {}).get("stamp") or {}
        sec, nanosec = int(stamp.get("sec", 0)), int(stamp.get("nanosec", stamp.get("nsec", 0)))
        names = tuple(message["name"])
        arrays = [np.array([np.nan if v is None else v for v in message.get(key) or []], np.float64)
                  for key in ("position", "velocity", "effort")]
    except (ValueError, TypeError, KeyError, AttributeError, RecursionError) as exc:
        raise cdr.PayloadError(f"not a JSON JointState: {type(exc).__name__}") from None
    if not all(isinstance(n, str) for n in names) or any(a.ndim != 1 for a in arrays):
        raise cdr.PayloadError("not a JSON JointState: name must be strings, values numbers")
    return sec, nanosec, names, arrays
