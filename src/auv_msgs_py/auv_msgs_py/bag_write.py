"""Writing rosbag2 bags (version 9, MCAP or sqlite3) with the ``rosbags`` library: :class:`BagRecorder`.

A bag written here is what ``ros2 bag record`` on Jazzy writes: a directory with
``metadata.yaml`` (version 9, topics with type, serialisation format ``cdr``, offered QoS
profiles, type description hashes) and one storage file (``<name>.mcap`` by default, or
``<name>.db3``).  Payloads are CDR exactly as rclpy serialises them
(``rclpy.serialization.serialize_message``, or the raw bytes a ``raw=True`` subscription
received).

Data safety.  The writer flushes at least every ``flush_period_s`` seconds (and on
:meth:`BagRecorder.flush`): for MCAP the pending chunk is closed (with its CRC-32) and written
to the file, for sqlite3 the open transaction is committed; ``metadata.yaml`` is rewritten
with the counts so far.  A recorder killed with SIGKILL therefore leaves a bag whose data up
to the last flush can be read with ``read_bag(path, recover=True)`` (or rewritten as a closed
bag with ``recover_bag`` / ``auv-bag recover``; :mod:`auv_msgs_py.bag`).

Times are integer nanoseconds (the recorder's clock: receive time, or sim time).
"""

from __future__ import annotations

import contextlib
import os
import struct
import threading
import time
from pathlib import Path
from typing import Any
from zlib import crc32

import yaml

from auv_msgs_py.bag_types import (
    STORAGES,
    BagError,
    first_line,
    message_class,
    message_definition,
    normalize_type,
    qos_to_rosbags,
    type_hash,
)
from auv_msgs_py.inputs import excerpt

__all__ = ['BagRecorder']


def _as_qos_list(qos_profile) -> list:
    """Offered profiles from an rclpy ``QoSProfile``, a rosbags ``Qos`` or a list of those."""
    from rosbags.interfaces import Qos

    if isinstance(qos_profile, Qos):
        return [qos_profile]
    if isinstance(qos_profile, (list, tuple)) and qos_profile and all(isinstance(q, Qos) for q in qos_profile):
        return list(qos_profile)
    return [qos_to_rosbags(qos_profile)]


def _writer_classes():
    """rosbags' Writer with an MCAP storage that stores chunk CRCs (rosbags writes 0 = none)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.storage_mcap import McapWriter
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

    class CrcMcapWriter(McapWriter):
        def close_chunk(self) -> None:
            # The chunk record is <op u8><len u64><start u64><end u64><size u64><crc u32>...:
            # patch the CRC of the uncompressed records in after rosbags wrote the chunk.
            crc = crc32(self.chunk.bio.getvalue())
            start = self.bio.tell()
            super().close_chunk()
            end = self.bio.tell()
            self.bio.seek(start + 33)
            self.bio.write(struct.pack('<I', crc))
            self.bio.seek(end)

    class BagWriter(Writer):
        STORAGE_PLUGINS = {StoragePlugin.SQLITE3: Sqlite3Writer, StoragePlugin.MCAP: CrcMcapWriter}

    return BagWriter, StoragePlugin


class BagRecorder:
    """Write a rosbag2 (version 9) bag.

    Parameters
    ----------
    path : bag directory to create (must not exist).
    storage : ``'mcap'`` (default) or ``'sqlite3'``.
    flush_period_s : data older than this is on disk (chunk closed / transaction committed).
    fsync : also ``os.fsync`` at every flush (survives an OS crash, not only a killed process).

    ``add_topic(name, msgtype, qos_profile)`` then ``write(name, msg_or_bytes, t_ns)``;
    ``close()`` (or use as a context manager).  Thread-safe.
    """

    def __init__(self, path: str | os.PathLike, storage: str = 'mcap', *, flush_period_s: float = 1.0,
                 fsync: bool = False):
        if storage not in STORAGES:
            raise BagError(f'storage: {excerpt(storage)} is not one of {", ".join(STORAGES)}')
        if not (isinstance(flush_period_s, (int, float)) and 0 < flush_period_s < float('inf')):
            raise BagError(f'flush_period_s: must be a positive number of seconds, got {excerpt(flush_period_s)}')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path}: already exists (a bag is never overwritten)')
        self.storage = storage
        self.flush_period_s = float(flush_period_s)
        self.fsync = bool(fsync)
        writer_cls, plugin = _writer_classes()
        self._writer = writer_cls(self.path, version=9,
                                  storage_plugin=plugin.MCAP if storage == 'mcap' else plugin.SQLITE3)
        try:
            self._writer.open()
        except Exception as exc:  # noqa: BLE001 - OSError, WriterError
            raise BagError(f'{self.path}: cannot create bag: {exc}') from None
        self._writer.set_custom_data('writer', 'auv_msgs_py.bag')
        self._conns: dict[str, Any] = {}
        self._classes: dict[str, type] = {}
        self._counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._error: str | None = None
        self._last_flush = time.monotonic()
        self._write_metadata()

    # -- topics and messages
    def add_topic(self, name: str, msgtype: Any, qos_profile=None) -> None:
        """Register topic ``name`` of ``msgtype`` offered with ``qos_profile`` (rclpy ``QoSProfile``)."""
        if not isinstance(name, str) or not name:
            raise BagError(f'topic name must be a non-empty string, got {excerpt(name)}')
        msgtype = normalize_type(msgtype)
        with self._lock:
            self._check_open()
            if name in self._conns:
                if self._conns[name].msgtype != msgtype:
                    raise BagError(f'topic {name}: already added with type {self._conns[name].msgtype}, '
                                   f'not {msgtype}')
                return
            qos = _as_qos_list(qos_profile)
            self._classes[name] = message_class(msgtype)
            self._conns[name] = self._writer.add_connection(
                name, msgtype, msgdef=message_definition(msgtype), rihs01=type_hash(msgtype),
                serialization_format='cdr', offered_qos_profiles=qos)
            self._counts[name] = 0
            self._write_metadata()

    def write(self, topic: str, msg: Any, t_ns: int) -> None:
        """Append ``msg`` (an rclpy message of the topic's type, or its CDR bytes) at ``t_ns``."""
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f'topic {excerpt(topic)} was not added to bag {self.path} '
                           f'(known: {", ".join(self._conns) or "none"})')
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
        else:
            if type(msg) is not self._classes[topic]:
                raise BagError(f'topic {topic}: expected a {conn.msgtype} message, got {type(msg).__name__}')
            from rclpy.serialization import serialize_message
            data = serialize_message(msg)
        if isinstance(t_ns, bool) or not isinstance(t_ns, int) or t_ns < 0:
            try:
                t_ns = int(t_ns)
            except (TypeError, ValueError):
                raise BagError(f'topic {topic}: t_ns must be a non-negative integer, got {excerpt(t_ns)}') from None
            if t_ns < 0:
                raise BagError(f'topic {topic}: t_ns must be a non-negative integer, got {excerpt(t_ns)}')
        with self._lock:
            self._check_open()
            try:
                self._writer.write(conn, t_ns, data)
                self._counts[topic] += 1
                if time.monotonic() - self._last_flush >= self.flush_period_s:
                    self._flush_locked()
            except OSError as exc:
                raise self._broke(exc) from None

    def flush(self) -> None:
        """Put everything written so far on disk (readable after a SIGKILL with ``recover=True``)."""
        with self._lock:
            if not self._closed:
                self._check_open()
                try:
                    self._flush_locked()
                except OSError as exc:
                    raise self._broke(exc) from None

    def close(self) -> None:
        """Finish the bag (MCAP summary and footer, final ``metadata.yaml``).  Idempotent.

        A bag whose storage failed (a full disk) cannot be finished: :class:`BagError` says so, and what was
        flushed before stays readable with ``recover=True``.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._error is not None:
                self._abandon()         # no footer: the bag stays labelled unfinished, never "complete"
                raise BagError(self._error)
            try:
                self._writer.close()
            except Exception as exc:  # noqa: BLE001
                self._abandon()
                raise BagError(f'{self.path}: cannot close bag: {first_line(exc)}') from None

    def _abandon(self) -> None:
        """Let go of the storage file without finishing it (what a killed recorder leaves)."""
        st = getattr(self._writer, 'storage', None)
        for name in ('bio', 'conn'):
            handle = getattr(st, name, None)
            if handle is not None:
                with contextlib.suppress(Exception):
                    handle.close()

    @property
    def error(self) -> str | None:
        """Why the storage stopped taking messages (a full disk), or ``None``."""
        return self._error

    def _broke(self, exc: OSError) -> BagError:
        # The storage cannot take more (ENOSPC, EFBIG, EIO): every later write fails the same way at once,
        # and the bag stays unfinished (readable up to its last good flush with recover=True).
        self._error = (f'{self.path}: cannot write the bag ({exc.strerror or exc}); it is kept unfinished, '
                       f'readable up to its last flush with `auv-bag info --recover`')
        return BagError(self._error)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._counts)

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def set_custom_data(self, key: str, value: str) -> None:
        """Store ``key: value`` (strings) in ``metadata.yaml``'s ``custom_data`` (and the MCAP metadata)."""
        if not isinstance(key, str) or not isinstance(value, str):
            raise BagError(f'custom data must be string: string, got {excerpt(key)}: {type(value).__name__}')
        with self._lock:
            self._check_open()
            self._writer.set_custom_data(key, value)
            self._write_metadata()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type."""
        return {k: c.msgtype for k, c in self._conns.items()}

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc) -> None:
        # Close even on an exception: the data written so far is what the user wants to see.
        self.close()

    def __del__(self):  # pragma: no cover - best effort if a user forgets close()
        try:
            if not self._closed:
                self.close()
        except Exception:  # noqa: BLE001
            pass

    # -- internals
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'{self.path}: bag is closed')
        if self._error is not None:
            raise BagError(self._error)

    def _flush_locked(self) -> None:
        st = self._writer.storage
        if self.storage == 'mcap':
            if st.chunk.msgs:
                st.close_chunk()
            st.bio.flush()
            if self.fsync:
                os.fsync(st.bio.fileno())
        else:
            st.conn.commit()
        self._write_metadata()
        self._last_flush = time.monotonic()

    def _write_metadata(self) -> None:
        """``metadata.yaml`` as rosbags writes it at close, with the counts so far."""
        from rosbags.rosbag2.metadata import dump_qos_v9

        w = self._writer
        count = sum(w.counts.values())
        start = w.min_timestamp if count else 0
        duration = max(0, w.max_timestamp - w.min_timestamp) if count else 0
        name = w.storage.path.name
        info = {
            'version': 9, 'storage_identifier': self.storage, 'relative_file_paths': [name],
            'duration': {'nanoseconds': duration}, 'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': c.topic, 'type': c.msgtype, 'serialization_format': 'cdr',
                                    'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
                                    'type_description_hash': c.digest},
                 'message_count': w.counts[c.id]} for c in w.connections],
            'compression_format': '', 'compression_mode': '',
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': dict(w.custom_data) or None, 'ros_distro': 'rosbags',
        }
        from auv_msgs_py.atomic import atomic_write
        atomic_write(self.path / 'metadata.yaml', yaml.safe_dump({'rosbag2_bagfile_information': info},
                                                                 sort_keys=False), fsync=self.fsync)
