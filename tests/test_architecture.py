"""The layer rule and the package manifests, checked on the source (docs/ARCHITECTURE.md).

* No import runs up a layer: ``auv_msgs_py`` (1) -> ``auv_sim`` (2) -> ``auv_planner`` (3) ->
  ``auv_controller`` (4) -> ``auv_bringup`` (5); a module imports only from its own layer or below.
  Every ``import`` of every module under ``src/<pkg>/`` is read (also those inside functions, and the
  launch files), and no private name (``_x``) of another package is imported or used.
* Each ``package.xml`` declares exactly what its package imports: the rosdep key of every import
  that is neither the standard library nor the package itself (a missing one fails, and so does one
  declared but never imported).

Both checks are also run on small made-up sources, so that a check that cannot fail would show.
"""

from __future__ import annotations

import ast
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'src'
LAYERS = {'auv_msgs_py': 1, 'auv_sim': 2, 'auv_planner': 3, 'auv_controller': 4, 'auv_bringup': 5}

# Python import name -> rosdep key, for what is neither a ROS package (import name = package name,
# found in the ament index) nor one of ours.  The -pip keys are defined in rosdep/auv_se3.yaml.
# -pip keys that rosdistro's rosdep/python.yaml defines itself (python3-rosbags-pip: ros/rosdistro#37795, 2023)
ROSDISTRO_PIP_KEYS = {'python3-rosbags-pip'}
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'rosbags': 'python3-rosbags-pip', 'mcap': 'python3-mcap-pip',
               'numba': 'python3-numba-pip', 'distributed': 'python3-distributed-pip', 'pyarrow': 'python3-pyarrow-pip',
               'casadi': 'python3-casadi-pip'}
# ROS 2 packages imported by the launch file that have no wheel here (TOOLCHAIN.md): launch, launch_ros.
ROS_WITHOUT_WHEEL = {'launch', 'launch_ros'}
DEPEND_TAGS = ('depend', 'build_depend', 'build_export_depend', 'exec_depend', 'test_depend', 'buildtool_depend',
               'run_depend')


def package_sources(pkg: str) -> list[Path]:
    """The package's modules and launch files (``setup.py`` is build tooling, not the package)."""
    root = SRC / pkg
    return sorted(p for p in root.rglob('*.py') if p.name != 'setup.py' and 'build' not in p.parts)


def imports(source: str) -> list[tuple[str, list[str], int]]:
    """``(module, imported names, line)`` of every absolute import in ``source``; relative ones are the
    importer's own package and are left out."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.extend((a.name, [], node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.module, [a.name for a in node.names], node.lineno))
    return out


def layer_violations(pkg: str, source: str, where: str = '<source>') -> list[str]:
    """Upward imports and cross-package private names in one module of ``pkg``."""
    problems = []
    mine = LAYERS[pkg]
    foreign_names = set()
    for module, names, line in imports(source):
        top = module.split('.')[0]
        if top not in LAYERS or top == pkg:
            continue
        if LAYERS[top] > mine:
            problems.append(f'{where}:{line}: {pkg} (layer {mine}) imports {module} (layer {LAYERS[top]})')
        private = [part for part in module.split('.')[1:] + names if part.startswith('_') and not part.startswith('__')]
        if private:
            problems.append(f'{where}:{line}: imports the private {", ".join(private)} of {top}')
        foreign_names.update(names)
    for node in ast.walk(ast.parse(source)):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in foreign_names
                and node.attr.startswith('_') and not node.attr.startswith('__')):
            problems.append(f'{where}:{node.lineno}: uses the private {node.value.id}.{node.attr} of another package')
    return problems


def test_no_import_runs_up_a_layer_and_no_private_name_crosses_a_package():
    assert sorted(p.parent.name for p in SRC.glob('*/package.xml')) == sorted(LAYERS)
    problems, checked = [], 0
    for pkg in LAYERS:
        for path in package_sources(pkg):
            problems += layer_violations(pkg, path.read_text(encoding='utf-8'), str(path.relative_to(REPO)))
            checked += 1
    assert checked > 40 and any('launch' in str(p) for p in package_sources('auv_bringup'))
    assert problems == [], '\n'.join(problems)


@pytest.mark.parametrize('pkg,source,needle', [
    ('auv_msgs_py', 'def f():\n    from auv_controller.node import ControllerNode\n', 'imports auv_controller.node'),
    ('auv_planner', 'import auv_bringup.graph\n', 'layer 5'),
    ('auv_bringup', 'from auv_controller.node import _PlanOnCoreClock\n', 'private _PlanOnCoreClock'),
    ('auv_bringup', 'from auv_controller.node import ControllerNode\nm = ControllerNode._make_model({})\n',
     'private ControllerNode._make_model'),
])
def test_the_layer_check_catches(pkg, source, needle):
    assert any(needle in p for p in layer_violations(pkg, source))


def test_the_layer_check_allows_downward_and_own_imports():
    assert layer_violations('auv_controller', 'from auv_planner.reference import SampledReference\n'
                            'from .core import ControllerCore\nimport auv_controller.settings\n') == []


# ------------------------------------------------------------------------------------------------
# package.xml against the imports

def _ament_packages() -> set[str]:
    found = set()
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(str(Path(sys.executable).parent.parent))          # the venv: the wheels' index
    for prefix in prefixes:
        index = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
        if index.is_dir():
            found.update(p.name for p in index.iterdir())
    return found


AMENT = _ament_packages()


def rosdep_key(name: str) -> str | None:
    """The rosdep key of a top-level import name; None for the standard library."""
    if name in sys.stdlib_module_names:
        return None
    if name in LAYERS or name in ROS_WITHOUT_WHEEL or name in AMENT:
        return name
    if name in ROSDEP_KEYS:
        return ROSDEP_KEYS[name]
    raise AssertionError(f'import {name!r}: no rosdep key known; add it to ROSDEP_KEYS (and rosdep/auv_se3.yaml '
                         'if it comes from PyPI)')


def required_keys(pkg: str, sources: list[str]) -> set[str]:
    keys = set()
    for source in sources:
        for module, _, _ in imports(source):
            key = rosdep_key(module.split('.')[0])
            if key is not None and key != pkg:
                keys.add(key)
    return keys


def declared_keys(package_xml: str) -> set[str]:
    root = ET.fromstring(package_xml)
    return {e.text.strip() for tag in DEPEND_TAGS for e in root.iter(tag)}


def manifest_differences(pkg: str, sources: list[str], package_xml: str) -> list[str]:
    need, have = required_keys(pkg, sources), declared_keys(package_xml)
    return ([f'{pkg}: imports need {k} but package.xml does not declare it' for k in sorted(need - have)]
            + [f'{pkg}: package.xml declares {k} but nothing imports it' for k in sorted(have - need)])


@pytest.mark.parametrize('pkg', list(LAYERS))
def test_package_xml_declares_exactly_what_the_package_imports(pkg):
    assert 'rclpy' in AMENT and 'geometry_msgs' in AMENT, 'the ament index of the venv is not found'
    sources = [p.read_text(encoding='utf-8') for p in package_sources(pkg)]
    problems = manifest_differences(pkg, sources, (SRC / pkg / 'package.xml').read_text(encoding='utf-8'))
    assert problems == [], '\n'.join(problems)


def test_the_manifest_check_catches_a_missing_and_an_unused_dependency():
    xml = ('<package format="3"><name>auv_sim</name><exec_depend>auv_msgs_py</exec_depend>'
           '<exec_depend>python3-numpy</exec_depend><exec_depend>python3-scipy</exec_depend></package>')
    src = ['import numpy as np\nfrom auv_msgs_py import se3\n', 'def f():\n    import yaml\n']
    problems = manifest_differences('auv_sim', src, xml)
    assert problems == ['auv_sim: imports need python3-yaml but package.xml does not declare it',
                        'auv_sim: package.xml declares python3-scipy but nothing imports it']
    with pytest.raises(AssertionError, match='no rosdep key'):
        required_keys('auv_sim', ['import torch\n'])


def test_pip_keys_are_defined_in_the_projects_rosdep_file():
    defined = yaml.safe_load((REPO / 'rosdep' / 'auv_se3.yaml').read_text())
    lock = {line.split('==')[0].strip().lower() for line in (REPO / 'requirements.lock').read_text().splitlines()
            if '==' in line and not line.startswith('#')}
    for key in ROSDEP_KEYS.values():
        if key.endswith('-pip') and key not in ROSDISTRO_PIP_KEYS:
            packages = defined[key]['ubuntu']['pip']['packages']
            assert packages == defined[key]['debian']['pip']['packages'], key
            assert all(p.lower() in lock for p in packages), (key, packages)
    assert set(defined) == {k for k in ROSDEP_KEYS.values() if k.endswith('-pip')} - ROSDISTRO_PIP_KEYS
    text = (REPO / 'rosdep' / 'auv_se3.yaml').read_text()
    for key in ROSDISTRO_PIP_KEYS:                      # said where they come from, not redefined
        assert key in text and key not in defined, key
    assert 'unpinned' in text and 'requirements.lock' in text


def test_the_readme_names_the_project_rosdep_keys():
    readme = (REPO / 'docs' / 'ROS_INSTALL.md').read_text()       # the README's ROS walk-through (issue 20)
    line = next(ln for ln in readme.splitlines() if ln.startswith('rosdep install'))
    for key in yaml.safe_load((REPO / 'rosdep' / 'auv_se3.yaml').read_text()):
        assert key.split('-')[1] in line, (key, line)            # mcap, numba, distributed, pyarrow, casadi
    assert 'unpinned' in line


# ------------------------------------------------------------------------------------------------
# The design notes the code cites live in the repository

def _cited_files() -> list[Path]:
    roots = [SRC, REPO / 'docs', REPO / 'tools', REPO / 'benchmarks', REPO / 'scenarios', REPO / 'rosdep']
    suffixes = ('.py', '.md', '.yaml', '.txt')
    files = [p for root in roots for p in root.rglob('*') if p.is_file() and p.suffix in suffixes]
    files += [REPO / n for n in ('README.md', 'Makefile', 'pyproject.toml', 'requirements.lock')]
    return [p for p in files if 'build' not in p.relative_to(REPO).parts]


def test_code_and_readmes_cite_the_design_notes_in_docs():
    import re
    outside = re.compile('|'.join(re.escape(s) for s in ('shared/' + 'design', '../' + 'shared', 'seed/' + 'paper',
                                                          '/work/' + 'shared')))
    cited = re.compile(r'docs/([A-Z0-9_]+\.md)')
    problems = []
    for path in _cited_files():
        text = path.read_text(encoding='utf-8', errors='replace')
        for m in outside.finditer(text):
            problems.append(f'{path.relative_to(REPO)}: cites {m.group(0)!r} outside the repository')
        for m in cited.finditer(text):
            if not (REPO / 'docs' / m.group(1)).is_file():
                problems.append(f'{path.relative_to(REPO)}: cites docs/{m.group(1)}, which does not exist')
    assert problems == [], '\n'.join(problems)
    assert {'ARCHITECTURE.md', 'CONVENTIONS.md', 'MATH.md', 'REMUS100.md', 'TOOLCHAIN.md'} <= {
        p.name for p in (REPO / 'docs').glob('*.md')}


# -- modules cut by concern: no import circle, no oversized file (issue 20) ------------------------------------

MAX_MODULE_LINES = 700


def module_name(path: Path) -> str:
    """``auv_sim.plant`` for ``src/auv_sim/auv_sim/plant.py`` (``auv_sim`` for its ``__init__``)."""
    parts = list(path.relative_to(SRC).with_suffix('').parts[1:])
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def module_imports(module: str, source: str, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``source`` (of ``module``) imports anywhere, also inside functions;
    ``from pkg import name`` counts as importing ``pkg.name`` when that is a module."""
    out = set()
    package = module if module in {m.split('.')[0] for m in known} and '.' not in module else module.rsplit('.', 1)[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            targets = [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - (node.level - 1)]
                name = '.'.join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ''
            targets = [(name, [a.name for a in node.names])]
        else:
            continue
        for name, names in targets:
            for sub in names:
                if f'{name}.{sub}' in known:
                    out.add(f'{name}.{sub}')
            if name in known:
                out.add(name)
    out.discard(module)
    return out


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles of a module graph (one per strongly connected set of more than one module)."""
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on.discard(w)
                scc.append(w)
                if w == v:
                    break
            if len(scc) > 1:
                cycles.append(sorted(scc))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def source_graph() -> dict[str, set[str]]:
    files = {module_name(p): p for pkg in LAYERS for p in package_sources(pkg) if 'launch' not in p.parts}
    known = set(files)
    return {m: module_imports(m, p.read_text(), known) for m, p in files.items()}


def test_no_import_circle_even_inside_functions():
    cycles = import_cycles(source_graph())
    assert not cycles, 'import circles: ' + '; '.join(' <-> '.join(c) for c in cycles)


def test_the_cycle_check_catches_a_circle_hidden_in_a_function():
    known = {'p.a', 'p.b', 'p.c', 'p'}
    graph = {'p.a': module_imports('p.a', 'from .b import x\n', known),
             'p.b': module_imports('p.b', 'def f():\n    from p.c import y\n', known),
             'p.c': module_imports('p.c', 'def g():\n    from . import a\n', known),
             'p': set()}
    assert import_cycles(graph) == [['p.a', 'p.b', 'p.c']]
    graph['p.c'] = set()
    assert import_cycles(graph) == []


def test_no_module_over_the_size_limit():
    long = [f'{p.relative_to(REPO)}: {n} lines' for pkg in LAYERS for p in package_sources(pkg)
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]
    assert not long, f'over {MAX_MODULE_LINES} lines (cut by concern): ' + ', '.join(long)
