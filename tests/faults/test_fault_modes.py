"""Issue 22, items 5 and 13: the modes of one scenario behave alike.

* Item 5: a goal at the start pose.  Batch and ``auv-plan`` planned it (``T_f = 0``: hold the pose); the
  planner node refused it ("the time law gave T_f = 0.0") and the ``--processes`` mission waited 60 s for a
  plan that never came.  Now every mode plans it and runs the station keeping.
* Item 13: 20 m ahead with yaw 180 deg.  Batch and ``auv-plan`` called the planner with its own choice of
  steps and integrator (a scenario's ``null``), the planner node with the defaults written out (128,
  ``rkmk4``): batch exit 3 (no start converged, residual 1.46e-6), the node planned (4.1e-11).  Now a scenario's
  ``null`` reaches the node as "the planner's choice" (``steps: 0``, ``integrator: auto``) and the node's
  deadline is the batch runner's: the same planner call, the same outcome, in every mode.
"""

from __future__ import annotations

import json

import pytest
import yaml
from fault_helpers import PY, run

from auv_bringup.graph import node_parameters
from auv_bringup.scenarios import load_scenario


def _scenario(tmp_path, goal, rpy=(0, 0, 0), duration=4.0):
    path = tmp_path / 's.yaml'
    path.write_text(yaml.safe_dump({'scenario': {'name': 's', 'goal': {'xyz': list(goal), 'rpy_deg': list(rpy)},
                                                 'disturbances': 'none', 'duration': duration,
                                                 'control_dt': 0.05, 'plant_dt': 0.01}}))
    return path


def test_a_scenario_null_reaches_the_planner_node_as_the_planners_own_choice(tmp_path):
    sc = load_scenario(str(_scenario(tmp_path, (20, 0, 0), (0, 0, 180))))
    p = node_parameters(sc, tmp_path)['planner_node']
    assert sc.planner['steps'] is None and p['steps'] == 0 and p['integrator'] == 'auto'
    from auv_planner.planner import load_defaults
    assert p['max_planning_time'] == load_defaults()['max_time']      # the batch runner's deadline


@pytest.mark.parametrize('processes', [False, True], ids=['in-process', 'processes'])
def test_a_goal_at_the_start_pose_is_planned_in_every_mode(tmp_path, processes):
    path = _scenario(tmp_path, (0, 0, 0))
    batch = run([PY, '-m', 'auv_bringup.cli', '--batch', '--scenario', str(path), '--json'], 90)
    assert batch.returncode == 0, batch.stderr
    out = tmp_path / 'ros'
    ros = run([PY, '-m', 'auv_bringup.mission', '--scenario', str(path), '--no-progress', '--no-figures', '--json',
               '--out', str(out)] + (['--processes'] if processes else []), 150)
    assert ros.returncode == 0, ros.stderr[-3000:]
    # the sim was released (before: 39 "waiting" lines for 60 s, then "is a node not starting?", exit 1)
    assert 'did not match' not in ros.stderr and 'planning failed' not in ros.stderr, ros.stderr[-3000:]
    b, r = json.loads(batch.stdout), json.loads(ros.stdout.strip().splitlines()[-1])
    assert b['T_f'] == r['T_f'] == 0.0
    assert abs(b['final_position_error_m'] - r['final_position_error_m']) < 1e-6, (b, r)


def test_twenty_metres_ahead_facing_back_has_one_outcome_in_every_mode(tmp_path):
    path = _scenario(tmp_path, (20, 0, 0), (0, 0, 180), duration=2.0)
    batch = run([PY, '-m', 'auv_bringup.cli', '--batch', '--scenario', str(path)], 120)
    ros = run([PY, '-m', 'auv_bringup.mission', '--scenario', str(path), '--no-progress', '--no-figures',
               '--out', str(tmp_path / 'ros')], 150)
    plan = run([PY, '-m', 'auv_planner.cli', '--goal-xyz', '20', '0', '0', '--goal-rpy-deg', '0', '0', '180',
                '--time-law', 'rest-to-rest', '--margin', '0.5'], 120)
    codes = (batch.returncode, ros.returncode, plan.returncode)
    assert codes[0] == codes[1] == codes[2], (codes, batch.stderr, ros.stderr[-2000:], plan.stderr)
    if codes[0] == 3:         # today's planner: no start converges; every mode says so, with the same residual
        for r in (batch, ros, plan):
            assert 'best residual 1.460e-06' in r.stderr, r.stderr[-2000:]
