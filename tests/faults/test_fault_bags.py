"""Issue 11, items 9 and 14 (and the bag half of item 7): damaged and unfinished bags.

* Item 9: ``auv-bag recover`` on a bag with one corrupt chunk used to stop at the chunk and call the
  output complete with a fraction of the messages.  Now it skips the chunk (a CRC that fails, or a
  length field that is broken), keeps every readable message after it, says how many were lost, on
  which topics and at which times, and the rebuilt bag is never labelled complete.
* Item 14: the ``metadata.yaml`` of an unfinished (killed) bag after a flush states the first and last
  stamps and the count of what is on disk.
* Item 7: a bag that declares the run's first step (the mission's ``first_step_ns``) but starts later is
  labelled incomplete, with the seconds that are missing.
"""

from __future__ import annotations

import shutil
import struct

import pytest
import yaml
from fault_helpers import PY, one_line, run
from test_bag_io import WRENCH, wrench

from auv_msgs_py.bag import bag_info, read_bag, read_bag_raw
from auv_msgs_py.bag_write import BagRecorder

N, PER_CHUNK = 2000, 100          # 20 chunks


def _bag(path, n=N, per_chunk=PER_CHUNK, close=True, custom=None):
    rec = BagRecorder(path, flush_period_s=1e6)
    rec.add_topic(*WRENCH)
    rec.add_topic('/odom', 'nav_msgs/msg/Odometry')
    for k, v in (custom or {}).items():
        rec.set_custom_data(k, v)
    from test_bag_io import odometry
    for i in range(n):
        t = 1_000_000_000 + i * 10_000_000
        rec.write(WRENCH[0], wrench(t, [i, 0, 0, 0, 0, 0]), t)
        if i % 2 == 0:
            rec.write('/odom', odometry(t, i), t)
        if i % per_chunk == per_chunk - 1:
            rec.flush()
    if close:
        rec.close()
    else:
        rec._writer.storage.bio.flush()
    return rec


def _chunks(file):
    """(offset, length) of every top-level chunk record of an MCAP file."""
    data = file.read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(data):
        op = data[pos]
        length = struct.unpack_from('<Q', data, pos + 1)[0]
        if op == 0x06:
            out.append((pos, length))
        if op == 0x02:
            break
        pos += 9 + length
    return out


def _corrupt(file, index, where='data'):
    data = bytearray(file.read_bytes())
    off, length = _chunks(file)[index]
    if where == 'data':                 # flip bytes inside the chunk's records: its CRC fails
        mid = off + 9 + length // 2
        data[mid:mid + 16] = bytes(b ^ 0xFF for b in data[mid:mid + 16])
    else:                               # the chunk's own length field: the walk must find its way back
        data[off + 1:off + 9] = struct.pack('<Q', 2 ** 40)
    file.write_bytes(bytes(data))


def _wrench_values(path, **kw):
    return [int(m.wrench.force.x) for _, _, m in read_bag(path, [WRENCH[0]], **kw)]


@pytest.mark.parametrize('where', ['data', 'length'])
def test_recover_skips_a_corrupt_chunk_keeps_what_follows_and_says_what_was_lost(tmp_path, where):
    bag = tmp_path / 'b'
    _bag(bag)
    total = sum(1 for _ in read_bag_raw(bag))
    _corrupt(bag / 'b.mcap', 5, where)
    out = tmp_path / 'fixed'
    r = run([PY, '-m', 'auv_bringup.bag_cli', 'recover', str(bag), '--out', str(out)], 60)
    assert r.returncode == 0, r.stderr
    assert 'lost' in r.stdout and 'byte' in r.stdout, r.stdout
    kept = _wrench_values(out)
    # chunk 5 held wrenches 500..599 (and 50 odometry messages): everything else is there, after it too
    assert kept == [i for i in range(N) if not 500 <= i < 600], (len(kept), kept[495:505])
    info = bag_info(out)
    assert info.message_count == total - 150
    assert not info.complete and info.lost_messages == (150 if where == 'data' else -1)
    src = bag_info(bag, recover=True)
    assert not src.complete and 'corrupt chunk' in src.note
    if where == 'data':                  # counted from the message indexes after the chunk, with its times
        assert src.lost_messages == 150 and f'{WRENCH[0]} 100' in src.note and '/odom 50' in src.note
        assert 't = 6.000..6.990 s' in src.note, src.note
        # reading the damaged bag without --recover fails in one line (exit 2), never with a traceback
        # (a broken length field alone does not stop a reader that follows the summary's chunk index)
        r = run([PY, '-m', 'auv_bringup.bag_cli', 'info', str(bag), '--check'], 60)
        assert r.returncode == 2 and len(one_line(r.stderr)) == 1 and 'Traceback' not in r.stderr, r.stderr


def test_an_unfinished_bag_with_a_corrupt_chunk_keeps_the_flushed_chunks_after_it(tmp_path):
    bag = tmp_path / 'b'
    rec = _bag(bag, n=1000, close=False)
    dead = tmp_path / 'dead'
    shutil.copytree(bag, dead)
    rec.close()
    _corrupt(dead / 'b.mcap', 2)
    kept = _wrench_values(dead, recover=True)
    assert kept == [i for i in range(1000) if not 200 <= i < 300]


def test_metadata_of_an_unfinished_bag_states_what_is_on_disk(tmp_path):
    bag = tmp_path / 'b'
    rec = _bag(bag, n=1000, close=False)
    dead = tmp_path / 'dead'
    shutil.copytree(bag, dead)
    rec.close()
    meta = yaml.safe_load((dead / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    on_disk = list(read_bag_raw(dead, recover=True))
    first, last = on_disk[0][1], on_disk[-1][1]
    assert meta['starting_time']['nanoseconds_since_epoch'] == first
    assert meta['duration']['nanoseconds'] == last - first
    assert meta['message_count'] == len(on_disk) == sum(t['message_count'] for t in meta['topics_with_message_count'])
    assert meta['files'][0]['message_count'] == len(on_disk)


def test_a_bag_that_starts_after_the_runs_first_step_is_labelled_incomplete(tmp_path):
    # a recorder that matched the sim late: the first 5 s of the run are missing
    bag = tmp_path / 'late'
    rec = BagRecorder(bag, flush_period_s=1e6)
    rec.add_topic('/odom', 'nav_msgs/msg/Odometry')
    for k, v in {'first_step_ns': '1000000000', 'coverage_topic': '/odom', 'run_status': 'complete'}.items():
        rec.set_custom_data(k, v)
    from test_bag_io import odometry
    for i in range(500, 600):
        t = 1_000_000_000 + i * 10_000_000
        rec.write('/odom', odometry(t, i), t)
    rec.close()
    info = bag_info(bag)
    assert not info.complete and 'first 5.000 s were not recorded' in info.note, info.note
    r = run([PY, '-m', 'auv_bringup.bag_cli', 'info', str(bag)], 60)
    assert r.returncode == 0 and 'INCOMPLETE' in r.stdout and 'not recorded' in r.stdout, r.stdout


@pytest.mark.parametrize('cut', ['mid-record', 'record-boundary'])
def test_recover_of_a_complete_bag_cut_in_half_counts_the_tail_as_lost(tmp_path, cut):
    """Issue 22, item 7: a closed bag truncated to half its size was rebuilt "(complete)" with ``lost_messages:
    0`` while it held 1694 of 4234 messages: a truncated tail is a loss (``metadata.yaml`` says how many)."""
    bag = tmp_path / 'b'
    _bag(bag, custom={'run_status': 'complete'})
    total = sum(1 for _ in read_bag_raw(bag))
    f = bag / 'b.mcap'
    chunks = _chunks(f)
    off, length = chunks[len(chunks) // 2]
    size = off + (9 + length if cut == 'record-boundary' else length // 2)
    with open(f, 'r+b') as fh:
        fh.truncate(size)
    out = tmp_path / 'fixed'
    r = run([PY, '-m', 'auv_bringup.bag_cli', 'recover', str(bag), '--out', str(out)], 60)
    assert r.returncode == 0, r.stderr
    info = bag_info(out)
    kept = info.message_count
    assert 0 < kept < total
    assert not info.complete and info.lost_messages == total - kept, (info.lost_messages, total, kept)
    assert f'{total - kept} of the {total} messages metadata.yaml declares lost' in info.note, info.note
    r = run([PY, '-m', 'auv_bringup.bag_cli', 'info', str(out)], 60)
    assert 'INCOMPLETE' in r.stdout and '(complete)' not in r.stdout, r.stdout
