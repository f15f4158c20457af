"""Compiled dense linear algebra for :func:`multiple_shooting.refine_valley`: single-threaded LU (sparsity-aware),
Gram-Schmidt orthonormalisation (the BLAS behind numpy runs them multi-threaded, which on
a shared 2-core machine was measured far slower)."""

from __future__ import annotations

import math

import numpy as np

from .numba_config import jit

__all__ = ['lu_factor', 'lu_solve', 'orthonormalize']


@jit
def lu_factor(A, piv):
    """In-place LU factorisation with partial pivoting of ``A (n, n)``: ``P A = L U`` (unit ``L``
    below the diagonal, ``U`` on and above it), row swaps in ``piv (n,)``; False when a pivot is zero.

    For :func:`multiple_shooting.refine_valley`'s 100-400 sized systems, which are sparse (block
    bidiagonal with dense columns last): each elimination step updates only the pivot row's nonzero
    columns in the rows with a nonzero below the pivot (the same arithmetic as the dense loop, zeros
    skipped; measured ~15x faster at n = 196).  The BLAS behind ``np.linalg.solve`` runs such systems
    multi-threaded, which on a shared 2-core machine was measured 30x slower (11 ms vs 0.35 ms for
    n = 192) than a single-threaded dense loop."""
    n = A.shape[0]
    good = True
    cols = np.empty(n, dtype=np.int64)
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        d = A[k, k]
        if d == 0.0:
            good = False
            continue
        nc = 0
        for j in range(k + 1, n):
            if A[k, j] != 0.0:
                cols[nc] = j
                nc += 1
        for i in range(k + 1, n):
            if A[i, k] != 0.0:
                f = A[i, k] / d
                A[i, k] = f
                for q in range(nc):
                    j = cols[q]
                    A[i, j] -= f * A[k, j]
    return good


@jit
def lu_solve(LU, piv, B, trans):
    """Solve ``A X = B`` (``trans = 0``) or ``A^T X = B`` (``trans = 1``) in place of ``B (n, k)`` with
    :func:`lu_factor`'s output."""
    n, k = B.shape[0], B.shape[1]
    if trans == 0:
        for i in range(n):
            p = piv[i]
            if p != i:
                for c in range(k):
                    B[i, c], B[p, c] = B[p, c], B[i, c]
        for c in range(k):
            for i in range(n):
                acc = B[i, c]
                for j in range(i):
                    acc -= LU[i, j] * B[j, c]
                B[i, c] = acc
            for i in range(n - 1, -1, -1):
                acc = B[i, c]
                for j in range(i + 1, n):
                    acc -= LU[i, j] * B[j, c]
                B[i, c] = acc / LU[i, i]
    else:
        for c in range(k):
            for i in range(n):                      # U^T z = b
                acc = B[i, c]
                for j in range(i):
                    acc -= LU[j, i] * B[j, c]
                B[i, c] = acc / LU[i, i]
            for i in range(n - 1, -1, -1):          # L^T w = z
                acc = B[i, c]
                for j in range(i + 1, n):
                    acc -= LU[j, i] * B[j, c]
                B[i, c] = acc
        for i in range(n - 1, -1, -1):
            p = piv[i]
            if p != i:
                for c in range(k):
                    B[i, c], B[p, c] = B[p, c], B[i, c]


@jit
def orthonormalize(X):
    """Modified Gram-Schmidt, twice, on the columns of ``X (n, k)`` in place."""
    n, k = X.shape[0], X.shape[1]
    for _ in range(2):
        for c in range(k):
            for q in range(c):
                acc = 0.0
                for i in range(n):
                    acc += X[i, q] * X[i, c]
                for i in range(n):
                    X[i, c] -= acc * X[i, q]
            acc = 0.0
            for i in range(n):
                acc += X[i, c] * X[i, c]
            nrm = math.sqrt(acc)
            if nrm > 0.0:
                for i in range(n):
                    X[i, c] /= nrm
