"""Read JointState messages of one topic from an MCAP file (rosbag2 CDR or Foxglove JSON).

The file is scanned record by record (the ``mcap`` library parses schema and channel records;
chunks are read into one buffer reused from chunk to chunk and decompressed from it), so memory
stays at one chunk plus the output, and a file cut short still yields every complete chunk
before the cut. Inside a decompressed chunk, message records of equal length are
found as runs with numpy; CDR payloads of equal layout are decoded together through one
structured dtype (see :mod:`.cdr`). Only messages in groups too small to pay for that, and JSON
messages, are decoded one by one.
"""

from __future__ import annotations

import collections
import contextlib
import io
import struct
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Callable, Iterator
from typing import Any, BinaryIO

import numpy as np
from mcap.opcode import Opcode
from mcap.records import Channel, Schema
from numpy.typing import NDArray

from ident.errors import LogFormatError
from ident.logs import cdr
from ident.logs.cleaning import NotStreamable, Samples, listing
from ident.logs.mcap_records import (
    CORRUPT, MissingCodec, PAYLOAD, RECORD_HEADER, chunk_data, equal_bytes, expand, log_times, json_joint_state, parse, record_rows,
    scan_records, seconds,
)

MAGIC = b"\x89MCAP0\r\n"
JOINT_STATE_TYPES = frozenset({"sensor_msgs/msg/JointState", "sensor_msgs/JointState"})
_OPCODES = frozenset(int(op) for op in Opcode)
_FAST_MIN = 4  # smaller groups of equal layout are decoded one message at a time
_TOPLEVEL_BATCH = 1 << 22  # bytes of un-chunked message records decoded together


@dataclass
class _Block:
    """Messages with one name list: time stamps and their float64 sequences."""

    order: NDArray[np.int64]
    sec: NDArray[np.int64]
    nanosec: NDArray[np.int64]
    log_time: NDArray[np.uint64]
    names: tuple[str, ...]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64] | None
    effort: NDArray[np.float64] | None


@dataclass
class _Part:
    """Requested joints of one block, in requested order."""

    order: NDArray[np.int64]
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64] | None
    effort: NDArray[np.float64]


@dataclass
class _Tally:
    """What the scan met besides the samples it kept; becomes notes and error messages."""

    topics: set[str] = field(default_factory=set)
    names_seen: set[str] = field(default_factory=set)
    other_names: Counter[tuple[str, ...]] = field(default_factory=Counter)
    no_effort: int = 0
    malformed: int = 0
    malformed_reason: str = ""  # why one (the first met) malformed message was rejected
    zero_stamp: int = 0
    no_velocity: int = 0
    used: int = 0
    chunks: int = 0
    unknown_records: Counter[int] = field(default_factory=Counter)


class _PerMessage:
    """Collects messages decoded one at a time and hands them on as blocks of equal names."""

    def __init__(self) -> None:
        self._groups: dict[tuple[tuple[str, ...], bool, bool], list[tuple]] = defaultdict(list)

    def add(self, order: int, sec: int, nanosec: int, log_time: int, names: tuple[str, ...],
            arrays: list[NDArray[np.float64]]) -> None:
        key = (names, arrays[1].size > 0, arrays[2].size > 0)
        self._groups[key].append((order, sec, nanosec, log_time, *arrays))

    def blocks(self) -> list[_Block]:
        out = []
        for (names, has_velocity, has_effort), rows in self._groups.items():
            order, sec, nanosec, log_time, position, velocity, effort = zip(*rows, strict=True)
            out.append(_Block(
                np.array(order, np.int64), np.array(sec, np.int64), np.array(nanosec, np.int64),
                np.array(log_time, np.uint64), names, np.stack(position),
                np.stack(velocity) if has_velocity else None, np.stack(effort) if has_effort else None,
            ))
        self._groups.clear()
        return out


def _count_problem(names: tuple[str, ...], position: int, velocity: int, effort: int) -> str:
    """How a message breaks JointState's rule (one position per name, one or no velocity and
    effort per name), or ``""``."""
    n = len(names)
    if position == n and velocity in (0, n) and effort in (0, n):
        return ""
    return f"{n} names but {position} positions, {velocity} velocities, {effort} efforts"


class _McapScan:
    """One pass over an MCAP file, keeping the requested joints of one topic."""

    def __init__(self, path: Path, joints: tuple[str, ...], topic: str) -> None:
        self.path, self.joints, self.topic = path, joints, topic
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.encodings: dict[int, str] = {}  # channel id -> "cdr" | "json", for the topic's channels
        self.tally = _Tally()
        self._buffer = bytearray()  # chunk records are read into it (_read_into_buffer)
        self.parts: list[_Part] = []
        self.notes: list[str] = []
        self.warnings: list[str] = []
        self.per_message = _PerMessage()
        self.batches = 0  # chunks and batches of top-level messages decoded so far

    # --- file level -------------------------------------------------------------------------

    def run(self, stream: BinaryIO, size: int) -> Iterator[None]:
        """Scan top-level records until the data section ends, the file ends or a record is cut;
        yields whenever decoded samples wait in ``parts``."""
        stream.seek(len(MAGIC))
        position, pending = len(MAGIC), bytearray()  # pending: un-chunked message records
        try:
            while True:
                header = stream.read(9)
                if len(header) < 9 or position + 9 + RECORD_HEADER.unpack(header)[1] > size:
                    self._truncated(position, size, header)
                    break
                opcode, length = RECORD_HEADER.unpack(header)
                if opcode == Opcode.MESSAGE:
                    pending += header + stream.read(length)
                    if len(pending) > _TOPLEVEL_BATCH:
                        self._chunk_records(bytes(pending), position, complete_chunk=False)
                        pending = bytearray()
                        yield
                    position += 9 + length
                    continue
                if pending:
                    self._chunk_records(bytes(pending), position, complete_chunk=False)
                    pending = bytearray()
                    yield
                if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                    return
                if opcode == Opcode.CHUNK:
                    body = self._read_into_buffer(stream, length)
                    if body is None:  # the file shrank while read
                        self._truncated(position, size, header)
                        break
                    self._chunk(body, position)
                    del body
                    yield
                elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                    body = stream.read(length)
                    try:
                        self._definition(opcode, body)
                    except LogFormatError:
                        raise
                    except CORRUPT as exc:
                        self._skip(position, length, exc, Opcode(opcode).name.lower() + " record")
                else:
                    if opcode not in _OPCODES:
                        self.tally.unknown_records[opcode] += 1
                    stream.seek(length, io.SEEK_CUR)
                position += 9 + length
        finally:
            self._buffer = bytearray()
        if pending:
            self._chunk_records(bytes(pending), position, complete_chunk=False)
            yield

    def _read_into_buffer(self, stream: BinaryIO, length: int) -> memoryview | None:
        """The next ``length`` bytes of ``stream`` in the buffer kept for chunk records (a view
        valid until the next call; no new memory per chunk: fresh buffers' pages cost a fault
        each, about 10 % of reading a zstd log), or ``None`` if the file ends before."""
        if len(self._buffer) < length:  # a new one (views of the old may live on), with room for chunks a bit larger
            self._buffer = bytearray(length + length // 8)
        view = memoryview(self._buffer)[:length]
        return view if stream.readinto(view) == length else None

    def read_summary(self, stream: BinaryIO, size: int) -> None:
        """Learn schemas and channels from the summary section, if the file has an intact footer.

        They are repeated there, so messages stay decodable when the chunk that defined them is
        corrupt. Any damage here is ignored: the data section is read on its own anyway.
        """
        footer_at = size - len(MAGIC) - 9 - 20
        if footer_at < len(MAGIC):
            return
        stream.seek(footer_at)
        tail = stream.read(9 + 20 + len(MAGIC))
        if tail[:9] != RECORD_HEADER.pack(Opcode.FOOTER, 20) or tail[-len(MAGIC):] != MAGIC:
            return
        (start,) = struct.unpack_from("<Q", tail, 9)
        if not len(MAGIC) < start < footer_at:
            return
        stream.seek(start)
        summary = stream.read(footer_at - start)
        try:
            _, others = scan_records(summary)
            for opcode, body, length in others:
                if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                    self._definition(opcode, summary[body : body + length])
        except CORRUPT:  # LogFormatError included: a damaged summary must not stop the read
            self.channels.clear()
            self.schemas.clear()
            self.encodings.clear()
            self.tally.topics.clear()

    def _truncated(self, position: int, size: int, header: bytes) -> None:
        lost = size - position
        cut = "an incomplete chunk" if header[:1] == bytes([Opcode.CHUNK]) else "an incomplete record"
        if lost:
            what = (f"the last {lost} bytes ({100 * lost / size:.1f}% of the file, from byte {position}) "
                    f"are {cut} and were skipped")
        else:
            what = "it ends without a footer (the recorder did not close it)"
        self.warnings.append(f"{self.path.name} is truncated: {what}; read the {self.tally.chunks} "
                             "complete chunks before the cut")
        self.notes.append(f"file truncated: lost its last {lost} bytes ({100 * lost / size:.1f}%); "
                          f"read {self.tally.chunks} complete chunks")

    def _definition(self, opcode: int, body: bytes) -> None:
        """Register a Schema or Channel record; learn how the topic's channels are encoded."""
        if opcode == Opcode.SCHEMA:
            schema = parse(Schema, body)
            self.schemas[schema.id] = schema
            return
        channel = parse(Channel, body)
        self.channels[channel.id] = channel
        self.encodings.pop(channel.id, None)
        self.tally.topics.add(channel.topic)
        if channel.topic != self.topic:
            return
        schema = self.schemas.get(channel.schema_id)
        schema_name = schema.name if schema else "no schema"
        if channel.message_encoding == "json":
            self.encodings[channel.id] = "json"
        elif channel.message_encoding == "cdr" and schema_name in JOINT_STATE_TYPES:
            self.encodings[channel.id] = "cdr"
        else:
            raise LogFormatError(
                f"topic '{self.topic}' in {self.path.name} has type {schema_name!r} in encoding "
                f"{channel.message_encoding!r}; ident reads sensor_msgs/msg/JointState in cdr or json"
            )

    def _chunk(self, body: memoryview, position: int) -> None:
        """Decompress one chunk record and decode its messages; skip it (with a warning) if corrupt."""
        try:
            data = chunk_data(body)
        except MissingCodec as exc:
            raise LogFormatError(f"{self.path.name} has {exc} chunks but the Python package for them is missing; "
                                 f"pip install {'zstandard' if str(exc) == 'zstd' else 'lz4'}") from None
        except CORRUPT as exc:
            self._skip(position, len(body), exc)
            return
        self._chunk_records(data, position, complete_chunk=True)

    def _skip(self, position: int, length: int, exc: BaseException, what: str = "chunk") -> None:
        """Warn about and note a corrupt record that is skipped."""
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        self.warnings.append(f"{what} at byte {position} of {self.path.name} is corrupt ({reason}); "
                             f"skipped its {length} bytes")
        self.notes.append(f"skipped a corrupt {what} of {length} bytes at byte {position}")

    # --- chunk level ------------------------------------------------------------------------

    def _chunk_records(self, data: bytes, position: int, complete_chunk: bool) -> None:
        """Decode the records of one decompressed chunk (or of a batch of top-level messages)."""
        try:
            runs, others = scan_records(data)
            for opcode, start, length in others:
                if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                    self._definition(opcode, data[start : start + length])
        except LogFormatError:
            raise
        except CORRUPT as exc:
            self._skip(position, len(data), exc)
            return
        self.tally.chunks += complete_chunk
        self.batches += 1
        if not self.encodings or not runs:
            return
        buffer = np.frombuffer(data, np.uint8)
        offsets, strides = expand(runs)
        channel = buffer[offsets + 9].astype(np.uint16) | (buffer[offsets + 10].astype(np.uint16) << 8)
        wanted = np.fromiter(self.encodings, np.uint16)
        keep = channel == wanted[0] if len(wanted) == 1 else np.isin(channel, wanted)
        if not keep.all():
            offsets, strides, channel = offsets[keep], strides[keep], channel[keep]
        if not len(offsets):
            return
        base = self.batches << 32  # order = batch number, then offset: file order
        groups = (strides << 16) | channel  # records of one length on one channel
        # The usual chunk holds one topic's records of one length: no sort needed to find that out.
        single = bool((groups == groups[0]).all())
        for group in [int(groups[0])] if single else np.unique(groups).tolist():
            stride, channel_id = group >> 16, group & 0xFFFF
            mine = offsets if single else offsets[groups == group]
            rows = record_rows(buffer, mine, stride)
            if self.encodings[channel_id] == "cdr":
                self._cdr_rows(rows, base + mine)
            else:
                self._json_rows(rows, base + mine)
        for block in self.per_message.blocks():
            self._select(block)

    def _cdr_rows(self, rows: NDArray[np.uint8], order: NDArray[np.int64]) -> None:
        """Decode CDR message records of equal length, grouped by layout."""
        log_time = log_times(rows)
        if len(rows) < _FAST_MIN:
            for i in range(len(rows)):
                self._one_cdr(rows[i, PAYLOAD:], int(order[i]), int(log_time[i]))
            return
        pending = np.ones(len(rows), bool)
        while pending.any():
            first = int(np.argmax(pending))
            try:
                _, _, layout = cdr.parse_layout(rows[first, PAYLOAD:])
            except cdr.PayloadError as exc:
                self._malformed(1, str(exc))
                pending[first] = False
                continue
            same = pending & equal_bytes(rows, first, [(PAYLOAD + a, PAYLOAD + b) for a, b in layout.key_spans])
            pending &= ~same
            counts = (layout.position.count, layout.velocity.count, layout.effort.count)
            if problem := _count_problem(layout.names, *counts):
                self._malformed(int(same.sum()), problem)
                continue
            pick = slice(None) if same.all() else same  # all, usually: views, no copy of the rows
            items = rows[pick].view(cdr.layout_dtype(layout, PAYLOAD, rows.shape[1]))[:, 0]
            self._select(_Block(
                order[pick], items["sec"].astype(np.int64), items["nanosec"].astype(np.int64),
                log_time[pick], layout.names, items["position"],
                items["velocity"] if counts[1] else None, items["effort"] if counts[2] else None,
            ))

    def _one_cdr(self, payload: NDArray[np.uint8], order: int, log_time: int) -> None:
        try:
            sec, nanosec, layout, arrays = cdr.decode(payload)
        except cdr.PayloadError as exc:
            self._malformed(1, str(exc))
            return
        self._add_one(order, sec, nanosec, log_time, layout.names, arrays)

    def _json_rows(self, rows: NDArray[np.uint8], order: NDArray[np.int64]) -> None:
        log_time = log_times(rows)
        for i in range(len(rows)):
            try:
                sec, nanosec, names, arrays = json_joint_state(rows[i, PAYLOAD:].tobytes())
            except cdr.PayloadError as exc:
                self._malformed(1, str(exc))
                continue
            self._add_one(int(order[i]), sec, nanosec, int(log_time[i]), names, arrays)

    def _add_one(self, order: int, sec: int, nanosec: int, log_time: int, names: tuple[str, ...],
                 arrays: list[NDArray[np.float64]]) -> None:
        if problem := _count_problem(names, *(a.size for a in arrays)):
            self._malformed(1, problem)
        elif not (-(1 << 31) <= sec < (1 << 31) and 0 <= nanosec < (1 << 32)):
            self._malformed(1, f"header stamp {sec} s {nanosec} ns is out of range")
        else:
            self.per_message.add(order, sec, nanosec, log_time, names, arrays)

    def _malformed(self, count: int, reason: str) -> None:
        self.tally.malformed += count
        self.tally.malformed_reason = self.tally.malformed_reason or reason

    def _select(self, block: _Block) -> None:
        """Keep the requested joints of a block, or count why it is not used."""
        count = len(block.order)
        self.tally.names_seen.update(block.names)
        index = {name: i for i, name in reversed(list(enumerate(block.names)))}
        if not all(j in index for j in self.joints):
            self.tally.other_names[block.names] += count
            return
        if block.effort is None:
            self.tally.no_effort += count
            return
        columns = [index[j] for j in self.joints]
        zero = (block.sec == 0) & (block.nanosec == 0) & (block.log_time != 0)  # stamp 0 at log time 0 is fine
        sec, nanosec = block.sec, block.nanosec
        if zero.any():
            self.tally.zero_stamp += int(zero.sum())
            logged = block.log_time.astype(np.int64)  # ns; < 2**63 for any date before 2262
            sec, nanosec = np.where(zero, logged // 10**9, sec), np.where(zero, logged % 10**9, nanosec)
        if block.velocity is None:
            self.tally.no_velocity += count
        self.tally.used += count

        def take(values: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
            return None if values is None else np.asarray(values[:, columns], dtype=np.float64)

        t = seconds(sec, nanosec)
        self.parts.append(_Part(block.order, t, take(block.position), take(block.velocity), take(block.effort)))

    # --- result -----------------------------------------------------------------------------

    def samples(self) -> Samples:
        """Assemble the kept samples in file order, or explain why there are none."""
        notes = self.finish_notes()
        order = np.concatenate([p.order for p in self.parts])
        order = None if (np.diff(order) > 0).all() else np.argsort(order, kind="stable")

        def stack(attribute: str) -> NDArray[np.float64]:
            """Concatenate one field in file order, releasing the parts' copies as it goes."""
            values = np.concatenate([getattr(p, attribute) for p in self.parts])
            for p in self.parts:
                setattr(p, attribute, None)
            return values if order is None else values[order]

        tally = self.tally
        dq = None
        if 0 < tally.no_velocity < tally.used:
            notes.append(f"velocity missing in {tally.no_velocity} of {tally.used} messages: dq omitted "
                         "(differentiate q instead)")
        elif tally.no_velocity == 0:
            dq = stack("dq")
        return Samples(stack("t"), stack("q"), dq, stack("effort"), notes)

    def take_block(self) -> Samples | None:
        """The samples decoded since the last call, in file order (``None`` if there are none).

        Raises
        ------
        NotStreamable
            Some messages carry velocities and others do not (decided over the whole file).
        """
        if not self.parts:
            return None
        parts = sorted(self.parts, key=lambda p: int(p.order[0]))
        self.parts = []
        order = np.concatenate([p.order for p in parts])
        if (np.diff(order) <= 0).any():
            sort = np.argsort(order, kind="stable")
        else:
            sort = None
        with_dq = {p.dq is not None for p in parts}
        if len(with_dq) > 1 or (self.tally.no_velocity and self.tally.no_velocity < self.tally.used):
            raise NotStreamable(f"{self.path.name}: velocities in some messages only")

        def stack(attribute: str) -> NDArray[np.float64]:
            values = np.concatenate([getattr(p, attribute) for p in parts])
            return values if sort is None else values[sort]

        return Samples(stack("t"), stack("q"), stack("dq") if True in with_dq else None, stack("effort"))

    def finish_notes(self) -> list[str]:
        """Notes on what the scan met besides the samples it kept, or why it kept none.

        Raises
        ------
        LogFormatError
            The topic is missing or no message could be used.
        """
        if not any(c.topic == self.topic for c in self.channels.values()):
            raise LogFormatError(f"topic '{self.topic}' not in {self.path.name}; topics present: "
                                 f"{listing(sorted(self.tally.topics))}")
        if not self.tally.used:
            raise LogFormatError(self._why_empty())
        tally, topic = self.tally, self.topic
        notes = list(self.notes)
        for names, count in tally.other_names.items():
            notes.append(f"ignored {count} messages on {topic} without all requested joints "
                         f"(they name {listing(names, 10)})")
        if tally.no_effort:
            notes.append(f"ignored {tally.no_effort} messages on {topic} without effort values")
        if tally.malformed:
            notes.append(f"skipped {tally.malformed} messages on {topic} that could not be decoded "
                         f"(e.g. {tally.malformed_reason})")
        if tally.zero_stamp:
            notes.append(f"used the MCAP log time for {tally.zero_stamp} messages whose header.stamp is 0")
        if tally.unknown_records:
            codes = ", ".join(f"0x{op:02x}" for op in sorted(tally.unknown_records))
            notes.append(f"skipped {sum(tally.unknown_records.values())} records of unknown type ({codes})")
        return notes

    def _why_empty(self) -> str:
        where = f"topic '{self.topic}' in {self.path.name}"
        missing = [j for j in self.joints if j not in self.tally.names_seen]
        if missing and self.tally.names_seen:
            return (f"joint(s) {listing(missing)} not on {where}; joints present: "
                    f"{listing(sorted(self.tally.names_seen))}")
        if self.tally.other_names:
            sets = "; ".join(f"[{listing(names, 10)}]" for names in self.tally.other_names)
            return (f"no message on {where} names all requested joints ({listing(self.joints)}); "
                    f"name sets present: {sets}")
        if self.tally.no_effort:
            return f"messages on {where} carry no effort values; ident needs joint torques or motor currents"
        if self.tally.malformed:
            return (f"none of the {self.tally.malformed} messages on {where} could be decoded as JointState "
                    f"(e.g. {self.tally.malformed_reason})")
        return f"{where} has no messages" + (" left in the readable part" if self.warnings else "")


def read_mcap(path: Path, joints: tuple[str, ...], topic: str) -> tuple[Samples, list[str]]:
    """Read the requested joints of JointState messages on ``topic``.

    Parameters
    ----------
    path
        An MCAP file.
    joints
        Joint names, in the order wanted.
    topic
        The JointState topic.

    Returns
    -------
    samples, warnings
        Uncleaned samples in file order (notes included), and warning messages for the caller to
        emit: parts of the file that could not be read (truncation, corrupt chunks).

    Raises
    ------
    LogFormatError
        Not an MCAP file, the topic or a joint is missing, or no message could be used.
    """
    scan = McapBlocks(path, joints, topic)
    with scan.open() as stream:
        scan.wrap(lambda: collections.deque(scan.scan.run(stream, scan.size), maxlen=0))
        return scan.wrap(scan.scan.samples), scan.scan.warnings


class McapBlocks:
    """Read an MCAP log chunk by chunk: :meth:`blocks` yields uncleaned samples in file order;
    afterwards ``notes`` and ``warnings`` are complete (as :func:`read_mcap` gives them)."""

    def __init__(self, path: Path, joints: tuple[str, ...], topic: str) -> None:
        self.path = path
        self.scan = _McapScan(path, joints, topic)
        self.size = 0
        self.position = 0
        self.notes: list[str] = []
        self.warnings: list[str] = []

    @contextlib.contextmanager
    def open(self) -> Iterator[BinaryIO]:
        """The file, checked to be MCAP, its summary read."""
        with open(self.path, "rb") as stream:
            self.size = stream.seek(0, io.SEEK_END)
            stream.seek(0)
            if stream.read(len(MAGIC)) != MAGIC:
                raise LogFormatError(f"{self.path.name} is not an MCAP file (it does not start with the MCAP magic bytes)")
            self.wrap(lambda: self.scan.read_summary(stream, self.size))
            yield stream

    def wrap(self, work: Callable[[], Any]) -> Any:
        """Run ``work``; a format error also names the parts of the file that could not be read."""
        try:
            return work()
        except LogFormatError as exc:
            if self.scan.warnings:
                raise LogFormatError(f"{exc} ({'; '.join(self.scan.warnings)})") from None
            raise

    def blocks(self) -> Iterator[Samples]:
        """Uncleaned samples, one block per chunk that held any.

        Raises
        ------
        LogFormatError
            As :func:`read_mcap`, once the file is read.
        NotStreamable
            Velocities are logged in some messages only.
        """
        with self.open() as stream:
            steps = self.scan.run(stream, self.size)
            while True:
                try:
                    self.wrap(lambda: next(steps))
                except StopIteration:
                    break
                self.position = stream.tell()
                block = self.scan.take_block()
                if block is not None:
                    yield block
            self.position = self.size
            self.notes = self.wrap(self.scan.finish_notes)
            self.warnings = self.scan.warnings
