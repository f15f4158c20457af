"""Writing files so that a reader never sees half of one: the one home of atomic writes.

Every writer of the suite (summaries, time series, figures, parameter files, node logs, CSV
tables, plan files, bag metadata) goes through here:

* :func:`atomic_write` / :func:`atomic_file` / :func:`atomic_path`: write to a temporary name in
  the *same* folder (``.<stem>.<token>.tmp<suffix>``, so a writer that picks its format from the
  suffix, such as ``np.savez`` or ``savefig``, still does), ``fsync`` it, then ``os.replace`` it
  onto the final name.  A failure (a full disk, a read-only folder, an exception in the writer)
  removes the temporary file and leaves the previous file, if any, untouched; it is raised as
  :class:`WriteError` (an ``OSError`` whose ``filename`` is the *final* path and whose message is
  one line: ``cannot write PATH: No space left on device``).
* :func:`atomic_directory`: a folder written whole (a recovered bag): built under a hidden temporary
  parent beside it, renamed into place at the end, removed on failure.
* :class:`FileSet`: several files that belong together (``summary.json`` + ``series.npz`` + figures)
  are all written under temporary names first and renamed at the end, the marker of completeness
  (``summary.json``) last; nothing is renamed if any of them fails, so a folder never holds half of
  one run and half of another.
* :class:`OutputLock`: the one lock of an output folder (``flock`` on the folder itself): a command that
  writes into a folder holds it while it writes, so a second writer of the same folder (two
  ``auv-campaign ... --out D`` at once: both ran all 400 runs, the table ended unreadable and the journal
  held every row twice) is refused at once with one line naming the process that holds it, or, for the
  commands that write one file in a moment, waits a few seconds for it.  The kernel drops the lock when its
  holder dies, however it dies: nothing stale is left to clean up.
* :class:`RunFolder`: a folder that holds a whole run written over minutes by several processes (the
  mission: bag, logs, parameters).  An earlier run in it is refused, or with ``overwrite`` moved
  aside before the run starts and deleted only when the new run has completed (restored if it
  fails); an ``INCOMPLETE`` marker says so while the run is being written (a killed run keeps it).

A process killed with SIGKILL can leave a hidden ``.*.tmp*`` file beside its target, never a
truncated file under the final name.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import shutil
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from auv_msgs_py.inputs import excerpt

__all__ = ['WriteError', 'RunFolderError', 'OutputBusyError', 'OutputLock', 'WRITE_WAIT_S',
           'atomic_write', 'atomic_file', 'atomic_path', 'atomic_directory',
           'temp_name', 'FileSet', 'RunFolder', 'fsync_dir', 'write_error_line']


class WriteError(OSError):
    """A file could not be written; ``filename`` is the final path, ``str()`` one line."""

    def __str__(self) -> str:
        return f'cannot write {self.filename}: {self.strerror or "error"}'


class RunFolderError(ValueError):
    """An output folder cannot take the run (it holds an earlier run, it is a file, ...): bad input."""


#: How long a command that writes its output in a moment (``auv-simulate``, ``auv-plan``, ``auv-mission --batch``)
#: waits for another writer's :class:`OutputLock` on the folder [s].
WRITE_WAIT_S = 10.0


class OutputBusyError(RunFolderError):
    """Another process holds the output folder's :class:`OutputLock` (bad input: wait, or choose another folder)."""


def _lock_holder(st: os.stat_result) -> str:
    """``'auv-campaign (process 1234)'``: who holds an flock on the file of ``st`` (Linux ``/proc/locks``)."""
    want = f'{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}'
    try:
        with open('/proc/locks') as fh:
            lines = fh.read().splitlines()
    except OSError:
        return 'another process'
    for line in lines:
        f = line.split()
        if len(f) >= 6 and f[1] == 'FLOCK' and f[5] == want and f[4].isdigit():
            pid = int(f[4])
            try:
                argv = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
                names = [Path(a.decode(errors='replace')).name for a in argv[:3] if a]
                name = next((n for n in names if n.startswith('auv-')), None) or (
                    next((n for n in names[1:] if not n.startswith('-')), names[0]) if names else 'a process')
            except OSError:
                name = 'a process'
            return f'{name} (process {pid})'
    return 'another process'


class OutputLock:
    """The exclusive lock of an output folder: ``flock`` on the folder (module docstring).

    ``OutputLock(folder, holder).acquire()`` creates the folder if needed (unless ``create=False``) and locks
    it, or raises :class:`OutputBusyError` naming the process that holds it (``wait_s > 0``: after waiting that long for
    it; for writers that hold it only while they write one file).  :meth:`release` (or the end of a ``with``
    block) unlocks it; so does the process's death.  The lock is the process's own (not inherited by the
    node processes a mission starts).  Re-acquiring a lock this object holds is a no-op.
    """

    def __init__(self, folder: str | os.PathLike, holder: str = 'this command', *, wait_s: float = 0.0,
                 create: bool = True):
        self.folder = Path(folder)
        self.holder = holder
        self.wait_s = float(wait_s)
        self.create = create
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> OutputLock:
        import fcntl
        if self._fd is not None:
            return self
        p = self.folder
        if p.exists() and not p.is_dir():
            raise RunFolderError(f'{p}: exists and is not a folder')
        try:
            if self.create:
                p.mkdir(parents=True, exist_ok=True)
            fd = os.open(str(p), os.O_RDONLY | getattr(os, 'O_DIRECTORY', 0))
        except OSError as exc:
            raise _as_write_error(exc, p) from None
        deadline = time.monotonic() + self.wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    who = _lock_holder(os.fstat(fd))
                    os.close(fd)
                    waited = f' (waited {self.wait_s:g} s)' if self.wait_s > 0 else ''
                    raise OutputBusyError(f'{p}: {who} is writing into this folder{waited}; two writers of one '
                                          'output would mix their files: wait for it to end, or choose another '
                                          'folder') from None
                time.sleep(0.05)
            except OSError:          # a file system without flock (some network ones): no lock, as before
                break
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)             # closing the last descriptor of the open file drops its flock

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self):
        self.release()


def write_error_line(exc: OSError) -> str:
    """One line for any ``OSError`` of a writer (a :class:`WriteError` or a plain one)."""
    if isinstance(exc, WriteError):
        return str(exc)
    if exc.filename:
        return f'cannot write {exc.filename}: {exc.strerror or exc}'
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _as_write_error(exc: OSError, path: Path) -> WriteError:
    if isinstance(exc, WriteError):
        return exc
    code = exc.errno if exc.errno is not None else errno.EIO
    return WriteError(code, exc.strerror or os.strerror(code), str(path))


def temp_name(path: str | os.PathLike) -> Path:
    """A fresh temporary name beside ``path`` that keeps its suffix (``.series.ab12cd.tmp.npz``)."""
    path = Path(path)
    suffix = ''.join(path.suffixes[-1:])
    stem = path.name[:-len(suffix)] if suffix else path.name
    return path.with_name(f'.{stem}.{secrets.token_hex(4)}.tmp{suffix}')


def fsync_dir(folder: str | os.PathLike) -> None:
    """``fsync`` a folder so a rename in it survives a crash of the machine (best effort)."""
    try:
        fd = os.open(str(folder), os.O_RDONLY | getattr(os, 'O_DIRECTORY', 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(str(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _commit(tmp: Path, path: Path, fsync: bool) -> None:
    if fsync:
        _fsync_file(tmp)
    os.replace(tmp, path)
    if fsync:
        fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, fsync: bool = True, mkdir: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` for a writer that takes a file name; on success it becomes
    ``path`` (fsync + rename), on any exception it is removed and ``path`` is left as it was.

    ``with atomic_path(out / 'series.npz') as tmp: np.savez(tmp, **arrays)``
    """
    path = Path(path)
    try:
        if mkdir:
            path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _as_write_error(exc, path) from None
    tmp = temp_name(path)
    try:
        yield tmp
        _commit(tmp, path, fsync)
    except OSError as exc:
        _unlink(tmp)
        raise _as_write_error(exc, path) from None
    except BaseException:
        _unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = 'w', *, fsync: bool = True, encoding: str | None = None,
                newline: str | None = None, mkdir: bool = True):
    """``open(path, mode)`` that writes a temporary file and renames it onto ``path`` when the block ends."""
    if not mode.startswith(('w', 'x')):
        raise ValueError(f'atomic_file: mode must be a write mode, got {excerpt(mode)}')
    if 'b' not in mode and encoding is None:
        encoding = 'utf-8'
    with atomic_path(path, fsync=fsync, mkdir=mkdir) as tmp:
        with open(tmp, mode.replace('x', 'w'), encoding=encoding, newline=newline) as fh:
            yield fh


def atomic_write(path: str | os.PathLike, data: bytes | str, *, fsync: bool = True, mkdir: bool = True) -> Path:
    """Write ``data`` (bytes, or str as UTF-8) to ``path`` atomically; return ``path``."""
    path = Path(path)
    with atomic_file(path, 'wb', fsync=fsync, mkdir=mkdir) as fh:
        fh.write(data.encode('utf-8') if isinstance(data, str) else data)
    return path


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a not-yet-existing path *named like* ``path`` inside a hidden temporary folder beside it, for a
    writer that creates the folder itself (``BagRecorder``); on success it is renamed onto ``path`` (which
    must not exist), on any exception it is removed.  The folder's own name is kept, so files named after
    it (a bag's ``<name>.mcap``) keep their names."""
    path = Path(path)
    if path.exists():
        raise WriteError(errno.EEXIST, 'already exists', str(path))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        holder = path.parent / f'.{path.name}.{secrets.token_hex(4)}.tmp'
        holder.mkdir()
    except OSError as exc:
        raise _as_write_error(exc, path) from None
    inner = holder / path.name
    try:
        yield inner
        for root, _dirs, files in os.walk(inner):
            for f in files:
                _fsync_file(Path(root) / f)
        os.rename(inner, path)
        fsync_dir(path.parent)
    except OSError as exc:
        raise _as_write_error(exc, path) from None
    finally:
        shutil.rmtree(holder, ignore_errors=True)


def _unlink(p: Path) -> None:
    try:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    except FileNotFoundError:
        pass
    except OSError:
        pass


class FileSet:
    """Files of one output written together: under temporary names, renamed at :meth:`commit`.

    ``names`` lists every file the command can write into ``folder`` (``'summary.json'``, ``'series.npz'``,
    ``'manoeuvre_3d.png'``, ...), in commit order; put the marker of completeness last.  A listed file
    that this run did not write is removed at commit (a previous run's figure when this one ran with
    ``--no-figures``), so the folder holds exactly one run's set.  Other files in ``folder`` are never
    touched.  As a context manager: commit on success, :meth:`abort` on an exception.
    """

    def __init__(self, folder: str | os.PathLike, names: Iterable[str], *, fsync: bool = True):
        self.folder = Path(folder)
        self.names = list(dict.fromkeys(names))
        self.fsync = fsync
        self._tmp: dict[str, Path] = {}
        self._last: str | None = None
        self._done = False

    def path(self, name: str) -> Path:
        """The temporary path to write ``name`` to (create the folder on first use); a name not listed is
        committed before the last listed one (the marker of completeness stays last)."""
        if name not in self.names:
            self.names.insert(max(len(self.names) - 1, 0), name)
        self._last = name
        if name not in self._tmp:
            try:
                self.folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise _as_write_error(exc, self.folder / name) from None
            self._tmp[name] = temp_name(self.folder / name)
        return self._tmp[name]

    def write(self, name: str, data: bytes | str) -> None:
        try:
            self.path(name).write_bytes(data.encode('utf-8') if isinstance(data, str) else data)
        except OSError as exc:
            raise _as_write_error(exc, self.folder / name) from None

    def final(self, name: str) -> Path:
        return self.folder / name

    def commit(self) -> list[Path]:
        """fsync every written file, then rename them in order; remove listed files not written."""
        if self._done:
            return []
        written = []
        current = self.folder
        try:
            for name in self.names:
                tmp = self._tmp.get(name)
                current = self.folder / name
                if tmp is not None and not tmp.exists():
                    raise FileNotFoundError(errno.ENOENT, 'the writer left no file', str(current))
                if tmp is not None and self.fsync:
                    _fsync_file(tmp)
            for name in self.names:
                tmp = self._tmp.get(name)
                current = self.folder / name
                if tmp is None:
                    if current.exists() or current.is_symlink():
                        current.unlink()
                    continue
                os.replace(tmp, current)
                written.append(current)
            if self.fsync:
                fsync_dir(self.folder)
        except OSError as exc:
            self.abort()
            raise _as_write_error(exc, current) from None
        self._done = True
        return written

    def abort(self) -> None:
        """Remove the temporary files; the folder keeps what it held before."""
        for tmp in self._tmp.values():
            _unlink(tmp)
        self._tmp.clear()
        self._done = True

    def __enter__(self) -> FileSet:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
            return
        tmp_names = {str(t): n for n, t in self._tmp.items()}
        self.abort()
        if isinstance(exc, OSError) and not isinstance(exc, WriteError):
            # name the final file (the writer saw a temporary name, or none: the one being written last)
            name = tmp_names.get(str(exc.filename)) if exc.filename else self._last
            raise _as_write_error(exc, self.folder / name if name else self.folder) from None


class RunFolder:
    """An output folder that holds one run written incrementally (a bag, node logs, parameters).

    ``entries`` are the names a run writes at the folder's top level (files and folders).
    :meth:`start` (before anything is written): a folder whose entries hold an earlier run is refused
    with :class:`RunFolderError`, unless ``overwrite``: then the earlier run's entries move into the
    hidden ``.previous-run-<pid>/`` inside it (renames: nothing is copied or lost), and an
    ``INCOMPLETE`` marker is written.  :meth:`complete` (the run wrote its summary) removes the
    marker and the previous run; :meth:`fail` (the run could not finish) moves the new entries into
    ``.failed-run-<pid>/`` and puts the previous run back, or, for a run that replaced nothing, leaves
    them in place under the marker.  Entries that are not a run's (a user's own files) are never
    touched.  A second run into a folder whose marker names a live process is refused, overwrite or not.
    """

    MARKER = 'INCOMPLETE'

    def __init__(self, path: str | os.PathLike, entries: Iterable[str], *, overwrite: bool = False,
                 flag: str = '--overwrite'):
        self.path = Path(path)
        self.entries = [e for e in dict.fromkeys(entries) if e != self.MARKER]
        self.overwrite = overwrite
        self.flag = flag
        self.previous: Path | None = None
        self.failed: Path | None = None
        self.lock = OutputLock(self.path, 'auv-mission')

    def held(self) -> list[str]:
        """The run entries present in the folder now (with the marker, if any)."""
        if not self.path.is_dir():
            return []
        return [e for e in self.entries + [self.MARKER] if (self.path / e).exists() or (self.path / e).is_symlink()]

    def _live_writer(self) -> int | None:
        try:
            text = (self.path / self.MARKER).read_text()
        except (OSError, UnicodeDecodeError):
            return None
        for word in text.split():
            if word.startswith('pid='):
                try:
                    pid = int(word[4:])
                except ValueError:
                    return None
                if pid == os.getpid():
                    return None
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    return None
                except PermissionError:
                    return pid
                return pid
        return None

    def start(self) -> None:
        """Check the folder and make room for the run (see the class docstring); nothing else is written."""
        p = self.path
        if p.exists() and not p.is_dir():
            raise RunFolderError(f'{p}: exists and is not a folder')
        self.lock.acquire()              # held until complete() or fail(): one writer per folder
        try:
            self._start()
        except BaseException:
            self.lock.release()
            raise

    def _start(self) -> None:
        p = self.path
        held = self.held()
        if held:
            pid = self._live_writer()
            if pid is not None:
                raise RunFolderError(f'{p}: another run (process {pid}) is writing into it')
            if not self.overwrite:
                shown = ', '.join(e + ('/' if (p / e).is_dir() else '') for e in held[:4])
                raise RunFolderError(f'{p}: already holds a run ({shown}{", ..." if len(held) > 4 else ""}); '
                                     f'pass {self.flag} to replace it whole, or choose another folder')
        try:
            p.mkdir(parents=True, exist_ok=True)
            if held:
                self.previous = p / f'.previous-run-{os.getpid()}'
                self.previous.mkdir()
                for e in held:
                    os.replace(p / e, self.previous / e)
            atomic_write(p / self.MARKER, self._marker_text(), fsync=False)
        except OSError as exc:
            if self.previous is not None:
                self._restore()
            raise _as_write_error(exc, p) from None

    def _marker_text(self) -> str:
        when = time.strftime('%Y-%m-%d %H:%M:%S')
        text = (f'This run is incomplete: started {when} by pid={os.getpid()}; it is complete when summary.json '
                'is written and this file is gone. A run killed before that keeps what it wrote (bags read with '
                '`auv-bag info --recover`).\n')
        if self.previous is not None:
            text += f'The previous run of this folder is kept in {self.previous.name}/ until this one completes.\n'
        return text

    def complete(self) -> None:
        """The run is whole: drop the marker, then the previous run."""
        _unlink(self.path / self.MARKER)
        fsync_dir(self.path)
        if self.previous is not None:
            shutil.rmtree(self.previous, ignore_errors=True)
            self.previous = None
        self.lock.release()

    def fail(self) -> Path | None:
        """The run could not finish: restore the previous run if there was one; return where the new run's
        files are (the folder itself, under its marker, or ``.failed-run-<pid>/``)."""
        try:
            return self._fail()
        finally:
            self.lock.release()

    def _fail(self) -> Path | None:
        if self.previous is None:
            return self.path
        try:
            self.failed = self.path / f'.failed-run-{os.getpid()}'
            self.failed.mkdir(exist_ok=True)
            for e in self.entries:
                if (self.path / e).exists() or (self.path / e).is_symlink():
                    os.replace(self.path / e, self.failed / e)
            _unlink(self.path / self.MARKER)
            self._restore()
        except OSError:
            return self.path
        return self.failed

    def _restore(self) -> None:
        prev = self.previous
        if prev is None:
            return
        for e in os.listdir(prev):
            if not (self.path / e).exists():
                os.replace(prev / e, self.path / e)
        with contextlib.suppress(OSError):
            prev.rmdir()
        self.previous = None
