"""colcon builds the five ament_python packages, and ``ros2 run`` would find every executable.

``colcon build`` runs into a temporary folder (nothing is written to the source tree's build/,
install/ or log/), then the test checks what ``ros2 run PKG EXE`` relies on (TOOLCHAIN.md):
the package type ``ros.ament_python`` (a package.xml that does not parse makes colcon fall back
to plain Python silently), the ament index entry, ``share/<pkg>/package.xml``, the installed
``config/*.yaml``, and each ``console_scripts`` entry of each ``setup.py`` as an executable in
``install/<pkg>/lib/<pkg>/``.  The entry points are read from the setup.py files, not listed here.
"""

from __future__ import annotations

import ast
import configparser
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'src'
PACKAGES = ('auv_msgs_py', 'auv_sim', 'auv_planner', 'auv_controller', 'auv_bringup')
VENV_BIN = Path(sys.executable).parent
COLCON = VENV_BIN / 'colcon'

def _env() -> dict[str, str]:
    env = dict(os.environ)
    venv = str(VENV_BIN.parent)
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([venv] + [p for p in prefixes if p != venv])
    env['PATH'] = os.pathsep.join([str(VENV_BIN), env.get('PATH', '')])
    env.pop('COLCON_PREFIX_PATH', None)
    return env


def _colcon(args: list[str], cwd: Path, log_base: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    cmd = [str(COLCON), '--log-base', str(log_base), *args]
    return subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout)


def console_scripts(setup_py: Path) -> list[str]:
    """Executable names of the ``console_scripts`` entry points declared in a ``setup.py``."""
    tree = ast.parse(setup_py.read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup':
            for kw in node.keywords:
                if kw.arg == 'entry_points':
                    entry_points = ast.literal_eval(kw.value)
                    return [e.split('=')[0].strip() for e in entry_points.get('console_scripts', [])]
    return []


@pytest.fixture(scope='module')
def built(tmp_path_factory):
    if not COLCON.exists():
        pytest.fail(f'colcon is not installed in the venv ({COLCON}); it is pinned in requirements.lock')
    tmp = tmp_path_factory.mktemp('colcon')
    proc = _colcon(['build', '--base-paths', str(SRC), '--build-base', str(tmp / 'build'),
                    '--install-base', str(tmp / 'install'), '--executor', 'sequential'],
                   cwd=tmp, log_base=tmp / 'log')
    assert proc.returncode == 0, f'colcon build failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}'
    return tmp


def test_src_holds_exactly_the_five_packages():
    found = sorted(p.parent.name for p in SRC.glob('*/package.xml'))
    assert found == sorted(PACKAGES)


def _colcon_types(tmp: Path) -> dict[str, str]:
    proc = _colcon(['list', '--base-paths', str(SRC)], cwd=tmp, log_base=tmp / 'log')
    assert proc.returncode == 0, proc.stderr
    types = {}
    for line in proc.stdout.splitlines():
        name, _path, kind = line.split('\t')
        types[name] = kind.strip('()')
    return types


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_parses(pkg):
    from catkin_pkg.package import parse_package
    manifest = parse_package(str(SRC / pkg))        # raises with the line and column of bad XML
    assert manifest.name == pkg
    assert manifest.package_format == 3
    assert manifest.get_build_type() == 'ament_python'
    assert all('@' in m.email for m in manifest.maintainers)


@pytest.mark.parametrize('pkg', PACKAGES)
def test_colcon_sees_an_ament_python_package(built, pkg):
    assert _colcon_types(built).get(pkg) == 'ros.ament_python'
    proc = _colcon(['info', '--base-paths', str(SRC), '--packages-select', pkg], cwd=built, log_base=built / 'log')
    assert proc.returncode == 0, proc.stderr
    assert 'type: ros.ament_python' in proc.stdout


@pytest.mark.parametrize('pkg', PACKAGES)
def test_setup_cfg_installs_scripts_where_ros2_run_looks(pkg):
    cfg = configparser.ConfigParser()
    cfg.read(SRC / pkg / 'setup.cfg')
    assert cfg.get('develop', 'script_dir') == f'$base/lib/{pkg}'
    assert cfg.get('install', 'install_scripts') == f'$base/lib/{pkg}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_install_layout(built, pkg):
    prefix = built / 'install' / pkg
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg).is_file()
    assert (prefix / 'share' / pkg / 'package.xml').is_file()
    shipped = [f for pattern in ('config/*.yaml', 'config/scenarios/*.yaml', 'launch/*.launch.py', 'rviz/*.rviz')
               for f in sorted((SRC / pkg).glob(pattern))]
    for data_file in shipped:
        rel = data_file.relative_to(SRC / pkg)
        installed = prefix / 'share' / pkg / rel
        assert installed.is_file(), f'{rel} not installed to share/{pkg}/{rel.parent}'
        assert installed.read_bytes() == data_file.read_bytes()
    if pkg == 'auv_bringup':
        assert any(f.name == 'mission.launch.py' for f in shipped) and any('scenarios' in str(f) for f in shipped)
        assert any(f.name == 'mission.rviz' for f in shipped)
    site = list(prefix.glob(f'lib/python3*/site-packages/{pkg}/__init__.py'))
    assert site, f'the {pkg} Python package is not installed under {prefix}/lib'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_console_scripts_land_in_lib_pkg(built, pkg):
    lib = built / 'install' / pkg / 'lib' / pkg
    declared = console_scripts(SRC / pkg / 'setup.py')
    for exe in declared:
        path = lib / exe
        assert path.is_file(), f'{pkg}: console script {exe!r} is not in {lib}'
        assert os.access(path, os.X_OK), f'{path} is not executable'
        shebang = path.read_text(encoding='utf-8').splitlines()[0]
        assert shebang.startswith('#!') and Path(shebang[2:].split()[0]).exists(), shebang
    # Nothing installed there that setup.py does not declare (a stale or misnamed entry point).
    installed = sorted(p.name for p in lib.iterdir()) if lib.is_dir() else []
    assert installed == sorted(declared)


def test_console_scripts_parser_reads_the_declared_entries(tmp_path):
    # The parser on a known file, so an empty list above cannot hide a parsing failure.
    setup_py = tmp_path / 'setup.py'
    setup_py.write_text("from setuptools import setup\n"
                        "setup(name='x', entry_points={'console_scripts': ['a-b = x.y:main', 'c=x.z:run'],\n"
                        "                              'other': ['d = x:e']})\n", encoding='utf-8')
    assert console_scripts(setup_py) == ['a-b', 'c']
    total = sum(len(console_scripts(SRC / p / 'setup.py')) for p in PACKAGES)
    assert total >= 1, 'no console_scripts declared in any package'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_console_scripts_are_on_the_venv_path(pkg):
    """The README's commands (auv-plan, auv-mission, ..., the nodes) are in the venv's bin/: the
    Makefile's editable install must not follow setup.cfg's ament script_dir into lib/<pkg>/."""
    for name in console_scripts(SRC / pkg / 'setup.py'):
        script = VENV_BIN / name
        assert script.is_file() and os.access(script, os.X_OK), f'{script} is missing'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_the_venv_serves_ros2_run(pkg, monkeypatch):
    """``make venv`` registers each editable package in the venv's ament index (tools/ament_index.py):
    ``ros2 run PKG EXE`` finds ``<prefix>/lib/PKG/EXE`` through the index, ``ros2 launch`` the share folder."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    venv = VENV_BIN.parent
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(venv))
    assert Path(get_package_prefix(pkg)) == venv
    share = Path(get_package_share_directory(pkg))
    assert (share / 'package.xml').resolve() == (SRC / pkg / 'package.xml').resolve()
    for exe in console_scripts(SRC / pkg / 'setup.py'):
        path = venv / 'lib' / pkg / exe
        assert path.is_file() and os.access(path, os.X_OK), f'{path} is missing: run make venv'
    if pkg == 'auv_bringup':
        assert (share / 'launch' / 'mission.launch.py').is_file() and (share / 'config' / 'mission.yaml').is_file()
        assert (share / 'rviz' / 'mission.rviz').is_file()
