"""Compiled kernels of the multiple-shooting solver (numba, ``cache=True``), scalar code on 6-vectors:
when they are ready, and compiling them.

The numpy path (:mod:`integrators`, :mod:`multiple_shooting`) batches (starts) x (segments) x 7
trajectories per call, but a plan is small (128 steps, 32 segments, a few starts), so numpy's
per-call overhead on 6-vectors dominated it (~60 % of a plan in the RKMK4 stages).  These kernels
run the same arithmetic as scalar loops, by family:

* :mod:`flow_kernels` - :func:`~flow_kernels.flow`, one extremal segment (paper's scheme or RKMK4, the
  formulas of :mod:`integrators` and ``auv_msgs_py.se3_cm.exp_cm`` / ``coadjoint_cm`` / ``bracket_cm``, on
  :mod:`lie_kernels`), end pose and cost; the node arrays and conservation of an extremal;
* :mod:`shooting_kernels` - :func:`~shooting_kernels.ms_evaluate`, the multiple-shooting residuals
  ``r_j = log(g_{j+1}^-1 g_j h_j)`` and the Jacobian blocks of :mod:`multiple_shooting` (``dr_j/dmu_j``
  by forward differences of the segment flow, relative step 1e-7; the pose couplings in closed form), for
  every start; :func:`~shooting_kernels.arrow_solve`, the damped normal equations, block-tridiagonal sweep
  plus a 6x6 Schur complement (6x6 Cholesky factorisations);
* :mod:`linalg_kernels` - dense LU and orthonormalisation for ``refine_valley``.

numba is optional (:mod:`numba_config`: without it, or with ``AUV_PLANNER_NUMBA=0``, the planner runs
the numpy path, which the tests check equal to these kernels; where the on-disk cache lives).
``python -m auv_planner.kernels`` compiles and caches every kernel (:func:`warm_up`).

numba checks a cached kernel against its own source file only (a documented limitation of its cache): a
kernel keeps the cached code of the kernels of another file that it calls (:mod:`lie_kernels` in
:mod:`flow_kernels` and :mod:`shooting_kernels`, :mod:`flow_kernels` in :mod:`shooting_kernels`).  After
editing a family, remove the kernels' cache files (``*.nbi``, ``*.nbc`` in ``__pycache__`` beside the
source, or in :func:`cache_dir`) before compiling them again.
"""

from __future__ import annotations

import threading

import numpy as np

from .flow_kernels import assemble, conservation, flow, flow_nodes
from .linalg_kernels import lu_factor, lu_solve, orthonormalize
from .numba_config import AVAILABLE, cache_dir
from .shooting_kernels import apply_step, arrow_solve, ms_evaluate

__all__ = ['AVAILABLE', 'warm_up', 'ready', 'wait_compiled', 'settled', 'cache_dir', 'SETTLE_S']


_READY = threading.Event()
_START_LOCK = threading.Lock()
_THREAD: threading.Thread | None = None
_ERROR: list = []


def _warm_up_thread():
    try:
        warm_up()
        _READY.set()
    except Exception as e:  # noqa: BLE001 - a kernel that cannot compile leaves the numpy path in use
        _ERROR.append(e)


def ready(wait: float = 0.0) -> bool:
    """True when the kernels are compiled (or loaded from the cache) and may be called.

    The first call starts compiling them in a background thread (a fresh install with a cold cache
    takes ~10 s on the 2-core machine; loading a warm cache ~0.3 s) and waits at most ``wait``
    seconds: meanwhile the planner runs the numpy path, so no plan waits for the compiler.
    """
    global _THREAD
    if not AVAILABLE:
        return False
    if _READY.is_set():
        return True
    with _START_LOCK:
        if _THREAD is None:
            _THREAD = threading.Thread(target=_warm_up_thread, name='auv_planner-numba-warm-up', daemon=True)
            _THREAD.start()
    return _READY.wait(wait) if wait > 0.0 else _READY.is_set()


#: How long :func:`settled` waits for the kernels [s] (a cold cache compiles in ~10 s on the 2-core machine).
SETTLE_S = 600.0


def settled(timeout: float = SETTLE_S) -> bool:
    """Wait until the kernels are ready (compiled, or loaded from the cache) or have failed to compile; True when
    the compiled path is in use.

    Afterwards every plan of the process runs one path.  The compiled kernels and the numpy path agree to
    round-off, not bit for bit (``tau_unactuated_peak`` of ``paper``: 2.5e-7 relative), so a plan made while
    the cache was still loading (:func:`ready` waits 1 s, then plans on the numpy path) gave another run's rows
    other bits: two runs of one campaign differed in 300 of 400 rows (issue 22, item 14).  The runners whose
    results are compared (``auv-mission --batch``, campaigns, the planner node, ``auv-plan``) call this first.
    """
    if not AVAILABLE:
        return False
    if ready():
        return True
    thread = _THREAD
    if thread is not None:
        thread.join(timeout)
    return _READY.is_set()


def wait_compiled(timeout: float | None = None) -> bool:
    """Wait for a background compilation started by :func:`ready` (so that its cache is written
    before the process exits); True when the kernels are ready."""
    if _THREAD is not None:
        _THREAD.join(timeout)
    return _READY.is_set()


def warm_up() -> None:
    """Compile (or load from the cache) every kernel on a tiny problem, with the argument types the
    planner passes."""
    if not AVAILABLE:
        return
    S, K = 1, 2
    m = np.array([[1.0, 0.1, 0.0, 0.0, 0.2, 0.1]])
    joints = np.tile(np.eye(4), (S, K + 1, 1, 1))
    joints[:, K, 0, 3] = 1.0
    cinv = np.ones((S, 6))
    r = np.empty((S, K, 6))
    blocks = [np.empty((S, K, 6, 6)) for _ in range(3)]
    cost = np.empty(S)
    cinv_u = np.array([[1.0, 0.0, 0.0, 0.0, 1.0, 1.0]])
    for integ in (0, 1, 2):
        ms_evaluate(m, joints, cinv if integ < 2 else cinv_u, np.full(K, 0.5), 2, integ, r, *blocks, cost, 1)
    step = np.empty((S, 6 * K))
    arrow_solve(r, *blocks, np.full(S, 1e-3), step)
    out = np.empty_like(joints)
    apply_step(joints, step, out)
    for integ in (0, 1, 2):
        flow_nodes(np.ascontiguousarray(m), np.ones(6), np.full(1, 0.5), 2, integ, np.empty((3, 1, 3, 3)),
                   np.empty((3, 1, 3)), np.empty((3, 1, 6)), np.empty(1))
        R, p, mu = np.empty((3, 3)), np.empty(3), np.empty(6)
        flow(m[0], np.ones(6), 0.5, 2, integ, R, p, mu)
    conservation(np.tile(np.eye(4), (2, 1, 1)), np.ones((2, 6)), np.ones(6))
    A = np.eye(3) + 0.1
    piv = np.empty(3, dtype=np.int64)
    lu_factor(A, piv)
    X = np.ones((3, 2))
    lu_solve(A, piv, X, 0)
    lu_solve(A, piv, X, 1)
    orthonormalize(X)
    for integ in (0, 1, 2):
        assemble(np.eye(4), m[0], joints[0], np.array([1.0, 0.0, 0.0, 0.0, 1.0, 1.0]), np.full(K, 0.5), 2, integ,
                 np.empty((2 * K + 1, 4, 4)), np.empty((2 * K + 1, 6)))


if __name__ == '__main__':      # python -m auv_planner.kernels: compile and cache (e.g. after install)
    import time as _time
    _t0 = _time.perf_counter()
    warm_up()
    print(f'auv_planner kernels: numba {"available" if AVAILABLE else "not available"}, '
          f'cache {cache_dir() or "beside the source"}, {_time.perf_counter() - _t0:.2f} s')
