"""Diagnostics shared by every node: bad-message accounting and ``/diagnostics`` statuses.

Nodes must survive bad input (NaN or infinite fields, non-unit quaternions, wrong frame ids,
stamps going backwards): each offending message is dropped, counted by reason, and reported
with a throttled warning, and the counts are published on ``/diagnostics``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping

__all__ = ['OK', 'WARN', 'ERROR', 'STALE', 'DropCounter', 'make_status', 'make_array']

OK, WARN, ERROR, STALE = b'\x00', b'\x01', b'\x02', b'\x03'


class DropCounter:
    """Counts dropped messages per ``topic: reason`` and warns at most every ``throttle_s``."""

    def __init__(self, node, throttle_s: float = 2.0):
        self._node = node
        self._throttle_s = throttle_s
        self.counts: Counter[str] = Counter()

    def drop(self, topic: str, reason: str) -> None:
        key = f'{topic}: {reason.split(":")[0]}'
        self.counts[key] += 1
        self._node.get_logger().warning(f'dropped a message on {topic}: {reason} '
                                        f'({sum(self.counts.values())} dropped so far)',
                                        throttle_duration_sec=self._throttle_s)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_values(self) -> dict[str, str]:
        out = {'dropped_messages': str(self.total)}
        out.update({f'dropped[{k}]': str(v) for k, v in sorted(self.counts.items())})
        return out


def make_status(name: str, level: bytes, message: str, values: Mapping[str, object],
                hardware_id: str = 'remus100'):
    """A ``diagnostic_msgs/DiagnosticStatus`` with string key-values."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])


def make_array(stamp, statuses):
    """A ``diagnostic_msgs/DiagnosticArray`` stamped ``stamp``."""
    from diagnostic_msgs.msg import DiagnosticArray

    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg
