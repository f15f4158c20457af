"""The fault-injection suite (``pytest -m faults``): every test here kills, stops, starves or feeds bad
data to real processes and checks the outcome (exit status, one line), what is on disk (complete or
clearly incomplete) and that the survivors still answer.  The table of faults is docs/FAULTS.md."""

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))   # tests/ (ros_helpers)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))                    # fault_helpers


def pytest_collection_modifyitems(config, items):
    here = os.path.dirname(os.path.abspath(__file__))
    for item in items:
        if str(item.fspath).startswith(here + os.sep):
            item.add_marker(pytest.mark.faults)
