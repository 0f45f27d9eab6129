"""Bags survive crashes and full disks.

Without DDS: a bag copied while being written (what SIGKILL leaves) and cut anywhere
inside its last write is repaired by ``bag reindex`` to exactly the messages of the
flushes before; reindexing a sound bag changes nothing; a directory without storage
file is a one-line user error.

Over DDS (run through scripts/netns-run), 5 topics x 1 kHz: the recorder killed with
SIGKILL leaves a bag rosbags opens as it is and, after reindex, rosbags and mcap open
with only the last messages lost, spanning at most 0.5 s (mcap and sqlite3); on a
full 2 MiB tmpfs the recorder prints one error line, exits 2 and leaves a readable bag.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, get_typestore

from modular_vtol_sim.bags.reader import iter_messages
from modular_vtol_sim.bags.repair import reindex
from modular_vtol_sim.bags.writer import DEFAULT_FLUSH_INTERVAL_S, METADATA_FILE, BagWriter, StorageFormat
from modular_vtol_sim.cli.main import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bags'))
from bags_support import REPO, python_command  # noqa: E402
from stamped_publisher import TOPICS, read_ticks  # noqa: E402

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STRING = TYPESTORE.types['std_msgs/msg/String']
NS_PER_S = 1_000_000_000
#: The loss a killed recorder may cause with the default settings (s of the last messages).
MAX_LOSS_S = 0.5
NAMESPACE = '/f'
RATE_HZ = 1000.0
PUBLISHER_SCRIPT = Path(__file__).resolve().parents[1] / 'bags' / 'stamped_publisher.py'
RECORDER_EXE = REPO / '.venv' / 'lib' / 'modular_vtol_sim' / 'recorder_node'
#: Messages the recorder must have flushed before it is killed: ~1 s at 5 x 1 kHz.
FLUSHED_BEFORE_KILL = 5000
PROCESS_TIMEOUT_S = 60.0
#: Size of the full-disk tmpfs: about a second of 5 x 1 kHz.
TMPFS_SIZE = '2m'


def string_bag_in_progress(
    path: Path,
    flushes: int,
    per_flush: int,
    storage: StorageFormat = StorageFormat.MCAP,
) -> tuple[BagWriter, list[int]]:
    """A bag of ``flushes`` x ``per_flush`` strings ``m<i>`` (stamp ``1000 + i``),
    flushed after each group and left open; returns it and, for mcap, the file size
    after each flush (never flushed by the clock: its interval is an hour)."""
    bag = BagWriter(path, storage=storage, flush_interval_s=3600.0)
    handle = bag.add_topic('/s', 'std_msgs/msg/String')
    sizes = []
    for i in range(flushes * per_flush):
        bag.write(handle, 1000 + i, TYPESTORE.serialize_cdr(STRING(data=f'm{i}'), 'std_msgs/msg/String'))
        if (i + 1) % per_flush == 0:
            bag.flush()
            if storage is StorageFormat.MCAP:
                sizes.append((path / f'{path.name}_0.mcap').stat().st_size)
    return bag, sizes


def decoded_strings(bag: Path) -> list[str]:
    return [TYPESTORE.deserialize_cdr(m.data, m.msgtype).data for m in iter_messages(bag)]


def mcap_strings(bag: Path) -> list[str]:
    out = []
    for file in sorted(bag.glob('*.mcap')):
        with file.open('rb') as stream:
            out += [
                m.data
                for _, _, _, m in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                    log_time_order=True
                )
            ]
    return out


#: mcap bytes after the last chunk of a flush of PER_FLUSH messages on one topic: its
#: Message Index (opcode 1 + length 8 + channel id 2 + array length 4 + 16 per
#: message) and the provisional end (Data End 13 + Footer 29 + magic 8).
PER_FLUSH = 40
INDEX_BYTES = 1 + 8 + 2 + 4 + 16 * PER_FLUSH
END_BYTES = 13 + 29 + 8


@pytest.mark.parametrize(
    ('cut_back', 'last_flush_kept'),
    [
        (1, True),
        (END_BYTES, True),
        (END_BYTES + 1, True),
        (END_BYTES + INDEX_BYTES, True),
        (END_BYTES + INDEX_BYTES + 1, False),
        ('half', False),
    ],
)
def test_a_bag_cut_inside_its_last_write_keeps_every_whole_chunk(
    tmp_path: Path,
    cut_back: int | str,
    last_flush_kept: bool,
) -> None:
    flushes = 5
    live, sizes = string_bag_in_progress(tmp_path / 'live', flushes, PER_FLUSH)
    killed = tmp_path / 'killed'
    shutil.copytree(tmp_path / 'live', killed)  # the files as SIGKILL would leave them
    live.close()
    expected_all = [f'm{i}' for i in range(flushes * PER_FLUSH)]
    # As it is: rosbags and the mcap reader open it, with every flushed message.
    assert decoded_strings(killed) == expected_all
    assert mcap_strings(killed) == expected_all
    # Cut inside the last flush's write (chunk, index, end): a chunk is kept if whole.
    file = killed / 'live_0.mcap'
    last_write = sizes[-1] - sizes[-2]
    os.truncate(file, sizes[-1] - (last_write // 2 if cut_back == 'half' else int(cut_back)))
    with pytest.raises(ReaderError):
        with Reader(killed) as reader:
            list(reader.messages())
    report = reindex(killed)
    expected = expected_all if last_flush_kept else expected_all[: (flushes - 1) * PER_FLUSH]
    assert report.repaired == ('live_0.mcap',) and report.message_count == len(expected)
    assert decoded_strings(killed) == expected
    assert mcap_strings(killed) == expected
    info = yaml.safe_load((killed / METADATA_FILE).read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == len(expected)
    assert info['duration']['nanoseconds'] == len(expected) - 1
    assert not list(killed.glob('*.reindex-tmp'))


@pytest.mark.parametrize('storage', list(StorageFormat))
def test_reindex_of_a_sound_bag_changes_nothing(
    tmp_path: Path, storage: StorageFormat, capsys: pytest.CaptureFixture[str]
) -> None:
    bag, _ = string_bag_in_progress(tmp_path / 'sound', 3, 25, storage)
    bag.close()
    files = {p.name: p.read_bytes() for p in (tmp_path / 'sound').iterdir()}
    messages = decoded_strings(tmp_path / 'sound')
    assert main(['bag', 'reindex', str(tmp_path / 'sound')]) == 0
    assert 'reindexed' in capsys.readouterr().out
    after = {p.name: p.read_bytes() for p in (tmp_path / 'sound').iterdir()}
    assert after.keys() == files.keys()
    assert yaml.safe_load(after.pop(METADATA_FILE)) == yaml.safe_load(files.pop(METADATA_FILE))
    assert after == files
    assert decoded_strings(tmp_path / 'sound') == messages == [f'm{i}' for i in range(75)]


def test_reindex_without_storage_file_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / 'notes.txt').write_text('not a bag')
    assert main(['bag', 'reindex', str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'no bag storage file' in err and str(tmp_path) in err


# ----- over DDS ---------------------------------------------------------------------
@pytest.fixture
def private_network(ros_context):  # noqa: ANN001 - only checks the namespace
    return ros_context


def start_publisher(log: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        python_command(str(PUBLISHER_SCRIPT), '--namespace', NAMESPACE, '--rate-hz', str(RATE_HZ), '--log', str(log)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )


def stop_publisher(publisher: subprocess.Popen[str], log: Path) -> dict[int, int]:
    publisher.send_signal(signal.SIGTERM)
    out, err = publisher.communicate(timeout=PROCESS_TIMEOUT_S)
    assert 'publisher: published' in out, err
    return read_ticks(log)


def wait_for(condition, what: str, timeout_s: float = PROCESS_TIMEOUT_S) -> None:  # noqa: ANN001
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.02)


def flushed_count(bag: Path) -> int:
    """Messages ``metadata.yaml`` lists (0 while it is missing)."""
    try:
        return int(yaml.safe_load((bag / METADATA_FILE).read_text())['rosbag2_bagfile_information']['message_count'])
    except (OSError, TypeError, KeyError):
        return 0


def recorded_ticks(bag: Path) -> tuple[dict[str, list[tuple[int, int]]], int]:
    """Per topic, (tick, header stamp ns) of every message, read by rosbags' AnyReader,
    and the latest receive time (the bag's timestamps, recorder's system clock, ns)."""
    ticks: dict[str, list[tuple[int, int]]] = defaultdict(list)
    last_received = 0
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        for connection, received_ns, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            ticks[connection.topic].append(
                (int(msg.header.frame_id), msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec)
            )
            last_received = max(last_received, received_ns)
    return ticks, last_received


def check_loss_only_at_the_end(bag: Path, published: dict[int, int], kill_ns: int, label: str) -> None:
    """Every topic holds ticks 0..n-1 with the published stamps (nothing lost but at
    the end), and what the recorder had received is in the bag but for at most
    MAX_LOSS_S before the kill (receive times). The loss by header stamps also counts
    what DDS had not delivered yet (the recorder's lag, large on a loaded machine):
    reported, with the lag at the last recorded message."""
    recorded, last_received = recorded_ticks(bag)
    assert set(recorded) == {f'{NAMESPACE}/{t}' for t in TOPICS}
    before_kill = [k for k, stamp in published.items() if stamp < kill_ns]
    last_stamp = 0
    for topic, ticks in recorded.items():
        assert sorted(k for k, _ in ticks) == list(range(len(ticks))), f'{topic}: a gap before the end'
        assert all(published[k] == stamp for k, stamp in ticks), topic
        last_stamp = max(last_stamp, max(stamp for _, stamp in ticks))
    lost_messages = len(TOPICS) * len(before_kill) - sum(len(t) for t in recorded.values())
    lost_received_s = (kill_ns - last_received) / NS_PER_S
    lost_stamps_s = (published[max(before_kill)] - last_stamp) / NS_PER_S
    print(
        f'\n{label}: published {len(TOPICS) * len(before_kill)} messages before the kill, lost {lost_messages}: '
        f'{lost_received_s:.3f} s of receive times, {lost_stamps_s:.3f} s of header stamps (recorder lag '
        f'{(last_received - last_stamp) / NS_PER_S:.3f} s); flush interval {DEFAULT_FLUSH_INTERVAL_S} s'
    )
    assert lost_messages >= 0
    assert 0 <= lost_received_s <= MAX_LOSS_S


def kill_recorder_mid_recording(tmp_path: Path, storage: str) -> tuple[Path, dict[int, int], int]:
    """Record 5 x 1 kHz, SIGKILL the recorder after FLUSHED_BEFORE_KILL flushed messages;
    returns the bag, the published ticks and the kill time (system clock, ns)."""
    bag = tmp_path / 'bag'
    log = tmp_path / 'ticks.txt'
    recorder = subprocess.Popen(
        [str(RECORDER_EXE), '-o', str(bag), '--namespace', NAMESPACE, '-s', storage, *TOPICS],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )
    publisher = start_publisher(log)
    try:
        count = flushed_count if storage == StorageFormat.MCAP.value else _db_rows
        wait_for(lambda: count(bag) >= FLUSHED_BEFORE_KILL, 'flushed messages')
        # The fault is injected late in a flush cycle (the worst case): just after the
        # next flush is seen, wait 90 % of the interval, then kill.
        seen = count(bag)
        wait_for(lambda: count(bag) > seen, 'the next flush')
        kill_at = time.monotonic() + 0.9 * DEFAULT_FLUSH_INTERVAL_S
        wait_for(lambda: time.monotonic() >= kill_at, 'the kill time')
        assert recorder.poll() is None and publisher.poll() is None
        kill_ns = time.time_ns()
        recorder.send_signal(signal.SIGKILL)
        recorder.communicate(timeout=PROCESS_TIMEOUT_S)
        published = stop_publisher(publisher, log)
    finally:
        for process in (publisher, recorder):
            process.kill()
            process.communicate()
    assert max(published.values()) > kill_ns, 'the publisher must outlive the recorder'
    return bag, published, kill_ns


def _db_rows(bag: Path) -> int:
    """Committed messages of the staged sqlite3 file (0 before it exists)."""
    import sqlite3

    files = list(bag.glob('.writing/*/*.db3'))
    if not files:
        return 0
    try:
        with sqlite3.connect(f'file:{files[0]}?mode=ro', uri=True, timeout=5.0) as db:
            return int(db.execute('SELECT count(*) FROM messages').fetchone()[0])
    except sqlite3.Error:
        return 0


@pytest.mark.ros
def test_sigkill_at_5_topics_1khz_loses_at_most_half_a_second(tmp_path: Path, private_network) -> None:  # noqa: ANN001
    bag, published, kill_ns = kill_recorder_mid_recording(tmp_path, 'mcap')
    # As it is, without reindex: rosbags opens it (metadata.yaml of the last flush).
    with Reader(bag) as reader:
        assert reader.message_count >= FLUSHED_BEFORE_KILL
    check_loss_only_at_the_end(bag, published, kill_ns, 'SIGKILL, mcap, no reindex')
    result = subprocess.run(
        python_command('-m', 'modular_vtol_sim.cli.main', 'bag', 'reindex', str(bag)),
        capture_output=True,
        text=True,
        timeout=PROCESS_TIMEOUT_S,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    with Reader(bag) as reader:
        count = reader.message_count
        assert sum(1 for _ in reader.messages()) == count
    assert len(mcap_topics_and_frames(bag)) == count
    check_loss_only_at_the_end(bag, published, kill_ns, 'SIGKILL, mcap, after reindex')


def mcap_topics_and_frames(bag: Path) -> list[tuple[str, str]]:
    out = []
    for file in bag.glob('*.mcap'):
        with file.open('rb') as stream:
            out += [
                (c.topic, m.header.frame_id)
                for _, c, _, m in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
            ]
    return out


@pytest.mark.ros
def test_sqlite3_sigkill_then_reindex_opens_with_the_committed_messages(tmp_path: Path, private_network) -> None:  # noqa: ANN001
    bag, published, kill_ns = kill_recorder_mid_recording(tmp_path, 'sqlite3')
    assert not (bag / METADATA_FILE).exists() or flushed_count(bag) == 0
    assert main(['bag', 'reindex', str(bag)]) == 0
    assert not (bag / '.writing').exists()
    with Reader(bag) as reader:
        assert reader.message_count >= FLUSHED_BEFORE_KILL
    check_loss_only_at_the_end(bag, published, kill_ns, 'SIGKILL, sqlite3, after reindex')


@pytest.mark.ros
def test_full_disk_one_error_line_exit_2_and_a_readable_bag(tmp_path: Path, private_network) -> None:  # noqa: ANN001
    mount_point, copy = tmp_path / 'small', tmp_path / 'copy'
    mount_point.mkdir()
    copy.mkdir()
    bag = mount_point / 'bag'
    # A private mount namespace: the tmpfs disappears with the process; the bag is
    # copied out before.
    script = 'mount -t tmpfs -o size="$1" tmpfs "$2" || exit 99; shift 2; "$@"; rc=$?; cp -a "$BAG" "$COPY"/; exit $rc'
    recorder = subprocess.Popen(
        [
            'unshare',
            '-m',
            '--propagation',
            'private',
            'sh',
            '-c',
            script,
            'sh',
            TMPFS_SIZE,
            str(mount_point),
            *python_command(
                '-m', 'modular_vtol_sim.cli.main', 'record', '-o', str(bag), '--namespace', NAMESPACE, *TOPICS
            ),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, 'BAG': str(bag), 'COPY': str(copy)},
        start_new_session=True,
    )
    publisher = start_publisher(tmp_path / 'ticks.txt')
    try:
        out, err = recorder.communicate(timeout=PROCESS_TIMEOUT_S)
        published = stop_publisher(publisher, tmp_path / 'ticks.txt')
    finally:
        for process in (publisher, recorder):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL) if process is recorder else process.kill()
            process.communicate()
    assert recorder.returncode == 2, err
    error_lines = [line for line in err.splitlines() if 'error' in line.lower()]
    assert len(error_lines) == 1, err
    assert str(bag) in error_lines[0] and 'no space left on device' in error_lines[0]
    saved = copy / 'bag'
    with Reader(saved) as reader:  # no reindex
        count = reader.message_count
        assert count > 0 and sum(1 for _ in reader.messages()) == count
    assert len(mcap_topics_and_frames(saved)) == count
    assert f'wrote {count} to {bag}' in out
    recorded, _ = recorded_ticks(saved)
    for topic, ticks in recorded.items():
        assert sorted(k for k, _ in ticks) == list(range(len(ticks))), topic
        assert all(published[k] == stamp for k, stamp in ticks), topic
    print(f'\nfull disk ({TMPFS_SIZE} tmpfs): {count} messages kept; error: {error_lines[0]}')
