"""Writing rosbag2 bags (metadata version 9, as Jazzy writes) from serialized messages.

The pure core of the recorder: no rclpy. A bag is a directory holding one or more
storage files ``<name>_<k>.mcap`` (or ``.db3``) and ``metadata.yaml``, which lists the
files, every topic with its type, offered QoS profiles, type hash and message count.
Storage files are written by :class:`rosbags.rosbag2.Writer` with two changes that
make a bag survive a crash (SIGKILL) or a full disk:

* **Flush interval.** rosbags keeps an mcap chunk in memory until it holds 1 MiB and
  commits a sqlite3 transaction only at close, so a killed recorder loses everything
  not yet closed (at 5 topics x 1 kHz, seconds of data). :class:`BagWriter` flushes
  every ``flush_interval_s`` (default :data:`DEFAULT_FLUSH_INTERVAL_S`): the mcap
  chunk is closed and written, the sqlite3 transaction committed. A crash loses at
  most the messages of the last interval; a shorter interval means more, smaller
  writes (and, with ``compress``, a little less compression).
* **Always-terminated mcap.** The mcap file sits in the bag directory from the start;
  after every flush it ends with a Data End and a Footer without summary (a valid
  mcap that rosbags and the mcap readers read by scanning), and ``metadata.yaml`` is
  rewritten to list it with the counts flushed so far. The next flush writes its
  chunk over that provisional footer, then a new one; :meth:`BagWriter.close` writes
  the summary (index, statistics). A bag whose recorder was killed is therefore
  readable as it is, unless the kill fell inside a flush's write: then
  ``modular-vtol bag reindex`` (:mod:`modular_vtol_sim.bags.repair`) repairs it.
  A sqlite3 file is written in a staging directory and moved into the bag when it
  is complete (its rollback journal is tied to its path); after a crash, reindex
  recovers it with sqlite's journal and moves it in.

A storage error (``no space left on device``, a quota, an I/O error) ends the bag: the
file is cut back to the last flush (mcap: truncated to it and re-terminated; sqlite3:
rolled back), moved into place, ``metadata.yaml`` written for exactly what the files
hold, and :class:`BagStorageError` raised with one line naming the bag and the cause.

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

import errno
import math
import os
import shutil
import sqlite3
import time
from collections.abc import Callable, Sequence
from contextlib import suppress
from dataclasses import dataclass, field, replace
from enum import Enum
from io import BytesIO
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final, NoReturn, Protocol, cast

import yaml
from rosbags.interfaces import Connection, Qos, QosTime
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.errors import WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter, write_record, write_uint32, write_uint64
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

#: rosbag2 metadata version written (Jazzy's).
METADATA_VERSION: Final = 9
#: Name of the metadata file in the bag directory.
METADATA_FILE = 'metadata.yaml'
#: Directory inside the bag where a storage file lives until complete (sqlite3 always;
#: for mcap only rosbags' own bookkeeping, the mcap file itself is moved into the bag).
STAGING_DIR = '.writing'
#: rmw's infinite duration (RMW_DURATION_INFINITE), in ns, as rclpy reports it.
INFINITE_DURATION_NS = 2**63 - 1
#: Default time between flushes (s): a crash loses at most this much of the last
#: messages (plus the recorder's loop latency); see the module docstring.
DEFAULT_FLUSH_INTERVAL_S = 0.25
#: The mcap magic, at both ends of a file.
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: mcap opcodes of the records that end a file.
MCAP_FOOTER, MCAP_DATA_END = 0x02, 0x0F
#: Exceptions of a storage that cannot take more data (full disk, quota, I/O error).
STORAGE_ERRORS: tuple[type[Exception], ...] = (OSError, sqlite3.Error)


class BagWriteError(Exception):
    """A bag that cannot be written (path exists, unknown type, writer closed)."""


class BagStorageError(BagWriteError):
    """The storage failed (e.g. no space left on device); the bag was closed with what
    was flushed before, and the message says so in one line."""


class StorageFormat(str, Enum):
    """rosbag2 storage plugins (``storage_identifier`` in the metadata)."""

    MCAP = 'mcap'
    SQLITE3 = 'sqlite3'


_PLUGINS = {StorageFormat.MCAP: StoragePlugin.MCAP, StorageFormat.SQLITE3: StoragePlugin.SQLITE3}
STORAGE_SUFFIXES = {StorageFormat.MCAP: '.mcap', StorageFormat.SQLITE3: '.db3'}


def _mcap_provisional_end() -> bytes:
    """Data End (no CRC) + Footer without summary (offsets 0) + magic: the valid end of
    an mcap between flushes."""
    end = BytesIO()
    data_end = BytesIO()
    write_uint32(data_end, 0)
    write_record(end, MCAP_DATA_END, data_end)
    footer = BytesIO()
    write_uint64(footer, 0)
    write_uint64(footer, 0)
    write_uint32(footer, 0)
    write_record(end, MCAP_FOOTER, footer)
    end.write(MCAP_MAGIC)
    return end.getvalue()


#: See :func:`_mcap_provisional_end` (50 bytes).
MCAP_PROVISIONAL_END = _mcap_provisional_end()


def pwrite_all(fd: int, data: bytes, offset: int) -> None:
    """Write all of ``data`` at ``offset`` (``os.pwrite`` may write less, e.g. when the
    disk fills; the next call then raises)."""
    view = memoryview(data)
    while view:
        written = os.pwrite(fd, view, offset)
        if written == 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        view, offset = view[written:], offset + written


def storage_failure(exc: BaseException) -> str:
    """The cause of a storage error in words: an OSError's text (``no space left on
    device``), sqlite's ``database or disk is full`` as the same ENOSPC text."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror.lower()
    if isinstance(exc, sqlite3.Error) and getattr(exc, 'sqlite_errorcode', None) == sqlite3.SQLITE_FULL:
        return os.strerror(errno.ENOSPC).lower()
    return str(exc)


class _McapTail(BytesIO):
    """The records of an mcap file that are not on disk yet; they go to the file from
    ``offset`` on. ``tell`` counts from the start of the file, because rosbags'
    McapWriter records file offsets (chunk indexes, summary) with it."""

    def __init__(self, file: IO[bytes], offset: int) -> None:
        super().__init__()
        self.file = file
        self.offset = offset

    def tell(self) -> int:
        return self.offset + super().tell()

    def commit(self, final: bool) -> None:
        """Write the pending records at ``offset``, followed by the provisional end, or,
        when ``final`` (they end with the real footer), cut the file after them. On a
        storage error the file is cut back to its last commit and re-terminated (which
        also frees what the failed write took), and the error propagates."""
        records = self.getvalue()
        fd = self.file.fileno()
        try:
            pwrite_all(fd, records if final else records + MCAP_PROVISIONAL_END, self.offset)
            if final:
                os.ftruncate(fd, self.offset + len(records))
        except OSError:
            with suppress(OSError):  # if even this fails, the file needs `bag reindex`
                os.ftruncate(fd, self.offset)
                pwrite_all(fd, MCAP_PROVISIONAL_END, self.offset)
            raise
        self.offset += len(records)
        self.seek(0)
        self.truncate()

    def close(self) -> None:
        """rosbags' McapWriter.close ends with this, after the summary and footer."""
        self.commit(final=True)
        self.release()

    def release(self) -> None:
        """Close the file as last committed (idempotent)."""
        super().close()
        self.file.close()


class _FlushingMcapWriter(McapWriter):
    """rosbags' mcap storage with a terminated file after every chunk (see the module
    docstring) and :meth:`flush`; ``commits`` counts the chunks written."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        file = self.bio
        file.flush()
        self.tail = _McapTail(file, file.tell())
        # rosbags types bio as the BufferedWriter it opened; it only writes and tells
        # through it, which the in-memory tail provides.
        self.bio = self.tail  # type: ignore[assignment]
        self.commits = 0
        self.tail.commit(final=False)

    def close_chunk(self) -> None:
        super().close_chunk()
        self.tail.commit(final=False)
        self.commits += 1

    def flush(self) -> None:
        """Write the chunk in progress, if it holds a message."""
        if self.chunk.msgs:
            self.close_chunk()

    def abort(self) -> None:
        self.tail.release()


class _FlushingSqlite3Writer(Sqlite3Writer):
    """rosbags' sqlite3 storage with :meth:`flush` (a commit); ``commits`` counts them."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        self.commits = 0

    def flush(self) -> None:
        """Commit the messages written so far."""
        self.conn.commit()
        self.commits += 1


class _FlushableStorage(Protocol):
    commits: int

    def flush(self) -> None: ...


class _FlushingWriter(Writer):
    """rosbags' Writer with the flushing storages."""

    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: _FlushingSqlite3Writer, StoragePlugin.MCAP: _FlushingMcapWriter}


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


@dataclass(frozen=True)
class FileRecord:
    """One storage file of the bag as ``metadata.yaml`` lists it (times 0 if empty)."""

    path: str
    start_ns: int
    end_ns: int
    count: int


def metadata_document(
    storage: StorageFormat,
    topics: Sequence[TopicRecord],
    files: Sequence[FileRecord],
    message_compression: bool,
) -> dict[str, Any]:
    """``metadata.yaml`` (version 9) of a bag of ``files`` and ``topics``;
    ``message_compression``: sqlite3 messages compressed one by one with zstd."""
    counted = [f for f in files if f.count]
    start = min((f.start_ns for f in counted), default=0)
    end = max((f.end_ns for f in counted), default=0)
    compression_mode = 'message' if message_compression else ''
    info = {
        'version': METADATA_VERSION,
        'storage_identifier': storage.value,
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.count for f in files),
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
            for t in topics
        ],
        'compression_format': 'zstd' if compression_mode else '',
        'compression_mode': compression_mode,
        'relative_file_paths': [f.path for f in files],
        'files': [
            {
                'path': f.path,
                'starting_time': {'nanoseconds_since_epoch': f.start_ns},
                'duration': {'nanoseconds': f.end_ns - f.start_ns},
                'message_count': f.count,
            }
            for f in files
        ],
        'custom_data': None,
        'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy'),
    }
    return {'rosbag2_bagfile_information': info}


def write_metadata(bag: Path, document: dict[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically (a temporary file renamed over it): a failed
    write leaves the previous one whole."""
    text = yaml.safe_dump(document, sort_keys=False, default_flow_style=False)
    tmp = bag / (METADATA_FILE + '.tmp')
    try:
        tmp.write_text(text, encoding='utf-8')
        tmp.replace(bag / METADATA_FILE)
    except OSError:
        with suppress(OSError):
            tmp.unlink()
        raise


@dataclass
class _OpenFile:
    """The storage file being written, and what of it is flushed."""

    writer: Writer
    path: str
    connections: dict[int, Connection] = field(default_factory=dict)
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    count: int = 0
    payload_bytes: int = 0
    commits_seen: int = 0
    flushed: FileRecord = FileRecord('', 0, 0, 0)

    @property
    def storage(self) -> _FlushableStorage:
        return cast(_FlushableStorage, self.writer.storage)

    def record(self) -> FileRecord:
        """What is written so far, as metadata lists it."""
        return FileRecord(self.path, self.start_ns if self.count else 0, self.end_ns if self.count else 0, self.count)


class BagWriter:
    """A rosbag2 bag being written; see the module docstring for the call sequence.

    Args:
        path: bag directory to create (must not exist).
        storage: storage plugin.
        compress: zstd: chunk compression for mcap (the reader sees plain
            messages), per-message compression for sqlite3 (``compression_mode: message``).
        split: when to start a new storage file.
        typestore: message definitions; default the Jazzy store of rosbags.
        flush_interval_s: longest time between flushes (s, > 0; see the module docstring).
        clock: monotonic seconds, for the flush interval.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        storage: StorageFormat = StorageFormat.MCAP,
        compress: bool = False,
        split: SplitPolicy | None = None,
        typestore: Typestore | None = None,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        self.storage = StorageFormat(storage)
        self.compress = compress
        self.split = split or SplitPolicy()
        self.typestore = typestore or get_typestore(Stores.ROS2_JAZZY)
        if not (math.isfinite(flush_interval_s) and flush_interval_s > 0):
            raise BagWriteError(f'flush interval must be > 0 s, got {flush_interval_s:g}')
        self.flush_interval_s = flush_interval_s
        self._clock = clock
        self._next_flush = clock() + flush_interval_s
        self.topics: list[TopicRecord] = []
        self._flushed_counts: list[int] = []
        self._files: list[FileRecord] = []
        self._open: _OpenFile | None = None
        self._closed = False
        self._metadata_state: tuple[int, ...] = ()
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

        Raises:
            BagStorageError: the storage failed while closing (the bag is then closed
                with what was flushed before).
        """
        if self._closed:
            return
        if self._open is None and not self._files:
            self._start_file()
        self._finish_file()
        self._closed = True
        try:
            self._write_metadata()
        except OSError as exc:
            self._fail(exc)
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
        self._flushed_counts.append(0)
        handle = len(self.topics) - 1
        if self._open is not None:
            self._connect(self._open, handle)
        return handle

    def write(self, handle: int, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message received at ``timestamp_ns``; flushes when
        the flush interval has passed.

        Raises:
            BagStorageError: the storage failed (see the module docstring).
        """
        self._check_writable()
        current = self._open
        if current is None:
            current = self._start_file()
        elif current.count and self.split.due(current.payload_bytes, timestamp_ns - current.start_ns):
            self._finish_file()
            self._write_metadata_or_fail()
            current = self._start_file()
        try:
            current.writer.write(current.connections[handle], timestamp_ns, data)
        except STORAGE_ERRORS as exc:
            self._fail(exc)
        current.count += 1
        current.payload_bytes += len(data)
        current.start_ns = min(current.start_ns, timestamp_ns)
        current.end_ns = max(current.end_ns, timestamp_ns)
        self.topics[handle].count += 1
        self._note_commits(current)
        if self._clock() >= self._next_flush:
            self.flush()

    def flush_if_due(self) -> None:
        """Flush if the flush interval has passed (for a caller that is idle between
        messages: :meth:`write` checks by itself)."""
        if not self._closed and self._clock() >= self._next_flush:
            self.flush()

    def flush(self) -> None:
        """Put every message written so far into the storage file (mcap: a chunk and
        the provisional end; sqlite3: a commit) and, for mcap, ``metadata.yaml``.

        Raises:
            BagStorageError: the storage failed (see the module docstring).
        """
        self._check_writable()
        self._next_flush = self._clock() + self.flush_interval_s
        current = self._open
        if current is None:
            return
        try:
            current.storage.flush()
        except STORAGE_ERRORS as exc:
            self._fail(exc)
        self._note_commits(current)
        if self.storage is StorageFormat.MCAP:
            self._write_metadata_or_fail()

    # ----- files ----------------------------------------------------------------------
    def _check_writable(self) -> None:
        if self._closed:
            raise BagWriteError(f'bag {self.path} is closed')

    def _note_commits(self, current: _OpenFile) -> None:
        """After a commit, everything written so far is in the file (a commit writes
        the whole chunk / transaction in progress): remember that state."""
        commits = current.storage.commits
        if commits != current.commits_seen:
            current.commits_seen = commits
            current.flushed = current.record()
            self._flushed_counts = [t.count for t in self.topics]

    def _start_file(self) -> _OpenFile:
        stem = f'{self.path.name}_{len(self._files)}'
        name = stem + STORAGE_SUFFIXES[self.storage]
        staging = self.path / STAGING_DIR / stem
        writer = _FlushingWriter(staging, version=METADATA_VERSION, storage_plugin=_PLUGINS[self.storage])
        if self.compress:
            mode = CompressionMode.STORAGE if self.storage is StorageFormat.MCAP else CompressionMode.MESSAGE
            writer.set_compression(mode, CompressionFormat.ZSTD)
        try:
            staging.parent.mkdir(parents=True, exist_ok=True)
            writer.open()
            if self.storage is StorageFormat.MCAP:
                # The open file descriptor follows the file; it is written in the bag from now on.
                (staging / name).replace(self.path / name)
        except WriterError as exc:
            raise BagWriteError(str(exc)) from None
        except STORAGE_ERRORS as exc:
            with suppress(WriterError, *STORAGE_ERRORS):
                writer.abort()
            self._fail(exc)
        current = self._open = _OpenFile(writer, name, flushed=FileRecord(name, 0, 0, 0))
        for handle in range(len(self.topics)):
            self._connect(current, handle)
        if self.storage is StorageFormat.MCAP:
            self._write_metadata_or_fail()
        return current

    def _connect(self, current: _OpenFile, handle: int) -> None:
        topic = self.topics[handle]
        try:
            current.connections[handle] = current.writer.add_connection(
                topic.name,
                topic.msgtype,
                msgdef=topic.msgdef,
                rihs01=topic.rihs01,
                serialization_format='cdr',
                offered_qos_profiles=list(topic.offered_qos),
            )
        except STORAGE_ERRORS as exc:
            self._fail(exc)

    def _finish_file(self) -> None:
        """Close the open file (summary and footer / final commit) and move it into the bag."""
        current = self._open
        if current is None:
            return
        try:
            current.writer.close()
        except STORAGE_ERRORS as exc:
            if current.writer.storage is not None:
                self._fail(exc)
            # Only rosbags' own metadata.yaml in the staging directory failed: the storage file is whole.
        self._open = None
        staged = current.writer.path / current.path
        if staged.exists():
            staged.replace(self.path / current.path)
        shutil.rmtree(current.writer.path, ignore_errors=True)
        self._files.append(current.record())
        self._flushed_counts = [t.count for t in self.topics]

    def _listed_files(self) -> list[FileRecord]:
        """The files ``metadata.yaml`` lists: the complete ones and an open mcap as flushed."""
        current = self._open
        if current is not None and self.storage is StorageFormat.MCAP:
            return [*self._files, current.flushed]
        return list(self._files)

    def _write_metadata(self) -> None:
        """``metadata.yaml`` of what the listed files hold, written atomically; skipped
        when nothing changed since the last one."""
        files = self._listed_files()
        state = (len(self.topics), *(f.count for f in files), len(files))
        if state == self._metadata_state:
            return
        topics = [replace(t, count=n) for t, n in zip(self.topics, self._flushed_counts, strict=False)]
        message_compression = self.compress and self.storage is StorageFormat.SQLITE3
        write_metadata(self.path, metadata_document(self.storage, topics, files, message_compression))
        self._metadata_state = state

    def _write_metadata_or_fail(self) -> None:
        try:
            self._write_metadata()
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: BaseException) -> NoReturn:
        """End the bag after a storage error with what was flushed before (see the
        module docstring) and raise :class:`BagStorageError`."""
        self._closed = True
        current, self._open = self._open, None
        if current is not None:
            self._note_commits(current)
            with suppress(WriterError, *STORAGE_ERRORS):
                current.writer.abort()
            staged = current.writer.path / current.path
            with suppress(OSError):
                if staged.exists():
                    staged.replace(self.path / current.path)
            if (self.path / current.path).exists():
                self._files.append(current.flushed)
        for topic, flushed in zip(self.topics, self._flushed_counts, strict=False):
            topic.count = flushed
        self._metadata_state = ()
        try:
            self._write_metadata()
            kept = f'bag closed with the {self.message_count} messages flushed before'
        except OSError:
            kept = f'metadata.yaml not updated: run modular-vtol bag reindex {self.path}'
        if not any((self.path / STAGING_DIR).rglob('*' + STORAGE_SUFFIXES[self.storage])):
            shutil.rmtree(self.path / STAGING_DIR, ignore_errors=True)
        raise BagStorageError(f'{self.path}: {storage_failure(exc)}; {kept}') from None
