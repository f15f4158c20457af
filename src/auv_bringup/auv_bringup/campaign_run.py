"""Running a campaign on Dask (``dask.distributed``): a local cluster by default, or an existing one.

:func:`run_campaign` streams the rows that the results folder does not hold yet to the cluster and
the results back into it (``campaign_store.ResultStore``), as they come:

* one plan per distinct goal (``Campaign.plan_key``): a plan task per key, whose result stays on the
  worker that made it and goes to the runs that need it (Dask moves it, once per worker); the last
  ``plan_cache`` plans are kept, an evicted one is made again if a later row needs it (the same bits:
  the planner is deterministic);
* runs: one task per row on the scalar path (``campaign_results.run_row``: ``batch.run_scenario``, the loop of
  ``auv-mission --batch``), or batches of rows on the vectorised path (``fleet``); at most ``window``
  runs are in flight, so a killed campaign loses at most those;
* a run that fails (no plan, divergence, a worker lost) is a row with its reason, never a crash.

Where a run ran does not change its result: every run is a pure function of its row.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections import OrderedDict

from auv_msgs_py.cli_support import check_stop, stop_deferred

from .campaign import Campaign, CampaignError
from .campaign_results import failure_record, plan_for, run_row
from .campaign_store import ResultStore

__all__ = ['run_campaign', 'make_client', 'Progress', 'run_unit', 'usable_cores']


def run_unit(campaign: Campaign, rows: list[dict], plans: list, engine: str) -> list[dict]:
    """A task: the rows of one unit with their plans (a ``Plan`` or ``PlanFailure`` each), on the scalar
    path (one row after the other) or the vectorised one (``fleet.run_fleet``)."""
    if engine == 'vectorised':
        from .fleet import run_fleet
        return run_fleet(campaign, rows, plans)
    return [run_row(campaign, row, plan) for row, plan in zip(rows, plans)]


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` where that is unknown): the
    local cluster's default worker count and its bound (``auv-campaign --workers``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def make_client(scheduler: str | None = None, workers: int | None = None, processes: bool = True):
    """``(client, cluster)``: a client of the scheduler at ``scheduler`` (``tcp://HOST:PORT``; cluster
    None), or of a new local cluster of ``workers`` single-threaded processes (default: one per core;
    ``processes=False``: threads in this process)."""
    from distributed import Client, LocalCluster
    if scheduler:
        return Client(scheduler, timeout='20s'), None
    n = workers or usable_cores()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes, dashboard_address='127.0.0.1:0',
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _close_client(client, cluster) -> None:
    try:
        client.close(timeout=10)
    finally:
        if cluster is not None:
            cluster.close(timeout=10)


def _fmt_time(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f'{h}:{m:02d}:{sec:02d}' if h else f'{m}:{sec:02d}'


class Progress:
    """Runs done, failures and an ETA: a bar redrawn in place on a terminal, else a line every ``period`` s."""

    def __init__(self, total: int, done: int, failed: int, stream=None, enabled: bool = True, period: float = 10.0):
        self.total, self.done, self.failed = total, done, failed
        self.start_done = done
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.period = 0.2 if self.tty else period
        self.t0 = time.monotonic()
        self._last = 0.0

    def update(self, ok: int = 0, failed: int = 0, force: bool = False) -> None:
        self.done += ok + failed
        self.failed += failed
        now = time.monotonic()
        if self.enabled and (force or now - self._last >= self.period):
            self._last = now
            self._draw(now)

    def line(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        el = now - self.t0
        new = self.done - self.start_done
        rate = new / el if el > 0 and new else 0.0
        left = self.total - self.done
        eta = f'ETA {_fmt_time(left / rate)}' if rate > 0 and left > 0 else ('done' if left == 0 else 'ETA --')
        return (f'{self.done}/{self.total} runs, {self.failed} failed, {rate:.1f} runs/s, '
                f'{_fmt_time(el)} elapsed, {eta}')

    def _draw(self, now: float) -> None:
        text = self.line(now)
        if self.tty:
            width = 30
            fill = int(width * self.done / self.total) if self.total else width
            self.stream.write(f'\r[{"#" * fill}{"." * (width - fill)}] {text}\033[K')
        else:
            self.stream.write(f'auv-campaign: {text}\n')
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self._draw(time.monotonic())
            if self.tty:
                self.stream.write('\n')
                self.stream.flush()


_GONE = ('closing', 'closed', 'failed')


def _lost(address: str) -> ConnectionError:
    return ConnectionError(f'lost the Dask scheduler at {address}; the finished runs are kept: run the same '
                           f'command to resume')


def _completed(ac, client, address: str):
    """The futures of ``ac`` (``distributed.as_completed``) as they finish, like iterating it, but a client
    that lost its scheduler (it gives up reconnecting after its timeout and closes) raises ConnectionError
    instead of waiting forever for futures that can no longer finish."""
    while not ac.is_empty():
        check_stop()          # the one place a stop signal ends the loop: between results, never inside Dask
        batch = ac.next_batch(block=False)
        if batch:
            yield from batch
        elif client.status in _GONE:
            raise _lost(address)
        else:
            time.sleep(0.05)


def _batch_key(campaign: Campaign, row: dict, engine: str):
    if engine != 'vectorised':
        return None
    from .fleet import batch_key
    return batch_key(campaign, row)


def run_campaign(campaign: Campaign, out_dir, *, client=None, scheduler: str | None = None, workers: int | None = None,
                 processes: bool = True, engine: str = 'scalar', batch_size: int = 512, window: int | None = None,
                 max_runs: int | None = None, progress: bool = True, overwrite: bool = False, plan_cache: int = 64,
                 figures: bool = True, stream=None) -> dict:
    """Run (or resume) a campaign into ``out_dir`` and write its report; returns the summary.

    ``client``: a ``distributed.Client`` to use (else one is made: ``scheduler`` address, or a local
    cluster of ``workers`` processes, ``processes=False`` for threads); ``engine``: ``'scalar'`` or
    ``'vectorised'``; ``max_runs``: stop after this many new runs (resumable); ``window``: runs in flight
    (default: ``2 x threads`` units).  KeyboardInterrupt stops it after writing what finished.
    """
    from auv_msgs_py.atomic import OutputLock, RunFolderError

    # the folder's one lock (auv_msgs_py.atomic.OutputLock), held until the report is written: a second
    # campaign into the same folder is refused at once, instead of both running every row into one journal
    lock = OutputLock(out_dir, 'auv-campaign')
    try:
        lock.acquire()
    except RunFolderError as exc:
        raise CampaignError(f'--out {exc}') from None
    except OSError as exc:
        raise CampaignError(f'--out {out_dir}: cannot create the folder ({exc.strerror or exc})') from None
    try:
        return _run_locked(campaign, out_dir, client=client, scheduler=scheduler, workers=workers,
                           processes=processes, engine=engine, batch_size=batch_size, window=window,
                           max_runs=max_runs, progress=progress, overwrite=overwrite, plan_cache=plan_cache,
                           figures=figures, stream=stream)
    finally:
        lock.release()


def _run_locked(campaign: Campaign, out_dir, *, client, scheduler, workers, processes, engine, batch_size, window,
                max_runs, progress, overwrite, plan_cache, figures, stream) -> dict:
    from distributed import as_completed

    from .campaign_report import write_report

    store = ResultStore(out_dir, campaign, overwrite=overwrite)
    own = client is None
    cluster = None
    try:
        if own:
            with stop_deferred():         # a stop signal waits for the cluster to be up, then closes it whole
                client, cluster = make_client(scheduler, workers, processes)
    except ValueError as exc:             # distributed's word for a malformed address
        store.close()
        if not scheduler:
            raise
        raise CampaignError(f'--scheduler {scheduler}: {str(exc).splitlines()[0]}') from None
    except KeyboardInterrupt:
        store.close()
        if own:
            _close_client(client, cluster)
        raise
    except BaseException:
        store.close()
        raise
    threads = max(1, sum(client.nthreads().values()))
    n_workers = len(client.nthreads())
    # read now: once the scheduler is lost the client has neither (``client.scheduler`` is None)
    address = scheduler or (cluster.scheduler_address if cluster is not None else client.scheduler.address)
    todo_n = campaign.n_rows - store.n_done if max_runs is None else min(int(max_runs), campaign.n_rows - store.n_done)
    # vectorised: batches of at most batch_size, at least one per worker thread (none idles)
    unit = 1 if engine == 'scalar' else max(1, min(int(batch_size), -(-todo_n // threads)))
    window = window or max(2 * threads * unit, unit)
    prog = Progress(campaign.n_rows, store.n_done, store.n_failed, stream=stream, enabled=progress)
    t0 = time.perf_counter()
    session_runs = 0
    session_sim_s = 0.0
    interrupted = False
    try:
        with stop_deferred():     # stop signals land in _completed (check_stop), between results
            camp_f = client.scatter(campaign, broadcast=True, hash=False)
            plans: OrderedDict[str, object] = OrderedDict()

            def plan_future(row):
                key = campaign.plan_key(row)
                f = plans.get(key)
                if f is None:
                    f = client.submit(plan_for, camp_f, row, pure=False)
                    plans[key] = f
                    if len(plans) > plan_cache:
                        plans.popitem(last=False)
                else:
                    plans.move_to_end(key)
                return f

            todo = (r for r in campaign.rows() if not store.done(r['run']))
            budget = [campaign.n_rows if max_runs is None else int(max_runs)]
            groups: dict[object, list] = {}
            in_flight = {}
            ac = as_completed()

            def submit(rows):
                fut = client.submit(run_unit, camp_f, rows, [plan_future(r) for r in rows], engine, pure=False,
                                    retries=1)
                in_flight[fut] = rows
                ac.add(fut)

            def top_up():
                n = sum(len(r) for r in in_flight.values())
                exhausted = False
                while n < window and budget[0] > 0:
                    row = next(todo, None)
                    if row is None:
                        exhausted = True
                        break
                    budget[0] -= 1
                    key = _batch_key(campaign, row, engine)
                    g = groups.setdefault(key, [])
                    g.append(row)
                    if len(g) >= unit:
                        submit(groups.pop(key))
                        n += unit
                if exhausted or budget[0] <= 0:
                    for key in list(groups):
                        submit(groups.pop(key))

            top_up()
            for fut in _completed(ac, client, address):
                rows = in_flight.pop(fut)
                if fut.status == 'cancelled' or client.status in _GONE:
                    # the client cancels its futures when it loses the scheduler: these rows did not run (no
                    # row for them: a resume runs them), and nothing more can be submitted
                    raise _lost(address)
                try:
                    records = fut.result()
                except Exception as exc:          # noqa: BLE001 - a lost worker, an unpicklable result: rows
                    if fut.status != 'error' or isinstance(exc, OSError):
                        # not the task's own error: a finished run whose result could not be fetched (the
                        # scheduler died between; distributed's CommClosedError is an OSError): no row, a resume runs it
                        raise _lost(address) from None
                    reason = f'{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ""}'
                    records = [failure_record(r, 'error', reason, engine) for r in rows]
                finally:
                    fut.release()
                n_ok = n_bad = 0
                for rec in records:
                    if store.add(rec):
                        if rec['status'] == 'ok':
                            n_ok += 1
                        else:
                            n_bad += 1
                        if rec['status'] == 'ok':      # a failed plan simulated nothing: not vehicle-seconds
                            session_sim_s += float(rec.get('duration') or 0.0)
                session_runs += n_ok + n_bad
                prog.update(ok=n_ok, failed=n_bad)      # a unit's rows at once (a vectorised batch comes back whole)
                top_up()
    except KeyboardInterrupt:
        interrupted = True
    except Exception:
        if client.status not in _GONE:
            raise
        raise _lost(address) from None     # e.g. distributed's ClosedClientError from a submit
    finally:
        wall = time.perf_counter() - t0
        with stop_deferred(drop=interrupted):     # a signal does not cut the clean-up (the table's footer) short
            prog.close()
            store.close()
            if own:
                _close_client(client, cluster)
    session = {'runs': session_runs, 'wall_s': wall, 'vehicle_seconds': session_sim_s,
               'vehicle_seconds_per_s': session_sim_s / wall if wall > 0 else None, 'engine': engine,
               'scheduler': 'local' if scheduler is None and own else address, 'workers': n_workers,
               'threads': threads, 'interrupted': interrupted}
    summary = write_report(campaign, out_dir, session, figures=figures)
    if interrupted:
        raise KeyboardInterrupt(summary)
    return summary
