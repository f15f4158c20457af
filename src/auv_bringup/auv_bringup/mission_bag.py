"""The mission's own bag: what it records (``mission.yaml``'s recorder section) with which metadata, the gate
that holds the sim at its first step until the recorder has matched every publisher, and how the bag is
labelled (``run_status``) and closed; :func:`bag_coverage` says what a closed one covers.
"""

from __future__ import annotations

import time
from pathlib import Path

import yaml

from auv_bringup.graph import RECORDER, clock_start, fixed_parameters
from auv_bringup.metrics import jsonable
from auv_bringup.mission_support import WAIT_LOG_S, MissionError, say

__all__ = ['bag_custom_data', 'record_on', 'attach_bag', 'MATCH_TIMEOUT_S', 'StartGate', 'check_bag', 'close_bag',
           'bag_coverage']


def bag_custom_data(sc, params: dict) -> dict[str, str]:
    """What ``auv-bag plot`` / ``replay-controller`` need to rebuild the run from the bag alone: the
    scenario name, each node's parameters (params-file YAML) and the controller's effective settings."""
    import dataclasses

    from auv_controller.settings import config_from_settings
    from auv_msgs_py.params import nest_parameters
    config = config_from_settings(params['controller_node'])
    data = {'scenario': sc.name,
            # what the bag must cover (auv_msgs_py.bag: "complete" means from this first step on)
            'first_step_ns': str(int(round(clock_start() * 1e9))), 'coverage_topic': '/odom', 'run_status': 'running',
            'controller_config': yaml.safe_dump(jsonable(dataclasses.asdict(config)), sort_keys=False)}
    for name, values in params.items():
        data[f'params/{name}'] = yaml.safe_dump({name: {'ros__parameters': nest_parameters(values)}},
                                                sort_keys=False)
    return data


def record_on(node, out: Path, custom_data: dict[str, str]):
    """Record the mission's bag on ``node`` with the recorder settings of ``mission.yaml``."""
    from auv_msgs_py.recorder import attach_recorder
    rec = fixed_parameters(RECORDER.name)
    return attach_recorder(node, out / 'bag', rec['topics'], storage=rec['storage'], custom_data=custom_data)


def attach_bag(context, executor, out: Path, custom_data: dict[str, str]):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    node = Node('mission_recorder', context=context, parameter_overrides=[Parameter('use_sim_time', value=True)])
    executor.add_node(node)
    return node, record_on(node, out, custom_data)


MATCH_TIMEOUT_S = 60.0    # wall s for the recorder to match every publisher before the sim is released


class StartGate:
    """Hold the sim (started ``paused``) until the recorder has matched every publisher of the mission
    (``graph.PUBLISHERS``) and holds the first step's odometry and the latched plan, then release it: the
    bag covers the run from its first step (issue 11, item 7).  ``release()`` sets the sim's ``paused`` to
    false and returns True when done (or a future, or None: try again)."""

    def __init__(self, bag, release):
        from auv_bringup.graph import PUBLISHERS
        from auv_msgs_py import topics
        self.bag, self._release = bag, release
        self.done = False
        self.waited_s = 0.0
        self._future = None
        self._t0 = time.monotonic()
        self._last_log = self._t0
        node = bag.node
        self.expected = {node.resolve_topic_name(topics.TOPICS[k].name): len(v)
                         for k, v in PUBLISHERS.items() if v and node.resolve_topic_name(topics.TOPICS[k].name)
                         in bag.topics}
        # in the bag before the first step: the first odometry (the sim resends it while held) and the latched
        # plan (a replay needs the reference before the odometry it answers)
        self.must_hold = [node.resolve_topic_name(t.name) for t in (topics.ODOM, topics.REFERENCE, topics.PATH)
                          if node.resolve_topic_name(t.name) in self.expected]
        # ... and an answer to that odometry recorded after the plan (the controller answers each resend): a
        # replay then knows the controller had the plan when it answered the first step
        self._answer_topic = node.resolve_topic_name(topics.WRENCH.name)
        self._answers_at_plan: int | None = None

    def missing(self) -> str:
        gaps = self.bag.unmatched(self.expected)
        parts = [f'{n} ({k} publisher{"s" if k > 1 else ""})' for n, k in sorted(gaps.items())]
        if not gaps:
            counts = self.bag.recorder.counts
            parts += [f'the first {t} message' for t in self.must_hold if not counts.get(t)]
            if not parts and self._answer_topic in self.expected:
                answers = counts.get(self._answer_topic, 0)
                if self._answers_at_plan is None:
                    self._answers_at_plan = answers
                if answers <= self._answers_at_plan:
                    parts.append(f'an answer on {self._answer_topic} after the plan')
        return ', '.join(parts)

    def poll(self) -> None:
        if self.done:
            return
        now = time.monotonic()
        if self._future is not None:
            if self._future.done():
                result = self._future.result()
                ok = result is not None and all(r.successful for r in result.results)
                if not ok:
                    raise MissionError(f'could not release sim_node (set paused false): {result}')
                self.done, self.waited_s = True, now - self._t0
            return
        missing = self.missing()
        if not missing:
            out = self._release()
            if out is True:
                self.done, self.waited_s = True, now - self._t0
                return
            if out is not None:
                self._future = out
                return
            missing = 'the parameter service of sim_node'

        if now - self._t0 > MATCH_TIMEOUT_S:
            raise MissionError(f'the recorder did not match {missing} within {MATCH_TIMEOUT_S:g} s: the sim was '
                               'never released (is a node not starting? see logs/)')
        if now - self._last_log >= WAIT_LOG_S:
            self._last_log = now
            say(f'waiting {now - self._t0:.0f} s for the recorder to match {missing} (the sim is held at its '
                'first step)')


def check_bag(bag) -> None:
    """The mission cannot go on recording nothing: a bag whose storage failed (a full disk) ends the run."""
    if bag is not None and bag.error is not None:
        raise MissionError(f'recording failed: {bag.error}')


def close_bag(bag, intr=None, sim_diverged: bool = False) -> None:
    """Say how the run ended in the bag (``run_status``: complete, interrupted, diverged or failed: why), then
    close it; a close that fails is raised (one line) unless another exception is already on its way."""
    import sys as _sys

    from auv_msgs_py.bag import BagError
    if bag is None:
        return
    failing = _sys.exc_info()[1]
    if failing is not None:
        status = f'failed: {str(failing).splitlines()[0] if str(failing) else type(failing).__name__}'
    elif intr is not None and intr.interrupted:
        status = 'interrupted'
    else:
        status = 'diverged' if sim_diverged else 'complete'
    try:
        if bag.error is None:
            bag.recorder.set_custom_data('run_status', status)
            if status == 'interrupted':
                bag.recorder.set_custom_data('interrupted_by', f'{intr.by["node"]} ({intr.by["signal"]})')
    except BagError:
        pass
    try:
        bag.close()
    except BagError as exc:
        if _sys.exc_info()[1] is None:
            raise MissionError(f'recording failed: {exc}') from None


def bag_coverage(path: Path) -> dict:
    """What the closed bag covers: ``complete`` (from the run's first step, of a run that ended), the bag
    time span [s] (sim time: the recorder follows /clock) and, if not complete, why."""
    from auv_msgs_py.bag import BagError, bag_info
    try:
        info = bag_info(path)
    except BagError as exc:
        return {'complete': False, 'note': str(exc), 'start_s': None, 'end_s': None}
    return {'complete': info.complete, 'note': info.note, 'start_s': info.start_ns * 1e-9,
            'end_s': info.end_ns * 1e-9, 'messages': info.message_count}
