"""Benchmark: reading a rosbag2-style MCAP log of JointState messages, ident against two peers.

The log: 10 min at 1 kHz, 7 joints (600 000 ``sensor_msgs/msg/JointState`` messages with
position, velocity and effort), zstd chunks, epoch header stamps, written by ident's own
:func:`ident.logs.write_joint_states_mcap` into a rosbag2 directory (the ``.mcap`` file and a
``metadata.yaml`` as rosbag2 writes it, which the rosbags reader requires), cached under
``build/bench``.

Readers, each producing ``t`` (s) and ``q``, ``dq``, ``effort`` arrays ``(N, 7)`` in the requested
joint order, in the same run and interleaved round by round so that machine load hits all alike:

* ident: :func:`ident.logs.read_log` (vectorised decoding of whole chunks, then cleaning).
* mcap_ros2 (PyPI ``mcap-ros2-support``): ``make_reader(..., decoder_factories=[DecoderFactory()])
  .iter_decoded_messages``, each message's arrays copied into preallocated arrays.
* rosbags: ``rosbags.highlevel.AnyReader`` on the bag directory (rosbag2 reader, MCAP storage),
  ``deserialize`` per message, copied the same way.

Every reader's arrays are checked against the data that was written: ``q``, ``dq`` and
``effort`` bit for bit, ``t`` within one unit in the last place (the peers convert the stamps
as ``sec + nanosec * 1e-9``, ident as the double nearest the stamp). Prints min and median wall
times over the rounds and one ``ratio X`` line per peer (X > 1: ident is faster; target ≥ 20
against mcap_ros2).

Run: ``make bench`` or ``.venv/bin/python bench/read.py [--rounds N]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ident.logs import read_log, write_joint_states_mcap  # noqa: E402

RATE_HZ = 1000
DURATION_S = 600
JOINTS = tuple(f"joint_{k}" for k in range(1, 8))
TOPIC = "/joint_states"
START_S = 1_700_000_000  # epoch seconds, as a robot's clock stamps its messages
BAG = ROOT / "build" / "bench" / "read_10min_1khz_7j_zstd"
MCAP_FILE = BAG / f"{BAG.name}_0.mcap"
TARGET_MCAP_ROS2 = 20.0

Arrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def samples() -> Arrays:
    """The log's content: seeded, smooth positions, their velocities and noisy efforts."""
    rng = np.random.default_rng(0)
    n = RATE_HZ * DURATION_S
    t = START_S + np.arange(n) / RATE_HZ
    rel = t - START_S
    w = 2 * np.pi * rng.uniform(0.05, 0.5, len(JOINTS))
    amp = rng.uniform(0.5, 1.5, len(JOINTS))
    q = amp * np.sin(np.outer(rel, w))
    dq = amp * w * np.cos(np.outer(rel, w))
    effort = 10 * q + rng.normal(0.0, 0.1, q.shape)
    return t, q, dq, effort


def write_bag(t: np.ndarray, q: np.ndarray, dq: np.ndarray, effort: np.ndarray) -> None:
    """The MCAP file through ident's writer, and the ``metadata.yaml`` rosbag2 puts beside it."""
    BAG.mkdir(parents=True, exist_ok=True)
    write_joint_states_mcap(MCAP_FILE, t, JOINTS, q, dq, effort, TOPIC, "zstd")
    with open(MCAP_FILE, "rb") as stream:  # rosbag2 records the channel's QoS in both places
        (channel,) = make_reader(stream).get_summary().channels.values()
    start_ns = int(round(t[0] * 1e9))
    duration_ns = int(round((t[-1] - t[0]) * 1e9))
    info = {
        "version": 5, "storage_identifier": "mcap", "relative_file_paths": [MCAP_FILE.name],
        "duration": {"nanoseconds": duration_ns}, "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": len(t),
        "topics_with_message_count": [{
            "topic_metadata": {"name": TOPIC, "type": "sensor_msgs/msg/JointState", "serialization_format": "cdr",
                               "offered_qos_profiles": channel.metadata["offered_qos_profiles"]},
            "message_count": len(t),
        }],
        "compression_format": "", "compression_mode": "",
        "files": [{"path": MCAP_FILE.name, "starting_time": {"nanoseconds_since_epoch": start_ns},
                   "duration": {"nanoseconds": duration_ns}, "message_count": len(t)}],
    }
    (BAG / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))


class Columns:
    """Preallocated output of a per-message reader, reordering joints by name when needed."""

    def __init__(self, n: int) -> None:
        self.sec = np.empty(n, np.int64)
        self.nanosec = np.empty(n, np.int64)
        self.q, self.dq, self.effort = (np.empty((n, len(JOINTS))) for _ in range(3))
        self.count = 0
        self._names: list[str] = []
        self._idx: list[int] | None = None

    def add(self, sec: int, nanosec: int, names, position, velocity, effort) -> None:  # noqa: ANN001
        """Store one message (``names`` and the three sequences as the library returns them)."""
        if names != self._names:  # a new joint layout: where the requested joints are in it
            self._names = list(names)
            self._idx = None if self._names == list(JOINTS) else [self._names.index(j) for j in JOINTS]
        i = self.count
        self.sec[i], self.nanosec[i] = sec, nanosec
        if self._idx is None:
            self.q[i], self.dq[i], self.effort[i] = position, velocity, effort
        else:
            idx = self._idx
            self.q[i], self.dq[i], self.effort[i] = (np.asarray(x)[idx] for x in (position, velocity, effort))
        self.count += 1

    def arrays(self) -> Arrays:
        """``t`` in seconds and the three arrays, trimmed to the messages stored."""
        n = self.count
        return self.sec[:n] + self.nanosec[:n] * 1e-9, self.q[:n], self.dq[:n], self.effort[:n]


def read_ident() -> Arrays:
    """ident's reader (the bag directory, as a user would pass it)."""
    log = read_log(BAG, JOINTS, TOPIC)
    return log.t, log.q, log.dq, log.effort


def read_mcap_ros2() -> Arrays:
    """mcap + mcap-ros2-support decoded iteration."""
    with open(MCAP_FILE, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        counts = reader.get_summary().statistics.channel_message_counts
        out = Columns(sum(counts.values()))
        for _, _, _, msg in reader.iter_decoded_messages(topics=[TOPIC]):
            stamp = msg.header.stamp
            out.add(stamp.sec, stamp.nanosec, msg.name, msg.position, msg.velocity, msg.effort)
    return out.arrays()


def read_rosbags() -> Arrays:
    """rosbags' AnyReader on the rosbag2 directory (MCAP storage plugin)."""
    with AnyReader([BAG], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        connections = [c for c in reader.connections if c.topic == TOPIC]
        out = Columns(sum(c.msgcount for c in connections))
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = msg.header.stamp
            out.add(stamp.sec, stamp.nanosec, msg.name, msg.position, msg.velocity, msg.effort)
    return out.arrays()


def check(label: str, got: Arrays, want: Arrays) -> None:
    """Same arrays as written: ``t`` within 1 ulp, the rest bit for bit."""
    t, *rest = got
    t0, *rest0 = want
    if t.shape != t0.shape or np.any(np.abs(t - t0) > np.spacing(t0)):
        raise SystemExit(f"{label}: time stamps differ from the written log")
    for name, a, b in zip(("q", "dq", "effort"), rest, rest0):
        if not np.array_equal(a, b):
            raise SystemExit(f"{label}: {name} differs from the written log")


def main() -> None:
    """Write the log if it is not cached, time the readers, check their arrays, print ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="timing rounds (each reader once per round)")
    args = parser.parse_args()
    data = samples()
    if not (MCAP_FILE.is_file() and (BAG / "metadata.yaml").is_file()):
        write_bag(*data)
    readers: dict[str, Callable[[], Arrays]] = {
        "ident read_log": read_ident,
        "mcap_ros2 iter_decoded_messages": read_mcap_ros2,
        "rosbags AnyReader": read_rosbags,
    }
    times: dict[str, list[float]] = {label: [] for label in readers}
    for _ in range(args.rounds):
        for label, reader in readers.items():
            t0 = time.perf_counter()
            arrays = reader()
            times[label].append(time.perf_counter() - t0)
            check(label, arrays, data)
    n = len(data[0])
    print(f"{n} JointState messages ({DURATION_S // 60} min at {RATE_HZ} Hz, {len(JOINTS)} joints, zstd), "
          f"{MCAP_FILE.stat().st_size / 2**20:.1f} MiB: {MCAP_FILE.relative_to(ROOT)}")
    print(f"every reader returned the written arrays (q, dq, effort bit for bit, t within 1 ulp); {args.rounds} rounds")
    for label, ts in times.items():
        print(f"  {label:34s} min {min(ts):7.3f} s  median {statistics.median(ts):7.3f} s  "
              f"({n / min(ts) / 1e3:8.1f} k messages/s)")
    ours = times["ident read_log"]
    for label, ts in times.items():
        if label == "ident read_log":
            continue
        ratio = min(ts) / min(ours)
        target = f", target ≥ {TARGET_MCAP_ROS2:g}: {'met' if ratio >= TARGET_MCAP_ROS2 else 'NOT met'}" \
            if label.startswith("mcap_ros2") else ""
        print(f"ident vs {label}: ratio {ratio:.1f} (min/min; median/median "
              f"{statistics.median(ts) / statistics.median(ours):.1f}){target}")


if __name__ == "__main__":
    main()
