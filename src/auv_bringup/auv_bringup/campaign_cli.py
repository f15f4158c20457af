"""``auv-campaign``: Monte-Carlo campaigns of closed-loop missions, locally or on a Dask cluster.

::

    auv-campaign CAMPAIGN.yaml --out DIR [--scheduler tcp://HOST:PORT | --workers N] [--engine E]
                 [--batch-size B] [--max-runs N] [--overwrite] [--no-progress] [--no-figures]
    auv-campaign CAMPAIGN.yaml --dry-run            # what it would run: runs, axes, plans
    auv-campaign CAMPAIGN.yaml --scenario-of RUN    # run RUN's scenario file on stdout, its command on stderr

The campaign file is described in ``auv_bringup/campaign.py``.  Default: a local Dask cluster with
one single-threaded worker process per core (``--workers N``: at most the cores), set up and torn down by the
command; ``--scheduler``
runs the same campaign on an existing cluster (``dask scheduler`` / ``dask worker``; the workers need
this suite installed).  ``DIR`` gets ``runs.parquet`` (a row per run: its inputs and every metric of
the batch summary, under the same names), ``runs.jsonl`` (the journal a re-run resumes from),
``summary.json``, ``final_error_cdf.png``, ``success_vs_disturbance.png`` and ``worst/``.  Running the
same command again skips the finished runs.

``--engine``: ``scalar`` runs each row through ``batch.run_scenario`` (the loop of ``auv-mission
--batch``: its results bit for bit), ``vectorised`` runs batches of rows as one numpy closed loop along a
run axis (``fleet.py``: within 1e-9 m of the scalar loop); ``auto`` (default) is the vectorised one
where every row is supported, else scalar.

Exit status: 0 when every run has a row (failed runs are rows too), 2 bad input (one line naming
the field and the value; also a ``DIR`` holding another campaign without ``--overwrite``), 1 when the
cluster cannot be reached or is lost, 130 when interrupted (Ctrl-C, SIGTERM or SIGHUP; in both, the finished
runs are kept: run it again to resume).
"""

from __future__ import annotations

import json
import sys

from auv_msgs_py.cli_support import ArgumentParser, StopSignals, cli_main, output_path
from auv_msgs_py.inputs import excerpt

__all__ = ['main', 'build_parser']


def build_parser():
    p = ArgumentParser(prog='auv-campaign', description='Monte-Carlo campaigns of closed-loop missions on Dask.')
    p.add_argument('campaign', help='campaign YAML file (format: auv_bringup/campaign.py)')
    p.add_argument('--out', type=output_path, default=None, help='results folder (created; a re-run resumes it)')
    p.add_argument('--scheduler', default=None, metavar='tcp://HOST:PORT',
                   help='run on this existing Dask scheduler (default: a local cluster on all cores)')
    p.add_argument('--workers', type=int, default=None, help='worker processes of the local cluster (default: cores)')
    p.add_argument('--engine', default='auto', choices=('auto', 'vectorised', 'scalar'),
                   help='vectorised closed loop over runs, or one batch run per row (default: auto)')
    p.add_argument('--batch-size', type=int, default=512,
                   help='most runs per vectorised task (default: 512; about 0.35 kB per run and control step)')
    p.add_argument('--max-runs', type=int, default=None, help='stop after this many new runs (resume later)')
    p.add_argument('--overwrite', action='store_true', help='replace the results of another campaign in --out')
    p.add_argument('--no-progress', action='store_true', help='no progress bar / lines on stderr')
    p.add_argument('--no-figures', action='store_true', help='no PNG figures')
    p.add_argument('--json', action='store_true', help='print the summary as one JSON object')
    p.add_argument('--dry-run', action='store_true', help='print what would run (runs, axes, distinct plans)')
    p.add_argument('--scenario-of', type=int, default=None, metavar='RUN',
                   help="print run RUN's scenario file (stdout) and the command that runs it (stderr)")
    return p


def _err(msg: str) -> int:
    sys.stderr.write(f'auv-campaign: error: {msg}\n')
    return 2


def _scheduler_problem(address: str) -> str | None:
    """Why ``address`` is not a Dask scheduler address (None when it is one): checked before anything is
    written, since ``distributed`` raises a bare ValueError for a port that is not a number."""
    scheme, sep, location = address.partition('://')
    if not sep or scheme not in ('tcp', 'tls', 'inproc', 'ucx'):
        return 'must be an address like tcp://HOST:PORT'
    if scheme in ('tcp', 'tls'):
        host, colon, port = location.rpartition(':')
        if not colon or not host.strip('[]') or not port.isdigit() or not 1 <= int(port) <= 65535:
            return f'must be {scheme}://HOST:PORT with a port 1-65535'
    return None


def _engine(campaign, requested: str) -> str:
    if requested == 'scalar':
        return 'scalar'
    try:
        from .fleet import unsupported
    except ImportError:
        if requested == 'vectorised':
            raise ValueError('--engine vectorised: the vectorised closed loop is not available in this build') from None
        return 'scalar'
    why = unsupported(campaign)
    if why is None:
        return 'vectorised'
    if requested == 'vectorised':
        raise ValueError(f'--engine vectorised: {why}')
    return 'scalar'


@cli_main
def main(argv=None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    # Ctrl-C, SIGTERM and SIGHUP alike, from here on: stop, keep the finished runs (cli_support.StopSignals)
    with StopSignals():
        try:
            return _main(args)
        except KeyboardInterrupt:
            sys.stderr.write('auv-campaign: interrupted before any run started\n')
            return 130


def _main(args) -> int:
    from .campaign import CampaignError, load_campaign
    try:
        campaign = load_campaign(args.campaign)
    except CampaignError as exc:
        return _err(str(exc).splitlines()[0])
    if args.scenario_of is not None:
        if not 0 <= args.scenario_of < campaign.n_rows:
            return _err(f'--scenario-of {args.scenario_of}: the campaign has runs 0..{campaign.n_rows - 1}')
        row = campaign.row(args.scenario_of)
        sys.stdout.write(campaign.scenario_yaml(row))
        sys.stderr.write(campaign.command_of(row, 'FILE.yaml').replace('FILE.yaml', '<this file>') + '\n')
        return 0
    if args.dry_run:
        keys = {campaign.plan_key(r) for r in campaign.rows()}
        info = {'campaign': campaign.name, 'runs': campaign.n_rows,
                'grid': {a: len(v) for a, v in campaign.grid.items()},
                'sampled': {a: s.to_spec() for a, s in campaign.sampled.items()}, 'samples': campaign.samples,
                'plans': len(keys), 'vehicle_seconds': campaign.n_rows * campaign.duration}
        print(json.dumps(info, indent=None if args.json else 2))
        return 0
    if not args.out:
        return _err('--out DIR is required (or --dry-run / --scenario-of)')
    if args.workers is not None and args.workers < 1:
        return _err(f'--workers must be >= 1, got {args.workers}')
    from .campaign_run import usable_cores
    cores = usable_cores()
    if args.workers is not None and args.workers > cores and args.scheduler is None:
        # one single-threaded worker process per core: more only compete for the cores (1000 on 2 cores: load
        # 90, no run finished in 300 s); a bigger cluster is --scheduler's
        return _err(f'--workers {args.workers}: more than the {cores} cores this process may use (the local '
                    'cluster runs one single-threaded worker per core; use --scheduler for more machines)')
    if args.batch_size < 1:
        return _err(f'--batch-size must be >= 1, got {args.batch_size}')
    if args.max_runs is not None and args.max_runs < 0:
        return _err(f'--max-runs must be >= 0, got {args.max_runs}')
    if args.scheduler is not None and (why := _scheduler_problem(args.scheduler)):
        return _err(f'--scheduler {why}, got {excerpt(args.scheduler)}')
    try:
        engine = _engine(campaign, args.engine)
    except ValueError as exc:
        return _err(str(exc))

    from .campaign_run import run_campaign
    try:
        summary = run_campaign(campaign, args.out, scheduler=args.scheduler, workers=args.workers, engine=engine,
                               batch_size=args.batch_size, max_runs=args.max_runs, progress=not args.no_progress,
                               overwrite=args.overwrite, figures=not args.no_figures)
    except CampaignError as exc:
        return _err(str(exc).splitlines()[0])
    except KeyboardInterrupt:
        sys.stderr.write(f'auv-campaign: interrupted; the finished runs are in {args.out} (run the same command to '
                         f'resume)\n')
        return 130
    except OSError as exc:
        sys.stderr.write(f'auv-campaign: {type(exc).__name__}: {exc}\n')
        return 1
    if args.json:
        print(json.dumps(summary))
    else:
        st = summary['status']
        def part(v, e):
            if not e['final_position_error_m']:
                return f'{v}: no finished run'
            held = e.get('hold_mean_position_error_last_60s_m')
            rate = e['success_rate']
            return (f'{v}: median final error {e["final_position_error_m"]["median"]:.3f} m'
                    + (f', mean hold error {held["median"]:.3f} m' if held else '')
                    + (f', success {rate:.0%}' if rate is not None else ', no run scored')
                    + (f' ({e["unfinished"]} unfinished)' if e.get('unfinished') else ''))
        parts = [part(v, e) for v, e in summary['variants'].items()]
        s = summary.get('session') or {}
        print(f'{summary["campaign"]}: {summary["done"]}/{summary["runs"]} runs ({st["ok"]} ok, '
              f'{summary["done"] - st["ok"]} failed); ' + '; '.join(parts)
              + (f'; {s.get("vehicle_seconds_per_s") or 0:.0f} vehicle-s/s ({s.get("engine")}, {s.get("workers")} '
                 f'workers)' if s.get('runs') else '') + f'; wrote {args.out}')
    return 0 if summary['done'] == summary['runs'] or args.max_runs is not None else 1


if __name__ == '__main__':
    raise SystemExit(main())
