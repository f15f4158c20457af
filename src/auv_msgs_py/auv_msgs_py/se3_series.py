"""The Taylor series and branch thresholds shared by every form of the SE(3) closed forms.

One home for the constants that :mod:`auv_msgs_py.se3` (batched), :mod:`auv_msgs_py.se3_single` (one twist,
Python floats) and :mod:`auv_msgs_py.se3_kernels` (numba, along a run axis) must agree on: the angle below
which the coefficients come from their series, the angle above which ``log`` takes its symmetric-part branch,
and the coefficients of those series (``docs/MATH.md``).
"""

from __future__ import annotations

import numpy as np

__all__ = ['SERIES_THETA', 'LOG_PI_BRANCH', 'A_SERIES', 'B_SERIES', 'C_SERIES', 'D_SERIES', 'horner']

# Below this angle the coefficients come from their Taylor series (see _coefficients).
SERIES_THETA = 0.5
# Above this angle log takes the symmetric-part branch (robust near theta = pi).
LOG_PI_BRANCH = np.pi / 2


def horner(t2: np.ndarray, coeffs: tuple[float, ...]) -> np.ndarray:
    """Evaluate ``sum_k coeffs[k] t2**k`` by Horner's rule."""
    acc = np.full_like(t2, coeffs[-1])
    for c in coeffs[-2::-1]:
        acc = acc * t2 + c
    return acc


def _fact(n: int) -> float:
    out = 1.0
    for k in range(2, n + 1):
        out *= k
    return out


# Taylor coefficients in theta^2 (enough terms for 1e-17 truncation error below theta = 0.5).
A_SERIES = tuple((-1) ** k / _fact(2 * k + 1) for k in range(9))   # sin t / t
B_SERIES = tuple((-1) ** k / _fact(2 * k + 2) for k in range(9))   # (1 - cos t) / t^2
C_SERIES = tuple((-1) ** k / _fact(2 * k + 3) for k in range(9))   # (t - sin t) / t^3
# (1 - (t/2) cot(t/2)) / t^2 = sum_k |B_{2k+2}| t^{2k} / (2k+2)!  (Bernoulli numbers)
D_SERIES = (1 / 12, 1 / 720, 1 / 30240, 1 / 1209600, 1 / 47900160, 691 / 1307674368000 / 1,
            1 / 74724249600 / 1, 3617 / 10670622842880000)
