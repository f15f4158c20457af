"""rosbag2 bags (version 9, MCAP or sqlite3) read with the ``rosbags`` library: info, messages, recovery.

:func:`bag_info`, :func:`read_bag` (rclpy messages) and :func:`read_bag_raw` (CDR bytes, in time order) read
a bag directory or a bare ``.mcap`` / ``.db3`` file.  Without ``recover=True`` an unfinished, truncated or
corrupt bag raises :class:`BagError` with a one-line reason; with it, the data up to the last flush of a
killed recorder (and every intact chunk of a damaged file) is read (:mod:`auv_msgs_py.bag_salvage`), and
:func:`recover_bag` / ``auv-bag recover`` rewrites it as a closed bag.  :func:`topic_in_bag` and
:func:`node_parameters_file` find a contract topic and a node's parameters in a bag (replay).

The bag layer: :mod:`auv_msgs_py.bag_types` (errors, types, hashes, QoS, :class:`BagInfo`),
:mod:`auv_msgs_py.bag_write` (:class:`~auv_msgs_py.bag_write.BagRecorder`, what a bag written here is and how
it stays readable), :mod:`auv_msgs_py.bag_salvage`, this module, and ``auv-bag`` (:mod:`auv_msgs_py.bag_cli`).

Times are integer nanoseconds (the recorder's clock: receive time, or sim time).
"""

from __future__ import annotations

import itertools
import os
import sqlite3
import struct
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from auv_msgs_py.bag_salvage import salvage_mcap, salvage_sqlite
from auv_msgs_py.bag_types import (
    MCAP_MAGIC,
    STORAGES,
    BagError,
    BagInfo,
    TopicInfo,
    first_line,
    message_class,
    read_metadata,
)
from auv_msgs_py.bag_write import BagRecorder
from auv_msgs_py.inputs import excerpt

__all__ = ['BagError', 'BagInfo', 'TopicInfo', 'read_bag', 'read_bag_raw', 'bag_info', 'recover_bag',
           'select_topics', 'topic_in_bag', 'node_parameters_file']


@dataclass
class _Opened:
    info: BagInfo
    messages: Any  # callable(topics: set[str] | None) -> iterator of (topic, t_ns, bytes)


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
            info = read_metadata(meta)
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
    return tail[0] == 0x02 and tail[-8:] == MCAP_MAGIC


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
        raise BagError(f'{path}: corrupt sqlite3 file {file.name} ({first_line(exc)})') from None


def _open_complete(path: Path, storage: str, file: Path) -> _Opened:
    from rosbags.rosbag2 import Reader

    target = path if (path.is_dir() and (path / 'metadata.yaml').is_file()) else file
    try:
        with Reader(target) as reader:
            topics = {c.topic: TopicInfo(c.topic, c.msgtype, c.msgcount, list(c.ext.offered_qos_profiles),
                                         c.digest) for c in reader.connections}
            count, start, end = reader.message_count, reader.start_time, reader.end_time
    except Exception as exc:  # noqa: BLE001 - rosbags ReaderError, OSError, struct/yaml errors
        raise BagError(f'{path}: cannot read bag ({first_line(exc)})') from None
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
            raise BagError(f'{path}: corrupt bag ({first_line(exc)})') from None

    return _Opened(info, messages)


def _custom_data(path: Path) -> dict:
    meta = path / 'metadata.yaml'
    if not (path.is_dir() and meta.is_file()):
        return {}
    try:
        data = read_metadata(meta).get('custom_data') or {}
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
            if head != MCAP_MAGIC:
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
            t, m, note, (ok, lost_here) = salvage_mcap(path, file)
            whole = whole and ok
            lost = -1 if -1 in (lost, lost_here) else lost + lost_here
        else:
            t, m, note = salvage_sqlite(path, file)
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
                               f'{opened.info.topics[topic].msgtype} ({first_line(exc)})') from None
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
