"""The mission in one process: the three nodes (and the recorder's node) in one rclpy executor, polled with
``spin_once`` so that Ctrl-C stops it (TOOLCHAIN.md); ``mission.run_mission`` with ``processes=False``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from auv_bringup.graph import NODES
from auv_bringup.mission_bag import StartGate, attach_bag, bag_custom_data, check_bag, close_bag
from auv_bringup.mission_domain import MissionDomain
from auv_bringup.mission_support import (
    Interrupt,
    MissionError,
    Progress,
    RunClock,
    StallLog,
    freeze_heap,
    latency_stats,
)

__all__ = ['run_in_process']


def _overrides(values: dict) -> list:
    from rclpy.parameter import Parameter
    return [Parameter(k, value=v) for k, v in values.items()]


def _monitor_node(context, executor):
    """A node of the runner that watches the run's ``/clock`` (in-process mode)."""
    from rclpy.node import Node
    node = Node('mission_clock_monitor', context=context)
    executor.add_node(node)
    return node


def run_in_process(sc, out: Path, params: dict, record_bag: bool, progress: Progress, timeout_s: float | None,
                   intr: Interrupt, domain: MissionDomain):
    from auv_msgs_py.nodes import make_executor

    cls = {node.name: node.load_class() for node in NODES}       # the same table as the launch file

    context = domain.context()
    nodes, bag, rec_node, executor, sim = [], None, None, None, None
    info = {'interrupted': False}
    try:
        domain.check_empty(context)
        executor = make_executor(context)
        wall0 = time.perf_counter()
        planner = cls['planner_node'](context=context, parameter_overrides=_overrides(params['planner_node']))
        nodes.append(planner)
        planner.wait_for_plan(stop=lambda: intr.requested)    # planned in its worker; the sim has not started
        if intr.requested:
            raise KeyboardInterrupt
        if planner.plan is None:
            from auv_planner.planner import PlanningError
            raise PlanningError(planner.stats['last_error'] or 'no plan')
        info['plan_wall_s'] = time.perf_counter() - wall0
        controller = cls['controller_node'](context=context,
                                            parameter_overrides=_overrides(params['controller_node']))
        nodes.append(controller)
        if record_bag:
            rec_node, bag = attach_bag(context, executor, out, bag_custom_data(sc, params))
        # started paused when recording: released once the recorder holds the first step (the files keep false)
        sim = cls['sim_node'](context=context, parameter_overrides=_overrides(dict(params['sim_node'],
                                                                                   paused=bag is not None)))
        nodes.append(sim)
        for n in nodes:
            executor.add_node(n)
        gate = _in_process_gate(bag, sim)
        stall = StallLog()
        clock = RunClock(sc, monitor := _monitor_node(context, executor), subscribe=True)
        nodes.append(monitor)
        freeze_heap()
        loop0 = time.perf_counter()
        while not sim.finished and not intr.requested:
            executor.spin_once(timeout_sec=0.1)
            if planner.planning:
                # A goal during the run (--domain-id): lockstep holds the world while the planner's worker
                # plans, as for every other computation, so the new plan starts where the vehicle is.
                planner.wait_for_plan(stop=lambda: intr.requested)
            progress.update(sim.sim_time)
            domain.check_alone(sim)
            clock.check()
            check_bag(bag)
            if gate is not None:
                gate.poll()
            stall.update(sim.k, lambda: sim.waiting_for() or 'the sim to step')
            if timeout_s is not None and time.perf_counter() - loop0 > timeout_s:
                raise MissionError(f'the mission did not finish within {timeout_s} s of wall time '
                                   f'(sim time {sim.sim_time:.2f} s)')
        info['interrupted'], info['interrupted_by'] = intr.interrupted, intr.by
        info['recorder_wait_s'] = gate.waited_s if gate is not None else None
        info['loop_wall_s'] = sim.stepping_wall_s or (time.perf_counter() - loop0)
        progress.update(sim.sim_time, force=True)
        info['sim_time_s'] = sim.sim_time
        info['latency'] = latency_stats(sim.latencies)
        info['cpu_s'] = {'sim_node': sim.stats['cpu_s'], 'controller_node': controller.stats['cpu_s'],
                         'planner_node': planner.stats['last_plan_wall_s'],
                         'process_total': time.process_time()}
        info['lockstep_timeouts'] = sim.stats['lockstep_timeouts']
        info['diverged'] = sim.diverged
        info['dropped_messages'] = {'sim_node': sim.drops.total, 'controller_node': controller.drops.total}
        # the histories streamed to disk while the run went (log_file): written whole now, never held in memory
        for node in (sim, controller):
            if not node.log_written:
                node.write_log()
        plan = planner.plan
        plan_doc = plan.to_dict()
        from auv_msgs_py.atomic import atomic_write
        atomic_write(out / 'plan.json', json.dumps(dict(plan_doc, plan_start_ns=planner.plan_stamp_ns), indent=1))
        return plan_doc, info
    finally:
        import gc
        gc.unfreeze()
        close_bag(bag, intr, sim is not None and sim.diverged)
        for n in nodes + ([rec_node] if rec_node is not None else []):
            try:
                n.destroy_node()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        if executor is not None:
            executor.shutdown()
        context.try_shutdown()


def _in_process_gate(bag, sim):
    if bag is None:
        return None
    from rclpy.parameter import Parameter

    def release():
        result = sim.set_parameters([Parameter('paused', value=False)])[0]
        if not result.successful:
            raise MissionError(f'could not release sim_node: {result.reason}')
        return True
    return StartGate(bag, release)
