"""Writing rosbag2 bags (metadata version 9, as Jazzy writes) from serialized messages.

The pure core of the recorder: no rclpy. A bag is a directory holding one or more
storage files ``<name>_<k>.mcap`` (or ``.db3``) and ``metadata.yaml``, which lists the
files, every topic with its type, offered QoS profiles, type hash and message count.
Each storage file is written by :class:`rosbags.rosbag2.Writer` in a staging
directory and moved into the bag when it is complete, so every listed file is whole;
``metadata.yaml`` is rewritten at every split and at :meth:`BagWriter.close`.

Call sequence::

    with BagWriter(path, storage=StorageFormat.MCAP, compress=True) as bag:
        odom = bag.add_topic('/ring4/odom', 'nav_msgs/msg/Odometry', [qos])
        bag.write(odom, receive_time_ns, serialized_cdr_bytes)
    # closed: readable by rosbags, ros2 bag (Jazzy) and the mcap readers

>>> import tempfile, pathlib
>>> from rosbags.typesys import Stores, get_typestore
>>> store = get_typestore(Stores.ROS2_JAZZY)
>>> String = store.types['std_msgs/msg/String']
>>> with tempfile.TemporaryDirectory() as tmp:
...     with BagWriter(pathlib.Path(tmp) / 'demo') as bag:
...         chatter = bag.add_topic('/chatter', 'std_msgs/msg/String')
...         bag.write(chatter, 1_000, store.serialize_cdr(String(data='hi'), 'std_msgs/msg/String'))
...     sorted(p.name for p in (pathlib.Path(tmp) / 'demo').iterdir())
['demo_0.mcap', 'metadata.yaml']
"""
from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from types import TracebackType

import yaml
from rosbags.interfaces import Connection, Qos, QosTime
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.errors import WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

#: rosbag2 metadata version written (Jazzy's).
METADATA_VERSION = 9
#: Name of the metadata file in the bag directory.
METADATA_FILE = 'metadata.yaml'
#: Directory inside the bag where the storage file being written lives until complete.
STAGING_DIR = '.writing'
#: rmw's infinite duration (RMW_DURATION_INFINITE), in ns, as rclpy reports it.
INFINITE_DURATION_NS = 2**63 - 1


class BagWriteError(Exception):
    """A bag that cannot be written (path exists, unknown type, writer closed)."""


class StorageFormat(str, Enum):
    """rosbag2 storage plugins (``storage_identifier`` in the metadata)."""

    MCAP = 'mcap'
    SQLITE3 = 'sqlite3'


_PLUGINS = {StorageFormat.MCAP: StoragePlugin.MCAP, StorageFormat.SQLITE3: StoragePlugin.SQLITE3}
_SUFFIXES = {StorageFormat.MCAP: '.mcap', StorageFormat.SQLITE3: '.db3'}


@dataclass(frozen=True)
class SplitPolicy:
    """When to start a new storage file; ``None`` disables a criterion.

    Attributes:
        max_bytes: serialized payload bytes per file (the file is somewhat larger:
            record headers, index; smaller with compression).
        max_duration_ns: span of receive timestamps per file (ns).

    >>> SplitPolicy(max_bytes=100).due(file_bytes=100, file_span_ns=0)
    True
    >>> SplitPolicy().due(file_bytes=10**12, file_span_ns=10**15)
    False
    """

    max_bytes: int | None = None
    max_duration_ns: int | None = None

    def __post_init__(self) -> None:
        for name in ('max_bytes', 'max_duration_ns'):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise BagWriteError(f'split {name} must be > 0, got {value}')

    def due(self, file_bytes: int, file_span_ns: int) -> bool:
        """Whether the current file is full and the next message goes to a new one."""
        return (self.max_bytes is not None and file_bytes >= self.max_bytes) or (
            self.max_duration_ns is not None and file_span_ns >= self.max_duration_ns
        )


def qos_time(nanoseconds: int) -> QosTime:
    """A duration in ns as metadata ``{sec, nsec}``; rmw's infinite maps to Jazzy's
    ``{sec: 9223372036, nsec: 854775807}``.

    >>> qos_time(1_500_000_000), qos_time(INFINITE_DURATION_NS)
    (QosTime(sec=1, nsec=500000000), QosTime(sec=9223372036, nsec=854775807))
    """
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


@dataclass
class TopicRecord:
    """A topic of the bag and the messages written on it so far."""

    name: str
    msgtype: str
    offered_qos: tuple[Qos, ...]
    msgdef: str
    rihs01: str
    count: int = 0


@dataclass
class _FileRecord:
    """One complete storage file of the bag."""

    path: str
    start_ns: int
    end_ns: int
    count: int


@dataclass
class _OpenFile:
    """The storage file being written."""

    writer: Writer
    path: str
    connections: dict[int, Connection] = field(default_factory=dict)
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    count: int = 0
    payload_bytes: int = 0


class BagWriter:
    """A rosbag2 bag being written; see the module docstring for the call sequence.

    Args:
        path: bag directory to create (must not exist).
        storage: storage plugin.
        compress: zstd: chunk compression for mcap (the reader sees plain
            messages), per-message compression for sqlite3 (``compression_mode: message``).
        split: when to start a new storage file.
        typestore: message definitions; default the Jazzy store of rosbags.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        storage: StorageFormat = StorageFormat.MCAP,
        compress: bool = False,
        split: SplitPolicy | None = None,
        typestore: Typestore | None = None,
    ) -> None:
        self.path = Path(path)
        self.storage = StorageFormat(storage)
        self.compress = compress
        self.split = split or SplitPolicy()
        self.typestore = typestore or get_typestore(Stores.ROS2_JAZZY)
        self.topics: list[TopicRecord] = []
        self._files: list[_FileRecord] = []
        self._open: _OpenFile | None = None
        self._closed = False
        if self.path.exists():
            raise BagWriteError(f'{self.path} exists already; choose a new bag directory')

    # ----- life cycle -----------------------------------------------------------------
    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def message_count(self) -> int:
        """Messages written so far, all topics."""
        return sum(t.count for t in self.topics)

    @property
    def file_paths(self) -> list[str]:
        """Names of the complete storage files, in order."""
        return [f.path for f in self._files]

    def close(self) -> None:
        """Finish the open file and write ``metadata.yaml``; idempotent.

        A bag with no message still gets a (valid, empty) storage file.
        """
        if self._closed:
            return
        self._closed = True
        if self._open is None and not self._files:
            self._start_file()
        self._finish_file()
        self._write_metadata()
        shutil.rmtree(self.path / STAGING_DIR, ignore_errors=True)

    # ----- topics and messages --------------------------------------------------------
    def add_topic(
        self,
        name: str,
        msgtype: str,
        offered_qos: Sequence[Qos] = (),
        *,
        msgdef: str | None = None,
        rihs01: str | None = None,
    ) -> int:
        """Register a topic; returns its handle for :meth:`write`.

        Args:
            name: absolute topic name.
            msgtype: ``pkg/msg/Type``; its definition comes from the typestore unless
                ``msgdef`` (ros2msg text) and ``rihs01`` (type hash) are given.
            offered_qos: the publishers' offered QoS profiles (recorded in metadata).
        """
        self._check_writable()
        if any(t.name == name for t in self.topics):
            raise BagWriteError(f'topic {name} is already in the bag')
        if msgdef is None or rihs01 is None:
            if msgtype not in self.typestore.fielddefs:
                raise BagWriteError(f'no definition of message type {msgtype} for topic {name}')
            msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            rihs01 = self.typestore.hash_rihs01(msgtype)
        self.topics.append(TopicRecord(name, msgtype, tuple(offered_qos), msgdef, rihs01))
        handle = len(self.topics) - 1
        if self._open is not None:
            self._connect(self._open, handle)
        return handle

    def write(self, handle: int, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message received at ``timestamp_ns``."""
        self._check_writable()
        current = self._open
        if current is None:
            current = self._start_file()
        elif current.count and self.split.due(current.payload_bytes, timestamp_ns - current.start_ns):
            self._finish_file()
            self._write_metadata()
            current = self._start_file()
        current.writer.write(current.connections[handle], timestamp_ns, data)
        current.count += 1
        current.payload_bytes += len(data)
        current.start_ns = min(current.start_ns, timestamp_ns)
        current.end_ns = max(current.end_ns, timestamp_ns)
        self.topics[handle].count += 1

    # ----- files ----------------------------------------------------------------------
    def _check_writable(self) -> None:
        if self._closed:
            raise BagWriteError(f'bag {self.path} is closed')

    def _start_file(self) -> _OpenFile:
        stem = f'{self.path.name}_{len(self._files)}'
        staging = self.path / STAGING_DIR / stem
        staging.parent.mkdir(parents=True, exist_ok=True)
        writer = Writer(staging, version=METADATA_VERSION, storage_plugin=_PLUGINS[self.storage])
        if self.compress:
            mode = CompressionMode.STORAGE if self.storage is StorageFormat.MCAP else CompressionMode.MESSAGE
            writer.set_compression(mode, CompressionFormat.ZSTD)
        try:
            writer.open()
        except WriterError as exc:
            raise BagWriteError(str(exc)) from None
        self._open = _OpenFile(writer, stem + _SUFFIXES[self.storage])
        for handle in range(len(self.topics)):
            self._connect(self._open, handle)
        return self._open

    def _connect(self, current: _OpenFile, handle: int) -> None:
        topic = self.topics[handle]
        current.connections[handle] = current.writer.add_connection(
            topic.name, topic.msgtype, msgdef=topic.msgdef, rihs01=topic.rihs01,
            serialization_format='cdr', offered_qos_profiles=list(topic.offered_qos),
        )

    def _finish_file(self) -> None:
        current, self._open = self._open, None
        if current is None:
            return
        current.writer.close()
        staged = current.writer.path / current.path
        staged.replace(self.path / current.path)
        shutil.rmtree(current.writer.path, ignore_errors=True)
        start = current.start_ns if current.count else 0
        self._files.append(_FileRecord(current.path, start, current.end_ns if current.count else 0, current.count))

    def _write_metadata(self) -> None:
        """``metadata.yaml`` of the complete files (none is open), written atomically."""
        counted = [f for f in self._files if f.count]
        start = min((f.start_ns for f in counted), default=0)
        end = max((f.end_ns for f in counted), default=0)
        compression_mode = 'message' if self.compress and self.storage is StorageFormat.SQLITE3 else ''
        info = {
            'version': METADATA_VERSION,
            'storage_identifier': self.storage.value,
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(f.count for f in self._files),
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.msgtype,
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': dump_qos_v9(list(t.offered_qos)),
                        'type_description_hash': t.rihs01,
                    },
                    'message_count': t.count,
                }
                for t in self.topics
            ],
            'compression_format': 'zstd' if compression_mode else '',
            'compression_mode': compression_mode,
            'relative_file_paths': [f.path for f in self._files],
            'files': [
                {
                    'path': f.path,
                    'starting_time': {'nanoseconds_since_epoch': f.start_ns},
                    'duration': {'nanoseconds': f.end_ns - f.start_ns},
                    'message_count': f.count,
                }
                for f in self._files
            ],
            'custom_data': None,
            'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy'),
        }
        text = yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False, default_flow_style=False)
        tmp = self.path / (METADATA_FILE + '.tmp')
        tmp.write_text(text, encoding='utf-8')
        tmp.replace(self.path / METADATA_FILE)
