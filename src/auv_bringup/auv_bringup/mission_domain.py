"""The mission's ROS domain: private to the run (a claimed id, localhost-only discovery) unless
``--domain-id`` names one, where the mission refuses to mix with another of the same node names.
"""

from __future__ import annotations

import os
import time

from auv_bringup.graph import NODES
from auv_bringup.mission_support import MissionError

__all__ = ['MissionDomain']


class MissionDomain:
    """Where the mission's nodes talk (two missions in one domain would answer each other's odometry).

    ``domain_id=None``: a private domain, claimed with ``auv_msgs_py.domain.claim_domain_id`` (no other
    claimant on this machine gets it) and localhost-only discovery (no other machine reaches it).  A
    given ``domain_id`` (``--domain-id``, to watch the run from RViz or ``ros2``) keeps the environment's
    discovery range; it is claimed too, so a second ``auv-mission`` on the same id is refused at once, and
    the mission stops with an error when another node of the mission's names appears there
    (:meth:`check_alone`).
    """

    def __init__(self, domain_id: int | None = None):
        from auv_msgs_py.domain import DomainInUse, claim_domain_id, isolation_environment
        self.private = domain_id is None
        try:
            self.claim = claim_domain_id(domain_id, holder='auv-mission')
        except DomainInUse as exc:
            raise MissionError(f'--domain-id {domain_id}: {exc}; two missions in one domain would mix: leave '
                               '--domain-id out (a private domain) or pick another') from None
        self.domain_id = self.claim.domain_id
        self.env = isolation_environment(self.domain_id, localhost=self.private)
        self._next_check = 0.0

    def describe(self) -> str:
        if self.private:
            return (f'ROS domain {self.domain_id} (private to this run, localhost only; --domain-id N joins a '
                    'visible one)')
        return f'ROS domain {self.domain_id} (--domain-id; visible to other ROS 2 nodes there)'

    def child_env(self) -> dict:
        return dict(os.environ, **self.env)

    def context(self):
        """A fresh rclpy context on this domain, without rclpy's signal handlers (``mission_support.Interrupt`` owns
        Ctrl-C and the spin_once loop polls it: TOOLCHAIN.md, EventsExecutor.spin() would ignore it)."""
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        context = rclpy.Context()
        saved = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)              # rcl reads the discovery range when the context starts
        try:
            rclpy.init(args=[], context=context, domain_id=self.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        return context

    def foreign_nodes(self, node, own: int = 0) -> list[str]:
        """Names of the mission's nodes seen on the domain more than ``own`` times (0 before our nodes exist)."""
        names = [n for n, _ in node.get_node_names_and_namespaces()]
        return sorted({m.name for m in NODES if names.count(m.name) > own})

    def check_empty(self, context, wait_s: float = 1.5) -> None:
        """Before the nodes start on a given domain: refuse when nodes of the mission's names are there."""
        if self.private:
            return
        from rclpy.node import Node
        probe = Node('mission_domain_probe', context=context)
        try:
            time.sleep(wait_s)                   # DDS discovery of what is already there
            found = self.foreign_nodes(probe)
        finally:
            probe.destroy_node()
        if found:
            raise MissionError(f'--domain-id {self.domain_id}: {", ".join(found)} already run there (another '
                               'mission?); two missions in one domain would mix: pick another id or leave '
                               '--domain-id out')

    def check_alone(self, node) -> None:
        """During the run (at most once a wall second): stop with an error when a second node of one of the
        mission's names has joined the domain."""
        now = time.monotonic()
        if now < self._next_check:
            return
        self._next_check = now + 1.0
        found = self.foreign_nodes(node, own=1)
        if found:
            raise MissionError(f'another {", ".join(found)} joined ROS domain {self.domain_id} during the run: the '
                               'two missions would mix, stopping (leave --domain-id out for a private domain)')

    def release(self) -> None:
        self.claim.release()
