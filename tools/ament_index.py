"""Register the editable packages in the venv's ament index, so the venv serves ``ros2 run`` and ``ros2 launch``.

    python tools/ament_index.py VENV PKG [PKG ...]

``pip install -e`` gives working console scripts in ``VENV/bin`` but no ament index entry
(docs/TOOLCHAIN.md).  What ``ros2 run PKG EXE`` and ``get_package_share_directory`` look for, with
``VENV`` on ``AMENT_PREFIX_PATH`` (the Makefile exports it), is made here as colcon's
``--symlink-install`` would: ``share/ament_index/resource_index/packages/PKG``,
``share/PKG/{package.xml,config/...,launch/...,rviz/...}`` as links to the source files, and ``lib/PKG/EXE`` as a link
to ``bin/EXE`` for each ``console_scripts`` entry of ``src/PKG/setup.py``.  Run by ``make venv``;
idempotent.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def console_scripts(setup_py: Path) -> list[str]:
    tree = ast.parse(setup_py.read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup':
            for kw in node.keywords:
                if kw.arg == 'entry_points':
                    entries = ast.literal_eval(kw.value).get('console_scripts', [])
                    return [e.split('=')[0].strip() for e in entries]
    return []


def _link(link: Path, target: Path) -> None:
    if link.is_symlink() or link.is_file():
        link.unlink()
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(target)


def register(venv: Path, pkg: str) -> None:
    src = REPO / 'src' / pkg
    marker = venv / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text('')
    share = venv / 'share' / pkg
    _link(share / 'package.xml', src / 'package.xml')
    for name in ('config', 'launch', 'rviz'):
        if (share / name).is_symlink():
            (share / name).unlink()            # a folder link: ros2 launch's search does not follow it
        for f in sorted((src / name).rglob('*')) if (src / name).is_dir() else []:
            if f.is_file() and '__pycache__' not in f.parts:
                _link(share / f.relative_to(src), f)
    lib = venv / 'lib' / pkg
    for exe in console_scripts(src / 'setup.py'):
        script = venv / 'bin' / exe
        if not script.is_file():
            raise SystemExit(f'ament_index.py: {script} is missing (install {pkg} first)')
        _link(lib / exe, script)


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    venv = Path(argv[0]).resolve()
    for pkg in argv[1:]:
        register(venv, pkg)
    return 0


if __name__ == '__main__':
    raise SystemExit(main(sys.argv[1:]))
