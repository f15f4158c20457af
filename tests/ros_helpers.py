"""Helpers shared by the tests that spin real nodes (the ``ctx`` fixture is in conftest.py)."""

import time


def spin_until(executor, cond, timeout=10.0):
    """Spin ``executor`` until ``cond()`` holds (True) or ``timeout`` seconds pass (False)."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            return False
        executor.spin_once(timeout_sec=0.02)
    return True
