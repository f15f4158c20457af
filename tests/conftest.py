"""Test-process isolation for DDS (shared/design/TOOLCHAIN.md).

Every pytest process gets its own ROS_DOMAIN_ID and localhost-only discovery, so tests that
spin real nodes never see another run's traffic.  Subprocesses inherit both.
"""

import os

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if 'AUV_SE3_TEST_DOMAIN_FIXED' not in os.environ:
    os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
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
