"""Repairing a bag after a crash or a full disk (``modular-vtol bag reindex DIR``, the
counterpart of ``ros2 bag reindex``). No rclpy.

:func:`reindex` makes a directory of storage files a readable bag again:

1. A storage file left in the staging directory (:data:`~modular_vtol_sim.bags.writer.STAGING_DIR`)
   by a recorder that died is moved into the bag. Every sqlite3 file is first opened
   read-write, which lets sqlite roll back an interrupted commit from its journal,
   and checked (``PRAGMA integrity_check``).
2. An mcap file without a summary (unterminated after a crash, or ended by the
   recorder's provisional footer) is rewritten: every complete record up to the first
   incomplete or unreadable one is kept (chunks whole or not at all), and the file
   gets a summary (schemas, channels, statistics, chunk indexes) and a footer. The new
   file is written beside the old one and renamed over it, so a failed repair (a full
   disk) leaves the original untouched. An mcap that already has a summary is left
   byte for byte as it is, so reindexing a sound bag changes no storage file.
3. ``metadata.yaml`` is rebuilt from the storage files alone (topics, types, offered
   QoS, counts, time spans), keeping type hashes from the previous one when the
   storage does not hold them (mcap), otherwise hashing the stored definitions.

Call sequence::

    report = reindex('out/demo/bag')   # BagRepairError: not a bag, unreadable file
    report.message_count, report.repaired, report.recovered
"""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
import struct
from collections.abc import Iterator
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapFileWriter
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinitionFormat
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import TypesysError

from modular_vtol_sim.bags.writer import (
    MCAP_MAGIC,
    METADATA_FILE,
    STAGING_DIR,
    STORAGE_ERRORS,
    STORAGE_SUFFIXES,
    FileRecord,
    StorageFormat,
    TopicRecord,
    metadata_document,
    storage_failure,
    write_metadata,
)

#: Suffix of the repaired mcap while it is written (not ``.mcap``: never taken for a storage file).
REPAIR_SUFFIX = '.reindex-tmp'
#: The zstd frame magic: sqlite3 messages stored with per-message compression start with it (CDR never does).
ZSTD_MAGIC = b'\x28\xb5\x2f\xfd'
#: Footer record: opcode (1) + length (8) + summary start (8) + summary offset start (8) + CRC (4), then the magic.
MCAP_FOOTER_BYTES = 29
#: What a damaged mcap record can raise while it is parsed or decompressed.
MCAP_RECORD_ERRORS: tuple[type[Exception], ...] = (McapError, struct.error, ValueError, EOFError, zstandard.ZstdError)
#: What ends the reading of an mcap file's records: its end, or a damaged record.
MCAP_RECORDS_END: tuple[type[Exception], ...] = (StopIteration, *MCAP_RECORD_ERRORS)
#: What opening a repaired mcap file for reading can raise when it is still damaged.
MCAP_OPEN_ERRORS: tuple[type[Exception], ...] = (ReaderError, OSError, *MCAP_RECORD_ERRORS)
_SPLIT_INDEX = re.compile(r'_(\d+)$')


class BagRepairError(Exception):
    """A directory that cannot be made a bag (no storage file, an unreadable file, a
    failed write); the message is one line naming the path."""


@dataclass(frozen=True)
class ReindexReport:
    """What :func:`reindex` did.

    Attributes:
        files: the storage files listed in the new ``metadata.yaml``, in order.
        recovered: files moved in from the staging directory.
        repaired: mcap files rewritten with a summary.
        message_count: messages in the bag.
    """

    path: Path
    storage: StorageFormat
    files: tuple[str, ...]
    recovered: tuple[str, ...]
    repaired: tuple[str, ...]
    message_count: int


def reindex(path: str | os.PathLike[str]) -> ReindexReport:
    """Make the bag directory ``path`` readable again; see the module docstring.

    Raises:
        BagRepairError: ``path`` holds no storage file, holds both kinds, or a file
            cannot be read or repaired.
    """
    bag = Path(path)
    if not bag.is_dir():
        raise BagRepairError(f'{bag}: not a directory')
    previous_hashes = _previous_type_hashes(bag)
    recovered = _adopt_staged(bag)
    files, storage = _storage_files(bag)
    repaired: list[str] = []
    for file in files:
        if storage is StorageFormat.SQLITE3:
            _recover_sqlite(file)
        elif _repair_mcap(file):
            repaired.append(file.name)
    topics, records, message_compression = _scan(files, storage, previous_hashes)
    try:
        write_metadata(bag, metadata_document(storage, topics, records, message_compression))
    except OSError as exc:
        raise BagRepairError(f'{bag / METADATA_FILE}: {storage_failure(exc)}') from None
    if not any((bag / STAGING_DIR).rglob('*' + STORAGE_SUFFIXES[storage])):
        shutil.rmtree(bag / STAGING_DIR, ignore_errors=True)
    return ReindexReport(
        bag, storage, tuple(f.name for f in files), tuple(recovered), tuple(repaired), sum(r.count for r in records)
    )


# ----- files ------------------------------------------------------------------------
def _split_order(file: Path) -> tuple[int, str]:
    """Files in split order: by the ``_<k>`` of ``<bag>_<k>.<ext>``, then by name."""
    match = _SPLIT_INDEX.search(file.stem)
    return (int(match.group(1)) if match else -1, file.name)


def _adopt_staged(bag: Path) -> list[str]:
    """Move storage files a dead recorder left in the staging directory into the bag
    (a sqlite3 file after recovery in place, where its journal belongs)."""
    moved = []
    staging = bag / STAGING_DIR
    for suffix in STORAGE_SUFFIXES.values():
        for staged in sorted(staging.glob(f'*/*{suffix}')) if staging.is_dir() else []:
            target = bag / staged.name
            if target.exists():
                raise BagRepairError(f'{staged}: a file of that name is already in the bag; move one away first')
            if suffix == STORAGE_SUFFIXES[StorageFormat.SQLITE3]:
                _recover_sqlite(staged)
            try:
                staged.replace(target)
            except OSError as exc:
                raise BagRepairError(f'{staged}: {storage_failure(exc)}') from None
            moved.append(staged.name)
    return moved


def _storage_files(bag: Path) -> tuple[list[Path], StorageFormat]:
    found = {fmt: sorted(bag.glob('*' + suffix), key=_split_order) for fmt, suffix in STORAGE_SUFFIXES.items()}
    kinds = [fmt for fmt, files in found.items() if files]
    if not kinds:
        raise BagRepairError(f'{bag}: no bag storage file (.mcap or .db3) in it; not a rosbag2 bag')
    if len(kinds) > 1:
        raise BagRepairError(f'{bag}: holds both .mcap and .db3 files; keep one kind per bag')
    return found[kinds[0]], kinds[0]


def _previous_type_hashes(bag: Path) -> dict[tuple[str, str], str]:
    """Type hashes by (topic, type) from an existing ``metadata.yaml``, if it parses."""
    try:
        info = yaml.safe_load((bag / METADATA_FILE).read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        return {
            (t['topic_metadata']['name'], t['topic_metadata']['type']): str(
                t['topic_metadata']['type_description_hash']
            )
            for t in info['topics_with_message_count']
            if t['topic_metadata'].get('type_description_hash')
        }
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return {}


# ----- sqlite3 ----------------------------------------------------------------------
def _recover_sqlite(db: Path) -> None:
    """Open read-write (sqlite rolls back an interrupted commit from the hot journal
    beside the file) and check the database."""
    try:
        connection = sqlite3.connect(db)
        try:
            (result,) = connection.execute('PRAGMA integrity_check').fetchone()
        finally:
            connection.close()
    except sqlite3.Error as exc:
        raise BagRepairError(f'{db}: {storage_failure(exc)}') from None
    if result != 'ok':
        raise BagRepairError(f'{db}: sqlite integrity check failed: {result}')


# ----- mcap -------------------------------------------------------------------------
def _has_summary(file: Path) -> bool:
    """Whether the mcap ends with a footer that points at a summary."""
    size = file.stat().st_size
    if size < 2 * len(MCAP_MAGIC) + MCAP_FOOTER_BYTES:
        return False
    with file.open('rb') as stream:
        stream.seek(size - MCAP_FOOTER_BYTES - len(MCAP_MAGIC))
        tail = stream.read()
    if tail[-len(MCAP_MAGIC) :] != MCAP_MAGIC or tail[0] != 0x02:
        return False
    (summary_start,) = struct.unpack_from('<Q', tail, 9)
    return 0 < summary_start < size


def _complete_records(file: Path) -> Iterator[Any]:
    """The records of ``file`` in order, chunks opened, up to the first incomplete or
    unreadable one (a chunk is kept whole or not at all)."""
    with file.open('rb') as stream:
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagRepairError(f'{file}: not an mcap file (bad magic)')
        stream.seek(0)
        records = StreamReader(stream, emit_chunks=True).records
        while True:
            try:
                record = next(records)
                inner = breakup_chunk(record) if isinstance(record, Chunk) else [record]
            except MCAP_RECORDS_END:
                return
            if isinstance(record, Chunk):
                yield record
            yield from inner


def _repair_mcap(file: Path) -> bool:
    """Rewrite ``file`` with a summary if it has none; returns whether it did."""
    if file.stat().st_size < len(MCAP_MAGIC):
        raise BagRepairError(f'{file}: not an mcap file (only {file.stat().st_size} bytes)')
    if _has_summary(file):
        return False
    tmp = file.with_name(file.name + REPAIR_SUFFIX)
    try:
        with tmp.open('wb') as out:
            _rewrite_mcap(file, out)
            out.flush()
            os.fsync(out.fileno())
        tmp.replace(file)
    except STORAGE_ERRORS as exc:
        with suppress(OSError):
            tmp.unlink()
        raise BagRepairError(f'{file}: repair not written ({storage_failure(exc)}); the file is unchanged') from None
    return True


def _rewrite_mcap(source: Path, out: Any) -> None:
    """Copy every complete record of ``source`` into a new, indexed mcap on ``out``."""
    writer: McapFileWriter | None = None
    profile, library = 'ros2', 'modular-vtol reindex'
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    pending: list[Any] = []

    def started(compression: str) -> McapFileWriter:
        nonlocal writer
        if writer is None:
            kind = CompressionType.ZSTD if compression == 'zstd' else CompressionType.NONE
            writer = McapFileWriter(out, compression=kind)
            writer.start(profile=profile, library=library)
            for record in pending:
                _copy(writer, record)
        return writer

    def _copy(target: McapFileWriter, record: Any) -> None:
        if isinstance(record, Schema):
            schema_ids[record.id] = target.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel):
            channel_ids[record.id] = target.register_channel(
                record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0), record.metadata
            )
        elif isinstance(record, Message) and record.channel_id in channel_ids:
            target.add_message(
                channel_ids[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence
            )
        elif isinstance(record, Metadata):
            target.add_metadata(record.name, record.metadata)
        elif isinstance(record, Attachment):
            target.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)

    for record in _complete_records(source):
        if isinstance(record, Header):
            profile, library = record.profile, record.library
        elif isinstance(record, Chunk):
            started(record.compression)
        elif writer is None:
            pending.append(record)
        else:
            _copy(writer, record)
    started('').finish()


def _mcap_reader(file: Path) -> McapReader:
    reader = McapReader(file)
    try:
        reader.open()
    except MCAP_OPEN_ERRORS as exc:
        raise BagRepairError(f'{file}: unreadable after repair: {exc}') from None
    return reader


def _sqlite_reader(file: Path) -> Sqlite3Reader:
    reader = Sqlite3Reader(file)
    try:
        reader.open()
    except (ReaderError, OSError, sqlite3.Error) as exc:
        raise BagRepairError(f'{file}: unreadable: {exc}') from None
    return reader


# ----- metadata ---------------------------------------------------------------------
def _type_hash(connection: Connection, previous: dict[tuple[str, str], str]) -> str:
    """RIHS01 of a connection's type: stored (sqlite3), from the previous metadata, or
    computed from the stored definition; '' when none of them is available."""
    if connection.digest:
        return connection.digest
    known = previous.get((connection.topic, connection.msgtype))
    if known:
        return known
    if connection.msgdef.format is MessageDefinitionFormat.MSG and connection.msgdef.data:
        store = get_typestore(Stores.EMPTY)
        try:
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
            return store.hash_rihs01(connection.msgtype)
        except (TypesysError, KeyError, ValueError):
            pass
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    return jazzy.hash_rihs01(connection.msgtype) if connection.msgtype in jazzy.fielddefs else ''


def _scan(
    files: list[Path],
    storage: StorageFormat,
    previous: dict[tuple[str, str], str],
) -> tuple[list[TopicRecord], list[FileRecord], bool]:
    """Topics (with counts), file records and per-message compression of the files."""
    topics: dict[tuple[str, str], TopicRecord] = {}
    records: list[FileRecord] = []
    message_compression = False
    for file in files:
        reader = _mcap_reader(file) if storage is StorageFormat.MCAP else _sqlite_reader(file)
        try:
            for connection in reader.connections:
                key = (connection.topic, connection.msgtype)
                if key not in topics:
                    ext = connection.ext
                    qos = tuple(ext.offered_qos_profiles) if isinstance(ext, ConnectionExtRosbag2) else ()
                    topics[key] = TopicRecord(
                        connection.topic,
                        connection.msgtype,
                        qos,
                        connection.msgdef.data,
                        _type_hash(connection, previous),
                    )
                topics[key].count += connection.msgcount
            meta = reader.metadata
            count = meta.message_count
            # rosbags reports end_time one ns past the last message.
            records.append(
                FileRecord(file.name, meta.start_time if count else 0, meta.end_time - 1 if count else 0, count)
            )
            if storage is StorageFormat.SQLITE3 and count and not message_compression:
                _, _, first = next(iter(reader.messages(reader.connections)))
                message_compression = bytes(first[: len(ZSTD_MAGIC)]) == ZSTD_MAGIC
        finally:
            reader.close()
    return list(topics.values()), records, message_compression
