"""ident.logs: MCAP/CSV reading and writing, cross-checked against rosbags and mcap's own writer."""

from __future__ import annotations

import collections
import hashlib
import io
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("rosbags")

from logs_builders import (
    TYPESTORE,
    joint_state,
    joint_states,
    stamps,
    string_message,
    write_foxglove_json,
    write_mcap,
    write_rosbags_bag,
)
from mcap.reader import make_reader

from ident.errors import LogFormatError, LogWarning
from ident.logs import JointLog, read_log, write_joint_csv, write_joint_states_mcap
from ident.logs.cleaning import clean
from ident.logs.mcap_reader import _McapScan
from ident.logs.mcap_records import chunk_data

ARM = tuple(f"joint_{i}" for i in range(1, 8))
GRIPPER = ("finger_joint_1", "finger_joint_2")


def make_samples(n: int = 2000, joints: int = 7, seed: int = 0, epoch: float = 1.7e9):
    """Irregular 1 kHz stamps on the nanosecond grid, random joint values."""
    rng = np.random.default_rng(seed)
    ns = int(epoch * 1e9) + np.cumsum(rng.integers(500_000, 1_500_000, n))
    t = ns / 1e9 if epoch < 1e6 else (ns // 10**9) + (ns % 10**9) / 1e9
    q = rng.uniform(-3, 3, (n, joints))
    dq = rng.normal(size=(n, joints))
    effort = rng.normal(scale=20, size=(n, joints))
    return t, q, dq, effort


def assert_log(log: JointLog, t, q, dq, effort) -> None:
    assert np.array_equal(log.t, t)
    assert np.array_equal(log.q, q)
    assert np.array_equal(log.effort, effort)
    if dq is None:
        assert log.dq is None
    else:
        assert np.array_equal(log.dq, dq)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --- round trips and independent writers --------------------------------------------------------


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_mcap_round_trip_is_exact(tmp_path, compression):
    t, q, dq, effort = make_samples(epoch=12.0)
    path = tmp_path / "log.mcap"
    write_joint_states_mcap(path, t, ARM, q, dq, effort, compression=compression)
    log = read_log(path, ARM)
    assert_log(log, t, q, dq, effort)
    assert log.joint_names == ARM and log.notes == () and log.path == str(path)
    assert not log.q.flags.writeable
    assert [p.name for p in tmp_path.iterdir()] == ["log.mcap"]  # no temporary file left


def test_csv_round_trip_is_exact(tmp_path):
    t, q, dq, effort = make_samples()
    path = tmp_path / "log.csv"
    write_joint_csv(path, t, ARM, q, dq, effort)
    assert_log(read_log(path, ARM), t, q, dq, effort)
    write_joint_csv(path, t, ARM, q, None, effort)  # overwrite atomically, without velocities
    assert_log(read_log(path, ARM), t, q, None, effort)
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]


@pytest.mark.parametrize("compressed", [False, True])
def test_rosbags_bag_reads_like_our_file(tmp_path, compressed):
    t, q, dq, effort = make_samples()
    theirs = write_rosbags_bag(tmp_path / "bag", t, ARM, q, dq, effort, compressed=compressed)
    ours = tmp_path / "ours.mcap"
    write_joint_states_mcap(ours, t, ARM, q, dq, effort)
    a, b = read_log(theirs, ARM), read_log(ours, ARM)
    assert_log(a, b.t, b.q, b.dq, b.effort)
    assert_log(a, t, q, dq, effort)
    assert_log(read_log(tmp_path / "bag", ARM), t, q, dq, effort)  # the bag directory works too


def test_our_file_decodes_with_rosbags(tmp_path):
    """Our writer's schema, channel and CDR payloads as an independent reader sees them."""
    from rosbags.rosbag2 import Reader

    t, q, dq, effort = make_samples(n=50)
    path = tmp_path / "ours.mcap"
    write_joint_states_mcap(path, t, ARM, q, dq, effort)
    with Reader(path) as reader:
        (connection,) = reader.connections
        assert (connection.topic, connection.msgtype) == ("/joint_states", "sensor_msgs/msg/JointState")
        messages = [TYPESTORE.deserialize_cdr(raw, connection.msgtype) for _, _, raw in reader.messages()]
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in messages] == stamps(t).tolist()
    assert np.array_equal([m.position for m in messages], q)
    assert np.array_equal([m.velocity for m in messages], dq)
    assert np.array_equal([m.effort for m in messages], effort)
    assert messages[0].name == list(ARM)
    with open(path, "rb") as stream:
        header = make_reader(stream).get_header()
        assert header.profile == "ros2"


def test_foxglove_json_mcap(tmp_path):
    t, q, dq, effort = make_samples(n=300)
    path = write_foxglove_json(tmp_path / "fox.mcap", t, ARM, q, dq, effort)
    assert_log(read_log(path, ARM), t, q, dq, effort)


def test_big_endian_cdr_and_unchunked_file(tmp_path):
    t, q, dq, effort = make_samples(n=100)
    messages = [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, effort, little_endian=False)]
    path = write_mcap(tmp_path / "be.mcap", messages, chunked=False)
    assert_log(read_log(path, ARM), t, q, dq, effort)


# --- joint selection -----------------------------------------------------------------------------


def test_reordered_names_and_extra_gripper_joint(tmp_path):
    t, q, dq, effort = make_samples(n=500, joints=9)
    logged = ARM[::-1] + GRIPPER  # arm joints in reverse order, gripper last
    path = tmp_path / "log.mcap"
    write_joint_states_mcap(path, t, logged, q, dq, effort)
    log = read_log(path, ARM)
    columns = [logged.index(j) for j in ARM]
    assert_log(log, t, q[:, columns], dq[:, columns], effort[:, columns])
    assert log.notes == ()


def test_two_publishers_with_different_name_sets(tmp_path):
    t, q, dq, effort = make_samples(n=600, joints=7)
    arm = joint_states(t, ARM, q, dq, effort)
    gripper = joint_states(t[::3] + 1e-4, GRIPPER, q[::3, :2], dq[::3, :2], effort[::3, :2])
    messages = sorted([("/joint_states", s, p) for s, p in arm + gripper], key=lambda m: m[1])
    path = write_mcap(tmp_path / "two.mcap", messages, chunk_size=8192)
    log = read_log(path, ARM)
    assert_log(log, t, q, dq, effort)
    assert log.notes == ("ignored 200 messages on /joint_states without all requested joints "
                         "(they name finger_joint_1, finger_joint_2)",)
    with pytest.raises(LogFormatError, match=r"no message .* names all requested joints .* name sets present"):
        read_log(path, ARM[:2] + GRIPPER[:1])


def test_varied_layouts_and_other_topics_in_one_chunk(tmp_path):
    """Equal-length messages of different layouts (frame ids), a few odd ones (the per-message
    path), /tf interleaved, and messages that break JointState's rules."""
    t, q, dq, effort = make_samples(n=400)
    frames = ["base", "arm0", "a_much_longer_frame_id"]
    messages = []
    for i, stamp in enumerate(stamps(t)):
        frame = frames[2] if i in (7, 300) else frames[i % 2]
        messages.append(("/joint_states", int(stamp), joint_state(int(stamp), ARM, q[i], dq[i], effort[i], frame)))
        messages.append(("/tf", int(stamp), string_message("x" * (i % 13))))
    broken = joint_state(int(stamps(t)[-1]) + 10**6, ARM, q[0, :3], dq[0], effort[0])  # 3 positions, 7 names
    messages += [("/joint_states", int(stamps(t)[-1]) + 10**6, broken), ("/joint_states", 0, b"\x00\x01\x00\x00junk")]
    path = write_mcap(tmp_path / "log.mcap", messages)
    log = read_log(path, ARM)
    assert_log(log, t, q, dq, effort)
    (note,) = log.notes
    assert note.startswith("skipped 2 messages on /joint_states that could not be decoded (e.g. ")
    assert "7 names but 3 positions, 7 velocities, 7 efforts" in note or "8 bytes is too short" in note


def test_velocity_in_some_messages_only(tmp_path):
    t, q, dq, effort = make_samples(n=100)
    messages = [("/joint_states", s, joint_state(s, ARM, q[i], dq[i] if i % 10 else [], effort[i]))
                for i, s in enumerate(stamps(t).tolist())]
    log = read_log(write_mcap(tmp_path / "log.mcap", messages), ARM)
    assert_log(log, t, q, None, effort)
    assert log.notes == ("velocity missing in 10 of 100 messages: dq omitted (differentiate q instead)",)


def test_no_velocity_gives_dq_none(tmp_path):
    t, q, _, effort = make_samples(n=200)
    messages = [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, None, effort)]
    path = write_mcap(tmp_path / "nov.mcap", messages)
    assert_log(read_log(path, ARM), t, q, None, effort)


def test_missing_effort_is_an_error(tmp_path):
    t, q, dq, _ = make_samples(n=20)
    path = write_mcap(tmp_path / "noe.mcap", [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, None)])
    with pytest.raises(LogFormatError, match="carry no effort values"):
        read_log(path, ARM)


def test_missing_topic_lists_topics(tmp_path):
    t, q, dq, effort = make_samples(n=20)
    messages = [("/robot/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, effort)]
    messages.append(("/tf", messages[-1][1], string_message("x")))
    path = write_mcap(tmp_path / "log.mcap", messages)
    with pytest.raises(LogFormatError) as error:
        read_log(path, ARM)
    assert str(error.value) == "topic '/joint_states' not in log.mcap; topics present: /robot/joint_states, /tf"
    assert read_log(path, ARM, topic="/robot/joint_states").t.size == 20


def test_missing_joint_lists_joints(tmp_path):
    t, q, dq, effort = make_samples(n=20, joints=2)
    path = tmp_path / "log.mcap"
    write_joint_states_mcap(path, t, ("a", "b"), q, dq, effort)
    with pytest.raises(LogFormatError) as error:
        read_log(path, ("a", "c"))
    assert str(error.value) == "joint(s) c not on topic '/joint_states' in log.mcap; joints present: a, b"


def test_wrong_message_type_is_an_error(tmp_path):
    messages = [("/joint_states", 1, string_message("x"))]
    path = write_mcap(tmp_path / "s.mcap", messages, schema_name="std_msgs/msg/String")
    with pytest.raises(LogFormatError, match="has type 'std_msgs/msg/String'"):
        read_log(path, ARM)


# --- time stamps and cleaning ----------------------------------------------------------------------


def test_irregular_stamps_kept_and_zero_stamp_uses_log_time(tmp_path):
    t, q, dq, effort = make_samples(n=300)
    messages = []
    for i, (stamp, _) in enumerate(joint_states(t, ARM, q, dq, effort)):
        header_stamp = 0 if i % 2 else stamp  # every other message has a zero header stamp
        messages.append(("/joint_states", stamp, joint_state(header_stamp, ARM, q[i], dq[i], effort[i])))
    path = write_mcap(tmp_path / "log.mcap", messages)
    log = read_log(path, ARM)
    assert_log(log, t, q, dq, effort)
    assert log.notes == ("used the MCAP log time for 150 messages whose header.stamp is 0",)
    assert np.ptp(np.diff(log.t)) > 5e-4  # irregular spacing preserved


def test_repeated_samples_and_stamps_dropped(tmp_path):
    t, q, dq, effort = make_samples(n=100)
    repeat = [10, 11, 50]  # rows equal to the previous one (a missed packet re-sent)
    q[repeat], effort[repeat] = q[np.subtract(repeat, 1)], effort[np.subtract(repeat, 1)]
    q[11], effort[11] = q[9], effort[9]
    t[70] = t[69]  # a repeated time stamp with new values
    path = tmp_path / "log.csv"
    write_joint_csv(path, t, ARM, q, dq, effort)
    log = read_log(path, ARM)
    keep = np.setdiff1d(np.arange(100), [*repeat, 70])
    assert_log(log, t[keep], q[keep], dq[keep], effort[keep])
    assert log.notes == ("dropped 3 repeated samples (missed packets)", "dropped 1 samples with a repeated time stamp")


def test_unsorted_stamps_are_sorted(tmp_path):
    t, q, dq, effort = make_samples(n=100)
    swap = np.arange(100)
    swap[[20, 21]] = [21, 20]
    path = tmp_path / "log.mcap"
    write_joint_states_mcap(path, t[swap], ARM, q[swap], dq[swap], effort[swap])
    log = read_log(path, ARM)
    assert_log(log, t, q, dq, effort)
    assert log.notes == ("sorted samples by time stamp (1 were out of order)",)


@pytest.mark.parametrize("suffix", [".mcap", ".csv"])
def test_garbage_rows_dropped(tmp_path, suffix):
    t, q, dq, effort = make_samples(n=100)
    q[3, 2], dq[5, 0], effort[7, 6], q[9, 1] = np.nan, np.inf, -np.inf, 1e100
    effort[11, 0] = 2e6
    path = tmp_path / f"log{suffix}"
    (write_joint_states_mcap if suffix == ".mcap" else write_joint_csv)(path, t, ARM, q, dq, effort)
    log = read_log(path, ARM)
    keep = np.setdiff1d(np.arange(100), [3, 5, 7, 9, 11])
    assert_log(log, t[keep], q[keep], dq[keep], effort[keep])
    assert log.notes == ("dropped 3 rows with NaN or infinite values",
                         "dropped 2 rows with absurd values (|x| > 1e+06)")


@pytest.mark.parametrize("suffix", [".mcap", ".csv"])
def test_single_sample_is_an_error(tmp_path, suffix):
    t, q, dq, effort = make_samples(n=1)
    path = tmp_path / f"log{suffix}"
    (write_joint_states_mcap if suffix == ".mcap" else write_joint_csv)(path, t, ARM, q, dq, effort)
    with pytest.raises(LogFormatError, match="has 1 usable sample"):
        read_log(path, ARM)


def test_csv_missing_columns_listed(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,q_a,tau_a,extra\n0,1,2,3\n1,2,3,4\n")
    with pytest.raises(LogFormatError) as error:
        read_log(path, ("a", "b"))
    assert str(error.value) == "log.csv lacks column(s) q_b, tau_b; columns present: t, q_a, tau_a, extra"
    log = read_log(path, ("a",))
    assert log.dq is None and np.array_equal(log.q, [[1], [2]])


def test_csv_non_numbers_become_nan_and_are_dropped(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,q_a,tau_a\n0,1,2\n1,oops,3\n2,3,4\n")
    log = read_log(path, ("a",))
    assert np.array_equal(log.t, [0, 2])
    assert log.notes == ("read 1 entries that are not numbers as NaN", "dropped 1 rows with NaN or infinite values")


# --- damaged files ---------------------------------------------------------------------------------


def chunk_spans(path: Path) -> list[tuple[int, int, int]]:
    """(start offset, length, last log time) of each chunk, from the file's summary."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    return [(c.chunk_start_offset, c.chunk_length, c.message_end_time) for c in summary.chunk_indexes]


@pytest.mark.parametrize("compression", ["", "zstd"])
def test_truncated_file_recovers_complete_chunks(tmp_path, compression):
    t, q, dq, effort = make_samples(n=3000)
    messages = [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, effort)]
    full = write_mcap(tmp_path / "full.mcap", messages, compression=compression, chunk_size=64 * 1024)
    spans = chunk_spans(full)
    assert len(spans) >= 4
    start, length, _ = spans[3]
    cut = start + length // 2
    path = tmp_path / "cut.mcap"
    path.write_bytes(full.read_bytes()[:cut])
    before = digest(path)
    with pytest.warns(LogWarning) as caught:
        log = read_log(path, ARM)
    kept = stamps(t) <= spans[2][2]
    assert_log(log, t[kept], q[kept], dq[kept], effort[kept])
    lost = cut - start
    message = str(caught[0].message)
    share = f"{100 * lost / cut:.1f}%"
    assert f"cut.mcap is truncated: the last {lost} bytes ({share} of the file, from byte {start})" in message
    assert "read the 3 complete chunks" in message
    assert log.notes[0].startswith(f"file truncated: lost its last {lost} bytes")
    assert digest(path) == before


def test_file_shrinking_while_read_keeps_complete_chunks(tmp_path):
    """The file ends inside a chunk that its size, taken when it was opened, still covered."""
    t, q, dq, effort = make_samples(n=3000)
    full = write_mcap(tmp_path / "full.mcap", [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, effort)],
                      compression="zstd", chunk_size=64 * 1024)
    start, length, _ = chunk_spans(full)[3]
    data = full.read_bytes()
    scan = _McapScan(full, ARM, "/joint_states")
    collections.deque(scan.run(io.BytesIO(data[: start + length // 2]), len(data)), maxlen=0)
    kept = stamps(t) <= chunk_spans(full)[2][2]
    assert_log(clean(scan.samples(), "full.mcap"), t[kept], q[kept], dq[kept], effort[kept])
    assert "read the 3 complete chunks before the cut" in scan.warnings[0]


def test_chunks_larger_than_the_ones_before_decode_exactly(tmp_path):
    """A later chunk larger than any before it (the buffer chunks are read into grows)."""
    t, q, dq, effort = make_samples(n=3000)
    messages = [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, effort)]
    text = np.random.default_rng(1).bytes(150_000).hex()  # 300 kB that zstd cannot shrink much
    messages.insert(2000, ("/log", messages[2000][1], string_message(text)))
    path = write_mcap(tmp_path / "log.mcap", messages, compression="zstd", chunk_size=16 * 1024)
    lengths = [length for _, length, _ in chunk_spans(path)]
    big = int(np.argmax(lengths))
    assert big > 0 and lengths[big] > 10 * max(lengths[:big])
    assert_log(read_log(path, ARM), t, q, dq, effort)


def test_unknown_chunk_compression_is_skipped_with_warning(tmp_path):
    t, q, dq, effort = make_samples(n=2000)
    path = write_mcap(tmp_path / "log.mcap", [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, effort)],
                      compression="lz4", chunk_size=16 * 1024)
    start, _, end_time = chunk_spans(path)[0]
    data = bytearray(path.read_bytes())
    name = data.index(b"lz4", start)
    data[name : name + 3] = b"xz9"
    path.write_bytes(bytes(data))
    with pytest.warns(LogWarning, match=f"chunk at byte {start} of log.mcap is corrupt \\(unknown compression 'xz9'\\)"):
        log = read_log(path, ARM)
    kept = stamps(t) > end_time
    assert_log(log, t[kept], q[kept], dq[kept], effort[kept])


def test_lz4_frame_without_size_is_not_inflated_beyond_its_chunk():
    """A hostile lz4 chunk (no content size in the frame, 2 MB claimed, 60 MB inside) is refused
    without decompressing more than the chunk claims."""
    import struct
    import tracemalloc

    import lz4.frame

    frame = lz4.frame.compress(bytes(60_000_000), store_size=False)
    name, claimed = b"lz4", 2_000_000
    body = struct.pack("<QQQII", 0, 0, claimed, 0, len(name)) + name + struct.pack("<Q", len(frame)) + frame
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match="holds more than the 2000000 bytes"):
            chunk_data(memoryview(body))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 3 * claimed


def test_file_without_footer_warns(tmp_path):
    t, q, dq, effort = make_samples(n=500)
    full = write_mcap(tmp_path / "full.mcap", [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, effort)],
                      chunk_size=16 * 1024)
    start, length, _ = chunk_spans(full)[-1]
    path = tmp_path / "cut.mcap"
    path.write_bytes(full.read_bytes()[: start + length])
    with pytest.warns(LogWarning, match="ends without a footer"):
        assert_log(read_log(path, ARM), t, q, dq, effort)


def test_corrupt_chunk_is_skipped_with_warning(tmp_path):
    """Also: the chunk lost holds the only in-data channel record; the summary's copy is used."""
    t, q, dq, effort = make_samples(n=8000)
    path = tmp_path / "log.mcap"
    write_joint_states_mcap(path, t, ARM, q, dq, effort)  # zstd chunks with CRCs
    start, length, end_time = chunk_spans(path)[0]
    data = bytearray(path.read_bytes())
    data[start + length - 100] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.warns(LogWarning, match=f"chunk at byte {start} of log.mcap is corrupt"):
        log = read_log(path, ARM)
    kept = stamps(t) > end_time
    assert 0 < kept.sum() < 8000
    assert_log(log, t[kept], q[kept], dq[kept], effort[kept])
    assert log.notes == (f"skipped a corrupt chunk of {length - 9} bytes at byte {start}",)


def test_other_formats_rejected(tmp_path):
    (tmp_path / "a.mcap").write_bytes(b"not an mcap")
    (tmp_path / "b.db3").write_bytes(b"SQLite format 3\x00" + bytes(100))
    (tmp_path / "c.txt").write_text("t,q_a\n")
    with pytest.raises(LogFormatError, match=r"a\.mcap is not an MCAP file"):
        read_log(tmp_path / "a.mcap", ("a",))
    with pytest.raises(LogFormatError, match="SQLite bag; convert it"):
        read_log(tmp_path / "b.db3", ("a",))
    with pytest.raises(LogFormatError, match=r"cannot tell the format of c\.txt"):
        read_log(tmp_path / "c.txt", ("a",))
    with pytest.raises(FileNotFoundError):
        read_log(tmp_path / "missing.mcap", ("a",))
    with pytest.raises(ValueError, match="distinct"):
        read_log(tmp_path / "a.mcap", ("a", "a"))
    with pytest.raises(TypeError, match="not the single string"):
        read_log(tmp_path / "a.mcap", "a")


def test_writer_validates_arrays(tmp_path):
    t, q, dq, effort = make_samples(n=10)
    with pytest.raises(ValueError, match="q must have shape"):
        write_joint_states_mcap(tmp_path / "x.mcap", t, ARM, q[:, :3], dq, effort)
    with pytest.raises(ValueError, match="compression 'bz2' not supported"):
        write_joint_states_mcap(tmp_path / "x.mcap", t, ARM, q, dq, effort, compression="bz2")
    with pytest.raises(ValueError, match="finite and non-negative"):
        write_joint_csv(tmp_path / "x.csv", -t, ARM, q, dq, effort)
    assert list(tmp_path.iterdir()) == []
    write_joint_csv(tmp_path / "new" / "x.csv", t, ARM, q, dq, effort)  # missing directories are created
    assert [p.name for p in (tmp_path / "new").iterdir()] == ["x.csv"]
    with pytest.raises(ValueError, match="is a file, not a directory"):
        write_joint_csv(tmp_path / "new" / "x.csv" / "y.csv", t, ARM, q, dq, effort)


spans = st.lists(st.tuples(st.integers(0, 40), st.integers(0, 21)), max_size=5)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spans=spans, first=st.integers(0, 29))
def test_record_keys_compared_as_words_equal_bytewise(seed, spans, first):
    """The reader's word-wise test of a layout's key bytes against a first record equals the
    byte-by-byte comparison, for spans of any length and alignment (overlapping tail words)."""
    from ident.logs.mcap_records import equal_bytes

    rng = np.random.default_rng(seed)
    rows = np.repeat(rng.integers(0, 256, (1, 64), dtype=np.uint8), 30, axis=0)
    flips = rng.integers(0, 30 * 64, rng.integers(0, 40))
    rows.reshape(-1)[flips] ^= rng.integers(1, 256, len(flips), dtype=np.uint8)  # some rows differ somewhere
    spans = [(a, min(a + n, 64)) for a, n in spans]
    expected = np.ones(len(rows), bool)
    for a, b in spans:
        expected &= (rows[:, a:b] == rows[first, a:b]).all(axis=1)
    assert np.array_equal(equal_bytes(rows, first, spans), expected)


# --- fuzz ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fuzz_seeds(tmp_path_factory) -> list[bytes]:
    """Small valid logs of each kind: ours (zstd, CRCs), rosbag2-like (plain or lz4, no CRCs),
    un-chunked, Foxglove JSON."""
    root = tmp_path_factory.mktemp("seeds")
    t, q, dq, effort = make_samples(n=60, seed=1)
    write_joint_states_mcap(root / "ours.mcap", t, ARM, q, dq, effort)
    messages = [("/joint_states", s, p) for s, p in joint_states(t, ARM, q, dq, effort)]
    write_mcap(root / "plain.mcap", messages, chunk_size=2048)
    write_mcap(root / "lz4.mcap", messages, chunk_size=2048, compression="lz4")
    write_mcap(root / "unchunked.mcap", messages[:20], chunked=False)
    write_foxglove_json(root / "json.mcap", t[:20], ARM, q, dq, effort)
    names = ("ours.mcap", "plain.mcap", "lz4.mcap", "unchunked.mcap", "json.mcap")
    return [(root / name).read_bytes() for name in names]


mutations = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0, 1)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), min_size=1, max_size=8)),
    st.tuples(st.just("splice"), st.floats(0, 1), st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("random"), st.binary(max_size=512)),
)


def mutate(data: bytes, mutation) -> bytes:
    kind = mutation[0]
    if kind == "truncate":
        return data[: int(mutation[1] * len(data))]
    if kind == "flip":
        out = bytearray(data)
        for where, mask in mutation[1]:
            out[min(int(where * len(out)), len(out) - 1)] ^= mask
        return bytes(out)
    if kind == "splice":
        at = int(mutation[1] * len(data))
        return data[:at] + mutation[2] + data[at + len(mutation[2]) :]
    return data[:8] + mutation[1]  # MCAP magic, then random bytes


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 4), mutation=mutations)
def test_fuzz_mangled_mcap_gives_clear_errors(fuzz_seeds, seed, mutation):
    data = mutate(fuzz_seeds[seed], mutation)
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "fuzz.mcap"
        path.write_bytes(data)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                log = read_log(path, ARM)
            except LogFormatError as error:
                assert "\n" not in str(error)
            else:
                assert np.all(np.diff(log.t) > 0)
                assert log.q.shape == log.effort.shape == (log.t.size, len(ARM))
                assert np.isfinite(log.q).all() and np.isfinite(log.effort).all()
        assert all(issubclass(w.category, LogWarning) for w in caught), [str(w.message) for w in caught]
        assert path.read_bytes() == data


@settings(max_examples=100, deadline=None)
@given(text=st.text(max_size=300))
def test_fuzz_csv_gives_clear_errors(text):
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "fuzz.csv"
        path.write_text("t,q_a,tau_a\n" + text, encoding="utf-8", errors="surrogatepass")
        try:
            log = read_log(path, ("a",))
        except LogFormatError:
            pass
        else:
            assert np.all(np.diff(log.t) > 0)


def test_input_copy_untouched(tmp_path):
    """Reading never writes: the file's bytes and modification time stay the same."""
    t, q, dq, effort = make_samples(n=50)
    path = tmp_path / "log.mcap"
    write_joint_states_mcap(path, t, ARM, q, dq, effort)
    copy = tmp_path / "copy.mcap"
    shutil.copy2(path, copy)
    stat = copy.stat()
    read_log(copy, ARM)
    assert copy.stat().st_mtime_ns == stat.st_mtime_ns and digest(copy) == digest(path)
