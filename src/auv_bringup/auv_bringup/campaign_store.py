"""A campaign's results folder: one Parquet table, streamed, resumable after any stop.

Files under ``DIR``:

* ``campaign.json`` -- the campaign's definition and fingerprint (``campaign.Campaign.definition``);
  a folder belongs to one definition: another campaign (or an edited one) is refused unless
  ``overwrite``;
* ``runs.jsonl`` -- the journal: one JSON line per finished run (a result row, failures included),
  written and flushed as each run comes back, so a killed campaign (SIGKILL, a lost machine) loses
  only the runs in flight; a torn last line is dropped on the next start;
* ``runs.parquet`` -- the table (pyarrow): a row per run, its inputs and every metric.  It is written
  as a stream of row groups (``flush_rows`` rows or ``flush_s`` seconds each) into
  ``runs.parquet.partial`` and renamed into place when the campaign stops (finished or interrupted),
  so ``runs.parquet`` is always a complete file.  On a resume the partial file is rebuilt from the
  journal (streamed in chunks) and the new runs are appended to it.

Memory is flat in the number of runs: rows stream through, and what is kept per run is one bit
(done or not).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

from auv_msgs_py.atomic import atomic_write, fsync_dir
from auv_msgs_py.inputs import excerpt

from .campaign import Campaign, CampaignError
from .campaign_results import input_columns, metric_columns_cached

__all__ = ['ResultStore', 'arrow_schema', 'read_table', 'RESULT_FILES']

RESULT_FILES = ('runs.jsonl', 'runs.parquet', 'runs.parquet.partial', 'summary.json', 'final_error_cdf.png',
                'manoeuvre_error_cdf.png', 'success_vs_disturbance.png', 'hold_error_vs_disturbance.png', 'worst')


def arrow_schema(campaign: Campaign):
    """The Parquet schema of a campaign's table: input columns, ``status``, ``reason``, ``engine``, metrics."""
    import pyarrow as pa
    types = {'int': pa.int64(), 'int?': pa.int64(), 'float': pa.float64(), 'str': pa.string(), 'bool': pa.bool_(),
             'list': pa.list_(pa.float64())}
    fields = [pa.field(n, types[t]) for n, t in input_columns(campaign)]
    fields += [pa.field('status', pa.string()), pa.field('reason', pa.string()), pa.field('engine', pa.string()),
               pa.field('hold_mode', pa.string())]
    fields += [pa.field(n, types[t]) for n, t in metric_columns_cached()]
    return pa.schema(fields, metadata={'campaign': campaign.name, 'fingerprint': campaign.fingerprint})


class ResultStore:
    """The results folder of one campaign (module docstring).

    ``ResultStore(out_dir, campaign, overwrite=False)`` claims the folder (refuses another campaign's);
    ``done(run)``; ``add(record)``; ``close()`` (also as a context manager).  ``n_done``, ``n_failed``
    count every run of the table (earlier sessions included).
    """

    def __init__(self, out_dir: str | Path, campaign: Campaign, *, overwrite: bool = False, flush_rows: int = 256,
                 flush_s: float = 10.0):
        import pyarrow as pa
        import pyarrow.parquet as pq
        self._pa, self._pq = pa, pq
        self.dir = Path(out_dir)
        self.campaign = campaign
        self.flush_rows = int(flush_rows)
        self.flush_s = float(flush_s)
        if self.dir.exists() and not self.dir.is_dir():
            raise CampaignError(f'--out {self.dir}: exists and is not a folder')
        meta_path = self.dir / 'campaign.json'
        if meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text())
                theirs = meta['fingerprint']
            except (OSError, ValueError, KeyError, TypeError):
                theirs = None
            if theirs != campaign.fingerprint:
                if not overwrite:
                    what = (f'campaign {excerpt(meta.get("name"))} ({theirs})' if theirs
                            else 'an unreadable campaign.json')
                    raise CampaignError(f'--out {self.dir}: holds the results of {what}, not of this definition '
                                        f'of {excerpt(campaign.name)} ({campaign.fingerprint}); use another folder or '
                                        f'--overwrite')
                self._clear()
        elif self.dir.exists() and any(self.dir.iterdir()) and not overwrite:
            raise CampaignError(f'--out {self.dir}: is not empty and holds no campaign; use another folder or '
                                f'--overwrite')
        elif overwrite and self.dir.exists():
            self._clear()
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CampaignError(f'--out {self.dir}: cannot create the folder ({exc.strerror or exc})') from None
        if not meta_path.exists():
            atomic_write(meta_path, json.dumps({'name': campaign.name, 'description': campaign.description,
                                                 'source': campaign.source, 'fingerprint': campaign.fingerprint,
                                                 'n_runs': campaign.n_rows, 'definition': campaign.definition()},
                                                indent=2, default=str) + '\n')
        self.schema = arrow_schema(campaign)
        self._names = self.schema.names
        self._done = bytearray(campaign.n_rows)
        self.n_done = 0
        self.n_failed = 0
        self._journal_path = self.dir / 'runs.jsonl'
        self._partial = self.dir / 'runs.parquet.partial'
        self._writer = pq.ParquetWriter(self._partial, self.schema, compression='zstd')
        self._buffer: list[dict] = []
        self._last_flush = time.monotonic()
        self._last_sync = time.monotonic()
        self._replay_journal()
        self._journal = open(self._journal_path, 'a', buffering=1)
        self._closed = False

    def _clear(self) -> None:
        for name in ('campaign.json',) + RESULT_FILES:
            p = self.dir / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()

    def _replay_journal(self) -> None:
        """Read the journal: every complete line marks its run done and goes into the new table (in
        chunks); a torn last line (a kill mid-write) is cut off; a repeated run keeps its first row."""
        path = self._journal_path
        if not path.exists():
            return
        good_end = 0
        chunk = []
        with open(path, 'rb') as f:
            pos = 0
            for raw in f:
                end = pos + len(raw)
                if not raw.endswith(b'\n'):
                    break
                try:
                    rec = json.loads(raw)
                    run = int(rec['run'])
                except (ValueError, KeyError, TypeError):
                    break
                pos = end
                good_end = end
                if not 0 <= run < len(self._done) or self._done[run]:
                    continue
                self._mark(rec)
                chunk.append(rec)
                if len(chunk) >= 4096:
                    self._write_group(chunk)
                    chunk = []
        if chunk:
            self._write_group(chunk)
        if good_end != path.stat().st_size:
            with open(path, 'r+b') as f:
                f.truncate(good_end)

    def _mark(self, rec: dict) -> None:
        self._done[int(rec['run'])] = 1
        self.n_done += 1
        if rec.get('status') != 'ok':
            self.n_failed += 1

    def _write_group(self, records: list[dict]) -> None:
        rows = [{k: r.get(k) for k in self._names} for r in records]
        self._writer.write_table(self._pa.Table.from_pylist(rows, schema=self.schema))

    # -- the API ---------------------------------------------------------------------------------
    def done(self, run: int) -> bool:
        return bool(self._done[run])

    def add(self, record: dict) -> bool:
        """Record a finished run (journal first, then the table's buffer); False if it was already there."""
        from .metrics import jsonable
        run = int(record['run'])
        if self._done[run]:
            return False
        self._journal.write(json.dumps(jsonable(record), allow_nan=False) + '\n')
        self._mark(record)
        self._buffer.append(record)
        now = time.monotonic()
        if len(self._buffer) >= self.flush_rows or now - self._last_flush >= self.flush_s:
            self.flush()
        if now - self._last_sync >= 5.0:
            os.fsync(self._journal.fileno())
            self._last_sync = now
        return True

    def flush(self) -> None:
        """Write the buffered rows as one row group."""
        if self._buffer:
            self._write_group(self._buffer)
            self._buffer = []
        self._last_flush = time.monotonic()

    def close(self) -> Path:
        """Flush, close the table and put it in place (``runs.parquet``); returns its path."""
        if self._closed:
            return self.dir / 'runs.parquet'
        self._closed = True
        self.flush()
        self._journal.flush()
        os.fsync(self._journal.fileno())
        self._journal.close()
        self._writer.close()
        with open(self._partial, 'rb') as f:
            os.fsync(f.fileno())
        os.replace(self._partial, self.dir / 'runs.parquet')      # the journal is the record until here
        fsync_dir(self.dir)
        return self.dir / 'runs.parquet'

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def read_table(out_dir: str | Path, columns: list[str] | None = None):
    """The campaign table of a results folder (``runs.parquet``) as a ``pyarrow.Table``."""
    import pyarrow.parquet as pq
    return pq.read_table(Path(out_dir) / 'runs.parquet', columns=columns)
