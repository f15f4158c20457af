"""A node's run history with bounded memory (ARCHITECTURE.md: "Long runs keep bounded memory").

A :class:`History` is a table of fixed-shape columns (``'g': (4, 4)``, ``'nu': (6,)``, ...) filled one
row at a time into preallocated numpy chunks of ``chunk_rows`` rows.  When a chunk is full it goes

* to disk (``spill_dir`` given): each column's rows are appended as raw bytes to
  ``<spill_dir>/<column>.bin``, and the chunk is reused, so memory stays at one chunk however long
  the run; :meth:`arrays` and :meth:`write_npz` read the whole run back (``write_npz`` streams it
  into the ``.npz`` column by column, one chunk at a time);
* or, without ``spill_dir``, into a bounded buffer of at most ``max_rows`` rows: the oldest full
  chunk is dropped beyond it, and :attr:`dropped_rows` counts what was dropped.

Either way a row costs its numbers (``8 * 16`` bytes for a 4x4 pose), not the ~100 bytes of
object overhead per array of a list of small numpy arrays (which made an open-ended ``sim_node``
grow by about 1.4 kB per plant step).
"""

from __future__ import annotations

import os
import shutil
import zipfile
from collections import deque
from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ['History', 'write_npz_streamed']


class History:
    """Rows of named fixed-shape columns, bounded in memory (module docstring).

    Parameters
    ----------
    columns : name -> ``(shape, dtype)`` of one row (``((4, 4), float)``; ``((), np.int64)`` for a scalar).
    chunk_rows : rows per in-memory chunk.
    max_rows : without ``spill_dir``, keep at most about this many rows (whole chunks: the fewest full
        chunks that hold ``max_rows`` rows, ``ceil(max_rows / chunk_rows)``, plus the one being filled,
        so the latest ``max_rows`` rows are always there; ``None``: no limit, for a run whose length is
        bounded by other means, e.g. a mission's ``duration``).
    spill_dir : a folder for the full chunks (created; removed by :meth:`discard`).
    """

    def __init__(self, columns: Mapping[str, tuple], chunk_rows: int = 4096, max_rows: int | None = None,
                 spill_dir: str | os.PathLike | None = None):
        if chunk_rows < 1:
            raise ValueError(f'chunk_rows: must be >= 1, got {chunk_rows!r}')
        if max_rows is not None and max_rows < 1:
            raise ValueError(f'max_rows: must be >= 1 or None, got {max_rows!r}')
        self.columns = {name: (tuple(shape), np.dtype(dtype)) for name, (shape, dtype) in columns.items()}
        self.chunk_rows = int(chunk_rows)
        self.max_rows = max_rows
        self.spill_dir = None if spill_dir is None else Path(spill_dir)
        self.dropped_rows = 0            # rows dropped from the front (bounded buffer)
        self.spilled_rows = 0            # rows on disk (spill_dir)
        self._full: deque[dict[str, np.ndarray]] = deque()     # full chunks kept in memory
        self._chunk = self._new_chunk()
        self._n = 0                       # rows used in the current chunk
        if self.spill_dir is not None:
            self.spill_dir.mkdir(parents=True, exist_ok=True)
            for name in self.columns:
                (self.spill_dir / f'{name}.bin').write_bytes(b'')

    def _new_chunk(self) -> dict[str, np.ndarray]:
        return {name: np.empty((self.chunk_rows, *shape), dtype) for name, (shape, dtype) in self.columns.items()}

    def __len__(self) -> int:
        """Rows available (on disk and in memory; the dropped ones not counted)."""
        return self.spilled_rows + len(self._full) * self.chunk_rows + self._n

    @property
    def total_rows(self) -> int:
        """Rows ever appended."""
        return self.dropped_rows + len(self)

    @property
    def nbytes(self) -> int:
        """Bytes of the in-memory chunks (the current one included)."""
        per_chunk = sum(a.nbytes for a in self._chunk.values())
        return per_chunk * (1 + len(self._full))

    def append(self, **row) -> None:
        """Add one row; every column must be given (``KeyError`` names a missing one)."""
        i = self._n
        chunk = self._chunk
        for name in self.columns:
            chunk[name][i] = row[name]
        self._n = i + 1
        if self._n == self.chunk_rows:
            self._chunk_full()

    def _chunk_full(self) -> None:
        if self.spill_dir is not None:
            for name, a in self._chunk.items():
                with open(self.spill_dir / f'{name}.bin', 'ab') as f:
                    f.write(np.ascontiguousarray(a).tobytes())
            self.spilled_rows += self.chunk_rows
        else:
            self._full.append(self._chunk)
            self._chunk = self._new_chunk()
            self._n = 0
            if self.max_rows is not None:
                while self._full and len(self) - self.chunk_rows >= self.max_rows:
                    self._full.popleft()
                    self.dropped_rows += self.chunk_rows
        self._n = 0

    def _memory_parts(self, name: str) -> list[np.ndarray]:
        return [c[name] for c in self._full] + [self._chunk[name][:self._n]]

    def column(self, name: str) -> np.ndarray:
        """All available rows of one column as one array (rows on disk read back)."""
        shape, dtype = self.columns[name]
        parts = []
        if self.spilled_rows:
            parts.append(np.fromfile(self.spill_dir / f'{name}.bin', dtype=dtype,
                                     count=self.spilled_rows * int(np.prod(shape, dtype=np.int64)))
                         .reshape(self.spilled_rows, *shape))
        parts += self._memory_parts(name)
        return np.concatenate(parts) if len(parts) > 1 else parts[0].copy()

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column (see :meth:`column`)."""
        return {name: self.column(name) for name in self.columns}

    def iter_column(self, name: str):
        """The rows of one column in pieces of at most one chunk (for streaming writers)."""
        shape, dtype = self.columns[name]
        if self.spilled_rows:
            row_bytes = dtype.itemsize * int(np.prod(shape, dtype=np.int64))
            with open(self.spill_dir / f'{name}.bin', 'rb') as f:
                left = self.spilled_rows
                while left:
                    n = min(left, self.chunk_rows)
                    yield np.frombuffer(f.read(n * row_bytes), dtype=dtype).reshape(n, *shape)
                    left -= n
        for part in self._memory_parts(name):
            if len(part):
                yield part

    def discard(self) -> None:
        """Remove the spill folder (after the history was written where it belongs)."""
        if self.spill_dir is not None:
            shutil.rmtree(self.spill_dir, ignore_errors=True)


def write_npz_streamed(path: str | os.PathLike, histories: Mapping[str, tuple], extra: Mapping[str, object]) -> None:
    """Write an ``.npz`` (readable by ``np.load``) of history columns and plain arrays, streaming each
    history column chunk by chunk (memory: one chunk, however long the history).

    ``histories``: key in the file -> ``(history, column)`` or ``(history, column, tail)``, ``tail`` being
    rows appended after the history's (e.g. the current state); ``extra``: key -> array-like.
    """
    with zipfile.ZipFile(path, 'w', compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, (hist, name, *rest) in histories.items():
            shape, dtype = hist.columns[name]
            tail = np.asarray(rest[0], dtype=dtype).reshape(-1, *shape) if rest else np.zeros((0, *shape), dtype)
            header = {'descr': np.lib.format.dtype_to_descr(dtype), 'fortran_order': False,
                      'shape': (len(hist) + len(tail), *shape)}
            with zf.open(f'{key}.npy', 'w', force_zip64=True) as f:
                np.lib.format.write_array_header_1_0(f, header)
                for part in hist.iter_column(name):
                    f.write(np.ascontiguousarray(part).tobytes())
                f.write(np.ascontiguousarray(tail).tobytes())
        for key, value in extra.items():
            with zf.open(f'{key}.npy', 'w', force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
