"""Bounded run histories (auv_msgs_py.history, HistoryNode): a bounded buffer in memory, or chunks on disk.

Not timing tests: they count rows and bytes held, and compare what is read back with what was appended.
"""

import numpy as np
import pytest
from rclpy.parameter import Parameter

from auv_msgs_py.history import History, write_npz_streamed

COLUMNS = {'t': ((), float), 'g': ((4, 4), float), 'sat': ((6,), bool), 'k': ((), np.int64)}


def _rows(n, start=0):
    for k in range(start, start + n):
        yield {'t': 0.01 * k, 'g': np.full((4, 4), float(k)), 'sat': np.arange(6) < (k % 7), 'k': k}


def _fill(h, n, start=0):
    for row in _rows(n, start):
        h.append(**row)


def test_bounded_buffer_keeps_the_latest_rows_and_constant_memory():
    h = History(COLUMNS, chunk_rows=16, max_rows=40)
    _fill(h, 10)
    assert len(h) == 10 and h.dropped_rows == 0 and np.array_equal(h.column('k'), np.arange(10))
    sizes = []
    for block in range(1, 50):
        _fill(h, 100, start=10 + 100 * (block - 1))
        sizes.append(h.nbytes)
        assert 40 <= len(h) <= 40 + 2 * 16
    assert len(set(sizes)) == 1                                  # memory stops growing
    k = h.column('k')
    total = 10 + 49 * 100
    assert h.total_rows == total and k[-1] == total - 1 and np.array_equal(k, np.arange(total - len(k), total))
    assert h.dropped_rows == total - len(k) and h.dropped_rows % 16 == 0
    g = h.column('g')
    assert g.shape == (len(k), 4, 4) and np.array_equal(g[:, 0, 0], k.astype(float))


@pytest.mark.parametrize('chunk_rows,max_rows', [(16, 48), (16, 40), (16, 16), (16, 1), (1, 5), (7, 50)])
def test_bounded_buffer_holds_the_fewest_whole_chunks_that_cover_max_rows(chunk_rows, max_rows):
    """Exactly ceil(max_rows / chunk_rows) full chunks and the one being filled: never fewer than the latest
    max_rows rows, never a chunk more (a multiple of chunk_rows is the boundary)."""
    h = History(COLUMNS, chunk_rows=chunk_rows, max_rows=max_rows)
    full = -(-max_rows // chunk_rows)
    for n in range(1, 12 * chunk_rows + max_rows):
        h.append(**next(_rows(1, start=n - 1)))
        kept = min(n, full * chunk_rows + n % chunk_rows)
        assert len(h) == kept, (n, len(h), kept)
        assert len(h) >= min(n, max_rows) and h.total_rows == n and h.dropped_rows == n - kept
    assert np.array_equal(h.column('k'), np.arange(n - len(h), n))


def test_spilled_history_holds_one_chunk_and_reads_back_everything(tmp_path):
    h = History(COLUMNS, chunk_rows=32, spill_dir=tmp_path / 'parts')
    _fill(h, 1000)
    assert h.nbytes == sum(32 * np.dtype(d).itemsize * int(np.prod(s)) for s, d in COLUMNS.values())
    assert h.spilled_rows == 992 and len(h) == 1000 and h.dropped_rows == 0
    assert (tmp_path / 'parts' / 'g.bin').stat().st_size == 992 * 16 * 8
    arrays = h.arrays()
    assert np.array_equal(arrays['k'], np.arange(1000)) and arrays['sat'].dtype == bool
    assert np.array_equal(arrays['sat'], np.stack([r['sat'] for r in _rows(1000)]))
    out = tmp_path / 'log.npz'
    write_npz_streamed(out, {'t': (h, 't', [99.0]), 'g': (h, 'g'), 'sat': (h, 'sat')}, {'dt': 0.01, 'name': 'x'})
    with np.load(out) as z:
        assert np.array_equal(z['t'], np.append(arrays['t'], 99.0)) and np.array_equal(z['g'], arrays['g'])
        assert np.array_equal(z['sat'], arrays['sat']) and float(z['dt']) == 0.01 and str(z['name']) == 'x'
    h.discard()
    assert not (tmp_path / 'parts').exists()


def test_history_refuses_bad_sizes_and_missing_columns():
    with pytest.raises(ValueError, match='chunk_rows'):
        History(COLUMNS, chunk_rows=0)
    with pytest.raises(ValueError, match='max_rows'):
        History(COLUMNS, max_rows=0)
    with pytest.raises(KeyError, match='sat'):
        History(COLUMNS).append(t=0.0, g=np.eye(4), k=1)


def _sim(ctx, **params):
    from auv_sim.node import SimNode
    params = {'steps_per_command': 5, 'disturbances': 'none', **params}
    return SimNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_sim_node_history_is_bounded_without_a_log_file(ctx):
    sim = _sim(ctx, history_length=1.0)                       # 100 plant steps in memory
    sizes = []
    for _ in range(400):                                      # 2000 plant steps, 20 s
        sim._advance()
        sizes.append(sim._steps.nbytes)
    h = sim.history()
    assert 100 <= len(h['tau_command']) <= 300 and len(h['t']) == len(h['tau_command']) + 1
    assert sim.history_first_step == 2000 - len(h['tau_command'])
    assert h['t'][-1] == pytest.approx(20.0) and h['t'][0] == pytest.approx(0.01 * sim.history_first_step)
    assert sizes[-1] == sizes[len(sizes) // 2]                # no growth in the second half
    sim.destroy_node()


def test_sim_node_history_streams_to_disk_with_a_log_file(ctx, tmp_path):
    log = tmp_path / 'sim.npz'
    sim = _sim(ctx, log_file=str(log))
    for _ in range(500):                                      # 2500 plant steps: two chunks on disk
        sim._advance()
    assert sim._steps.spilled_rows == 2048 and (tmp_path / 'sim.npz.parts').is_dir()
    live = sim.history()
    sim.destroy_node()                                        # writes the log, removes the chunks
    assert not (tmp_path / 'sim.npz.parts').exists()
    with np.load(log) as z:
        assert len(z['t']) == 2501 and np.array_equal(z['g'], live['g']) and np.array_equal(z['d'], live['d'])
        assert z['t'][-1] == pytest.approx(25.0) and int(z['history_first_step']) == 0
