"""Test-process isolation for DDS (docs/TOOLCHAIN.md).

Every pytest process gets its own ROS_DOMAIN_ID and localhost-only discovery, so tests that
spin real nodes never see another run's traffic.  Subprocesses inherit both.  The id is claimed
with an exclusive lock on a file under the temporary folder (``auv_msgs_py.domain.claim_domain_id``,
the allocator ``auv-mission`` uses for its private domains too; held for the life of the process),
so concurrent test runs on one machine (several checkouts, a developer beside CI) never share a
domain; ``AUV_SE3_TEST_DOMAIN_FIXED=1`` keeps the ``ROS_DOMAIN_ID`` of the environment instead.
"""

import os

import pytest

from auv_msgs_py.domain import claim_domain_id

_DOMAIN_CLAIMS = []   # held for the life of the test process: releasing one frees its domain

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if 'AUV_SE3_TEST_DOMAIN_FIXED' not in os.environ:
    _DOMAIN_CLAIMS.append(claim_domain_id(holder='a pytest process'))
    os.environ['ROS_DOMAIN_ID'] = str(_DOMAIN_CLAIMS[-1].domain_id)
os.environ.setdefault('MPLBACKEND', 'Agg')


@pytest.fixture
def ctx():
    """A fresh rclpy context without rclpy's signal handlers, shut down after the test."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    yield context
    context.try_shutdown()
