"""rosbag2 bags (version 9, MCAP or sqlite3) written and read with the ``rosbags`` library.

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
bag with :func:`recover_bag` / ``auv-bag recover``).  Without ``recover=True`` an unfinished,
truncated or corrupt bag raises :class:`BagError` with a one-line reason.

Times are integer nanoseconds (the recorder's clock: receive time, or sim time).
"""

from __future__ import annotations

import contextlib
import importlib
import itertools
import json
import os
import shutil
import sqlite3
import struct
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from functools import cache, lru_cache
from io import BytesIO
from pathlib import Path
from typing import Any
from zlib import crc32

import yaml

from auv_msgs_py.inputs import excerpt

__all__ = ['BagError', 'BagRecorder', 'BagInfo', 'TopicInfo', 'read_bag', 'read_bag_raw', 'bag_info',
           'recover_bag', 'select_topics', 'normalize_type', 'message_class', 'type_hash', 'qos_to_rosbags',
           'qos_from_rosbags', 'STORAGES', 'topic_in_bag', 'node_parameters_file']

STORAGES = ('mcap', 'sqlite3')
_MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(RuntimeError):
    """A bag cannot be written or read; the message is one line naming the bag and the reason."""


# ----------------------------------------------------------------------------------------------
# Types, hashes, QoS


def normalize_type(msgtype: Any) -> str:
    """``'pkg/msg/Name'`` from ``'pkg/msg/Name'``, ``'pkg/Name'`` or an rclpy message class."""
    if isinstance(msgtype, type):
        pkg = msgtype.__module__.split('.')[0]
        return f'{pkg}/msg/{msgtype.__name__}'
    if not isinstance(msgtype, str):
        raise BagError(f'message type must be a string like "nav_msgs/msg/Odometry" or a class, got {excerpt(msgtype)}')
    parts = msgtype.strip('/').split('/')
    if len(parts) == 2 and all(parts):
        return f'{parts[0]}/msg/{parts[1]}'
    if len(parts) == 3 and all(parts) and parts[1] == 'msg':
        return '/'.join(parts)
    raise BagError(f'message type {excerpt(msgtype)} is not of the form "pkg/msg/Name"')


@cache
def message_class(msgtype: str):
    """The rclpy message class of ``'pkg/msg/Name'``."""
    pkg, _, name = normalize_type(msgtype).split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {excerpt(msgtype)} is not installed (no {pkg}.msg.{name})') from None


@lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _share_dirs() -> list[Path]:
    import sys

    dirs = [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    dirs.append(Path(sys.prefix) / 'share')
    return dirs


@cache
def _wheel_type_hash(msgtype: str) -> str | None:
    """The RIHS01 hash the installed interface package advertises (``share/<pkg>/msg/<Name>.json``)."""
    pkg, _, name = msgtype.split('/')
    for share in _share_dirs():
        path = share / pkg / 'msg' / f'{name}.json'
        if path.is_file():
            try:
                hashes = json.loads(path.read_text())['type_hashes']
            except (OSError, ValueError, KeyError):
                return None
            for entry in hashes:
                if entry.get('type_name') == msgtype:
                    return entry.get('hash_string')
    return None


@cache
def type_hash(msgtype: str) -> str:
    """RIHS01 type description hash of ``msgtype``: the installed package's, else rosbags' own."""
    msgtype = normalize_type(msgtype)
    found = _wheel_type_hash(msgtype)
    if found:
        return found
    try:
        return _typestore().hash_rihs01(msgtype)
    except Exception as exc:  # rosbags raises its own TypesysError subclasses
        raise BagError(f'no type description for {excerpt(msgtype)}: {exc}') from None


@cache
def _msgdef(msgtype: str) -> str:
    try:
        return _typestore().generate_msgdef(msgtype, ros_version=2)[0]
    except Exception as exc:  # noqa: BLE001 - any typestore failure means "unknown type"
        raise BagError(f'no message definition for {excerpt(msgtype)} in the Jazzy type store: {exc}') from None


def _qos_time(duration) -> Any:
    from rosbags.interfaces import QosTime

    ns = int(getattr(duration, 'nanoseconds', 0))
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def qos_to_rosbags(profile=None):
    """rosbags ``Qos`` of an rclpy ``QoSProfile`` (``None``: reliable, volatile, keep last 10)."""
    from rclpy.qos import QoSProfile
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

    if profile is None:
        profile = QoSProfile(depth=10)
    if not isinstance(profile, QoSProfile):
        raise BagError(f'qos_profile must be an rclpy QoSProfile, got {excerpt(profile)}')
    return Qos(history=QosHistory[profile.history.name], depth=int(profile.depth),
               reliability=QosReliability[profile.reliability.name],
               durability=QosDurability[profile.durability.name],
               deadline=_qos_time(profile.deadline), lifespan=_qos_time(profile.lifespan),
               liveliness=QosLiveliness[profile.liveliness.name],
               liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def _as_qos_list(qos_profile) -> list:
    """Offered profiles from an rclpy ``QoSProfile``, a rosbags ``Qos`` or a list of those."""
    from rosbags.interfaces import Qos

    if isinstance(qos_profile, Qos):
        return [qos_profile]
    if isinstance(qos_profile, (list, tuple)) and qos_profile and all(isinstance(q, Qos) for q in qos_profile):
        return list(qos_profile)
    return [qos_to_rosbags(qos_profile)]


def qos_from_rosbags(qos_list) -> Any:
    """An rclpy ``QoSProfile`` that matches the recorded offered profiles (for replay).

    Several publishers may have offered different profiles: replay is reliable only if all
    were, transient local only if all were (what ``ros2 bag play`` does).
    """
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if not qos_list:
        return QoSProfile(depth=10)
    reliable = all(q.reliability.name == 'RELIABLE' for q in qos_list)
    transient = all(q.durability.name == 'TRANSIENT_LOCAL' for q in qos_list)
    first = qos_list[0]
    depth = max(1, max(int(q.depth) for q in qos_list))
    profile = QoSProfile(
        history=HistoryPolicy.KEEP_ALL if first.history.name == 'KEEP_ALL' else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)
    if first.deadline.sec or first.deadline.nsec:
        profile.deadline = Duration(seconds=first.deadline.sec, nanoseconds=first.deadline.nsec)
    return profile


# ----------------------------------------------------------------------------------------------
# Writing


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
                name, msgtype, msgdef=_msgdef(msgtype), rihs01=type_hash(msgtype),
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
                raise BagError(f'{self.path}: cannot close bag: {_first_line(exc)}') from None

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


# ----------------------------------------------------------------------------------------------
# Reading


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag."""

    name: str
    msgtype: str
    count: int
    qos: list = field(default_factory=list)  # rosbags Qos entries (offered profiles)
    type_hash: str = ''


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds.  ``complete`` is False for a bag whose writer never closed it."""

    path: Path
    storage: str
    complete: bool
    topics: dict[str, TopicInfo]
    message_count: int
    start_ns: int
    end_ns: int
    note: str = ''
    custom_data: dict = field(default_factory=dict)  # metadata.yaml's custom_data (strings)
    lost_messages: int = 0  # messages lost in corrupt chunks (recover=True; -1: some, number unknown), or declared

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9 if self.message_count else 0.0


@dataclass
class _Opened:
    info: BagInfo
    messages: Any  # callable(topics: set[str] | None) -> iterator of (topic, t_ns, bytes)


def _metadata(meta: Path) -> dict:
    """``rosbag2_bagfile_information`` of a ``metadata.yaml`` (the suite's bounded YAML reader)."""
    from auv_msgs_py.yaml_files import load_yaml
    return load_yaml(meta, 'rosbag2 metadata file', BagError)['rosbag2_bagfile_information']


def _storage_file(path: Path) -> tuple[str, list[Path], bool]:
    """(storage id, storage files, compressed) of a bag directory or a bare ``.mcap`` / ``.db3`` file."""
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    if path.is_file():
        kinds = {'.mcap': 'mcap', '.db3': 'sqlite3'}
        if path.suffix not in kinds:
            raise BagError(f'{path}: not a bag (expected a directory, a .mcap or a .db3 file)')
        return kinds[path.suffix], [path], False
    meta = path / 'metadata.yaml'
    if meta.is_file():
        try:
            info = _metadata(meta)
            storage = info['storage_identifier']
            files = [path / Path(p).name for p in info['relative_file_paths']]
            compressed = bool(info.get('compression_mode')) and str(info.get('compression_mode')).lower() != 'none'
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - yaml errors, wrong layout
            raise BagError(f'{meta}: not a rosbag2 metadata file ({type(exc).__name__}: {exc})'.splitlines()[0]) \
                from None
        if storage not in STORAGES:
            raise BagError(f'{path}: storage {excerpt(storage)} is not supported (only {", ".join(STORAGES)})')
        if not files:
            raise BagError(f'{path}: metadata.yaml lists no storage file')
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise BagError(f'{path}: storage file {missing[0]} is missing')
        return storage, files, compressed
    found = sorted(path.glob('*.mcap')) + sorted(path.glob('*.db3'))
    if len(found) != 1:
        raise BagError(f'{path}: not a bag (no metadata.yaml and {len(found)} storage files)')
    return ('mcap' if found[0].suffix == '.mcap' else 'sqlite3'), found, False


def _mcap_complete(file: Path) -> bool:
    size = file.stat().st_size
    if size < 8 + 37:
        return False
    with file.open('rb') as f:
        f.seek(-37, 2)
        tail = f.read(37)
    return tail[0] == 0x02 and tail[-8:] == _MCAP_MAGIC


def _sqlite_complete(path: Path, file: Path) -> bool:
    """True for a closed sqlite3 bag, False for an unfinished one; BagError if it is no database."""
    for suffix in ('-journal', '-wal'):
        extra = file.with_name(file.name + suffix)
        if extra.exists() and extra.stat().st_size > 0:
            return False
    try:
        con = sqlite3.connect(f'file:{file}?mode=ro&immutable=1', uri=True)
        try:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            check = con.execute('PRAGMA quick_check').fetchone()[0]
            if check != 'ok':
                raise BagError(f'{path}: corrupt sqlite3 file {file.name} (quick_check: {check})')
            if not {'topics', 'messages'} <= tables:
                raise BagError(f'{path}: {file.name} is not a rosbag2 database (tables: {", ".join(sorted(tables))})')
            return 'metadata' in tables and con.execute('SELECT count(*) FROM metadata').fetchone()[0] > 0
        finally:
            con.close()
    except sqlite3.Error as exc:
        raise BagError(f'{path}: corrupt sqlite3 file {file.name} ({_first_line(exc)})') from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f'{type(exc).__name__}: {text[0]}' if text else type(exc).__name__


def _open_complete(path: Path, storage: str, file: Path) -> _Opened:
    from rosbags.rosbag2 import Reader

    target = path if (path.is_dir() and (path / 'metadata.yaml').is_file()) else file
    try:
        with Reader(target) as reader:
            topics = {c.topic: TopicInfo(c.topic, c.msgtype, c.msgcount, list(c.ext.offered_qos_profiles),
                                         c.digest) for c in reader.connections}
            count, start, end = reader.message_count, reader.start_time, reader.end_time
    except Exception as exc:  # noqa: BLE001 - rosbags ReaderError, OSError, struct/yaml errors
        raise BagError(f'{path}: cannot read bag ({_first_line(exc)})') from None
    info = BagInfo(path, storage, True, topics, count, start if count else 0, (end - 1) if count else 0)

    def messages(wanted):
        try:
            with Reader(target) as reader:
                conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
                if not conns:
                    return
                for conn, t_ns, data in reader.messages(connections=conns):
                    yield conn.topic, t_ns, data
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - corruption found while reading
            raise BagError(f'{path}: corrupt bag ({_first_line(exc)})') from None

    return _Opened(info, messages)


_KNOWN_OPS = frozenset(range(0x01, 0x12))


def _recover_mcap(path: Path, file: Path) -> tuple[dict[str, TopicInfo], list, str, bool]:
    """Every intact message of an MCAP file, read front to back without the summary.

    Records are walked by their own framing (opcode, length); each chunk's CRC is checked.  A chunk that
    fails (bad CRC, bad compression, a broken header) is skipped and the walk goes on after it, or, when its
    length itself is broken, at the next record that parses (a chunk whose CRC holds): every readable
    message after a corrupt chunk is kept.  The messages lost in a skipped chunk are counted from the
    message-index records that follow it (per topic, with their times).  Returns ``(topics, messages, note,
    whole)``: ``whole`` is true when the footer was reached and nothing was lost.
    """
    import mmap

    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import breakup_chunk
    from rosbags.rosbag2.metadata import parse_qos

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, list]] = {}
    msgs: list[tuple[int, int, str, bytes]] = []
    losses: list[dict] = []          # skipped chunks: offset, reason, counts per channel, times
    tail = ''
    footer = False

    def take(rec) -> None:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec.name
        elif isinstance(rec, Channel):
            try:
                qos = parse_qos(rec.metadata.get('offered_qos_profiles', ''))
            except Exception:  # noqa: BLE001 - bad QoS text: keep the data anyway
                qos = []
            channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ''), qos)
        elif isinstance(rec, Message):
            msgs.append((rec.log_time, len(msgs), rec.channel_id, bytes(rec.data)))

    def chunk_at(buf, pos, n):
        """The parsed, CRC-checked chunk record at ``pos`` and its end, or raise ValueError/McapError."""
        length = struct.unpack_from('<Q', buf, pos + 1)[0]
        end = pos + 9 + length
        if end > n:
            raise ValueError('its length runs past the end of the file')
        chunk = Chunk.read(ReadDataStream(BytesIO(buf[pos + 9:end])))
        records = breakup_chunk(chunk, validate_crc=True)
        return chunk, records, end

    def resync(buf, pos, n) -> int | None:
        """The offset of the next chunk after ``pos`` that parses and passes its CRC."""
        p = pos + 1
        while True:
            p = buf.find(b'\x06', p, n)
            if p < 0 or p + 9 > n:
                return None
            try:
                chunk_at(buf, p, n)
                return p
            except (ValueError, McapError, struct.error, UnicodeDecodeError, MemoryError, OverflowError):
                p += 1

    with file.open('rb') as fh:
        size = os.fstat(fh.fileno()).st_size
        buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) if size else b''
        try:
            n = len(buf)
            pos = len(_MCAP_MAGIC)
            last_loss = None                 # message indexes right after a skipped chunk count its loss
            while pos < n:
                if pos + 9 > n:
                    tail = 'truncated: the writer stopped before closing it; read up to its last flush'
                    break
                op = buf[pos]
                length = struct.unpack_from('<Q', buf, pos + 1)[0]
                end = pos + 9 + length
                if op not in _KNOWN_OPS or end > n:
                    nxt = resync(buf, pos, n)
                    if nxt is None:
                        tail = ('truncated: the writer stopped before closing it; read up to its last flush'
                                if op in _KNOWN_OPS else f'unreadable from byte {pos} on (no intact chunk after it)')
                        break
                    losses.append({'offset': pos, 'reason': f'{nxt - pos} bytes that are no record (skipped)',
                                   'counts': {}, 't': []})
                    last_loss, pos = losses[-1], nxt
                    continue
                if op == 0x06:
                    try:
                        _, records, end = chunk_at(buf, pos, n)
                    except (ValueError, McapError, struct.error, UnicodeDecodeError, MemoryError,
                            OverflowError) as exc:
                        t0, t1 = struct.unpack_from('<QQ', buf, pos + 9) if pos + 25 <= n else (None, None)
                        losses.append({'offset': pos, 'reason': _first_line(exc), 'counts': {},
                                       't': [t for t in (t0, t1) if t is not None and t < 2**63 - 1]})
                        last_loss = losses[-1]
                        pos = end
                        continue
                    last_loss = None
                    for rec in records:
                        take(rec)
                elif op == 0x07 and last_loss is not None:
                    cid, nbytes = struct.unpack_from('<HI', buf, pos + 9)
                    entries = nbytes // 16
                    last_loss['counts'][cid] = last_loss['counts'].get(cid, 0) + entries
                    if entries:
                        first_t = struct.unpack_from('<Q', buf, pos + 15)[0]
                        last_t = struct.unpack_from('<Q', buf, pos + 15 + 16 * (entries - 1))[0]
                        last_loss['t'] += [first_t, last_t]
                elif op in (0x03, 0x04, 0x05):
                    stream = ReadDataStream(BytesIO(buf[pos + 9:end]))
                    take({0x03: Schema.read, 0x04: Channel.read}[op](stream) if op != 0x05
                         else Message.read(stream, length))
                    last_loss = None
                elif op == 0x02:
                    footer = True
                    break
                elif op != 0x07:
                    last_loss = None
                pos = end
        finally:
            if size:
                buf.close()
    if not footer and not tail:                 # cut exactly between two records: still no end
        tail = 'truncated: no footer (the writer stopped before closing it, or the file was cut)'
    if not msgs and not channels and (losses or tail):
        raise BagError(f'{path}: corrupt MCAP file {file.name} ({(losses[0]["reason"] if losses else tail)})')
    fallback = _metadata_topics(path)
    names = {cid: (channels[cid] if cid in channels else fallback.get(cid)) for cid in
             {m[2] for m in msgs} | {c for loss in losses for c in loss['counts']}}
    out = []
    counts: dict[str, int] = {}
    for t_ns, _, cid, data in sorted(msgs):
        ch = names.get(cid)
        if ch is None:
            continue
        counts[ch[0]] = counts.get(ch[0], 0) + 1
        out.append((t_ns, ch[0], data))
    known = dict(fallback) if losses else {}
    known.update(channels)
    topics = {name: TopicInfo(name, msgtype, counts.get(name, 0), qos, _safe_hash(msgtype))
              for name, msgtype, qos in known.values()}
    notes = [_loss_text(loss, names) for loss in losses]
    lost = sum(sum(loss['counts'].values()) for loss in losses)
    if losses:
        unknown = any(not loss['counts'] for loss in losses)
        notes.insert(0, f'{len(losses)} corrupt chunk(s) skipped, {"at least " if unknown else ""}{lost} message(s) '
                        f'lost, {len(out)} kept')
        if unknown:
            lost = -1               # a part whose message count could not be read: lost, number unknown
    if tail:
        # a truncated tail is a loss too (a complete bag cut in half was "complete, lost 0" with 40 % of it):
        # what metadata.yaml declared for this file beyond what was read, else an unknown number
        declared = _declared_count(path, file)
        if declared is None:
            lost = -1
            notes.append(tail + '; an unknown number of messages after it lost')
        elif declared > len(out) + max(lost, 0):
            missing = declared - len(out) - max(lost, 0)
            lost = -1 if lost < 0 else lost + missing
            notes.append(f'{tail}; {missing} of the {declared} messages metadata.yaml declares lost')
        else:
            notes.append(tail)
    return topics, [(t, topic, data) for t, topic, data in out], '; '.join(notes), (footer and not losses, lost)


def _declared_count(path: Path, file: Path) -> int | None:
    """The message count ``metadata.yaml`` declares for storage ``file`` of bag ``path`` (None: none declared; a
    killed recorder's metadata declares what it had flushed)."""
    meta = path / 'metadata.yaml'
    if not (path.is_dir() and meta.is_file()):
        return None
    try:
        info = _metadata(meta)
        for entry in info.get('files') or []:
            if Path(str(entry.get('path', ''))).name == file.name and isinstance(entry.get('message_count'), int):
                return int(entry['message_count'])
        paths = info.get('relative_file_paths') or []
        if len(paths) == 1 and isinstance(info.get('message_count'), int):
            return int(info['message_count'])
    except Exception:  # noqa: BLE001 - unreadable metadata: nothing declared
        return None
    return None


def _loss_text(loss: dict, names: dict) -> str:
    per = ', '.join(f'{(names.get(cid) or (f"channel {cid}",))[0]} {k}' for cid, k in sorted(loss['counts'].items()))
    when = (f', t = {min(loss["t"]) * 1e-9:.3f}..{max(loss["t"]) * 1e-9:.3f} s' if loss['t'] else '')
    lost = sum(loss['counts'].values())
    return (f'byte {loss["offset"]}{when}: {loss["reason"]}: {lost if loss["counts"] else "an unknown number of"} '
            f'message(s) lost' + (f' ({per})' if per else ''))


def _metadata_topics(path: Path) -> dict[int, tuple[str, str, list]]:
    """Connection id -> (topic, type, qos) from ``metadata.yaml`` (rosbags numbers connections 1, 2, ... in its
    order): the topic of messages whose MCAP channel record was in a corrupt chunk."""
    from rosbags.rosbag2.metadata import parse_qos
    meta = path / 'metadata.yaml'
    if not (path.is_dir() and meta.is_file()):
        return {}
    try:
        info = _metadata(meta)
        out = {}
        for i, entry in enumerate(info.get('topics_with_message_count') or [], start=1):
            tm = entry['topic_metadata']
            try:
                qos = parse_qos(tm.get('offered_qos_profiles', ''))
            except Exception:  # noqa: BLE001
                qos = []
            out[i] = (tm['name'], tm['type'], qos)
        return out
    except Exception:  # noqa: BLE001 - no usable metadata: nothing to fall back on
        return {}


def _safe_hash(msgtype: str) -> str:
    try:
        return type_hash(msgtype)
    except BagError:
        return ''


def _recover_sqlite(path: Path, file: Path) -> tuple[dict[str, TopicInfo], list, str]:
    """Every committed message of a sqlite3 bag (SQLite rolls an unfinished transaction back)."""
    from rosbags.rosbag2.metadata import parse_qos

    with tempfile.TemporaryDirectory() as tmp:
        # Work on a copy: opening the file read-write replays its journal, and a reader must not
        # change the bag it reads.
        copy = Path(tmp) / file.name
        shutil.copy2(file, copy)
        for suffix in ('-journal', '-wal'):
            extra = file.with_name(file.name + suffix)
            if extra.exists():
                shutil.copy2(extra, copy.with_name(copy.name + suffix))
        try:
            con = sqlite3.connect(str(copy))
            try:
                rows = con.execute('SELECT id, name, type, offered_qos_profiles FROM topics').fetchall()
                msgs = con.execute('SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id').fetchall()
            finally:
                con.close()
        except sqlite3.Error as exc:
            raise BagError(f'{path}: corrupt sqlite3 file {file.name} ({_first_line(exc)})') from None
    names = {}
    topics = {}
    for tid, name, msgtype, qos_text in rows:
        try:
            qos = parse_qos(qos_text)
        except Exception:  # noqa: BLE001
            qos = []
        names[tid] = name
        topics[name] = (msgtype, qos)
    counts: dict[str, int] = {}
    out = []
    for tid, t_ns, data in msgs:
        name = names.get(tid)
        if name is None:
            continue
        counts[name] = counts.get(name, 0) + 1
        out.append((t_ns, name, bytes(data)))
    infos = {n: TopicInfo(n, mt, counts.get(n, 0), q, _safe_hash(mt)) for n, (mt, q) in topics.items()}
    return infos, out, 'unfinished: the writer stopped before closing it; read its committed data'


def _custom_data(path: Path) -> dict:
    meta = path / 'metadata.yaml'
    if not (path.is_dir() and meta.is_file()):
        return {}
    try:
        data = _metadata(meta).get('custom_data') or {}
    except Exception:  # noqa: BLE001 - a broken metadata file was reported by _storage_file already
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def _header_stamp_ns(data: bytes) -> int | None:
    """``header.stamp`` of a CDR message whose first field is a ``std_msgs/Header`` (None if it cannot be)."""
    if len(data) < 12:
        return None
    fmt = '<iI' if data[1] == 1 else '>iI'          # CDR encapsulation: 0x0001 little, 0x0000 big endian
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nsec if sec >= 0 else None


def _coverage_gap(info: BagInfo, custom: dict, messages) -> str:
    """Why a bag that is well-formed still does not hold the whole run its writer declared, or ''.

    A writer (the mission) may declare in ``custom_data``: ``first_step_ns`` and ``coverage_topic`` (the
    bag must hold that topic from the message stamped ``first_step_ns`` on: the run's first step), and
    ``run_status`` (``running`` while written; ``complete`` or ``interrupted`` when it ended well).  "complete"
    then means complete from the first step, of a run that ended (issue 11, item 7)."""
    notes = []
    first, topic = custom.get('first_step_ns'), custom.get('coverage_topic')
    if first and topic and str(first).isdigit():
        first_ns = int(first)
        stamp = None
        if topic in info.topics and info.topics[topic].count:
            try:
                for _topic, _t, data in messages({topic}):
                    stamp = _header_stamp_ns(data)
                    break
            except BagError:
                stamp = None
        if stamp is None:
            notes.append(f'no {topic} recorded: it does not cover the run from its first step')
        elif stamp > first_ns:
            notes.append(f'{topic} starts at {stamp * 1e-9:.3f} s, after the run\'s first step at '
                         f'{first_ns * 1e-9:.3f} s: the first {(stamp - first_ns) * 1e-9:.3f} s were not recorded')
    status = custom.get('run_status')
    if status and status not in ('complete', 'interrupted', 'diverged'):
        notes.append('the run did not finish (it was killed while recording)' if status == 'running'
                     else f'the run {status}')
    return '; '.join(notes)


_CACHE: dict = {}  # (path, recover, file stats) -> _Opened: several passes over one bag open it once


def _stat_key(path: Path) -> tuple:
    out = []
    for p in ([path] + sorted(path.iterdir())) if path.is_dir() else [path]:
        try:
            st = p.stat()
            out.append((p.name, st.st_mtime_ns, st.st_size))
        except OSError:
            pass
    return tuple(out)


def _open(path: str | os.PathLike, recover: bool) -> _Opened:
    path = Path(path)
    key = (str(path.resolve()), recover, _stat_key(path)) if path.exists() else None
    if key is not None and key in _CACHE:
        return _CACHE[key]
    opened = _open_storage(path, recover)
    info = opened.info
    custom = _custom_data(info.path)
    gap = _coverage_gap(info, custom, opened.messages)
    complete = info.complete and not gap
    note = '; '.join(n for n in (info.note, gap) if n)
    lost = info.lost_messages
    declared = str(custom.get('lost_messages', '0'))
    if declared != '0':
        # a bag rewritten by recover_bag from a damaged one: closed, but not whole ('unknown': a part whose
        # message count could not be read)
        lost = int(declared) if declared.isdigit() else -1
        complete = False
        note = '; '.join(n for n in (note, f'recovered from a damaged bag: {custom.get("recovered", "")}') if n)
    opened.info = BagInfo(info.path, info.storage, complete, info.topics, info.message_count, info.start_ns,
                          info.end_ns, note, custom, lost)
    if key is not None:
        while len(_CACHE) >= 4:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = opened
    return opened


def _open_storage(path: Path, recover: bool) -> _Opened:
    storage, files, compressed = _storage_file(path)
    if compressed:
        # zstd-compressed bags (ros2 bag record --compression-mode): rosbags reads them; no recovery.
        return _open_complete(path, storage, files[0])
    complete = True
    for file in files:
        if storage == 'mcap':
            try:
                with file.open('rb') as f:
                    head = f.read(8)
            except OSError as exc:
                raise BagError(f'{path}: cannot open {file.name}: {exc.strerror}') from None
            if head != _MCAP_MAGIC:
                raise BagError(f'{path}: {file.name} is not an MCAP file (bad magic {excerpt(head)})')
            complete = complete and _mcap_complete(file)
        else:
            complete = _sqlite_complete(path, file) and complete
    if complete and not (recover and storage == 'mcap'):
        # (recover=True re-reads an MCAP bag record by record, checking every chunk's CRC: a closed bag can
        # hold a corrupt chunk too)
        try:
            return _open_complete(path, storage, files[0])
        except BagError:
            if not recover:
                raise
    elif not recover:
        what = 'has no MCAP footer' if storage == 'mcap' else 'was never closed'
        raise BagError(f'{path}: bag is incomplete or truncated ({files[-1].name} {what}: the recorder stopped '
                       f'without closing it, or the file was cut); read what is intact with recover=True '
                       f'or `auv-bag recover {path}`')
    topics: dict[str, TopicInfo] = {}
    msgs: list = []
    notes = []
    whole = True
    lost = 0
    for file in files:
        if storage == 'mcap':
            t, m, note, (ok, lost_here) = _recover_mcap(path, file)
            whole = whole and ok
            lost = -1 if -1 in (lost, lost_here) else lost + lost_here
        else:
            t, m, note = _recover_sqlite(path, file)
            whole = False
        for name, ti in t.items():
            old = topics.get(name)
            topics[name] = ti if old is None else TopicInfo(name, ti.msgtype, old.count + ti.count, old.qos,
                                                           old.type_hash)
        msgs.extend(m)
        if note:
            notes.append(f'{file.name}: {note}' if len(files) > 1 else note)
    msgs.sort(key=lambda x: x[0])
    count = len(msgs)
    info = BagInfo(path, storage, whole, topics, count, msgs[0][0] if msgs else 0, msgs[-1][0] if msgs else 0,
                   '; '.join(notes) or ('' if whole else 'recovered'), lost_messages=lost)

    def messages(wanted):
        for t_ns, topic, data in msgs:
            if wanted is None or topic in wanted:
                yield topic, t_ns, data

    return _Opened(info, messages)


def select_topics(info: BagInfo, topics: Iterable[str] | None) -> set[str] | None:
    """The bag's names for ``topics`` (``'odom'`` matches ``/odom``); None = all; BagError if absent."""
    if topics is None:
        return None
    if isinstance(topics, str):
        topics = [topics]
    wanted = set()
    for name in topics:
        for candidate in (name, '/' + name.lstrip('/'), name.lstrip('/')):
            if candidate in info.topics:
                wanted.add(candidate)
                break
        else:
            raise BagError(f'{info.path}: no topic {excerpt(name)} in the bag '
                           f'(topics: {", ".join(sorted(info.topics))})')
    return wanted


def bag_info(path: str | os.PathLike, *, recover: bool = False) -> BagInfo:
    """Topics (type, count, QoS, hash), message count, start/end times of a bag."""
    return _open(path, recover).info


def read_bag_raw(path: str | os.PathLike, topics: Iterable[str] | None = None, *,
                 recover: bool = False) -> Iterator[tuple[str, int, bytes]]:
    """Iterate ``(topic, t_ns, cdr_bytes)`` in time order (optionally only ``topics``)."""
    opened = _open(path, recover)
    return opened.messages(select_topics(opened.info, topics))


def read_bag(path: str | os.PathLike, topics: Iterable[str] | None = None, *,
             recover: bool = False) -> Iterator[tuple[str, int, Any]]:
    """Iterate ``(topic, t_ns, rclpy message)`` in time order (optionally only ``topics``).

    ``recover=True`` also reads an unfinished (killed), truncated or partly corrupt bag up to
    the last intact flush; otherwise such a bag raises :class:`BagError`.
    """
    from rclpy.serialization import deserialize_message

    opened = _open(path, recover)
    wanted = select_topics(opened.info, topics)
    classes = {name: message_class(t.msgtype) for name, t in opened.info.topics.items()
               if wanted is None or name in wanted}

    def gen():
        for topic, t_ns, data in opened.messages(wanted):
            try:
                msg = deserialize_message(data, classes[topic])
            except Exception as exc:  # noqa: BLE001 - rclpy raises plain exceptions on bad CDR
                raise BagError(f'{opened.info.path}: message on {topic} at t={t_ns} ns does not decode as '
                               f'{opened.info.topics[topic].msgtype} ({_first_line(exc)})') from None
            yield topic, t_ns, msg

    return gen()


def recover_bag(src: str | os.PathLike, dst: str | os.PathLike, storage: str | None = None) -> BagInfo:
    """Rewrite the intact part of bag ``src`` as a closed bag ``dst``; return ``dst``'s info.

    ``dst`` is built in a hidden temporary folder beside it and renamed into place when closed
    (``auv_msgs_py.atomic.atomic_directory``): a failure (a full disk) leaves no half bag under ``dst``.
    What was lost (a corrupt chunk skipped, the tail after the last flush) is in ``custom_data['recovered']``.
    """
    from auv_msgs_py.atomic import atomic_directory

    opened = _open(src, True)
    if Path(dst).exists():
        raise BagError(f'{dst}: already exists (a bag is never overwritten)')
    with atomic_directory(dst) as tmp:
        with BagRecorder(tmp, storage or opened.info.storage) as out:
            for name, t in opened.info.topics.items():
                out.add_topic(name, t.msgtype, t.qos or None)
            for key, value in _custom_data(Path(src)).items():
                if key != 'writer':
                    out.set_custom_data(key, value)
            out.set_custom_data('recovered', f'from {src}: {opened.info.note}')
            lost = opened.info.lost_messages
            out.set_custom_data('lost_messages', 'unknown' if lost < 0 else str(lost))
            for topic, t_ns, data in opened.messages(None):
                out.write(topic, data, t_ns)
    return bag_info(dst)


def topic_in_bag(info: BagInfo, contract_name: str, namespace: str = '') -> str | None:
    """The bag's name of a contract topic (``odom`` -> ``/odom`` or ``/<namespace>/odom``), or None.

    Without a namespace, the one topic of the bag that ends in the contract name (a namespaced recording); with
    one, exactly ``/<namespace>/<name>``."""
    name = contract_name.lstrip('/')
    want = '/' + '/'.join(p for p in (namespace.strip('/'), name) if p)
    if want in info.topics:
        return want
    if namespace.strip('/'):
        return None                     # a namespace given is the one asked for (`--namespace /nope` was ignored)
    ends = [t for t in info.topics if t.endswith('/' + name)]
    return ends[0] if len(ends) == 1 else None


_SCRATCH: list = []
_SCRATCH_COUNT = itertools.count()


def _scratch_dir() -> Path:
    """This process's scratch folder for parameter files taken from a bag (``auv-bag replay-controller``,
    ``plot``): one ``tempfile.TemporaryDirectory``, removed when the process ends (it left a
    ``/tmp/auv_bag_params_*`` folder behind per call)."""
    if not _SCRATCH:
        _SCRATCH.append(tempfile.TemporaryDirectory(prefix='auv_bag_params_'))
    return Path(_SCRATCH[0].name)


def node_parameters_file(path, node_name: str, info: BagInfo | None = None, params_file=None):
    """Where a node's parameters for a bag come from: ``(file or None, source label)``.

    ``params_file`` if given; else the bag's ``custom_data['params/<node>']`` (written by the
    mission); else ``<bag>/../params/<node>.yaml`` (the mission's output layout); else ``None``
    (the package defaults).
    """
    if params_file is not None:
        return Path(params_file), str(params_file)
    info = info or bag_info(path)
    text = info.custom_data.get(f'params/{node_name}')
    if text:
        tmp = _scratch_dir() / f'{node_name}.{next(_SCRATCH_COUNT)}.yaml'
        tmp.write_text(text)
        return tmp, f'bag custom_data params/{node_name}'
    beside = Path(path).resolve().parent / 'params' / f'{node_name}.yaml'
    if beside.is_file():
        return beside, str(beside)
    return None, 'package defaults'
