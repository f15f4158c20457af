"""Helpers of the fault suite: real processes under ``timeout -k``, their children, DDS leftovers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

PY = sys.executable
BIN = os.path.dirname(sys.executable)


def guarded(cmd: list[str], limit_s: float) -> list[str]:
    """``cmd`` under ``timeout -k 5 LIMIT``: a hung process never outlives the test."""
    return ['timeout', '-k', '5', str(limit_s), *cmd]


def run(cmd: list[str], limit_s: float = 120.0, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(guarded(cmd, limit_s), capture_output=True, text=True, timeout=limit_s + 10,
                          env=kw.pop('env', dict(os.environ)), **kw)


def start(cmd: list[str], log: Path, limit_s: float = 120.0, **kw) -> subprocess.Popen:
    """Start ``cmd`` (guarded) with stdout+stderr into ``log``; the test's process is the ``timeout``."""
    handle = open(log, 'w')
    try:
        return subprocess.Popen(guarded(cmd, limit_s), stdout=handle, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=kw.pop('env', dict(os.environ)), **kw)
    finally:
        handle.close()


def node_cmd(module: str, params: dict | None = None, params_file: Path | None = None) -> list[str]:
    args = [PY, '-m', module, '--ros-args']
    if params_file is not None:
        args += ['--params-file', str(params_file)]
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        args += ['-p', f'{k}:={v}']
    return args


def child_pids(pid: int) -> list[int]:
    """Direct children of ``pid`` (Linux /proc)."""
    out = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f'/proc/{entry}/stat').read_text()
        except OSError:
            continue
        fields = stat.rsplit(')', 1)[1].split()
        if int(fields[1]) == pid:
            out.append(int(entry))
    return out


def python_of(proc: subprocess.Popen, timeout_s: float = 30.0) -> int:
    """The pid of the Python process that ``timeout`` runs for ``proc``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        kids = child_pids(proc.pid)
        if kids:
            return kids[0]
        time.sleep(0.05)
    raise AssertionError(f'no child of {proc.pid}')


def alive(pid: int) -> bool:
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def wait_gone(pids, timeout_s: float) -> list[int]:
    """Wait until none of ``pids`` is alive; return those still alive after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    left = list(pids)
    while left and time.monotonic() < deadline:
        left = [p for p in left if alive(p)]
        if left:
            time.sleep(0.1)
    return left


def wait_for(cond, timeout_s: float, period: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(period)
    return bool(cond())


def kill_tree(proc: subprocess.Popen) -> None:
    """SIGKILL ``proc`` and every descendant still there (a test that failed half-way)."""
    todo, seen = [proc.pid], []
    while todo:
        p = todo.pop()
        seen.append(p)
        todo.extend(child_pids(p))
    for p in reversed(seen):
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass


def shm_clean() -> None:
    """Remove the Fast DDS shared-memory files SIGKILLed processes leave (docs/TOOLCHAIN.md)."""
    subprocess.run([os.path.join(BIN, 'fastdds'), 'shm', 'clean'], capture_output=True, timeout=30)


def text(path: Path) -> str:
    try:
        return Path(path).read_text(errors='replace')
    except OSError:
        return ''


def one_line(stderr: str) -> list[str]:
    """The lines of ``stderr`` that are ours (rcl's own C-level ``[rcl]`` lines left out)."""
    return [ln for ln in stderr.strip().splitlines() if ln.strip() and '[rcl]' not in ln]
