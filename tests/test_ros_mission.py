"""The main job (auv_bringup.mission) with real nodes and executors, no launch files.

* in one process, lockstep, the run reproduces the batch runner (auv_bringup.batch) to 1e-6 m;
* one OS process per node over DDS completes and agrees within 1 %;
* replanning on goal_pose mid-mission reaches the new goal;
* every endpoint's QoS matches the contract (auv_msgs_py.topics);
* Ctrl-C stops cleanly (exit 130), keeps the output and prints no traceback.
DDS is isolated per pytest process by tests/conftest.py; subprocesses inherit it.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from auv_bringup.batch import run_scenario
from auv_bringup.graph import node_parameters
from auv_bringup.mission import main_ros, run_mission
from auv_bringup.scenarios import load_scenario, scenario_from_dict
from auv_controller.node import ControllerNode
from auv_msgs_py import conversions, se3, topics
from auv_msgs_py.bag import bag_info
from auv_planner.node import PlannerNode
from auv_sim.node import SimNode

SHORT = 20.0          # [s] of sim time for the quick comparisons
COMPARED = ('final_position_error_m', 'max_position_error_m', 'final_attitude_error_rad', 'rms_velocity_error',
            'max_velocity_error', 'observer_rms_error', 'rms_position_error_m')


@pytest.fixture(scope='module')
def batch_short():
    return run_scenario('paper', duration=SHORT)


def _overrides(values):
    return [Parameter(k, value=v) for k, v in values.items()]


def test_in_process_mission_reproduces_the_batch_runner(tmp_path, batch_short):
    out = tmp_path / 'mission'
    summary = run_mission('paper', out, duration=SHORT, progress=False)
    b = batch_short
    series = dict(np.load(out / 'series.npz'))
    assert series['g'].shape == b.series['g'].shape
    # lockstep + the same core: the same run, to round-off
    assert np.abs(series['g'][:, :3, 3] - b.series['g'][:, :3, 3]).max() < 1e-6
    assert np.abs(series['g'][-1, :3, 3] - b.series['g'][-1, :3, 3]).max() < 1e-6
    assert np.abs(series['tau'] - b.series['tau']).max() < 1e-6
    for key in COMPARED:
        assert summary['details'][key] == pytest.approx(b.metrics[key], rel=1e-6, abs=1e-9), key
    assert summary['T_f'] == pytest.approx(b.metrics['T_f'], rel=1e-12)
    assert set(b.metrics) <= set(summary['details'])
    from auv_bringup.metrics import SUMMARY_KEYS
    assert set(SUMMARY_KEYS) <= set(summary) and summary['variant'] == 'full'
    ros = summary['ros']
    assert ros['mode'] == 'in-process' and ros['unanswered_steps'] == 0 and ros['lockstep_timeouts'] == 0
    assert ros['odom_to_wrench_latency']['samples'] == int(round(SHORT / load_scenario('paper').control_dt))
    # the output folder: summary, figures, logs, parameters, the bag of every contract topic
    on_disk = json.loads((out / 'summary.json').read_text())
    assert on_disk['final_position_error_m'] == pytest.approx(summary['final_position_error_m'])
    assert on_disk['details']['rms_velocity_error'] == pytest.approx(summary['details']['rms_velocity_error'])
    for name in ('manoeuvre_3d.png', 'disturbances.png', 'velocity_error.png', 'sim_log.npz', 'controller_log.npz',
                 'params/sim_node.yaml', 'params/planner_node.yaml', 'params/controller_node.yaml'):
        assert (out / name).is_file(), name
    info = bag_info(out / 'bag')
    recorded = set(info.topics)
    for t in ('/odom', '/controller/wrench', '/clock', '/planner/reference', '/planner/path', '/sim/disturbance',
              '/controller/disturbance_estimate', '/diagnostics', '/planner/twist_ref'):
        assert t in recorded, t
    assert info.topics['/odom'].count >= 0.9 * SHORT / load_scenario('paper').control_dt
    # the bag carries what it takes to rebuild the run: the controller replays on it bit for bit
    assert {'scenario', 'controller_config', 'params/sim_node', 'params/controller_node'} <= set(info.custom_data)
    from auv_bringup.bag_cli import replay_controller
    replay = replay_controller(out / 'bag')
    assert replay['bit_identical_tau'] and replay['bit_identical_d_hat']


def test_multi_process_mission_completes_and_agrees(tmp_path, batch_short):
    summary = run_mission('paper', tmp_path / 'procs', processes=True, duration=SHORT, progress=False,
                          record_bag=False, figures=False, timeout_s=240.0)
    assert summary['ros']['mode'] == 'processes' and not summary['interrupted']
    for key in COMPARED:
        assert summary['details'][key] == pytest.approx(batch_short.metrics[key], rel=0.01, abs=1e-6), key
    cpu = summary['ros']['cpu_s']
    assert all(cpu[n] is not None and cpu[n] > 0 for n in ('sim_node', 'controller_node', 'planner_node'))


def _spin_until(ex, cond, timeout):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            return False
        ex.spin_once(timeout_sec=0.05)
    return True


def test_qos_of_every_endpoint_matches_the_contract(tmp_path):
    sc = load_scenario('calm').with_changes(duration=1.0)
    params = node_parameters(sc, tmp_path)
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        nodes = [PlannerNode(context=context, parameter_overrides=_overrides(params['planner_node'])),
                 ControllerNode(context=context, parameter_overrides=_overrides(params['controller_node'])),
                 SimNode(context=context, parameter_overrides=_overrides(params['sim_node']))]
        probe = Node('qos_probe', context=context)
        ex = EventsExecutor(context=context)
        for n in nodes + [probe]:
            ex.add_node(n)
        ours = {n.get_name() for n in nodes}
        expected_pubs = {'odom': 'sim_node', 'sim/disturbance': 'sim_node', '/clock': 'sim_node',
                         'controller/wrench': 'controller_node', 'controller/disturbance_estimate': 'controller_node',
                         'planner/path': 'planner_node', 'planner/reference': 'planner_node',
                         'planner/twist_ref': 'planner_node', 'planner/accel_ref': 'planner_node',
                         'planner/pose_ref': 'planner_node', '/diagnostics': 'sim_node'}
        # (the mission's controller samples planner/reference; it subscribes the streamed references only
        # with reference_source stream/auto: tests/test_ros_controller.py)
        expected_subs = {'odom': {'controller_node', 'planner_node'}, 'controller/wrench': {'sim_node'},
                         'planner/reference': {'controller_node'}, 'goal_pose': {'planner_node'}}

        def endpoints(name, kind):
            fn = probe.get_publishers_info_by_topic if kind == 'pub' else probe.get_subscriptions_info_by_topic
            return [e for e in fn(probe.resolve_topic_name(name)) if e.node_name in ours]

        assert _spin_until(ex, lambda: all(any(e.node_name == who for e in endpoints(n, 'pub'))
                                           for n, who in expected_pubs.items()), 10.0)
        checked = 0
        for topic in topics.TOPICS.values():
            for kind in ('pub', 'sub'):
                for e in endpoints(topic.name, kind):
                    if topic is topics.CLOCK and kind == 'sub':
                        continue                            # rclpy's own TimeSource subscription
                    assert e.qos_profile.reliability == topic.qos.reliability, (topic.name, kind, e.node_name)
                    # the planner also takes latched goals (topics.GOAL_POSE_LATCHED: a one-shot `ros2 topic pub`)
                    allowed = {topic.qos.durability} | ({topics.GOAL_POSE_LATCHED.durability}
                                                        if topic is topics.GOAL_POSE and kind == 'sub' else set())
                    assert e.qos_profile.durability in allowed, (topic.name, kind, e.node_name)
                    assert e.topic_type == topic.type_name, (topic.name, e.topic_type)
                    checked += 1
        for name, who in expected_subs.items():
            assert who <= {e.node_name for e in endpoints(name, 'sub')}, name
        assert checked >= len(expected_pubs) + sum(len(v) for v in expected_subs.values())
        ex.shutdown()
        for n in nodes + [probe]:
            n.destroy_node()
    finally:
        context.try_shutdown()


def _spin_lockstep(ex, planner, cond, timeout):
    """:func:`_spin_until`, holding the world while the planner plans (what the in-process runner does: in
    lockstep, sim time stands still while the planner's worker solves a goal that came mid-run)."""
    return _spin_until(ex, lambda: (planner.wait_for_plan() if planner.planning else None) or cond(), timeout)


def test_replanning_on_goal_pose_mid_mission_reaches_the_new_goal(tmp_path):
    """A goal_pose at t = 4 s: the planner replans from the latest odometry, the controller switches to the
    new reference and the vehicle arrives.  Neutral buoyancy (B = W, given to all three nodes): the shipped
    vehicle is 7 N positively buoyant and, underactuated, cannot hold depth at rest (the batch's ``calm``
    run rises about 7 m while holding the goal), which is the vehicle's limit, not the replanning's."""
    import yaml

    from auv_msgs_py.paths import config_file
    doc = yaml.safe_load(config_file('auv_sim', 'remus100.yaml').read_text())
    doc['parameters']['B']['value'] = doc['parameters']['W']['value']
    neutral = tmp_path / 'remus100_neutral.yaml'
    neutral.write_text(yaml.safe_dump(doc))
    base = load_scenario('calm').to_dict()
    base.update(name='replan', goal={'xyz': [6.0, 0.0, 0.0], 'rpy_deg': [0.0, 0.0, 0.0]}, duration=60.0)
    base['planner'] = dict(base['planner'], steps=64)
    sc = scenario_from_dict(base)
    params = node_parameters(sc, tmp_path)
    for values in params.values():
        values['vehicle_file'] = str(neutral)
    new_goal = se3.make_pose(se3.rpy_to_rotmat(np.array([0.0, 0.0, 0.4])), np.array([6.0, 2.5, 0.0]))
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        planner = PlannerNode(context=context, parameter_overrides=_overrides(params['planner_node']))
        controller = ControllerNode(context=context, parameter_overrides=_overrides(params['controller_node']))
        sim = SimNode(context=context, parameter_overrides=_overrides(params['sim_node']))
        user = Node('user', context=context)
        goal_pub = topics.create_publisher(user, topics.GOAL_POSE)
        ex = EventsExecutor(context=context)
        for n in (planner, controller, sim, user):
            ex.add_node(n)
        assert _spin_until(ex, lambda: sim.sim_time >= 4.0, 120.0)
        goal_pub.publish(conversions.pose_stamped(new_goal, conversions.time_from_ns(sim.stamp_ns()), 'map_ned'))
        assert _spin_lockstep(ex, planner, lambda: planner.stats['plans'] == 2, 60.0)
        T_f2 = planner.plan.trajectory.T_f
        plan_start = planner.plan_stamp_ns * 1e-9 - 1.0
        assert 3.9 <= plan_start <= 6.0                        # from where the vehicle was
        assert np.allclose(planner.plan.g0[:3, 3], sim.history()['g'][int(round(plan_start / 0.01)), :3, 3])
        end = plan_start + T_f2
        assert end < sc.duration
        tracking = []
        while sim.sim_time < end:
            assert _spin_until(ex, lambda: sim.sim_time >= min(len(tracking) + plan_start + 1.0, end), 120.0)
            step = controller._last_step
            tracking.append(np.linalg.norm(sim.plant.g[:3, 3] - step.g_star[:3, 3]))
        assert controller._reference_stamp_ns == planner.plan_stamp_ns      # the controller follows plan 2
        g = sim.plant.g
        err = np.linalg.norm(g[:3, 3] - new_goal[:3, 3])
        yaw_err = abs(se3.rotmat_to_rpy(g[:3, :3])[2] - 0.4)
        assert err < 0.5 and yaw_err < 0.1, (err, yaw_err)
        assert max(tracking) < 0.5, tracking
        assert controller.stats['outages'] == 0 and controller.drops.total == 0
        ex.shutdown()
        for n in (planner, controller, sim, user):
            n.destroy_node()
    finally:
        context.try_shutdown()


def test_ctrl_c_stops_cleanly_and_keeps_the_output(tmp_path):
    out = tmp_path / 'interrupted'
    env = dict(os.environ, MPLBACKEND='Agg')
    err_file = tmp_path / 'stderr.txt'
    with open(err_file, 'w') as err_handle:
        proc = subprocess.Popen([sys.executable, '-m', 'auv_bringup.mission', '--scenario', 'paper', '--out',
                                 str(out), '--no-figures', '--real-time-factor', '2'],
                                stdout=subprocess.DEVNULL, stderr=err_handle, text=True, env=env)
        try:
            t0 = time.monotonic()                   # wait for the loop to run (progress lines on stderr)
            while 'mission: 0%' not in err_file.read_text() and time.monotonic() - t0 < 120:
                time.sleep(0.1)
            time.sleep(2.0)                         # a few simulated seconds at twice real time
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    err = err_file.read_text()
    assert proc.returncode == 130, err
    assert 'Traceback' not in err and 'Exception' not in err, err
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['interrupted'] is True and 1.0 < summary['ros']['sim_time_s'] < 50.0
    assert (out / 'sim_log.npz').is_file() and (out / 'bag' / 'metadata.yaml').is_file()


def test_node_console_scripts_stop_cleanly_on_sigint(tmp_path):
    """``python -m auv_sim.node`` (the ``sim_node`` script) with a params file: SIGINT -> exit 0, log written."""
    log = tmp_path / 'sim.npz'
    proc = subprocess.Popen([sys.executable, '-m', 'auv_sim.node', '--ros-args', '-p', f'log_file:={log}',
                             '-p', 'startup_timeout:=0.2', '-p', 'lockstep_timeout:=0.05'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(4.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0 and 'Traceback' not in out, out
    assert log.is_file() and len(np.load(log)['t']) > 1
    bad = subprocess.run([sys.executable, '-m', 'auv_sim.node', '--ros-args', '-p', 'dt:=-1.0'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and 'dt' in bad.stderr and 'Traceback' not in bad.stderr


@pytest.mark.parametrize('module', ['auv_sim.node', 'auv_controller.node', 'auv_planner.node'])
def test_node_console_scripts_reject_a_bad_params_file_in_one_line(tmp_path, module):
    # rclpy.init refuses a malformed or missing --params-file (RCLError): our one line, exit 2 (rcl itself
    # logs one '[ERROR] ... Failed to parse global arguments' line before it, from C).
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\n')
    for f in (bad, tmp_path / 'missing.yaml'):
        r = subprocess.run([sys.executable, '-m', module, '--ros-args', '--params-file', str(f)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (module, f, r.stderr)
        lines = [ln for ln in r.stderr.strip().splitlines() if '[rcl]' not in ln]
        assert len(lines) == 1 and 'bad ROS arguments' in lines[0] and str(f) in lines[0], r.stderr
        assert 'Traceback' not in r.stderr


def test_main_ros_rejects_bad_input_with_exit_2(capsys):
    assert main_ros(['--scenario', 'no-such-scenario', '--no-progress']) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'no-such-scenario' in err
    assert main_ros(['--duration', '-3']) == 2


def test_main_ros_reports_a_failed_plan_with_exit_3(tmp_path, monkeypatch, capsys):
    import auv_planner.node as planner_node
    from auv_planner.planner import PlanningError

    def failing(*args, **kwargs):
        raise PlanningError('no start converged for the goal [20, 0, 0] (residual 0.4)')

    monkeypatch.setattr(planner_node, 'plan', failing)
    assert main_ros(['--scenario', 'paper', '--out', str(tmp_path / 'x'), '--no-progress', '--no-bag']) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('auv-mission: planning failed:') and 'residual 0.4' in err[-1]


def test_main_ros_json_has_the_batch_summary_keys(tmp_path, capsys):
    from auv_bringup.metrics import SUMMARY_KEYS
    code = main_ros(['--scenario', 'calm', '--duration', '5', '--out', str(tmp_path / 'j'), '--json', '--no-progress',
                     '--no-bag', '--no-figures'])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert list(doc)[:len(SUMMARY_KEYS)] == list(SUMMARY_KEYS) and doc['scenario'] == 'calm'
    assert doc['ros']['mode'] == 'in-process' and doc['duration'] == pytest.approx(5.0)


def test_a_dynamic_stage_mission_reproduces_the_batch_runner(tmp_path):
    """The planner node's dynamic plan (scenario ``planner.stage: dynamic``, issue 18) is the reference the
    ROS mission flies, and it is the batch runner's to round-off: the same plan, published, tracked."""
    d = load_scenario('turn-dive').to_dict()
    d['planner'] = dict(d['planner'], stage='dynamic')
    d['name'] = 'turn-dive-dynamic'
    path = tmp_path / 'turn-dive-dynamic.yaml'
    import yaml
    path.write_text(yaml.safe_dump({'scenario': d}))
    b = run_scenario(str(path), duration=SHORT)
    assert type(b.trajectory).__name__ == 'DynamicTrajectory' and b.plan.answer == 'planned'
    # planned for the paper's steady disturbance (planner.steady_disturbance: expected), the node as the batch runner
    assert b.trajectory.steady_disturbance.tolist() == [1.0, 1.0, 5.0, 0.0, 0.0, 0.0]
    summary = run_mission(str(path), tmp_path / 'mission', duration=SHORT, progress=False)
    series = dict(np.load(tmp_path / 'mission' / 'series.npz'))
    assert series['g'].shape == b.series['g'].shape
    assert np.abs(series['g'][:, :3, 3] - b.series['g'][:, :3, 3]).max() < 1e-6
    assert np.abs(series['tau'] - b.series['tau']).max() < 1e-6
    assert summary['T_f'] == pytest.approx(b.metrics['T_f'], rel=1e-12)
    # the reference flown is the dynamic plan: it has the sideslip a kinematic plan never has
    assert np.abs(series['V_star'][:, 1]).max() > 1e-3
