"""CDR (XCDR1) encoding and decoding of ``sensor_msgs/msg/JointState`` payloads.

A payload is a 4-byte encapsulation header (``00 01`` little endian, ``00 00`` big endian, then
two option bytes) followed by the message in plain CDR::

    int32 sec, uint32 nanosec, string frame_id, string[] name,
    float64[] position, float64[] velocity, float64[] effort

Strings and sequences start with a uint32 count aligned to 4 bytes (a string's count includes its
terminating NUL); float64 elements are aligned to 8 bytes. Alignment is relative to the byte
after the encapsulation header, and an empty sequence has no element and so no padding.

:func:`parse_layout` reads one payload and returns where its fields are. Payloads of equal length
whose layout-defining bytes (:attr:`JointStateLayout.key_spans`) are equal share that layout, so
:func:`layout_dtype` lets numpy decode any number of them at once; :func:`decode` is the generic
per-message decoder built on the same parser.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident.errors import LogFormatError

#: Payload offset that CDR alignment is relative to (the end of the encapsulation header).
ORIGIN = 4
_BYTE_ORDERS = {0x00: ">", 0x01: "<"}  # encapsulation kinds CDR_BE and CDR_LE (XCDR1)


class PayloadError(LogFormatError):
    """One message payload cannot be decoded as a JointState (counted and skipped by readers)."""


@dataclass(frozen=True)
class Float64Span:
    """Where a float64 sequence is: payload offsets of its count word and elements, and the count."""

    count_at: int
    offset: int
    count: int


@dataclass(frozen=True)
class JointStateLayout:
    """Field positions of one JointState payload, shared by payloads with equal key bytes.

    Attributes
    ----------
    byteorder
        ``"<"`` or ``">"``.
    names
        The joint names, in message order.
    position, velocity, effort
        The float64 sequences (``count == 0`` when the message leaves one empty).
    key_spans
        ``(start, stop)`` byte ranges that determine the layout: the encapsulation header, the
        frame id, the names and the three sequence counts (padding and values excluded).
    size
        Bytes the message occupies, header included (trailing padding may follow).
    """

    byteorder: str
    names: tuple[str, ...]
    position: Float64Span
    velocity: Float64Span
    effort: Float64Span
    key_spans: tuple[tuple[int, int], ...]
    size: int


class _Cursor:
    """Sequential reader of CDR primitives with bounds checks."""

    def __init__(self, data: bytes | memoryview | NDArray[np.uint8], byteorder: str) -> None:
        self.data = data
        self.length = len(data)
        self.pos = ORIGIN
        self._u32 = struct.Struct(byteorder + "I")

    def _need(self, size: int) -> None:
        if self.pos + size > self.length:
            raise PayloadError(
                f"JointState payload ends early: needs {size} bytes at offset {self.pos}, "
                f"has {self.length}; the message is cut short or not a JointState"
            )

    def align(self, size: int) -> None:
        self.pos += -(self.pos - ORIGIN) % size

    def uint32(self) -> int:
        self.align(4)
        self._need(4)
        (value,) = self._u32.unpack_from(self.data, self.pos)
        self.pos += 4
        return value

    def string(self) -> str:
        size = self.uint32()
        self._need(size)
        raw = bytes(self.data[self.pos : self.pos + size])
        self.pos += size
        if size and raw[-1] != 0:
            raise PayloadError(f"CDR string ending at offset {self.pos} lacks its NUL terminator")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise PayloadError(f"CDR string at offset {self.pos - size} is not UTF-8: {exc.reason}") from None

    def float64_span(self) -> Float64Span:
        count = self.uint32()
        count_at = self.pos - 4
        if count:
            self.align(8)
            self._need(8 * count)
        span = Float64Span(count_at, self.pos, count)
        self.pos += 8 * count
        return span


def parse_layout(payload: bytes | memoryview | NDArray[np.uint8]) -> tuple[int, int, JointStateLayout]:
    """Parse one JointState payload.

    Parameters
    ----------
    payload
        The message bytes, encapsulation header included.

    Returns
    -------
    sec, nanosec, layout
        The header stamp and the field positions.

    Raises
    ------
    PayloadError
        The payload is not an XCDR1 JointState (bad header, counts beyond its end, bad strings).
    """
    if len(payload) < ORIGIN + 12:
        raise PayloadError(f"JointState payload of {len(payload)} bytes is too short")
    byteorder = _BYTE_ORDERS.get(payload[1]) if payload[0] == 0 else None
    if byteorder is None:
        raise PayloadError(
            f"unsupported CDR encapsulation {bytes(payload[:2]).hex()}; expected XCDR1 (0000 or 0001)"
        )
    sec, nanosec = struct.unpack_from(byteorder + "iI", payload, ORIGIN)
    cursor = _Cursor(payload, byteorder)
    cursor.pos = ORIGIN + 8
    cursor.string()  # frame_id
    count = cursor.uint32()
    if count > (cursor.length - cursor.pos) // 4:
        raise PayloadError(f"JointState claims {count} names, more than its {cursor.length} bytes hold")
    names = tuple(cursor.string() for _ in range(count))
    position, velocity, effort = (cursor.float64_span() for _ in range(3))
    keys = ((0, ORIGIN), (ORIGIN + 8, position.count_at + 4),
            (velocity.count_at, velocity.count_at + 4), (effort.count_at, effort.count_at + 4))
    layout = JointStateLayout(byteorder, names, position, velocity, effort, keys, cursor.pos)
    return sec, nanosec, layout


def layout_dtype(layout: JointStateLayout, base: int, itemsize: int) -> np.dtype:
    """A numpy structured dtype that reads ``sec``, ``nanosec`` and the float64 sequences.

    Parameters
    ----------
    layout
        The shared layout.
    base
        Byte offset of the payload within each item.
    itemsize
        Bytes per item (record stride).
    """
    order = layout.byteorder
    fields: dict[str, tuple[object, int]] = {
        "sec": (np.dtype(order + "i4"), base + ORIGIN),
        "nanosec": (np.dtype(order + "u4"), base + ORIGIN + 4),
    }
    for name in ("position", "velocity", "effort"):
        span: Float64Span = getattr(layout, name)
        if span.count:
            fields[name] = (np.dtype((order + "f8", (span.count,))), base + span.offset)
    return np.dtype({
        "names": list(fields),
        "formats": [f for f, _ in fields.values()],
        "offsets": [o for _, o in fields.values()],
        "itemsize": itemsize,
    })


def decode(
    payload: bytes | memoryview | NDArray[np.uint8],
) -> tuple[int, int, JointStateLayout, list[NDArray[np.float64]]]:
    """Decode one JointState payload (the generic per-message path).

    Returns
    -------
    sec, nanosec, layout, [position, velocity, effort]
        The sequences as float64 arrays (empty when the message leaves them empty).

    Raises
    ------
    PayloadError
        As :func:`parse_layout`.
    """
    sec, nanosec, layout = parse_layout(payload)
    dtype = np.dtype(layout.byteorder + "f8")
    arrays = [
        np.frombuffer(payload, dtype, span.count, span.offset).astype(np.float64)
        for span in (layout.position, layout.velocity, layout.effort)
    ]
    return sec, nanosec, layout, arrays


def encode_template(names: tuple[str, ...], counts: tuple[int, int, int], frame_id: str = "") -> bytes:
    """A little-endian JointState payload with zero stamp and zero values.

    Parameters
    ----------
    names
        Joint names.
    counts
        Element counts of position, velocity and effort.
    frame_id
        Header frame id.

    Fill many messages at once with :func:`parse_layout` and :func:`layout_dtype`.
    """
    out = bytearray(b"\x00\x01\x00\x00")

    def pad(size: int) -> None:
        out.extend(bytes(-(len(out) - ORIGIN) % size))

    def string(text: str) -> None:
        raw = text.encode("utf-8") + b"\x00"
        pad(4)
        out.extend(struct.pack("<I", len(raw)) + raw)

    out.extend(struct.pack("<iI", 0, 0))
    string(frame_id)
    pad(4)
    out.extend(struct.pack("<I", len(names)))
    for name in names:
        string(name)
    for count in counts:
        pad(4)
        out.extend(struct.pack("<I", count))
        if count:
            pad(8)
            out.extend(bytes(8 * count))
    return bytes(out)
