"""Write joint samples as a rosbag2-style MCAP file of ``sensor_msgs/msg/JointState`` (CDR).

Written through :func:`ident.files.outputs.atomic_output`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer
from numpy.typing import ArrayLike

from ident.files.outputs import atomic_output
from ident.logs import cdr
from ident.logs.cleaning import check_joint_arrays

#: The schema text rosbag2 stores: the type, then each dependency after a line of 80 "=".
JOINT_STATE_MSGDEF = "\n".join([
    "std_msgs/Header header",
    "string[] name",
    "float64[] position",
    "float64[] velocity",
    "float64[] effort",
    "=" * 80,
    "MSG: std_msgs/Header",
    "builtin_interfaces/Time stamp",
    "string frame_id",
    "=" * 80,
    "MSG: builtin_interfaces/Time",
    "int32 sec",
    "uint32 nanosec",
    "",
])
#: QoS rosbag2 records for a joint_state_broadcaster publisher (reliable, volatile, keep last).
_QOS = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 2147483647\n"
        "    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
        "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  avoid_ros_namespace_conventions: false")
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def split_stamps(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Seconds as ``(sec, nanosec)`` integer arrays, rounded to the nearest nanosecond."""
    sec = np.floor(t)
    nanosec = np.rint((t - sec) * 1e9).astype(np.int64)
    carry = nanosec >= 10**9
    return sec.astype(np.int64) + carry, np.where(carry, nanosec - 10**9, nanosec)


def write_joint_states_mcap(
    path: str | Path,
    t: ArrayLike,
    names: Sequence[str],
    q: ArrayLike,
    dq: ArrayLike | None,
    effort: ArrayLike,
    topic: str = "/joint_states",
    compression: str = "zstd",
) -> None:
    """Write samples as JointState messages on one topic of a rosbag2-style MCAP file.

    Profile ``ros2``, schema ``sensor_msgs/msg/JointState`` (``ros2msg`` text with its
    dependencies, as rosbag2 writes it), little-endian CDR messages in chunks. Header stamp,
    log time and publish time are ``t`` rounded to the nanosecond. The file is written atomically.

    Parameters
    ----------
    path
        Output file (``.mcap``).
    t
        ``(N,)`` seconds, finite and non-negative (need not be sorted).
    names
        The ``n`` joint names.
    q, dq, effort
        ``(N, n)`` positions, velocities (``None``: messages carry no velocity) and efforts.
    topic
        Topic name.
    compression
        ``"zstd"``, ``"lz4"`` or ``"none"``.

    Raises
    ------
    ValueError
        Shapes disagree, or ``t`` or ``compression`` is invalid.
    """
    t, names, q, dq, effort = check_joint_arrays(t, names, q, dq, effort)
    if compression not in _COMPRESSION:
        raise ValueError(f"compression {compression!r} not supported; use one of {', '.join(_COMPRESSION)}")
    if t.size and t.max() >= 2**31:
        raise ValueError("t must be below 2**31 s (int32 seconds of builtin_interfaces/Time)")
    n = len(names)
    template = cdr.encode_template(names, (n, n if dq is not None else 0, n))
    _, _, layout = cdr.parse_layout(template)
    flat = np.tile(np.frombuffer(template, np.uint8), t.size)
    items = flat.view(cdr.layout_dtype(layout, 0, len(template)))
    sec, nanosec = split_stamps(t)
    items["sec"], items["nanosec"], items["position"], items["effort"] = sec, nanosec, q, effort
    if dq is not None:
        items["velocity"] = dq
    payloads = memoryview(flat)
    stamps = (sec * 10**9 + nanosec).tolist()
    size = len(template)
    with atomic_output(path) as stream:
        writer = Writer(stream, compression=_COMPRESSION[compression])
        writer.start(profile="ros2", library="ident")
        schema = writer.register_schema("sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_MSGDEF.encode())
        channel = writer.register_channel(topic, "cdr", schema, {"offered_qos_profiles": _QOS})
        for i, stamp in enumerate(stamps):
            writer.add_message(channel, stamp, bytes(payloads[i * size : (i + 1) * size]), stamp, i % 2**32)
        writer.finish()
