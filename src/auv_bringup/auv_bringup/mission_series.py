"""The batch runner's series (``batch.run_scenario``) rebuilt from a ROS run's logs: the sim's and the
controller's histories (``.npz``), matched by stamp and streamed into ``series.npz`` a piece at a time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from auv_bringup.graph import clock_start

__all__ = ['SERIES_CHUNK', 'SERIES_COLUMNS', 'stream_series']


SERIES_CHUNK = 1024     # control samples per piece of the series built from the logs (memory: a piece at a time)
SERIES_COLUMNS = {'t': ((), float), 'g': ((4, 4), float), 'nu': ((6,), float), 'g_star': ((4, 4), float),
                  'V_star': ((6,), float), 'V_star_dot': ((6,), float), 'V_ref': ((6,), float), 'd_hat': ((6,), float),
                  'tau': ((6,), float), 'tau_demand': ((6,), float), 'saturated': ((6,), bool), 'd': ((6,), float),
                  'd_smooth': ((6,), float)}
_CONTROLLER_COLUMNS = ('g_star', 'V_star', 'V_star_dot', 'V_ref', 'd_hat', 'tau', 'tau_demand', 'saturated')


def _controller_rows(t_ns: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, int]:
    """Index of the controller's answer to each wanted stamp; a stamp not answered (a lockstep timeout) holds the
    previous answer; the series ends before a first stamp not answered.  Returns (rows, unanswered)."""
    if not len(wanted):
        return np.zeros(0, dtype=np.int64), 0
    if len(t_ns) and np.all(np.diff(t_ns) > 0):
        idx = np.minimum(np.searchsorted(t_ns, wanted), max(len(t_ns) - 1, 0))
        found = t_ns[idx] == wanted if len(t_ns) else np.zeros(len(wanted), dtype=bool)
    else:                                     # not in stamp order (never in a run): the first answer per stamp
        by_stamp = {}
        for i, s_ in enumerate(t_ns.tolist()):
            by_stamp.setdefault(int(s_), i)
        idx = np.array([by_stamp.get(int(w), -1) for w in wanted.tolist()], dtype=np.int64)
        found = idx >= 0
    if not found[0]:
        return np.zeros(0, dtype=np.int64), 1
    filled = np.where(found, np.arange(len(found)), 0)
    np.maximum.accumulate(filled, out=filled)               # the latest answered sample at or before each
    return idx[filled].astype(np.int64), int(np.count_nonzero(~found))


def stream_series(scenario, sim_log: Path, ctl_log: Path, out_path: Path, *, actuated=None,
                  errors: bool = True) -> tuple[dict, dict | None]:
    """The series of ``auv_bringup.batch.run_scenario`` from the sim's and the controller's logs (``.npz``),
    built and written to ``out_path`` (``series.npz``) :data:`SERIES_CHUNK` control samples at a time, so the
    memory it takes does not grow with the run's duration.

    Control samples ``k`` at ``t_k = k control_dt`` are matched to the controller's answers by stamp; a step
    the controller did not answer (a lockstep timeout) holds the previous answer and is counted.  With
    ``errors``, also the per-sample errors the metrics are reduced from (``metrics.sample_errors``, joined).
    Returns ``({'control_samples': K, 'unanswered_steps': n}, errors or None)``.
    """
    from auv_bringup.metrics import join_errors, sample_errors
    from auv_msgs_py.history import History, NpzColumns, write_npz_streamed
    from auv_sim.disturbances import Disturbances

    sc = scenario
    ratio = sc.control_ratio
    h = sc.plant_dt
    dt_ns = int(round(h * 1e9))
    t0_ns = int(round(clock_start() * 1e9))
    sim, ctl = NpzColumns(sim_log), NpzColumns(ctl_log)
    n_states = sim.shape('g')[0]
    n_ctl = min(int(round(sc.duration / sc.control_dt)), (n_states - 1) // ratio + 1 if n_states else 0)
    wanted = t0_ns + np.arange(n_ctl, dtype=np.int64) * (ratio * dt_ns)
    rows, missing = _controller_rows(ctl.load('t_ns').astype(np.int64), wanted)
    K = len(rows)
    dist = Disturbances(sc.disturbance_config(), seed=sc.seed, dt=h)
    parts_dir = out_path.with_name(out_path.name + '.parts')
    series = History(SERIES_COLUMNS, chunk_rows=SERIES_CHUNK, spill_dir=parts_dir)
    pieces = []
    try:
        for k0 in range(0, K, SERIES_CHUNK):
            k1 = min(K, k0 + SERIES_CHUNK)
            S = {'t': np.arange(k0, k1) * sc.control_dt}
            for key in ('g', 'nu'):
                S[key] = sim.rows(key, k0 * ratio, (k1 - 1) * ratio + 1)[::ratio]
            r = rows[k0:k1]
            lo = int(r.min())
            for key in _CONTROLLER_COLUMNS:
                S[key] = ctl.rows(key, lo, int(r.max()) + 1)[r - lo]
            S['saturated'] = S['saturated'].astype(bool)
            # the disturbance over the control interval that ends at each sample (0 at k = 0), as the batch runner
            first = max(k0, 1)
            d_plant = sim.rows('d', (first - 1) * ratio, (k1 - 1) * ratio)
            S['d'] = np.zeros((k1 - k0, 6))
            S['d_smooth'] = np.zeros((k1 - k0, 6))
            for k in range(first, k1):
                a = (k - 1) * ratio - (first - 1) * ratio
                S['d'][k - k0] = np.sum(d_plant[a:a + ratio], axis=0) / ratio
                acc = np.zeros(6)
                for j in range((k - 1) * ratio, k * ratio):
                    acc += dist.smooth_tuple(j * h)
                S['d_smooth'][k - k0] = acc / ratio
            series.extend(**S)
            if errors:
                pieces.append(sample_errors(S, actuated))
        write_npz_streamed(out_path, {key: (series, key) for key in SERIES_COLUMNS}, {})
    finally:
        series.discard()
    joined = join_errors(pieces) if errors and pieces else None
    return {'control_samples': K, 'unanswered_steps': missing}, joined
