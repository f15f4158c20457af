"""A campaign's summary (``summary.json``), its figures and the worst runs with their commands.

From the results table (``campaign_store``), per variant: runs, how many failed and why, how many
were ``unfinished`` (``T_f > duration``: still en route at the end, not scored), the success rate
(``hold_mean_position_error_last_60s_m <= success_threshold_m``, the mean error over the last 60 s
of the hold; a failed run is not a success; issue 19) over the scored runs, the same by the
one-sample final error (``success_rate_final``), both again among the runs that physics allows
(``achievable``: ``achievable_hold_error_m <= success_threshold_m``) and among the rest, and the
distribution of the final, manoeuvre and hold errors, of the achievable error and of the achieved /
achievable ratio (quantiles over the finished runs); the success rates and the achieved and
achievable hold errors against the disturbance scale when it varies; the ``worst`` runs (failures
first, then the largest mean hold error), each with the ``auv-mission --batch`` command that
reproduces it (its scenario file under ``worst/`` when the run changes more than the seed).

Figures: ``final_error_cdf.png`` (the final-error CDF per variant: the fraction of *all* its runs
within an error, so failures keep a curve below 1), ``manoeuvre_error_cdf.png`` (the same for the
max error over [5 s, T_f]: what the plan's feasibility decides), ``success_vs_disturbance.png`` (success rate
against the disturbance scale per variant, with 95 % Wilson intervals, beside the share of runs that
physics allows) and ``hold_error_vs_disturbance.png`` (each run's mean hold error against the
disturbance scale, beside what is achievable).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from auv_msgs_py.atomic import atomic_path, atomic_write

from .campaign import Campaign
from .campaign_results import STATUSES

__all__ = ['summarise', 'write_report', 'wilson_interval', 'disturbance_bins', 'SUCCESS_KEY']

_QUANTILES = {'p10': 10, 'p25': 25, 'median': 50, 'p75': 75, 'p90': 90}
_DISTRIBUTION_KEYS = ('final_position_error_m', 'max_position_error_m', 'hold_max_position_error_m',
                      'hold_mean_position_error_m', 'rms_velocity_error', 'hold_mean_position_error_last_60s_m',
                      'achievable_hold_error_m', 'hold_error_ratio')
SUCCESS_KEY = 'hold_mean_position_error_last_60s_m'     # what a run's success is judged on (issue 19)


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate ``k / n`` (``(0, 1)`` for ``n = 0``)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, c - h), min(1.0, c + h)


def _stats(x: np.ndarray) -> dict | None:
    x = x[np.isfinite(x)]
    if not x.size:
        return None
    out = {k: float(np.percentile(x, q)) for k, q in _QUANTILES.items()}
    out.update(mean=float(np.mean(x)), min=float(np.min(x)), max=float(np.max(x)), n=int(x.size))
    return out


def _column(table, name: str) -> np.ndarray:
    col = table.column(name)
    return np.array([np.nan if v is None else v for v in col.to_pylist()], dtype=float)


def disturbance_bins(scales: np.ndarray, max_values: int = 12, n_bins: int = 6) -> list[tuple[float, float]]:
    """Bins of the disturbance scale: one per distinct value when there are at most ``max_values``,
    else ``n_bins`` of equal width over the range (the last one closed)."""
    values = np.unique(scales[np.isfinite(scales)])
    if values.size <= max_values:
        return [(float(v), float(v)) for v in values]
    edges = np.linspace(values[0], values[-1], n_bins + 1)
    return [(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:])]


def _in_bin(x: np.ndarray, lo: float, hi: float, last: bool) -> np.ndarray:
    if lo == hi:
        return x == lo
    return (x >= lo) & ((x <= hi) if last else (x < hi))


def _bool_column(table, name: str) -> np.ndarray:
    if name not in table.column_names:
        return np.zeros(table.num_rows, dtype=bool)
    return np.array([bool(v) for v in table.column(name).to_pylist()], dtype=bool)


def _rates(success, success_final, scored) -> dict:
    n = int(scored.sum())
    k, kf = int((success & scored).sum()), int((success_final & scored).sum())
    return {'runs': n, 'success_rate': k / n if n else None, 'success_rate_95': list(wilson_interval(k, n)),
            'success_rate_final': kf / n if n else None, 'success_rate_final_95': list(wilson_interval(kf, n))}


def summarise(campaign: Campaign, table, session: dict | None = None) -> dict:
    """The summary of a results table (module docstring); ``session``: throughput of this run."""
    thr = campaign.success_threshold_m
    variant = np.array(table.column('variant').to_pylist(), dtype=object)
    status = np.array(table.column('status').to_pylist(), dtype=object)
    final = _column(table, 'final_position_error_m')
    held = _column(table, SUCCESS_KEY) if SUCCESS_KEY in table.column_names else np.full(len(status), np.nan)
    reach = (_column(table, 'achievable_hold_error_m') if 'achievable_hold_error_m' in table.column_names
             else np.full(len(status), np.nan))
    ok = status == 'ok'
    unfinished = ok & _bool_column(table, 'unfinished')
    scored = ~unfinished
    success = ok & (held <= thr)
    success_final = ok & (final <= thr)
    allowed = reach <= thr                  # physics allows a success (a steady state within the threshold)
    n_scored = int(scored.sum())
    out = {'campaign': campaign.name, 'description': campaign.description, 'source': campaign.source,
           'fingerprint': campaign.fingerprint, 'scenario': campaign.base.name, 'duration_s': campaign.duration,
           'runs': campaign.n_rows, 'done': int(len(status)),
           'status': {s: int(np.sum(status == s)) for s in STATUSES}, 'unfinished': int(unfinished.sum()),
           'success_threshold_m': thr,
           'success_criterion': f'{SUCCESS_KEY} <= success_threshold_m (unfinished runs, T_f > duration, not scored)',
           'success_rate': float(np.sum(success & scored)) / n_scored if n_scored else None,
           'success_rate_final': float(np.sum(success_final & scored)) / n_scored if n_scored else None,
           'variants': {}}
    order = [v for v in campaign.variants if v in set(variant)]
    cols = {k: _column(table, k) for k in _DISTRIBUTION_KEYS if k in table.column_names}
    for v in order:
        m = variant == v
        n = int(m.sum())
        r = _rates(success, success_final, m & scored)
        entry = {'runs': n, 'ok': int((ok & m).sum()), 'unfinished': int((unfinished & m).sum()),
                 'failed': {s: int(((status == s) & m).sum()) for s in STATUSES if s != 'ok'},
                 'success_rate': r['success_rate'], 'success_rate_95': r['success_rate_95'],
                 'success_rate_final': r['success_rate_final'], 'success_rate_final_95': r['success_rate_final_95'],
                 'achievable': _rates(success, success_final, m & scored & allowed),
                 'not_achievable': _rates(success, success_final, m & scored & ~allowed)}
        for key, col in cols.items():
            entry[key] = _stats(col[m & ok])
        out['variants'][v] = entry
    scales = _column(table, 'disturbance_scale')
    if np.unique(scales).size > 1:
        bins = disturbance_bins(scales)
        curve = {'bins': [list(b) for b in bins], 'centers': [0.5 * (a + b) for a, b in bins], 'variants': {}}
        for v in order:
            m = variant == v
            runs, rate, lo95, hi95, rate_f, allow, held_med, reach_med = [], [], [], [], [], [], [], []
            for i, (a, b) in enumerate(bins):
                inb = m & scored & _in_bin(scales, a, b, i == len(bins) - 1)
                n = int(inb.sum())
                k = int((success & inb).sum())
                lo, hi = wilson_interval(k, n)
                runs.append(n)
                rate.append(k / n if n else None)
                lo95.append(lo)
                hi95.append(hi)
                rate_f.append(int((success_final & inb).sum()) / n if n else None)
                allow.append(int((allowed & inb).sum()) / n if n else None)
                h, a_ = held[inb & ok], reach[inb]
                held_med.append(float(np.median(h[np.isfinite(h)])) if np.isfinite(h).any() else None)
                reach_med.append(float(np.median(a_[np.isfinite(a_)])) if np.isfinite(a_).any() else None)
            curve['variants'][v] = {'runs': runs, 'success_rate': rate, 'success_rate_95_lo': lo95,
                                    'success_rate_95_hi': hi95, 'success_rate_final': rate_f,
                                    'achievable_rate': allow, 'hold_error_median_m': held_med,
                                    'achievable_error_median_m': reach_med}
        out['success_vs_disturbance_scale'] = curve
    else:
        out['success_vs_disturbance_scale'] = None
    if session is not None:
        out['session'] = session
    return out


def _worst(campaign: Campaign, table, out_dir: Path, k: int) -> list[dict]:
    """The ``k`` worst runs (failures first, then the largest mean hold error) with reproducing commands."""
    if k <= 0 or table.num_rows == 0:
        return []
    runs = np.array(table.column('run').to_pylist())
    status = np.array(table.column('status').to_pylist(), dtype=object)
    reason = table.column('reason').to_pylist()
    final = _column(table, 'final_position_error_m')
    held = _column(table, SUCCESS_KEY) if SUCCESS_KEY in table.column_names else final
    reach = (_column(table, 'achievable_hold_error_m') if 'achievable_hold_error_m' in table.column_names
             else np.full(len(final), np.nan))
    badness = np.where(status == 'ok', np.nan_to_num(held, nan=np.inf), np.inf)
    order = np.lexsort((runs, -badness, status == 'ok'))[:k]
    out = []
    folder = out_dir / 'worst'
    for i in order:
        row = campaign.row(int(runs[i]))
        entry = {'run': int(runs[i]), 'variant': row['variant'], 'seed': row['seed'], 'status': str(status[i]),
                 'reason': reason[i] or '', 'final_position_error_m': None if status[i] != 'ok' else float(final[i]),
                 SUCCESS_KEY: None if status[i] != 'ok' or not np.isfinite(held[i]) else float(held[i]),
                 'achievable_hold_error_m': float(reach[i]) if np.isfinite(reach[i]) else None}
        if campaign.varies_only_by_seed(row):
            entry['command'] = campaign.command_of(row)
        else:
            folder.mkdir(exist_ok=True)
            path = folder / f'run-{row["run"]:06d}.yaml'
            atomic_write(path, campaign.scenario_yaml(row))
            entry['scenario_file'] = str(path)
            entry['command'] = campaign.command_of(row, str(path))
        for key in ('disturbance_scale', 'model_scale', 'goal_xyz'):
            entry[key] = row[key]
        out.append(entry)
    return out


def _plt():
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    return plt


def _save_figure(plt, fig, path: Path) -> Path:
    """Lay out, write atomically at 110 dpi and close."""
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def cdf_figure(summary: dict, table, path: Path, column: str = 'final_position_error_m') -> Path:
    """Error CDF per variant (fraction of all the variant's runs; failures never reach): the final error, or
    ``column='max_position_error_m'``, the manoeuvre's max error over [5 s, T_f]."""
    plt = _plt()
    variant = np.array(table.column('variant').to_pylist(), dtype=object)
    status = np.array(table.column('status').to_pylist(), dtype=object)
    final = _column(table, column)
    what = 'final' if column == 'final_position_error_m' else 'manoeuvre max (5 s..T_f)'
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    for v, entry in summary['variants'].items():
        m = variant == v
        x = np.sort(final[m & (status == 'ok')])
        n = int(m.sum())
        if not n:
            continue
        y = np.arange(1, x.size + 1) / n
        dist = entry.get(column)
        med = dist['median'] if dist else float('nan')
        fails = n - x.size
        if column == 'final_position_error_m':
            label = f'{v}: median {med:.2f} m, success {entry["success_rate"]:.0%}'
        else:
            within = float(np.sum(x <= summary['success_threshold_m'])) / n
            label = f'{v}: median {med:.3f} m, p90 {dist["p90"]:.2f} m, {within:.0%} within' if dist else v
        label += f', {fails} failed' if fails else ''
        ax.step(np.concatenate([[x[0] if x.size else 1e-3], x]), np.concatenate([[0.0], y]), where='post',
                label=label)
    ax.axvline(summary['success_threshold_m'], color='0.4', ls='--', lw=0.8)
    ax.text(summary['success_threshold_m'], 1.01, f' {summary["success_threshold_m"]:g} m', color='0.3', fontsize=8,
            va='bottom')
    ax.set_xscale('log')
    ax.set_ylim(0.0, 1.05)
    ax.set_xlabel(f'{what} position error [m] (log)')
    ax.set_ylabel('fraction of runs')
    ax.set_title(f'{summary["campaign"]}: {what.split()[0]}-error CDF ({summary["done"]} runs, {summary["scenario"]}, '
                 f'{summary["duration_s"]:g} s)', fontsize=10)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8, loc='lower right')
    return _save_figure(plt, fig, path)


def success_figure(summary: dict, path: Path) -> Path | None:
    """Success rate against the disturbance scale per variant (95 % Wilson intervals)."""
    curve = summary.get('success_vs_disturbance_scale')
    if not curve:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    x = np.array(curve['centers'])
    allow = None
    for v, c in curve['variants'].items():
        rate = np.array([np.nan if r is None else r for r in c['success_rate']])
        lo = rate - np.array(c['success_rate_95_lo'])
        hi = np.array(c['success_rate_95_hi']) - rate
        # (the Wilson bounds can pass the rate by an ulp at 0 % and 100 %)
        ax.errorbar(x, rate, yerr=[np.maximum(np.nan_to_num(lo), 0.0), np.maximum(np.nan_to_num(hi), 0.0)], marker='o',
                    ms=4, capsize=3, label=v)
        if allow is None and c.get('achievable_rate'):
            allow = np.array([np.nan if r is None else r for r in c['achievable_rate']])
    if allow is not None:
        ax.plot(x, allow, color='k', ls='--', lw=1.2, marker='s', ms=3,
                label='achievable: a steady state within the threshold exists')
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel('disturbance scale (x the scenario\'s force amplitudes)')
    ax.set_ylabel(f'success rate (mean hold error, last 60 s, <= {summary["success_threshold_m"]:g} m)')
    n = sum(sum(c['runs']) for c in curve['variants'].values())
    ax.set_title(f'{summary["campaign"]}: success against disturbance ({n} runs; bars: 95 % Wilson)', fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save_figure(plt, fig, path)


def hold_error_figure(summary: dict, table, path: Path) -> Path | None:
    """Each run's mean hold error over the last 60 s against the disturbance scale, per variant, with the
    achievable steady error of each run (``auv_sim.steady_state``) beside it."""
    if summary.get('success_vs_disturbance_scale') is None or SUCCESS_KEY not in table.column_names:
        return None
    plt = _plt()
    variant = np.array(table.column('variant').to_pylist(), dtype=object)
    status = np.array(table.column('status').to_pylist(), dtype=object)
    scales = _column(table, 'disturbance_scale')
    held = _column(table, SUCCESS_KEY)
    reach = _column(table, 'achievable_hold_error_m')
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    for v in summary['variants']:
        m = (variant == v) & (status == 'ok') & np.isfinite(held)
        med = (summary['variants'][v].get(SUCCESS_KEY) or {}).get('median')
        label = f'{v}: achieved' + (f' (median {med:.2f} m)' if med is not None else '')
        ax.plot(scales[m], held[m], ls='none', marker='o', ms=3, alpha=0.6, label=label)
    a = np.isfinite(reach) & np.isfinite(scales)
    if a.any():
        order = np.argsort(scales[a])
        ax.plot(scales[a][order], reach[a][order], color='k', lw=1.4, label='achievable (best steady state)')
    ax.axhline(summary['success_threshold_m'], color='0.4', ls='--', lw=0.8)
    ax.set_yscale('log')
    ax.set_xlabel('disturbance scale (x the scenario\'s force amplitudes)')
    ax.set_ylabel('mean position error over the last 60 s [m] (log)')
    ax.set_title(f'{summary["campaign"]}: hold error against disturbance ({summary["done"]} runs)', fontsize=10)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    return _save_figure(plt, fig, path)


def write_report(campaign: Campaign, out_dir: str | Path, session: dict | None = None, figures: bool = True) -> dict:
    """``summary.json``, the figures and ``worst/`` of a results folder; returns the summary."""
    from .campaign_store import read_table
    out_dir = Path(out_dir)
    table = read_table(out_dir)
    summary = summarise(campaign, table, session)
    summary['worst'] = _worst(campaign, table, out_dir, campaign.worst)
    summary['figures'] = []
    if figures and table.num_rows:
        summary['figures'].append(cdf_figure(summary, table, out_dir / 'final_error_cdf.png').name)
        summary['figures'].append(cdf_figure(summary, table, out_dir / 'manoeuvre_error_cdf.png',
                                             column='max_position_error_m').name)
        p = success_figure(summary, out_dir / 'success_vs_disturbance.png')
        if p is not None:
            summary['figures'].append(p.name)
        p = hold_error_figure(summary, table, out_dir / 'hold_error_vs_disturbance.png')
        if p is not None:
            summary['figures'].append(p.name)
    atomic_write(out_dir / 'summary.json', json.dumps(summary, indent=2) + '\n')
    return summary
