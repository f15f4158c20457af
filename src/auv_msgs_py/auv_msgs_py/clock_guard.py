"""The one clock guard of a run: simulated time has one source and never jumps.

A run on sim time trusts ``/clock`` completely: every node's timers, the controller's watchdog and the
recorder's stamps follow it.  A foreign ``/clock`` (another simulator or ``auv-bag play --clock`` in the same
ROS domain) jumping 1 s, 0.5 s, 0 and then 1e9 s made the watchdog command a zero wrench "for 999999974.95
s", gave the bag a duration of 1e9 s and labelled it incomplete for the wrong reason, while the run went on.
:class:`ClockGuard` states what the sim's clock always does, so anything else is a fault of the run, said in
one line:

* one publisher of ``/clock`` (the sim);
* never backwards (the sim's clock is monotonic; a resend repeats the same time; samples of one writer
  arrive in order even when best-effort drops some);
* never beyond the run's last step (plus a margin): the sim stops there.

The runner (``auv-mission``, both modes) feeds it every ``/clock`` sample and the publisher count, and stops
the run with its :attr:`ClockGuard.error` (the bag is then labelled ``failed: ...``, the folder incomplete).
"""

from __future__ import annotations

__all__ = ['ClockGuard', 'MARGIN_NS']

#: How far past the run's last step ``/clock`` may read [ns] (the sim's final resends stay at its last step).
MARGIN_NS = 1_000_000_000


class ClockGuard:
    """Checks the ``/clock`` of one run (module docstring); ``error`` is None or the one-line reason.

    ``start_ns``, ``end_ns``: the run's first and last step on sim time (None: unbounded); ``sources``: how
    many ``/clock`` publishers the run has (the sim: 1).
    """

    def __init__(self, start_ns: int | None = None, end_ns: int | None = None, sources: int = 1):
        self.start_ns = start_ns
        self.end_ns = end_ns
        self.sources = sources
        self.last_ns: int | None = None
        self.error: str | None = None
        self.samples = 0

    def stamp(self, t_ns: int) -> None:
        """A ``/clock`` sample [ns]."""
        self.samples += 1
        if self.error is not None:
            return
        if self.last_ns is not None and t_ns < self.last_ns:
            self.error = (f'/clock went back from {self.last_ns * 1e-9:.3f} s to {t_ns * 1e-9:.3f} s: a second '
                          'clock source (the run has one, the sim)')
        elif self.end_ns is not None and t_ns > self.end_ns + MARGIN_NS:
            self.error = (f'/clock jumped to {t_ns * 1e-9:.9g} s, beyond the run\'s last step at '
                          f'{self.end_ns * 1e-9:.3f} s: a second clock source (the run has one, the sim)')
        elif self.start_ns is not None and t_ns < self.start_ns:
            self.error = (f'/clock read {t_ns * 1e-9:.3f} s, before the run\'s first step at '
                          f'{self.start_ns * 1e-9:.3f} s: a second clock source (the run has one, the sim)')
        else:
            self.last_ns = t_ns

    def publishers(self, n: int) -> None:
        """The number of ``/clock`` publishers seen now."""
        if self.error is None and n > self.sources:
            self.error = (f'{n} publishers of /clock: a second clock source joined the run (it has one, the '
                          'sim); its time cannot be trusted')

    def attach(self, node, topic: str = '/clock'):
        """Subscribe ``node`` to ``topic`` (raw: two integers are read, nothing else is decoded) and feed every
        sample to :meth:`stamp`; returns the subscription."""
        import struct

        from rosgraph_msgs.msg import Clock

        from auv_msgs_py import topics

        def on_clock(data: bytes) -> None:
            if len(data) < 12:
                return
            sec, nsec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, 4)   # CDR: header, sec, nanosec
            self.stamp(sec * 1_000_000_000 + nsec)

        return node.create_subscription(Clock, topic, on_clock, topics.CLOCK.qos, raw=True)

    def poll(self, node, topic: str = '/clock') -> None:
        """Count the publishers of ``topic`` seen by ``node`` (:meth:`publishers`)."""
        self.publishers(node.count_publishers(topic))
