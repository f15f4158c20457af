"""Issue 22, items 2, 3, 10, 11 and 15: bad input is one short line, never a traceback, never unbounded.

The guards are generic, one of each (docs/FAULTS.md):

* one bounded YAML loader (``auv_msgs_py.yaml_files``) for every file: a size cap, an alias-expansion cap,
  duplicate keys refused (item 2: an alias bomb in ``goal.xyz`` printed a 2.03 GB "line");
* one value excerpt (``auv_msgs_py.inputs.excerpt``) in every error message (a 1e6-element list: 5 MB);
* one size-capped reader (``auv_msgs_py.inputs.read_bytes``) for every input file (item 3: ``--tau /dev/zero``
  read 24 GB);
* one vehicle validation (``auv_sim.vehicle.check_vehicle``) for every command (items 10, 11);
* one output-path type (``cli_support.output_path``) for every ``--out`` (item 15).
"""

from __future__ import annotations

import os
import resource
import time

import pytest
from fault_helpers import BIN, PY, one_line, run

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
VEHICLE = os.path.join(REPO, 'src', 'auv_sim', 'config', 'remus100.yaml')
MAX_LINE = 400          # characters: "one short line"

BOMB = ''.join([
    'lol: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n',
    *[f'l{i}: &{chr(98 + i)} [{", ".join(["*" + chr(97 + i)] * 9)}]\n' for i in range(8)],
])


def _scenario(tmp_path, goal_xyz='[20, 0, 0]', extra='', name='bad.yaml', head=''):
    path = tmp_path / name
    path.write_text(f'{head}scenario:\n  name: bad\n  goal: {{xyz: {goal_xyz}}}\n  duration: 2.0\n'
                    f'  disturbances: none\n{extra}')
    return path


def _short_one_line(r, needle):
    lines = one_line(r.stderr)
    assert len(lines) == 1 and needle in lines[0], r.stderr[:2000]
    assert len(lines[0]) < MAX_LINE and 'Traceback' not in r.stderr, lines[0][:2000]


def _limit_memory():
    # 2 GB of address space: the alias bomb used 6.1 GB; the suite's imports need far less than the cap
    resource.setrlimit(resource.RLIMIT_AS, (2 * 1024 ** 3, 2 * 1024 ** 3))


def _run_bounded(cmd, limit_s=60):
    import subprocess
    t0 = time.monotonic()
    r = subprocess.run(['timeout', '-k', '5', str(limit_s), *cmd], capture_output=True, text=True,
                       timeout=limit_s + 10, preexec_fn=_limit_memory)
    return r, time.monotonic() - t0


# -- item 2: values that expand, values that are huge ---------------------------------------------------------

def test_an_alias_bomb_in_a_scenario_is_refused_while_loading(tmp_path):
    path = _scenario(tmp_path, goal_xyz='*i', head=BOMB)
    r, wall = _run_bounded([f'{BIN}/auv-mission', '--batch', '--scenario', str(path)])
    assert r.returncode == 2, r.stderr[:2000]
    _short_one_line(r, 'once its aliases are expanded')
    assert str(path) in r.stderr and wall < 30


def test_an_alias_bomb_in_a_campaign_is_refused_while_loading(tmp_path):
    path = tmp_path / 'c.yaml'
    path.write_text(BOMB + 'campaign:\n  name: bomb\n  scenario: paper\n  duration: 2.0\n  grid:\n    goal.xyz: *i\n')
    r, wall = _run_bounded([f'{BIN}/auv-campaign', str(path), '--out', str(tmp_path / 'o')])
    assert r.returncode == 2, r.stderr[:2000]
    _short_one_line(r, 'once its aliases are expanded')
    assert not (tmp_path / 'o').exists() and wall < 30


def test_a_huge_value_is_named_by_an_excerpt_or_refused_with_its_file(tmp_path):
    # a million elements (5 MB): beyond the size of a document, refused before it is parsed
    path = _scenario(tmp_path, goal_xyz='[' + ', '.join(['1.5'] * 1_000_000) + ']')
    r, wall = _run_bounded([f'{BIN}/auv-mission', '--batch', '--scenario', str(path)])
    assert r.returncode == 2, r.stderr[:2000]
    _short_one_line(r, 'too large for a scenario file')
    assert wall < 20
    # a hundred thousand (500 kB): read, and the error shows an excerpt with its size
    big = '[' + ', '.join(['1.5'] * 100_000) + ']'
    path = _scenario(tmp_path, goal_xyz=big)
    r, _ = _run_bounded([f'{BIN}/auv-mission', '--batch', '--scenario', str(path)])
    assert r.returncode == 2, r.stderr[:2000]
    _short_one_line(r, 'goal.xyz must be a list of 3 numbers')
    assert '(100000 items)' in r.stderr
    camp = tmp_path / 'c.yaml'
    camp.write_text('campaign:\n  name: big\n  scenario: paper\n  duration: 2.0\n  grid:\n    seed: ' + big + '\n')
    r, _ = _run_bounded([f'{BIN}/auv-campaign', str(camp), '--dry-run'])
    assert r.returncode == 2, r.stderr[:2000]
    _short_one_line(r, 'grid.seed')


def test_a_key_given_twice_in_a_scenario_is_refused(tmp_path):
    # the second goal silently replaced the first
    path = _scenario(tmp_path, extra='  goal: {xyz: [5, 0, 0]}\n')
    r = run([f'{BIN}/auv-mission', '--batch', '--scenario', str(path)], 60)
    assert r.returncode == 2, r.stderr
    _short_one_line(r, "key 'goal' given twice, on lines 3 and 6")


# -- item 3: unbounded reads ------------------------------------------------------------------------------------

@pytest.mark.parametrize('what', ['tau', 'tau-device', 'scenario', 'campaign', 'vehicle', 'vehicle-device'])
def test_an_endless_input_file_is_refused_at_its_cap(tmp_path, what):
    tau = tmp_path / 'tau.csv'
    tau.write_text('t,X,Y,Z,K,M,N\n0,0,0,0,0,0,0\n')
    huge = tmp_path / 'huge.yaml'
    with open(huge, 'wb') as fh:                      # 64 GB, sparse: costs no disk, only a reader that reads it
        fh.truncate(64 * 1024 ** 3)
    sim = [f'{BIN}/auv-simulate', '--duration', '1', '--out', str(tmp_path / 'o.csv')]
    cmd = {'tau': [*sim, '--tau', str(huge)], 'tau-device': [*sim, '--tau', '/dev/zero'],
           'scenario': [f'{BIN}/auv-mission', '--batch', '--scenario', str(huge)],
           'campaign': [f'{BIN}/auv-campaign', str(huge), '--dry-run'],
           'vehicle': [*sim, '--tau', str(tau), '--params', str(huge)],
           'vehicle-device': [*sim, '--tau', str(tau), '--params', '/dev/zero']}[what]
    r, wall = _run_bounded(cmd)
    assert r.returncode == 2, r.stderr[:2000]
    _short_one_line(r, 'too large for a')
    assert wall < 30 and not (tmp_path / 'o.csv').exists()


# -- items 10, 11: one vehicle validation -------------------------------------------------------------------------

def _vehicle(tmp_path, old, new):
    text = open(VEHICLE).read()
    assert old in text
    path = tmp_path / 'vehicle.yaml'
    path.write_text(text.replace(old, new))
    return path


BAD_VEHICLES = [      # (the last field: also through every other command; the others through auv-simulate)
    ('Xudot: {value: -0.93', 'Xudot: {value: 40', 'not positive definite', True),
    ('  m:   {value: 30.48', '  m:   {value: 1.0e+300', "'m' = 1e+300 is beyond", False),
    ('X_max: {value: 7.0', 'X_max: {value: 0', "'X_max' must be > 0", True),
    ('  W:   {value: 299.0', '  W:   {value: -1.0', "'W' must be > 0", False),
]


@pytest.mark.parametrize('old,new,needle,everywhere', BAD_VEHICLES)
def test_a_physically_absurd_vehicle_is_refused_by_every_command(tmp_path, old, new, needle, everywhere):
    vehicle = _vehicle(tmp_path, old, new)
    tau = tmp_path / 'tau.csv'
    tau.write_text('t,X,Y,Z,K,M,N\n0,0,0,0,0,0,0\n')
    r = run([f'{BIN}/auv-simulate', '--tau', str(tau), '--duration', '1', '--params', str(vehicle),
             '--out', str(tmp_path / 'o.csv')], 60)
    assert r.returncode == 2, r.stderr
    _short_one_line(r, needle)
    if not everywhere:
        return
    scen = _scenario(tmp_path, extra=f'  vehicle: {vehicle}\n')
    for mode in (['--batch'], ['--no-progress', '--out', str(tmp_path / 'ros')]):
        r = run([f'{BIN}/auv-mission', *mode, '--scenario', str(scen)], 90)
        assert r.returncode == 2, (mode, r.stderr)
        _short_one_line(r, needle)
    assert not (tmp_path / 'ros').exists()
    camp = tmp_path / 'c.yaml'
    camp.write_text(f'campaign:\n  name: v\n  scenario: {scen}\n  duration: 2.0\n')
    r = run([f'{BIN}/auv-campaign', str(camp), '--out', str(tmp_path / 'camp')], 90)
    assert r.returncode == 2, r.stderr
    _short_one_line(r, needle)


def test_the_vehicle_check_is_the_one_every_loader_applies():
    from auv_sim.remus100 import Remus100Params
    from auv_sim.vehicle import VehicleError, load_vehicle
    p = Remus100Params.from_yaml()
    for change, needle in ((dict(X_max=0.0), 'X_max'), (dict(Y_max=0.0), 'Y_max')):
        bad = p.replace(**change)
        import auv_sim.vehicle as vehicle_mod
        from auv_sim.actuators import ActuatorLimits
        mode = 'underactuated' if 'X_max' in change else 'full'
        with pytest.raises(VehicleError, match=needle):
            vehicle_mod.check_vehicle(bad, ActuatorLimits.for_mode(mode, bad))
    # Y_max = 0 is fine where Y is not actuated
    import auv_sim.vehicle as vehicle_mod
    from auv_sim.actuators import ActuatorLimits
    bad = p.replace(Y_max=0.0)
    vehicle_mod.check_vehicle(bad, ActuatorLimits.for_mode('underactuated', bad))
    assert load_vehicle().model.M[0, 0] > 0


# -- item 10: tracebacks of other flags ---------------------------------------------------------------------------

def test_an_empty_output_path_is_bad_input_for_every_command(tmp_path):
    tau = tmp_path / 'tau.csv'
    tau.write_text('t,X,Y,Z,K,M,N\n0,0,0,0,0,0,0\n')
    cmds = [[f'{BIN}/auv-simulate', '--tau', str(tau), '--duration', '1', '--out', ''],
            [f'{BIN}/auv-plan', '--goal-xyz', '5', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--out', ''],
            [f'{BIN}/auv-mission', '--batch', '--scenario', 'calm', '--duration', '1', '--out', ''],
            [f'{BIN}/auv-mission', '--scenario', 'calm', '--duration', '1', '--out', ''],
            [f'{BIN}/auv-campaign', os.path.join(REPO, 'campaigns', 'paper-seeds.yaml'), '--out', '']]
    for cmd in cmds:
        r = run(cmd, 60, cwd=str(tmp_path))
        assert r.returncode == 2, (cmd, r.stderr)
        _short_one_line(r, '--out')
        assert 'empty path' in r.stderr
    assert sorted(os.listdir(tmp_path)) == ['tau.csv']          # nothing written into the current folder


@pytest.mark.parametrize('topic,needle', [('bad topic!!', 'Invalid topic name'), ('', 'must not be empty')])
def test_a_bad_clock_topic_is_one_line(tmp_path, topic, needle):
    from test_bag_io import WRENCH, wrench

    from auv_msgs_py.bag_write import BagRecorder
    with BagRecorder(tmp_path / 'b') as rec:
        rec.add_topic(*WRENCH)
        rec.write(WRENCH[0], wrench(1_000_000_000, [1, 0, 0, 0, 0, 0]), 1_000_000_000)
    r = run([PY, '-m', 'auv_bringup.bag_cli', 'play', str(tmp_path / 'b'), '--clock', '--clock-topic', topic], 60)
    assert r.returncode == 2, r.stderr
    _short_one_line(r, needle)


# -- item 15: the smaller ones --------------------------------------------------------------------------------

def _mission_bag(tmp_path):
    from auv_bringup.mission import run_mission
    out = tmp_path / 'm'
    run_mission('calm', out, duration=1.0, progress=False, figures=False)
    return out / 'bag'


def test_replay_and_plot_leave_no_scratch_files_and_check_epoch_and_namespace(tmp_path):
    bag = _mission_bag(tmp_path)
    scratch = tmp_path / 'tmp'
    scratch.mkdir()
    env = dict(os.environ, TMPDIR=str(scratch))
    for cmd in (['replay-controller', str(bag), '--check'], ['plot', str(bag), '--out', str(tmp_path / 'fig')]):
        r = run([PY, '-m', 'auv_bringup.bag_cli', *cmd], 120, env=env)
        assert r.returncode == 0, r.stderr
        assert os.listdir(scratch) == [], (cmd, os.listdir(scratch))      # was /tmp/auv_bag_params_* per call
    for flags, needle in ((['--epoch-ns', str(10 ** 23)], '--epoch-ns'), (['--namespace', '/nope'], 'nope/odom')):
        r = run([PY, '-m', 'auv_bringup.bag_cli', 'replay-controller', str(bag), *flags], 120)
        assert r.returncode == 2, (flags, r.stderr)
        assert needle in r.stderr and len(one_line(r.stderr)) == 1, r.stderr


def test_a_pace_that_freezes_the_sim_is_refused():
    from auv_msgs_py.params import ParameterError, validate_value
    from auv_sim.node import MIN_REAL_TIME_FACTOR, PARAMS
    spec = next(s for s in PARAMS if s.name == 'real_time_factor')
    for bad in (1e-300, 1e-6):
        with pytest.raises(ParameterError, match='real_time_factor'):
            validate_value(spec, bad)
    for good in (0.0, MIN_REAL_TIME_FACTOR, 2.0):
        assert validate_value(spec, good) == good
    r = run([f'{BIN}/auv-mission', '--scenario', 'calm', '--real-time-factor', '1e-300', '--out', '/nonexistent/x'],
            60)
    assert r.returncode == 2 and '--real-time-factor' in r.stderr, r.stderr


def test_a_node_whose_disk_fills_stops_with_one_line(tmp_path):
    """``--processes --no-bag`` on a full disk: the sim's history spill fails in a callback (EFBIG under
    RLIMIT_FSIZE): one line in its log, exit 1, and the runner names it; no traceback anywhere."""
    import subprocess

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))
    out = tmp_path / 'm'
    r = subprocess.run(['timeout', '-k', '5', '150', PY, '-m', 'auv_bringup.mission', '--processes', '--no-bag',
                        '--scenario', 'calm', '--duration', '40', '--no-progress', '--no-figures', '--out', str(out)],
                       capture_output=True, text=True, timeout=170, preexec_fn=limited)
    assert r.returncode == 1, r.stderr
    lines = [ln for ln in one_line(r.stderr) if ln.startswith('auv-mission:') and 'ROS domain' not in ln]
    assert len(lines) == 1 and 'exited with status 1' in lines[0], r.stderr
    logs = ''.join(open(out / 'logs' / f'{n}.log').read() for n in ('sim_node', 'controller_node', 'planner_node'))
    assert 'Traceback' not in logs and 'Traceback' not in r.stderr, logs[-3000:]
    assert 'File too large; stopping' in logs, logs[-3000:]
    assert (out / 'INCOMPLETE').is_file() and not (out / 'summary.json').exists()
