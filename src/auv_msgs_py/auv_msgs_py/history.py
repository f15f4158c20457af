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

from auv_msgs_py.inputs import excerpt

__all__ = ['History', 'write_npz_streamed', 'NpzColumns']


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
            raise ValueError(f'chunk_rows: must be >= 1, got {excerpt(chunk_rows)}')
        if max_rows is not None and max_rows < 1:
            raise ValueError(f'max_rows: must be >= 1 or None, got {excerpt(max_rows)}')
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

    def extend(self, **columns) -> None:
        """Add many rows: each column an array of the same number of rows (what :meth:`append` adds one by one)."""
        n = len(next(iter(columns.values()))) if columns else 0
        done = 0
        while done < n:
            take = min(n - done, self.chunk_rows - self._n)
            i = self._n
            for name in self.columns:
                self._chunk[name][i:i + take] = columns[name][done:done + take]
            self._n = i + take
            done += take
            if self._n == self.chunk_rows:
                self._chunk_full()

    def iter_chunks(self):
        """The rows in pieces of at most one chunk, every column at once: ``{name: rows}`` dicts."""
        iters = {name: self.iter_column(name) for name in self.columns}
        while True:
            try:
                yield {name: next(it) for name, it in iters.items()}
            except StopIteration:
                return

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


class NpzColumns:
    """Row ranges of the arrays of an uncompressed ``.npz`` (:func:`write_npz_streamed`'s, ``np.savez``'s), read
    from the file without loading a whole array: memory is what is asked for, however long the run.

    ``keys`` lists the arrays, :meth:`shape` / :meth:`dtype` describe one, :meth:`rows` reads rows
    ``[start, stop)`` of one (plain reads, not a memory map, so the file's pages do not count in this
    process's resident memory), :meth:`load` a whole (small) array.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._members: dict[str, tuple[int, tuple, np.dtype, bool]] = {}
        with open(self.path, 'rb') as raw, zipfile.ZipFile(raw) as zf:
            for info in zf.infolist():
                if not info.filename.endswith('.npy'):
                    continue
                if info.compress_type != zipfile.ZIP_STORED:
                    raise ValueError(f'{self.path}: {info.filename} is compressed (NpzColumns reads stored arrays)')
                raw.seek(info.header_offset)
                local = raw.read(30)
                name_len, extra_len = int.from_bytes(local[26:28], 'little'), int.from_bytes(local[28:30], 'little')
                raw.seek(info.header_offset + 30 + name_len + extra_len)
                version = np.lib.format.read_magic(raw)
                read = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
                shape, fortran, dtype = read[version](raw)
                self._members[info.filename[:-4]] = (raw.tell(), tuple(shape), np.dtype(dtype), fortran)

    @property
    def keys(self) -> list[str]:
        return list(self._members)

    def __contains__(self, key: str) -> bool:
        return key in self._members

    def shape(self, key: str) -> tuple:
        return self._members[key][1]

    def dtype(self, key: str) -> np.dtype:
        return self._members[key][2]

    def rows(self, key: str, start: int, stop: int) -> np.ndarray:
        """Rows ``[start, stop)`` (clipped to the array) of array ``key``."""
        offset, shape, dtype, fortran = self._members[key]
        if fortran and len(shape) > 1:
            raise ValueError(f'{self.path}: {key} is Fortran-ordered')
        n = shape[0] if shape else 1
        start, stop = max(0, min(start, n)), max(0, min(stop, n))
        row = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
        with open(self.path, 'rb') as f:
            f.seek(offset + start * row)
            data = f.read((stop - start) * row)
        return np.frombuffer(data, dtype=dtype).reshape(stop - start, *shape[1:]).copy()

    def load(self, key: str) -> np.ndarray:
        shape = self.shape(key)
        if not shape:
            return self.rows(key, 0, 1).reshape(())
        return self.rows(key, 0, shape[0])
