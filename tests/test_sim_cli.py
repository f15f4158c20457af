"""auv-simulate: flags, CSV columns, piecewise-constant input, one-line errors with exit status 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_sim.actuators import ActuatorLimits
from auv_sim.cli import STATE_COLUMNS, main
from auv_sim.disturbances import DisturbanceConfig, Disturbances
from auv_sim.plant import Plant
from auv_sim.remus100 import Remus100


def _write(path, text):
    path.write_text(text)
    return str(path)


def _read(path):
    with open(path) as fh:
        header = fh.readline().strip().split(',')
    return header, np.loadtxt(path, delimiter=',', skiprows=1)


def test_run_matches_the_plant_bit_for_bit(tmp_path, capsys):
    tau = _write(tmp_path / 'tau.csv', 't,X,Y,Z,K,M,N\n0,3.86,0,0,0,0,0\n0.5,7,0,0,0,1,-0.5\n')
    out = tmp_path / 'states.csv'
    rc = main(['--tau', tau, '--duration', '1', '--dt', '0.01', '--disturbance', 'paper', '--seed', '4',
               '--init-xyz', '1', '2', '3', '--init-rpy-deg', '10', '-5', '90', '--init-nu', '1', '0', '0', '0', '0',
               '0', '--out', str(out)])
    assert rc == 0
    assert 'saturation over 1.00 s: none' in capsys.readouterr().err
    header, data = _read(out)
    assert tuple(header) == STATE_COLUMNS
    assert data.shape == (101, 20)
    assert np.allclose(data[:, 0], np.arange(101) * 0.01, atol=1e-12)
    # The same run by hand: the command switches at t = 0.5 s.
    g0 = se3.make_pose(se3.rpy_to_rotmat(np.radians([10.0, -5.0, 90.0])), np.array([1.0, 2.0, 3.0]))
    model = Remus100()
    plant = Plant(model, ActuatorLimits.for_mode('underactuated', model.params),
                  Disturbances(DisturbanceConfig.preset('paper'), seed=4, dt=0.01), dt=0.01, g0=g0,
                  nu0=[1, 0, 0, 0, 0, 0])
    for n in range(100):
        assert np.array_equal(data[n, 1:4], plant.g[:3, 3])
        assert np.array_equal(data[n, 8:14], plant.nu)
        r = plant.step([3.86, 0, 0, 0, 0, 0] if n < 50 else [7, 0, 0, 0, 1, -0.5])
        assert np.array_equal(data[n, 14:20], r.d)
    assert np.array_equal(data[100, 1:4], plant.g[:3, 3])
    q = data[:, 4:8]
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.allclose(se3.quat_to_rotmat(q[100]), plant.g[:3, :3], atol=1e-12)


def test_defaults_rest_at_origin_and_saturation_report(tmp_path, capsys):
    tau = _write(tmp_path / 'tau.csv', 'N,M,K,Z,Y,X,t\n0,0,0,0,3,10,0\n')   # any column order
    out = tmp_path / 's.csv'
    assert main(['--tau', tau, '--duration', '0.5', '--out', str(out)]) == 0
    err = capsys.readouterr().err
    assert 'X 0.50 s' in err and 'unactuated' in err
    _, data = _read(out)
    assert data[0, 1:].tolist() == [0, 0, 0, 0, 0, 0, 1] + [0] * 12
    assert np.all(data[:, 14:] == 0.0)                     # --disturbance none by default
    assert data[-1, 8] > 0.0                                # thrust applied (saturated at 7 N)
    assert np.all(data[:, 9] == 0.0)                        # Y dropped in underactuated mode
    out2 = tmp_path / 's2.csv'
    assert main(['--tau', tau, '--duration', '0.5', '--actuation', 'full', '--out', str(out2)]) == 0
    _, full = _read(out2)
    assert full[-1, 9] > 0.0                                # Y applied in full mode


@pytest.mark.parametrize('text, message', [
    ('t,X,Y,Z,K,M\n0,1,2,3,4,5\n', "missing column 'N'"),
    ('t,X,Y,Z,K,M,N,W\n0,1,2,3,4,5,6,7\n', "unknown column 'W'"),
    ('t,X,Y,Z,K,M,N\n0,1,2,3,4,5,6\n1,1,2,nan,4,5,6\n', "row 2, column 'Z': not finite"),
    ('t,X,Y,Z,K,M,N\n0,1,2,3,4,5,6\n1,1,2,3,4,abc,6\n', "row 2, column 'M': not a number"),
    ('t,X,Y,Z,K,M,N\n0,1,2,3,4,5,6\n2,1,2,3,4,5,6\n1,1,2,3,4,5,6\n', "row 3, column 't': time decreases"),
    ('t,X,Y,Z,K,M,N\n0,1,2,3,4,5\n', 'row 1: 6 fields'),
    ('t,X,Y,Z,K,M,N\n', 'no data rows'),
    ('', 'empty file'),
])
def test_bad_tau_files(tmp_path, capsys, text, message):
    tau = _write(tmp_path / 'tau.csv', text)
    assert main(['--tau', tau, '--duration', '1', '--out', str(tmp_path / 'o.csv')]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.startswith('auv-simulate: error:') and '\n' not in err


def test_bad_flags_and_files(tmp_path, capsys):
    tau = _write(tmp_path / 'tau.csv', 't,X,Y,Z,K,M,N\n0,1,0,0,0,0,0\n')
    out = str(tmp_path / 'o.csv')
    bad_params = _write(tmp_path / 'p.yaml', 'parameters: {W: {value: 1}}\n')
    bad_dist = _write(tmp_path / 'd.yaml', 'disturbances: {random: {amplitude: [8, 8]}}\n')
    cases = [(['--duration', '0'], '--duration must be > 0'),
             (['--duration', '1', '--dt', '-0.1'], '--dt must be > 0'),
             (['--duration', '1', '--params', bad_params], "missing parameter 'B'"),
             (['--duration', '1', '--disturbance', bad_dist], 'random.amplitude must be a list of 6'),
             (['--duration', '1', '--disturbance', str(tmp_path / 'none.yaml')], 'cannot read'),
             (['--duration', '1', '--seed', '-3'], '--seed must be >= 0'),
             (['--duration', 'nan'], '--duration must be finite, got nan'),
             (['--duration', '1e9', '--dt', '1e-4'], 'too many steps'),
             (['--duration', '1', '--dt', '1e-300'], '--dt must lie in'),
             (['--duration', '1', '--dt', '1e6'], '--dt must lie in'),
             (['--duration', '1', '--init-nu', '0', '0', '0', '0', '0', 'inf'], '--init-nu must be finite, got inf')]
    for extra, message in cases:
        assert main(['--tau', tau, '--out', out] + extra) == 2, extra
        err = capsys.readouterr().err.strip()
        assert message in err and '\n' not in err, (extra, err)
    with pytest.raises(SystemExit) as exc:
        main(['--tau', tau, '--out', out, '--duration', '1', '--actuation', 'half'])
    assert exc.value.code == 2


def test_console_script_exit_status(tmp_path):
    tau = _write(tmp_path / 'tau.csv', 't,X,Y,Z,K,M\n0,1,2,3,4,5\n')
    proc = subprocess.run([sys.executable, '-m', 'auv_sim.cli', '--tau', tau, '--duration', '1', '--out',
                           str(tmp_path / 'o.csv')], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count('\n') == 0 and "missing column 'N'" in proc.stderr


def test_spreadsheet_csv_with_bom_and_crlf_reads_like_plain(tmp_path):
    # Spreadsheets save UTF-8 CSV with a byte-order mark and CRLF line ends.
    plain = _write(tmp_path / 'plain.csv', 't,X,Y,Z,K,M,N\n0,3.86,0,0,0,0.5,0\n2,0,0,0,0,0,0\n')
    sheet = tmp_path / 'sheet.csv'
    sheet.write_bytes(b'\xef\xbb\xbft,X,Y,Z,K,M,N\r\n0,3.86,0,0,0,0.5,0\r\n2,0,0,0,0,0,0\r\n')
    a, b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    assert main(['--tau', plain, '--duration', '3', '--out', str(a)]) == 0
    assert main(['--tau', str(sheet), '--duration', '3', '--out', str(b)]) == 0
    assert a.read_text() == b.read_text()
    binary = tmp_path / 'binary.csv'
    binary.write_bytes(b't,X\xff\xfe\x00')
    assert main(['--tau', str(binary), '--duration', '3', '--out', str(b)]) == 2
    for flag in ('--params', '--disturbance'):     # the YAML files too
        assert main(['--tau', plain, '--duration', '3', '--out', str(b), flag, str(binary)]) == 2
