"""BagWriter / bag_reader without DDS: values read back by rosbags, by mcap +
mcap-ros2-support and by rclpy equal the values written; metadata v9; splits; errors."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
import yaml
from bags_support import msgtype_of, plain_mcap, plain_rclpy, plain_rosbags, sample_messages
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from modular_vtol_sim.bags.reader import (
    NS_PER_S,
    BagReadError,
    format_info,
    iter_decoded,
    iter_messages,
    playback_offset_s,
    read_summary,
)
from modular_vtol_sim.bags.writer import (
    INFINITE_DURATION_NS,
    BagWriteError,
    BagWriter,
    SplitPolicy,
    StorageFormat,
    qos_time,
)
from modular_vtol_sim.ros.recorder_node import message_class

ROUNDS = 30
#: Receive-time spacing of the rounds written (ns): 10 ms.
PERIOD_NS = 10_000_000
START_NS = 1_700_000_000 * NS_PER_S
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
RELIABLE_LATCHED = Qos(
    QosHistory.UNKNOWN,
    0,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    qos_time(INFINITE_DURATION_NS),
    qos_time(INFINITE_DURATION_NS),
    QosLiveliness.AUTOMATIC,
    qos_time(INFINITE_DURATION_NS),
    False,
)


def write_samples(path: Path, rounds: int = ROUNDS, **options) -> dict[tuple[str, int], dict]:
    """Write ``rounds`` of every sample topic; returns the plain values by (topic, time)."""
    expected = {}
    with BagWriter(path, **options) as bag:
        handles = {}
        for i in range(rounds):
            for topic, msg in sample_messages(i).items():
                if topic not in handles:
                    handles[topic] = bag.add_topic(topic, msgtype_of(msg), [RELIABLE_LATCHED])
                stamp = START_NS + i * PERIOD_NS
                bag.write(handles[topic], stamp, serialize_message(msg))
                expected[(topic, stamp)] = plain_rclpy(msg)
    return expected


def mcap_values(path: Path) -> dict[tuple[str, int], dict]:
    """Every message of every .mcap file of the bag, decoded by mcap-ros2-support."""
    values = {}
    for file in sorted(path.glob('*.mcap')):
        with file.open('rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages():
                values[(channel.topic, message.log_time)] = plain_mcap(decoded)
    return values


@pytest.mark.parametrize(('storage', 'compress'), list(itertools.product(StorageFormat, [False, True])))
def test_values_read_back_equal_values_written(tmp_path: Path, storage: StorageFormat, compress: bool) -> None:
    bag = tmp_path / 'bag'
    expected = write_samples(bag, storage=storage, compress=compress)

    by_rosbags = {(t, s): plain_rosbags(m, TYPESTORE) for t, s, m in iter_decoded(bag)}
    by_rclpy = {
        (m.topic, m.timestamp_ns): plain_rclpy(deserialize_message(m.data, message_class(m.msgtype)))
        for m in iter_messages(bag)
    }
    assert len(expected) == ROUNDS * 6
    assert by_rosbags == expected
    assert by_rclpy == expected
    if storage is StorageFormat.MCAP:
        assert mcap_values(bag) == expected
    else:
        assert not list(bag.glob('*.mcap'))


@pytest.mark.parametrize('storage', list(StorageFormat))
def test_metadata_is_version_9_with_offered_qos_and_counts(tmp_path: Path, storage: StorageFormat) -> None:
    bag = tmp_path / 'bag'
    write_samples(bag, rounds=5, storage=storage)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == storage.value
    assert info['message_count'] == 30
    assert info['duration']['nanoseconds'] == 4 * PERIOD_NS
    assert info['starting_time']['nanoseconds_since_epoch'] == START_NS
    suffix = '.mcap' if storage is StorageFormat.MCAP else '.db3'
    assert info['relative_file_paths'] == [f'bag_0{suffix}']
    assert sorted(p.name for p in bag.iterdir()) == sorted(['metadata.yaml', f'bag_0{suffix}'])
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    odom = topics['/v/odom']
    assert odom['message_count'] == 5
    assert odom['topic_metadata']['type'] == 'nav_msgs/msg/Odometry'
    assert odom['topic_metadata']['type_description_hash'] == TYPESTORE.hash_rihs01('nav_msgs/msg/Odometry')
    (qos,) = odom['topic_metadata']['offered_qos_profiles']
    assert qos['reliability'] == 'reliable' and qos['durability'] == 'transient_local'
    assert qos['history'] == 'unknown' and qos['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    with Reader(bag) as reader:
        connection = next(c for c in reader.connections if c.topic == '/v/odom')
        assert connection.ext.offered_qos_profiles == [RELIABLE_LATCHED]


@pytest.mark.parametrize(
    'split',
    [SplitPolicy(max_bytes=8_000), SplitPolicy(max_duration_ns=7 * PERIOD_NS)],
    ids=['size', 'duration'],
)
def test_split_bag_lists_every_file_and_reads_back_whole(tmp_path: Path, split: SplitPolicy) -> None:
    bag = tmp_path / 'bag'
    expected = write_samples(bag, split=split)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    files = info['relative_file_paths']
    assert len(files) >= 3
    assert files == [f'bag_{k}.mcap' for k in range(len(files))]
    assert sorted(p.name for p in bag.iterdir()) == sorted([*files, 'metadata.yaml'])
    assert sum(f['message_count'] for f in info['files']) == info['message_count'] == len(expected)
    for earlier, later in itertools.pairwise(info['files']):
        assert (
            earlier['starting_time']['nanoseconds_since_epoch'] + earlier['duration']['nanoseconds']
            <= (later['starting_time']['nanoseconds_since_epoch'])
        )
    if split.max_duration_ns is not None:
        assert all(f['duration']['nanoseconds'] < split.max_duration_ns for f in info['files'])
    stamps = [m.timestamp_ns for m in iter_messages(bag)]
    assert stamps == sorted(stamps)
    assert {(t, s): plain_rosbags(m, TYPESTORE) for t, s, m in iter_decoded(bag)} == expected
    assert mcap_values(bag) == expected


def test_empty_bag_is_readable(tmp_path: Path) -> None:
    bag = tmp_path / 'empty'
    with BagWriter(bag) as writer:
        writer.add_topic('/v/odom', 'nav_msgs/msg/Odometry')
    summary = read_summary(bag)
    assert summary.message_count == 0
    assert [(t.name, t.count) for t in summary.topics] == [('/v/odom', 0)]
    assert list(iter_messages(bag)) == []


def test_start_offset_and_topic_filter(tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    write_samples(bag, rounds=10)
    messages = list(iter_messages(bag, topics=['/v/odom'], start_offset_s=0.045))
    assert [m.timestamp_ns for m in messages] == [START_NS + k * PERIOD_NS for k in range(5, 10)]
    with pytest.raises(BagReadError, match='not in the bag: /nope'):
        list(iter_messages(bag, topics=['/nope']))


def test_info_lists_topics_counts_and_duration(tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    write_samples(bag, rounds=11)
    text = format_info(read_summary(bag))
    assert 'Messages:          66' in text
    assert 'Duration:          0.100000000s' in text
    assert 'Storage id:        mcap' in text
    assert 'Topic: /v/odom            | Type: nav_msgs/msg/Odometry' in text
    assert text.count('| Count: 11 |') == 6


def test_writer_errors_are_actionable(tmp_path: Path) -> None:
    with pytest.raises(BagWriteError, match='exists already'):
        BagWriter(tmp_path)
    writer = BagWriter(tmp_path / 'bag')
    with pytest.raises(BagWriteError, match='no definition of message type my_msgs/msg/Unknown'):
        writer.add_topic('/x', 'my_msgs/msg/Unknown')
    handle = writer.add_topic('/x', 'std_msgs/msg/Float64MultiArray')
    with pytest.raises(BagWriteError, match='already in the bag'):
        writer.add_topic('/x', 'std_msgs/msg/Float64MultiArray')
    writer.close()
    with pytest.raises(BagWriteError, match='is closed'):
        writer.write(handle, 1, b'')
    with pytest.raises(BagWriteError, match='max_bytes must be > 0'):
        SplitPolicy(max_bytes=0)
    with pytest.raises(BagReadError, match='no metadata.yaml'):
        read_summary(tmp_path)


def test_playback_offset_scales_recorded_gaps() -> None:
    assert playback_offset_s(START_NS + 3 * NS_PER_S, START_NS, rate=1.0) == 3.0
    assert playback_offset_s(START_NS + 3 * NS_PER_S, START_NS, rate=0.5) == 6.0
    with pytest.raises(ValueError, match='rate must be > 0'):
        playback_offset_s(0, 0, rate=0.0)
