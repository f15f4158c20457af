"""Salvage of damaged rosbag2 storage: every intact message of an unfinished, truncated or corrupt bag.

:func:`salvage_mcap` walks an MCAP file record by record without its summary, checking each chunk's CRC and
skipping (and counting) what is lost; :func:`salvage_sqlite` reads the committed messages of a sqlite3 bag
from a copy.  What ``read_bag(..., recover=True)``, ``recover_bag`` and ``auv-bag recover``
(:mod:`auv_msgs_py.bag`) read when a bag is not whole.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import struct
import tempfile
from io import BytesIO
from pathlib import Path

from auv_msgs_py.bag_types import MCAP_MAGIC, BagError, TopicInfo, first_line, read_metadata, type_hash

__all__ = ['salvage_mcap', 'salvage_sqlite']

_KNOWN_OPS = frozenset(range(0x01, 0x12))



def salvage_mcap(path: Path, file: Path) -> tuple[dict[str, TopicInfo], list, str, bool]:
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
            pos = len(MCAP_MAGIC)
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
                        losses.append({'offset': pos, 'reason': first_line(exc), 'counts': {},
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
        info = read_metadata(meta)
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
        info = read_metadata(meta)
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


def salvage_sqlite(path: Path, file: Path) -> tuple[dict[str, TopicInfo], list, str]:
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
            raise BagError(f'{path}: corrupt sqlite3 file {file.name} ({first_line(exc)})') from None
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
