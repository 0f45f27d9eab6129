"""Reading rosbag2 bags (mcap or sqlite3, any version rosbags reads): summary, messages,
decoded values and the playback timeline. No rclpy.

Call sequence::

    summary = read_summary(path)            # topics, types, counts, duration, size
    print(format_info(summary))             # like ``ros2 bag info``
    for message in iter_messages(path, topics=['/ring4/odom'], start_offset_s=2.0):
        message.topic, message.msgtype, message.timestamp_ns, message.data  # CDR bytes
    for topic, t_ns, msg in iter_decoded(path):                            # rosbags objects
        ...
"""

from __future__ import annotations

import os
import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from backports.zstd import ZstdError
from rosbags.interfaces import ConnectionExtRosbag2, Qos
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

NS_PER_S = 1_000_000_000
#: What rosbags can raise on a damaged storage file besides its ReaderError
#: (truncated or corrupt records, undecodable compressed chunks).
DAMAGED_STORAGE_ERRORS: tuple[type[Exception], ...] = (
    ReaderError,
    OSError,
    ValueError,
    struct.error,
    EOFError,
    ZstdError,
)
#: Appended to errors of a bag that ``modular-vtol bag reindex`` may repair.
REINDEX_HINT = 'if its recorder was killed or ran out of space, run: modular-vtol bag reindex'


class BagReadError(Exception):
    """A bag that cannot be read (missing, not a rosbag2 directory, corrupt, unknown topic)."""


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag."""

    name: str
    msgtype: str
    count: int
    serialization_format: str
    offered_qos: tuple[Qos, ...]


@dataclass(frozen=True)
class BagSummary:
    """What ``ros2 bag info`` shows.

    Attributes:
        start_ns, end_ns: receive times of the first and last message (ns since epoch;
            0 for an empty bag).
        size_bytes: all files in the bag directory (B).
    """

    path: Path
    files: tuple[str, ...]
    size_bytes: int
    storage: str
    ros_distro: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: tuple[TopicSummary, ...]

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message (s)."""
        return (self.end_ns - self.start_ns) / NS_PER_S


class BagMessage(NamedTuple):
    """One serialized message as stored."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


def _open(path: str | os.PathLike[str]) -> Reader:
    bag = Path(path)
    if not (bag / 'metadata.yaml').is_file():
        has_storage = any(any(bag.glob(pattern)) for pattern in ('*.mcap', '*.db3', '.writing/*/*'))
        hint = f'; {REINDEX_HINT} {bag}' if has_storage else ''
        raise BagReadError(f'{bag}: not a rosbag2 directory (no metadata.yaml){hint}')
    try:
        reader = Reader(bag)
        reader.open()
    except DAMAGED_STORAGE_ERRORS as exc:
        raise BagReadError(f'{bag}: {exc}; {REINDEX_HINT} {bag}') from None
    return reader


def read_summary(path: str | os.PathLike[str]) -> BagSummary:
    """Topics, types, counts, time span and size of the bag at ``path``."""
    bag = Path(path)
    reader = _open(bag)
    try:
        topics = []
        for connection in reader.connections:
            ext = connection.ext
            fmt = ext.serialization_format if isinstance(ext, ConnectionExtRosbag2) else 'cdr'
            qos = tuple(ext.offered_qos_profiles) if isinstance(ext, ConnectionExtRosbag2) else ()
            topics.append(TopicSummary(connection.topic, connection.msgtype, connection.msgcount, fmt, qos))
        count = reader.message_count
        # rosbags reports end_time one ns past the last message.
        start, end = (reader.start_time, reader.end_time - 1) if count else (0, 0)
        info = _metadata(bag)
        return BagSummary(
            path=bag,
            files=tuple(str(f) for f in info.get('relative_file_paths', [])),
            size_bytes=sum(p.stat().st_size for p in bag.rglob('*') if p.is_file()),
            storage=str(info.get('storage_identifier', '')),
            ros_distro=reader.ros_distro or '',
            start_ns=start,
            end_ns=end,
            message_count=count,
            topics=tuple(topics),
        )
    finally:
        reader.close()


def _metadata(bag: Path) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` of ``metadata.yaml`` (already validated by rosbags)."""
    data = yaml.safe_load((bag / 'metadata.yaml').read_text(encoding='utf-8'))
    return dict(data['rosbag2_bagfile_information'])


def _human_size(size: int) -> str:
    value = float(size)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if value < 1024 or unit == 'GiB':
            return f'{value:.1f} {unit}' if unit != 'B' else f'{size} B'
        value /= 1024
    raise AssertionError('unreachable')


def _stamp(ns: int) -> str:
    wall = datetime.fromtimestamp(ns // NS_PER_S, tz=UTC)
    return f'{wall:%b %d %Y %H:%M:%S}.{ns % NS_PER_S:09d} UTC ({ns // NS_PER_S}.{ns % NS_PER_S:09d})'


def format_info(summary: BagSummary) -> str:
    """The ``ros2 bag info`` layout."""
    lines = [
        f"Files:             {', '.join(summary.files)}",
        f'Bag size:          {_human_size(summary.size_bytes)}',
        f'Storage id:        {summary.storage}',
        f'ROS Distro:        {summary.ros_distro}',
        f'Duration:          {summary.duration_s:.9f}s',
        f'Start:             {_stamp(summary.start_ns)}',
        f'End:               {_stamp(summary.end_ns)}',
        f'Messages:          {summary.message_count}',
    ]
    width = max((len(t.name) for t in summary.topics), default=0)
    type_width = max((len(t.msgtype) for t in summary.topics), default=0)
    for i, t in enumerate(summary.topics):
        label = 'Topic information: ' if i == 0 else '                   '
        lines.append(
            f'{label}Topic: {t.name:<{width}} | Type: {t.msgtype:<{type_width}} | Count: {t.count}'
            f' | Serialization Format: {t.serialization_format}'
        )
    if not summary.topics:
        lines.append('Topic information: ')
    return '\n'.join(lines)


def iter_messages(
    path: str | os.PathLike[str],
    topics: Collection[str] = (),
    start_offset_s: float = 0.0,
) -> Iterator[BagMessage]:
    """The bag's messages in timestamp order, optionally only ``topics`` and only from
    ``start_offset_s`` after the first message.

    Raises:
        BagReadError: unreadable bag or a requested topic that is not in it.
    """
    reader = _open(path)
    try:
        connections = reader.connections
        if topics:
            missing = sorted(set(topics) - {c.topic for c in connections})
            if missing:
                raise BagReadError(f'{path}: topic(s) not in the bag: {", ".join(missing)}')
            connections = [c for c in connections if c.topic in topics]
        start = reader.start_time + int(round(start_offset_s * NS_PER_S)) if reader.message_count else None
        try:
            for connection, timestamp, data in reader.messages(connections=connections, start=start):
                yield BagMessage(connection.topic, connection.msgtype, timestamp, bytes(data))
        except DAMAGED_STORAGE_ERRORS as exc:
            raise BagReadError(f'{path}: {exc}; {REINDEX_HINT} {path}') from None
    finally:
        reader.close()


def iter_decoded(
    path: str | os.PathLike[str], topics: Collection[str] = (), typestore: Typestore | None = None
) -> Iterator[tuple[str, int, Any]]:
    """``(topic, timestamp_ns, message)`` with messages decoded by rosbags (dataclasses
    with the ROS field names) from the type definitions of ``typestore`` (default Jazzy)."""
    store = typestore or get_typestore(Stores.ROS2_JAZZY)
    for message in iter_messages(path, topics):
        yield message.topic, message.timestamp_ns, store.deserialize_cdr(message.data, message.msgtype)


def playback_offset_s(timestamp_ns: int, first_ns: int, rate: float) -> float:
    """When a message is due, in wall seconds after playback starts: the recorded gap
    from the first played message divided by ``rate`` (> 0).

    >>> playback_offset_s(3 * NS_PER_S, 1 * NS_PER_S, rate=2.0)
    1.0
    """
    if not rate > 0:
        raise ValueError(f'playback rate must be > 0, got {rate}')
    return (timestamp_ns - first_ns) / NS_PER_S / rate
