"""The nodes on their own, as a launch file runs them: issue 11, item 1, and kill -9 of each node.

The mission's three nodes run as OS processes (``python -m <module> --ros-args --params-file ...``, what
``ros2 run`` starts) with the mission's parameters, so the closed loop runs, plus a ``recorder_node``.

* Item 1: a parameter service client (rclpy's ``AsyncParameterClient``, what ``ros2 param set`` uses)
  sends every parameter of every node malformed values of every kind: the wrong type, strings for
  numbers, NaN, +-inf, the wrong array length, out of range, an unknown choice.  Each set must be
  refused with a reason, within a second, the values must stay as they were, and the node must still
  answer and take a valid change afterwards.
* Then kill -9 of the planner, then of the controller: the survivors keep answering, and the sim steps
  on with the held command (lockstep timeouts) instead of hanging.
"""

from __future__ import annotations

import math
import os
import signal
import time

import pytest
import rclpy
from fault_helpers import alive, kill_tree, node_cmd, python_of, shm_clean, start, text, wait_for
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions

from auv_controller.node import PARAMS as CONTROLLER_PARAMS
from auv_msgs_py.params import ParamSpec
from auv_msgs_py.recorder import PARAMS as RECORDER_PARAMS
from auv_planner.node import PARAMS as PLANNER_PARAMS
from auv_sim.node import PARAMS as SIM_PARAMS

NODES = {
    'sim_node': ('auv_sim.node', SIM_PARAMS, {'startup_timeout': 0.0}),
    'planner_node': ('auv_planner.node', PLANNER_PARAMS, {'plan_on_start': False}),
    'controller_node': ('auv_controller.node', CONTROLLER_PARAMS, {}),
    'recorder_node': ('auv_msgs_py.recorder', RECORDER_PARAMS, {}),
}


def bad_values(spec: ParamSpec) -> list:
    """Malformed values for ``spec``: wrong types always, then what its kind and bounds make wrong."""
    k = spec.kind
    out: list = []
    if k in ('double', 'int'):
        out += ['1.0', 'not-a-number', True, [1.0, 2.0]]
        out += [1.5] if k == 'int' else [1]                 # an int for a double is the wrong type in ROS 2
        if k == 'double':
            out += [math.nan, math.inf, -math.inf]
        if spec.high is not None:
            out.append(float(spec.high) * 10 + 1 if k == 'double' else int(spec.high) + 1)
        if spec.low is not None:
            out.append(float(spec.low) - 1 if k == 'double' else int(spec.low) - 1)
    elif k == 'bool':
        out += ['true', 1, 0.0, [True]]
    elif k == 'string':
        out += [42, 1.5, True, ['a', 'b']]
        if spec.choices:
            out.append('no-such-choice')
        if spec.check is not None:
            out.append('   ')
    elif k == 'double_array':
        out += ['[1, 2]', 3.0, ['a', 'b', 'c']]
        n = spec.length or 3
        out += [[math.nan] * n, [math.inf] * n]
        if spec.length:
            out += [[0.5] * (spec.length + 1), [0.5] * max(spec.length - 1, 1)]
        if spec.high is not None:
            out.append([float(spec.high) * 10 + 1] * n)
        if spec.low is not None:
            out.append([float(spec.low) - 1] * n)
    elif k == 'string_array':
        out += ['odom', [1.0, 2.0], 7]
    return out


def _message(name: str, value):
    return Parameter(name, value=value)


@pytest.fixture(scope='module')
def running_nodes(tmp_path_factory):
    from auv_bringup.graph import node_parameters
    from auv_bringup.mission_outputs import write_params_files
    from auv_bringup.scenarios import load_scenario
    tmp = tmp_path_factory.mktemp('nodes')
    params = node_parameters(load_scenario('paper').with_changes(duration=60.0), tmp)
    params['sim_node']['real_time_factor'] = 2.0
    files = write_params_files(params, tmp)
    procs = {}
    for name, (module, _specs, _extra) in NODES.items():
        if name == 'recorder_node':
            procs[name] = start(node_cmd(module, {'output': str(tmp / 'bag')}), tmp / f'{name}.log', limit_s=150)
        else:
            procs[name] = start(node_cmd(module, params_file=files[name]), tmp / f'{name}.log', limit_s=150)
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    client_node = Node('param_attacker', context=context)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(client_node)
    clients = {name: AsyncParameterClient(client_node, name) for name in NODES}
    clock = [0.0]
    from auv_msgs_py import conversions, topics
    topics.create_subscription(client_node, topics.CLOCK,
                               lambda m: clock.__setitem__(0, conversions.stamp_to_ns(m.clock) * 1e-9))
    try:
        yield procs, clients, ex, tmp, clock
    finally:
        ex.shutdown()
        client_node.destroy_node()
        context.try_shutdown()
        for p in procs.values():
            kill_tree(p)
        shm_clean()


def _call(ex, future, timeout_s):
    t0 = time.monotonic()
    while not future.done():
        if time.monotonic() - t0 > timeout_s:
            return None
        ex.spin_once(timeout_sec=0.02)
    return future.result()


@pytest.mark.parametrize('name', list(NODES))
def test_malformed_values_of_every_kind_are_refused_and_the_node_keeps_answering(running_nodes, name):
    procs, clients, ex, tmp, _clock = running_nodes
    client = clients[name]
    t0 = time.monotonic()
    while not client.services_are_ready():
        assert time.monotonic() - t0 < 60, f'{name} never offered its parameter services: {text(tmp / (name + ".log"))}'
        ex.spin_once(timeout_sec=0.1)
    specs = NODES[name][1]
    names = [s.name for s in specs]
    before = _call(ex, client.get_parameters(names), 10.0)
    assert before is not None and len(before.values) == len(names)
    attempts = [(s.name, v) for s in specs for v in bad_values(s)]
    assert len(attempts) > 3 * len(specs)
    # one request carries them all; the service handles each entry on its own (ros2 param set sends one)
    for i in range(0, len(attempts), 50):
        chunk = attempts[i:i + 50]
        t_set = time.monotonic()
        reply = _call(ex, client.set_parameters([_message(n, v) for n, v in chunk]), 20.0)
        assert reply is not None, f'{name}: set_parameters did not answer within 20 s (node dead or hung?)'
        assert time.monotonic() - t_set < 20.0
        assert len(reply.results) == len(chunk)
        for (pname, value), result in zip(chunk, reply.results):
            assert not result.successful, f'{name}: {pname} = {value!r} was accepted'
            assert result.reason.strip(), f'{name}: {pname} = {value!r} refused without a reason'
    after = _call(ex, client.get_parameters(names), 10.0)
    assert after is not None
    assert [str(v) for v in after.values] == [str(v) for v in before.values], f'{name}: a refused value stuck'
    assert alive(python_of(procs[name])) and procs[name].poll() is None, text(tmp / f'{name}.log')
    assert 'Traceback' not in text(tmp / f'{name}.log')
    # still answering: a valid change of a writable parameter is taken
    writable = {'sim_node': ('wait_log_period', 2.5), 'planner_node': ('path_dt', 0.5),
                'controller_node': ('watchdog_timeout', 0.75)}
    if name in writable:
        pname, value = writable[name]
        reply = _call(ex, client.set_parameters([_message(pname, value)]), 10.0)
        assert reply is not None and reply.results[0].successful, reply
        got = _call(ex, client.get_parameters([pname]), 10.0)
        assert got.values[0].double_value == value
    else:                                   # the recorder's are all read-only: it still describes them
        got = _call(ex, client.describe_parameters(names), 10.0)
        assert got is not None and all(d.read_only for d in got.descriptors)


def test_kill_9_of_each_node_leaves_the_others_answering(running_nodes):
    """(After the parameter attack, on the same processes.)  The loop runs; kill -9 of the planner, then of the
    controller: the survivors answer their parameter services, the sim steps on with the held command."""
    procs, clients, ex, tmp, clock = running_nodes

    def answers(name, timeout=15.0):
        t0 = time.monotonic()
        while not clients[name].services_are_ready():
            if time.monotonic() - t0 > timeout:
                return False
            ex.spin_once(timeout_sec=0.05)
        fut = clients[name].get_parameters(['use_sim_time'])
        while not fut.done() and time.monotonic() - t0 < timeout:
            ex.spin_once(timeout_sec=0.05)
        return fut.done() and fut.result() is not None

    def sim_time_reaches(t, timeout):
        t0 = time.monotonic()
        while clock[0] < t:
            if time.monotonic() - t0 > timeout:
                return False
            ex.spin_once(timeout_sec=0.05)
        return True

    logs = {n: tmp / f'{n}.log' for n in procs}
    assert sim_time_reaches(2.0, 60.0), {n: text(p) for n, p in logs.items()}      # the closed loop runs
    for victim, survivors in (('planner_node', ('controller_node', 'sim_node', 'recorder_node')),
                              ('controller_node', ('sim_node', 'recorder_node'))):
        os.kill(python_of(procs[victim]), signal.SIGKILL)
        assert procs[victim].wait(timeout=30) != 0
        for name in survivors:
            assert answers(name), f'{name} stopped answering after {victim} was killed'
            assert procs[name].poll() is None and alive(python_of(procs[name])), text(logs[name])
    # without its controller the sim steps on with the held command (lockstep timeouts), it does not hang
    # (the clock seen here may lag the sim's by a few queued messages: go two control steps beyond it, and
    # wait for the timeout's line rather than read the log once)
    t_dead = clock[0]
    assert sim_time_reaches(t_dead + 0.2, 30.0), text(logs['sim_node'])
    assert wait_for(lambda: 'no wrench for' in text(logs['sim_node']), 20.0), text(logs['sim_node'])
    for name in procs:
        assert 'Traceback' not in text(logs[name]), text(logs[name])


@pytest.mark.parametrize('module,cls,hook,kwargs,param', [
    ('auv_sim.node', 'SimNode', '_check_combination', {'steps_per_command': 1}, ('lockstep_timeout', 2.0)),
    ('auv_sim.node', 'SimNode', '_on_params', {'steps_per_command': 1}, ('lockstep_timeout', 2.0)),
    ('auv_controller.node', 'ControllerNode', '_on_params', {}, ('watchdog_timeout', 0.7)),
    ('auv_planner.node', 'PlannerNode', '_on_params', {'plan_on_start': False}, ('path_dt', 0.5)),
])
def test_an_unexpected_exception_in_any_nodes_own_check_is_a_refusal(ctx, monkeypatch, module, cls, hook,
                                                                      kwargs, param):
    """Every check a node runs on a set goes through the one wrapper (auv_msgs_py.params): a bug in it is a
    refusal naming the exception, never an exception out of set_parameters (which kills the service)."""
    import importlib

    node_cls = getattr(importlib.import_module(module), cls)

    def broken(*args, **kw):
        raise RuntimeError('injected bug')
    if hook == '_on_params':                 # bound at start-up: patch the class first
        monkeypatch.setattr(node_cls, hook, broken)
    node = node_cls(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in kwargs.items()])
    try:
        if hook == '_check_combination':     # also runs at start-up: patch it after
            monkeypatch.setattr(node_cls, hook, staticmethod(broken))
        result = node.set_parameters([Parameter(param[0], value=param[1])])[0]
        assert not result.successful and 'injected bug' in result.reason, result
        assert node.p[param[0]] != param[1]
    finally:
        node.destroy_node()
