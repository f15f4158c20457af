"""The README's ROS 2 facts against the code (issue 21, item 8: each of these was wrong once), in
docs/ROS_INSTALL.md since the README's ROS walk-through moved there (issue 20).

* the ``ros2 run`` recorder command stamps the bag in sim time, as the launched recorder does (the node's
  own default is wall time);
* the vehicle in ``planner/markers`` is an arrow (it was called a "hull");
* after ``source install/setup.bash`` the packages' commands are not on ``PATH`` (ament_python installs
  them to ``lib/<pkg>``): the walk-through runs them with ``ros2 run``.

(The launch file's scenario list, the temporary folder of ``ros2 launch``, ``auv-bag recover``'s "not
recovered" line and the rosdep keys are checked in test_launch.py, test_bag_cli.py and
test_architecture.py.)
"""

from __future__ import annotations

import configparser
import re
from pathlib import Path

import numpy as np

from auv_msgs_py.params import load_defaults
from auv_msgs_py.paths import config_file

REPO = Path(__file__).resolve().parents[1]
README = (REPO / 'docs' / 'ROS_INSTALL.md').read_text()          # the README's ROS walk-through


def test_the_readme_recorder_command_stamps_in_sim_time_like_the_launch():
    from auv_bringup import graph
    runs = [ln for ln in README.splitlines() if ln.startswith('ros2 run auv_msgs_py recorder_node')]
    assert runs and all('use_sim_time:=true' in ln for ln in runs), runs
    assert load_defaults(config_file('auv_msgs_py', 'recorder_node.yaml'), 'recorder_node')['use_sim_time'] is False
    assert graph.fixed_parameters('recorder_node')['use_sim_time'] is True               # the launched one


def test_the_readme_describes_the_vehicle_marker_as_what_it_is():
    from visualization_msgs.msg import Marker

    from auv_msgs_py import conversions
    from auv_msgs_py.markers import mission_markers
    markers = mission_markers(conversions.time_from_ns(10**9), 'map_ned', vehicle=np.eye(4))
    (vehicle,) = [m for m in markers.markers if m.ns == 'vehicle']
    assert vehicle.type == Marker.ARROW
    m = re.search(r'`planner/markers` \((.*?)\)', README.replace('\n', ' ').replace('  ', ' '), re.S)
    assert m and 'the vehicle as an arrow' in m.group(1) and 'hull,' not in m.group(1), m and m.group(1)


def test_the_readme_runs_the_commands_where_colcon_installs_them():
    cfg = configparser.ConfigParser()
    cfg.read(REPO / 'src' / 'auv_bringup' / 'setup.cfg')
    assert cfg['install']['install_scripts'] == '$base/lib/auv_bringup'     # not bin/: not on PATH after sourcing
    from test_packaging import console_scripts
    assert 'auv-bag' in console_scripts(REPO / 'src' / 'auv_bringup' / 'setup.py')
    assert 'ros2 run auv_bringup auv-bag' in README
