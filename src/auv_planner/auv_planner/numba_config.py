"""numba for the planner's kernels: whether it is in use (:data:`AVAILABLE`), where its on-disk cache lives
(:func:`cache_dir`) and the decorator every kernel is compiled with (:func:`jit`).

numba is optional: without it (or with ``AUV_PLANNER_NUMBA=0``) the planner runs the numpy path,
which the tests check equal to the kernels.  The on-disk cache goes next to the kernels' source when that
is writable, else to ``NUMBA_CACHE_DIR`` (set here to a per-user directory when it is not set), so a
read-only, non-editable install still caches its compiled code.
"""

from __future__ import annotations

import os
import tempfile

__all__ = ['AVAILABLE', 'jit', 'cache_dir']


def _writable(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix='.probe', delete=True)
        probe.close()
        return True
    except OSError:
        return False


def _choose_cache_dir() -> str | None:
    """Where numba's cache lives: beside the source when writable, else a per-user directory."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return os.environ['NUMBA_CACHE_DIR']
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), '__pycache__')
    if _writable(here):
        return None                      # numba's default (in-tree) locator
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    for root in (base, tempfile.gettempdir()):
        d = os.path.join(root, f'auv_planner-numba-{os.getuid() if hasattr(os, "getuid") else "user"}')
        if _writable(d):
            return d
    return None


AVAILABLE = False
_CACHE_DIR = None
if os.environ.get('AUV_PLANNER_NUMBA', '1') != '0':
    try:
        _CACHE_DIR = _choose_cache_dir()
        if _CACHE_DIR is not None and not os.environ.get('NUMBA_CACHE_DIR'):
            os.environ['NUMBA_CACHE_DIR'] = _CACHE_DIR
        import numba
        if _CACHE_DIR is not None:
            numba.config.CACHE_DIR = _CACHE_DIR
        AVAILABLE = True
    except ImportError:          # pragma: no cover - numba is pinned in requirements.lock
        AVAILABLE = False


def cache_dir() -> str | None:
    """The directory of the compiled-code cache (``None``: beside the source, numba's default)."""
    return _CACHE_DIR


if AVAILABLE:
    def jit(f):
        """``numba.njit`` as every kernel is compiled: on-disk cache, no GIL, numpy's float semantics."""
        return numba.njit(cache=True, nogil=True, error_model='numpy')(f)
else:  # pragma: no cover
    def jit(f):
        return f
