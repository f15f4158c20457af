"""Where a package's shipped data (``config/*.yaml``, scenarios) lives at run time.

In a source checkout or an editable install the files sit next to the Python package
(``src/<pkg>/config``); after ``colcon build`` they are installed to ``share/<pkg>/config``
and found through the ament index.  Every package looks its data up here, never by a
hard-coded path.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from auv_msgs_py.inputs import excerpt

__all__ = ['config_dir', 'config_file']


def config_dir(package: str) -> Path:
    """The ``config`` folder of ``package`` (source tree first, then the ament share folder)."""
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.origin is not None:
        src = Path(spec.origin).resolve().parent.parent / 'config'
        if src.is_dir():
            return src
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            share = Path(prefix) / 'share' / package / 'config'
            if share.is_dir():
                return share
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory(package)) / 'config'
        if share.is_dir():
            return share
    except Exception:  # noqa: BLE001 - ament index absent or package not registered
        pass
    raise FileNotFoundError(f'no config folder found for package {excerpt(package)}')


def config_file(package: str, name: str) -> Path:
    """Path of ``config/<name>`` shipped by ``package``; a clear error when it is missing."""
    path = config_dir(package) / name
    if not path.is_file():
        raise FileNotFoundError(f'{package}: config file {excerpt(name)} not found in {path.parent}')
    return path
